//! Property tests: re-centring never moves a world-fixed value, and fusion results do not depend
//! on the rayon thread count, for random moves and random clouds.

use proptest::prelude::*;
use spf_map::{ElevationMap, ElevationMapConfig};
use spf_types::{Isometry, PointCloud, Stamp};

fn small() -> ElevationMapConfig {
    ElevationMapConfig {
        map_length_m: 2.0,
        ..Default::default()
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    #[test]
    fn moves_keep_world_values(moves in prop::collection::vec((-0.6f64..0.6, -0.6f64..0.6, -0.3f64..0.3), 1..5)) {
        let mut map = ElevationMap::new(small()).unwrap();
        // Ground z = 0.2·x − 0.1·y on a 0.01 m grid over the map.
        let mut pts = Vec::new();
        for j in 0..200 {
            for i in 0..200 {
                let (x, y) = (-1.0 + 0.01 * i as f32 + 0.005, -1.0 + 0.01 * j as f32 + 0.005);
                pts.push([x, y, 0.2 * x - 0.1 * y]);
            }
        }
        let cloud = PointCloud::unorganised(Stamp(0), "odom", pts);
        map.update(&cloud, &Isometry::identity(), [0.0, 0.0, 0.5], Stamp(0)).unwrap();
        let g0 = map.grid_map();
        let e0 = g0.layer("elevation").unwrap().to_vec();
        let res = g0.resolution_m;
        let corner = |g: &spf_types::GridMap| {
            [(g.origin_xy_m[0] / res).round() as i64, (g.origin_xy_m[1] / res).round() as i64]
        };
        let n = g0.rows as i64;
        // A world cell keeps its value iff every intermediate map contained it.
        let mut corners = vec![corner(&g0)];
        let mut pos = [0.0f64; 3];
        for (dx, dy, dz) in moves {
            pos = [pos[0] + dx, pos[1] + dy, pos[2] + dz];
            map.move_to(pos).unwrap();
            corners.push(corner(&map.grid_map()));
        }
        let g = map.grid_map();
        let e = g.layer("elevation").unwrap();
        let last = corners[corners.len() - 1];
        for row in 0..g.rows {
            for col in 0..g.cols {
                let w = [last[0] + col as i64, last[1] + row as i64];
                let kept = corners.iter().all(|c| {
                    (0..n).contains(&(w[0] - c[0])) && (0..n).contains(&(w[1] - c[1]))
                });
                let v = e[row * g.cols + col];
                if kept {
                    let c0 = corners[0];
                    let v0 = e0[(w[1] - c0[1]) as usize * g0.cols + (w[0] - c0[0]) as usize];
                    prop_assert!(!v0.is_nan());
                    prop_assert!((v - v0).abs() < 1e-5, "{v} vs {v0}");
                } else {
                    prop_assert!(v.is_nan(), "cell that left the map came back: {v}");
                }
            }
        }
    }

    #[test]
    fn thread_count_does_not_change_results(seed in 0u64..1000, n in 100usize..3000) {
        let mut s = seed.wrapping_add(1);
        let mut rnd = move || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        // Two scans of random points, many per cell, with spikes.
        let scans: Vec<Vec<[f32; 3]>> = (0..2)
            .map(|_| {
                (0..n)
                    .map(|_| {
                        let x = (rnd() * 1.6 - 0.8) as f32;
                        let y = (rnd() * 1.6 - 0.8) as f32;
                        let spike = if rnd() < 0.05 { 0.5 } else { 0.0 };
                        [x, y, (0.05 * rnd() + spike) as f32]
                    })
                    .collect()
            })
            .collect();
        let run = |threads: usize, cfg: ElevationMapConfig| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| {
                let mut map = ElevationMap::new(cfg).unwrap();
                for (k, pts) in scans.iter().enumerate() {
                    let cloud = PointCloud::unorganised(Stamp(0), "odom", pts.clone());
                    map.update(&cloud, &Isometry::identity(), [0.0, 0.0, 0.6], Stamp(k as i64 * 1_000_000_000))
                        .unwrap();
                }
                map.grid_map()
                    .layers
                    .into_iter()
                    .map(|(_, v)| v.into_iter().map(f32::to_bits).collect::<Vec<_>>())
                    .collect::<Vec<_>>()
            })
        };
        let ros = ElevationMapConfig { map_length_m: 2.0, ..ElevationMapConfig::ros_node() };
        for cfg in [small(), ros] {
            prop_assert_eq!(run(1, cfg.clone()), run(2, cfg));
        }
    }
}
