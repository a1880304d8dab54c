//! `spf train` and `spf eval` end to end through the real binary, on a tiny simulated meadow
//! (96 × 72 px camera, 360-column LiDAR, 3 s at 10 Hz → `spf labels` at 2 Hz: 7 samples with
//! ground truth, segmentation labels once a second), with the `quick` preset (64 × 88 frames;
//! the 72 × 96 samples are resampled by `spf_net::data`) and a few steps.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

use spf_cli::labels::{LabelsConfig, SegSource, run_labels};
use spf_net::Device;
use spf_net::checkpoint;
use spf_net::config::Preset;
use spf_net::train::{TrainRun, train};

/// `spf labels` on a 3 s recording at its default 2 Hz: samples at 0, 0.5, …, 3 s.
const SAMPLES: usize = 7;

/// The dataset, made once for all tests of this file (its temporary folder holds everything
/// the tests write).
fn dataset() -> &'static Path {
    static DIR: OnceLock<(tempfile::TempDir, PathBuf)> = OnceLock::new();
    &DIR.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let rec = dir.path().join("meadow.mcap");
        common::record_tiny_meadow(3, 3.0, &rec);
        let ds = dir.path().join("ds");
        let lc = LabelsConfig {
            seg_label_every_s: 1.0,
            ..Default::default()
        };
        let report = run_labels(
            &rec,
            &ds,
            &lc,
            &Default::default(),
            "meadow",
            &SegSource::GroundTruth,
            None,
        )
        .unwrap();
        assert_eq!(report.samples, SAMPLES);
        (dir, ds)
    })
    .1
}

/// A fresh path next to the dataset.
fn scratch(name: &str) -> PathBuf {
    dataset().with_file_name(name)
}

fn spf(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_spf"))
        .args(args)
        // Plain error reports (no anyhow backtraces from the test runner's environment).
        .env_remove("RUST_BACKTRACE")
        .env_remove("RUST_LIB_BACKTRACE")
        .output()
        .expect("running spf")
}

