//! `spf train DATASET... --out MODEL_DIR`: train the SPF U-Net (paper IV-B).

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use indicatif::{ProgressBar, ProgressStyle};
use spf_net::checkpoint::read_config;
use spf_net::config::{Ablation, ClassWeights, Preset, SpfConfig};
use spf_net::train::{TrainRun, select_device, train};

/// Arguments of `spf train`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Dataset folders written by `spf labels`.
    #[arg(required = true)]
    pub datasets: Vec<PathBuf>,
    /// Model folder (with several seeds: one `seed_N` folder per seed inside it).
    #[arg(long)]
    pub out: PathBuf,
    /// Configuration preset: quick | cpu | paper.
    #[arg(long, default_value = "cpu")]
    pub preset: String,
    /// A JSON configuration file (an `SpfConfig`; overrides the preset).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// none | only-rgb | only-lidar | no-hand-label.
    #[arg(long, default_value = "none")]
    pub ablation: String,
    /// Seed of the (first) run.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Number of seeds (the paper: 10); seeds seed, seed+1, ….
    #[arg(long, default_value_t = 1)]
    pub seeds: u64,
    /// Override the preset's number of steps.
    #[arg(long)]
    pub steps: Option<usize>,
    /// Override the preset's batch size.
    #[arg(long)]
    pub batch_size: Option<usize>,
    /// Override the preset's peak learning rate (OneCycle `max_lr`).
    #[arg(long)]
    pub max_lr: Option<f64>,
    /// Override the preset's training crop, ROWSxCOLS px (within the model's frame size).
    #[arg(long)]
    pub crop: Option<String>,
    /// Override the preset's L_seg class weights: uniform (the paper) | balanced.
    #[arg(long)]
    pub class_weights: Option<String>,
    /// Override the preset's minimum number of hand-labelled frames per batch (0 = plain
    /// shuffle, the paper).
    #[arg(long)]
    pub seg_per_batch: Option<usize>,
    /// Override the preset's modality dropout `P_RGB,P_LIDAR`: the probabilities that a
    /// training sample's camera or LiDAR image is blanked (not in the paper; 0,0 = off).
    #[arg(long)]
    pub modality_dropout: Option<String>,
    /// Continue the run(s) in `--out` from their last checkpoint, as configured when they
    /// started (their `config.json`; `--steps` and the other overrides must agree with it).
    #[arg(long)]
    pub resume: bool,
    /// cpu | cuda | cuda:N.
    #[arg(long, default_value = "cpu")]
    pub device: String,
    /// Pretrained encoder weights (default: `cargo xtask weights`' file).
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// Start from the weights of this model folder (`best.safetensors`, else
    /// `model.safetensors`; with several seeds, its `seed_N` folder of each seed when it has
    /// them) instead of the preset's initialisation: fine-tuning, e.g. SPF from the
    /// only-lidar ablation. The architecture must be the same.
    #[arg(long)]
    pub init_from: Option<PathBuf>,
    /// With `--init-from`: zero the RGB channels' stem filters after loading (start exactly as
    /// an only-lidar model computes; the camera's influence grows from nothing).
    #[arg(long, requires = "init_from")]
    pub zero_rgb_stem: bool,
    /// Distil the per-pixel mean range of this model folder's network (repeat for several;
    /// with several seeds, its `seed_N` folder of each seed when it has them), e.g. the only-rgb
    /// and only-lidar ablations, with `--distill-weight` (not in the paper).
    #[arg(long = "teacher")]
    pub teachers: Vec<PathBuf>,
    /// Override the preset's distillation weight λ (`train.distill_weight`, L += λ·L_kd; needs
    /// `--teacher`; under modality dropout a single-modal teacher sits out the samples that
    /// lost its modality).
    #[arg(long)]
    pub distill_weight: Option<f64>,
    /// Override the preset's mask distillation weight μ (`train.distill_seg_weight`,
    /// L += μ·L_kd,seg: the mask's cross-entropy against the teachers' mean class probabilities;
    /// needs `--teacher`).
    #[arg(long)]
    pub distill_seg_weight: Option<f64>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// The configuration `args` ask for.
