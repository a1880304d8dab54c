//! Map error against a ground-truth surface, accumulated in the robot frame (reference notes D3,
//! paper IV-D, Fig. 8).
//!
//! Per added frame: the truth layer is sampled at each map cell centre by bilinear
//! interpolation between truth cell centres (NaN if any of the four nodes is unknown or the
//! point lies outside the truth's node grid, as `RegularGridInterpolator` does); the error
//! `e = h − truth` is taken into a robot-centred grid (row along robot +y, col along robot +x
//! = forward, nearest neighbour of the robot-frame cell centre); per robot-frame cell the
//! accumulator keeps `Σe`, `Σ|e|`, `Σe²` and the count. The reference evaluator's +1-cell
//! sampling offset and use of the unsnapped pose (notes D3 quirk) are not reproduced: truth is
//! sampled at the true cell centres.

use serde::{Deserialize, Serialize};
use spf_types::GridMap;

use crate::error::{MapError, Result};
use crate::plugins::layer;

/// Bilinear sample of a layer `values` of `truth` at `(x, y)`, nodes at cell centres; NaN
/// outside the node grid, next to an unknown node, or if `values` is not `rows × cols` long.
pub fn sample_bilinear(truth: &GridMap, values: &[f32], x_m: f64, y_m: f64) -> f64 {
    if truth.rows == 0 || truth.cols == 0 || values.len() != truth.rows * truth.cols {
        return f64::NAN;
    }
    let res = truth.resolution_m;
    let u = (x_m - truth.origin_xy_m[0]) / res - 0.5;
    let v = (y_m - truth.origin_xy_m[1]) / res - 0.5;
    let (cols, rows) = (truth.cols, truth.rows);
    if !(u >= 0.0 && v >= 0.0 && u <= (cols - 1) as f64 && v <= (rows - 1) as f64) {
        return f64::NAN;
    }
    let c0 = (u.floor() as usize).min(cols.saturating_sub(2));
    let r0 = (v.floor() as usize).min(rows.saturating_sub(2));
    let (fu, fv) = (u - c0 as f64, v - r0 as f64);
    let c1 = (c0 + 1).min(cols - 1);
    let r1 = (r0 + 1).min(rows - 1);
    let at = |r: usize, c: usize| f64::from(values[r * cols + c]);
    let top = at(r0, c0) * (1.0 - fu) + at(r0, c1) * fu;
    let bottom = at(r1, c0) * (1.0 - fu) + at(r1, c1) * fu;
    top * (1.0 - fv) + bottom * fv
}

/// A sector of the robot frame (e.g. the camera's field of view) for [`ErrorSummary`] masks.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FovSector {
    /// Bearing of the sector's axis from robot +x, counter-clockwise, rad (π for a camera
    /// looking backwards, as the paper's `cam4`).
    pub center_bearing_rad: f64,
    /// Half opening angle, rad.
    pub half_angle_rad: f64,
    /// Nearest range, m.
    pub min_range_m: f64,
    /// Farthest range, m.
    pub max_range_m: f64,
}

impl FovSector {
    /// True if the robot-frame point `(x, y)` lies in the sector.
    pub fn contains(&self, x_m: f64, y_m: f64) -> bool {
        let r = x_m.hypot(y_m);
        if r < self.min_range_m || r > self.max_range_m {
            return false;
        }
        let d = (y_m.atan2(x_m) - self.center_bearing_rad + std::f64::consts::PI)
            .rem_euclid(std::f64::consts::TAU)
            - std::f64::consts::PI;
        d.abs() <= self.half_angle_rad
    }
}

/// Error statistics over a set of robot-frame cells (notes D3 reporting).
/// The robot's track in the robot frame, split where the paper's Fig. 7 reads the Foothold
/// baseline: `behind` (cells the robot has walked over), `under` (its footprint) and `ahead`
/// (cells it has not reached), all within `half_width_m` of the robot's x axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrackRegions {
    /// Half length of the footprint along robot +x, m.
    pub half_length_m: f64,
    /// Half width of the footprint and the track across it, m.
    pub half_width_m: f64,
    /// Farthest |x| counted ahead and behind, m.
    pub max_range_m: f64,
}

