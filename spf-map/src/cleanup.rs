//! Visibility clean-up along sensor rays and overlap clearance (reference notes E2.7, E4).
//!
//! Deterministic version: every ray reads the map as it is *after* this scan's averaging (the
//! GPU reads a map that other threads are writing). Each ray's effects — validity decrements,
//! outlier-variance increments, upper-bound minima — are accumulated in one of a fixed number of
//! point chunks (independent of the thread count) and merged in chunk order, so sums are
//! bit-identical for any number of threads. Cells whose validity falls below 0.5 are reset at
//! the end of the same update (the GPU resets them in the next scan's averaging step).

use rayon::prelude::*;

use crate::map::ElevationMap;
use crate::traversability::learned::{dilation_fill_unchecked, traversability_input_rel};

/// Squared distance to a ray's end point below which samples do not clean, m² (notes E4).
const END_CLEARANCE_M2: f64 = 0.1;
/// Height margin of the "ray passes below the surface" test, m (notes E4).
const BELOW_MARGIN_M: f64 = 0.01;
/// Variance weight of that test, m per m² (capped at 1 m²; notes E4).
const BELOW_VARIANCE_WEIGHT: f64 = 0.05;
/// Cells fused less than this long ago are not cleaned, s (notes E4).
const MIN_AGE_S: f64 = 0.5;
/// Wall cells (many inliers) fused less than this long ago are not cleaned, s (notes E4).
const WALL_MIN_AGE_S: f64 = 1.0;
/// Point chunks of the clean-up: fixed, so results do not depend on the thread count.
const CHUNKS: usize = 16;

/// Counts of one visibility clean-up.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CleanupReport {
    /// Rays marched.
    pub rays: usize,
    /// Valid cells that lost validity (ray passed below their surface).
    pub cells_penalised: usize,
    /// Of those, cells whose validity fell below 0.5 and were reset.
    pub cells_invalidated: usize,
    /// Cells whose upper bound was lowered or set.
    pub cells_bounded: usize,
}

#[derive(Clone)]
struct Acc {
    dvalid: Vec<f64>,
    hits: Vec<u32>,
    ub_min: Vec<f64>,
}

/// Reset valid cells inside the central square of side `overlap_clear_range_xy_m` whose height
/// lies outside `t_z ± overlap_clear_range_z_m`, and drop upper bounds outside that band
/// (notes E2.7). `t_z_rel` is the sensor height relative to `c_z`. Returns the cells reset.
pub(crate) fn overlap_clearance(map: &mut ElevationMap, t_z_rel: f64) -> usize {
    let n = map.n;
    let res = map.cfg.resolution_m;
    let half_side = map.cfg.overlap_clear_range_xy_m * 0.5;
    let (lo, hi) = (
        t_z_rel - map.cfg.overlap_clear_range_z_m,
        t_z_rel + map.cfg.overlap_clear_range_z_m,
    );
    let v0 = map.cfg.initial_variance;
    let mut cleared = 0;
    for row in 0..n {
        let y = (row as f64 + 0.5 - n as f64 * 0.5) * res;
        if y.abs() > half_side {
            continue;
        }
        for col in 0..n {
            let x = (col as f64 + 0.5 - n as f64 * 0.5) * res;
            if x.abs() > half_side {
                continue;
            }
            let c = &mut map.cells[row * n + col];
            if c.is_valid() && !(lo..=hi).contains(&c.h) {
                c.reset(v0);
                cleared += 1;
            }
            if c.is_ub && !(lo..=hi).contains(&c.ub) {
                c.is_ub = false;
            }
        }
    }
    cleared
}

/// Unit surface normals of the dilated traversability input (forward differences; notes E8),
/// `(0, 0, 1)` where a difference is unavailable.
fn normals(map: &ElevationMap) -> Vec<[f64; 3]> {
    let n = map.n;
    let res = map.cfg.resolution_m;
    let input = traversability_input_rel(map);
    let d = dilation_fill_unchecked(&input, n, n, map.cfg.dilation_size);
    (0..n * n)
        .into_par_iter()
        .map(|k| {
            let (row, col) = (k / n, k % n);
            let h = d[k];
            let diff = |o: Option<usize>| match o {
                Some(o) if h.is_finite() && d[o].is_finite() => f64::from(d[o] - h) / res,
                _ => 0.0,
            };
            let gx = diff((col + 1 < n).then_some(k + 1));
            let gy = diff((row + 1 < n).then_some(k + n));
            let norm = (gx * gx + gy * gy + 1.0).sqrt();
            [-gx / norm, -gy / norm, 1.0 / norm]
        })
        .collect()
}

