//! One update of a 200 × 200 map (8 m at 0.04 m, the paper's size) with 60 000 points: the
//! default (paper offline-evaluation) configuration on the global rayon pool and on local pools
//! of 1 and 2 threads, plus the ROS-node configuration whose visibility clean-up marches every
//! point's ray. Run with `taskset -c 0` or `RAYON_NUM_THREADS=1` for single-core numbers.
//!
//! On a shared machine wall-clock times swing with the load; `SPF_CPU_TIME=1 cargo bench -p
//! spf-map --bench update` instead prints the CPU time per update on one rayon thread (from
//! `/proc/thread-self/stat`, 10 ms ticks, averaged over many updates).

use criterion::{Criterion, criterion_group, criterion_main};
use spf_map::{ElevationMap, ElevationMapConfig, LearnedTraversability};
use spf_types::{Isometry, PointCloud, Stamp};

/// 60 000 points over the map in the sensor frame (sensor 0.6 m above ground at the centre):
/// a gently undulating ground, seeded LCG positions.
fn cloud() -> PointCloud {
    let mut s: u64 = 0x5eed;
    let mut next = || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((s >> 11) as f64 / (1u64 << 53) as f64) as f32
    };
    let pts = (0..60_000)
        .map(|_| {
            let x = next() * 7.8 - 3.9;
            let y = next() * 7.8 - 3.9;
            let z = 0.1 * (x * 1.3).sin() * (y * 0.7).cos() - 0.6 + 0.01 * next();
            [x, y, z]
        })
        .collect();
    PointCloud::unorganised(Stamp(0), "lidar", pts)
}

fn bench(c: &mut Criterion) {
    let cloud = cloud();
    let map_from_cloud = Isometry::translation(0.0, 0.0, 0.6);
    let origin = [0.0, 0.0, 0.6];
    if std::env::var_os("SPF_CPU_TIME").is_some() {
        let cpu = || -> f64 {
            let stat = std::fs::read_to_string("/proc/thread-self/stat").expect("proc stat");
            let f: Vec<&str> = stat
                .rsplit(')')
                .next()
                .expect("stat fields")
                .split_whitespace()
                .collect();
            (f[11].parse::<f64>().expect("utime") + f[12].parse::<f64>().expect("stime")) / 100.0
        };
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .expect("pool");
        pool.install(|| {
            for (name, cfg, n, learned) in [
                ("default", ElevationMapConfig::default(), 1000, false),
                (
                    "default_with_learned_traversability",
                    ElevationMapConfig::default(),
                    300,
                    true,
                ),
                (
                    "ros_node_with_cleanup",
                    ElevationMapConfig::ros_node(),
                    30,
                    false,
                ),
            ] {
                let mut map = ElevationMap::new(cfg).expect("valid config");
                if learned {
                    // Weights of the reference's magnitude (final 1×1 weights ≈ 3.7).
                    let mut m = LearnedTraversability {
                        branch: [[[[0.1; 3]; 3]; 4]; 3],
                        final_weight: [3.7; 12],
                    };
                    m.branch[0][0][1][1] = -0.8;
                    map.set_traversability_model(Some(m));
                }
                let mut t = 0i64;
                let t0 = cpu();
                for _ in 0..n {
                    t += 100_000_000;
                    std::hint::black_box(
                        map.update(&cloud, &map_from_cloud, origin, Stamp(t))
                            .expect("update"),
                    );
                }
                eprintln!(
                    "{name}: {:.2} ms CPU per update (1 thread, 60k points, 200x200)",
                    (cpu() - t0) / f64::from(n) * 1e3
                );
            }
        });
        std::process::exit(0);
    }
    let mut group = c.benchmark_group("update_60k_points_200x200");
    group.sample_size(30);
    for (name, cfg) in [
        ("default", ElevationMapConfig::default()),
        ("ros_node_with_cleanup", ElevationMapConfig::ros_node()),
    ] {
        let mut map = ElevationMap::new(cfg).expect("valid config");
        let mut t = 0i64;
        let mut run = |map: &mut ElevationMap| {
            t += 100_000_000;
            map.update(&cloud, &map_from_cloud, origin, Stamp(t))
                .expect("update")
        };
        run(&mut map);
        group.bench_function(format!("{name}_global_pool"), |b| b.iter(|| run(&mut map)));
        for threads in [1, 2] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .expect("pool");
            group.bench_function(format!("{name}_{threads}_threads"), |b| {
                b.iter(|| pool.install(|| run(&mut map)))
            });
        }
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
