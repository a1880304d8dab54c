//! Scenario tests of the elevation mapper: convergence, outlier rejection, re-centring,
//! variance growth, drift compensation, visibility clean-up, noise models, learned
//! traversability and determinism across thread counts.

use nalgebra::{Translation3, UnitQuaternion};
use spf_map::{
    ElevationMap, ElevationMapConfig, LearnedTraversability, MapError, NoiseModel, OutlierTest,
    PoseNoise,
};
use spf_types::{GridMap, Isometry, PointCloud, Stamp};

const S: i64 = 1_000_000_000;

/// Points on a regular grid of `step_m` over `[x0, x1) × [y0, y1)` at height `z(x, y)`.
fn patch(
    x0: f32,
    x1: f32,
    y0: f32,
    y1: f32,
    step_m: f32,
    z: impl Fn(f32, f32) -> f32,
) -> Vec<[f32; 3]> {
    let mut v = Vec::new();
    let (nx, ny) = (((x1 - x0) / step_m) as usize, ((y1 - y0) / step_m) as usize);
    for j in 0..ny {
        for i in 0..nx {
            let (x, y) = (
                x0 + (i as f32 + 0.5) * step_m,
                y0 + (j as f32 + 0.5) * step_m,
            );
            v.push([x, y, z(x, y)]);
        }
    }
    v
}

fn cloud(pts: Vec<[f32; 3]>) -> PointCloud {
    PointCloud::unorganised(Stamp(0), "odom", pts)
}

fn update(
    map: &mut ElevationMap,
    pts: Vec<[f32; 3]>,
    origin: [f64; 3],
    t_ns: i64,
) -> spf_map::UpdateReport {
    map.update(&cloud(pts), &Isometry::identity(), origin, Stamp(t_ns))
        .unwrap()
}

#[test]
fn flat_plane_converges_with_shrinking_variance() {
    let mut map = ElevationMap::new(ElevationMapConfig::default()).unwrap();
    map.move_to([0.0, 0.0, 0.5]).unwrap();
    let origin = [0.0, 0.0, 0.5];
    let mut last_var = f64::INFINITY;
    for k in 0..6 {
        let r = update(
            &mut map,
            patch(1.0, 2.0, -0.5, 0.5, 0.02, |_, _| 0.12),
            origin,
            k * S / 10,
        );
        assert_eq!(r.points_fused, 2500);
        assert_eq!(r.points_outliers, 0);
        let (h, v) = map.height_at(1.5, 0.0).unwrap();
        // Kalman from (h, v) = (0, 1000) relative to c_z = 0.5 with v_p = 0.05·(0.12 − 0.5)² =
        // 0.00722 m² per point: after one scan h ≈ 0.12 within v_p/1000·0.38 m; the variance
        // of the k-th scan's average is v_p / k (each scan's points are one-step updates of
        // the same prior).
        assert!((h - 0.12).abs() < 1e-5, "scan {k}: h {h}");
        let vp = 0.05 * (0.12f64 - 0.5).powi(2);
        let expect = 1.0 / (1.0 / 1000.0 + (k + 1) as f64 / vp);
        assert!((v - expect).abs() < 1e-6, "scan {k}: v {v} vs {expect}");
        assert!(v < last_var);
        last_var = v;
    }
    let g = map.grid_map();
    let (r, c) = g.cell_of(1.5, 0.0).unwrap();
    assert!((g.layer("elevation").unwrap()[r * g.cols + c] - 0.12).abs() < 1e-5);
    assert_eq!(g.layer("is_valid").unwrap()[r * g.cols + c], 1.0);
    assert!(g.layer("elevation").unwrap()[0].is_nan());
    assert_eq!(g.layer("time").unwrap()[r * g.cols + c], 0.0);
}

