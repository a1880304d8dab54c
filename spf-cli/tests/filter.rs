//! `spf filter` on a tiny simulated meadow (96 × 72 px camera, 360-column LiDAR, 1.5 s at
//! 10 Hz: 16 camera frames), checked against the recording itself and its ground truth.

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use spf_cli::filter::{FilterConfig, Model, OutputFrame, run_filter};
use spf_fuse::PassThrough;
use spf_io::msg::PointCloud2Msg;
use spf_io::recording::RecordingOptions;
use spf_io::{IoError, McapFile, McapWriter, Recording, WriterOptions};
use spf_types::{GridMap, PointCloud, Stamp};

const FRAMES: usize = 16;

/// The recording, made once for all tests of this file.
fn recording() -> &'static Path {
    static DIR: OnceLock<(tempfile::TempDir, PathBuf)> = OnceLock::new();
    &DIR.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("meadow.mcap");
        let r = common::record_tiny_meadow(5, 1.5, &path);
        assert_eq!(r.camera_frames, FRAMES); // 10 Hz over [0, 1.5] s inclusive
        (dir, path)
    })
    .1
}

fn open(path: &Path) -> Recording {
    Recording::open(path, &RecordingOptions::default()).unwrap()
}

/// Every cloud of `topic`, by header stamp.
fn clouds(rec: &Recording, topic: &str) -> BTreeMap<i64, PointCloud> {
    let n = rec.topics[topic].1 as usize;
    let msgs: Vec<PointCloud2Msg> = rec.load(topic, &(0..n).collect::<Vec<_>>()).unwrap();
    msgs.iter()
        .map(|m| {
            let c = m.to_point_cloud().unwrap();
            (c.stamp.0, c)
        })
        .collect()
}

fn run(model: Model, frame: OutputFrame, name: &str) -> (PathBuf, spf_cli::filter::FilterReport) {
    let out = recording().with_file_name(name);
    let cfg = FilterConfig {
        frame,
        ..Default::default()
    };
    let report = run_filter(recording(), &out, model, &cfg, &Default::default()).unwrap();
    (out, report)
}

#[test]
fn passthrough_output_is_the_raw_cloud() {
    let (out, report) = run(
        Model::net(|| Ok(Box::new(PassThrough))),
        OutputFrame::Odom,
        "pass.mcap",
    );
    assert_eq!(report.frames, FRAMES);
    assert_eq!((report.points_moved, report.points_replaced), (0, 0));
    let rec = open(&out);
    let raw = clouds(&rec, "/lidar/points");
    let filtered = clouds(&rec, "/spf/points");
    assert_eq!(filtered.len(), FRAMES);
    let mut compared = 0;
    for (stamp, f) in &filtered {
        // Camera and LiDAR share their stamps in spf-sim, so each frame's cloud is the raw
        // cloud of the same stamp; moved into odom with the TF at its stamp.
        let r = &raw[stamp];
        let odom_from_lidar = rec.tf.lookup("odom", &r.frame_id, r.stamp).unwrap();
        let finite: Vec<_> = r
            .xyz
            .iter()
            .filter(|p| p.iter().all(|v| v.is_finite()))
            .collect();
        assert_eq!(f.frame_id, "odom");
        assert_eq!(f.xyz.len(), finite.len());
        for (p, q) in f.xyz.iter().zip(finite) {
            let q = odom_from_lidar * nalgebra::Point3::new(q[0] as f64, q[1] as f64, q[2] as f64);
            // The filter composes odom_from_cam · cam_from_lidar; in f64 that differs from
            // odom_from_lidar by ~1e-15 relative, and the result is rounded to f32
            // (ulp ≈ 1e-6 m at the ~10 m of the odom coordinates here).
            for k in 0..3 {
                assert!((p[k] as f64 - q[k]).abs() < 1e-5, "{p:?} vs {q:?}");
            }
            compared += 1;
        }
        let class = f.channel("class").unwrap();
        assert!(class.iter().all(|&c| c == 0.0 || c == 255.0));
    }
    assert!(compared > 10_000, "{compared}");
}

