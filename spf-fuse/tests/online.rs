//! `OnlineFilter` with the two built-in networks on a synthetic scene: flat ground 1 m below
//! the camera under 0.3 m of "grass", seen by a LiDAR mounted beside the camera.

use nalgebra::{Translation3, UnitQuaternion};
use spf_fuse::{
    FuseError, NetInput, NetOutput, OnlineConfig, OnlineFilter, Oracle, OracleTruth, PassThrough,
    SupportNet, SyncedFrame,
};
use spf_project::{CameraModel, PixelRays, camera_from_info};
use spf_types::{CameraInfo, DistortionModel, Image, Isometry, PointCloud, Stamp};

const W: u32 = 64;
const H: u32 = 48;

fn info() -> CameraInfo {
    CameraInfo::new(
        "cam",
        W,
        H,
        DistortionModel::Equidistant,
        [30.0, 30.0, 32.0, 24.0],
        vec![-0.01, 0.003, -0.001, 0.0002],
    )
}

/// Camera optical frame from the LiDAR frame: the LiDAR sits 0.1 m right of the camera and is
/// rolled 5° about the optical axis.
fn camera_from_lidar() -> Isometry {
    Isometry::from_parts(
        Translation3::new(0.1, 0.0, 0.0),
        UnitQuaternion::from_euler_angles(0.0, 0.0, 5f64.to_radians()),
    )
}

/// Grass tops (y = 0.7 m in the camera frame, 0.3 m above the ground at y = 1 m), given in the
/// LiDAR frame, plus a point behind the camera and one without a return.
fn lidar_cloud() -> PointCloud {
    let lidar_from_camera = camera_from_lidar().inverse();
    let mut pts = Vec::new();
    for i in 0..40 {
        for j in 0..25 {
            let p_cam = nalgebra::Point3::new(-2.0 + i as f64 * 0.1, 0.7, 1.3 + j as f64 * 0.15);
            let p = lidar_from_camera * p_cam;
            pts.push([p.x as f32, p.y as f32, p.z as f32]);
        }
    }
    pts.push([0.0, 0.0, -3.0]);
    pts.push([f32::NAN; 3]);
    PointCloud::unorganised(Stamp(7), "lidar", pts)
}

fn frame(cloud: PointCloud, output_from_camera: Isometry) -> SyncedFrame {
    SyncedFrame {
        stamp: Stamp(10),
        rgb: Image::filled(W, H, 3, 90u8),
        camera_info: info(),
        cloud,
        camera_from_cloud: camera_from_lidar(),
        output_from_camera,
        output_frame_id: "out".into(),
        down_camera: None,
    }
}

/// True range to the ground plane y = 1 along each pixel ray, class 1 (support) everywhere the
/// ray goes down, 255 elsewhere.
fn ground_truth() -> OracleTruth {
    let rays = PixelRays::new(&camera_from_info(&info()).unwrap());
    let hit: Vec<Option<f32>> = rays
        .rays_cam
        .iter()
        .map(|r| r.filter(|r| r[1] > 1e-3).map(|r| (1.0 / r[1]) as f32))
        .collect();
    let mut range = Image::filled(W, H, 1, f32::NAN);
    let mut class = Image::filled(W, H, 1, 255u8);
    for (i, h) in hit.iter().enumerate() {
        if let Some(r) = h {
            range.data[i] = *r;
            class.data[i] = 1;
        }
    }
    OracleTruth {
        range_m: range,
        class,
    }
}

#[test]
fn passthrough_returns_the_raw_cloud() {
    let raw = lidar_cloud();
    let finite: Vec<[f32; 3]> = raw
        .xyz
        .iter()
        .copied()
        .filter(|p| p.iter().all(|v| v.is_finite()))
        .collect();

    // Output in the LiDAR's own frame: every finite raw point comes back where it was (up to
    // the f64 round trip lidar → camera → lidar, far below the f32 resolution of 1e-7 m at 1 m).
    let mut f = OnlineFilter::new(&info(), OnlineConfig::default(), Box::new(PassThrough)).unwrap();
    let out = f
        .process(&frame(raw.clone(), camera_from_lidar().inverse()))
        .unwrap();
    assert_eq!(out.cloud.len(), finite.len());
    for (a, b) in out.cloud.xyz.iter().zip(&finite) {
        for k in 0..3 {
            assert!((a[k] - b[k]).abs() <= 1e-6, "{a:?} vs {b:?}");
        }
    }
    assert_eq!(out.cloud_report.fused_points, 0);
    assert_eq!(out.cloud_report.raw_replaced, 0);
    assert_eq!(out.cloud_report.raw_non_finite, 1);
    assert_eq!(out.cloud.frame_id, "out");
    assert_eq!(out.cloud.stamp, Stamp(10));
    // The mask says rigid everywhere and ŷ = x_d.
    assert!(out.mask.data.iter().all(|&c| c == 0));
    assert_eq!(out.range_m.data, out.fused.raw_range_m.data);
    assert!(out.range_m.data.iter().filter(|&&r| r > 0.0).count() > 100);

    // A cloud already in the camera frame with identity transforms: bit-exact.
    let cam_cloud = PointCloud::unorganised(
        Stamp(7),
        "cam",
        finite
            .iter()
            .map(|p| {
                let q = camera_from_lidar()
                    * nalgebra::Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
                [q.x as f32, q.y as f32, q.z as f32]
            })
            .collect(),
    );
    let mut fr = frame(cam_cloud.clone(), Isometry::identity());
    fr.camera_from_cloud = Isometry::identity();
    let out = f.process(&fr).unwrap();
    assert_eq!(out.cloud.xyz, cam_cloud.xyz);
}