pub fn config(args: &Args, seed: u64) -> anyhow::Result<SpfConfig> {
    let mut cfg = match &args.config {
        Some(p) => serde_json::from_str(
            &std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?,
        )
        .with_context(|| format!("parsing {}", p.display()))?,
        None => Preset::parse(&args.preset)?.config(),
    };
    cfg.train.ablation = Ablation::parse(&args.ablation)?;
    cfg.train.seed = seed;
    if let Some(s) = args.steps {
        cfg.train.steps = s;
    }
    if let Some(b) = args.batch_size {
        cfg.train.batch_size = b;
    }
    if let Some(lr) = args.max_lr {
        cfg.train.max_lr = lr;
    }
    if let Some(c) = &args.crop {
        cfg.train.crop = parse_crop(c)?;
    }
    if let Some(w) = &args.class_weights {
        cfg.train.seg_class_weights = ClassWeights::parse(w)?;
    }
    if let Some(m) = args.seg_per_batch {
        cfg.train.seg_frames_per_batch = m;
    }
    if let Some(d) = &args.modality_dropout {
        cfg.train.modality_dropout = parse_dropout(d)?;
    }
    if let Some(w) = args.distill_weight {
        cfg.train.distill_weight = w;
    }
    if let Some(w) = args.distill_seg_weight {
        cfg.train.distill_seg_weight = w;
    }
    if !args.teachers.is_empty()
        && cfg.train.distill_weight <= 0.0
        && cfg.train.distill_seg_weight <= 0.0
    {
        bail!(
            "--teacher is used only with a distillation weight > 0 (--distill-weight W or \
             --distill-seg-weight W)"
        );
    }
    cfg.validate()?;
    Ok(cfg)
}

/// `P_RGB,P_LIDAR` → [p_rgb, p_lidar].
fn parse_dropout(d: &str) -> anyhow::Result<[f64; 2]> {
    let p: Vec<f64> = d
        .split(',')
        .map(|v| v.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("--modality-dropout `{d}`: expected P_RGB,P_LIDAR"))?;
    let [p_rgb, p_lidar] = p[..] else {
        anyhow::bail!("--modality-dropout `{d}`: expected two numbers, P_RGB,P_LIDAR");
    };
    Ok([p_rgb, p_lidar])
}

/// With `--resume` the run continues as its `config.json` in `dir` says (spf-net's `train`
/// reads it), so an explicit override that disagrees with it is an error rather than silently
/// ignored.
fn check_resume(args: &Args, dir: &Path) -> anyhow::Result<()> {
    let run = read_config(dir)
        .with_context(|| format!("--resume: no run to continue in {}", dir.display()))?;
    let t = &run.train;
    let mut differ = Vec::new();
    let mut check = |flag: &str, given: String, same: bool, run: String| {
        if !same {
            differ.push(format!("{flag} {given} (the run's: {run})"));
        }
    };
    if let Some(s) = args.steps {
        check("--steps", s.to_string(), s == t.steps, t.steps.to_string());
    }
    if let Some(b) = args.batch_size {
        let run = t.batch_size;
        check("--batch-size", b.to_string(), b == run, run.to_string());
    }
    if let Some(lr) = args.max_lr {
        check(
            "--max-lr",
            lr.to_string(),
            lr == t.max_lr,
            t.max_lr.to_string(),
        );
    }
    if let Some(c) = &args.crop {
        let run = format!("{}x{}", t.crop[0], t.crop[1]);
        check("--crop", c.clone(), parse_crop(c)? == t.crop, run);
    }
    if let Some(w) = &args.class_weights {
        let same = ClassWeights::parse(w)? == t.seg_class_weights;
        check(
            "--class-weights",
            w.clone(),
            same,
            format!("{:?}", t.seg_class_weights),
        );
    }
    if let Some(m) = args.seg_per_batch {
        let run = t.seg_frames_per_batch;
        check("--seg-per-batch", m.to_string(), m == run, run.to_string());
    }
    if let Some(d) = &args.modality_dropout {
        let [a, b] = t.modality_dropout;
        check(
            "--modality-dropout",
            d.clone(),
            parse_dropout(d)? == t.modality_dropout,
            format!("{a},{b}"),
        );
    }
    if let Some(w) = args.distill_weight {
        let run = t.distill_weight;
        check("--distill-weight", w.to_string(), w == run, run.to_string());
    }
    if let Some(w) = args.distill_seg_weight {
        let run = t.distill_seg_weight;
        check(
            "--distill-seg-weight",
            w.to_string(),
            w == run,
            run.to_string(),
        );
    }
    if !differ.is_empty() {
        bail!(
            "--resume continues the run in {} as its config.json says; {} disagree(s) with it",
            dir.display(),
            differ.join(", ")
        );
    }
    Ok(())
}

