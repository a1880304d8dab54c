//! One ray against the [`SupportSurface`]: a two-level Amanatides–Woo grid walk (8×8-quad blocks
//! with height bounds, then quads) and an exact ray–triangle test in each quad it must look at.

use serde::{Deserialize, Serialize};

use super::surface::{BLOCK_QUADS, SupportSurface};

/// Padding of the height slab a ray is clipped to, m: a ray meeting a flat map exactly at its
/// height must keep a non-empty interval despite rounding.
pub(crate) const SLAB_PAD_M: f64 = 1e-6;
/// Padding of the block and quad height-bound tests, m (rounding of the ray height).
const BOUND_PAD_M: f64 = 1e-9;

/// `min` without NaN handling (inputs here are never NaN): one instruction instead of four.
/// Shared with the rasteriser.
#[inline(always)]
pub(crate) fn min(a: f64, b: f64) -> f64 {
    if a < b { a } else { b }
}

/// `max` without NaN handling.
#[inline(always)]
pub(crate) fn max(a: f64, b: f64) -> f64 {
    if a > b { a } else { b }
}

/// Result of casting one ray.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum RayHit {
    /// The ray meets the surface at `range_m` (distance from the origin along the unit ray, m);
    /// the hit point lies in grid cell `(row, col)`.
    Hit {
        /// Distance along the ray, m.
        range_m: f64,
        /// Cell row (along y) containing the hit point.
        row: usize,
        /// Cell column (along x) containing the hit point.
        col: usize,
    },
    /// The ray leaves the map or passes the maximum range without meeting the surface.
    Miss,
    /// The ray entered an unknown quad, at `range_m`, while within the height range of the known
    /// surface: what lies behind is not known to be visible, so there is no label.
    Unknown {
        /// Distance along the ray where it entered the unknown quad, m.
        range_m: f64,
    },
}

impl SupportSurface {
    /// Cast a ray from `origin_m` (world = map frame, m) along the unit vector `dir`, up to
    /// `max_range_m`.
    ///
    /// The surface is two-sided: the first crossing counts, from above or below. Outside the
    /// map, and above or below the height range of the known surface, there is nothing to hit
    /// and nothing unknown: rays are clipped to the map's extent and to that height slab before
    /// the walk, so unknown quads only stop rays that pass through them low enough to hit
    /// something.
    pub fn cast_ray(&self, origin_m: [f64; 3], dir: [f64; 3], max_range_m: f64) -> RayHit {
        if self.z_min > self.z_max {
            return RayHit::Miss; // Nothing known.
        }
        if !origin_m.iter().chain(&dir).all(|v| v.is_finite()) || max_range_m.is_nan() {
            return RayHit::Miss;
        }
        let inv_res = 1.0 / self.resolution_m;
        // Grid coordinates: quad (qr, qc) spans X ∈ [qc, qc + 1], Y ∈ [qr, qr + 1].
        let o = [
            (origin_m[0] - self.first_centre_xy_m[0]) * inv_res,
            (origin_m[1] - self.first_centre_xy_m[1]) * inv_res,
        ];
        let d = [dir[0] * inv_res, dir[1] * inv_res];
        let (oz, dz) = (origin_m[2], dir[2]);
        let extent = [(self.cols - 1) as f64, (self.rows - 1) as f64];

        let inv = [1.0 / d[0], 1.0 / d[1]];
        let mut t0 = 0.0f64;
        let mut t1 = max_range_m;
        for (oi, di, inv_i, lo, hi) in [
            (o[0], d[0], inv[0], 0.0, extent[0]),
            (o[1], d[1], inv[1], 0.0, extent[1]),
            (
                oz,
                dz,
                1.0 / dz,
                self.z_min - SLAB_PAD_M,
                self.z_max + SLAB_PAD_M,
            ),
        ] {
            // (Subnormal components count as 0, so that no inverse is infinite.)
            if di.abs() < 1e-300 {
                if oi < lo || oi > hi {
                    return RayHit::Miss;
                }
            } else {
                let (a, b) = ((lo - oi) * inv_i, (hi - oi) * inv_i);
                t0 = max(t0, min(a, b));
                t1 = min(t1, max(a, b));
            }
        }
        if t0 > t1 {
            return RayHit::Miss;
        }
        let ray = LocalRay { o, d, oz, dz };
        let block = BLOCK_QUADS as f64;
        let outcome = traverse(
            &ray,
            inv,
            t0,
            t1,
            block,
            [0, 0],
            [self.block_cols as isize, self.block_rows as isize],
            |bx, by, ta, tb| {
                let b = self.blocks[by as usize * self.block_cols + bx as usize];
                let (lo, hi) = ray.z_range(ta, tb);
                if !b.has_unknown
                    && (hi < f64::from(b.z_min) - BOUND_PAD_M
                        || lo > f64::from(b.z_max) + BOUND_PAD_M)
                {
                    return None;
                }
                let q_lo = [bx * BLOCK_QUADS as isize, by * BLOCK_QUADS as isize];
                let q_hi = [
                    (q_lo[0] + BLOCK_QUADS as isize).min(self.cols as isize - 1),
                    (q_lo[1] + BLOCK_QUADS as isize).min(self.rows as isize - 1),
                ];
                traverse(&ray, inv, ta, tb, 1.0, q_lo, q_hi, |qx, qy, qa, qb| {
                    self.visit_quad(&ray, qx as usize, qy as usize, qa, qb)
                })
            },
        );
        match outcome {
            Some(QuadOutcome::Hit(t)) => {
                let (row, col) = CellLocator::new(self, origin_m).cell(dir, t);
                RayHit::Hit {
                    range_m: t,
                    row,
                    col,
                }
            }
            Some(QuadOutcome::Unknown(t)) => RayHit::Unknown { range_m: t },
            None => RayHit::Miss,
        }
    }

