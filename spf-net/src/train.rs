//! The training loop (paper IV-B; reference notes C): seeded, resumable, validated.
//!
//! Step `s` trains on the samples at positions `s·B … s·B + B − 1` of an endless sequence of
//! epochs, each a Fisher–Yates shuffle seeded by (seed, epoch); each sample's crop, flip and
//! jitter are drawn from a stream seeded by (seed, step). Nothing random depends on what ran
//! before, so `resume` continues a killed run exactly where the last checkpoint left it.

use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use candle_core::{DType, Device, Tensor};
use serde::Serialize;
use spf_types::rng::{Rng, mix64};

use crate::checkpoint::{self, CHECKPOINT_FORMAT};
use crate::config::{Ablation, SpfConfig, TrainConfig};
use crate::data::{self, Frame, View};
use crate::error::{CandleContext, NetError, Result};
use crate::loss::{distill_loss, distill_seg_loss, free_space_loss, lidar_loss, loss};
use crate::metrics::{MeanIou, RangeErrors, RangeFilter};
use crate::model::{SpfNet, pretrained_initial};
use crate::optim::{AdamW, WeightAverage};
use crate::params::ParamStore;
use crate::reference::ReferencePlane;

/// An extra loss term of the training objective.
type LossFn = fn(&crate::model::NetForward, &data::Batch) -> Result<Tensor>;

/// What to train and where.
#[derive(Debug, Clone)]
pub struct TrainRun {
    /// Configuration (ignored on resume: the folder's `config.json` is used).
    pub config: SpfConfig,
    /// Dataset folders (`spf labels` output).
    pub datasets: Vec<PathBuf>,
    /// Model folder.
    pub out_dir: PathBuf,
    /// Continue from `out_dir/checkpoint.safetensors`.
    pub resume: bool,
    /// Pretrained encoder weights (default: `efficientnet::default_weights_path`).
    pub weights: Option<PathBuf>,
    /// Stop after this step even if the schedule is longer (tests of resume; `None` = all).
    pub stop_after: Option<usize>,
    /// Start every variable from this weights file of a model of the same architecture (a
    /// `best.safetensors` or `model.safetensors`) instead of the seeded or pretrained
    /// initialisation: fine-tuning, e.g. SPF from the only-lidar ablation's weights. Ignored on
    /// resume.
    pub init_from: Option<PathBuf>,
    /// With `init_from`: zero the stem filters of the RGB channels after loading, so that the
    /// network starts as the model it was loaded from computes without a camera (an only-lidar
    /// model, exactly) and the camera's influence grows from nothing as they train.
    ///
    /// Measured on the standard preset's data before the flowering grass (cpu preset with
    /// [`crate::config::ModelConfig::lidar_branch`], w = 0.1, batch 2, the three test worlds
    /// per environment pooled, fused output against the truth, 2026-12-24), starting from the
    /// only-lidar models of seeds 0–1 (0.278 ± 0.004 m): SPF fine-tuned with the stem kept,
    /// 1500 steps at the preset's peak learning rate, 0.294 ± 0.005 (the camera's arrival
    /// sends the validation RMSE from 0.085 to 0.22 m in 100 steps); with the RGB stem zeroed
    /// at a tenth of the peak (3.57e-5) 0.276 ± 0.006 — and 0.278 with a failed camera, while
    /// the only-lidar model trained on alike, without a camera, reaches 0.277 ± 0.006: the
    /// fine-tuned fused network learns nothing from the camera. Yet the camera holds something
    /// the LiDAR returns do not: on today's preset (120 s training recordings, first test
    /// world, range channel against the truth, 2026-12-24) the per-pixel average of an
    /// only-rgb and an only-lidar model of one seed scores 0.300 m (seed 0; members 0.343,
    /// 0.297) and 0.256 (seed 1; members 0.280, 0.280), while two seeds of one model average
    /// to 0.275 (only-lidar; members 0.297, 0.280), 0.298 (only-rgb) and 0.298 (SPF): the two
    /// modalities' errors are less alike (cosine 0.67–0.76) than two seeds' of one model
    /// (0.82–0.84). Fine-tuned so on today's preset (seeds 0–1, the three test worlds per
    /// environment pooled, fused output), SPF scores 0.313 and 0.280 against 0.330 and 0.280
    /// for the same only-lidar models continued alike without the camera: at most a small gain
    /// of uneven size. An option for experiments.
    pub zero_rgb_stem: bool,
    /// Model folders whose per-pixel mean range the run distils with weight
    /// [`crate::config::TrainConfig::distill_weight`] (`loss::distill_loss`; ignored at weight 0):
    /// e.g. the only-rgb and only-lidar models of the same seed, whose average holds what
    /// either modality sees alone (their errors are less alike than two seeds' of one model,
    /// see `zero_rgb_stem`). Each is loaded with its best weights and run in inference mode on
    /// every training batch.
    pub teachers: Vec<PathBuf>,
}

