//! Shared bench fixtures: the fixture fisheye camera and a 20 m × 20 m rolling terrain.
#![allow(dead_code)] // each bench uses a subset of the fixtures

use nalgebra::{Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use spf_project::{Camera, camera_from_info};
use spf_types::{CameraInfo, DistortionModel, GridMap, Isometry};

/// 720×540 equidistant camera (coefficients of tests/fixtures/make_opencv_projections.py).
pub fn fisheye() -> Camera {
    camera_from_info(&CameraInfo::new(
        "cam",
        720,
        540,
        DistortionModel::Equidistant,
        [351.37, 349.14, 356.82, 262.61],
        vec![-0.01274, 0.00415, -0.00291, 0.00047],
    ))
    .expect("valid camera")
}

/// Rolling hills (±0.5 m over metres) with 2 cm cell-scale roughness, 200 × 200 cells at
/// 0.1 m centred on the origin; variance grows with distance from the centre.
pub fn terrain() -> GridMap {
    let mut map = GridMap::new("odom", 0.1, [-10.0, -10.0], 200, 200);
    let (rows, cols) = (map.rows, map.cols);
    let centres: Vec<[f64; 2]> = (0..rows * cols)
        .map(|i| map.cell_center(i / cols, i % cols))
        .collect();
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let e = map.add_layer("elevation");
    for (h, [x, y]) in e.iter_mut().zip(&centres) {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        let noise = (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
        *h = (0.3 * (0.45 * x).sin() * (0.3 * y + 0.5).cos()
            + 0.2 * (0.2 * x + 0.35 * y).sin()
            + 0.04 * noise) as f32;
    }
    let v = map.add_layer("variance");
    for (v, [x, y]) in v.iter_mut().zip(&centres) {
        *v = (0.002 * (x * x + y * y)) as f32;
    }
    map
}

/// Camera optical frame at the map centre, 0.55 m above the terrain there, looking along +x
/// pitched down 20° (a forward camera on a quadruped).
pub fn world_from_cam(map: &GridMap) -> Isometry {
    let e = map.layer("elevation").expect("layer");
    let (r, c) = map.cell_of(0.0, 0.0).expect("centre");
    let z = f64::from(e[r * map.cols + c]) + 0.55;
    let body_from_opt = Rotation3::from_matrix_unchecked(Matrix3::new(
        0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0,
    ));
    let world_from_body = Rotation3::from_axis_angle(&Vector3::y_axis(), 20f64.to_radians());
    Isometry::from_parts(
        Translation3::new(0.0, 0.0, z),
        UnitQuaternion::from_rotation_matrix(&(world_from_body * body_from_opt)),
    )
}
