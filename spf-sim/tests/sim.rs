//! End-to-end checks of the simulator on a small world (fast in debug builds).

use nalgebra::Vector3;
use spf_footholds::{Leg, LegModel};
use spf_sim::world::desc::PathDesc;
use spf_sim::{CameraConfig, HitClass, LidarConfig, SimConfig, Simulation, World, WorldDesc};

/// A 30 m meadow-like world with a small loop: builds in well under a second.
fn small_desc(preset: &str) -> WorldDesc {
    let mut d = WorldDesc::preset(preset).unwrap();
    d.size_m = [30.0, 30.0];
    d.path = PathDesc {
        radius_m: 8.0,
        wiggle_m: 1.0,
        ..d.path
    };
    d
}

fn small_config(seed: u64) -> SimConfig {
    SimConfig {
        seed,
        camera: CameraConfig {
            width: 72,
            height: 54,
            ..Default::default()
        },
        lidar: LidarConfig {
            columns: 120,
            ..Default::default()
        },
        ..Default::default()
    }
}

fn small_sim(preset: &str, seed: u64) -> Simulation {
    Simulation::new(
        World::build(&small_desc(preset)).unwrap(),
        small_config(seed),
    )
    .unwrap()
}

#[test]
fn presets_parse_validate_and_build_small() {
    for name in spf_sim::world::PRESETS {
        let d = WorldDesc::preset(name).unwrap();
        assert_eq!(d.name, name);
        let w = World::build(&small_desc(name)).unwrap();
        // Every preset's support surface is finite and the path stays clear of rigid obstacles.
        for p in w.path().points().iter().step_by(40) {
            assert!(w.support_height(p[0], p[1]).is_finite());
            assert!(
                w.obstacles()
                    .iter()
                    .all(|o| o.shape.footprint_distance(p[0], p[1]) >= 0.3)
            );
        }
    }
    assert!(
        World::build(&small_desc("forest"))
            .unwrap()
            .obstacles()
            .len()
            > 20
    );
    assert!(
        World::build(&small_desc("urban"))
            .unwrap()
            .obstacles()
            .len()
            > 20
    );
    assert!(matches!(
        WorldDesc::preset("moon"),
        Err(spf_sim::SimError::UnknownPreset { .. })
    ));
    let bad = "name = \"x\"\n[terrain]\ngrid_m = -1.0\n";
    assert!(matches!(
        WorldDesc::from_toml(bad, "bad"),
        Err(spf_sim::SimError::InvalidParameter {
            name: "terrain.grid_m",
            ..
        })
    ));
}

#[test]
fn same_seed_gives_identical_frames_and_scans() {
    let (a, b) = (small_sim("meadow", 5), small_sim("meadow", 5));
    let (fa, fb) = (a.render_camera(3.0), b.render_camera(3.0));
    // Bitwise comparisons: NaN marks "no value" and NaN != NaN.
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert!(
        fa.rgb == fb.rgb && fa.gt_class == fb.gt_class,
        "images differ"
    );
    assert!(
        bits(&fa.gt_range_m.data) == bits(&fb.gt_range_m.data),
        "ranges differ"
    );
    let cloud_bits = |c: &spf_types::PointCloud| {
        c.xyz
            .iter()
            .flat_map(|p| p.map(f32::to_bits))
            .collect::<Vec<_>>()
    };
    let (sa, sb) = (a.lidar_scan(3.0), b.lidar_scan(3.0));
    assert!(cloud_bits(&sa) == cloud_bits(&sb), "clouds differ");
    let c = small_sim("meadow", 6);
    assert!(
        cloud_bits(&c.lidar_scan(3.0)) != cloud_bits(&sa),
        "another seed gives the same cloud"
    );
    // Not a blank image: the rendered frame has texture.
    let mean = fa.rgb.data.iter().map(|&v| f64::from(v)).sum::<f64>() / fa.rgb.data.len() as f64;
    let var = fa
        .rgb
        .data
        .iter()
        .map(|&v| (f64::from(v) - mean).powi(2))
        .sum::<f64>()
        / fa.rgb.data.len() as f64;
    assert!(var.sqrt() > 10.0, "std {}", var.sqrt());
}

#[test]
fn stance_feet_rest_on_the_support_surface_and_ik_reproduces_them() {
    let sim = small_sim("hillside", 1);
    let model = LegModel::anymal_c();
    let mut apex = [0.0f64; 4];
    let mut swings = 0;
    for k in 0..400 {
        let t = k as f64 * 0.025;
        let st = sim.robot_state(t);
        let q = st.joint_positions.expect("IK reachable along the path");
        for (l, leg) in Leg::ALL.into_iter().enumerate() {
            let sole = st.soles_world[l];
            let ground = sim.world().support_height(sole[0], sole[1]);
            if st.contact[l] {
                assert!(
                    (sole[2] - ground).abs() < 1e-3,
                    "t {t} leg {l}: {} vs {ground}",
                    sole[2]
                );
                // spf-footholds' FK of the recorded angles lands on the surface too.
                let c = model.contact_in_odom(
                    &st.odom_from_base,
                    leg,
                    [q[3 * l], q[3 * l + 1], q[3 * l + 2]],
                );
                assert!((c[2] - ground).abs() < 1e-3 && (c[0] - sole[0]).abs() < 1e-6);
            } else {
                apex[l] = apex[l].max(sole[2] - ground);
                swings += 1;
            }
            assert!(sole[2] >= ground - 1e-9, "foot below ground");
        }
    }
    assert!(swings > 100);
    // Apex per step is drawn from [0.08, 0.12] m above the support surface.
    for a in apex {
        assert!((0.07..=0.13).contains(&a), "apex {a}");
    }
}

