//! One 720×540 camera frame and one 32 × 1800 LiDAR scan in the meadow preset.
//! `cargo bench -p spf-sim` (release); the budget is 600 of each in 60 s on 2 cores.

use criterion::{Criterion, criterion_group, criterion_main};
use spf_sim::{SimConfig, Simulation, World};

fn sensors(c: &mut Criterion) {
    let sim = Simulation::new(
        World::preset("meadow").expect("meadow preset builds"),
        SimConfig::default(),
    )
    .expect("default config is valid");
    let mut g = c.benchmark_group("meadow");
    g.sample_size(10);
    let mut t = 10.0;
    g.bench_function("camera_frame_720x540", |b| {
        b.iter(|| {
            t += 0.1;
            sim.render_camera(t)
        })
    });
    g.bench_function("lidar_scan_32x1800", |b| {
        b.iter(|| {
            t += 0.1;
            sim.lidar_scan(t)
        })
    });
    g.finish();
}

criterion_group!(benches, sensors);
criterion_main!(benches);
