//! Back-projection of a range image to 3-D points (paper III-C: the filtered depth image is
//! re-projected to the filtered point cloud `P̂`) — the exact inverse of
//! [`crate::range_image_from_cloud`] for points on pixel-centre rays.

use nalgebra::Point3;
use rayon::prelude::*;
use spf_types::{ImageF32, Isometry};

use crate::rays::PixelRays;
use crate::{ProjectError, Result};

/// Points of a range image: pixel `(row, col)` with range `ρ > 0` (finite) becomes
/// `target_from_cam · (ρ · ray(col, row))`, the ray being the unit ray through the pixel centre.
///
/// Pixels with 0, a negative or non-finite value, or without a ray (outside a fisheye's image
/// circle) give no point. Points come in row-major pixel order. Pass `Isometry::identity()` for
/// points in the camera optical frame.
///
/// # Errors
/// [`ProjectError::ImageMismatch`] when the image is not `rays.width × rays.height × 1`.
pub fn points_from_range_image(
    range_m: &ImageF32,
    rays: &PixelRays,
    target_from_cam: &Isometry,
) -> Result<Vec<[f32; 3]>> {
    Ok(
        points_and_pixels_from_range_image(range_m, rays, target_from_cam)?
            .into_iter()
            .map(|(_, p)| p)
            .collect(),
    )
}

/// As [`points_from_range_image`], with each point's row-major pixel index
/// (`row * width + col`), so that per-pixel data (class, colour) can follow the point.
///
/// # Errors
/// [`ProjectError::ImageMismatch`] when the image is not `rays.width × rays.height × 1`.
pub fn points_and_pixels_from_range_image(
    range_m: &ImageF32,
    rays: &PixelRays,
    target_from_cam: &Isometry,
) -> Result<Vec<(u32, [f32; 3])>> {
    if range_m.width != rays.width
        || range_m.height != rays.height
        || range_m.channels != 1
        || range_m.data.len() != rays.rays_cam.len()
    {
        return Err(ProjectError::ImageMismatch {
            width: range_m.width,
            height: range_m.height,
            channels: range_m.channels,
            expected_width: rays.width,
            expected_height: rays.height,
        });
    }
    let width = rays.width as usize;
    let per_row: Vec<Vec<(u32, [f32; 3])>> = range_m
        .data
        .par_chunks(width)
        .zip(rays.rays_cam.par_chunks(width))
        .enumerate()
        .map(|(row, (ranges, row_rays))| {
            let mut out = Vec::new();
            for (col, (&rho, ray)) in ranges.iter().zip(row_rays).enumerate() {
                let Some(d) = ray else { continue };
                if !(rho > 0.0 && rho.is_finite()) {
                    continue;
                }
                let rho = f64::from(rho);
                let p = target_from_cam * Point3::new(rho * d[0], rho * d[1], rho * d[2]);
                out.push((
                    (row * width + col) as u32,
                    [p.x as f32, p.y as f32, p.z as f32],
                ));
            }
            out
        })
        .collect();
    Ok(per_row.into_iter().flatten().collect())
}
