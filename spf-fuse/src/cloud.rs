use nalgebra::Point3;
use rayon::prelude::*;
use spf_project::{Camera, CameraModel, PixelRays, points_and_pixels_from_range_image};
use spf_types::{Image, Isometry, PointCloud};

use crate::error::{FuseError, Result};
use crate::fuse::FusedImage;

/// Class value of a raw point that no fused pixel represents (outside the image, too close,
/// beyond the fusion range, or on a pixel without a fused value).
pub const CLASS_PASS_THROUGH: u8 = 255;

/// Names of the per-point channels of the filtered cloud, in order (after x, y, z).
pub const CHANNELS: [&str; 4] = ["class", "range_std", "raw_range", "in_fov"];

/// The frame the filtered cloud is expressed in.
#[derive(Debug, Clone, PartialEq)]
pub struct CloudFrame {
    /// Frame id written into the cloud (`camera_optical`, `base`, `odom`, …).
    pub frame_id: String,
    /// `target_from_cam` at the image stamp (identity for the camera frame).
    pub target_from_cam: Isometry,
}

/// Counts of what happened to the points of one frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct FilteredCloudReport {
    /// Points back-projected from the fused range image: one per *moved* pixel (a support
    /// pixel, or with [`crate::FuseMode::Soft`] a rigid pixel whose blended range differs from
    /// the LiDAR's).
    pub fused_points: usize,
    /// Raw points replaced by the fused point of their (moved) pixel.
    pub raw_replaced: usize,
    /// Raw points kept unchanged on rigid pixels (class 0).
    pub raw_kept_rigid: usize,
    /// Raw points passed through unchanged with class 255: outside the image (`in_fov` = 0) or
    /// inside it without a fused value (too close, beyond the fusion range, …; `in_fov` = 1).
    pub raw_passed_through: usize,
    /// Raw points with a non-finite coordinate (dropped, as they carry no measurement).
    pub raw_non_finite: usize,
}

/// What one raw point becomes.
#[derive(Debug, Clone, Copy)]
enum RawFate {
    NonFinite,
    Replaced,
    /// Kept: output point (target frame), class, its range from the camera (m), in FoV.
    Kept([f32; 3], u8, f32, bool),
}