impl TrackRegions {
    /// ANYmal C's footprint: its nominal feet at x ≈ ±0.45 m, y ≈ ±0.30 m (hip 0.300 + HAA→HFE
    /// 0.060 + KFE→foot 0.088 m forward; 0.104 + 0.084 + 0.100 + 0.013 m sideways, the
    /// `spf-footholds` leg model) plus a foot's 0.05 m; the track out to 4 m (the map's half
    /// size at the default 8 m × 8 m).
    pub fn anymal_c() -> Self {
        TrackRegions {
            half_length_m: 0.5,
            half_width_m: 0.35,
            max_range_m: 4.0,
        }
    }

    /// Which region the robot-frame point `(x, y)` lies in, if any.
    pub fn region(&self, x_m: f64, y_m: f64) -> Option<TrackRegion> {
        if !(y_m.abs() <= self.half_width_m && x_m.abs() <= self.max_range_m) {
            return None;
        }
        Some(if x_m < -self.half_length_m {
            TrackRegion::Behind
        } else if x_m > self.half_length_m {
            TrackRegion::Ahead
        } else {
            TrackRegion::Under
        })
    }
}

impl Default for TrackRegions {
    fn default() -> Self {
        Self::anymal_c()
    }
}

/// A part of [`TrackRegions`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TrackRegion {
    /// Walked over.
    Behind,
    /// Under the footprint.
    Under,
    /// Not reached yet.
    Ahead,
}

#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ErrorSummary {
    /// `√(ΣΣe² / Σn)`, m.
    pub rmse_m: f64,
    /// `ΣΣ|e| / Σn`, m.
    pub mean_abs_m: f64,
    /// Standard deviation of `|e|`: `√(ΣΣe²/Σn − mean_abs²)`, m (the paper's "error variance"
    /// figure shows this quantity).
    pub std_abs_m: f64,
    /// `ΣΣe / Σn` (bias, positive = map above truth), m.
    pub mean_signed_m: f64,
    /// Error samples.
    pub samples: u64,
    /// Robot-frame cells with at least one sample.
    pub cells: usize,
}

/// Running per-cell error statistics in a robot-centred grid.
#[derive(Debug, Clone)]
pub struct MapErrorAccumulator {
    rows: usize,
    cols: usize,
    resolution_m: f64,
    sum: Vec<f64>,
    sum_abs: Vec<f64>,
    sum_sq: Vec<f64>,
    count: Vec<u64>,
}

impl MapErrorAccumulator {
    /// A robot-centred grid of `rows × cols` cells of `resolution_m` (usually the map's size).
    pub fn new(rows: usize, cols: usize, resolution_m: f64) -> Result<Self> {
        if !(resolution_m.is_finite() && resolution_m > 0.0) {
            return Err(MapError::InvalidConfig {
                name: "resolution_m",
                value: resolution_m,
                reason: "must be > 0",
            });
        }
        if rows == 0 || cols == 0 {
            return Err(MapError::GridTooSmall {
                rows,
                cols,
                reason: "needs at least one cell",
            });
        }
        let n = rows * cols;
        Ok(MapErrorAccumulator {
            rows,
            cols,
            resolution_m,
            sum: vec![0.0; n],
            sum_abs: vec![0.0; n],
            sum_sq: vec![0.0; n],
            count: vec![0; n],
        })
    }

    /// Centre of robot-frame cell `(row, col)`: `(x forward, y left)`, m.
    pub fn cell_center_robot(&self, row: usize, col: usize) -> [f64; 2] {
        [
            (col as f64 + 0.5 - self.cols as f64 * 0.5) * self.resolution_m,
            (row as f64 + 0.5 - self.rows as f64 * 0.5) * self.resolution_m,
        ]
    }

