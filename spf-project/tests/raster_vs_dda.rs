//! The rasterised label image (`RaycastMethod::Raster`, the default) against the per-pixel grid
//! walk (`RaycastMethod::Dda`) on the same surface, camera and pose: both compute the first
//! crossing of each pixel ray with the same triangles (or its entry into an unknown quad's
//! slab), so every pixel must have the same outcome and the same range up to rounding.

use nalgebra::{Rotation3, Translation3, UnitQuaternion};
use spf_project::{
    Camera, PixelRays, RaycastConfig, RaycastMethod, SupportLabel, SupportSurface,
    camera_from_info, raycast_support_with,
};
use spf_types::{CameraInfo, DistortionModel, GridMap, Isometry};

mod common;

use common::Rng;

/// Rough rolling terrain, `n × n` cells at 0.1 m centred on the origin, with unknown discs
/// (NaN) and a steep step; variance in [0, 0.06].
fn terrain(seed: u64, n: usize) -> GridMap {
    let mut rng = Rng(seed);
    let half = n as f64 * 0.05;
    let mut map = GridMap::new("odom", 0.1, [-half, -half], n, n);
    let centres: Vec<[f64; 2]> = (0..n * n).map(|i| map.cell_center(i / n, i % n)).collect();
    let holes: Vec<([f64; 2], f64)> = (0..6)
        .map(|_| {
            (
                [rng.range(-half, half), rng.range(-half, half)],
                rng.range(0.2, 1.2),
            )
        })
        .collect();
    let e = map.add_layer("elevation");
    for (h, [x, y]) in e.iter_mut().zip(&centres) {
        let step = if *x > 0.35 * half { 0.25 } else { 0.0 };
        *h = (0.3 * (0.45 * x).sin() * (0.3 * y + 0.5).cos()
            + 0.2 * (0.2 * x + 0.35 * y).sin()
            + step
            + 0.04 * rng.range(-0.5, 0.5)) as f32;
        if holes.iter().any(|(c, r)| (x - c[0]).hypot(y - c[1]) < *r) {
            *h = f32::NAN;
        }
    }
    let v = map.add_layer("variance");
    for v in v.iter_mut() {
        *v = rng.range(0.0, 0.06) as f32;
    }
    map
}

fn camera(model: DistortionModel, width: u32, height: u32, f: f64, d: Vec<f64>) -> Camera {
    let (cx, cy) = (f64::from(width) / 2.0 - 3.2, f64::from(height) / 2.0 + 1.7);
    camera_from_info(&CameraInfo::new(
        "cam",
        width,
        height,
        model,
        [f, f * 0.995, cx, cy],
        d,
    ))
    .expect("valid camera")
}

/// The optical frame (z forward, x right, y down) at `position`, looking along heading `yaw`
/// pitched down by `pitch` and rolled by `roll` (rad).
fn pose(position: [f64; 3], yaw: f64, pitch: f64, roll: f64) -> Isometry {
    let body_from_opt = Rotation3::from_matrix_unchecked(nalgebra::Matrix3::new(
        0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0,
    ));
    let world_from_body = Rotation3::from_euler_angles(roll, pitch, yaw);
    Isometry::from_parts(
        Translation3::new(position[0], position[1], position[2]),
        UnitQuaternion::from_rotation_matrix(&(world_from_body * body_from_opt)),
    )
}

/// Cast both ways and compare pixel by pixel; returns the number of hits.
fn compare(
    surface: &SupportSurface,
    rays: &PixelRays,
    world_from_cam: &Isometry,
    max_range_m: f64,
    what: &str,
) -> usize {
    let run = |method| -> SupportLabel {
        let config = RaycastConfig {
            max_range_m,
            method,
            ..RaycastConfig::default()
        };
        raycast_support_with(surface, world_from_cam, rays, &config).expect("label")
    };
    let (raster, dda) = (run(RaycastMethod::Raster), run(RaycastMethod::Dda));
    let mut differ = 0;
    for (i, (a, b)) in raster
        .range_m
        .data
        .iter()
        .zip(&dda.range_m.data)
        .enumerate()
    {
        // Both are `f64` ranges of the same crossing stored as `f32`: one `f32` rounding
        // (6e-8 relative) apart at most, plus 1e-9 m of `f64` rounding in between.
        let close = (a - b).abs() <= 1e-9 + 1.2e-7 * a.abs().max(b.abs());
        if !close || raster.valid.data[i] != dda.valid.data[i] {
            differ += 1;
            if differ <= 5 {
                eprintln!(
                    "{what}: pixel {} (row {}, col {}): raster {a} (valid {}), dda {b} (valid {})",
                    i,
                    i / rays.width as usize,
                    i % rays.width as usize,
                    raster.valid.data[i],
                    dda.valid.data[i]
                );
            }
        }
    }
    eprintln!(
        "{what}: raster {:?}\n{what}: dda    {:?}; {differ} pixels differ",
        raster.report, dda.report
    );
    assert_eq!(raster.report, dda.report, "{what}: outcome counts");
    assert_eq!(differ, 0, "{what}: pixels differ");
    raster.report.hits
}