/// |z − support(x, y)| (m) of a point in odom, with the support surface of `/gt/support` at the
/// point's cell (None outside the map).
fn support_error(gt: &GridMap, q: &nalgebra::Point3<f64>) -> Option<f64> {
    let elev = gt.layer("elevation").unwrap();
    let (row, col) = gt.cell_of(q.x, q.y)?;
    let z = elev[row * gt.cols + col] as f64;
    z.is_finite().then(|| (q.z - z).abs())
}

#[test]
fn oracle_output_lies_on_the_true_support_surface() {
    let (out, report) = run(Model::OracleGroundTruth, OutputFrame::Camera, "oracle.mcap");
    assert_eq!(report.frames, FRAMES);
    assert!(report.points_moved > 1000, "{report:?}");
    // The oracle's ranges are the truth: zero error on the evaluated pixels, where the raw
    // LiDAR (grass tops) is off by decimetres.
    let e = report.range_errors.clone().unwrap();
    assert!(e.support_pixels > 1000, "{e:?}");
    assert!(e.filtered_support_rmse_m < 1e-6, "{e:?}");
    assert!(e.raw_support_rmse_m > 0.1, "{e:?}");

    // In 3-D: each moved (class 1) point against the raw LiDAR point of its pixel, which lies
    // on the same pixel ray at the `raw_range` the point carries.
    let rec = open(&out);
    let gt: GridMap = rec.load("/gt/support", &[0]).unwrap().pop().unwrap();
    let (mut s_fil, mut s_raw, mut n) = (0.0, 0.0, 0usize);
    for (stamp, f) in clouds(&rec, "/spf/points") {
        let odom_from_cam = rec.tf.lookup("odom", &f.frame_id, Stamp(stamp)).unwrap();
        let class = f.channel("class").unwrap();
        let raw_range = f.channel("raw_range").unwrap();
        for (k, p) in f.xyz.iter().enumerate() {
            if class[k] != 1.0 || raw_range[k] <= 0.0 {
                continue;
            }
            let p = nalgebra::Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            let q = p * (raw_range[k] as f64 / p.coords.norm());
            if let (Some(a), Some(b)) = (
                support_error(&gt, &(odom_from_cam * p)),
                support_error(&gt, &(odom_from_cam * q)),
            ) {
                s_fil += a;
                s_raw += b;
                n += 1;
            }
        }
    }
    assert!(n > 1000, "{n} points measured");
    let (e_fil, e_raw) = (s_fil / n as f64, s_raw / n as f64);
    eprintln!("mean |z - support| over {n} moved points: filtered {e_fil} m, raw {e_raw} m");
    // The raw LiDAR sits on the grass (spf-sim's meadow: vegetation tens of cm high); the
    // oracle's points are on the support surface up to the /gt/range quantisation (2⁻⁷ m) and
    // the slope within the 0.05 m cell of /gt/support.
    assert!(e_fil < 0.5 * e_raw, "filtered {e_fil} m vs raw {e_raw} m");
    assert!(e_fil < 0.02, "filtered {e_fil} m vs raw {e_raw} m");
}

