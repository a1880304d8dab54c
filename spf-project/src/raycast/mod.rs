//! Support-surface ray casting (paper III-B.3): one ray per pixel against the GP height map →
//! range label `y_de`, the variance of the hit cell, and the validity mask `σ ≤ τ_max`.
//!
//! - [`surface`](crate::raycast::surface): the height map as a triangulated surface with block height bounds.
//! - [`dda`](crate::raycast::dda): casting one ray (two-level Amanatides–Woo walk, exact triangle test).
//! - `raster`: a whole image at once (the surface drawn in ray space, the same exact test per
//!   candidate pixel); the default, [`RaycastMethod::Raster`].

pub mod dda;
pub(crate) mod raster;
pub mod surface;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use spf_types::{GridMap, Image, ImageF32, ImageU8, Isometry};

use crate::camera::Camera;
use crate::rays::PixelRays;
use crate::{ProjectError, Result};
use dda::RayHit;
use surface::SupportSurface;

/// Settings of [`raycast_support`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RaycastConfig {
    /// Layer with the support-surface height, m. Default `elevation`.
    pub elevation_layer: String,
    /// Layer with the GP uncertainty of each cell. Default `variance`. (In the reference this is
    /// a GP standard deviation in metres under the name "variance", notes A6.4; the threshold
    /// below is compared with whatever the layer holds.)
    pub variance_layer: String,
    /// τ_max: a pixel label is valid where the hit cell's variance is ≤ this. Default 0.03, the
    /// paper's value (IV-A, "variance lower than τ_max = 0.03").
    pub max_variance: f64,
    /// Rays stop here, m. Default 10 m: the reference's self-generated labels kept ranges
    /// below 10 m (notes A8, `0.001 < label < 10`), the paper evaluates within 5 m, and the GP
    /// maps of footholds degrade beyond (localisation drift, paper IV-B). Use `f64::INFINITY`
    /// for the reference's unbounded cast.
    pub max_range_m: f64,
    /// How the image is computed. Both give the same labels up to rounding. Default `raster`.
    pub method: RaycastMethod,
}

/// How [`raycast_support_with`] computes an image.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RaycastMethod {
    /// Draw the surface in ray space with an exact test per candidate pixel (cost grows with
    /// the number of quads in view, not with the ranges); rays more than 80° off the optical
    /// axis, and images taken within 0.6 mm of the surface, fall back to the DDA.
    #[default]
    Raster,
    /// One grid walk per pixel ([`SupportSurface::cast_ray`]).
    Dda,
}

impl Default for RaycastConfig {
    fn default() -> Self {
        RaycastConfig {
            elevation_layer: "elevation".to_owned(),
            variance_layer: "variance".to_owned(),
            max_variance: 0.03,
            max_range_m: 10.0,
            method: RaycastMethod::Raster,
        }
    }
}

impl RaycastConfig {
    /// Check the values.
    ///
    /// # Errors
    /// [`ProjectError::InvalidConfig`] for a NaN `max_variance` or a non-positive `max_range_m`.
    pub fn validate(&self) -> Result<()> {
        if self.max_variance.is_nan() {
            return Err(ProjectError::InvalidConfig {
                name: "max_variance",
                value: self.max_variance,
                expected: "a number",
            });
        }
        if self.max_range_m.is_nan() || self.max_range_m <= 0.0 {
            return Err(ProjectError::InvalidConfig {
                name: "max_range_m",
                value: self.max_range_m,
                expected: "> 0 m",
            });
        }
        Ok(())
    }
}

/// Support-surface label of one image.
#[derive(Debug, Clone, PartialEq)]
pub struct SupportLabel {
    /// Range from the camera centre to the surface along each pixel ray, m; 0 where the ray has
    /// no hit (miss, unknown quad, no ray). Hits are kept whatever their variance: mask with
    /// `valid` (or use [`SupportLabel::masked_range_m`]).
    pub range_m: ImageF32,
    /// Variance layer value of the cell containing the hit point; NaN where there is no hit.
    pub variance: ImageF32,
    /// 1 where the pixel has a hit with `variance ≤ τ_max`, else 0.
    pub valid: ImageU8,
    /// Counts per outcome.
    pub report: RaycastReport,
}

impl SupportLabel {
    /// `y_de`: the range where `valid`, 0 elsewhere.
    pub fn masked_range_m(&self) -> ImageF32 {
        let mut out = self.range_m.clone();
        for (r, &v) in out.data.iter_mut().zip(&self.valid.data) {
            if v == 0 {
                *r = 0.0;
            }
        }
        out
    }
}

/// What happened to the rays of one image.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct RaycastReport {
    /// Pixels.
    pub pixels: usize,
    /// Pixels without a ray (outside the camera model's domain).
    pub no_ray: usize,
    /// Rays that hit the surface.
    pub hits: usize,
    /// Rays that left the map or reached `max_range_m` without a hit.
    pub misses: usize,
    /// Rays stopped by an unknown quad.
    pub unknown: usize,
    /// Hits whose variance is above `τ_max` or unknown.
    pub above_max_variance: usize,
    /// Valid label pixels (`hits − above_max_variance`).
    pub valid: usize,
}

impl RaycastReport {
    fn add(mut self, other: RaycastReport) -> RaycastReport {
        self.pixels += other.pixels;
        self.no_ray += other.no_ray;
        self.hits += other.hits;
        self.misses += other.misses;
        self.unknown += other.unknown;
        self.above_max_variance += other.above_max_variance;
        self.valid += other.valid;
        self
    }
}