fn ok(args: &[&str]) -> String {
    let out = spf(args);
    assert!(
        out.status.success(),
        "spf {args:?}: {}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

/// `spf ARGS` fails; its stderr.
fn fails(args: &[&str]) -> String {
    let out = spf(args);
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!out.status.success(), "spf {args:?} succeeded: {err}");
    // An error report, not a panic.
    assert!(!err.contains("panicked"), "spf {args:?}: {err}");
    err
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Steps trained by [`models`].
const STEPS: usize = 3;

/// `spf train DS --out M --preset quick --steps 3 --seeds 2 --quiet`, once; M and its stdout.
fn models() -> &'static (PathBuf, String) {
    static M: OnceLock<(PathBuf, String)> = OnceLock::new();
    M.get_or_init(|| {
        let m = scratch("models");
        let steps = STEPS.to_string();
        let stdout = ok(&[
            "train",
            s(dataset()),
            "--out",
            s(&m),
            "--preset",
            "quick",
            "--steps",
            &steps,
            "--seeds",
            "2",
            "--quiet",
        ]);
        (m, stdout)
    })
}

/// Every tensor of a safetensors file, sorted by name.
fn tensors(path: &Path) -> Vec<(String, Vec<f32>)> {
    let (t, _) = checkpoint::load(path, &Device::Cpu).unwrap();
    let mut v: Vec<(String, Vec<f32>)> = t
        .into_iter()
        .map(|(k, t)| (k, t.flatten_all().unwrap().to_vec1().unwrap()))
        .collect();
    v.sort_by(|a, b| a.0.cmp(&b.0));
    v
}

/// The `step` metadata of a safetensors file.
fn step_of(path: &Path) -> usize {
    let (_, m) = checkpoint::load(path, &Device::Cpu).unwrap();
    m["step"].parse().unwrap()
}

/// The first column of each data row of `train_log.csv`.
fn logged_steps(dir: &Path) -> Vec<usize> {
    let log = std::fs::read_to_string(dir.join("train_log.csv")).unwrap();
    let mut lines = log.lines();
    // spf-net/src/train.rs `csv_header`.
    assert!(lines.next().unwrap().starts_with("step,loss,"), "{log}");
    lines
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect()
}

#[test]
fn train_writes_one_model_folder_per_seed() {
    let (m, stdout) = models();
    for seed in 0..2u64 {
        let dir = m.join(format!("seed_{seed}"));
        // The model folder of spf-net/src/checkpoint.rs's module doc.
        for f in [
            "config.json",
            "model.safetensors",
            "checkpoint.safetensors",
            "train_log.csv",
            "summary.json",
        ] {
            assert!(dir.join(f).is_file(), "{} missing", dir.join(f).display());
        }
        assert_eq!(logged_steps(&dir), [1, 2, 3]);
        for f in ["checkpoint.safetensors", "model.safetensors"] {
            assert_eq!(step_of(&dir.join(f)), STEPS, "{f}");
        }
        let cfg = checkpoint::read_config(&dir).unwrap();
        assert_eq!(cfg.train.seed, seed);
        assert_eq!(cfg.train.steps, STEPS);
        // The quick preset's frame size (spf-net/src/config.rs).
        assert_eq!(cfg.model.image_size, [64, 88]);
        let summary: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap())
                .unwrap();
        assert_eq!(summary["steps"], STEPS);
        // `spf_net::data::split` with the default validation fraction 0.1: every 10th frame
        // from index 5 on, here just one.
        assert_eq!(summary["frames"], serde_json::json!([SAMPLES - 1, 1]));
        // The quick preset validates every 100 steps and at the last: here only at step 3.
        // best.safetensors is written when that validation scored pixels (spf-net counts only
        // predictions within (0, 5] m, which 3 steps need not make), and then holds step 3.
        let best = dir.join("best.safetensors");
        assert_eq!(best.exists(), !summary["best"].is_null(), "{summary}");
        if best.exists() {
            assert_eq!(step_of(&best), STEPS);
            assert_eq!(summary["best"][1], STEPS);
        }
        // One report line per seed (cmd/train.rs).
        assert!(
            stdout.contains(&format!("{}: {STEPS} steps", dir.display())),
            "{stdout}"
        );
    }
    // Seeds 0 and 1 start from different random weights, so they end with different ones.
    let w0 = tensors(&m.join("seed_0/model.safetensors"));
    let w1 = tensors(&m.join("seed_1/model.safetensors"));
    assert_eq!(
        w0.iter().map(|t| &t.0).collect::<Vec<_>>(),
        w1.iter().map(|t| &t.0).collect::<Vec<_>>()
    );
    assert_ne!(w0, w1);
}

