//! Per-pixel unit rays of a camera, computed once (undistortion is the expensive part of ray
//! casting and back-projection, and it does not change between frames).

use std::sync::OnceLock;

use rayon::prelude::*;

use crate::camera::{Camera, CameraModel};
use crate::raycast::raster::RayBins;

/// Unit rays in the camera optical frame through every pixel centre, row-major.
///
/// Pixels whose ray the model cannot give (outside a fisheye's image circle, undistortion not
/// converged) hold `None`.
///
/// The first label image cast through these rays also sorts them into the ray-space bins of
/// the rasteriser ([`crate::RaycastMethod::Raster`]); that table is kept with the rays, so do not
/// change `rays_cam` after casting (build a new `PixelRays` instead).
#[derive(Debug, Clone)]
pub struct PixelRays {
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// `height * width` rays, row-major; `rays_cam[row * width + col]` goes through
    /// `(u, v) = (col, row)`.
    pub rays_cam: Vec<Option<[f64; 3]>>,
    /// Ray-space bins of the rasteriser, built on first use.
    bins: OnceLock<RayBins>,
}

impl PartialEq for PixelRays {
    fn eq(&self, other: &Self) -> bool {
        self.width == other.width && self.height == other.height && self.rays_cam == other.rays_cam
    }
}

impl PixelRays {
    /// Unproject every pixel centre of `camera` (in parallel over rows).
    pub fn new(camera: &Camera) -> Self {
        let (width, height) = (camera.width(), camera.height());
        let mut rays_cam = vec![None; width as usize * height as usize];
        rays_cam
            .par_chunks_mut(width as usize)
            .enumerate()
            .for_each(|(row, out)| {
                for (col, ray) in out.iter_mut().enumerate() {
                    *ray = camera.unproject([col as f64, row as f64]).ok();
                }
            });
        PixelRays {
            width,
            height,
            rays_cam,
            bins: OnceLock::new(),
        }
    }

    /// The rays sorted into ray-space bins (built on the first call).
    pub(crate) fn bins(&self) -> &RayBins {
        self.bins.get_or_init(|| RayBins::new(&self.rays_cam))
    }

    /// Ray through pixel `(row, col)`, if any.
    #[inline]
    pub fn ray(&self, row: u32, col: u32) -> Option<[f64; 3]> {
        self.rays_cam[row as usize * self.width as usize + col as usize]
    }

    /// Number of pixels that have a ray.
    pub fn valid_count(&self) -> usize {
        self.rays_cam.iter().filter(|r| r.is_some()).count()
    }
}
