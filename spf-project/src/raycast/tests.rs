use nalgebra::{Rotation3, Translation3, UnitQuaternion, Vector3};
use spf_types::{CameraInfo, DistortionModel, GridMap, Isometry};

use super::*;
use crate::camera::{CameraModel, camera_from_info};

/// A `rows × cols` map at `res` whose elevation is `f(x, y)` at cell centres; variance 0.01.
fn map_from(
    rows: usize,
    cols: usize,
    res: f64,
    origin: [f64; 2],
    f: impl Fn(f64, f64) -> f64,
) -> GridMap {
    let mut map = GridMap::new("odom", res, origin, rows, cols);
    let centres: Vec<[f64; 2]> = (0..rows * cols)
        .map(|i| map.cell_center(i / cols, i % cols))
        .collect();
    let e = map.add_layer("elevation");
    for (h, [x, y]) in e.iter_mut().zip(&centres) {
        *h = f(*x, *y) as f32;
    }
    map.add_layer("variance").fill(0.01);
    map
}

fn surface(map: &GridMap) -> SupportSurface {
    SupportSurface::from_grid_map(map, "elevation", "variance").unwrap()
}

fn unit(v: [f64; 3]) -> [f64; 3] {
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    [v[0] / n, v[1] / n, v[2] / n]
}

#[test]
fn tilted_plane_is_hit_exactly() {
    // z = 0.2 x − 0.1 y + 0.05 is represented exactly by the triangles; a ray o + t d meets it at
    // t = (0.2 ox − 0.1 oy + 0.05 − oz) / (dz − 0.2 dx + 0.1 dy).
    let plane = |x: f64, y: f64| 0.2 * x - 0.1 * y + 0.05;
    let s = surface(&map_from(50, 70, 0.1, [-2.0, -2.0], plane));
    for (o, d) in [
        ([0.3, 0.4, 1.2], unit([1.0, 0.3, -0.6])),
        ([1.0, 1.0, 2.0], unit([-0.2, -0.1, -1.0])),
        ([-1.5, 2.5, 0.9], unit([0.4, -1.0, -0.8])),
    ] {
        let t_exact = (plane(o[0], o[1]) - o[2]) / (d[2] - 0.2 * d[0] + 0.1 * d[1]);
        let RayHit::Hit { range_m, .. } = s.cast_ray(o, d, 10.0) else {
            panic!("{o:?} {d:?} missed")
        };
        // f32 heights: 0.2·4.9 m at 6e-8 relative ≈ 1e-7 m.
        assert!((range_m - t_exact).abs() < 1e-6, "{range_m} vs {t_exact}");
    }
}

#[test]
fn misses_max_range_and_upward_rays() {
    let s = surface(&map_from(20, 20, 0.1, [0.0, 0.0], |_, _| 0.0));
    // Straight down from 1 m: hit at 1 m, but not with a 0.9 m maximum range.
    let o = [1.0, 1.0, 1.0];
    assert!(
        matches!(s.cast_ray(o, [0.0, 0.0, -1.0], 2.0), RayHit::Hit { range_m, .. } if (range_m - 1.0).abs() < 1e-12)
    );
    assert_eq!(s.cast_ray(o, [0.0, 0.0, -1.0], 0.9), RayHit::Miss);
    assert_eq!(s.cast_ray(o, [0.0, 0.0, 1.0], 10.0), RayHit::Miss);
    // Outside the map's quads (beyond the last cell centre at 1.95 m).
    assert_eq!(
        s.cast_ray([2.5, 1.0, 1.0], [0.0, 0.0, -1.0], 10.0),
        RayHit::Miss
    );
    assert_eq!(
        s.cast_ray([f64::NAN, 1.0, 1.0], [0.0, 0.0, -1.0], 10.0),
        RayHit::Miss
    );
    // From outside the map, entering it: hits. Origin x = −1, descending 1 m over 2 m.
    let d = unit([2.0, 0.0, -1.0]);
    let RayHit::Hit { range_m, .. } = s.cast_ray([-1.0, 1.0, 1.0], d, 10.0) else {
        panic!()
    };
    assert!((range_m - 5f64.sqrt()).abs() < 1e-12);
}

