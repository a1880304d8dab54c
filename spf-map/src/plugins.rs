//! The paper's map baselines as layers (reference notes E6, paper IV-D): the reference's
//! `min_filter` and `smooth` plugins (*Smooth* baseline) and the nearest-neighbour completion of
//! footholds (*Foothold* baseline).
//!
//! All functions work on a row-major height grid (`rows × cols`, row along y, NaN = unknown),
//! with [`GridMap`](spf_types::GridMap) conveniences.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use spf_types::GridMap;

use crate::error::{MapError, Result};

/// The layer `name` of `map`, or [`MapError::MissingLayer`].
pub(crate) fn layer<'a>(map: &'a GridMap, name: &str) -> Result<&'a [f32]> {
    let l = map.layer(name).ok_or_else(|| MapError::MissingLayer {
        name: name.to_owned(),
        available: map.layers.iter().map(|(n, _)| n.clone()).collect(),
    })?;
    if l.len() != map.rows * map.cols {
        return Err(MapError::SizeMismatch {
            name: "layer",
            len: l.len(),
            rows: map.rows,
            cols: map.cols,
        });
    }
    Ok(l)
}

fn check_len(values: &[f32], rows: usize, cols: usize) -> Result<()> {
    if values.len() == rows * cols {
        Ok(())
    } else {
        Err(MapError::SizeMismatch {
            name: "heights",
            len: values.len(),
            rows,
            cols,
        })
    }
}

/// Parameters of [`min_filter`] (the reference plugin's `dilation_size`, `iteration_n`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MinFilterConfig {
    /// Neighbourhood half-width, cells (1: 3×3).
    pub dilation_size: usize,
    /// Maximum iterations (30: reach 30 cells = 1.2 m at 4 cm).
    pub iterations: usize,
}

impl Default for MinFilterConfig {
    fn default() -> Self {
        MinFilterConfig {
            dilation_size: 1,
            iterations: 30,
        }
    }
}

/// The reference `min_filter` (notes E6), deterministic: starting from the known heights, each
/// iteration sets every originally unknown cell to the **minimum** over the known or filled
/// cells of its `(2·dilation_size + 1)²` neighbourhood (itself included once filled), reading
/// only the previous iteration's values (Jacobi order; the GPU may propagate within one
/// iteration, order-dependently). Known cells never change. It stops after `iterations`, or
/// early once every cell is filled or an iteration changed nothing. Unfilled cells stay NaN.
pub fn min_filter(
    heights: &[f32],
    rows: usize,
    cols: usize,
    cfg: &MinFilterConfig,
) -> Result<Vec<f32>> {
    check_len(heights, rows, cols)?;
    if heights.is_empty() {
        return Ok(Vec::new());
    }
    let s = cfg.dilation_size as isize;
    let mut cur = heights.to_vec();
    let mut next = cur.clone();
    for _ in 0..cfg.iterations {
        if cur.iter().all(|v| !v.is_nan()) {
            break;
        }
        let prev = &cur;
        let changed = next
            .par_chunks_mut(cols)
            .enumerate()
            .map(|(row, next_row)| {
                let mut changed = false;
                for col in 0..cols {
                    let k = row * cols + col;
                    if !heights[k].is_nan() {
                        continue;
                    }
                    let mut m = f32::INFINITY;
                    for dy in -s..=s {
                        let r = row as isize + dy;
                        if r < 0 || r >= rows as isize {
                            continue;
                        }
                        for dx in -s..=s {
                            let c = col as isize + dx;
                            if c < 0 || c >= cols as isize {
                                continue;
                            }
                            let v = prev[r as usize * cols + c as usize];
                            if v < m {
                                m = v;
                            }
                        }
                    }
                    if m.is_finite() && (prev[k].is_nan() || m < prev[k]) {
                        next_row[col] = m;
                        changed = true;
                    }
                }
                changed
            })
            .reduce(|| false, |a, b| a || b);
        cur.copy_from_slice(&next);
        if !changed {
            break;
        }
    }
    Ok(cur)
}