#[test]
fn raster_equals_the_grid_walk_on_random_poses() {
    let fisheye = camera(
        DistortionModel::Equidistant,
        240,
        180,
        117.0,
        vec![-0.01274, 0.00415, -0.00291, 0.00047],
    );
    let pinhole = camera(DistortionModel::PlumbBob, 200, 150, 160.0, vec![0.0; 5]);
    let plumb_bob = camera(
        DistortionModel::PlumbBob,
        200,
        150,
        150.0,
        vec![-0.28, 0.07, 0.001, -0.0005, 0.0],
    );
    let mut rng = Rng(2024);
    let mut hits = 0;
    for (k, cam) in [fisheye, pinhole, plumb_bob].iter().enumerate() {
        let rays = PixelRays::new(cam);
        for seed in 0..4u64 {
            let map = terrain(seed + 10 * k as u64 + 1, 160);
            let surface = SupportSurface::from_grid_map(&map, "elevation", "variance").unwrap();
            for p in 0..3 {
                // Heights from below the surface (looking up through it) to 2.5 m above.
                let position = [
                    rng.range(-6.0, 6.0),
                    rng.range(-6.0, 6.0),
                    rng.range(-0.6, 2.5),
                ];
                let pitch = rng.range(-0.6, 1.2);
                let (yaw, roll) = (rng.range(-3.2, 3.2), rng.range(-0.3, 0.3));
                let max_range = if p == 2 {
                    f64::INFINITY
                } else {
                    rng.range(4.0, 12.0)
                };
                hits += compare(
                    &surface,
                    &rays,
                    &pose(position, yaw, pitch, roll),
                    max_range,
                    &format!("camera {k} map {seed} pose {p}"),
                );
            }
        }
    }
    // The poses see the ground: most pixels of most images hit.
    assert!(hits > 36 * 240 * 180 / 4, "{hits} hits");
}

#[test]
fn wide_fisheye_rims_and_a_camera_on_the_ground_fall_back_to_the_walk() {
    // f = 50 px on a 240×180 image: corner rays ≈ 170° off axis, past the 80° the raster takes.
    let wide = camera(DistortionModel::Equidistant, 240, 180, 50.0, vec![0.0; 4]);
    let rays = PixelRays::new(&wide);
    let map = terrain(5, 120);
    let surface = SupportSurface::from_grid_map(&map, "elevation", "variance").unwrap();
    compare(
        &surface,
        &rays,
        &pose([0.3, -0.2, 0.8], 0.4, 0.5, 0.0),
        10.0,
        "wide",
    );
    // 0.2 mm above a known cell: geometry behind the footprints' clip plane is within reach.
    let (r, c) = map.cell_of(-4.0, -4.0).unwrap();
    let [x, y] = map.cell_center(r, c);
    let h = f64::from(map.layer("elevation").unwrap()[r * map.cols + c]);
    assert!(h.is_finite());
    compare(
        &surface,
        &rays,
        &pose([x, y, h + 2e-4], 0.0, 0.3, 0.0),
        10.0,
        "touching",
    );
}

#[test]
fn a_map_without_known_cells_misses_everywhere() {
    let mut map = terrain(3, 40);
    map.layer_mut("elevation").unwrap().fill(f32::NAN);
    let surface = SupportSurface::from_grid_map(&map, "elevation", "variance").unwrap();
    let cam = camera(DistortionModel::PlumbBob, 80, 60, 60.0, vec![0.0; 5]);
    let rays = PixelRays::new(&cam);
    let label = raycast_support_with(
        &surface,
        &pose([0.0, 0.0, 0.5], 0.0, 0.4, 0.0),
        &rays,
        &RaycastConfig::default(),
    )
    .unwrap();
    assert_eq!(label.report.misses, 80 * 60);
}