    /// Add one frame: `map`'s `layer` against `truth`'s `truth_layer` (same frame, any
    /// resolution/origin), robot at `robot_xy_yaw = [x_m, y_m, yaw_rad]` in that frame. Returns
    /// this frame's own summary.
    pub fn add(
        &mut self,
        map: &GridMap,
        layer_name: &str,
        truth: &GridMap,
        truth_layer: &str,
        robot_xy_yaw: [f64; 3],
    ) -> Result<ErrorSummary> {
        if robot_xy_yaw.iter().any(|v| !v.is_finite()) {
            return Err(MapError::NonFinite {
                name: "robot_xy_yaw",
                value: robot_xy_yaw.to_vec(),
            });
        }
        let h = layer(map, layer_name)?;
        let t = layer(truth, truth_layer)?;
        // Error per map cell, computed lazily for the cells the robot grid hits.
        let mut err_cache = vec![f64::NAN; map.rows * map.cols];
        let mut have = vec![false; map.rows * map.cols];
        let (s, c) = robot_xy_yaw[2].sin_cos();
        let (mut fs, mut fa, mut fq, mut fnum) = (0.0, 0.0, 0.0, 0u64);
        let mut fcells = 0;
        for row in 0..self.rows {
            for col in 0..self.cols {
                let [a, b] = self.cell_center_robot(row, col);
                let x = robot_xy_yaw[0] + c * a - s * b;
                let y = robot_xy_yaw[1] + s * a + c * b;
                let Some((mr, mc)) = map.cell_of(x, y) else {
                    continue;
                };
                let mk = mr * map.cols + mc;
                if !have[mk] {
                    have[mk] = true;
                    let [cx, cy] = map.cell_center(mr, mc);
                    err_cache[mk] = f64::from(h[mk]) - sample_bilinear(truth, t, cx, cy);
                }
                let e = err_cache[mk];
                if !e.is_finite() {
                    continue;
                }
                let k = row * self.cols + col;
                self.sum[k] += e;
                self.sum_abs[k] += e.abs();
                self.sum_sq[k] += e * e;
                self.count[k] += 1;
                fs += e;
                fa += e.abs();
                fq += e * e;
                fnum += 1;
                fcells += 1;
            }
        }
        Ok(summarise(fs, fa, fq, fnum, fcells))
    }

    /// Summary over all cells, or over the cells whose centre `mask` accepts.
    pub fn summary(&self, mask: Option<&dyn Fn(f64, f64) -> bool>) -> ErrorSummary {
        let (mut s, mut a, mut q, mut n, mut cells) = (0.0, 0.0, 0.0, 0u64, 0);
        for row in 0..self.rows {
            for col in 0..self.cols {
                let k = row * self.cols + col;
                if self.count[k] == 0 {
                    continue;
                }
                if let Some(m) = mask {
                    let [x, y] = self.cell_center_robot(row, col);
                    if !m(x, y) {
                        continue;
                    }
                }
                s += self.sum[k];
                a += self.sum_abs[k];
                q += self.sum_sq[k];
                n += self.count[k];
                cells += 1;
            }
        }
        summarise(s, a, q, n, cells)
    }

    /// Summary inside a field-of-view sector.
    pub fn summary_in(&self, fov: &FovSector) -> ErrorSummary {
        self.summary(Some(&|x, y| fov.contains(x, y)))
    }

    /// Summary over one region of the robot's track.
    pub fn summary_on(&self, track: &TrackRegions, region: TrackRegion) -> ErrorSummary {
        self.summary(Some(&|x, y| track.region(x, y) == Some(region)))
    }