/// `ROWSxCOLS` → [rows, cols].
fn parse_crop(s: &str) -> anyhow::Result<[usize; 2]> {
    let (r, c) = s
        .split_once('x')
        .with_context(|| format!("--crop `{s}` is not ROWSxCOLS"))?;
    Ok([
        r.parse().with_context(|| format!("--crop rows `{r}`"))?,
        c.parse().with_context(|| format!("--crop cols `{c}`"))?,
    ])
}

/// The weights file of `--init-from DIR` for `seed`: `DIR/seed_N/` when DIR holds one per
/// seed, else DIR itself; `best.safetensors` there, else `model.safetensors`.
fn init_weights(dir: &std::path::Path, seed: u64) -> anyhow::Result<PathBuf> {
    let dir = seed_folder(dir, seed);
    ["best.safetensors", "model.safetensors"]
        .iter()
        .map(|f| dir.join(f))
        .find(|p| p.exists())
        .with_context(|| {
            format!(
                "--init-from: no best.safetensors or model.safetensors in {}",
                dir.display()
            )
        })
}

/// `DIR/seed_N/` when DIR holds one per seed, else DIR itself.
fn seed_folder(dir: &std::path::Path, seed: u64) -> PathBuf {
    let per_seed = dir.join(format!("seed_{seed}"));
    if per_seed.is_dir() {
        per_seed
    } else {
        dir.to_owned()
    }
}

/// Run `spf train`.
pub fn run(args: Args) -> anyhow::Result<()> {
    if args.seeds == 0 {
        bail!("--seeds must be at least 1");
    }
    let device = select_device(&args.device)?;
    for k in 0..args.seeds {
        let seed = args.seed + k;
        let out = if args.seeds == 1 {
            args.out.clone()
        } else {
            args.out.join(format!("seed_{seed}"))
        };
        let cfg = config(&args, seed)?;
        if args.resume {
            check_resume(&args, &out)?;
        }
        let bar = if args.quiet {
            ProgressBar::hidden()
        } else {
            ProgressBar::new(cfg.train.steps as u64)
        };
        bar.set_style(
            ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} {msg} ETA {eta}")
                .expect("template")
                .progress_chars("=> "),
        );
        bar.set_prefix(format!("train seed {seed}"));
        let run = TrainRun {
            config: cfg,
            datasets: args.datasets.clone(),
            out_dir: out.clone(),
            resume: args.resume,
            weights: args.weights.clone(),
            stop_after: None,
            init_from: args
                .init_from
                .as_deref()
                .map(|dir| init_weights(dir, seed))
                .transpose()?,
            zero_rgb_stem: args.zero_rgb_stem,
            teachers: args.teachers.iter().map(|d| seed_folder(d, seed)).collect(),
        };
        let summary = train(&run, &device, &mut |l| {
            bar.set_position(l.step as u64);
            let val = l
                .validation
                .as_ref()
                .and_then(|v| v.rmse_m)
                .map_or(String::new(), |r| format!(" val {r:.3} m"));
            bar.set_message(format!("loss {:.4} lr {:.2e}{val}", l.loss, l.lr));
        })
        .with_context(|| format!("training into {}", out.display()))?;
        bar.finish_and_clear();
        println!(
            "{}: {} steps, {} parameters, {:.2} s/step, final loss {:.4}{}",
            out.display(),
            summary.steps,
            summary.parameters,
            summary.seconds_per_step,
            summary.final_loss,
            summary.best.map_or(String::new(), |(r, s)| format!(
                ", best val RMSE {r:.3} m at step {s}"
            ))
        );
    }
    Ok(())
}