/// Validation metrics of one step.
#[derive(Debug, Clone, Serialize)]
pub struct Validation {
    /// Range-channel RMSE against the labels (paper protocol: label ≤ 5 m, variance ≤ 0.03), m.
    pub rmse_m: Option<f64>,
    /// Its REL.
    pub rel: Option<f64>,
    /// Pixels counted.
    pub pixels: u64,
    /// Mask mIoU against the segmentation labels, %.
    pub miou: Option<f64>,
}

/// One line of the training log.
#[derive(Debug, Clone, Serialize)]
pub struct StepLog {
    /// Steps done (1-based).
    pub step: usize,
    /// Steps of the schedule.
    pub steps: usize,
    /// L.
    pub loss: f64,
    /// L_seg.
    pub loss_seg: f64,
    /// L_de.
    pub loss_range: f64,
    /// Learning rate.
    pub lr: f64,
    /// Gradient norm before clipping.
    pub grad_norm: f64,
    /// Wall time since this process started training, s.
    pub elapsed_s: f64,
    /// Validation, on validation steps.
    pub validation: Option<Validation>,
}

/// What a finished (or stopped) run reports; also `summary.json`.
#[derive(Debug, Clone, Serialize)]
pub struct TrainSummary {
    /// Steps done.
    pub steps: usize,
    /// Trainable parameters.
    pub parameters: usize,
    /// Training / validation frames.
    pub frames: [usize; 2],
    /// Last training loss.
    pub final_loss: f64,
    /// Best validation RMSE, m, and its step.
    pub best: Option<(f64, usize)>,
    /// Wall time of this process's part of the run, s.
    pub seconds: f64,
    /// Mean time per step, s.
    pub seconds_per_step: f64,
}

/// Evaluate `net` on `frames` (full frames, eval mode): the range channel against the labels
/// and the mask against the segmentation labels.
pub fn validate(
    net: &SpfNet,
    frames: &[&Frame],
    cfg: &SpfConfig,
    device: &Device,
) -> Result<Validation> {
    let filter = RangeFilter::default();
    let mut errors = RangeErrors::default();
    let mut miou = MeanIou::default();
    for f in frames {
        let b = data::make_batch(
            &[f],
            &[View::IDENTITY],
            f.size,
            &cfg.train,
            [1.0; 2],
            device,
        )?;
        let out = net.forward_geo(&b.input, b.ray_down_cos.as_ref(), false)?;
        let mut pred: Vec<f32> = out
            .range_m
            .flatten_all()
            .and_then(|t| t.to_vec1())
            .ctx("validate")?;
        net.clear_undefined_range(&mut pred, &f.lidar_range_m);
        errors.add(&f.label_range_m, &pred, &f.label_variance_m2, &filter)?;
        if let Some(seg) = &f.seg_label {
            let mask: Vec<u8> = out
                .support_mask()?
                .flatten_all()
                .and_then(|t| t.to_vec1::<u32>())
                .ctx("validate")?
                .into_iter()
                .map(|c| c as u8)
                .collect();
            miou.add(&mask, seg)?;
        }
    }
    Ok(Validation {
        rmse_m: errors.rmse_m(),
        rel: errors.rel(),
        pixels: errors.pixels(),
        miou: miou.miou_percent(),
    })
}

/// Position `g` of an endless sequence of epochs over `0..n`, each a Fisher–Yates shuffle
/// seeded by (seed, stream, epoch).
fn stream_pick(
    seed: u64,
    stream: u64,
    g: usize,
    n: usize,
    perms: &mut HashMap<(u64, usize), Vec<usize>>,
) -> usize {
    let (epoch, pos) = (g / n, g % n);
    let perm = perms.entry((stream, epoch)).or_insert_with(|| {
        let mut p: Vec<usize> = (0..n).collect();
        let mut rng = Rng::new(mix64(seed ^ 0x005e_ed0f_e90c ^ stream) ^ epoch as u64);
        for i in (1..n).rev() {
            p.swap(i, rng.below(i + 1));
        }
        p
    });
    perm[pos]
}

