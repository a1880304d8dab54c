//! The reference ground plane of the [`crate::config::RangeOutput::PlaneRatio`] and
//! [`crate::config::RangeOutput::PlaneOffset`] heads, and the per-pixel camera rays it is
//! evaluated on.
//!
//! A fisheye sees the ground at very different ranges along one image row: on the standard
//! meadow recording the median true support range of rows 60–79 (of 180) is 3.2 m in the
//! middle columns and 6.1 m in the outer ones (`spf eval`'s test data, 2026-12-24). A network
//! trained on random column crops cannot tell which column it looks at, and the foothold labels
//! lie along the robot's path, in the middle columns: the absolute-range head predicted the
//! outer quarters' support 0.18 m (0–2 m), 0.40 m (2–4 m) and 0.74 m (4–5 m) too short on the
//! forest test recording, 65 % of its squared error there.
//!
//! The reference-plane heads predict the range relative to where the pixel's ray meets the
//! horizontal plane a height `h` below the camera,
//!
//! `r_ref = h / max(u · g, h / r_max)`
//!
//! for the unit ray `u` of the pixel and the direction of gravity `g`, both in the camera
//! optical frame at the frame's stamp (from the odometry frame's attitude). Over flat ground
//! `r_ref` is the true range in every column, so what the network learns from the labelled
//! columns carries over to the others. On the meadow test recording the median of
//! true / r_ref is 1.00–1.07 over rows 60–179 in every column band with each frame's gravity,
//! but 0.51–1.28 with one fixed mean direction (the frames roll by a few degrees, and at grazing
//! rays a degree is a tenth of the range): the gravity must be the frame's own. `h` is the median
//! height of the camera above the labelled support points, fitted once before training and
//! stored in the model's configuration.

use std::sync::Arc;

use serde::{Deserialize, Serialize};
use spf_project::{CameraModel, camera_from_info};
use spf_types::CameraInfo;

use crate::error::{NetError, Result};

/// The plane the reference-plane heads' ranges are relative to: horizontal, `height_m` below
/// the camera.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReferencePlane {
    /// Distance of the plane below the camera centre, m.
    pub height_m: f64,
    /// Reference range of rays parallel to the plane or pointing away from it, m.
    pub max_range_m: f64,
}

/// Rays steeper than this (cosine to the plane normal) take part in the fit of the height.
const FIT_MIN_COSINE: f64 = 0.05;

impl ReferencePlane {
    /// Check the plane's numbers.
    ///
    /// # Errors
    /// [`NetError::BadConfig`] for a height or maximum range that is not finite and positive.
    pub fn validate(&self) -> Result<()> {
        for (field, v) in [
            ("height_m", self.height_m),
            ("max_range_m", self.max_range_m),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(NetError::BadConfig {
                    field: format!("model.reference_plane.{field}"),
                    reason: format!("{v} is not > 0"),
                });
            }
        }
        Ok(())
    }

    /// `r_ref` of a pixel whose ray makes cosine `ray_down_cos` with gravity (`u · g`; 0 for a
    /// pixel without a ray gives `max_range_m`), m.
    #[inline]
    pub fn range_m(&self, ray_down_cos: f32) -> f32 {
        (self.height_m / f64::from(ray_down_cos).max(self.height_m / self.max_range_m)) as f32
    }

    /// Fit the height to training frames: the median of `y · (u · g)` over their labelled
    /// pixels (range label `y`) whose ray points down by more than a cosine of 0.05.
    ///
    /// `frames` yields, per frame, the cosines `u · g` of its pixels ([`ray_down_cosines`]) and
    /// the labelled pixels as (index, range label) pairs.
    ///
    /// # Errors
    /// [`NetError::BadConfig`] when no labelled pixel lies below the horizon.
    pub fn fit<'a, I, L>(frames: I, max_range_m: f64) -> Result<ReferencePlane>
    where
        I: IntoIterator<Item = (&'a [f32], L)>,
        L: IntoIterator<Item = (usize, f32)>,
    {
        let mut heights = Vec::new();
        for (cosines, labels) in frames {
            for (i, y) in labels {
                let Some(&c) = cosines.get(i) else {
                    continue;
                };
                let c = f64::from(c);
                if c > FIT_MIN_COSINE && y.is_finite() && y > 0.0 {
                    heights.push(f64::from(y) * c);
                }
            }
        }
        if heights.is_empty() {
            return Err(NetError::BadConfig {
                field: "model.reference_plane".into(),
                reason: "no labelled pixel below the horizon to fit the plane's height".into(),
            });
        }
        heights.sort_by(f64::total_cmp);
        let plane = ReferencePlane {
            height_m: heights[heights.len() / 2],
            max_range_m,
        };
        plane.validate()?;
        Ok(plane)
    }
}

/// Per pixel, the cosine `u · g` of its ray `u` (planar x, y, z rays, 3·N, as
/// [`pixel_rays`]) with gravity `down_camera` (unit, camera optical frame).
pub fn ray_down_cosines(rays: &[f32], down_camera: [f64; 3]) -> Vec<f32> {
    (0..rays.len() / 3)
        .map(|i| ray_down_cos_at(rays, i, down_camera))
        .collect()
}

