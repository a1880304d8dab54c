//! Geometric traversability: slope, step height and roughness over robot-sized windows, in the
//! manner of the ANYmal grid-map filter chain the paper's traversability reference builds on.
//!
//! Per cell with a known height (window offsets `(dx, dy)` in cells, `d = res·(dx, dy)`):
//! - **slope**: least-squares plane `z = a·x + b·y + c` through the known heights within
//!   `window_radius_m`; `slope = atan(√(a² + b²))`, rad;
//! - **roughness**: RMS of that plane's residuals, m;
//! - **step**: `max − min` of the known heights within `step_window_radius_m`, m;
//! - each quantity `q` scores `f = 1 − q / q_crit`, and
//!   `traversability = (w_s·f_slope + w_t·f_step + w_r·f_rough) / (w_s + w_t + w_r)`, or **0**
//!   as soon as any `q ≥ q_crit` (any single hazard makes a cell untraversable).
//!
//! Flat ground gives exactly 1. The output is NaN where the height is unknown or fewer than
//! `min_valid_fraction` of the plane window is known.

use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use spf_types::GridMap;

use crate::error::{MapError, Result, check};

/// Thresholds and windows of [`traversability_geometric`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GeometricTraversabilityConfig {
    /// Radius of the plane-fit (slope, roughness) window, m (0.3: ANYmal's half body width).
    pub window_radius_m: f64,
    /// Radius of the step window, m (0.1: about a foot's support).
    pub step_window_radius_m: f64,
    /// Slope at which a cell is untraversable, rad (30° = 0.5236).
    pub critical_slope_rad: f64,
    /// Step height at which a cell is untraversable, m (0.2: ANYmal's step ability).
    pub critical_step_m: f64,
    /// Roughness at which a cell is untraversable, m (0.05).
    pub critical_roughness_m: f64,
    /// Weight of the slope score (0.4).
    pub weight_slope: f64,
    /// Weight of the step score (0.4).
    pub weight_step: f64,
    /// Weight of the roughness score (0.2).
    pub weight_roughness: f64,
    /// Least known fraction of the plane window for an estimate (0.3).
    pub min_valid_fraction: f64,
}

impl Default for GeometricTraversabilityConfig {
    fn default() -> Self {
        GeometricTraversabilityConfig {
            window_radius_m: 0.3,
            step_window_radius_m: 0.1,
            critical_slope_rad: 30f64.to_radians(),
            critical_step_m: 0.2,
            critical_roughness_m: 0.05,
            weight_slope: 0.4,
            weight_step: 0.4,
            weight_roughness: 0.2,
            min_valid_fraction: 0.3,
        }
    }
}

impl GeometricTraversabilityConfig {
    fn validate(&self) -> Result<()> {
        for (name, v) in [
            ("window_radius_m", self.window_radius_m),
            ("step_window_radius_m", self.step_window_radius_m),
            ("critical_slope_rad", self.critical_slope_rad),
            ("critical_step_m", self.critical_step_m),
            ("critical_roughness_m", self.critical_roughness_m),
        ] {
            check(v.is_finite() && v > 0.0, name, v, "must be > 0")?;
        }
        for (name, v) in [
            ("weight_slope", self.weight_slope),
            ("weight_step", self.weight_step),
            ("weight_roughness", self.weight_roughness),
        ] {
            check(v.is_finite() && v >= 0.0, name, v, "must be ≥ 0")?;
        }
        let wsum = self.weight_slope + self.weight_step + self.weight_roughness;
        check(
            wsum > 0.0,
            "weight_slope",
            wsum,
            "weights must not all be 0",
        )?;
        check(
            (0.0..=1.0).contains(&self.min_valid_fraction),
            "min_valid_fraction",
            self.min_valid_fraction,
            "must be in [0, 1]",
        )
    }
}