/// One 3×3 box filter (mean of the 3×3 neighbourhood), separable, border mode `reflect`
/// (scipy/cupyx: the edge value is repeated), NaN propagating to every output whose window
/// holds a NaN.
pub fn box_filter_3x3(values: &[f32], rows: usize, cols: usize) -> Result<Vec<f32>> {
    check_len(values, rows, cols)?;
    let refl = |i: isize, n: usize| -> usize {
        if i < 0 {
            (-i - 1) as usize
        } else if i >= n as isize {
            2 * n - 1 - i as usize
        } else {
            i as usize
        }
    };
    let mut tmp = vec![0.0f32; values.len()];
    for row in 0..rows {
        for col in 0..cols {
            let c = col as isize;
            let s = values[row * cols + refl(c - 1, cols)]
                + values[row * cols + col]
                + values[row * cols + refl(c + 1, cols)];
            tmp[row * cols + col] = s / 3.0;
        }
    }
    let mut out = vec![0.0f32; values.len()];
    for row in 0..rows {
        let r = row as isize;
        let (up, down) = (refl(r - 1, rows), refl(r + 1, rows));
        for col in 0..cols {
            out[row * cols + col] =
                (tmp[up * cols + col] + tmp[row * cols + col] + tmp[down * cols + col]) / 3.0;
        }
    }
    Ok(out)
}

/// The reference `smooth` plugin on heights (notes E6): [`min_filter`] with the default
/// [`MinFilterConfig`], then [`box_filter_3x3`] twice (together the separable tent kernel
/// `[1,2,3,2,1]ᵀ[1,2,3,2,1] / 81`). No validity masking afterwards. This is the paper's
/// *Smooth* baseline when applied to the raw-LiDAR map.
pub fn smooth(heights: &[f32], rows: usize, cols: usize) -> Result<Vec<f32>> {
    let filled = min_filter(heights, rows, cols, &MinFilterConfig::default())?;
    let once = box_filter_3x3(&filled, rows, cols)?;
    box_filter_3x3(&once, rows, cols)
}

/// [`min_filter`] of a [`GridMap`] layer with the default configuration.
pub fn min_filter_layer(map: &GridMap, layer_name: &str) -> Result<Vec<f32>> {
    min_filter(
        layer(map, layer_name)?,
        map.rows,
        map.cols,
        &MinFilterConfig::default(),
    )
}

/// [`smooth`] of a [`GridMap`] layer (e.g. `elevation` of the raw-LiDAR map).
pub fn smooth_layer(map: &GridMap, layer_name: &str) -> Result<Vec<f32>> {
    smooth(layer(map, layer_name)?, map.rows, map.cols)
}