#[test]
fn resume_continues_a_killed_run_to_the_same_weights() {
    let data = dataset();
    // The uninterrupted run: 5 steps, seed 0 (one seed: the folder is --out itself).
    let whole = scratch("whole");
    ok(&[
        "train",
        s(data),
        "--out",
        s(&whole),
        "--preset",
        "quick",
        "--steps",
        "5",
        "--quiet",
    ]);
    assert_eq!(logged_steps(&whole), [1, 2, 3, 4, 5]);

    // The same run killed after step 3: the CLI cannot stop a run early, so the library's
    // `stop_after` (what the CLI runs: the quick preset with --steps 5 and seed 0) makes it.
    let killed = scratch("killed");
    let mut cfg = Preset::Quick.config();
    cfg.train.steps = 5;
    let run = TrainRun {
        config: cfg,
        datasets: vec![data.to_owned()],
        out_dir: killed.clone(),
        resume: false,
        weights: None,
        stop_after: Some(3),
        init_from: None,
        zero_rgb_stem: false,
        teachers: Vec::new(),
    };
    train(&run, &Device::Cpu, &mut |_| {}).unwrap();
    assert_eq!(step_of(&killed.join("checkpoint.safetensors")), 3);
    assert!(!killed.join("model.safetensors").exists());

    // A --steps that differs from the run's 5 is refused, not silently ignored (the run's
    // config.json holds its schedule); nothing is trained.
    let err = fails(&[
        "train",
        s(data),
        "--out",
        s(&killed),
        "--steps",
        "9",
        "--resume",
    ]);
    assert!(err.contains("--steps 9") && err.contains('5'), "{err}");
    assert_eq!(step_of(&killed.join("checkpoint.safetensors")), 3);

    let stdout = ok(&[
        "train",
        s(data),
        "--out",
        s(&killed),
        "--steps",
        "5",
        "--resume",
        "--quiet",
    ]);
    assert!(stdout.contains(": 5 steps"), "{stdout}");
    // Steps 4 and 5 appended to the killed run's 1–3.
    assert_eq!(logged_steps(&killed), [1, 2, 3, 4, 5]);
    assert_eq!(step_of(&killed.join("checkpoint.safetensors")), 5);
    assert_eq!(step_of(&killed.join("model.safetensors")), 5);
    // Batches and augmentation derive from (seed, step) and the checkpoint holds the AdamW
    // moments (spf-net/src/train.rs): bit-identical to the uninterrupted run.
    assert_eq!(
        tensors(&killed.join("model.safetensors")),
        tensors(&whole.join("model.safetensors"))
    );
    let best = whole.join("best.safetensors");
    assert_eq!(killed.join("best.safetensors").exists(), best.exists());
    if best.exists() {
        assert_eq!(tensors(&killed.join("best.safetensors")), tensors(&best));
    }

    // Resuming the finished run trains nothing and keeps its log.
    ok(&["train", s(data), "--out", s(&killed), "--resume", "--quiet"]);
    assert_eq!(logged_steps(&killed), [1, 2, 3, 4, 5]);
    assert_eq!(
        tensors(&killed.join("model.safetensors")),
        tensors(&whole.join("model.safetensors"))
    );
}

#[test]
fn bad_arguments_are_clear_errors() {
    let data = dataset();
    let out = scratch("bad");
    let quick = |extra: &[&str]| {
        let mut a = vec!["train", s(data), "--out", s(&out), "--preset", "quick"];
        a.extend_from_slice(extra);
        fails(&a)
    };

    let err = quick(&["--ablation", "only-radar"]);
    assert!(
        err.contains("only-radar") && err.contains("ablation"),
        "{err}"
    );
    // Rejected before anything is written.
    assert!(!out.exists());

    let err = fails(&["train", s(data), "--out", s(&out), "--preset", "huge"]);
    assert!(err.contains("huge"), "{err}");

    let err = quick(&["--seeds", "0"]);
    assert!(err.contains("--seeds"), "{err}");

    // A teacher without a distillation weight; a teacher folder without a model, named.
    let err = quick(&["--teacher", s(&out)]);
    assert!(
        err.contains("--teacher") && err.contains("--distill-weight"),
        "{err}"
    );
    assert!(!out.exists());
    let no_model = scratch("no_teacher_model");
    let err = quick(&["--teacher", s(&no_model), "--distill-weight", "1"]);
    assert!(err.contains(s(&no_model)), "{err}");
    assert!(!out.exists());

    let missing = scratch("no_such_dataset");
    let err = fails(&["train", s(&missing), "--out", s(&out), "--preset", "quick"]);
    assert!(err.contains(s(&missing)), "{err}");

    // Resuming where nothing was trained names the folder's missing config.json.
    let fresh = scratch("fresh");
    let err = fails(&["train", s(data), "--out", s(&fresh), "--resume"]);
    assert!(err.contains("config.json"), "{err}");

    // Eval of a folder without a model, and of a missing dataset.
    let err = fails(&["eval", s(data), s(data)]);
    assert!(err.contains("no model"), "{err}");
    let (m, _) = models();
    let err = fails(&["eval", s(m), s(&missing)]);
    assert!(err.contains(s(&missing)), "{err}");
}