#[test]
fn outliers_above_a_converged_cell_are_rejected() {
    for test in [
        OutlierTest::VarianceTimesThreshold,
        OutlierTest::StdTimesThreshold,
    ] {
        let cfg = ElevationMapConfig {
            outlier_test: test,
            ..Default::default()
        };
        let mut map = ElevationMap::new(cfg).unwrap();
        let origin = [0.0, 0.0, 0.5];
        for k in 0..3 {
            update(
                &mut map,
                patch(1.0, 2.0, -0.5, 0.5, 0.02, |_, _| 0.0),
                origin,
                k * S,
            );
        }
        let (_, v0) = map.height_at(1.51, 0.01).unwrap();
        // Ground points plus 5 points 1 m above, in five different cells.
        let mut pts = patch(1.0, 2.0, -0.5, 0.5, 0.02, |_, _| 0.0);
        let spikes: Vec<[f32; 3]> = (0..5).map(|i| [1.11 + 0.2 * i as f32, 0.01, 1.0]).collect();
        pts.extend(&spikes);
        let r = update(&mut map, pts, origin, 3 * S);
        // |h − z| = 1 m ≫ 2·v (or 2·√v) with v ≈ v_p/3 = 0.0042 m² → rejected.
        assert_eq!(r.points_outliers, 5, "{test:?}");
        for s in &spikes {
            let (h, v) = map.height_at(f64::from(s[0]), f64::from(s[1])).unwrap();
            assert!(h.abs() < 1e-6, "{test:?}: spike cell rose to {h}");
            // The cell also fused inliers, so it takes their averaged variance (reference).
            assert!(v < v0);
        }
        // Outliers alone into a converged cell only add outlier variance (0.01 m² each).
        let (_, v_prev) = map.height_at(1.51, 0.01).unwrap();
        let r = update(&mut map, vec![[1.51, 0.01, 1.0]], origin, 4 * S);
        assert_eq!(r.points_outliers, 1);
        let (h, v1) = map.height_at(1.51, 0.01).unwrap();
        assert!(h.abs() < 1e-6);
        assert!((v1 - v_prev - 0.01).abs() < 1e-12, "{v_prev} → {v1}");
    }
}

#[test]
fn moving_keeps_world_fixed_cells_in_place() {
    let mut map = ElevationMap::new(ElevationMapConfig::default()).unwrap();
    let origin = [0.0, 0.0, 0.5];
    // A ramp z = 0.1·x + 0.05·y over [−1, 3) × [−2, 2).
    update(
        &mut map,
        patch(-1.0, 3.0, -2.0, 2.0, 0.02, |x, y| 0.1 * x + 0.05 * y),
        origin,
        0,
    );
    let before = map.grid_map();
    // Probes off cell boundaries (a boundary point may round either way).
    let probes = [
        (-0.51, -1.49),
        (0.01, 0.02),
        (1.23, 0.77),
        (2.9, 1.9),
        (2.5, -1.21),
    ];
    let samples: Vec<f64> = probes
        .iter()
        .map(|&(x, y)| map.height_at(x, y).unwrap().0)
        .collect();
    // Move by (0.37, −0.52) m → (9, −13) cells (round(9.25), round(−13)), and up 0.2 m.
    map.move_to([0.37, -0.52, 0.7]).unwrap();
    let c = map.center_m();
    assert!((c[0] - 0.36).abs() < 1e-12 && (c[1] + 0.52).abs() < 1e-12 && c[2] == 0.7);
    let after = map.grid_map();
    assert!((after.origin_xy_m[0] - (before.origin_xy_m[0] + 0.36)).abs() < 1e-12);
    for (&(x, y), &h) in probes.iter().zip(&samples) {
        let (h2, _) = map.height_at(x, y).unwrap();
        assert!((h2 - h).abs() < 1e-6, "({x},{y}): {h} → {h2}");
        let (r, c) = after.cell_of(x, y).unwrap();
        let (r0, c0) = before.cell_of(x, y).unwrap();
        assert_eq!(c0 as i64 - c as i64, 9);
        let hg = f64::from(after.layer("elevation").unwrap()[r * after.cols + c]);
        assert!(
            (hg - h).abs() < 1e-6,
            "({x},{y}): grid {hg} vs {h}, cell ({r},{c})"
        );
        assert_eq!(r as i64 - r0 as i64, 13);
    }
    // Cells exposed at the +x edge are empty.
    let e = after.layer("elevation").unwrap();
    for row in 0..after.rows {
        assert!(e[row * after.cols + after.cols - 1].is_nan());
    }
    // A jump farther than the map clears it.
    map.move_to([100.0, 0.0, 0.0]).unwrap();
    assert!(
        map.grid_map()
            .layer("elevation")
            .unwrap()
            .iter()
            .all(|v| v.is_nan())
    );
}