    /// Per-cell maps in the robot frame (`frame_id = "base"`, origin at the grid corner):
    /// `rmse`, `mean_abs`, `var_abs` (`Σe²/n − (Σ|e|/n)²`), `mean_signed`, `count`; NaN where
    /// no sample arrived.
    pub fn per_cell_maps(&self) -> GridMap {
        let mut g = GridMap::new(
            "base",
            self.resolution_m,
            [
                -(self.cols as f64) * 0.5 * self.resolution_m,
                -(self.rows as f64) * 0.5 * self.resolution_m,
            ],
            self.rows,
            self.cols,
        );
        let per = |f: &dyn Fn(usize) -> f64| -> Vec<f32> {
            (0..self.rows * self.cols)
                .map(|k| {
                    if self.count[k] == 0 {
                        f32::NAN
                    } else {
                        f(k) as f32
                    }
                })
                .collect()
        };
        let n = |k: usize| self.count[k] as f64;
        g.layers
            .push(("rmse".into(), per(&|k| (self.sum_sq[k] / n(k)).sqrt())));
        g.layers
            .push(("mean_abs".into(), per(&|k| self.sum_abs[k] / n(k))));
        g.layers.push((
            "var_abs".into(),
            per(&|k| self.sum_sq[k] / n(k) - (self.sum_abs[k] / n(k)).powi(2)),
        ));
        g.layers
            .push(("mean_signed".into(), per(&|k| self.sum[k] / n(k))));
        g.layers.push((
            "count".into(),
            (0..self.rows * self.cols)
                .map(|k| self.count[k] as f32)
                .collect(),
        ));
        g
    }
}