/// Without the `cuda` feature (spf-cli/Cargo.toml) `--device cuda` says how to get it.
#[cfg(not(feature = "cuda"))]
#[test]
fn cuda_without_the_feature_is_a_clear_error() {
    let data = dataset();
    let out = scratch("cuda");
    for dev in ["cuda", "cuda:1"] {
        let err = fails(&[
            "train",
            s(data),
            "--out",
            s(&out),
            "--preset",
            "quick",
            "--device",
            dev,
        ]);
        assert!(err.contains("--features cuda"), "{err}");
        let err = fails(&["eval", s(&out), s(data), "--device", dev]);
        assert!(err.contains("--features cuda"), "{err}");
    }
    let err = fails(&["train", s(data), "--out", s(&out), "--device", "tpu"]);
    assert!(err.contains("tpu"), "{err}");
}

/// A finite JSON number.
fn num(v: &serde_json::Value, what: &str) -> f64 {
    let x = v
        .as_f64()
        .unwrap_or_else(|| panic!("{what} is not a number: {v}"));
    assert!(x.is_finite(), "{what} = {x}");
    x
}

#[test]
fn eval_writes_tables_json_and_box_plots() {
    let (m, _) = models();
    let data = dataset();
    let e = scratch("eval");
    let stdout = ok(&["eval", s(m), s(data), "--json", "--out", s(&e)]);
    let js: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    // The same report in the output folder.
    let file: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(e.join("eval.json")).unwrap()).unwrap();
    assert_eq!(js, file);

    // The documented keys, as finite numbers; mean and std over the 2 seeds.
    for protocol in ["label", "gt", "gt_label"] {
        for out in ["raw", "model", "fused"] {
            let v = &js[protocol][out];
            for k in ["rmse_m", "rel", "rmse_m_std", "rel_std"] {
                num(&v[k], &format!("{protocol}.{out}.{k}"));
            }
        }
        // The raw LiDAR is the same for both seeds: zero spread.
        assert_eq!(num(&js[protocol]["raw"]["rmse_m_std"], "raw std"), 0.0);
    }
    let miou = num(&js["miou"], "miou");
    assert!((0.0..=100.0).contains(&miou), "{miou}");
    num(&js["miou_std"], "miou_std");
    let pixels = js["pixels"].as_u64().unwrap();
    assert!(pixels > 0);
    assert_eq!(js["frames"], SAMPLES);
    assert_eq!(js["models"].as_array().unwrap().len(), 2);
    // One environment: All pools only the meadow, so the top level (All) equals its row.
    let envs = js["environments"].as_object().unwrap();
    assert_eq!(envs.keys().collect::<Vec<_>>(), ["All", "meadow"]);
    assert_eq!(envs["meadow"]["label"], js["label"]);
    assert_eq!(envs["meadow"]["gt"], js["gt"]);
    assert_eq!(envs["meadow"]["gt_label"], js["gt_label"]);

    // The raw numbers recomputed here from the frames at the model's size under the
    // documented protocols (spf-cli/src/eval.rs: label ≤ 5 m, variance ≤ 0.03 m², LiDAR
    // return ≤ 5 m; gt: true class support, true range ≤ 5 m; gt on label pixels: both).
    let frames = spf_net::data::load_frames(&[data.to_owned()], [64, 88]).unwrap();
    let (mut label_sq, mut label_n, mut gt_sq, mut gt_n) = (0.0f64, 0u64, 0.0f64, 0u64);
    let (mut gl_sq, mut gl_n) = (0.0f64, 0u64);
    for f in &frames {
        let (gr, gc) = (f.gt_range_m.as_ref().unwrap(), f.gt_class.as_ref().unwrap());
        for (i, &x) in f.lidar_range_m.iter().enumerate() {
            if !(x > 0.0 && x <= 5.0) {
                continue;
            }
            let (y, v) = (f.label_range_m[i], f.label_variance_m2[i]);
            let on_label = y > 0.0 && y <= 5.0 && v <= 0.03;
            let on_truth = gc[i] == 1 && gr[i] > 0.0 && gr[i] <= 5.0;
            if on_label {
                label_sq += (x as f64 - y as f64).powi(2);
                label_n += 1;
            }
            if on_truth {
                gt_sq += (x as f64 - gr[i] as f64).powi(2);
                gt_n += 1;
            }
            if on_label && on_truth {
                gl_sq += (x as f64 - gr[i] as f64).powi(2);
                gl_n += 1;
            }
        }
    }
    assert_eq!(pixels, label_n);
    assert_eq!(js["gt"]["raw"]["pixels"].as_u64().unwrap(), gt_n);
    assert_eq!(js["gt_label"]["raw"]["pixels"].as_u64().unwrap(), gl_n);
    // A subset of both (the label pixels that are true support), and not empty here.
    assert!(
        gl_n > 0 && gl_n <= label_n.min(gt_n),
        "{gl_n} {label_n} {gt_n}"
    );
    for (got, want) in [
        (
            &js["label"]["raw"]["rmse_m"],
            (label_sq / label_n as f64).sqrt(),
        ),
        (&js["gt"]["raw"]["rmse_m"], (gt_sq / gt_n as f64).sqrt()),
        (
            &js["gt_label"]["raw"]["rmse_m"],
            (gl_sq / gl_n as f64).sqrt(),
        ),
    ] {
        let got = num(got, "raw rmse");
        assert!((got - want).abs() < 1e-9 * want, "{got} vs {want}");
    }

    // The box plot of the meadow: a PNG of box_plot's 520 × 260 px.
    let png = image::open(e.join("error_vs_distance_meadow.png")).unwrap();
    assert_eq!((png.width(), png.height()), (520, 260));

    // The Markdown tables: meadow and All rows, mean ± std over the 2 seeds.
    let md = std::fs::read_to_string(e.join("eval.md")).unwrap();
    assert!(md.contains("2 seed(s), mean ± std"), "{md}");
    let raw = num(&js["label"]["raw"]["rmse_m"], "raw rmse");
    let model = &js["label"]["model"];
    for env in ["meadow", "All"] {
        // The first table (against the labels): pixels, raw RMSE ± its zero std, …, model
        // RMSE ± std, at 3 decimals (eval.rs `fmt`).
        let row = format!(
            "| {env} | {pixels} | {raw:.3} ± 0.000 | {:.3} ± {:.3} | {:.3} ± {:.3} |",
            num(&js["label"]["raw"]["rel"], "rel"),
            js["label"]["raw"]["rel_std"].as_f64().unwrap(),
            num(&model["rmse_m"], "model rmse"),
            num(&model["rmse_m_std"], "model std"),
        );
        assert!(md.contains(&row), "{row} not in\n{md}");
        // And a row in each of the other three tables (ground truth, ground truth on the
        // label pixels, mIoU).
        assert_eq!(md.matches(&format!("| {env} | ")).count(), 4, "{md}");
    }
    // Without --json, eval prints the Markdown.
    let printed = ok(&["eval", s(m), s(data)]);
    assert_eq!(printed, md);
}