#[test]
fn oracle_moves_support_points_onto_the_true_ground() {
    let (oracle, feed) = Oracle::new();
    let mut f = OnlineFilter::new(&info(), OnlineConfig::default(), Box::new(oracle)).unwrap();
    feed.push(Stamp(10), ground_truth()).unwrap();
    let out = f
        .process(&frame(lidar_cloud(), Isometry::identity()))
        .unwrap();
    let class = out.cloud.channel("class").unwrap();
    let raw_range = out.cloud.channel("raw_range").unwrap();
    let in_fov = out.cloud.channel("in_fov").unwrap();
    let mut moved = 0;
    for (k, p) in out.cloud.xyz.iter().enumerate() {
        if class[k] == 1.0 {
            // On the ground (y = 1 m in the camera frame), farther than the grass top it
            // replaced (the pixel's LiDAR range).
            assert!((p[1] - 1.0).abs() < 1e-4, "{p:?}");
            let r = (p[0].hypot(p[1])).hypot(p[2]);
            assert!(r > raw_range[k], "{r} vs {}", raw_range[k]);
            assert_eq!(in_fov[k], 1.0);
            moved += 1;
        } else {
            // Only the point behind the camera passes through: (0, 0, −3) in the LiDAR frame
            // is (0.1, 0, −3) in the camera frame (the roll is about the axis through it).
            assert_eq!((*p, class[k], in_fov[k]), ([0.1, 0.0, -3.0], 255.0, 0.0));
        }
    }
    assert_eq!(moved, out.cloud_report.fused_points);
    assert!(moved > 100, "{:?}", out.cloud_report);
    assert_eq!(out.cloud_report.raw_passed_through, 1);
    assert!(out.mask.data.contains(&1));

    // The next frame without truth is a network error naming the stamp.
    let err = f
        .process(&frame(lidar_cloud(), Isometry::identity()))
        .unwrap_err();
    assert!(matches!(err, FuseError::Net { stamp_ns: 10, .. }), "{err}");
}

#[test]
fn bad_frames_are_typed_errors() {
    let mut f = OnlineFilter::new(&info(), OnlineConfig::default(), Box::new(PassThrough)).unwrap();
    let mut fr = frame(lidar_cloud(), Isometry::identity());
    fr.rgb = Image::filled(W - 1, H, 3, 0u8);
    assert!(matches!(
        f.process(&fr).unwrap_err(),
        FuseError::FrameMismatch {
            name: "rgb",
            expected_width: W,
            ..
        }
    ));
    let mut fr = frame(lidar_cloud(), Isometry::identity());
    fr.camera_from_cloud = Isometry::translation(f64::NAN, 0.0, 0.0);
    assert!(matches!(
        f.process(&fr).unwrap_err(),
        FuseError::NonFiniteTransform {
            name: "camera_from_cloud",
            ..
        }
    ));

    // A network that returns the wrong size.
    struct Half;
    impl SupportNet for Half {
        fn infer(&mut self, input: &NetInput<'_>) -> spf_fuse::Result<NetOutput> {
            let img = Image::filled(input.rgb.width / 2, input.rgb.height, 1, 0.0f32);
            Ok(NetOutput {
                range_m: img.clone(),
                support_probability: img,
                range_std_m: None,
            })
        }
    }
    let mut f = OnlineFilter::new(&info(), OnlineConfig::default(), Box::new(Half)).unwrap();
    assert!(matches!(
        f.process(&frame(lidar_cloud(), Isometry::identity()))
            .unwrap_err(),
        FuseError::FrameMismatch {
            name: "net.range_m",
            width: 32,
            ..
        }
    ));

    // Oracle truth of the wrong size.
    let (oracle, feed) = Oracle::new();
    let mut f = OnlineFilter::new(&info(), OnlineConfig::default(), Box::new(oracle)).unwrap();
    let mut t = ground_truth();
    t.class = Image::filled(W, H - 2, 1, 1u8);
    feed.push(Stamp(10), t).unwrap();
    assert!(matches!(
        f.process(&frame(lidar_cloud(), Isometry::identity()))
            .unwrap_err(),
        FuseError::FrameMismatch {
            name: "truth.class",
            ..
        }
    ));
}

/// A camera info with other intrinsics rebuilds the model: the same scene seen by a camera of
/// another size still gives a consistent output.
#[test]
fn a_new_camera_info_rebuilds_the_camera() {
    let mut f = OnlineFilter::new(&info(), OnlineConfig::default(), Box::new(PassThrough)).unwrap();
    let mut fr = frame(lidar_cloud(), Isometry::identity());
    fr.camera_info = CameraInfo::new(
        "cam",
        32,
        24,
        DistortionModel::Equidistant,
        [15.0, 15.0, 16.0, 12.0],
        vec![-0.01, 0.003, -0.001, 0.0002],
    );
    fr.rgb = Image::filled(32, 24, 3, 0u8);
    let out = f.process(&fr).unwrap();
    assert_eq!((out.mask.width, out.mask.height), (32, 24));
    assert_eq!(f.camera().intrinsics().width, 32);
}
