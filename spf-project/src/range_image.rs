//! LiDAR → sparse range image `x_d` (paper III-C): project every point, keep the nearest return
//! per pixel.

use nalgebra::Point3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use spf_types::{Image, ImageF32, Isometry, PointCloud};

use crate::camera::{Camera, CameraModel, ProjectionReject};
use crate::{ProjectError, Result};

/// Settings of [`range_image_from_cloud`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RangeImageConfig {
    /// Points closer to the camera centre than this (Euclidean range, m) are dropped (the robot's
    /// own body, lens dirt). Default 1.0 m: the reference drops points less than 1 m in front of
    /// the camera (along the optical axis, notes A7); spf uses the range so that the test means
    /// the same for a fisheye looking sideways.
    pub min_range_m: f64,
    /// Minimum number of points per rayon task (a throughput knob only: the result does not
    /// depend on it). Default 8192.
    pub chunk_points: usize,
}

impl Default for RangeImageConfig {
    fn default() -> Self {
        RangeImageConfig {
            min_range_m: 1.0,
            chunk_points: 8192,
        }
    }
}

impl RangeImageConfig {
    /// Check the values.
    ///
    /// # Errors
    /// [`ProjectError::InvalidConfig`] for a negative or NaN `min_range_m` or a zero chunk.
    pub fn validate(&self) -> Result<()> {
        if self.min_range_m.is_nan() || self.min_range_m < 0.0 {
            return Err(ProjectError::InvalidConfig {
                name: "min_range_m",
                value: self.min_range_m,
                expected: ">= 0 m",
            });
        }
        if self.chunk_points == 0 {
            return Err(ProjectError::InvalidConfig {
                name: "chunk_points",
                value: 0.0,
                expected: ">= 1",
            });
        }
        Ok(())
    }
}

/// What happened to the points of one cloud.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ProjectionReport {
    /// Points in the cloud.
    pub points: usize,
    /// Points with a NaN or infinite coordinate (no return), in the cloud or after transforming.
    pub non_finite: usize,
    /// Points closer than `min_range_m`.
    pub too_close: usize,
    /// Points behind the camera (outside the field of view for a fisheye).
    pub behind_camera: usize,
    /// Points beyond the one-to-one domain of the distortion model.
    pub beyond_distortion_domain: usize,
    /// Points projecting outside the image.
    pub outside_image: usize,
    /// Points that landed in the image (`pixels_written + occluded`).
    pub in_image: usize,
    /// Pixels that received a range.
    pub pixels_written: usize,
    /// Points in the image that lost the z-buffer to a nearer point in the same pixel.
    pub occluded: usize,
}

/// Outcome of one point: its pixel index and range, or why not.
type PointOutcome = std::result::Result<(u32, f32), Dropped>;

#[derive(Debug, Clone, Copy)]
enum Dropped {
    TooClose,
    Reject(ProjectionReject),
}

/// Project a cloud into a camera and keep the nearest return per pixel.
///
/// `cam_from_cloud` maps the cloud's frame (`cloud.frame_id`) to the camera optical frame. Each
/// finite point is moved into the camera frame, dropped if its range (Euclidean distance from the
/// camera centre, m — not z) is below `min_range_m`, projected through the model (distortion
/// included) and assigned to the pixel whose centre is nearest. Several points in one pixel: the
/// smallest range wins (a z-buffer on range). The result is the same whatever the thread count.
///
/// The image is `f32` range in metres, one channel, `camera.width() × camera.height()`, with
/// **0 meaning "no return"**; its `stamp` is the cloud's.
///
/// # Errors
/// [`ProjectError::InvalidConfig`] for a bad config.
pub fn range_image_from_cloud(
    cloud: &PointCloud,
    cam_from_cloud: &Isometry,
    camera: &Camera,
    config: &RangeImageConfig,
) -> Result<(ImageF32, ProjectionReport)> {
    config.validate()?;
    let min_range_m = config.min_range_m;
    let width = camera.width();
    let intrinsics = *camera.intrinsics();
    let outcomes: Vec<PointOutcome> = cloud
        .xyz
        .par_iter()
        .with_min_len(config.chunk_points)
        .map(|p| {
            let p_cloud = Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
            if !(p_cloud.x.is_finite() && p_cloud.y.is_finite() && p_cloud.z.is_finite()) {
                return Err(Dropped::Reject(ProjectionReject::NonFinite));
            }
            let p_cam = cam_from_cloud * p_cloud;
            let range_m = p_cam.coords.norm();
            // A range that rounds to 0 in f32 would read as "no return": count it as too close.
            if range_m < min_range_m || (range_m as f32) <= 0.0 {
                return Err(Dropped::TooClose);
            }
            let uv = camera
                .project_local([p_cam.x, p_cam.y, p_cam.z])
                .map_err(Dropped::Reject)?;
            let (row, col) = intrinsics
                .pixel_of(uv)
                .ok_or(Dropped::Reject(ProjectionReject::OutsideImage))?;
            Ok((row * width + col, range_m as f32))
        })
        .collect();

    let mut image = Image::filled(width, camera.height(), 1, 0.0f32);
    image.stamp = cloud.stamp;
    let mut report = ProjectionReport {
        points: cloud.len(),
        ..Default::default()
    };
    for outcome in outcomes {
        match outcome {
            Ok((index, range_m)) => {
                report.in_image += 1;
                let px = &mut image.data[index as usize];
                if *px == 0.0 {
                    report.pixels_written += 1;
                    *px = range_m;
                } else if range_m < *px {
                    *px = range_m;
                }
            }
            Err(Dropped::TooClose) => report.too_close += 1,
            Err(Dropped::Reject(reason)) => match reason {
                ProjectionReject::NonFinite => report.non_finite += 1,
                ProjectionReject::BehindCamera => report.behind_camera += 1,
                ProjectionReject::BeyondDistortionDomain => report.beyond_distortion_domain += 1,
                ProjectionReject::OutsideImage => report.outside_image += 1,
                // Projection never iterates; counted with the domain rejects should a model do so.
                ProjectionReject::NotConverged => report.beyond_distortion_domain += 1,
            },
        }
    }
    report.occluded = report.in_image - report.pixels_written;
    Ok((image, report))
}