/// Per-cell outputs of [`traversability_geometric`] (row-major like the input map).
#[derive(Debug, Clone, PartialEq)]
pub struct GeometricTraversability {
    /// Traversability in [0, 1]; NaN where unknown.
    pub traversability: Vec<f32>,
    /// Slope of the fitted plane, rad.
    pub slope_rad: Vec<f32>,
    /// Step height, m.
    pub step_m: Vec<f32>,
    /// Plane-fit residual RMS, m.
    pub roughness_m: Vec<f32>,
}

/// Offsets `(dx, dy)` of a disc of `radius_m` at `res` (always includes the centre).
fn disc(radius_m: f64, res: f64) -> Vec<(isize, isize)> {
    let r = (radius_m / res).floor() as isize;
    let mut v = Vec::new();
    for dy in -r..=r {
        for dx in -r..=r {
            let d2 = (dx * dx + dy * dy) as f64 * res * res;
            if d2 <= radius_m * radius_m + 1e-12 {
                v.push((dx, dy));
            }
        }
    }
    v
}

/// Geometric traversability of the height layer `layer` of `map` (see the module docs).
pub fn traversability_geometric(
    map: &GridMap,
    layer: &str,
    cfg: &GeometricTraversabilityConfig,
) -> Result<GeometricTraversability> {
    cfg.validate()?;
    let h = crate::plugins::layer(map, layer)?;
    let (rows, cols, res) = (map.rows, map.cols, map.resolution_m);
    if !(res.is_finite() && res > 0.0) {
        return Err(MapError::InvalidConfig {
            name: "resolution_m",
            value: res,
            reason: "grid resolution must be > 0",
        });
    }
    let plane = disc(cfg.window_radius_m, res);
    let step = disc(cfg.step_window_radius_m, res);
    let min_n = ((cfg.min_valid_fraction * plane.len() as f64).ceil() as usize).max(3);
    let wsum = cfg.weight_slope + cfg.weight_step + cfg.weight_roughness;
    let at = |row: usize, col: usize, d: (isize, isize)| -> Option<f64> {
        let r = row as isize + d.1;
        let c = col as isize + d.0;
        if r < 0 || c < 0 || r >= rows as isize || c >= cols as isize {
            return None;
        }
        let v = h[r as usize * cols + c as usize];
        v.is_finite().then_some(f64::from(v))
    };
    let per_cell: Vec<[f32; 4]> = (0..rows * cols)
        .into_par_iter()
        .map(|k| {
            let (row, col) = (k / cols, k % cols);
            let nan = [f32::NAN; 4];
            if !h[k].is_finite() {
                return nan;
            }
            let h0 = f64::from(h[k]);
            // Plane fit in offsets relative to the cell (metres), heights relative to h0.
            let mut ata = Matrix3::<f64>::zeros();
            let mut atz = Vector3::<f64>::zeros();
            let mut samples = Vec::with_capacity(plane.len());
            for &d in &plane {
                if let Some(z) = at(row, col, d) {
                    let (x, y, z) = (d.0 as f64 * res, d.1 as f64 * res, z - h0);
                    let a = Vector3::new(x, y, 1.0);
                    ata += a * a.transpose();
                    atz += a * z;
                    samples.push((x, y, z));
                }
            }
            if samples.len() < min_n {
                return nan;
            }
            let Some(sol) = ata.cholesky().map(|c| c.solve(&atz)) else {
                return nan;
            };
            let slope = (sol.x * sol.x + sol.y * sol.y).sqrt().atan();
            let rss: f64 = samples
                .iter()
                .map(|&(x, y, z)| (z - (sol.x * x + sol.y * y + sol.z)).powi(2))
                .sum();
            let rough = (rss / samples.len() as f64).sqrt();
            let (mut lo, mut hi) = (h0, h0);
            for &d in &step {
                if let Some(z) = at(row, col, d) {
                    lo = lo.min(z);
                    hi = hi.max(z);
                }
            }
            let stp = hi - lo;
            let score = |q: f64, crit: f64| 1.0 - q / crit;
            let (fs, ft, fr) = (
                score(slope, cfg.critical_slope_rad),
                score(stp, cfg.critical_step_m),
                score(rough, cfg.critical_roughness_m),
            );
            let trav = if fs <= 0.0 || ft <= 0.0 || fr <= 0.0 {
                0.0
            } else {
                (cfg.weight_slope * fs + cfg.weight_step * ft + cfg.weight_roughness * fr) / wsum
            };
            [trav as f32, slope as f32, stp as f32, rough as f32]
        })
        .collect();
    Ok(GeometricTraversability {
        traversability: per_cell.iter().map(|v| v[0]).collect(),
        slope_rad: per_cell.iter().map(|v| v[1]).collect(),
        step_m: per_cell.iter().map(|v| v[2]).collect(),
        roughness_m: per_cell.iter().map(|v| v[3]).collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(rows: usize, cols: usize, f: impl Fn(f64, f64) -> f32) -> GridMap {
        let mut g = GridMap::new("odom", 0.04, [0.0, 0.0], rows, cols);
        let vals: Vec<f32> = (0..rows * cols)
            .map(|k| {
                let [x, y] = g.cell_center(k / cols, k % cols);
                f(x, y)
            })
            .collect();
        g.layers.push(("elevation".into(), vals));
        g
    }

    #[test]
    fn flat_ground_is_one_and_slopes_and_steps_lower_it() {
        let cfg = GeometricTraversabilityConfig::default();
        let centre = 20 * 40 + 20;
        let flat = traversability_geometric(&grid(40, 40, |_, _| 0.3), "elevation", &cfg).unwrap();
        assert_eq!(flat.traversability[centre], 1.0);
        assert_eq!(flat.slope_rad[centre], 0.0);
        // Planes of increasing slope: the fit recovers atan(g) exactly (no residual), so the
        // score decreases monotonically and reaches 0 beyond 30°.
        let mut last = 1.0;
        for g in [0.05, 0.2, 0.4, 0.55] {
            let t =
                traversability_geometric(&grid(40, 40, |x, _| (g * x) as f32), "elevation", &cfg)
                    .unwrap();
            assert!((f64::from(t.slope_rad[centre]) - g.atan()).abs() < 1e-4);
            assert!(t.roughness_m[centre] < 1e-4);
            assert!(t.traversability[centre] < last, "g {g}");
            last = t.traversability[centre];
        }
        let steep =
            traversability_geometric(&grid(40, 40, |x, _| (0.7 * x) as f32), "elevation", &cfg)
                .unwrap();
        assert_eq!(steep.traversability[centre], 0.0); // atan(0.7) = 35° > 30°
        // Steps at x = 0.8 m (between cols 19 and 20): the step window (0.1 m = 2 cells) at
        // col 20 sees both sides, so step = the step height; 0.25 m ≥ 0.2 m → 0, 0.1 m lowers.
        for (hs, zero) in [(0.1f32, false), (0.25, true)] {
            let t = traversability_geometric(
                &grid(40, 40, |x, _| if x > 0.8 { hs } else { 0.0 }),
                "elevation",
                &cfg,
            )
            .unwrap();
            assert!((t.step_m[centre] - hs).abs() < 1e-6);
            if zero {
                assert_eq!(t.traversability[centre], 0.0);
            } else {
                assert!(t.traversability[centre] > 0.0 && t.traversability[centre] < 1.0);
            }
            // Far from the step, flat again.
            assert_eq!(t.traversability[20 * 40 + 5], 1.0);
        }
        let mut g = grid(40, 40, |_, _| 0.0);
        g.layer_mut("elevation").unwrap()[centre] = f32::NAN;
        let t = traversability_geometric(&g, "elevation", &cfg).unwrap();
        assert!(t.traversability[centre].is_nan());
        assert!(traversability_geometric(&g, "nope", &cfg).is_err());
    }
}