#[test]
fn unknown_quads_stop_rays_only_within_the_known_height_range() {
    // Flat ground at 0 with an unknown 3×3 patch around x = 1.0 m, y = 1.0 m.
    let mut map = map_from(40, 40, 0.1, [0.0, 0.0], |_, _| 0.0);
    let cols = map.cols;
    let set = |map: &mut GridMap, r: usize, c: usize, v: f32| {
        map.layer_mut("elevation").unwrap()[r * cols + c] = v;
    };
    for r in 9..12 {
        for c in 9..12 {
            set(&mut map, r, c, f32::NAN);
        }
    }
    // A ray crossing above the patch at heights 0.6 → 0.4 m and landing at x = 3 m.
    let o = [0.0, 1.0, 1.0];
    let d = unit([3.0, 0.0, -1.0]);
    assert!(matches!(
        surface(&map).cast_ray(o, d, 10.0),
        RayHit::Hit { .. }
    ));
    // A known 1 m bump elsewhere raises the known height range to [0, 1] m: now the ray passes
    // the patch low enough that hidden ground could be there, so it stops there.
    set(&mut map, 35, 35, 1.0);
    let RayHit::Unknown { range_m } = surface(&map).cast_ray(o, d, 10.0) else {
        panic!("expected unknown")
    };
    // It enters the quads with an unknown corner at x = centre of cell 8 = 0.85 m.
    assert!((range_m * d[0] - 0.85).abs() < 1e-9, "{range_m}");
}

#[test]
fn variance_comes_from_the_cell_containing_the_hit() {
    let mut map = map_from(30, 30, 0.1, [0.0, 0.0], |x, y| 0.05 * x + 0.02 * y);
    let cols = map.cols;
    for (i, v) in map.layer_mut("variance").unwrap().iter_mut().enumerate() {
        *v = (i % cols) as f32 * 1e-3 + (i / cols) as f32 * 1e-5;
    }
    let s = surface(&map);
    let v = map.layer("variance").unwrap();
    for k in 0..50 {
        let o = [0.3 + 0.04 * k as f64, 2.5 - 0.03 * k as f64, 1.0];
        let d = unit([0.1, 0.05, -1.0]);
        let RayHit::Hit { range_m, row, col } = s.cast_ray(o, d, 10.0) else {
            panic!()
        };
        let p = [o[0] + range_m * d[0], o[1] + range_m * d[1]];
        assert_eq!(map.cell_of(p[0], p[1]), Some((row, col)));
        assert!(v[row * cols + col] >= 0.0);
    }
}

fn pinhole(width: u32, height: u32) -> Camera {
    camera_from_info(&CameraInfo::new(
        "cam",
        width,
        height,
        DistortionModel::Other(String::new()),
        [60.0, 60.0, 39.5, 29.5],
        vec![],
    ))
    .unwrap()
}

/// Camera optical frame (x right, y down, z forward) looking along +x of the map, pitched down
/// by `pitch` rad, at `position`.
fn world_from_cam(position: [f64; 3], pitch: f64) -> Isometry {
    // Optical axes in a level body frame (x fwd, y left, z up): z_opt = x, x_opt = −y, y_opt = −z.
    let body_from_opt = Rotation3::from_matrix_unchecked(nalgebra::Matrix3::new(
        0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0,
    ));
    let world_from_body = Rotation3::from_axis_angle(&Vector3::y_axis(), pitch);
    Isometry::from_parts(
        Translation3::new(position[0], position[1], position[2]),
        UnitQuaternion::from_rotation_matrix(&(world_from_body * body_from_opt)),
    )
}