#[test]
fn variance_grows_with_time_on_valid_cells_only() {
    let cfg = ElevationMapConfig {
        time_variance_per_s: 0.01,
        ..Default::default()
    };
    let mut map = ElevationMap::new(cfg).unwrap();
    let origin = [0.0, 0.0, 0.5];
    update(
        &mut map,
        patch(1.0, 1.2, 0.0, 0.2, 0.02, |_, _| 0.0),
        origin,
        0,
    );
    let (_, v0) = map.height_at(1.1, 0.1).unwrap();
    // An empty scan 2.5 s later: v += 0.01 m²/s · 2.5 s · valid(1).
    update(&mut map, vec![], origin, 5 * S / 2);
    let (_, v1) = map.height_at(1.1, 0.1).unwrap();
    assert!((v1 - v0 - 0.025).abs() < 1e-12);
    let g = map.grid_map();
    let (r, c) = g.cell_of(1.1, 0.1).unwrap();
    assert_eq!(g.layer("time").unwrap()[r * g.cols + c], 2.5);
    assert!(g.layer("time").unwrap()[0].is_nan());
    assert!(matches!(
        map.update(&cloud(vec![]), &Isometry::identity(), origin, Stamp(S)),
        Err(MapError::StampNotMonotonic { .. })
    ));
}

#[test]
fn drift_compensation_fires_only_with_pose_noise() {
    let mut map = ElevationMap::new(ElevationMapConfig::default()).unwrap();
    let origin = [0.0, 0.0, 0.5];
    for k in 0..2 {
        update(
            &mut map,
            patch(1.0, 2.0, -0.5, 0.5, 0.02, |_, _| 0.0),
            origin,
            k * S,
        );
    }
    let offset = patch(1.0, 2.0, -0.5, 0.5, 0.02, |_, _| 0.01);
    let quiet = map
        .clone()
        .update(
            &cloud(offset.clone()),
            &Isometry::identity(),
            origin,
            Stamp(2 * S),
        )
        .unwrap();
    assert_eq!(quiet.drift_step_m, None);
    let noisy = map
        .update_with_pose_noise(
            &cloud(offset),
            &Isometry::identity(),
            origin,
            Stamp(2 * S),
            PoseNoise {
                position_m: 0.02,
                orientation_rad: 0.0,
            },
        )
        .unwrap();
    // Every point is 0.01 m above its cell (v = v_p/2 = 0.0036 < 0.05, |e| < 2v): the mean
    // error is 0.01 m and the step alpha·m = 0.1 · 0.01 m.
    let step = noisy.drift_step_m.expect("drift step");
    assert!((step - 0.001).abs() < 1e-6, "{step}");
}

#[test]
fn visibility_cleanup_removes_a_vanished_obstacle() {
    // A 0.2 m box top at 1.0 m at x ∈ [2, 2.2), then ground behind it whose rays (sensor at
    // 0.6 m) pass the box at ~0.2 m height, far below its stored surface.
    let run = |cleanup: bool| {
        let cfg = ElevationMapConfig {
            enable_visibility_cleanup: cleanup,
            ..ElevationMapConfig::ros_node()
        };
        let mut map = ElevationMap::new(cfg).unwrap();
        let origin = [0.0, 0.0, 0.6];
        let box_pts = patch(2.0, 2.2, -0.1, 0.1, 0.02, |_, _| 0.9);
        let r = update(&mut map, box_pts, origin, 0);
        assert_eq!(r.points_fused, 100);
        assert!(map.height_at(2.1, 0.0).is_some());
        let ground = patch(3.0, 3.4, -0.15, 0.15, 0.02, |_, _| 0.0);
        let mut total = spf_map::cleanup::CleanupReport::default();
        for k in 1..4 {
            let r = update(&mut map, ground.clone(), origin, k * S);
            total.cells_invalidated += r.cleanup.cells_invalidated;
            total.rays += r.cleanup.rays;
        }
        // Unmeasured cells under the rays got an upper bound: the lowest ray over x = 1.5 m
        // (to the nearest ground point, x ≈ 3.01 m) passes at 0.6·(1 − 1.5/3.01) ≈ 0.30 m.
        let g = map.grid_map();
        let (r, c) = g.cell_of(1.5, 0.01).unwrap();
        let ub = g.layer("upper_bound").unwrap()[r * g.cols + c];
        if cleanup {
            assert!((0.25..0.35).contains(&ub), "upper bound {ub}");
        } else {
            assert!(ub.is_nan());
        }
        (map.height_at(2.1, 0.0), total)
    };
    let (kept, t) = run(false);
    assert!(kept.is_some());
    assert_eq!(t.rays, 0);
    let (gone, t) = run(true);
    assert!(gone.is_none(), "box cell survived clean-up: {gone:?}");
    assert!(t.cells_invalidated >= 1 && t.rays == 3 * 20 * 15);
}