/// The filtered point cloud P̂ of one frame (paper eq. 3 back-projected), a drop-in
/// replacement for the raw cloud:
///
/// - every *moved* pixel (support, or a soft-fused rigid pixel whose range changed) becomes one
///   point at its fused range along its pixel ray (distortion included), and the raw points of
///   that pixel that the range image represents (range ≥ `min_range_m`) are dropped;
/// - every other finite raw point is kept unchanged (only moved into `frame`): on a rigid pixel
///   with class 0, elsewhere with class 255 — outside the image (`in_fov` = 0), or inside it on
///   a pixel without a fused value or closer than `min_range_m` (`in_fov` = 1).
///
/// So when nothing is moved (every pixel rigid, range = raw) the output is the raw cloud's
/// finite points, in order. Points come first the fused ones (row-major pixel order), then the
/// kept raw points (cloud order). Channels ([`CHANNELS`]): `class` (0 rigid, 1 support, 255
/// pass-through), `range_std` (predicted range std, m; NaN where not predicted), `raw_range`
/// (m: the pixel's LiDAR range x_d for fused points, 0 where the pixel had none; for raw points
/// their own range from the camera centre) and `in_fov` (1 inside the image, 0 outside).
///
/// `min_range_m` must be the range-image projection's (`RangeImageConfig::min_range_m`).
///
/// # Errors
/// [`FuseError::SizeMismatch`] when the fused image and the camera disagree in size.
pub fn filtered_cloud(
    fused: &FusedImage,
    camera: &Camera,
    rays: &PixelRays,
    raw_cloud: &PointCloud,
    cam_from_cloud: &Isometry,
    frame: &CloudFrame,
    min_range_m: f64,
) -> Result<(PointCloud, FilteredCloudReport)> {
    let (w, h) = (camera.width(), camera.height());
    for (name, img) in [
        ("range_m", &fused.range_m),
        ("raw_range_m", &fused.raw_range_m),
        ("range_std_m", &fused.range_std_m),
    ] {
        if img.width != w || img.height != h || img.data.len() != w as usize * h as usize {
            return Err(FuseError::SizeMismatch {
                name,
                width: img.width,
                height: img.height,
                channels: img.channels,
                expected_width: w,
                expected_height: h,
            });
        }
    }
    if fused.class.data.len() != w as usize * h as usize {
        return Err(FuseError::SizeMismatch {
            name: "class",
            width: fused.class.width,
            height: fused.class.height,
            channels: fused.class.channels,
            expected_width: w,
            expected_height: h,
        });
    }
    let has_value = |i: usize| fused.range_m.data[i] > 0.0 && fused.range_m.data[i].is_finite();
    let moved = |i: usize| {
        has_value(i)
            && (fused.class.data[i] == 1 || fused.range_m.data[i] != fused.raw_range_m.data[i])
    };
    // Back-project the moved pixels only (rigid pixels keep their raw points exactly).
    let moved_range = Image {
        data: (0..fused.range_m.data.len())
            .map(|i| if moved(i) { fused.range_m.data[i] } else { 0.0 })
            .collect(),
        ..fused.range_m.clone()
    };
    let fused_pts = points_and_pixels_from_range_image(&moved_range, rays, &frame.target_from_cam)?;

    let target_from_cloud = frame.target_from_cam * cam_from_cloud;
    let intrinsics = *camera.intrinsics();
    let fates: Vec<RawFate> = raw_cloud
        .xyz
        .par_iter()
        .with_min_len(4096)
        .map(|p| {
            if !p.iter().all(|v| v.is_finite()) {
                return RawFate::NonFinite;
            }
            let p_cloud = Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
            let p_cam = cam_from_cloud * p_cloud;
            let range_m = p_cam.coords.norm();
            let pixel = camera
                .project_local([p_cam.x, p_cam.y, p_cam.z])
                .ok()
                .and_then(|uv| intrinsics.pixel_of(uv))
                .map(|(row, col)| (row * w + col) as usize);
            let class = match pixel {
                Some(i) if moved(i) && range_m >= min_range_m => return RawFate::Replaced,
                Some(i) if has_value(i) && fused.class.data[i] == 0 && range_m >= min_range_m => 0,
                _ => CLASS_PASS_THROUGH,
            };
            let q = target_from_cloud * p_cloud;
            RawFate::Kept(
                [q.x as f32, q.y as f32, q.z as f32],
                class,
                range_m as f32,
                pixel.is_some(),
            )
        })
        .collect();

    let mut report = FilteredCloudReport {
        fused_points: fused_pts.len(),
        ..Default::default()
    };
    let n_est = fused_pts.len() + raw_cloud.len();
    let mut xyz = Vec::with_capacity(n_est);
    let (mut class, mut std, mut raw_r, mut in_fov) = (
        Vec::with_capacity(n_est),
        Vec::with_capacity(n_est),
        Vec::with_capacity(n_est),
        Vec::with_capacity(n_est),
    );
    for (pixel, p) in &fused_pts {
        let i = *pixel as usize;
        xyz.push(*p);
        class.push(f32::from(fused.class.data[i]));
        std.push(fused.range_std_m.data[i]);
        raw_r.push(fused.raw_range_m.data[i]);
        in_fov.push(1.0);
    }
    for fate in fates {
        match fate {
            RawFate::NonFinite => report.raw_non_finite += 1,
            RawFate::Replaced => report.raw_replaced += 1,
            RawFate::Kept(p, c, r, fov) => {
                if c == 0 {
                    report.raw_kept_rigid += 1;
                } else {
                    report.raw_passed_through += 1;
                }
                xyz.push(p);
                class.push(f32::from(c));
                std.push(f32::NAN);
                raw_r.push(r);
                in_fov.push(if fov { 1.0 } else { 0.0 });
            }
        }
    }
    let n = xyz.len();
    let cloud = PointCloud {
        stamp: fused.range_m.stamp,
        frame_id: frame.frame_id.clone(),
        width: n as u32,
        height: 1,
        xyz,
        channels: CHANNELS
            .iter()
            .map(|s| s.to_string())
            .zip([class, std, raw_r, in_fov])
            .collect(),
    };
    Ok((cloud, report))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{FuseConfig, NetOutput, fuse};
    use spf_project::{RangeImageConfig, camera_from_info, range_image_from_cloud};
    use spf_types::{CameraInfo, DistortionModel, Image, Stamp};

    fn camera() -> Camera {
        camera_from_info(&CameraInfo::new(
            "cam",
            64,
            48,
            DistortionModel::Equidistant,
            [30.0, 30.0, 32.0, 24.0],
            vec![-0.01, 0.003, -0.001, 0.0002],
        ))
        .unwrap()
    }

    /// Grass tops 0.3 m above a flat ground 1 m below the camera; the "network" says support
    /// everywhere and predicts the true ground range along each pixel ray: every fused point
    /// must lie on the ground (y = 1 in the camera frame), and a point behind the camera passes
    /// through unchanged.
    #[test]
    fn support_points_move_onto_the_predicted_surface_along_their_pixel_ray() {
        let cam = camera();
        let rays = PixelRays::new(&cam);
        let mut pts = Vec::new();
        for i in 0..20 {
            for j in 0..10 {
                pts.push([-2.0 + i as f32 * 0.2, 0.7, 1.5 + j as f32 * 0.3]); // grass tops, y = 0.7
            }
        }
        pts.push([0.0, 0.0, -3.0]); // behind the camera
        pts.push([f32::NAN; 3]);
        let cloud = PointCloud::unorganised(Stamp(1), "cam", pts);
        let (x_d, _) = range_image_from_cloud(
            &cloud,
            &Isometry::identity(),
            &cam,
            &RangeImageConfig::default(),
        )
        .unwrap();
        // Prediction: range to the plane y = 1 along each pixel ray.
        let pred: Vec<f32> = rays
            .rays_cam
            .iter()
            .map(|r| {
                r.filter(|r| r[1] > 1e-6)
                    .map_or(0.0, |r| (1.0 / r[1]) as f32)
            })
            .collect();
        let out = NetOutput {
            range_m: Image {
                data: pred,
                ..x_d.clone()
            },
            support_probability: Image {
                data: vec![1.0; x_d.data.len()],
                ..x_d.clone()
            },
            range_std_m: None,
        };
        let fused = fuse(
            &x_d,
            &out,
            &FuseConfig {
                max_range_m: 50.0,
                ..Default::default()
            },
        )
        .unwrap();
        let frame = CloudFrame {
            frame_id: "cam".into(),
            target_from_cam: Isometry::identity(),
        };
        let (pc, report) = filtered_cloud(
            &fused,
            &cam,
            &rays,
            &cloud,
            &Isometry::identity(),
            &frame,
            1.0,
        )
        .unwrap();
        assert!(report.fused_points > 50);
        assert_eq!(report.raw_non_finite, 1);
        assert_eq!(report.raw_passed_through, 1);
        assert_eq!(report.raw_kept_rigid, 0);
        // Every finite grass point is represented by the fused point of its pixel.
        assert_eq!(report.raw_replaced + report.raw_passed_through, 201);
        assert_eq!(report.fused_points + report.raw_passed_through, pc.len());
        let class = pc.channel("class").unwrap();
        let in_fov = pc.channel("in_fov").unwrap();
        for ((p, c), f) in pc.xyz.iter().zip(class).zip(in_fov) {
            if *c == 1.0 {
                assert!(
                    (p[1] - 1.0).abs() < 1e-4,
                    "fused point {p:?} not on the ground"
                );
                assert_eq!(*f, 1.0);
            } else {
                assert_eq!((*p, *c, *f), ([0.0, 0.0, -3.0], 255.0, 0.0));
            }
        }
    }

    /// Every pixel rigid with the raw range (what `PassThrough` predicts): nothing moves, so
    /// the output is the raw cloud's finite points, bit for bit and in order, with the cloud's
    /// channels: class 0 on covered pixels, 255 elsewhere; in_fov 0 only behind the camera.
    #[test]
    fn all_rigid_at_the_raw_range_returns_the_raw_cloud() {
        let cam = camera();
        let rays = PixelRays::new(&cam);
        let mut pts = Vec::new();
        for i in 0..30 {
            for j in 0..12 {
                // Several points per pixel at the far end (z-buffer losers must be kept too).
                pts.push([
                    -2.0 + i as f32 * 0.13,
                    0.4 + j as f32 * 0.05,
                    1.2 + j as f32 * 0.9,
                ]);
            }
        }
        pts.push([0.0, 0.0, -3.0]); // behind the camera
        pts.push([0.0, 0.1, 0.5]); // in view, closer than min_range_m
        pts.push([f32::NAN, 0.0, 1.0]);
        pts.push([0.5, 0.2, 14.0]); // in view, beyond max_range_m
        let cloud = PointCloud::unorganised(Stamp(1), "cam", pts.clone());
        let (x_d, _) = range_image_from_cloud(
            &cloud,
            &Isometry::identity(),
            &cam,
            &RangeImageConfig::default(),
        )
        .unwrap();
        let out = NetOutput {
            range_m: x_d.clone(),
            support_probability: Image {
                data: vec![0.0; x_d.data.len()],
                ..x_d.clone()
            },
            range_std_m: None,
        };
        let fused = fuse(&x_d, &out, &FuseConfig::default()).unwrap();
        let frame = CloudFrame {
            frame_id: "cam".into(),
            target_from_cam: Isometry::identity(),
        };
        let (pc, report) = filtered_cloud(
            &fused,
            &cam,
            &rays,
            &cloud,
            &Isometry::identity(),
            &frame,
            1.0,
        )
        .unwrap();
        let finite: Vec<[f32; 3]> = pts
            .iter()
            .copied()
            .filter(|p| p.iter().all(|v| v.is_finite()))
            .collect();
        assert_eq!(pc.xyz, finite);
        assert_eq!((report.fused_points, report.raw_replaced), (0, 0));
        assert_eq!(report.raw_non_finite, 1);
        let class = pc.channel("class").unwrap();
        let in_fov = pc.channel("in_fov").unwrap();
        let n = finite.len();
        // The last three finite points: behind, too close, too far.
        assert_eq!(&class[n - 3..], &[255.0, 255.0, 255.0]);
        assert_eq!(&in_fov[n - 3..], &[0.0, 1.0, 1.0]);
        assert!(report.raw_kept_rigid > 250, "{report:?}");
        assert_eq!(report.raw_kept_rigid + report.raw_passed_through, n);
        // raw_range is each point's own range from the camera.
        let raw_range = pc.channel("raw_range").unwrap();
        for (p, r) in pc.xyz.iter().zip(raw_range) {
            let want = (p[0] as f64).hypot(p[1] as f64).hypot(p[2] as f64) as f32;
            assert!((r - want).abs() < 1e-5);
        }
    }
}