#[test]
fn output_has_one_message_per_frame_and_copies_every_input() {
    let (out, report) = run(Model::OracleGroundTruth, OutputFrame::Base, "copy.mcap");
    let input = open(recording());
    let output = open(&out);
    for (topic, (ty, n)) in &input.topics {
        assert_eq!(output.topics.get(topic), Some(&(ty.clone(), *n)), "{topic}");
    }
    assert!(report.not_copied.is_empty(), "{:?}", report.not_copied);
    assert_eq!(
        report.copied_messages,
        input.topics.values().map(|t| t.1).sum::<u64>()
    );
    // Same messages at the same log and publish times, byte for byte.
    let collect = |path: &Path| {
        let f = McapFile::open(path).unwrap();
        let mut v = Vec::new();
        f.for_each_message(|m| {
            if !m.channel.topic.starts_with("/spf/") {
                v.push((
                    m.channel.topic.clone(),
                    m.log_time,
                    m.publish_time,
                    m.data.to_vec(),
                ));
            }
            Ok(())
        })
        .unwrap();
        v.sort();
        v
    };
    assert!(collect(recording()) == collect(&out));
    for (topic, ty) in [
        ("/spf/points", "sensor_msgs/PointCloud2"),
        ("/spf/mask", "sensor_msgs/Image"),
        ("/spf/range", "sensor_msgs/Image"),
    ] {
        assert_eq!(output.topics[topic], (ty.to_owned(), FRAMES as u64));
    }
    // One of each per camera frame, stamped with the image's stamp.
    let pts = clouds(&output, "/spf/points");
    let stamps: Vec<i64> = pts.keys().copied().collect();
    let mut image_stamps: Vec<i64> = input.image_stamps.iter().map(|s| s.0).collect();
    image_stamps.sort();
    assert_eq!(stamps, image_stamps);
    let first = pts.values().next().unwrap();
    assert_eq!(first.frame_id, "base");
    let names: Vec<&str> = first.channels.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(names, ["class", "range_std", "raw_range", "in_fov"]);
}

/// The `/spf/` messages of `path` in file order: (topic, log time, bytes).
fn spf_messages(path: &Path) -> Vec<(String, Stamp, Vec<u8>)> {
    let f = McapFile::open(path).unwrap();
    let mut v = Vec::new();
    f.for_each_message(|m| {
        if m.channel.topic.starts_with("/spf/") {
            v.push((m.channel.topic.clone(), m.log_time, m.data.to_vec()));
        }
        Ok(())
    })
    .unwrap();
    v
}

#[test]
fn parallel_jobs_write_the_same_frames_in_the_same_order() {
    let try_jobs = |jobs: usize, name: &str| {
        let out = recording().with_file_name(name);
        let cfg = FilterConfig {
            jobs,
            ..Default::default()
        };
        run_filter(
            recording(),
            &out,
            Model::OracleGroundTruth,
            &cfg,
            &Default::default(),
        )
        .map(|r| (spf_messages(&out), r))
    };
    let run_jobs = |jobs: usize, name: &str| try_jobs(jobs, name).unwrap();
    let (one, r1) = run_jobs(1, "jobs1.mcap");
    assert_eq!(one.len(), 3 * FRAMES);
    // Stamp order, each frame's three messages together.
    assert!(one.windows(2).all(|w| w[0].1 <= w[1].1));
    for (jobs, name) in [(2, "jobs2.mcap"), (3, "jobs3.mcap")] {
        let (many, r) = run_jobs(jobs, name);
        assert!(
            many == one,
            "{jobs} jobs wrote other messages or another order"
        );
        assert_eq!(r.jobs, jobs);
        assert_eq!(
            (
                r.frames,
                r.points_moved,
                r.points_kept,
                r.points_passed_through
            ),
            (
                r1.frames,
                r1.points_moved,
                r1.points_kept,
                r1.points_passed_through
            )
        );
        assert_eq!(r.range_errors, r1.range_errors);
        assert!(r.frames_per_s > 0.0);
    }
    let err = try_jobs(0, "jobs0.mcap").unwrap_err();
    assert!(format!("{err:#}").contains("jobs = 0"), "{err:#}");
}