#[test]
fn noise_models_and_cloud_frames() {
    // One point 3 m ahead at z = 0 seen from 1 m up: the first update's variance is
    // v' = 1000·v_p/(1000 + v_p) with v_p = 0.05·(height² | range² | cloud-frame z²).
    let cases = [
        (NoiseModel::HeightAboveSensor, 1.0f64),
        (NoiseModel::Range, 3.02 * 3.02 + 0.02 * 0.02 + 1.0),
        (NoiseModel::CloudFrameZ, 1.0),
    ];
    for (model, sq) in cases {
        let cfg = ElevationMapConfig {
            noise_model: model,
            ..Default::default()
        };
        let mut map = ElevationMap::new(cfg).unwrap();
        // The cloud is in a sensor frame 1 m up and yawed by 90°: the point (0.02, −3.02, −1)
        // there is (3.02, 0.02, 0) in the map.
        let map_from_sensor = Isometry::from_parts(
            Translation3::new(0.0, 0.0, 1.0),
            UnitQuaternion::from_euler_angles(0.0, 0.0, std::f64::consts::FRAC_PI_2),
        );
        let c =
            PointCloud::unorganised(Stamp(0), "lidar", vec![[0.02, -3.02, -1.0], [f32::NAN; 3]]);
        let r = map
            .update(&c, &map_from_sensor, [0.0, 0.0, 1.0], Stamp(0))
            .unwrap();
        assert_eq!((r.points_fused, r.points_non_finite), (1, 1));
        let (h, v) = map.height_at(3.02, 0.02).unwrap();
        let vp = 0.05 * sq;
        assert!(h.abs() < 1e-2, "{model:?}: {h}");
        // f32 point coordinates: relative tolerance 1e-6.
        let expect = 1000.0 * vp / (1000.0 + vp);
        assert!(
            (v - expect).abs() < 1e-6 * expect,
            "{model:?}: {v} vs {expect}"
        );
    }
    let mut map = ElevationMap::new(ElevationMapConfig::default()).unwrap();
    let bad = Isometry::translation(f64::NAN, 0.0, 0.0);
    assert!(
        map.update(&cloud(vec![]), &bad, [0.0; 3], Stamp(0))
            .is_err()
    );
    assert!(map.move_to([f64::INFINITY, 0.0, 0.0]).is_err());
    // Gating: a point closer than 0.15 m to the sensor is dropped; one outside the map too.
    let r = update(
        &mut map,
        vec![[0.05, 0.0, 0.5], [9.0, 0.0, 0.0]],
        [0.0, 0.0, 0.5],
        0,
    );
    assert_eq!((r.points_gated, r.points_outside_map), (1, 1));
}

#[test]
fn learned_traversability_layer_follows_updates() {
    // Weights: branch 1 channel 0 is the x-difference h(x+1) − h(x−1), final weight 1.
    let mut model = LearnedTraversability {
        branch: [[[[0.0; 3]; 3]; 4]; 3],
        final_weight: [0.0; 12],
    };
    model.branch[0][0][2][1] = 1.0;
    model.branch[0][0][0][1] = -1.0;
    model.final_weight[0] = 1.0;
    let mut map = ElevationMap::new(ElevationMapConfig::default()).unwrap();
    map.set_traversability_model(Some(model));
    let origin = [0.0, 0.0, 0.5];
    // A ramp z = 0.25·x: the x-difference over two cells is 0.25·0.08 = 0.02 → exp(−0.02).
    update(
        &mut map,
        patch(1.0, 2.0, -0.5, 0.5, 0.02, |x, _| 0.25 * x),
        origin,
        0,
    );
    let g = map.grid_map();
    let t = g.layer("traversability").unwrap();
    let (r, c) = g.cell_of(1.5, 0.0).unwrap();
    assert!(
        (t[r * g.cols + c] - (-0.02f32).exp()).abs() < 2e-4,
        "{}",
        t[r * g.cols + c]
    );
    assert!(t[0].is_nan());
}

fn bits(g: &GridMap) -> Vec<(String, Vec<u32>)> {
    g.layers
        .iter()
        .map(|(n, v)| (n.clone(), v.iter().map(|x| x.to_bits()).collect()))
        .collect()
}