/// Which training frames each step trains on: one shuffled stream of all frames, or, with
/// `seg_frames_per_batch = m > 0`, `m` frames from a stream of the frames with a segmentation
/// target and the rest from a stream of the others. A function of (seed, step) only.
struct Sampler {
    seed: u64,
    batch: usize,
    /// Frames with a segmentation target, and the others (indices into the training frames);
    /// empty when there is one stream.
    labelled: Vec<usize>,
    others: Vec<usize>,
    n: usize,
    per_batch: usize,
    perms: HashMap<(u64, usize), Vec<usize>>,
}

impl Sampler {
    fn new(frames: &[&Frame], t: &crate::config::TrainConfig) -> Sampler {
        let (labelled, others): (Vec<usize>, Vec<usize>) =
            (0..frames.len()).partition(|&i| data::has_seg_target(frames[i], t));
        let two_streams = t.seg_frames_per_batch > 0 && !labelled.is_empty() && !others.is_empty();
        Sampler {
            seed: t.seed,
            batch: t.batch_size,
            n: frames.len(),
            per_batch: if two_streams {
                t.seg_frames_per_batch
            } else {
                0
            },
            labelled: if two_streams { labelled } else { Vec::new() },
            others: if two_streams { others } else { Vec::new() },
            perms: HashMap::new(),
        }
    }

    /// Indices into the training frames of step `step`.
    fn batch(&mut self, step: usize) -> Vec<usize> {
        let (b, m) = (self.batch, self.per_batch);
        (0..b)
            .map(|k| {
                if m == 0 {
                    stream_pick(self.seed, 0, step * b + k, self.n, &mut self.perms)
                } else if k < m {
                    let g = step * m + k;
                    let n = self.labelled.len();
                    self.labelled[stream_pick(self.seed, 1, g, n, &mut self.perms)]
                } else {
                    let g = step * (b - m) + (k - m);
                    let n = self.others.len();
                    self.others[stream_pick(self.seed, 2, g, n, &mut self.perms)]
                }
            })
            .collect()
    }
}

fn meta(cfg: &SpfConfig, step: usize) -> HashMap<String, String> {
    HashMap::from([
        ("format".to_owned(), CHECKPOINT_FORMAT.to_owned()),
        ("step".to_owned(), step.to_string()),
        ("seed".to_owned(), cfg.train.seed.to_string()),
        (
            "config".to_owned(),
            serde_json::to_string(cfg).expect("config serialises"),
        ),
    ])
}

fn csv_header() -> &'static str {
    "step,loss,loss_seg,loss_range,lr,grad_norm,elapsed_s,val_rmse_m,val_rel,val_miou"
}

fn csv_row(l: &StepLog) -> String {
    let opt = |x: Option<f64>| x.map_or(String::new(), |v| format!("{v:.6}"));
    let v = l.validation.as_ref();
    format!(
        "{},{:.6},{:.6},{:.6},{:.4e},{:.4},{:.2},{},{},{}",
        l.step,
        l.loss,
        l.loss_seg,
        l.loss_range,
        l.lr,
        l.grad_norm,
        l.elapsed_s,
        opt(v.and_then(|v| v.rmse_m)),
        opt(v.and_then(|v| v.rel)),
        opt(v.and_then(|v| v.miou)),
    )
}

/// Keep the log's header and the rows of steps ≤ `step` (a resumed run rewrites the rest).
fn truncate_log(path: &Path, step: usize) -> Result<()> {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let mut out = String::from(csv_header());
    out.push('\n');
    for line in text.lines().skip(1) {
        let s: Option<usize> = line.split(',').next().and_then(|s| s.parse().ok());
        if s.is_some_and(|s| s <= step) {
            out.push_str(line);
            out.push('\n');
        }
    }
    std::fs::write(path, out).map_err(|source| NetError::File {
        path: path.to_owned(),
        source,
    })
}

/// The teachers' per-pixel means on a batch (inference mode, detached): range [N, 1, H, W] and
/// mask class probabilities [N, 2, H, W]; NaN on the samples no teacher sees.
struct TeacherMeans {
    range_m: Tensor,
    class_p: Tensor,
}

