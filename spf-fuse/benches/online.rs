//! `OnlineFilter::process` on a simulated meadow frame (spf-sim: fisheye camera, dome LiDAR
//! with its default 64 k-point scan) at the paper's 720 × 540 and the `cpu` preset's 352 × 264,
//! with the `Oracle` (the network's cost is then ~0: this measures everything around it) and
//! `PassThrough` as the peer in the same run.
//!
//! Before the criterion groups it prints the median per-stage latency of 30 frames per size.
//! Run: `cargo bench -p spf-fuse --bench online`.

use std::time::Duration;

use criterion::{BatchSize, Criterion, criterion_group, criterion_main};
use spf_fuse::{OnlineConfig, OnlineFilter, Oracle, OracleTruth, PassThrough, SyncedFrame};
use spf_sim::{SimConfig, Simulation, World, WorldDesc};

fn scene(width: u32, height: u32) -> (SyncedFrame, OracleTruth) {
    let world = World::build(&WorldDesc::load("meadow").expect("preset")).expect("world");
    let mut cfg = SimConfig::default();
    cfg.camera.width = width;
    cfg.camera.height = height;
    let sim = Simulation::new(world, cfg).expect("sim");
    let t = 2.0;
    let cam = sim.render_camera(t);
    let cloud = sim.lidar_scan(t);
    let info = sim.camera_info(t);
    let frame = SyncedFrame {
        stamp: info.stamp,
        rgb: cam.rgb,
        camera_from_cloud: sim.base_from_camera_optical().inverse() * sim.base_from_lidar(),
        output_from_camera: spf_types::Isometry::identity(),
        output_frame_id: info.frame_id.clone(),
        camera_info: info,
        cloud,
        down_camera: None,
    };
    let truth = OracleTruth {
        range_m: cam.gt_range_m,
        class: cam.gt_class,
    };
    (frame, truth)
}

fn median(mut v: Vec<Duration>) -> f64 {
    v.sort();
    v[v.len() / 2].as_secs_f64() * 1e3
}

fn bench(c: &mut Criterion) {
    for (w, h) in [(720, 540), (352, 264)] {
        let (frame, truth) = scene(w, h);
        let (oracle, feed) = Oracle::new();
        let mut f = OnlineFilter::new(
            &frame.camera_info,
            OnlineConfig::default(),
            Box::new(oracle),
        )
        .expect("filter");
        let mut stages = Vec::new();
        for _ in 0..30 {
            feed.push(frame.stamp, truth.clone()).expect("feed");
            stages.push(f.process(&frame).expect("process"));
        }
        let last = stages.last().expect("30 frames");
        eprintln!(
            "{w}x{h}: {} LiDAR points, {} fused points, {} raw replaced, {} kept, {} passed through; median ms: project {:.2}, net {:.2}, fuse {:.2}, back-project {:.2}, total {:.2}",
            frame.cloud.len(),
            last.cloud_report.fused_points,
            last.cloud_report.raw_replaced,
            last.cloud_report.raw_kept_rigid,
            last.cloud_report.raw_passed_through,
            median(stages.iter().map(|s| s.latency.project).collect()),
            median(stages.iter().map(|s| s.latency.net).collect()),
            median(stages.iter().map(|s| s.latency.fuse).collect()),
            median(stages.iter().map(|s| s.latency.back_project).collect()),
            median(stages.iter().map(|s| s.latency.total()).collect()),
        );
        let mut g = c.benchmark_group(format!("online_process/{w}x{h}"));
        g.sample_size(20);
        g.bench_function("oracle", |b| {
            b.iter_batched(
                || feed.push(frame.stamp, truth.clone()).expect("feed"),
                |()| f.process(&frame).expect("process"),
                BatchSize::PerIteration,
            )
        });
        let mut p = OnlineFilter::new(
            &frame.camera_info,
            OnlineConfig::default(),
            Box::new(PassThrough),
        )
        .expect("filter");
        g.bench_function("passthrough", |b| {
            b.iter(|| p.process(&frame).expect("process"))
        });
        g.finish();
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