#[test]
fn camera_failure_blanks_the_rgb_input_and_nothing_else() {
    let (m, _) = models();
    let data = dataset();
    let eval = |model: &Path, extra: &[&str]| -> serde_json::Value {
        let mut args = vec!["eval", s(model), s(data), "--json"];
        args.extend_from_slice(extra);
        serde_json::from_str(&ok(&args)).unwrap()
    };
    let (seen, failed) = (eval(m, &[]), eval(m, &["--camera-failure"]));
    assert_eq!(seen["camera_failure"], false);
    assert_eq!(failed["camera_failure"], true);
    // The LiDAR input, the labels and the truth are the same: the same pixels, the same raw
    // LiDAR errors, under every protocol.
    for protocol in ["label", "gt", "gt_label"] {
        assert_eq!(seen[protocol]["raw"], failed[protocol]["raw"], "{protocol}");
    }
    // The fused model sees the camera: a black image changes its range channel.
    let rmse = |js: &serde_json::Value| num(&js["gt"]["model"]["rmse_m"], "model rmse");
    assert_ne!(rmse(&seen), rmse(&failed));
    // The only-lidar ablation never sees the camera: its scores are unchanged to the bit.
    let lidar = scratch("only-lidar");
    ok(&[
        "train",
        s(data),
        "--out",
        s(&lidar),
        "--preset",
        "quick",
        "--ablation",
        "only-lidar",
        "--steps",
        "2",
        "--quiet",
    ]);
    let (seen, failed) = (eval(&lidar, &[]), eval(&lidar, &["--camera-failure"]));
    for protocol in ["label", "gt", "gt_label"] {
        assert_eq!(seen[protocol], failed[protocol], "{protocol}");
    }
    assert_eq!(seen["miou"], failed["miou"]);
}

