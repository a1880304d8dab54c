//! Training end to end on a tiny synthetic dataset: the loss falls, best.safetensors follows the
//! lowest validation RMSE and is what `Weights::Best` loads, runs are reproducible, and a killed
//! run resumed from its checkpoint ends bit-identical to an uninterrupted one.

use std::path::{Path, PathBuf};

use candle_core::Device;
use spf_dataset::{MANIFEST_FORMAT, Manifest, Sample, SampleEntry, write_sample};
use spf_net::checkpoint::{self, Weights};
use spf_net::config::{Ablation, Preset, SpfConfig};
use spf_net::train::{TrainRun, train};

/// A 88×64 "meadow": the support surface lies at range 1.5 + row/20 m; grass (green pixels)
/// returns LiDAR 0.3 m short of it, a grey rigid block (rows 10..30, cols 30..50) returns its
/// own range; LiDAR covers every third pixel. Labels are the support range with σ² = 0.01.
fn write_dataset(dir: &Path, n: usize) {
    std::fs::create_dir_all(dir).unwrap();
    let mut entries = Vec::new();
    for k in 0..n {
        let mut s = Sample::example(88, 64);
        s.stamp = spf_types::Stamp(k as i64 + 1);
        s.gt_class = None;
        let shift = k % 5;
        for r in 0..64usize {
            for c in 0..88usize {
                let i = r * 88 + c;
                let rigid = (10..30).contains(&r) && (30 + shift..50 + shift).contains(&c);
                let support = 1.5 + r as f32 / 20.0;
                let (rgb, lidar) = if rigid {
                    ([120u8, 120, 120], 1.2f32)
                } else {
                    ([40u8, 160, 50], support - 0.3)
                };
                s.rgb.data[3 * i..3 * i + 3].copy_from_slice(&rgb);
                s.lidar_range_m.data[i] = if i % 3 == 0 { lidar } else { 0.0 };
                s.label_range_m.data[i] = if rigid { 0.0 } else { support };
                s.label_variance_m2.data[i] = if rigid { f32::NAN } else { 0.01 };
                s.seg_label.as_mut().unwrap().data[i] = if rigid { 0 } else { 1 };
                s.gt_range_m.as_mut().unwrap().data[i] = if rigid { 1.2 } else { support };
            }
        }
        let file = format!("{k:04}.safetensors");
        write_sample(&dir.join(&file), &s).unwrap();
        entries.push(SampleEntry {
            file,
            stamp_ns: s.stamp.0,
            has_seg_label: true,
            has_ground_truth: true,
            label_coverage: 0.9,
        });
    }
    Manifest {
        format: MANIFEST_FORMAT.into(),
        recording: "synthetic".into(),
        environment: "meadow".into(),
        image_size: [88, 64],
        samples: entries,
        parameters: serde_json::Value::Null,
    }
    .write(dir)
    .unwrap();
}

fn quick(steps: usize) -> SpfConfig {
    let mut c = Preset::Quick.config();
    c.train.steps = steps;
    c.train.validate_every = 10;
    c.train.checkpoint_every = 3;
    c
}

fn run(
    dir: &Path,
    data: &Path,
    cfg: &SpfConfig,
    resume: bool,
    stop_after: Option<usize>,
) -> spf_net::train::TrainSummary {
    let r = TrainRun {
        config: cfg.clone(),
        datasets: vec![data.to_owned()],
        out_dir: dir.to_owned(),
        resume,
        weights: None,
        stop_after,
        init_from: None,
        zero_rgb_stem: false,
        teachers: Vec::new(),
    };
    train(&r, &Device::Cpu, &mut |_| {}).unwrap()
}

fn weights(dir: &Path) -> Vec<(String, Vec<f32>)> {
    let (t, _) = checkpoint::load(&dir.join("model.safetensors"), &Device::Cpu).unwrap();
    let mut v: Vec<(String, Vec<f32>)> = t
        .into_iter()
        .map(|(k, t)| (k, t.flatten_all().unwrap().to_vec1().unwrap()))
        .collect();
    v.sort_by(|a, b| a.0.cmp(&b.0));
    v
}