/// March the ray of every fused-candidate point (in-map, gated; relative to the map centre)
/// from the sensor and lower the
/// validity of cells the ray passes below (notes E4). `n_inliers` are the per-cell inlier counts
/// of the error-counting pass; `t_rel` the sensor relative to the map centre.
pub(crate) fn visibility_cleanup(
    map: &mut ElevationMap,
    points: &[[f64; 3]],
    n_inliers: &[u32],
    t_rel: [f64; 3],
    now_ns: i64,
) -> CleanupReport {
    let n = map.n;
    let ncells = n * n;
    let cfg = &map.cfg;
    let res = cfg.resolution_m;
    let step = res / std::f64::consts::SQRT_2;
    let half = n as f64 * 0.5;
    let inv_res = 1.0 / res;
    let normal = normals(map);
    let cells = &map.cells;
    let chunk_len = points.len().div_ceil(CHUNKS).max(1);
    let accs: Vec<Acc> = points
        .par_chunks(chunk_len)
        .map(|chunk| {
            let mut acc = Acc {
                dvalid: vec![0.0; ncells],
                hits: vec![0; ncells],
                ub_min: vec![f64::INFINITY; ncells],
            };
            for g in chunk {
                let d = [g[0] - t_rel[0], g[1] - t_rel[1], g[2] - t_rel[2]];
                let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
                if len <= 0.0 {
                    continue;
                }
                let dir = [d[0] / len, d[1] / len, d[2] / len];
                let ray_len = len.min(cfg.max_ray_length_m);
                let penalty = cfg.cleanup_step / (ray_len / cfg.max_ray_length_m);
                let steps = (ray_len / step).floor() as usize;
                let mut last = usize::MAX;
                for i in 0..=steps {
                    let s = [
                        t_rel[0] + dir[0] * i as f64 * step,
                        t_rel[1] + dir[1] * i as f64 * step,
                        t_rel[2] + dir[2] * i as f64 * step,
                    ];
                    // Non-negative coordinates truncate to their floor (no libm call).
                    let col = s[0] * inv_res + half;
                    let row = s[1] * inv_res + half;
                    if !(col >= 0.0 && row >= 0.0 && col < n as f64 && row < n as f64) {
                        continue;
                    }
                    let k = row as usize * n + col as usize;
                    if k == last {
                        continue;
                    }
                    last = k;
                    let e = [g[0] - s[0], g[1] - s[1], g[2] - s[2]];
                    if e[0] * e[0] + e[1] * e[1] + e[2] * e[2] < END_CLEARANCE_M2 {
                        continue;
                    }
                    let c = &cells[k];
                    if !c.is_valid() {
                        acc.ub_min[k] = acc.ub_min[k].min(s[2]);
                        continue;
                    }
                    let age_s = c
                        .last_update()
                        .map_or(f64::INFINITY, |t| (now_ns - t) as f64 * 1e-9);
                    if age_s < MIN_AGE_S {
                        continue;
                    }
                    if c.h > s[2] + BELOW_MARGIN_M - c.v.min(1.0) * BELOW_VARIANCE_WEIGHT {
                        let nk = normal[k];
                        let cos = dir[0] * nk[0] + dir[1] * nk[1] + dir[2] * nk[2];
                        if cos.abs() < cfg.cleanup_cos_thresh {
                            continue;
                        }
                        if n_inliers
                            .get(k)
                            .is_some_and(|&m| m as usize > cfg.wall_num_thresh)
                            && age_s < WALL_MIN_AGE_S
                        {
                            continue;
                        }
                        acc.dvalid[k] += penalty;
                        acc.hits[k] += 1;
                        acc.ub_min[k] = acc.ub_min[k].min(s[2]);
                    }
                }
            }
            acc
        })
        .collect();

    let outlier_variance = cfg.outlier_variance;
    let v0 = cfg.initial_variance;
    let mut report = CleanupReport {
        rays: points.len(),
        ..Default::default()
    };
    let mut penalised = vec![false; ncells];
    let mut bounded = vec![false; ncells];
    for acc in &accs {
        for k in 0..ncells {
            let c = &mut map.cells[k];
            if acc.hits[k] > 0 {
                c.valid -= acc.dvalid[k];
                c.v += f64::from(acc.hits[k]) * outlier_variance;
                penalised[k] = true;
            }
            let m = acc.ub_min[k];
            if m.is_finite() {
                if !c.is_ub || m < c.ub {
                    c.ub = m;
                }
                c.is_ub = true;
                bounded[k] = true;
            }
        }
    }
    for k in 0..ncells {
        if penalised[k] {
            report.cells_penalised += 1;
            let c = &mut map.cells[k];
            if c.valid < 0.5 {
                c.reset(v0);
                report.cells_invalidated += 1;
            }
        }
    }
    report.cells_bounded = bounded.iter().filter(|&&b| b).count();
    report
}
