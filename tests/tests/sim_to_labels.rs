//! spf-sim → recorder (spf-io writer) → spf-io reader → spf labels (footholds, GP, ray casting)
//! → spf-dataset, on a tiny meadow recording, checked against the simulator's ground truth.

use spf_cli::labels::{FootSource, LabelsConfig, SegSource, run_labels};
use spf_cli::record::{RecordConfig, record};
use spf_sim::{SimConfig, Simulation, World, WorldDesc};

fn tiny_sim(seed: u64) -> Simulation {
    let desc = WorldDesc::load("meadow").unwrap();
    let world = World::build(&desc).unwrap();
    let mut cfg = SimConfig {
        seed,
        ..SimConfig::default()
    };
    cfg.camera.width = 96;
    cfg.camera.height = 72;
    cfg.lidar.columns = 360;
    Simulation::new(world, cfg).unwrap()
}

fn record_tiny(dir: &std::path::Path, name: &str, seed: u64) -> std::path::PathBuf {
    let path = dir.join(name);
    let rc = RecordConfig {
        seconds: 3.0,
        ..Default::default()
    };
    let report = record(&tiny_sim(seed), &rc, &path, |_| {}).unwrap();
    // 10 Hz camera and LiDAR over [0, 3] s inclusive; 400 Hz joint states.
    assert_eq!(
        (
            report.camera_frames,
            report.lidar_scans,
            report.joint_states
        ),
        (31, 31, 1201)
    );
    path
}

#[test]
fn simulated_recording_reads_back_and_yields_accurate_labels() {
    let dir = tempfile::tempdir().unwrap();
    let rec = record_tiny(dir.path(), "meadow.mcap", 3);

    // Every message of every topic decodes (typed where spf knows the type).
    let inspect = spf_io::inspect::inspect(&rec).unwrap();
    assert!(inspect.scan.complete);
    for t in &inspect.topics {
        assert_eq!(t.decoded, t.messages, "{}: {:?}", t.topic, t.errors);
    }
    for topic in [
        "/joint_states",
        "/tf",
        "/tf_static",
        "/lidar/points",
        "/camera/image/compressed",
        "/camera/camera_info",
        "/gt/range",
        "/gt/class",
        "/gt/support",
        "/gt/contact",
    ] {
        assert!(
            inspect.topics.iter().any(|t| t.topic == topic),
            "{topic} missing"
        );
    }

    let out = dir.path().join("ds");
    let cfg = LabelsConfig {
        seg_label_every_s: 1.0,
        ..Default::default()
    };
    let report = run_labels(
        &rec,
        &out,
        &cfg,
        &Default::default(),
        "meadow",
        &SegSource::GroundTruth,
        None,
    )
    .unwrap();
    // 2 Hz over 3 s: samples at 0, 0.5, …, 3.0 s.
    assert_eq!(report.samples, 7);
    // Issue 4 targets: foothold precision ≥ 0.98 and heights within 1 cm; labels within 5 cm.
    assert!(report.foothold_precision.unwrap() >= 0.98, "{report:?}");
    assert!(report.foothold_height_rmse_m.unwrap() < 0.01, "{report:?}");
    assert!(report.label_pixels > 0, "{report:?}");
    assert!(report.label_rmse_m.unwrap() < 0.05, "{report:?}");
    // The raw LiDAR sits in the grass, far above the support surface the labels find.
    assert!(
        report.raw_lidar_rmse_m.unwrap() > 3.0 * report.label_rmse_on_lidar_pixels_m.unwrap(),
        "{report:?}"
    );

    let manifest = spf_dataset::Manifest::read(&out).unwrap();
    assert_eq!(manifest.samples.len(), report.samples);
    assert_eq!(manifest.image_size, [96, 72]);
    // Segmentation labels on the first sample of every 1 s slot: t = 0, 1, 2, 3 s.
    assert_eq!(
        manifest.samples.iter().filter(|s| s.has_seg_label).count(),
        4
    );
    let sample = spf_dataset::read_sample(&out.join(&manifest.samples[3].file)).unwrap();
    assert_eq!((sample.rgb.width, sample.rgb.height), (96, 72));
    assert!(sample.gt_range_m.is_some() && sample.gt_class.is_some());
    assert!(sample.lidar_range_m.data.iter().any(|&r| r > 0.0));
    // A hand-labelled sample's segmentation label is the true class with the sky (255, no
    // surface) as "not support" (0), as the paper's binary hand labels: no ignored pixel.
    let first = spf_dataset::read_sample(&out.join(&manifest.samples[0].file)).unwrap();
    let (seg, class) = (
        first.seg_label.as_ref().unwrap(),
        first.gt_class.as_ref().unwrap(),
    );
    assert!(class.data.contains(&255), "the tiny camera sees sky");
    for (&s, &c) in seg.data.iter().zip(&class.data) {
        assert_eq!(s, if c == 255 { 0 } else { c });
    }

    // The recording's foot TF frames (foot-sphere centres) as the trajectory source give the
    // same footholds as leg kinematics: both describe the same feet (FK(IK) < 1 µm).
    let tf_cfg = LabelsConfig {
        foot_source: FootSource::TfFrames,
        ..cfg
    };
    let tf_report = run_labels(
        &rec,
        &dir.path().join("ds_tf"),
        &tf_cfg,
        &Default::default(),
        "meadow",
        &SegSource::None,
        None,
    )
    .unwrap();
    let rel =
        (tf_report.footholds as f64 - report.footholds as f64).abs() / report.footholds as f64;
    assert!(
        rel < 0.02,
        "{} vs {} footholds",
        tf_report.footholds,
        report.footholds
    );
    assert!(
        tf_report.foothold_height_rmse_m.unwrap() < 0.01,
        "{tf_report:?}"
    );
    assert!(
        (tf_report.label_rmse_m.unwrap() - report.label_rmse_m.unwrap()).abs() < 0.01,
        "{tf_report:?}"
    );
}

#[test]
fn same_seed_gives_a_byte_identical_recording() {
    let dir = tempfile::tempdir().unwrap();
    let a = std::fs::read(record_tiny(dir.path(), "a.mcap", 5)).unwrap();
    let b = std::fs::read(record_tiny(dir.path(), "b.mcap", 5)).unwrap();
    assert!(a == b, "recordings with the same seed differ");
}