#[test]
fn loss_falls_and_the_model_loads_back() {
    let tmp = tempfile::tempdir().unwrap();
    let data: PathBuf = tmp.path().join("data");
    write_dataset(&data, 10);
    let mut cfg = quick(40);
    // Validate at every step (one 64×88 frame: cheap), so that the best step is a real choice.
    cfg.train.validate_every = 1;
    let dir = tmp.path().join("m");
    let best_path = dir.join("best.safetensors");
    let mut losses = Vec::new();
    // After every step best.safetensors holds the step of the lowest validation RMSE so far
    // (the first of equal ones), and none before a validation had pixels to score (the paper's
    // filter keeps predictions in (0, 5] m; the untrained range head starts near 0 m).
    let mut best_so_far: Option<(f64, usize)> = None;
    let mut kept = 0;
    let r = TrainRun {
        config: cfg.clone(),
        datasets: vec![data.clone()],
        out_dir: dir.clone(),
        resume: false,
        weights: None,
        stop_after: None,
        init_from: None,
        zero_rgb_stem: false,
        teachers: Vec::new(),
    };
    let s = train(&r, &Device::Cpu, &mut |l| {
        losses.push(l.loss);
        if let Some(rmse) = l.validation.as_ref().and_then(|v| v.rmse_m) {
            if best_so_far.is_none_or(|(b, _)| rmse < b) {
                best_so_far = Some((rmse, l.step));
            } else {
                kept += 1;
            }
        }
        match best_so_far {
            None => assert!(!best_path.exists(), "step {}", l.step),
            Some((rmse, step)) => {
                let (_, meta) = checkpoint::load(&best_path, &Device::Cpu).unwrap();
                assert_eq!(meta["step"], step.to_string(), "after step {}", l.step);
                assert_eq!(meta["val_rmse_m"], rmse.to_string());
            }
        }
    })
    .unwrap();
    assert_eq!(s.steps, 40);
    let head: f64 = losses[..5].iter().sum::<f64>() / 5.0;
    let tail: f64 = losses[35..].iter().sum::<f64>() / 5.0;
    assert!(tail < 0.7 * head, "loss {head} → {tail}");
    // 10 frames, validation fraction 0.1 → every 10th (index 5) held out.
    assert_eq!(s.frames, [9, 1]);
    let log = std::fs::read_to_string(dir.join("train_log.csv")).unwrap();
    assert_eq!(log.lines().count(), 41);
    let m = checkpoint::load_model(&dir, Weights::Last, &Device::Cpu).unwrap();
    assert_eq!(m.step, 40);
    assert_eq!(m.weights_path, dir.join("model.safetensors"));

    // Validations worse than an earlier one left best.safetensors alone.
    assert!(kept > 0, "the validation RMSE fell at every step");
    let (best_rmse, best_step) = best_so_far.expect("a validation with pixels");
    assert_eq!(s.best, Some((best_rmse, best_step)));
    let b = checkpoint::load_model(&dir, Weights::Best, &Device::Cpu).unwrap();
    assert_eq!(b.weights_path, best_path);
    assert_eq!(b.step, best_step);
    // It holds the weights of its step: those of model.safetensors exactly when that is 40.
    let head_out = |path: &Path| {
        let (t, _) = checkpoint::load(path, &Device::Cpu).unwrap();
        let w = t["decoder.head_out.weight"].flatten_all().unwrap();
        w.to_vec1::<f32>().unwrap()
    };
    let same = head_out(&best_path) == head_out(&dir.join("model.safetensors"));
    assert_eq!(same, best_step == 40, "best step {best_step}");
    // A broken best.safetensors is an error, not a silent fall-back to model.safetensors …
    std::fs::write(&best_path, b"not safetensors").unwrap();
    assert!(checkpoint::load_model(&dir, Weights::Best, &Device::Cpu).is_err());
    // … which Best loads only when there is no best.safetensors (a run without validation).
    std::fs::remove_file(&best_path).unwrap();
    let fallback = checkpoint::load_model(&dir, Weights::Best, &Device::Cpu).unwrap();
    assert_eq!(fallback.weights_path, dir.join("model.safetensors"));
    assert_eq!(fallback.step, 40);
}

#[test]
fn a_resumed_run_equals_an_uninterrupted_one() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    write_dataset(&data, 6);
    let cfg = quick(6);
    let a = tmp.path().join("a");
    run(&a, &data, &cfg, false, None);
    let b = tmp.path().join("b");
    // "Killed" after step 3 (the checkpoint interval), then resumed.
    run(&b, &data, &cfg, false, Some(3));
    assert!(!b.join("model.safetensors").exists());
    run(&b, &data, &cfg, true, None);
    assert_eq!(weights(&a), weights(&b));
    // And a different seed trains different weights.
    let mut other = cfg.clone();
    other.train.seed = 1;
    let c = tmp.path().join("c");
    run(&c, &data, &other, false, None);
    assert_ne!(weights(&a), weights(&c));
}