#[test]
fn lidar_returns_sit_on_rigid_and_support_surfaces_and_inside_grass() {
    let sim = small_sim("meadow", 2);
    let t = 4.0;
    let scan = sim.lidar_scan_with_truth(t);
    let odom_from_lidar = sim.odom_from_base(t) * sim.base_from_lidar();
    let o = odom_from_lidar.translation.vector;
    let (mut n_opaque, mut n_veg) = (0, 0);
    let noise = sim.config().lidar.range_noise_m;
    for (i, p) in scan.cloud.xyz.iter().enumerate() {
        if !p[0].is_finite() {
            continue;
        }
        let pl = Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
        let measured = pl.norm();
        let d = odom_from_lidar.rotation * (pl / measured);
        let truth = f64::from(scan.true_range_m[i]);
        // Gaussian range noise σ = 2 cm: 6σ bounds every one of a few thousand points.
        assert!((measured - truth).abs() < 6.0 * noise + 1e-4);
        let q = o + d * truth;
        let ground = sim.world().support_height(q.x, q.y);
        match scan.class[i] {
            0 | 1 => {
                // An independent cast along the beam finds the same surface (to f32 rounding).
                let hit = sim.world().cast(&o, &d, 200.0).unwrap();
                assert!(
                    (hit.range_m - truth).abs() < 1e-3 * truth.max(1.0),
                    "{} vs {truth}",
                    hit.range_m
                );
                if scan.class[i] == 1 {
                    assert!((q.z - ground).abs() < 1e-3);
                }
                n_opaque += 1;
            }
            2 => {
                // Returns inside the local canopy, up to f32 rounding of the stored range.
                let h = sim.world().vegetation_at(q.x, q.y).height_m;
                assert!(
                    q.z >= ground - 1e-4 && q.z <= ground + h + 1e-4,
                    "z {} ground {ground} h {h}",
                    q.z
                );
                n_veg += 1;
            }
            c => panic!("class {c} for a return"),
        }
    }
    assert!(
        n_veg > 100 && n_opaque > 50,
        "{n_veg} vegetation, {n_opaque} opaque"
    );
    assert_eq!(HitClass::Vegetation.point_code(), 2);
}

#[test]
fn ground_truth_range_equals_an_independent_ray_cast() {
    let sim = small_sim("urban", 3);
    let t = 7.0;
    let frame = sim.render_camera(t);
    let odom_from_cam = sim.odom_from_base(t) * sim.base_from_camera_optical();
    let cam = sim.camera();
    let (mut support, mut sky) = (0, 0);
    for row in (0..cam.height).step_by(3) {
        for col in (0..cam.width).step_by(3) {
            let d = odom_from_cam.rotation * cam.unproject(f64::from(col), f64::from(row));
            let i = (row * cam.width + col) as usize;
            let gt = frame.gt_range_m.data[i];
            match sim.world().cast(
                &odom_from_cam.translation.vector,
                &d,
                sim.config().camera.max_range_m,
            ) {
                Some(h) => {
                    assert!(
                        (f64::from(gt) - h.range_m).abs() < 1e-4 * h.range_m.max(1.0),
                        "{gt} vs {}",
                        h.range_m
                    );
                    assert_eq!(frame.gt_class.data[i], h.class.mask_code());
                    support += usize::from(h.class == HitClass::Support);
                }
                None => {
                    assert!(gt.is_nan() && frame.gt_class.data[i] == spf_sim::MASK_NONE);
                    sky += 1;
                }
            }
        }
    }
    assert!(support > 50 && sky > 5, "{support} support, {sky} sky");
}

#[test]
fn opaque_hits_lie_on_the_support_surface_to_a_millimetre() {
    let w = World::build(&small_desc("hillside")).unwrap();
    let mut n = 0;
    for k in 0..500 {
        let a = k as f64 * 0.37;
        let o = Vector3::new(
            -6.0 + (k % 13) as f64,
            -6.0 + (k % 11) as f64,
            w.support_height(0.0, 0.0) + 3.0,
        );
        let d = Vector3::new(a.cos(), a.sin(), -0.1 - 0.5 * ((k % 7) as f64 / 7.0)).normalize();
        if let Some(h) = w.cast(&o, &d, 100.0)
            && h.class == HitClass::Support
        {
            assert!((h.point.z - w.support_height(h.point.x, h.point.y)).abs() < 1e-3);
            n += 1;
        }
    }
    assert!(n > 300);
}