/// A reference-plane model (`RangeOutput::PlaneOffset`) fits its reference plane to the training
/// frames before its first step, stores it in `config.json`, and evaluates and filters with the
/// pixel rays of the camera: through `spf eval` and the online filter's network.
#[test]
fn reference_plane_model_fits_its_plane_and_runs_everywhere() {
    use spf_fuse::{NetInput, SupportNet};
    use spf_net::config::RangeOutput;
    let data = dataset();
    let dir = scratch("plane_offset");
    let mut cfg = Preset::Quick.config();
    cfg.model.range_output = RangeOutput::PlaneOffset;
    cfg.train.steps = 3;
    let run = TrainRun {
        config: cfg,
        datasets: vec![data.to_owned()],
        out_dir: dir.clone(),
        resume: false,
        weights: None,
        stop_after: None,
        init_from: None,
        zero_rgb_stem: false,
        teachers: Vec::new(),
    };
    train(&run, &Device::Cpu, &mut |_| {}).unwrap();
    let plane = checkpoint::read_config(&dir)
        .unwrap()
        .model
        .reference_plane
        .expect("the plane is in config.json");
    // The simulator's camera (spf-sim/src/camera.rs): 0.2 m above a base trotting 0.5 m above
    // the gentle meadow: ≈ 0.7 m above the labelled support surface.
    assert!(
        (plane.height_m - 0.7).abs() < 0.07,
        "height {}",
        plane.height_m
    );

    let stdout = ok(&["eval", s(&dir), s(data), "--json"]);
    let js: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    num(&js["gt"]["model"]["rmse_m"], "plane-ratio model RMSE");

    // The online filter's network, on a dataset sample at the recording's resolution.
    let mut net =
        spf_cli::net_support::SpfNetSupport::load(&dir, checkpoint::Weights::Last, Device::Cpu)
            .unwrap();
    let m = spf_dataset::Manifest::read(data).unwrap();
    let sample = spf_dataset::read_sample(&data.join(&m.samples[0].file)).unwrap();
    let out = net.infer(&NetInput {
        stamp: sample.stamp,
        rgb: &sample.rgb,
        lidar_range_m: &sample.lidar_range_m,
        camera_info: &sample.camera_info,
        down_camera: None,
    });
    // Without gravity a reference-plane model cannot run; with the sample's own it does.
    assert!(out.is_err());
    let down = sample.odom_from_camera.rotation.inverse() * nalgebra::Vector3::new(0.0, 0.0, -1.0);
    let out = net
        .infer(&NetInput {
            stamp: sample.stamp,
            rgb: &sample.rgb,
            lidar_range_m: &sample.lidar_range_m,
            camera_info: &sample.camera_info,
            down_camera: Some([down.x, down.y, down.z]),
        })
        .unwrap();
    assert_eq!(out.range_m.data.len(), sample.lidar_range_m.data.len());
    assert!(out.range_m.data.iter().all(|r| r.is_finite()));
}