/// The *Foothold* baseline (paper IV-D): every cell of `geometry`'s grid takes the height of
/// the foothold nearest (in x-y) to its centre; footholds `[x, y, z]` are in `geometry`'s frame,
/// m. Cells farther than `max_distance_m` from every foothold are NaN (`None`: no limit); with
/// no finite foothold everything is NaN. Ties go to the earlier foothold. Non-finite footholds
/// are ignored.
pub fn foothold_layer(
    geometry: &GridMap,
    footholds: &[[f64; 3]],
    max_distance_m: Option<f64>,
) -> Vec<f32> {
    let (rows, cols) = (geometry.rows, geometry.cols);
    let pts: Vec<(usize, [f64; 3])> = footholds
        .iter()
        .copied()
        .enumerate()
        .filter(|(_, p)| p.iter().all(|v| v.is_finite()))
        .collect();
    let mut out = vec![f32::NAN; rows * cols];
    if pts.is_empty() || out.is_empty() {
        return out;
    }
    // Uniform buckets over the footholds' bounding box, searched ring by ring.
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for (_, p) in &pts {
        for a in 0..2 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    let extent = (hi[0] - lo[0]).max(hi[1] - lo[1]);
    let bucket = (extent / (pts.len() as f64).sqrt()).max(geometry.resolution_m.max(1e-3));
    let nb = [
        ((hi[0] - lo[0]) / bucket).floor() as usize + 1,
        ((hi[1] - lo[1]) / bucket).floor() as usize + 1,
    ];
    let mut buckets: Vec<Vec<usize>> = vec![Vec::new(); nb[0] * nb[1]];
    for (i, (_, p)) in pts.iter().enumerate() {
        let bx = (((p[0] - lo[0]) / bucket).floor() as usize).min(nb[0] - 1);
        let by = (((p[1] - lo[1]) / bucket).floor() as usize).min(nb[1] - 1);
        buckets[by * nb[0] + bx].push(i);
    }
    let max_ring = nb[0].max(nb[1]) as isize;
    let max_d2 = max_distance_m.map_or(f64::INFINITY, |d| d * d);
    out.par_chunks_mut(cols)
        .enumerate()
        .for_each(|(row, out_row)| {
            for col in 0..cols {
                let [x, y] = geometry.cell_center(row, col);
                // Bucket of the query, possibly outside the bucket grid.
                let qx = ((x - lo[0]) / bucket).floor() as isize;
                let qy = ((y - lo[1]) / bucket).floor() as isize;
                // Distance from the query to the bucket grid, so rings start where buckets exist.
                let mut best: Option<(f64, usize, f64)> = None;
                let dist_out = |q: isize, n: usize| -> isize {
                    if q < 0 {
                        -q
                    } else if q >= n as isize {
                        q - n as isize + 1
                    } else {
                        0
                    }
                };
                let r0 = dist_out(qx, nb[0]).max(dist_out(qy, nb[1]));
                let mut ring = r0;
                loop {
                    for by in qy - ring..=qy + ring {
                        if by < 0 || by >= nb[1] as isize {
                            continue;
                        }
                        for bx in qx - ring..=qx + ring {
                            if bx < 0 || bx >= nb[0] as isize {
                                continue;
                            }
                            if (by - qy).abs() != ring && (bx - qx).abs() != ring {
                                continue;
                            }
                            for &i in &buckets[by as usize * nb[0] + bx as usize] {
                                let (orig, p) = pts[i];
                                let d2 = (p[0] - x).powi(2) + (p[1] - y).powi(2);
                                if best.is_none_or(|(bd, bi, _)| d2 < bd || (d2 == bd && orig < bi))
                                {
                                    best = Some((d2, orig, p[2]));
                                }
                            }
                        }
                    }
                    // Every point in ring r + 1 or beyond is at least r · bucket away.
                    let bound = ring as f64 * bucket;
                    if best.is_some_and(|(bd, _, _)| bd <= bound * bound) || ring > max_ring + r0 {
                        break;
                    }
                    ring += 1;
                }
                if let Some((d2, _, z)) = best
                    && d2 <= max_d2
                {
                    out_row[col] = z as f32;
                }
            }
        });
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Naive references, written independently of the code above: the min filter by explicit
    /// per-iteration copies and the smoothing as one direct 5×5 tent convolution with reflected
    /// indices.
    fn naive_min_filter(h: &[f32], rows: usize, cols: usize, iters: usize) -> Vec<f32> {
        let mut cur = h.to_vec();
        for _ in 0..iters {
            let prev = cur.clone();
            for r in 0..rows {
                for c in 0..cols {
                    if !h[r * cols + c].is_nan() {
                        continue;
                    }
                    let mut vals = Vec::new();
                    for rr in r.saturating_sub(1)..(r + 2).min(rows) {
                        for cc in c.saturating_sub(1)..(c + 2).min(cols) {
                            if !prev[rr * cols + cc].is_nan() {
                                vals.push(prev[rr * cols + cc]);
                            }
                        }
                    }
                    if let Some(m) = vals.into_iter().reduce(f32::min) {
                        cur[r * cols + c] = m;
                    }
                }
            }
            if cur.iter().all(|v| !v.is_nan()) {
                break;
            }
        }
        cur
    }

    fn naive_tent(h: &[f32], rows: usize, cols: usize) -> Vec<f32> {
        let k = [1.0f64, 2.0, 3.0, 2.0, 1.0];
        // Reflect twice through the edge: index −1 → 0, −2 → 1 (scipy "reflect").
        let refl = |i: isize, n: isize| {
            if i < 0 {
                -i - 1
            } else if i >= n {
                2 * n - 1 - i
            } else {
                i
            }
        };
        let mut out = vec![0.0; rows * cols];
        for r in 0..rows as isize {
            for c in 0..cols as isize {
                let mut s = 0.0f64;
                for (i, ki) in k.iter().enumerate() {
                    for (j, kj) in k.iter().enumerate() {
                        let rr = refl(r + i as isize - 2, rows as isize);
                        let cc = refl(c + j as isize - 2, cols as isize);
                        s += ki * kj * f64::from(h[(rr * cols as isize + cc) as usize]);
                    }
                }
                out[(r * cols as isize + c) as usize] = (s / 81.0) as f32;
            }
        }
        out
    }

    #[test]
    fn smooth_equals_naive_min_filter_plus_tent_kernel() {
        // Fixture: 12×15 heights from a fixed formula with a hole pattern (about a third NaN)
        // and one isolated NaN region far from data (a 3-cell-wide gap is bridged in 2 steps).
        let (rows, cols) = (12, 15);
        let h: Vec<f32> = (0..rows * cols)
            .map(|k| {
                let (r, c) = (k / cols, k % cols);
                if (r * 7 + c * 3) % 5 == 0 || (6..=8).contains(&c) {
                    f32::NAN
                } else {
                    (0.1 * r as f32 - 0.05 * c as f32 + 0.3 * ((r * c) % 4) as f32).sin()
                }
            })
            .collect();
        let mf = min_filter(&h, rows, cols, &MinFilterConfig::default()).unwrap();
        let naive_mf = naive_min_filter(&h, rows, cols, 30);
        assert_eq!(mf, naive_mf);
        assert!(mf.iter().all(|v| !v.is_nan()));
        let sm = smooth(&h, rows, cols).unwrap();
        let naive = naive_tent(&naive_mf, rows, cols);
        for (a, b) in sm.iter().zip(&naive) {
            assert!((a - b).abs() < 1e-6, "{a} vs {b}");
        }
        // NaN propagation: an unfillable NaN (all-NaN input) stays NaN everywhere.
        let all_nan = vec![f32::NAN; 25];
        assert!(smooth(&all_nan, 5, 5).unwrap().iter().all(|v| v.is_nan()));
        // A constant field is unchanged by the box filters (weights sum to 1).
        let c = vec![0.7f32; 20];
        assert!(
            box_filter_3x3(&c, 4, 5)
                .unwrap()
                .iter()
                .all(|v| (v - 0.7).abs() < 1e-6)
        );
        assert!(smooth(&c, 3, 5).is_err());
    }

    #[test]
    fn min_filter_takes_the_minimum_and_respects_its_reach() {
        // 1×9 row: known 5 at col 0 and 2 at col 8; reach 2 iterations.
        let mut h = vec![f32::NAN; 9];
        h[0] = 5.0;
        h[8] = 2.0;
        let cfg = MinFilterConfig {
            dilation_size: 1,
            iterations: 2,
        };
        let f = min_filter(&h, 1, 9, &cfg).unwrap();
        assert_eq!(&f[..3], &[5.0, 5.0, 5.0]);
        assert!(f[3].is_nan() && f[4].is_nan() && f[5].is_nan());
        assert_eq!(&f[6..], &[2.0, 2.0, 2.0]);
        // With enough iterations both fronts meet at col 4 in iteration 4, which takes the
        // smaller value 2; every cell is then filled, so the filter stops (the reference's early
        // stop) and col 3 keeps the 5 it got in iteration 3.
        let f = min_filter(&h, 1, 9, &MinFilterConfig::default()).unwrap();
        assert_eq!(f[4], 2.0);
        assert_eq!(f[3], 5.0);
        assert_eq!(f[5], 2.0);
    }

    #[test]
    fn foothold_layer_is_nearest_neighbour_with_distance_limit() {
        let g = GridMap::new("odom", 0.1, [0.0, 0.0], 20, 30);
        let feet = [[0.5, 0.5, 1.0], [2.5, 1.5, 2.0], [f64::NAN, 0.0, 9.0]];
        let l = foothold_layer(&g, &feet, None);
        for row in 0..20 {
            for col in 0..30 {
                let [x, y] = g.cell_center(row, col);
                let d0 = (x - 0.5).powi(2) + (y - 0.5).powi(2);
                let d1 = (x - 2.5).powi(2) + (y - 1.5).powi(2);
                let expect = if d0 <= d1 { 1.0 } else { 2.0 };
                assert_eq!(l[row * 30 + col], expect, "({row},{col})");
            }
        }
        let l = foothold_layer(&g, &feet, Some(0.3));
        assert_eq!(l[5 * 30 + 5], 1.0);
        assert!(l[19 * 30].is_nan());
        assert!(foothold_layer(&g, &[], None).iter().all(|v| v.is_nan()));
        // Many footholds: agree with brute force.
        let many: Vec<[f64; 3]> = (0..200)
            .map(|i| {
                let t = i as f64;
                [(t * 0.37) % 3.1, (t * 0.71) % 2.2 - 0.1, t]
            })
            .collect();
        let l = foothold_layer(&g, &many, None);
        for row in 0..20 {
            for col in 0..30 {
                let [x, y] = g.cell_center(row, col);
                let best = many
                    .iter()
                    .map(|p| (p[0] - x).powi(2) + (p[1] - y).powi(2))
                    .enumerate()
                    .fold(
                        (f64::INFINITY, 0),
                        |b, (i, d)| if d < b.0 { (d, i) } else { b },
                    );
                assert_eq!(l[row * 30 + col], many[best.1][2] as f32);
            }
        }
    }
}