    /// Test quad `(qy, qx)` over the ray interval `[ta, tb]`.
    #[inline]
    fn visit_quad(
        &self,
        ray: &LocalRay,
        qx: usize,
        qy: usize,
        ta: f64,
        tb: f64,
    ) -> Option<QuadOutcome> {
        let [q_min, q_max] = self.quad_bounds[qy * (self.cols - 1) + qx];
        if q_min.is_nan() {
            return Some(QuadOutcome::Unknown(ta));
        }
        let (lo, hi) = ray.z_range(ta, tb);
        if hi < f64::from(q_min) - BOUND_PAD_M || lo > f64::from(q_max) + BOUND_PAD_M {
            return None;
        }
        let i = qy * self.cols + qx;
        let e = &self.elevation_m;
        let h = [e[i], e[i + 1], e[i + self.cols], e[i + self.cols + 1]];
        let h = h.map(f64::from);
        intersect_quad(h, ray, qx as f64, qy as f64, ta, tb).map(QuadOutcome::Hit)
    }
}

/// Finds the cell that contains a point along a ray from one origin (the nearest cell centre,
/// clamped to the map); shared by the DDA and the rasteriser, so both make the same choice.
#[derive(Debug, Clone, Copy)]
pub(crate) struct CellLocator {
    /// Origin in grid units from the centre of cell (0, 0).
    pub(crate) o: [f64; 2],
    pub(crate) inv_res: f64,
    pub(crate) rows: usize,
    pub(crate) cols: usize,
}

impl CellLocator {
    pub(crate) fn new(surface: &SupportSurface, origin_m: [f64; 3]) -> Self {
        let inv_res = 1.0 / surface.resolution_m;
        CellLocator {
            o: [
                (origin_m[0] - surface.first_centre_xy_m[0]) * inv_res,
                (origin_m[1] - surface.first_centre_xy_m[1]) * inv_res,
            ],
            inv_res,
            rows: surface.rows,
            cols: surface.cols,
        }
    }

    /// Cell `(row, col)` of the point at `t` along the unit world ray `dir`.
    #[inline]
    pub(crate) fn cell(&self, dir: [f64; 3], t: f64) -> (usize, usize) {
        self.cell_of_scaled([dir[0] * self.inv_res, dir[1] * self.inv_res], t)
    }

    /// As [`CellLocator::cell`], with the ray's x, y already in grid units per metre.
    #[inline]
    pub(crate) fn cell_of_scaled(&self, d: [f64; 2], t: f64) -> (usize, usize) {
        (
            clamp_cell(self.o[1] + t * d[1], self.rows),
            clamp_cell(self.o[0] + t * d[0], self.cols),
        )
    }
}

/// Index of the cell whose centre is nearest to grid coordinate `x`, clamped to `[0, n)`.
///
/// The cast truncates, which is `floor` for the values ≥ 0 that `max` leaves (and avoids a libm
/// call); NaN becomes 0 and values past `i32::MAX` saturate, then clamp to `n − 1`. (`i32`, not
/// `usize`: x86-64 converts doubles to signed integers in one instruction, also in vectors.)
#[inline(always)]
pub(crate) fn clamp_cell(x: f64, n: usize) -> usize {
    (((x + 0.5).max(0.0) as i32) as usize).min(n - 1)
}

/// What a quad visit found.
#[derive(Debug, Clone, Copy)]
enum QuadOutcome {
    Hit(f64),
    Unknown(f64),
}

/// The ray in grid coordinates (x, y in cells from the centre of cell (0, 0); z in metres; the
/// parameter t stays metres along the unit world ray).
#[derive(Debug, Clone, Copy)]
struct LocalRay {
    o: [f64; 2],
    d: [f64; 2],
    oz: f64,
    dz: f64,
}

impl LocalRay {
    /// Lowest and highest ray height over `[ta, tb]`, m.
    #[inline]
    fn z_range(&self, ta: f64, tb: f64) -> (f64, f64) {
        let (za, zb) = (self.oz + ta * self.dz, self.oz + tb * self.dz);
        if za < zb { (za, zb) } else { (zb, za) }
    }
}

