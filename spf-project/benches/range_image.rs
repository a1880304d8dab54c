//! Projecting a 64 k-point cloud to a 540×720 equidistant range image (z-buffer).
//! Run: `cargo bench -p spf-project --bench range_image`.

mod common;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use nalgebra::{Translation3, UnitQuaternion};
use spf_project::{RangeImageConfig, range_image_from_cloud};
use spf_types::{Isometry, PointCloud, Stamp};

/// A dome-LiDAR-like cloud: 32 rings × 2000 azimuths on a 90° dome, ranges 1–15 m (seeded).
fn dome_cloud() -> PointCloud {
    let mut state = 0x2545_F491_4F6C_DD1Du64;
    let mut xyz = Vec::with_capacity(64_000);
    for ring in 0..32 {
        let elevation = (ring as f64 / 31.0) * std::f64::consts::FRAC_PI_2;
        for k in 0..2000 {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            let range = 1.0 + 14.0 * ((state >> 11) as f64 / (1u64 << 53) as f64);
            let az = k as f64 / 2000.0 * std::f64::consts::TAU;
            xyz.push([
                (range * elevation.cos() * az.cos()) as f32,
                (range * elevation.cos() * az.sin()) as f32,
                (range * elevation.sin()) as f32,
            ]);
        }
    }
    PointCloud::unorganised(Stamp::default(), "lidar", xyz)
}

fn bench(c: &mut Criterion) {
    let camera = common::fisheye();
    let cloud = dome_cloud();
    // LiDAR dome pointing forward-down in the camera frame.
    let cam_from_lidar = Isometry::from_parts(
        Translation3::new(0.0, 0.1, 0.05),
        UnitQuaternion::from_euler_angles(-1.2, 0.0, 0.0),
    );
    let config = RangeImageConfig::default();
    let (_, report) =
        range_image_from_cloud(&cloud, &cam_from_lidar, &camera, &config).expect("image");
    eprintln!("range image report: {report:?}");
    let mut group = c.benchmark_group("range_image_64k_points_540x720_equidistant");
    group.throughput(Throughput::Elements(cloud.len() as u64));
    group.sample_size(30);
    group.bench_function("range_image_from_cloud", |b| {
        b.iter(|| range_image_from_cloud(&cloud, &cam_from_lidar, &camera, &config).expect("image"))
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