/// With the weight average on (`train.weight_average_decay`), `model.safetensors` holds the
/// average, not the last step's weights, and a killed run restores the average from its
/// checkpoint: resumed and uninterrupted runs end bit-identical.
#[test]
fn the_weight_average_is_saved_and_resumed() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    write_dataset(&data, 6);
    let plain = quick(6);
    let mut cfg = plain.clone();
    cfg.train.weight_average_decay = 0.9;
    let a = tmp.path().join("a");
    run(&a, &data, &cfg, false, None);
    let b = tmp.path().join("b");
    run(&b, &data, &cfg, false, Some(3));
    let (ckpt, _) = checkpoint::load(&b.join("checkpoint.safetensors"), &Device::Cpu).unwrap();
    assert!(ckpt.contains_key("decoder.head_out.weight.weight_average"));
    run(&b, &data, &cfg, true, None);
    assert_eq!(weights(&a), weights(&b));
    // The same training without the average ends at other weights (its last step's): the
    // optimiser's path is the same, only what is saved differs.
    let c = tmp.path().join("c");
    run(&c, &data, &plain, false, None);
    assert_ne!(weights(&a), weights(&c));
    let (last, _) = checkpoint::load(&a.join("checkpoint.safetensors"), &Device::Cpu).unwrap();
    let (saved_c, _) = checkpoint::load(&c.join("model.safetensors"), &Device::Cpu).unwrap();
    let v = |t: &candle_core::Tensor| t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    let name = "decoder.head_out.weight";
    assert_eq!(v(&last[name]), v(&saved_c[name]));
}

/// `init_from` starts every variable from the file: with a learning rate too small to move
/// them (1e-20, weight decay included), a one-step fine-tune of a trained model saves that
/// model's weights (the batch norms' running statistics aside, which the step updates), where
/// a run from scratch does not; `zero_rgb_stem` zeroes the stem's RGB filters and nothing
/// else; a file of another architecture is refused, naming it.
#[test]
fn init_from_starts_from_the_given_weights() {
    let tmp = tempfile::tempdir().unwrap();
    let data: PathBuf = tmp.path().join("data");
    write_dataset(&data, 6);
    let a = tmp.path().join("a");
    run(&a, &data, &quick(8), false, None);
    let mut still = quick(1);
    still.train.max_lr = 1e-20;
    let fine_tune = |dir: &Path, cfg: &SpfConfig, from: Option<PathBuf>, zero: bool| {
        train(
            &TrainRun {
                config: cfg.clone(),
                datasets: vec![data.clone()],
                out_dir: dir.to_owned(),
                resume: false,
                weights: None,
                stop_after: None,
                init_from: from,
                zero_rgb_stem: zero,
                teachers: Vec::new(),
            },
            &Device::Cpu,
            &mut |_| {},
        )
    };
    let from = Some(a.join("model.safetensors"));
    let b = tmp.path().join("b");
    fine_tune(&b, &still, from.clone(), false).unwrap();
    let scratch = tmp.path().join("scratch");
    fine_tune(&scratch, &still, None, false).unwrap();
    let trained = weights(&a);
    let max_diff = |dir: &Path| -> f32 {
        weights(dir)
            .iter()
            .zip(&trained)
            .filter(|((k, _), _)| !k.contains("running_"))
            .flat_map(|((_, x), (_, y))| x.iter().zip(y).map(|(p, q)| (p - q).abs()))
            .fold(0.0, f32::max)
    };
    assert!(max_diff(&b) < 1e-6, "fine-tune moved by {}", max_diff(&b));
    assert!(
        max_diff(&scratch) > 1e-2,
        "from scratch: {}",
        max_diff(&scratch)
    );
    // The RGB stem zeroed: the plain encoder's first filters [8, 4, 3, 3] keep their LiDAR
    // input slice and lose their R, G, B ones; every other variable as loaded.
    let z = tmp.path().join("z");
    fine_tune(&z, &still, from.clone(), true).unwrap();
    let stem = "encoder.stages.0.0.conv.weight";
    let get = |w: &[(String, Vec<f32>)]| w.iter().find(|(k, _)| k == stem).unwrap().1.clone();
    let (zw, aw) = (get(&weights(&z)), get(&trained));
    assert_eq!(zw.len(), 8 * 4 * 9);
    for (k, (p, q)) in zw.iter().zip(&aw).enumerate() {
        if (k / 9) % 4 < 3 {
            assert!(p.abs() < 1e-12, "RGB filter {k}: {p}");
        } else {
            assert!((p - q).abs() < 1e-6, "LiDAR filter {k}: {p} vs {q}");
        }
    }
    assert!(
        aw.iter()
            .enumerate()
            .any(|(k, q)| (k / 9) % 4 < 3 && q.abs() > 1e-3)
    );
    // Another architecture: refused with the file named.
    let mut wider = still.clone();
    wider.model.head_width += 4;
    let err = fine_tune(&tmp.path().join("c"), &wider, from, false).unwrap_err();
    assert!(err.to_string().contains("model.safetensors"), "{err}");
}

