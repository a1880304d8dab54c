use nalgebra::Point3;
use spf_project::{Camera, CameraModel, PixelRays, points_and_pixels_from_range_image};
use spf_types::{Isometry, PointCloud};

use crate::error::{FuseError, Result};
use crate::fuse::FusedImage;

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
    /// Points back-projected from the fused range image (one per fused pixel).
    pub fused_points: usize,
    /// Raw points replaced by the fused point of their pixel.
    pub raw_replaced: usize,
    /// Raw points passed through unchanged (outside the image, behind the camera, beyond the
    /// fusion range, or on a pixel without a fused value).
    pub raw_passed_through: usize,
    /// Raw points with a non-finite coordinate (dropped, as they carry no measurement).
    pub raw_non_finite: usize,
}

/// The filtered point cloud P̂ of one frame: every fused pixel back-projected along its pixel
/// ray (distortion included) into `frame`, followed by every raw point whose pixel has no
/// fused value, unchanged (moved into `frame` only). Channels: `class` (0 rigid, 1 support,
/// 255 raw pass-through), `range_std_m` (NaN where not predicted), `raw_range_m` (the pixel's
/// LiDAR range; for pass-through points their own range from the camera), and `filtered` (1 for
/// fused points, 0 for pass-through) so consumers can tell them apart.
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
    let mut report = FilteredCloudReport::default();
    let fused_pts =
        points_and_pixels_from_range_image(&fused.range_m, rays, &frame.target_from_cam)?;
    let n_est = fused_pts.len() + raw_cloud.len() / 4;
    let mut xyz = Vec::with_capacity(n_est);
    let (mut class, mut std, mut raw_r, mut filtered) = (
        Vec::with_capacity(n_est),
        Vec::with_capacity(n_est),
        Vec::with_capacity(n_est),
        Vec::with_capacity(n_est),
    );
    for (pixel, p) in &fused_pts {
        let i = *pixel as usize;
        xyz.push(*p);
        class.push(fused.class.data[i] as f32);
        std.push(fused.range_std_m.data[i]);
        raw_r.push(fused.raw_range_m.data[i]);
        filtered.push(1.0);
    }
    report.fused_points = fused_pts.len();
    let has_value = |i: usize| fused.range_m.data[i] > 0.0 && fused.range_m.data[i].is_finite();
    let target_from_cloud = frame.target_from_cam * cam_from_cloud;
    let intrinsics = *camera.intrinsics();
    for p in &raw_cloud.xyz {
        if !p.iter().all(|v| v.is_finite()) {
            report.raw_non_finite += 1;
            continue;
        }
        let p_cloud = Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
        let p_cam = cam_from_cloud * p_cloud;
        let pixel = camera
            .project_local([p_cam.x, p_cam.y, p_cam.z])
            .ok()
            .and_then(|uv| intrinsics.pixel_of(uv));
        if let Some((row, col)) = pixel
            && has_value((row * w + col) as usize)
        {
            report.raw_replaced += 1;
            continue;
        }
        let q = target_from_cloud * p_cloud;
        xyz.push([q.x as f32, q.y as f32, q.z as f32]);
        class.push(255.0);
        std.push(f32::NAN);
        raw_r.push(p_cam.coords.norm() as f32);
        filtered.push(0.0);
        report.raw_passed_through += 1;
    }
    let n = xyz.len();
    let cloud = PointCloud {
        stamp: fused.range_m.stamp,
        frame_id: frame.frame_id.clone(),
        width: n as u32,
        height: 1,
        xyz,
        channels: vec![
            ("class".into(), class),
            ("range_std_m".into(), std),
            ("raw_range_m".into(), raw_r),
            ("filtered".into(), filtered),
        ],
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
        let (pc, report) =
            filtered_cloud(&fused, &cam, &rays, &cloud, &Isometry::identity(), &frame).unwrap();
        assert!(report.fused_points > 50);
        assert_eq!(report.raw_non_finite, 1);
        assert_eq!(report.raw_passed_through, 1);
        assert_eq!(report.fused_points + report.raw_passed_through, pc.len());
        let filtered = pc.channel("filtered").unwrap();
        for (p, f) in pc.xyz.iter().zip(filtered) {
            if *f == 1.0 {
                assert!(
                    (p[1] - 1.0).abs() < 1e-4,
                    "fused point {p:?} not on the ground"
                );
            } else {
                assert_eq!(*p, [0.0, 0.0, -3.0]);
            }
        }
    }
}