#[test]
fn support_gridmap_samples_the_true_surface() {
    let sim = small_sim("urban", 4);
    let map = sim
        .support_gridmap([-5.0, -4.0], [6.0, 5.0], 0.25, 1.0)
        .unwrap();
    assert_eq!((map.rows, map.cols), (20, 24));
    let elev = map.layer("elevation").unwrap();
    for (k, &z) in elev.iter().enumerate() {
        let [x, y] = map.cell_center(k / map.cols, k % map.cols);
        assert!((f64::from(z) - sim.world().support_height(x, y)).abs() < 1e-5);
    }
    assert!(map.layer("rigid").is_some() && map.layer("vegetation_height").is_some());
    assert!(
        sim.support_gridmap([-50.0, 0.0], [5.0, 5.0], 0.25, 0.0)
            .is_err()
    );
}

#[test]
fn joint_state_and_odometry_follow_the_trot() {
    let sim = small_sim("meadow", 8);
    let js = sim.joint_state(2.5).expect("reachable");
    assert_eq!(js.names.len(), 12);
    assert_eq!(js.names[0], "LF_HAA");
    assert!(js.velocity.iter().all(|v| v.is_finite()));
    let odo = sim.odometry(2.5);
    assert_eq!(odo.pose, sim.robot_state(2.5).odom_from_base);
    // The base moves forward at the path speed, 0.3..0.8 m/s, plus the gait's small bob/sway.
    let v = odo.linear_velocity;
    assert!((0.25..0.85).contains(&v[0]) && v[1].abs() < 0.1, "{v:?}");
    // Contacts alternate in diagonal pairs over one gait cycle.
    let (mut lf_rh, mut rf_lh) = (false, false);
    for k in 0..16 {
        let c = sim.robot_state(2.0 + 0.05 * k as f64).contact;
        assert_eq!(c[0], c[3], "LF and RH move together");
        lf_rh |= !c[0] && c[1];
        rf_lh |= c[0] && !c[1];
    }
    assert!(lf_rh && rf_lh);
}

#[test]
fn casts_from_a_prepared_origin_equal_plain_casts() {
    // Forest: trunks within a few metres of most origins, so the near-obstacle list is used
    // for hits inside its radius and the grid walk beyond it; half the rays rise, so the
    // prepared origin's horizons (canopy and obstacles) answer many of them without a walk.
    let w = World::build(&small_desc("forest")).unwrap();
    let mut rng = spf_sim::rng::Rng::new(5);
    let (mut rigid_near, mut rays, mut starts) = (0, 0, 0);
    for _ in 0..40 {
        let (x, y) = (rng.range(-12.0, 12.0), rng.range(-12.0, 12.0));
        let o = Vector3::new(x, y, w.support_height(x, y) + rng.range(0.3, 1.5));
        let from = w.cast_origin(o, 4.0, 0.0);
        // With a near clip the walk may start there: the same opaque hits, and the first
        // canopy entry at or after the clip (a cast from the point at the clip, shifted).
        let clip = 0.4;
        let clipped = w.cast_origin(o, 4.0, clip);
        let start = clipped.walk_start_m();
        assert!(start == 0.0 || start == clip);
        starts += usize::from(start > 0.0);
        for _ in 0..400 {
            let d = Vector3::new(rng.normal(), rng.normal(), 0.6 * rng.normal()).normalize();
            let plain = w.cast_with_canopy(&o, &d, 60.0);
            let prepared = w.cast_with_canopy_from(&from, &d, 60.0);
            assert_eq!(plain, prepared, "origin {o:?}, direction {d:?}");
            let (hit, entry) = w.cast_with_canopy_from(&clipped, &d, 60.0);
            // The same hit, to rounding (the walk's cell boundaries come from its start).
            match (hit, plain.0) {
                (Some(a), Some(b)) => assert!(
                    (a.range_m - b.range_m).abs() < 1e-9
                        && (a.point - b.point).norm() < 1e-9
                        && (a.normal - b.normal).norm() < 1e-9
                        && (a.class, a.material) == (b.class, b.material),
                    "clipped: {a:?} vs {b:?}"
                ),
                (a, b) => assert_eq!(a, b, "clipped: origin {o:?}, direction {d:?}"),
            }
            if start > 0.0 {
                let later = w.cast_with_canopy(&(o + d * start), &d, 60.0 - start).1;
                match (entry, later) {
                    (Some(a), Some(b)) => assert!((a - (b + start)).abs() < 1e-9, "{a} vs {b}"),
                    (a, b) => assert_eq!(a, b, "clipped entry: origin {o:?}, direction {d:?}"),
                }
            } else {
                assert_eq!(entry, plain.1);
            }
            rigid_near += usize::from(
                plain
                    .0
                    .is_some_and(|h| h.class == HitClass::Rigid && h.range_m < 4.0),
            );
            rays += 1;
        }
    }
    assert!(
        rigid_near > rays / 100,
        "{rigid_near} near rigid hits of {rays}"
    );
    // Origins 0.3..1.5 m above the support: the clip is usable from many, not from all.
    assert!(
        (1..40).contains(&starts),
        "walk started at the clip from {starts} of 40"
    );
}