/// Ray-cast the support surface of `map` into a camera posed at `world_from_cam` (camera optical
/// frame → map frame).
///
/// Convenience for one image: prepares the surface and the pixel rays, then calls
/// [`raycast_support_with`]. For many images of one camera and one map, prepare both once.
///
/// # Errors
/// As [`RaycastConfig::validate`] and [`SupportSurface::from_grid_map`].
pub fn raycast_support(
    map: &GridMap,
    world_from_cam: &Isometry,
    camera: &Camera,
    config: &RaycastConfig,
) -> Result<SupportLabel> {
    config.validate()?;
    let surface =
        SupportSurface::from_grid_map(map, &config.elevation_layer, &config.variance_layer)?;
    let rays = PixelRays::new(camera);
    raycast_support_with(&surface, world_from_cam, &rays, config)
}

/// Ray-cast a prepared surface through prepared pixel rays (rayon over image rows).
///
/// Pixel `(row, col)`: the ray from the camera centre along `world_from_cam · ray(col, row)`;
/// the first crossing with the surface within `max_range_m` gives `range_m` (Euclidean, m) and
/// the variance of the cell containing the hit point (notes A6.4; the cell is one of the hit
/// quad's corners). See [`SupportSurface::cast_ray`] for misses and unknown quads. The output
/// images carry the map's stamp.
///
/// # Errors
/// As [`RaycastConfig::validate`].
pub fn raycast_support_with(
    surface: &SupportSurface,
    world_from_cam: &Isometry,
    rays: &PixelRays,
    config: &RaycastConfig,
) -> Result<SupportLabel> {
    config.validate()?;
    let (width, height) = (rays.width, rays.height);
    let w = width as usize;
    let rotation = world_from_cam.rotation.to_rotation_matrix();
    let r = rotation.matrix();
    let origin = world_from_cam.translation.vector;
    let origin = [origin.x, origin.y, origin.z];
    let tau = config.max_variance;
    let r_rows = [
        [r[(0, 0)], r[(0, 1)], r[(0, 2)]],
        [r[(1, 0)], r[(1, 1)], r[(1, 2)]],
        [r[(2, 0)], r[(2, 1)], r[(2, 2)]],
    ];
    // (Zeroed pages: the rasteriser and the walk below write every pixel they own.)
    let mut range_m = Image::filled(width, height, 1, 0.0f32);
    let mut variance = Image::filled(width, height, 1, 0.0f32);
    let mut valid = Image::filled(width, height, 1, 0u8);
    let drawn = match config.method {
        RaycastMethod::Raster => raster::draw(
            surface,
            rays.bins(),
            origin,
            r_rows,
            config.max_range_m,
            config.max_variance,
            &mut raster::LabelImages {
                range_m: &mut range_m.data,
                variance: &mut variance.data,
                valid: &mut valid.data,
            },
        ),
        RaycastMethod::Dda => None,
    };
    // One pixel by the walk: (range, variance, valid) and its outcome.
    let walk = |pixel: usize| -> ([f32; 2], bool, RaycastReport) {
        let mut rep = RaycastReport {
            pixels: 1,
            ..Default::default()
        };
        let Some(d) = rays.rays_cam[pixel] else {
            rep.no_ray = 1;
            return ([0.0, f32::NAN], false, rep);
        };
        let dir = [
            r_rows[0][0] * d[0] + r_rows[0][1] * d[1] + r_rows[0][2] * d[2],
            r_rows[1][0] * d[0] + r_rows[1][1] * d[1] + r_rows[1][2] * d[2],
            r_rows[2][0] * d[0] + r_rows[2][1] * d[1] + r_rows[2][2] * d[2],
        ];
        match surface.cast_ray(origin, dir, config.max_range_m) {
            RayHit::Hit {
                range_m,
                row,
                col: c,
            } => {
                rep.hits = 1;
                let var = surface.variance[row * surface.cols + c];
                let ok = f64::from(var) <= tau;
                if ok {
                    rep.valid = 1;
                } else {
                    rep.above_max_variance = 1;
                }
                ([range_m as f32, var], ok, rep)
            }
            RayHit::Miss => {
                rep.misses = 1;
                ([0.0, f32::NAN], false, rep)
            }
            RayHit::Unknown { .. } => {
                rep.unknown = 1;
                ([0.0, f32::NAN], false, rep)
            }
        }
    };
    let report = match drawn {
        Some(drawn) => {
            // The rasteriser wrote its rays' pixels; the rest are walked.
            let unbinned = &rays.bins().unbinned;
            let walked: Vec<_> = unbinned.par_iter().map(|&p| walk(p as usize)).collect();
            let mut report = drawn;
            report.pixels = w * height as usize - unbinned.len();
            for (&p, ([range, var], ok, rep)) in unbinned.iter().zip(walked) {
                let p = p as usize;
                range_m.data[p] = range;
                variance.data[p] = var;
                valid.data[p] = u8::from(ok);
                report = report.add(rep);
            }
            report
        }
        None => range_m
            .data
            .par_chunks_mut(w)
            .zip(variance.data.par_chunks_mut(w))
            .zip(valid.data.par_chunks_mut(w))
            .enumerate()
            .map(|(row, ((range_row, var_row), valid_row))| {
                let mut rep = RaycastReport::default();
                for col in 0..w {
                    let ([range, var], ok, r) = walk(row * w + col);
                    range_row[col] = range;
                    var_row[col] = var;
                    valid_row[col] = u8::from(ok);
                    rep = rep.add(r);
                }
                rep
            })
            .reduce(RaycastReport::default, RaycastReport::add),
    };
    range_m.stamp = surface.stamp;
    variance.stamp = surface.stamp;
    valid.stamp = surface.stamp;
    Ok(SupportLabel {
        range_m,
        variance,
        valid,
        report,
    })
}

#[cfg(test)]
mod tests;