/// Distillation (`train.distill_weight`, `TrainRun::teachers`): the step's loss gains λ·L_kd
/// beside L_seg + w·L_de (0 without it), the mask's μ·L_kd,seg likewise; a weight without a
/// teacher is a configuration error;
/// under modality dropout an only-rgb teacher sits out the samples whose camera is blanked.
#[test]
fn distillation_adds_its_term_needs_teachers_and_skips_blinded_ones() {
    let tmp = tempfile::tempdir().unwrap();
    let data: PathBuf = tmp.path().join("data");
    write_dataset(&data, 6);
    let teacher = tmp.path().join("teacher");
    run(&teacher, &data, &quick(8), false, None);
    let first_step = |dir: &str, cfg: &SpfConfig, teachers: Vec<PathBuf>| {
        let mut logs = Vec::new();
        let r = train(
            &TrainRun {
                config: cfg.clone(),
                datasets: vec![data.clone()],
                out_dir: tmp.path().join(dir),
                resume: false,
                weights: None,
                stop_after: None,
                init_from: None,
                zero_rgb_stem: false,
                teachers,
            },
            &Device::Cpu,
            &mut |l| logs.push(l.clone()),
        );
        r.map(|_| logs.remove(0))
    };
    let mut cfg = quick(1);
    cfg.train.modality_dropout = [0.0, 0.0];
    // The loss beyond L_seg + w·L_de.
    let extra = |l: &spf_net::train::StepLog, w: f64| l.loss - (l.loss_seg + w * l.loss_range);
    let w = cfg.train.range_loss_weight;
    let plain = first_step("plain", &cfg, vec![teacher.clone()]).unwrap();
    assert!(extra(&plain, w).abs() < 1e-4, "{plain:?}");
    let mut kd = cfg.clone();
    kd.train.distill_weight = 100.0;
    let distilled = first_step("kd", &kd, vec![teacher.clone(), teacher.clone()]).unwrap();
    assert!(extra(&distilled, w) > 1e-3, "{distilled:?}");
    // The same batch and initial weights: only the distillation term differs.
    assert!((distilled.loss_seg - plain.loss_seg).abs() < 1e-6);
    assert!((distilled.loss_range - plain.loss_range).abs() < 1e-6);
    let err = first_step("none", &kd, Vec::new()).unwrap_err().to_string();
    assert!(err.contains("distill_weight"), "{err}");
    // The mask's distillation alone: its own term (a cross-entropy, > 0), the same L_seg, L_de.
    let mut seg = cfg.clone();
    seg.train.distill_seg_weight = 1.0;
    let mask_kd = first_step("seg", &seg, vec![teacher.clone()]).unwrap();
    assert!(extra(&mask_kd, w) > 1e-3, "{mask_kd:?}");
    assert!((mask_kd.loss_seg - plain.loss_seg).abs() < 1e-6);
    let err = first_step("seg_none", &seg, Vec::new())
        .unwrap_err()
        .to_string();
    assert!(err.contains("distill_weight"), "{err}");
    seg.train.distill_seg_weight = -1.0;
    let err = seg.validate().unwrap_err().to_string();
    assert!(err.contains("distill_seg_weight"), "{err}");
    // Every camera blanked: an only-rgb teacher sees nothing (no term), the fused teacher and
    // an only-lidar one still teach.
    let mut blind = kd.clone();
    blind.train.modality_dropout = [1.0, 0.0];
    blind.validate().unwrap();
    let teacher_of = |ablation: Ablation| {
        let dir = tmp.path().join(format!("teacher_{ablation:?}"));
        let mut c = quick(8);
        c.train.ablation = ablation;
        run(&dir, &data, &c, false, None);
        dir
    };
    let (rgb, lidar) = (
        teacher_of(Ablation::OnlyRgb),
        teacher_of(Ablation::OnlyLidar),
    );
    let only_rgb = first_step("blind_rgb", &blind, vec![rgb.clone()]).unwrap();
    assert!(extra(&only_rgb, w).abs() < 1e-4, "{only_rgb:?}");
    let both = first_step("blind_both", &blind, vec![rgb, lidar.clone()]).unwrap();
    let only_lidar = first_step("blind_lidar", &blind, vec![lidar]).unwrap();
    assert!(extra(&only_lidar, w) > 1e-3, "{only_lidar:?}");
    // The blinded teacher is left out, not averaged in as a zero.
    assert!(
        (extra(&both, w) - extra(&only_lidar, w)).abs() < 1e-4,
        "{both:?}"
    );
    let fused = first_step("blind_fused", &blind, vec![teacher.clone()]).unwrap();
    assert!(extra(&fused, w) > 1e-3, "{fused:?}");
}
