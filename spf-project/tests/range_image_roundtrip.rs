//! Cloud → range image → points: z-buffer, reject counts, determinism, exact inverse.

use nalgebra::{Translation3, UnitQuaternion};
use spf_project::{
    CameraModel, PixelRays, RangeImageConfig, points_and_pixels_from_range_image,
    points_from_range_image, range_image_from_cloud,
};
use spf_types::{Isometry, PointCloud, Stamp};

// The bench fixtures' 720×540 equidistant camera (coefficients of
// tests/fixtures/make_opencv_projections.py).
#[path = "../benches/common.rs"]
mod common;
use common::fisheye;

fn lidar_from_cam() -> Isometry {
    Isometry::from_parts(
        Translation3::new(0.12, -0.4, 0.25),
        UnitQuaternion::from_euler_angles(0.3, -1.2, 2.0),
    )
}

/// Seeded xorshift64*.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    }
}

#[test]
fn project_then_back_project_returns_the_points() {
    // Points on the rays through distinct pixel centres, at random ranges, expressed in the
    // LiDAR frame; projected and back-projected they come back (to f32 rounding).
    let cam = fisheye();
    let rays = PixelRays::new(&cam);
    let lidar_from_cam = lidar_from_cam();
    let mut rng = Rng(11);
    let mut truth = Vec::new();
    for k in 0..2000u32 {
        let (row, col) = ((k * 7919) % 540, (k * 104_729) % 720);
        let Some(d) = rays.ray(row, col) else {
            continue;
        };
        let range = 1.5 + 20.0 * rng.next();
        let p_cam = nalgebra::Point3::new(d[0] * range, d[1] * range, d[2] * range);
        let p_lidar = lidar_from_cam * p_cam;
        truth.push((
            row * 720 + col,
            [p_lidar.x as f32, p_lidar.y as f32, p_lidar.z as f32],
        ));
    }
    truth.sort_by_key(|(i, _)| *i);
    truth.dedup_by_key(|(i, _)| *i);
    let cloud = PointCloud::unorganised(Stamp(5), "lidar", truth.iter().map(|(_, p)| *p).collect());
    let cam_from_lidar = lidar_from_cam.inverse();
    let (img, report) =
        range_image_from_cloud(&cloud, &cam_from_lidar, &cam, &RangeImageConfig::default())
            .unwrap();
    assert_eq!(img.stamp, Stamp(5));
    assert_eq!(report.pixels_written, truth.len());
    assert_eq!(report.occluded, 0);
    let back = points_and_pixels_from_range_image(&img, &rays, &lidar_from_cam).unwrap();
    assert_eq!(back.len(), truth.len());
    for ((i, p), (j, q)) in back.iter().zip(&truth) {
        assert_eq!(i, j);
        for a in 0..3 {
            // f32 coordinates (~20 m: 1e-6 m) and f32 range (1e-6 m).
            assert!((p[a] - q[a]).abs() < 2e-5, "{p:?} vs {q:?}");
        }
    }
    let plain = points_from_range_image(&img, &rays, &lidar_from_cam).unwrap();
    assert_eq!(plain.len(), back.len());
}

#[test]
fn nearest_return_wins_and_rejects_are_counted() {
    let cam = fisheye();
    let ray = cam.unproject([100.0, 200.0]).unwrap();
    let at = |r: f64| {
        [
            (ray[0] * r) as f32,
            (ray[1] * r) as f32,
            (ray[2] * r) as f32,
        ]
    };
    let cloud = PointCloud::unorganised(
        Stamp::default(),
        "cam",
        vec![
            at(7.0),
            at(3.0), // nearest in pixel (200, 100)
            at(5.0),
            [f32::NAN, 0.0, 1.0], // no return
            [0.1, 0.1, 0.5],      // 0.52 m: closer than 1 m
            [0.0, 0.0, -4.0],     // straight behind
            [10.0, 0.0, 1.0],     // 84° to the right: beyond the 720 px image
            [0.0, 2.0, 6.0],      // in the image, its own pixel
        ],
    );
    let (img, rep) = range_image_from_cloud(
        &cloud,
        &Isometry::identity(),
        &cam,
        &RangeImageConfig::default(),
    )
    .unwrap();
    assert!((img.data[200 * 720 + 100] - 3.0).abs() < 1e-5);
    assert_eq!(rep.points, 8);
    assert_eq!(rep.non_finite, 1);
    assert_eq!(rep.too_close, 1);
    assert_eq!(rep.behind_camera, 1);
    assert_eq!(rep.outside_image, 1);
    assert_eq!(rep.in_image, 4);
    assert_eq!(rep.pixels_written, 2);
    assert_eq!(rep.occluded, 2);
    assert_eq!(img.data.iter().filter(|&&r| r > 0.0).count(), 2);
    // Lower minimum range: the 0.52 m point comes in.
    let cfg = RangeImageConfig {
        min_range_m: 0.5,
        ..RangeImageConfig::default()
    };
    let (_, rep) = range_image_from_cloud(&cloud, &Isometry::identity(), &cam, &cfg).unwrap();
    assert_eq!((rep.too_close, rep.pixels_written), (0, 3));
    let bad = RangeImageConfig {
        min_range_m: -1.0,
        ..RangeImageConfig::default()
    };
    assert!(range_image_from_cloud(&cloud, &Isometry::identity(), &cam, &bad).is_err());
}

#[test]
fn result_does_not_depend_on_chunking() {
    let cam = fisheye();
    let mut rng = Rng(3);
    let xyz: Vec<[f32; 3]> = (0..20_000)
        .map(|_| {
            // Dense enough that many pixels get several points.
            [
                (rng.next() * 8.0 - 4.0) as f32,
                (rng.next() * 6.0 - 3.0) as f32,
                (rng.next() * 6.0 + 1.0) as f32,
            ]
        })
        .collect();
    let cloud = PointCloud::unorganised(Stamp::default(), "cam", xyz);
    let run = |chunk| {
        let cfg = RangeImageConfig {
            chunk_points: chunk,
            ..RangeImageConfig::default()
        };
        range_image_from_cloud(&cloud, &Isometry::identity(), &cam, &cfg).unwrap()
    };
    let (a, ra) = run(1);
    let (b, rb) = run(100_000);
    assert_eq!(a, b);
    assert_eq!(ra, rb);
    assert!(ra.occluded > 0);
}

#[test]
fn mismatched_image_is_an_error() {
    let cam = fisheye();
    let rays = PixelRays::new(&cam);
    let img = spf_types::Image::filled(10, 10, 1, 1.0f32);
    assert!(points_from_range_image(&img, &rays, &Isometry::identity()).is_err());
}