fn summarise(s: f64, a: f64, q: f64, n: u64, cells: usize) -> ErrorSummary {
    if n == 0 {
        return ErrorSummary {
            rmse_m: f64::NAN,
            mean_abs_m: f64::NAN,
            std_abs_m: f64::NAN,
            mean_signed_m: f64::NAN,
            samples: 0,
            cells,
        };
    }
    let nf = n as f64;
    let mean_abs = a / nf;
    ErrorSummary {
        rmse_m: (q / nf).sqrt(),
        mean_abs_m: mean_abs,
        std_abs_m: (q / nf - mean_abs * mean_abs).max(0.0).sqrt(),
        mean_signed_m: s / nf,
        samples: n,
        cells,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn track_regions_split_the_robot_frame_behind_under_and_ahead() {
        // 0.03 m cells on 120 × 120 (±1.8 m): no cell centre lies on a region edge (±0.5 m in
        // x, ±0.35 m in y). Columns k (x = −1.785 + 0.03 k): behind k ≤ 42 (43), under 43…76
        // (34), ahead ≥ 77 (43); rows with |y| ≤ 0.35: 48…71 (24). The map is the truth plus
        // 0.02 m behind, 0 under, 0.2 m ahead and 1 m off the track, so each region's RMSE is
        // its own offset.
        let track = TrackRegions::anymal_c();
        let f = |x: f64, y: f64| 0.1 * x - 0.05 * y;
        let offset = |x: f64, y: f64| match track.region(x, y) {
            Some(TrackRegion::Behind) => 0.02,
            Some(TrackRegion::Under) => 0.0,
            Some(TrackRegion::Ahead) => 0.2,
            None => 1.0,
        };
        let truth = plane_map(0.1, [-10.0, -10.0], 200, 200, f);
        let map = plane_map(0.03, [-1.8, -1.8], 120, 120, |x, y| f(x, y) + offset(x, y));
        let mut acc = MapErrorAccumulator::new(120, 120, 0.03).unwrap();
        acc.add(&map, "elevation", &truth, "elevation", [0.0, 0.0, 0.0])
            .unwrap();
        for (region, cells, rmse) in [
            (TrackRegion::Behind, 43 * 24, 0.02),
            (TrackRegion::Under, 34 * 24, 0.0),
            (TrackRegion::Ahead, 43 * 24, 0.2),
        ] {
            let s = acc.summary_on(&track, region);
            assert_eq!(s.cells, cells, "{region:?}");
            assert!((s.rmse_m - rmse).abs() < 1e-5, "{region:?}: {}", s.rmse_m);
        }
        assert_eq!(track.region(0.0, 0.4), None);
        assert_eq!(track.region(4.1, 0.0), None);
        assert_eq!(track.region(-4.0, 0.0), Some(TrackRegion::Behind));
    }

    fn plane_map(
        res: f64,
        origin: [f64; 2],
        rows: usize,
        cols: usize,
        f: impl Fn(f64, f64) -> f64,
    ) -> GridMap {
        let mut g = GridMap::new("odom", res, origin, rows, cols);
        let v: Vec<f32> = (0..rows * cols)
            .map(|k| {
                let [x, y] = g.cell_center(k / cols, k % cols);
                f(x, y) as f32
            })
            .collect();
        g.layers.push(("elevation".into(), v));
        g
    }

    #[test]
    fn bilinear_is_exact_on_planes_and_nan_outside() {
        // A plane is reproduced exactly by bilinear interpolation between its samples.
        let truth = plane_map(0.1, [-1.0, -2.0], 30, 40, |x, y| 0.3 * x - 0.2 * y + 1.0);
        let t = truth.layer("elevation").unwrap();
        for (x, y) in [(0.0, 0.0), (1.234, -0.77), (-0.95, -1.95), (2.95, 0.95)] {
            let v = sample_bilinear(&truth, t, x, y);
            assert!((v - (0.3 * x - 0.2 * y + 1.0)).abs() < 1e-5, "{x},{y}: {v}");
        }
        assert!(sample_bilinear(&truth, t, -0.99, 0.0).is_nan()); // before the first node
        assert!(sample_bilinear(&truth, t, 3.0, 0.0).is_nan());
    }

    #[test]
    fn constant_offset_gives_that_rmse_and_fov_selects_cells() {
        // Map 0.04 m, truth 0.1 m, same plane plus 0.05 m: every error is 0.05 (bilinear is
        // exact on the plane), so RMSE = mean |e| = 0.05, std 0; a frame rotated by yaw still
        // sees only 0.05 errors.
        let f = |x: f64, y: f64| 0.1 * x + 0.05 * y;
        let truth = plane_map(0.1, [-10.0, -10.0], 200, 200, f);
        let map = plane_map(0.04, [-2.0, -2.0], 100, 100, |x, y| f(x, y) + 0.05);
        let mut acc = MapErrorAccumulator::new(100, 100, 0.04).unwrap();
        let s = acc
            .add(&map, "elevation", &truth, "elevation", [0.0, 0.0, 0.0])
            .unwrap();
        assert_eq!(s.cells, 100 * 100);
        assert!((s.rmse_m - 0.05).abs() < 1e-5 && s.std_abs_m < 1e-3);
        acc.add(&map, "elevation", &truth, "elevation", [0.3, -0.2, 0.7])
            .unwrap();
        let all = acc.summary(None);
        assert!((all.rmse_m - 0.05).abs() < 1e-5);
        assert!((all.mean_signed_m - 0.05).abs() < 1e-5);
        let fov = FovSector {
            center_bearing_rad: std::f64::consts::PI,
            half_angle_rad: 0.5,
            min_range_m: 0.5,
            max_range_m: 1.5,
        };
        let inside = acc.summary_in(&fov);
        assert!(inside.cells > 0 && inside.cells < all.cells);
        assert!(fov.contains(-1.0, 0.0) && !fov.contains(1.0, 0.0) && !fov.contains(-0.2, 0.0));
        let maps = acc.per_cell_maps();
        let count = maps.layer("count").unwrap();
        // The robot-frame centre cell was seen in both frames.
        assert_eq!(count[50 * 100 + 50], 2.0);
        assert!(
            acc.add(&map, "nope", &truth, "elevation", [0.0; 3])
                .is_err()
        );
    }
}