#[test]
fn label_image_of_a_flat_ground_matches_the_closed_form() {
    // Ground z = 0, camera 0.8 m above it pitched down 30°: the ray of pixel (u, v) with world
    // direction d hits at range 0.8 / (−d_z) where d_z < 0.
    let map = map_from(120, 120, 0.1, [-2.0, -6.0], |_, _| 0.0);
    let cam = pinhole(80, 60);
    let pose = world_from_cam([0.0, 0.0, 0.8], 30f64.to_radians());
    let cfg = RaycastConfig::default();
    let label = raycast_support(&map, &pose, &cam, &cfg).unwrap();
    let mut checked = 0;
    for row in 0..60u32 {
        for col in 0..80u32 {
            let d = cam.unproject([f64::from(col), f64::from(row)]).unwrap();
            let dw = pose.rotation * Vector3::from(d);
            let i = (row * 80 + col) as usize;
            let expected = if dw.z < 0.0 {
                0.8 / -dw.z
            } else {
                f64::INFINITY
            };
            let p = [dw.x * expected, dw.y * expected];
            let inside = p[0] > -1.95 && p[0] < 9.95 && p[1] > -5.95 && p[1] < 5.95;
            if expected <= cfg.max_range_m && inside {
                assert!(
                    (f64::from(label.range_m.data[i]) - expected).abs() < 1e-5,
                    "{row} {col} {} {expected} {dw:?}",
                    label.range_m.data[i]
                );
                assert_eq!(label.valid.data[i], 1);
                assert_eq!(label.variance.data[i], 0.01);
                checked += 1;
            } else if expected > cfg.max_range_m + 1e-6 {
                assert_eq!(label.range_m.data[i], 0.0);
                assert!(label.variance.data[i].is_nan());
                assert_eq!(label.valid.data[i], 0);
            }
        }
    }
    assert!(checked > 1000, "{checked}");
    let rep = label.report;
    assert_eq!(rep.pixels, 4800);
    assert_eq!(rep.hits + rep.misses + rep.unknown + rep.no_ray, rep.pixels);
    assert_eq!(rep.valid, rep.hits);
    // τ_max below the 0.01 variance: no valid pixel, same ranges.
    let strict = RaycastConfig {
        max_variance: 0.005,
        ..RaycastConfig::default()
    };
    let label2 = raycast_support(&map, &pose, &cam, &strict).unwrap();
    assert_eq!(label2.range_m, label.range_m);
    assert_eq!(label2.report.valid, 0);
    assert_eq!(label2.report.above_max_variance, label.report.hits);
    assert!(label2.masked_range_m().data.iter().all(|&r| r == 0.0));
}

#[test]
fn bad_inputs_are_typed_errors() {
    let map = map_from(10, 10, 0.1, [0.0, 0.0], |_, _| 0.0);
    let cam = pinhole(80, 60);
    let pose = Isometry::identity();
    let cfg = RaycastConfig {
        variance_layer: "std".into(),
        ..RaycastConfig::default()
    };
    assert!(matches!(
        raycast_support(&map, &pose, &cam, &cfg),
        Err(ProjectError::MissingLayer { name, .. }) if name == "std"
    ));
    let cfg = RaycastConfig {
        max_range_m: 0.0,
        ..RaycastConfig::default()
    };
    assert!(matches!(
        raycast_support(&map, &pose, &cam, &cfg),
        Err(ProjectError::InvalidConfig {
            name: "max_range_m",
            ..
        })
    ));
    let tiny = map_from(1, 10, 0.1, [0.0, 0.0], |_, _| 0.0);
    assert!(matches!(
        raycast_support(&tiny, &pose, &cam, &RaycastConfig::default()),
        Err(ProjectError::InvalidGrid { .. })
    ));
    let mut bad = map.clone();
    bad.resolution_m = -0.1;
    assert!(matches!(
        raycast_support(&bad, &pose, &cam, &RaycastConfig::default()),
        Err(ProjectError::InvalidGrid { .. })
    ));
}

#[test]
fn config_reads_from_toml_with_paper_defaults() {
    let cfg: RaycastConfig = toml::from_str("max_range_m = 5.0").unwrap();
    assert_eq!(cfg.max_range_m, 5.0);
    assert_eq!(cfg.max_variance, 0.03);
    assert_eq!(cfg.elevation_layer, "elevation");
    assert_eq!(cfg.method, RaycastMethod::Raster);
    let cfg: RaycastConfig = toml::from_str("method = \"dda\"").unwrap();
    assert_eq!(cfg.method, RaycastMethod::Dda);
    assert!(toml::from_str::<RaycastConfig>("method = \"bvh\"").is_err());
}