/// Amanatides–Woo walk over square cells of edge `cell` (grid units) with indices in
/// `[lo, hi)`, over the ray interval `[t0, t1]`; `visit(ix, iy, ta, tb)` sees each cell in ray
/// order and stops the walk by returning `Some`.
#[inline(always)]
fn traverse<R>(
    ray: &LocalRay,
    inv: [f64; 2],
    t0: f64,
    t1: f64,
    cell: f64,
    lo: [isize; 2],
    hi: [isize; 2],
    mut visit: impl FnMut(isize, isize, f64, f64) -> Option<R>,
) -> Option<R> {
    if lo[0] >= hi[0] || lo[1] >= hi[1] {
        return None;
    }
    let start = |k: usize| {
        let p = ray.o[k] + t0 * ray.d[k];
        // Truncation equals floor for p ≥ 0; p < 0 only happens by rounding at the grid's
        // lower edge, where the clamp gives the same cell. (`floor` is a libm call here.)
        ((p / cell) as isize).clamp(lo[k], hi[k] - 1)
    };
    let (mut ix, mut iy) = (start(0), start(1));
    let step = |dk: f64| -> isize {
        if dk > 0.0 {
            1
        } else if dk < 0.0 {
            -1
        } else {
            0
        }
    };
    let (sx, sy) = (step(ray.d[0]), step(ray.d[1]));
    // Ray parameter where the walk leaves cell index `i` along axis `k` (step `s`); computed
    // from the index, not accumulated, so every boundary is exact to one rounding.
    let boundary = |i: isize, s: isize, k: usize| -> f64 {
        match s {
            1 => ((i + 1) as f64 * cell - ray.o[k]) * inv[k],
            -1 => (i as f64 * cell - ray.o[k]) * inv[k],
            _ => f64::INFINITY,
        }
    };
    let (mut next_x, mut next_y) = (boundary(ix, sx, 0), boundary(iy, sy, 1));
    let mut t = t0;
    loop {
        let t_exit = max(min(min(next_x, next_y), t1), t);
        if let Some(r) = visit(ix, iy, t, t_exit) {
            return Some(r);
        }
        if t_exit >= t1 {
            return None;
        }
        // Only the crossed axis's boundary moves.
        if next_x <= next_y {
            ix += sx;
            if ix < lo[0] || ix >= hi[0] {
                return None;
            }
            next_x = boundary(ix, sx, 0);
        } else {
            iy += sy;
            if iy < lo[1] || iy >= hi[1] {
                return None;
            }
            next_y = boundary(iy, sy, 1);
        }
        t = t_exit;
    }
}

/// First crossing of the ray with the two triangles of the quad whose corner `(u, v) = (0, 0)`
/// is at grid position `(qx, qy)`, within `[ta, tb]`.
///
/// Heights `h = [h00, h10, h01, h11]` at `(u, v) = (0,0), (1,0), (0,1), (1,1)` (u along x =
/// columns, v along y = rows). Triangle A (`u + v ≤ 1`): `z = h00 + (h10 − h00) u + (h01 − h00) v`;
/// triangle B (`u + v ≥ 1`): `z = h11 + (h11 − h01)(u − 1) + (h11 − h10)(v − 1)`. Along the ray the
/// height difference `f(t) = z_ray(t) − z_surface(t)` is linear on each triangle's piece, so the
/// crossing is found exactly by one interpolation per piece.
#[inline]
fn intersect_quad(h: [f64; 4], ray: &LocalRay, qx: f64, qy: f64, ta: f64, tb: f64) -> Option<f64> {
    let [h00, h10, h01, h11] = h;
    let (u0, v0) = (ray.o[0] - qx, ray.o[1] - qy);
    let [du, dv] = ray.d;
    let f_a = |t: f64| {
        let (u, v) = (u0 + t * du, v0 + t * dv);
        ray.oz + t * ray.dz - (h00 + (h10 - h00) * u + (h01 - h00) * v)
    };
    let f_b = |t: f64| {
        let (u, v) = (u0 + t * du, v0 + t * dv);
        ray.oz + t * ray.dz - (h11 + (h11 - h01) * (u - 1.0) + (h11 - h10) * (v - 1.0))
    };
    let s = |t: f64| u0 + t * du + v0 + t * dv - 1.0;
    let (sa, sb) = (s(ta), s(tb));
    let crossing = |t1: f64, t2: f64, f1: f64, f2: f64| -> Option<f64> {
        if f1 == 0.0 {
            Some(t1)
        } else if f2 == 0.0 {
            Some(t2)
        } else if (f1 > 0.0) != (f2 > 0.0) {
            Some(t1 + (t2 - t1) * (f1 / (f1 - f2)))
        } else {
            None
        }
    };
    if sa <= 0.0 && sb <= 0.0 {
        crossing(ta, tb, f_a(ta), f_a(tb))
    } else if sa >= 0.0 && sb >= 0.0 {
        crossing(ta, tb, f_b(ta), f_b(tb))
    } else {
        let td = ta + (tb - ta) * (sa / (sa - sb));
        if sa < 0.0 {
            crossing(ta, td, f_a(ta), f_a(td)).or_else(|| crossing(td, tb, f_b(td), f_b(tb)))
        } else {
            crossing(ta, td, f_b(ta), f_b(td)).or_else(|| crossing(td, tb, f_a(td), f_a(tb)))
        }
    }
}