#[test]
fn missing_cloud_topic_is_an_error_naming_it() {
    // A copy of the recording without its LiDAR.
    let src = recording();
    let path = src.with_file_name("no_lidar.mcap");
    {
        let f = McapFile::open(src).unwrap();
        let mut w = McapWriter::create(&path, &WriterOptions::default()).unwrap();
        f.for_each_message(|m| {
            if m.channel.topic != "/lidar/points" {
                w.write_serialized(
                    &m.channel.topic,
                    &m.channel.type_name,
                    m.log_time,
                    m.publish_time,
                    m.data,
                )?;
            }
            Ok(())
        })
        .unwrap();
        w.finish().unwrap();
    }
    let out = src.with_file_name("no_lidar_out.mcap");
    let err = run_filter(
        &path,
        &out,
        Model::OracleGroundTruth,
        &FilterConfig::default(),
        &Default::default(),
    )
    .unwrap_err();
    match err.downcast_ref::<IoError>() {
        Some(IoError::MissingTopic { path: p, what, .. }) => {
            assert_eq!(p, &path);
            assert_eq!(what, "for points");
        }
        other => panic!("{other:?}: {err:#}"),
    }
    // A configured topic that is not there.
    let topics = spf_io::topics::TopicConfig {
        points: Some("/velodyne/points".into()),
        ..Default::default()
    };
    let err = run_filter(
        src,
        &out,
        Model::OracleGroundTruth,
        &FilterConfig::default(),
        &topics,
    )
    .unwrap_err();
    assert!(format!("{err:#}").contains("/velodyne/points"), "{err:#}");
}

#[test]
fn spf_map_reads_the_filtered_cloud() {
    let (out, _) = run(Model::OracleGroundTruth, OutputFrame::Camera, "map_in.mcap");
    let dir = out.with_file_name("map_out");
    let cfg = spf_cli::map::MapRunConfig {
        points_topic: Some("/spf/points".into()),
        mcap_every: 0,
        ..Default::default()
    };
    let report = spf_cli::map::run_map(&out, &dir, &cfg, &Default::default()).unwrap();
    assert_eq!(report.points_topic, "/spf/points");
    assert_eq!(report.updates, FRAMES);
    // Every layer scored on the track behind, under and ahead of the robot: disjoint parts of
    // the robot frame's cells (the footprint always has cells: the map is centred on it).
    let errors = report.errors.as_ref().unwrap();
    for (layer, e) in errors {
        let parts = [e.behind.cells, e.under.cells, e.ahead.cells];
        assert!(e.under.cells > 0, "{layer}: {parts:?}");
        assert!(
            parts.iter().sum::<usize>() <= e.all.cells,
            "{layer}: {parts:?}"
        );
        assert!(e.under.rmse_m.is_finite(), "{layer}");
    }
    // The recording has joint states: every layer also against the SSDE label map, which
    // covers only the walked strip (fewer cells than the whole robot frame).
    let ssde = report.errors_ssde.as_ref().expect("SSDE errors");
    for (layer, e) in ssde {
        assert!(
            e.all.cells > 0 && e.all.cells < errors[layer].all.cells,
            "{layer}"
        );
        assert!(e.all.rmse_m.is_finite(), "{layer}");
    }
    assert!(dir.join("foothold_ssde_rmse_robot_frame.png").exists());
    // `--out OUT.mcap`: the maps there (every 5th update), the rest in `OUT/`.
    let mcap = out.with_file_name("maps_here.mcap");
    let cfg = spf_cli::map::MapRunConfig {
        points_topic: Some("/spf/points".into()),
        mcap_every: 5,
        ..Default::default()
    };
    spf_cli::map::run_map(&out, &mcap, &cfg, &Default::default()).unwrap();
    let maps = open(&mcap);
    let (ty, n) = &maps.topics.values().next().expect("a map topic");
    assert_eq!(
        (ty.as_str(), *n),
        ("grid_map_msgs/GridMap", FRAMES.div_ceil(5) as u64)
    );
    assert!(mcap.with_extension("").join("report.json").is_file());
    let cfg = spf_cli::map::MapRunConfig {
        mcap_every: 0,
        ..cfg
    };
    let err = spf_cli::map::run_map(&out, &mcap, &cfg, &Default::default()).unwrap_err();
    assert!(format!("{err:#}").contains("mcap_every = 0"), "{err:#}");
}