/// [`ray_down_cosines`] of pixel `i` alone.
#[inline]
pub fn ray_down_cos_at(rays: &[f32], i: usize, down_camera: [f64; 3]) -> f32 {
    let np = rays.len() / 3;
    (0..3)
        .map(|k| f64::from(rays[k * np + i]) * down_camera[k])
        .sum::<f64>() as f32
}
/// Planar unit rays (x plane, y plane, z plane; 3·H·W) of the pixels `centre` of a
/// `camera_info` image — the source pixels the resampled frame takes its labels from
/// ([`crate::data::resample_inputs`]). Pixels without a ray (outside a fisheye's image circle)
/// get `[0, 0, 0]`.
///
/// # Errors
/// [`NetError::BadConfig`] when `camera_info` gives no camera model.
pub fn pixel_rays(camera_info: &CameraInfo, centre: &[usize]) -> Result<Arc<Vec<f32>>> {
    let camera = camera_from_info(camera_info).map_err(|e| NetError::BadConfig {
        field: "camera_info".into(),
        reason: e.to_string(),
    })?;
    let w_in = camera_info.width.max(1) as usize;
    let np = centre.len();
    let mut rays = vec![0f32; 3 * np];
    for (o, &i) in centre.iter().enumerate() {
        let uv = [(i % w_in) as f64, (i / w_in) as f64];
        if let Ok(u) = camera.unproject(uv) {
            for k in 0..3 {
                rays[k * np + o] = u[k] as f32;
            }
        }
    }
    Ok(Arc::new(rays))
}

#[cfg(test)]
mod tests {
    use super::*;

    const PLANE: ReferencePlane = ReferencePlane {
        height_m: 0.6,
        max_range_m: 10.0,
    };

    /// The camera tilted down by 30° about its x axis: gravity at (0, cos 30°, sin 30°).
    fn down() -> [f64; 3] {
        let a = 30f64.to_radians();
        [0.0, a.cos(), a.sin()]
    }

    #[test]
    fn reference_range_is_where_the_ray_meets_the_plane() {
        // Rays at several angles below the horizon: r · (u · g) = h by construction.
        let mut rays = Vec::new();
        let degs = [5.0f64, 20.0, 45.0, 80.0, 0.0, -10.0];
        for deg in degs {
            // The ray `deg` below the horizon: `deg − 30°` below the optical axis (y down).
            let phi = (deg - 30.0).to_radians();
            rays.push([0.0, phi.sin(), phi.cos()]);
        }
        // Planar, plus a pixel without a ray.
        let n = rays.len() + 1;
        let mut planar = vec![0f32; 3 * n];
        for (i, u) in rays.iter().enumerate() {
            for k in 0..3 {
                planar[k * n + i] = u[k] as f32;
            }
        }
        let cos = ray_down_cosines(&planar, down());
        for (i, deg) in degs.iter().enumerate() {
            assert!((f64::from(cos[i]) - deg.to_radians().sin()).abs() < 1e-6);
            let r = f64::from(PLANE.range_m(cos[i]));
            // At and above the horizon: the maximum range.
            let expected = if *deg > 0.0 {
                (0.6 / deg.to_radians().sin()).min(10.0)
            } else {
                10.0
            };
            assert!(
                (r - expected).abs() < 1e-4 * expected,
                "{deg}°: {r} vs {expected}"
            );
        }
        assert_eq!(cos[n - 1], 0.0);
        assert_eq!(PLANE.range_m(cos[n - 1]), 10.0);
    }

    #[test]
    fn the_fit_is_the_median_camera_height_over_labels_below_the_horizon() {
        // Labels on flat ground 0.55 m below the camera, y = h / c, on cosines fanning out from
        // above the horizon to straight down; labels above the horizon (c ≤ 0.05) lie elsewhere
        // (3 m) and must not count.
        let cos: Vec<f32> = (0..60).map(|i| -0.3 + 1.3 * i as f32 / 60.0).collect();
        let labels: Vec<(usize, f32)> = (0..60)
            .map(|i| {
                let c = f64::from(cos[i]);
                (
                    i,
                    if c > FIT_MIN_COSINE {
                        (0.55 / c) as f32
                    } else {
                        3.0
                    },
                )
            })
            .collect();
        let fitted = ReferencePlane::fit([(cos.as_slice(), labels.iter().copied())], 10.0).unwrap();
        // f32 labels: the products agree to a few 1e-7 relative.
        assert!((fitted.height_m - 0.55).abs() < 1e-5, "{}", fitted.height_m);
        assert_eq!(fitted.max_range_m, 10.0);
        let above = labels
            .iter()
            .copied()
            .filter(|&(i, _)| f64::from(cos[i]) <= FIT_MIN_COSINE);
        assert!(ReferencePlane::fit([(cos.as_slice(), above)], 10.0).is_err());
    }

    #[test]
    fn bad_planes_are_refused() {
        assert!(PLANE.validate().is_ok());
        for bad in [
            ReferencePlane {
                height_m: 0.0,
                ..PLANE
            },
            ReferencePlane {
                max_range_m: f64::NAN,
                ..PLANE
            },
        ] {
            assert!(bad.validate().is_err());
        }
    }
}