/// The teachers' per-pixel mean range and class probabilities on `batch`.
///
/// The teachers see the student's batch, modality dropout included (`views[b].blank`); a
/// single-modal teacher whose modality sample b has lost sits that sample out (an only-rgb
/// teacher behind a blanked camera, an only-lidar one behind a blanked LiDAR), so that a student
/// without its camera learns from what can be known without it. A sample no teacher can see has
/// NaN targets (no distillation there).
fn teacher_means(
    teachers: &[checkpoint::LoadedModel],
    batch: &data::Batch,
    views: &[View],
) -> Result<TeacherMeans> {
    let ctx = "distillation teachers";
    if teachers.is_empty() {
        return Err(NetError::BadConfig {
            field: "train.distill_weight".into(),
            reason: "distillation needs at least one teacher model".into(),
        });
    }
    let (n, _, h, w) = batch.input.dims4().ctx(ctx)?;
    let np = h * w;
    let mut range = vec![0f32; n * np];
    let mut class_p = vec![0f32; n * 2 * np];
    let mut count = vec![0u32; n];
    let host = |t: &Tensor| -> Result<Vec<f32>> {
        t.flatten_all()
            .and_then(|t| t.to_dtype(DType::F32))
            .and_then(|t| t.to_vec1())
            .ctx(ctx)
    };
    for teacher in teachers {
        let sees: Vec<bool> = views
            .iter()
            .map(|v| match teacher.config.train.ablation {
                Ablation::OnlyRgb => !v.blank[0],
                Ablation::OnlyLidar => !v.blank[1],
                Ablation::None | Ablation::NoHandLabel => true,
            })
            .collect();
        if !sees.iter().any(|&s| s) {
            continue;
        }
        let out = teacher
            .net
            .forward_geo(&batch.input, batch.ray_down_cos.as_ref(), false)?;
        let r = host(&out.range_m)?;
        let p = host(&candle_nn::ops::softmax(&out.logits, 1).ctx(ctx)?)?;
        for (b, _) in sees.iter().enumerate().filter(|&(_, &s)| s) {
            count[b] += 1;
            for (acc, x) in range[b * np..(b + 1) * np].iter_mut().zip(&r[b * np..]) {
                *acc += x;
            }
            let cls = b * 2 * np..(b + 1) * 2 * np;
            for (acc, x) in class_p[cls.clone()].iter_mut().zip(&p[cls]) {
                *acc += x;
            }
        }
    }
    for (b, &k) in count.iter().enumerate() {
        let scale = if k == 0 { f32::NAN } else { 1.0 / k as f32 };
        range[b * np..(b + 1) * np]
            .iter_mut()
            .for_each(|x| *x *= scale);
        class_p[b * 2 * np..(b + 1) * 2 * np]
            .iter_mut()
            .for_each(|x| *x *= scale);
    }
    let device = batch.input.device();
    let dtype = batch.input.dtype();
    Ok(TeacherMeans {
        range_m: Tensor::from_vec(range, (n, 1, h, w), device)
            .and_then(|t| t.to_dtype(dtype))
            .ctx(ctx)?,
        class_p: Tensor::from_vec(class_p, (n, 2, h, w), device)
            .and_then(|t| t.to_dtype(dtype))
            .ctx(ctx)?,
    })
}