#[test]
fn results_are_identical_for_one_and_two_threads() {
    let run = |threads: usize, cfg: ElevationMapConfig| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut map = ElevationMap::new(cfg).unwrap();
            let mut reports = Vec::new();
            for k in 0..4 {
                let x = 0.3 * k as f64;
                map.move_to([x, 0.1 * k as f64, 0.6]).unwrap();
                // Rough ground with a pseudo-random jitter and a few spikes, so that outliers,
                // edge sharpening and clean-up all act.
                let mut pts = patch(-3.0, 3.5, -3.0, 3.0, 0.03, |x, y| {
                    0.05 * (3.0 * x).sin()
                        + 0.03 * (5.0 * y).cos()
                        + 0.002 * ((x * 91.0 + y * 37.0).sin())
                });
                for i in 0..50 {
                    pts.push([-2.0 + 0.1 * i as f32, 0.3, 0.5 + 0.01 * (k as f32)]);
                }
                let r = map
                    .update(
                        &cloud(pts),
                        &Isometry::identity(),
                        [x, 0.0, 0.6],
                        Stamp(k * S),
                    )
                    .unwrap();
                reports.push(r);
            }
            (bits(&map.grid_map()), reports)
        })
    };
    for cfg in [
        ElevationMapConfig::default(),
        ElevationMapConfig::ros_node(),
    ] {
        let cleanup = cfg.enable_visibility_cleanup;
        let (a, ra) = run(1, cfg.clone());
        let (b, rb) = run(2, cfg);
        assert_eq!(ra, rb);
        // The scenario exercises the order-sensitive parts: outliers and (ROS preset) clean-up.
        let last = ra.last().unwrap();
        assert!(last.points_outliers > 0);
        assert_eq!(last.cleanup.cells_penalised > 0, cleanup);
        assert!(a == b, "maps differ between 1 and 2 threads");
    }
}

#[test]
fn edge_sharpening_skips_points_just_below_a_wall_cell() {
    let mut map = ElevationMap::new(ElevationMapConfig::default()).unwrap();
    let origin = [0.0, 0.0, 0.5];
    // One cell (x, y ∈ [1.0, 1.04)) hit by 25 points per scan; converge at 0.0.
    let cell_pts = |z: f32| -> Vec<[f32; 3]> {
        (0..25)
            .map(|i| {
                [
                    1.004 + 0.008 * (i % 5) as f32,
                    0.004 + 0.008 * (i / 5) as f32,
                    z,
                ]
            })
            .collect()
    };
    for k in 0..3 {
        update(&mut map, cell_pts(0.0), origin, k * S);
    }
    let (h, v) = map.height_at(1.02, 0.02).unwrap();
    // 3 of 25 points 1 mm below: inside the outlier gate 2·v (v = v_p/3 ≈ 0.0042 m²) but below
    // h − 2·v/N_all (N_all = 25 > wall_num_thresh 20) → skipped; the other 22 fuse.
    let mut pts = cell_pts(0.0);
    for p in pts.iter_mut().take(3) {
        p[2] = -0.001;
    }
    assert!(0.001 < 2.0 * v && 0.001 > 2.0 * v / 25.0);
    let r = update(&mut map, pts, origin, 3 * S);
    assert_eq!((r.points_edge_skipped, r.points_fused), (3, 22));
    assert!(map.height_at(1.02, 0.02).unwrap().0 >= h - 1e-9);
    let off = ElevationMapConfig {
        enable_edge_sharpen: false,
        ..Default::default()
    };
    let mut map = ElevationMap::new(off).unwrap();
    for k in 0..3 {
        update(&mut map, cell_pts(0.0), origin, k * S);
    }
    let mut pts = cell_pts(0.0);
    pts[0][2] = -0.001;
    assert_eq!(update(&mut map, pts, origin, 3 * S).points_edge_skipped, 0);
}

#[test]
fn overlap_clearance_resets_cells_far_from_the_sensor_height() {
    let cfg = ElevationMapConfig {
        enable_overlap_clearance: true,
        ..Default::default()
    };
    let mut map = ElevationMap::new(cfg).unwrap();
    // Ground at 0 m near the robot and a spurious patch at 3 m, both inside the central 4 m
    // square; sensor at 0.5 m, band ±2 m → the 3 m cells (0.02 m grid, 0.2 m square: 25 cells)
    // are reset, the ground stays.
    let mut pts = patch(1.0, 1.2, 0.0, 0.2, 0.02, |_, _| 0.0);
    pts.extend(patch(-1.2, -1.0, 0.0, 0.2, 0.02, |_, _| 3.0));
    let r = update(&mut map, pts, [0.0, 0.0, 0.5], 0);
    assert_eq!(r.cells_overlap_cleared, 25);
    assert!(map.height_at(1.1, 0.1).is_some());
    assert!(map.height_at(-1.1, 0.1).is_none());
}
