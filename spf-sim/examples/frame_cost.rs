//! The cost of camera frames and LiDAR scans at default sensor settings, for profiling the
//! simulator: the best of `REPS` renders of each of `FRAMES` frames, and an FNV-1a hash of
//! every frame and scan (so a change that should be output-neutral can be checked to be).
//!
//! `cargo run --release -p spf-sim --example frame_cost -- [WORLD] [REPS] [FRAMES] [nolidar|nocamera]`
//!
//! Wall times on a shared VM drift by ±20 % between runs; for a deterministic measure count
//! instructions and branch mispredictions of one frame instead, e.g.
//! `RAYON_NUM_THREADS=1 valgrind --tool=cachegrind --cache-sim=no --branch-sim=yes
//! target/release/examples/frame_cost meadow 1 2 nolidar` minus the same with `1` frame.
//! Valgrind does not decode AVX-512, which the workspace's `target-cpu=native` uses where the
//! CPU has it: build the example for valgrind with `RUSTFLAGS="-C target-cpu=x86-64-v3"` (and
//! its own `CARGO_TARGET_DIR`), and compare counts only between builds of the same flags.

use std::time::Instant;

use spf_sim::{SimConfig, Simulation, World};

/// FNV-1a over 32-bit words.
fn fnv(words: impl Iterator<Item = u32>) -> u64 {
    words.fold(0xcbf2_9ce4_8422_2325, |h, w| {
        (h ^ u64::from(w)).wrapping_mul(0x100_0000_01b3)
    })
}

fn main() {
    let mut args = std::env::args().skip(1);
    let world = args.next().unwrap_or_else(|| "meadow".into());
    let reps: usize = args.next().map_or(5, |s| s.parse().expect("REPS: a count"));
    let frames: usize = args
        .next()
        .map_or(4, |s| s.parse().expect("FRAMES: 1 to 4"));
    let only = args.next();
    let lidar = only.as_deref() != Some("nolidar");
    let camera = only.as_deref() != Some("nocamera");
    let sim = Simulation::new(
        World::preset(&world).expect("a preset world"),
        SimConfig::default(),
    )
    .expect("default config is valid");
    let times = &[5.0, 13.0, 21.0, 29.0][..frames.clamp(1, 4)];
    let (mut camera_s, mut lidar_s) = (0.0, 0.0);
    for &t in times {
        let (mut best_c, mut best_l) = (f64::INFINITY, f64::INFINITY);
        for _ in 0..reps.max(1) {
            if camera {
                let t0 = Instant::now();
                let f = sim.render_camera(t);
                best_c = best_c.min(t0.elapsed().as_secs_f64());
                let rgb = f.rgb.data.iter().map(|&b| u32::from(b));
                let range = f.gt_range_m.data.iter().map(|r| r.to_bits());
                eprintln!("frame t={t} hash {:016x}", fnv(rgb.chain(range)));
            }
            if lidar {
                let t0 = Instant::now();
                let c = sim.lidar_scan(t);
                best_l = best_l.min(t0.elapsed().as_secs_f64());
                let xyz = c.xyz.iter().flatten().map(|v| v.to_bits());
                eprintln!("scan t={t} hash {:016x}", fnv(xyz));
            }
        }
        camera_s += if camera { best_c } else { 0.0 };
        lidar_s += if lidar { best_l } else { 0.0 };
    }
    let n = times.len() as f64;
    println!(
        "camera {:.1} ms, lidar {:.1} ms (best of {reps}, mean over {} frames)",
        1e3 * camera_s / n,
        1e3 * lidar_s / n,
        times.len()
    );
}