/// Train; `on_step` sees every step's log (progress bars, early stopping by the caller's
/// `stop_after`).
///
/// A [`crate::config::RangeOutput::PlaneRatio`] model without a plane gets one fitted to the training frames
/// first ([`fit_reference_plane`]), written into `config.json`.
///
/// The loop runs on a worker of its own rayon pool, as many threads as rayon's global one, on
/// which the spf kernels then run too. Called from a thread outside any pool, the caller's
/// thread would do candle's serial bookkeeping between kernels while the pool's idle workers
/// spin and yield beside it: one runnable thread more than there are cores (measured on the
/// `cpu` model, 2 cores, 4×4×180×160 steps: median 296 → 277 ms per step).
pub fn train(
    run: &TrainRun,
    device: &Device,
    on_step: &mut (dyn FnMut(&StepLog) + Send),
) -> Result<TrainSummary> {
    if rayon::current_thread_index().is_some() {
        return train_on_this_thread(run, device, on_step);
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(rayon::current_num_threads())
        .thread_name(|i| format!("spf-train-{i}"))
        .build()
        .map_err(|e| NetError::Device("cpu (training thread pool)".into(), e.to_string()))?;
    pool.install(|| train_on_this_thread(run, device, on_step))
}

fn train_on_this_thread(
    run: &TrainRun,
    device: &Device,
    on_step: &mut (dyn FnMut(&StepLog) + Send),
) -> Result<TrainSummary> {
    let dir = &run.out_dir;
    let mut cfg = if run.resume {
        checkpoint::read_config(dir)?
    } else {
        run.config.validate()?;
        run.config.clone()
    };
    // Before anything is written: a missing teacher leaves no half-made model folder.
    let teachers = if cfg.train.distill_weight > 0.0 || cfg.train.distill_seg_weight > 0.0 {
        if run.teachers.is_empty() {
            return Err(NetError::BadConfig {
                field: "train.distill_weight".into(),
                reason: "distillation needs at least one teacher model".into(),
            });
        }
        run.teachers
            .iter()
            .map(|dir| checkpoint::load_model(dir, checkpoint::Weights::Best, device))
            .collect::<Result<Vec<_>>>()?
    } else {
        Vec::new()
    };
    std::fs::create_dir_all(dir).map_err(|source| NetError::File {
        path: dir.clone(),
        source,
    })?;
    let ckpt_path = dir.join("checkpoint.safetensors");
    let frames = data::load_frames(&run.datasets, cfg.model.image_size)?;
    let (train_idx, val_idx) = data::split(frames.len(), cfg.train.validation_fraction);
    if train_idx.is_empty() {
        return Err(NetError::BadConfig {
            field: "datasets".into(),
            reason: "no training samples".into(),
        });
    }
    if cfg.model.needs_geometry() {
        data::check_geometry(&frames)?;
    }
    if !run.resume {
        if cfg.model.range_output.uses_reference_plane() && cfg.model.reference_plane.is_none() {
            let train: Vec<&Frame> = train_idx.iter().map(|&i| &frames[i]).collect();
            cfg.model.reference_plane = Some(fit_reference_plane(&train, &cfg.train)?);
        }
        checkpoint::write_config(dir, &cfg)?;
    }
    let t = &cfg.train;
    let val: Vec<&Frame> = val_idx.iter().map(|&i| &frames[i]).collect();

    let initial = if run.resume || run.init_from.is_some() {
        HashMap::new()
    } else {
        pretrained_initial(&cfg.model, t.seed, run.weights.as_deref(), device)?
    };
    let params = ParamStore::with_initial(t.seed, initial);
    let net = SpfNet::new(&cfg.model, t.ablation, &params, device)?;
    if let (Some(path), false) = (&run.init_from, run.resume) {
        // Every variable from the file, whose names and shapes must match the model's.
        let (tensors, _) = checkpoint::load(path, device)?;
        params.load_from(&tensors, path)?;
        if run.zero_rgb_stem {
            zero_rgb_stem(&params, &net.stem_weight_name())?;
        }
    }
    let mut opt = AdamW::new(params.trainable())?;
    let mut average = if t.weight_average_decay > 0.0 {
        Some(WeightAverage::new(params.vars(), t.weight_average_decay)?)
    } else {
        None
    };
    // The weights validated and saved: the average when there is one.
    let weights = |average: &Option<WeightAverage>| match average {
        Some(a) => a.tensors(),
        None => params.tensors(),
    };
    let mut best: Option<(f64, usize)> = None;
    let log_path = dir.join("train_log.csv");
    if run.resume {
        let (tensors, m) = checkpoint::load(&ckpt_path, device)?;
        params.load_from(&tensors, &ckpt_path)?;
        let step: usize =
            m.get("step")
                .and_then(|s| s.parse().ok())
                .ok_or_else(|| NetError::BadCheckpoint {
                    path: ckpt_path.clone(),
                    reason: "metadata `step` is missing".into(),
                })?;
        opt.load_state(step, |k| tensors.get(k).cloned())?;
        if let Some(a) = &mut average {
            a.load_state(step, |k| tensors.get(k).cloned())?;
        }
        if let Some(b) = m.get("best_rmse_m").and_then(|b| b.parse::<f64>().ok()) {
            best = Some((
                b,
                m.get("best_step").and_then(|s| s.parse().ok()).unwrap_or(0),
            ));
        }
        truncate_log(&log_path, step)?;
    } else {
        std::fs::write(&log_path, format!("{}\n", csv_header())).map_err(|source| {
            NetError::File {
                path: log_path.clone(),
                source,
            }
        })?;
    }
    let mut log = std::fs::OpenOptions::new()
        .append(true)
        .open(&log_path)
        .map_err(|source| NetError::File {
            path: log_path.clone(),
            source,
        })?;

    let start = Instant::now();
    let first_step = opt.step;
    let last = run.stop_after.unwrap_or(t.steps).min(t.steps);
    let train_frames: Vec<&Frame> = train_idx.iter().map(|&i| &frames[i]).collect();
    let mut sampler = Sampler::new(&train_frames, t);
    let seg_weights = t
        .seg_class_weights
        .weights(data::seg_class_counts(&train_frames, t));
    let mut final_loss = f64::NAN;
    let size = cfg.model.image_size;
    for step in first_step..last {
        let idx = sampler.batch(step);
        let mut rng =
            Rng::new(mix64(t.seed ^ 0xa09e_667f) ^ (step as u64).wrapping_mul(0x9e37_79b9));
        let views: Vec<View> = idx
            .iter()
            .map(|_| View::random(&mut rng, size, t.crop, t))
            .collect();
        let batch_frames: Vec<&Frame> = idx.iter().map(|&i| train_frames[i]).collect();
        let mut batch = data::make_batch(&batch_frames, &views, t.crop, t, seg_weights, device)?;
        if net.lidar_residual() {
            batch.keep_range_targets_on_lidar_pixels()?;
        }
        let out = net.forward_geo(&batch.input, batch.ray_down_cos.as_ref(), true)?;
        let l = loss(&out, &batch, t.range_loss_weight)?;
        let mut objective = l.total.clone();
        for (weight, extra) in [
            (t.free_space_loss_weight, free_space_loss as LossFn),
            (t.lidar_loss_weight, lidar_loss),
        ] {
            if weight > 0.0 {
                let e = extra(&out, &batch)?;
                objective = (&objective + e.affine(weight, 0.0).ctx("loss")?).ctx("loss")?;
            }
        }
        if !teachers.is_empty() {
            let target = teacher_means(&teachers, &batch, &views)?;
            let near_m = t.label_range_m[1];
            if t.distill_weight > 0.0 {
                let e = distill_loss(&out, &batch, &target.range_m, near_m)?;
                objective =
                    (&objective + e.affine(t.distill_weight, 0.0).ctx("loss")?).ctx("loss")?;
            }
            if t.distill_seg_weight > 0.0 {
                let e = distill_seg_loss(&out, &batch, &target.class_p, near_m)?;
                objective =
                    (&objective + e.affine(t.distill_seg_weight, 0.0).ctx("loss")?).ctx("loss")?;
            }
        }
        let grads = objective.backward().ctx("backward")?;
        let rep = opt.step(&grads, t)?;
        if let Some(a) = &mut average {
            a.update()?;
        }
        let total = objective.to_scalar::<f32>().ctx("loss")? as f64;
        if !total.is_finite() {
            return Err(NetError::BadConfig {
                field: "train".into(),
                reason: format!("the loss diverged to {total} at step {}", step + 1),
            });
        }
        final_loss = total;
        let done = step + 1;
        let validation =
            if !val.is_empty() && (done % t.validate_every.max(1) == 0 || done == t.steps) {
                let v = match &average {
                    Some(a) => a.with_average(|| validate(&net, &val, &cfg, device))?,
                    None => validate(&net, &val, &cfg, device)?,
                };
                if let Some(r) = v.rmse_m
                    && best.is_none_or(|(b, _)| r < b)
                {
                    best = Some((r, done));
                    let mut m = meta(&cfg, done);
                    m.insert("val_rmse_m".into(), r.to_string());
                    checkpoint::save(&dir.join("best.safetensors"), &weights(&average), m)?;
                }
                Some(v)
            } else {
                None
            };
        let entry = StepLog {
            step: done,
            steps: t.steps,
            loss: total,
            loss_seg: l.seg,
            loss_range: l.range,
            lr: rep.lr,
            grad_norm: rep.grad_norm,
            elapsed_s: start.elapsed().as_secs_f64(),
            validation,
        };
        writeln!(log, "{}", csv_row(&entry)).map_err(|source| NetError::File {
            path: log_path.clone(),
            source,
        })?;
        on_step(&entry);
        if done % t.checkpoint_every.max(1) == 0 || done == last {
            let mut all = params.tensors();
            all.extend(opt.state());
            if let Some(a) = &average {
                all.extend(a.state());
            }
            let mut m = meta(&cfg, done);
            if let Some((b, s)) = best {
                m.insert("best_rmse_m".into(), b.to_string());
                m.insert("best_step".into(), s.to_string());
            }
            checkpoint::save(&ckpt_path, &all, m)?;
        }
    }
    let done = opt.step;
    if done == t.steps {
        checkpoint::save(
            &dir.join("model.safetensors"),
            &weights(&average),
            meta(&cfg, done),
        )?;
    }
    let seconds = start.elapsed().as_secs_f64();
    let summary = TrainSummary {
        steps: done,
        parameters: params.parameter_count(),
        frames: [train_idx.len(), val.len()],
        final_loss,
        best,
        seconds,
        seconds_per_step: seconds / (done - first_step).max(1) as f64,
    };
    let path = dir.join("summary.json");
    std::fs::write(
        &path,
        serde_json::to_string_pretty(&summary).expect("summary serialises"),
    )
    .map_err(|source| NetError::File { path, source })?;
    Ok(summary)
}

/// Zero the RGB input filters (input channels 0–2) of the variable `stem` (the encoder's
/// first convolution, [`SpfNet::stem_weight_name`]).
fn zero_rgb_stem(params: &ParamStore, stem: &str) -> Result<()> {
    let ctx = "zero the RGB stem";
    let (_, var) = params
        .vars()
        .into_iter()
        .find(|(name, _)| name == stem)
        .ok_or_else(|| NetError::BadConfig {
            field: "zero_rgb_stem".into(),
            reason: format!("the model has no variable `{stem}`"),
        })?;
    let w = var.as_tensor();
    let (_, c_in, _, _) = w.dims4().ctx(ctx)?;
    let rgb = w.narrow(1, 0, 3).and_then(|t| t.zeros_like()).ctx(ctx)?;
    let rest = w.narrow(1, 3, c_in - 3).ctx(ctx)?;
    var.set(&Tensor::cat(&[&rgb, &rest], 1).ctx(ctx)?).ctx(ctx)
}

/// The reference plane of a reference-plane head for `frames` ([`ReferencePlane::fit`] on their
/// rays, gravity and valid range labels), its reference range capped at the largest label
/// range.
///
/// # Errors
/// [`NetError::BadConfig`] when a frame has no pixel rays (its camera info gives no camera
/// model) or no gravity (no finite camera pose), or as [`ReferencePlane::fit`].
pub fn fit_reference_plane(frames: &[&Frame], t: &TrainConfig) -> Result<ReferencePlane> {
    let mut cosines = Vec::with_capacity(frames.len());
    for f in frames {
        let (Some(rays), Some(down)) = (f.rays_camera.as_deref(), f.down_camera) else {
            return Err(NetError::BadConfig {
                field: "model.range_output".into(),
                reason: format!(
                    "a reference-plane head needs the camera model and pose, and {} lacks one",
                    f.source.display()
                ),
            });
        };
        cosines.push(crate::reference::ray_down_cosines(rays, down));
    }
    ReferencePlane::fit(
        frames.iter().zip(&cosines).map(|(f, c)| {
            let labels = (0..f.label_range_m.len()).filter_map(move |i| {
                let (y, var) = (f.label_range_m[i], f.label_variance_m2[i]);
                data::label_valid(y, var, t).then_some((i, y))
            });
            (c.as_slice(), labels)
        }),
        t.label_range_m[1],
    )
}

/// One frame's prediction at the frame's size.
#[derive(Debug, Clone)]
pub struct Prediction {
    /// Support-surface range, m (NaN where the model has none: a LiDAR-residual head at
    /// pixels without a return).
    pub range_m: Vec<f32>,
    /// P(support).
    pub support_probability: Vec<f32>,
}

impl SpfNet {
    /// Run on one frame: `rgb` planar R, G, B in [0, 1] (3·H·W) and `lidar_range_m` (H·W),
    /// `size` = [H, W]; eval mode.
    pub fn predict(
        &self,
        rgb: &[f32],
        lidar_range_m: &[f32],
        size: [usize; 2],
        device: &Device,
    ) -> Result<Prediction> {
        self.predict_geo(rgb, lidar_range_m, None, size, device)
    }

    /// [`SpfNet::predict`] with the cosine between each pixel's ray and gravity (H·W,
    /// [`crate::reference::ray_down_cosines`]), which a reference-plane head needs.
    pub fn predict_geo(
        &self,
        rgb: &[f32],
        lidar_range_m: &[f32],
        ray_down_cos: Option<&[f32]>,
        size: [usize; 2],
        device: &Device,
    ) -> Result<Prediction> {
        let [h, w] = size;
        let n = h * w;
        if rgb.len() != 3 * n || lidar_range_m.len() != n {
            return Err(NetError::LengthMismatch {
                name: "predict input",
                got: rgb.len() + lidar_range_m.len(),
                expected: 4 * n,
            });
        }
        if let Some(c) = ray_down_cos
            && c.len() != n
        {
            return Err(NetError::LengthMismatch {
                name: "predict ray-gravity cosines",
                got: c.len(),
                expected: n,
            });
        }
        let mut x = Vec::with_capacity(4 * n);
        x.extend_from_slice(rgb);
        x.extend(
            lidar_range_m
                .iter()
                .map(|r| if r.is_finite() && *r > 0.0 { *r } else { 0.0 }),
        );
        let input = Tensor::from_vec(x, (1, 4, h, w), device).ctx("predict")?;
        let cos = ray_down_cos
            .map(|c| Tensor::from_slice(c, (1, 1, h, w), device))
            .transpose()
            .ctx("predict")?;
        let out = self.forward_geo(&input, cos.as_ref(), false)?;
        let ctx = "predict";
        let mut range_m: Vec<f32> = out
            .range_m
            .flatten_all()
            .and_then(|t| t.to_vec1())
            .ctx(ctx)?;
        self.clear_undefined_range(&mut range_m, lidar_range_m);
        Ok(Prediction {
            range_m,
            support_probability: out
                .support_probability()?
                .flatten_all()
                .and_then(|t| t.to_vec1())
                .ctx(ctx)?,
        })
    }
}

/// The compute device by name: `cpu`, or `cuda` / `cuda:N` in builds with the `cuda` feature.
pub fn select_device(name: &str) -> Result<Device> {
    match name {
        "cpu" => Ok(Device::Cpu),
        n if n == "cuda" || n.starts_with("cuda:") => {
            let ordinal: usize = n
                .strip_prefix("cuda:")
                .map_or(Ok(0), |s| s.parse())
                .map_err(|_| {
                    NetError::Device(n.to_owned(), "the ordinal is not a number".into())
                })?;
            if cfg!(feature = "cuda") {
                Device::new_cuda(ordinal).map_err(|e| NetError::Device(n.to_owned(), e.to_string()))
            } else {
                Err(NetError::Device(
                    n.to_owned(),
                    "this build has no CUDA support (rebuild with `--features cuda`)".into(),
                ))
            }
        }
        n => Err(NetError::Device(
            n.to_owned(),
            "expected `cpu`, `cuda` or `cuda:N`".into(),
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::TrainConfig;
    use spf_dataset::Sample;

    /// 14 frames, frames 0 and 7 with hand labels (one in seven, as `spf labels` by default).
    fn frames() -> Vec<Frame> {
        let f = data::frame_from_sample(&Sample::example(8, 6), [6, 8], Path::new("x")).unwrap();
        (0..14usize)
            .map(|i| Frame {
                seg_label: f.seg_label.clone().filter(|_| i.is_multiple_of(7)),
                ..f.clone()
            })
            .collect()
    }

    #[test]
    fn the_sampler_puts_a_labelled_frame_in_every_batch_when_asked() {
        let owned = frames();
        let fr: Vec<&Frame> = owned.iter().collect();
        let t = TrainConfig {
            batch_size: 3,
            seg_frames_per_batch: 1,
            ..TrainConfig::default()
        };
        let mut s = Sampler::new(&fr, &t);
        let mut seen = [0usize; 14];
        for step in 0..24 {
            let b = s.batch(step);
            assert_eq!(b.len(), 3);
            assert!(b[0].is_multiple_of(7), "step {step}: {b:?}");
            assert!(
                b[1..].iter().all(|&i| !i.is_multiple_of(7)),
                "step {step}: {b:?}"
            );
            for i in b {
                seen[i] += 1;
            }
        }
        // Each stream is a sequence of shuffles: 24 labelled draws over 2 frames = 12 each;
        // 48 others over 12 frames = 4 each.
        assert!(
            seen.iter()
                .enumerate()
                .all(|(i, &n)| n == if i.is_multiple_of(7) { 12 } else { 4 })
        );
        // A function of (seed, step) only: a fresh sampler gives step 17's batch directly.
        assert_eq!(Sampler::new(&fr, &t).batch(17), s.batch(17));
        // The plain shuffle (the paper) mixes everything and covers each frame once per epoch.
        let plain = TrainConfig {
            batch_size: 7,
            ..TrainConfig::default()
        };
        let mut p = Sampler::new(&fr, &plain);
        let mut epoch: Vec<usize> = [p.batch(0), p.batch(1)].concat();
        epoch.sort_unstable();
        assert_eq!(epoch, (0..14).collect::<Vec<_>>());
    }
}
