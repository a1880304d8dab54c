//! A bilinear height field over a regular node grid, with exact ray intersection.
//!
//! Between nodes the surface is the bilinear interpolant, so it is defined exactly at every
//! (x, y) and its gradient is analytic inside each cell. Rays are intersected exactly: a 2-D DDA
//! walks blocks of cells (skipping those whose maximum lies below the ray), then cells, and solves
//! the quadratic `z_ray(t) = h(x(t), y(t))` in each candidate cell.

use nalgebra::Vector3;

use spf_types::float::{f64_to_index, index_to_f64, max as fmax, min as fmin};

/// Cells per acceleration block along each axis (16: fewest instructions per meadow frame of 4, 8, 16
/// and 32, with the block planes).
const BLOCK: usize = 16;

/// A height field: `nx × ny` nodes spaced `cell_m`, node (0, 0) at `origin_xy_m`.
#[derive(Debug, Clone)]
pub struct HeightField {
    origin: [f64; 2],
    cell: f64,
    /// 1 / `cell`.
    inv_cell: f64,
    nx: usize,
    ny: usize,
    /// Node heights, row-major (`j * nx + i`), metres.
    z: Vec<f32>,
    /// Per block, `[max, a, b, c]` (one look-up for a block's tests): its maximum node height,
    /// and an upper bounding plane `z ≤ a + b (x − x_0) + c (y − y_0)`, with (x_0, y_0) the
    /// grid's corner (`origin`): the least-squares plane of the block's nodes raised by their
    /// largest residual. Over a cell, plane minus bilinear patch is bilinear, so its minimum is
    /// at a node: the plane bounds the whole surface of the block, and is far tighter than the
    /// maximum on slopes (rays skimming a slope or a canopy skip most of its cells).
    blocks: Vec<[f64; 4]>,
    /// Per cell (`j * (nx − 1) + i`): its four node heights `[00, 10, 01, 11]`, one look-up
    /// for a cell's test and patch (their maximum is the bilinear patch's).
    cells: Vec<[f32; 4]>,
    /// Per node: the surface gradient (dz/dx, dz/dy) by central differences (one-sided at the
    /// edges), what [`HeightField::smooth_normal`] interpolates.
    node_slope: Vec<[f32; 2]>,
    bnx: usize,
    bny: usize,
    z_max: f64,
    z_min: f64,
}

/// Where a ray meets a height field.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurfaceHit {
    /// Ray parameter (distance for a unit direction), metres.
    pub t: f64,
    /// Analytic surface gradient (dz/dx, dz/dy) at the hit.
    pub gradient: [f64; 2],
}

impl HeightField {
    /// A field sampling `f(x, y)` at every node.
    pub fn from_fn(
        origin_xy_m: [f64; 2],
        cell_m: f64,
        nx: usize,
        ny: usize,
        f: impl Fn(f64, f64) -> f64 + Sync,
    ) -> Self {
        use rayon::prelude::*;
        let z: Vec<f32> = (0..ny)
            .into_par_iter()
            .flat_map_iter(|j| {
                let f = &f;
                (0..nx).map(move |i| {
                    f(
                        origin_xy_m[0] + i as f64 * cell_m,
                        origin_xy_m[1] + j as f64 * cell_m,
                    ) as f32
                })
            })
            .collect();
        Self::from_nodes(origin_xy_m, cell_m, nx, ny, z)
    }

    /// A field from node heights (`j * nx + i`).
    pub fn from_nodes(
        origin_xy_m: [f64; 2],
        cell_m: f64,
        nx: usize,
        ny: usize,
        z: Vec<f32>,
    ) -> Self {
        assert!(
            nx >= 2 && ny >= 2 && z.len() == nx * ny,
            "height field needs ≥ 2×2 nodes"
        );
        let bnx = (nx - 1).div_ceil(BLOCK);
        let bny = (ny - 1).div_ceil(BLOCK);
        let mut block_max = vec![f32::NEG_INFINITY; bnx * bny];
        for j in 0..ny {
            for i in 0..nx {
                let v = z[j * nx + i];
                // A node on a block edge belongs to the blocks on both sides.
                let bi0 = i.saturating_sub(1) / BLOCK;
                let bj0 = j.saturating_sub(1) / BLOCK;
                for bj in bj0..=(j / BLOCK).min(bny - 1) {
                    for bi in bi0..=(i / BLOCK).min(bnx - 1) {
                        let m = &mut block_max[bj * bnx + bi];
                        *m = m.max(v);
                    }
                }
            }
        }
        let blocks = (0..bnx * bny)
            .map(|k| {
                let (bi, bj) = (k % bnx, k / bnx);
                let [a, b, c] = block_plane(&z, nx, ny, bi, bj, cell_m);
                // From the block centre to the grid's corner (offsets ≤ the grid's extent, so
                // the rounding stays far below the plane's margin).
                let half = BLOCK as f64 / 2.0;
                let xc = (bi as f64 * BLOCK as f64 + half) * cell_m;
                let yc = (bj as f64 * BLOCK as f64 + half) * cell_m;
                [f64::from(block_max[k]), a - b * xc - c * yc, b, c]
            })
            .collect();
        let cells: Vec<[f32; 4]> = (0..(ny - 1) * (nx - 1))
            .map(|k| {
                let (i, j) = (k % (nx - 1), k / (nx - 1));
                cell_corners(&z, j * nx + i, nx)
            })
            .collect();
        let z_max = z.iter().fold(f32::NEG_INFINITY, |a, &b| a.max(b)) as f64;
        let z_min = z.iter().fold(f32::INFINITY, |a, &b| a.min(b)) as f64;
        let node_slope = (0..nx * ny)
            .map(|k| {
                let (i, j) = (k % nx, k / nx);
                let h = |i: usize, j: usize| f64::from(z[j * nx + i]);
                let (il, ir) = (i.saturating_sub(1), (i + 1).min(nx - 1));
                let (jl, jr) = (j.saturating_sub(1), (j + 1).min(ny - 1));
                [
                    ((h(ir, j) - h(il, j)) / ((ir - il) as f64 * cell_m)) as f32,
                    ((h(i, jr) - h(i, jl)) / ((jr - jl) as f64 * cell_m)) as f32,
                ]
            })
            .collect();
        HeightField {
            origin: origin_xy_m,
            cell: cell_m,
            inv_cell: 1.0 / cell_m,
            nx,
            ny,
            z,
            blocks,
            cells,
            node_slope,
            bnx,
            bny,
            z_max,
            z_min,
        }
    }

    /// Node heights, row-major (`j * nx + i`), metres.
    pub(crate) fn node_heights(&self) -> &[f32] {
        &self.z
    }

    /// Node spacing, metres.
    pub fn cell_m(&self) -> f64 {
        self.cell
    }

    /// Smallest and largest (x, y) covered, metres.
    pub fn bounds(&self) -> [[f64; 2]; 2] {
        [
            self.origin,
            [
                self.origin[0] + index_to_f64(self.nx - 1) * self.cell,
                self.origin[1] + index_to_f64(self.ny - 1) * self.cell,
            ],
        ]
    }

    /// Nodes per row (the row-major stride of [`HeightField::node_heights`]).
    pub(crate) fn nodes_per_row(&self) -> usize {
        self.nx
    }

    /// 1 / the node spacing, per metre.
    pub(crate) fn inv_cell_m(&self) -> f64 {
        self.inv_cell
    }

    /// Largest node height, metres.
    pub fn max_height(&self) -> f64 {
        self.z_max
    }

    /// Smallest node height, metres.
    pub fn min_height(&self) -> f64 {
        self.z_min
    }

    #[inline]
    fn node(&self, i: usize, j: usize) -> f64 {
        f64::from(self.z[j * self.nx + i])
    }

    /// Cell indices and local coordinates (u, v) in [0, 1] of (x, y), clamped to the grid.
    #[inline]
    fn locate(&self, x: f64, y: f64) -> (usize, usize, f64, f64) {
        // Clamped to the grid (a NaN coordinate lands on 0).
        let gx = fmin(
            fmax((x - self.origin[0]) * self.inv_cell, 0.0),
            index_to_f64(self.nx - 1),
        );
        let gy = fmin(
            fmax((y - self.origin[1]) * self.inv_cell, 0.0),
            index_to_f64(self.ny - 1),
        );
        let i = f64_to_index(gx).min(self.nx - 2);
        let j = f64_to_index(gy).min(self.ny - 2);
        (i, j, gx - index_to_f64(i), gy - index_to_f64(j))
    }

    /// [`HeightField::locate`] as the row-major index of the cell's node `[i, j]` (its other
    /// nodes: `+ 1`, `+ nx`, `+ nx + 1`): for fields on the same grid.
    #[inline(always)]
    pub(crate) fn cell_index(&self, x: f64, y: f64) -> (usize, f64, f64) {
        let (i, j, u, v) = self.locate(x, y);
        (j * self.nx + i, u, v)
    }

    /// An upper bound of the surface over the square of half-width `half_m` around (x, y):
    /// the highest node of the cells it overlaps (a bilinear patch lies below its highest
    /// node; outside the grid the surface continues its edge, so the square is clamped).
    pub(crate) fn max_around(&self, x: f64, y: f64, half_m: f64) -> f64 {
        let index = |v: f64, o: f64, n: usize| {
            f64_to_index(fmin(
                fmax((v - o) * self.inv_cell, 0.0),
                index_to_f64(n - 1),
            ))
        };
        let (i0, i1) = (
            index(x - half_m, self.origin[0], self.nx),
            (index(x + half_m, self.origin[0], self.nx) + 1).min(self.nx - 1),
        );
        let (j0, j1) = (
            index(y - half_m, self.origin[1], self.ny),
            (index(y + half_m, self.origin[1], self.ny) + 1).min(self.ny - 1),
        );
        (j0..=j1)
            .flat_map(|j| (i0..=i1).map(move |i| (i, j)))
            .map(|(i, j)| self.node(i, j))
            .fold(f64::NEG_INFINITY, f64::max)
    }

    /// Index (`j * nx + i`) of the node nearest to (x, y), clamped to the grid.
    #[inline]
    pub(crate) fn nearest_node(&self, x: f64, y: f64) -> usize {
        let i =
            f64_to_index(fmax((x - self.origin[0]) * self.inv_cell + 0.5, 0.0)).min(self.nx - 1);
        let j =
            f64_to_index(fmax((y - self.origin[1]) * self.inv_cell + 0.5, 0.0)).min(self.ny - 1);
        j * self.nx + i
    }

    /// Bilinear coefficients `a + b u + c v + d u v` of cell (i, j).
    #[inline]
    fn coeffs(&self, i: usize, j: usize) -> [f64; 4] {
        patch_coeffs(self.cells[j * (self.nx - 1) + i])
    }

    /// The highest node of cell `k` (`j * (nx − 1) + i`).
    fn cell_top(&self, k: usize) -> f64 {
        corners_top(self.cells[k])
    }

    /// Height at (x, y), metres (clamped to the border outside the grid).
    #[inline]
    pub fn height(&self, x: f64, y: f64) -> f64 {
        let (i, j, u, v) = self.locate(x, y);
        let [a, b, c, d] = self.coeffs(i, j);
        a + b * u + c * v + d * u * v
    }

    /// Height and analytic gradient (dz/dx, dz/dy) at (x, y).
    #[inline]
    pub fn height_gradient(&self, x: f64, y: f64) -> (f64, [f64; 2]) {
        let (i, j, u, v) = self.locate(x, y);
        let [a, b, c, d] = self.coeffs(i, j);
        (
            a + b * u + c * v + d * u * v,
            self.patch_gradient([a, b, c, d], u, v),
        )
    }

    /// The gradient (dz/dx, dz/dy) of the bilinear patch `a + b u + c v + d u v` at (u, v).
    #[inline]
    fn patch_gradient(&self, [_, b, c, d]: [f64; 4], u: f64, v: f64) -> [f64; 2] {
        [(b + d * v) * self.inv_cell, (c + d * u) * self.inv_cell]
    }

    /// A smooth shading normal: node normals by central differences, bilinearly interpolated.
    #[inline]
    pub fn smooth_normal(&self, x: f64, y: f64) -> Vector3<f64> {
        let (i, j, u, v) = self.locate(x, y);
        let k = j * self.nx + i;
        let g = |k: usize| self.node_slope[k].map(f64::from);
        let (g00, g10, g01, g11) = (g(k), g(k + 1), g(k + self.nx), g(k + self.nx + 1));
        let lerp2 = |k: usize| {
            let a = g00[k] + u * (g10[k] - g00[k]);
            let b = g01[k] + u * (g11[k] - g01[k]);
            a + v * (b - a)
        };
        Vector3::new(-lerp2(0), -lerp2(1), 1.0).normalize()
    }

    /// First intersection of the ray `origin + t · dir` with the surface for `t` in
    /// `[t_min, t_max]`, or `None`. A ray starting below the surface hits at `t_min`.
    /// Rays leaving the grid's (x, y) extent miss.
    pub fn cast(
        &self,
        origin: &Vector3<f64>,
        dir: &Vector3<f64>,
        t_min: f64,
        t_max: f64,
    ) -> Option<SurfaceHit> {
        // One layer: its own lower layer is met where it is entered.
        self.cast_layered(self, origin, dir, t_min, t_max).1
    }

    /// Two casts in one walk: the first crossing of `self` (an upper layer, e.g. a canopy top)
    /// and the first crossing of `lower` after it, for `t` in `[t_min, t_max]`. `lower` must
    /// share this field's grid and lie nowhere above it, so that it cannot be met first; the
    /// results equal `self.cast(..)` and `lower.cast(o, d, entry, t_max)`, without the second
    /// cast's set-up and block walk.
    pub(crate) fn cast_layered(
        &self,
        lower: &HeightField,
        origin: &Vector3<f64>,
        dir: &Vector3<f64>,
        t_min: f64,
        t_max: f64,
    ) -> (Option<f64>, Option<SurfaceHit>) {
        debug_assert!(
            self.origin == lower.origin
                && self.cell == lower.cell
                && (self.nx, self.ny) == (lower.nx, lower.ny),
            "layers on different grids"
        );
        let inv_d = inv_xy(dir);
        let Some((ta, tb)) = self.clip(origin, dir, inv_d, t_min, t_max) else {
            return (None, None);
        };
        let p = origin + dir * ta;
        // One look-up of the start's cell for both layers (they share the grid).
        let (i, j, u, v) = self.locate(p.x, p.y);
        let at = |c: [f64; 4]| c[0] + c[1] * u + c[2] * v + c[3] * u * v;
        let mut entry = (p.z <= at(self.coeffs(i, j))).then_some(ta);
        if entry.is_some() {
            let c = lower.coeffs(i, j);
            if p.z <= at(c) {
                let gradient = lower.patch_gradient(c, u, v);
                return (entry, Some(SurfaceHit { t: ta, gradient }));
            }
        }
        let bsize = self.cell * BLOCK as f64;
        let mut found = None;
        dda(
            self.origin,
            bsize,
            self.inv_cell * (1.0 / BLOCK as f64),
            self.bnx,
            self.bny,
            origin,
            dir,
            inv_d,
            ta,
            tb,
            |bi, bj, t0, t1| {
                // Before the entry the upper layer's block bounds the search, after it the lower
                // one's. An entry inside the block hands the rest of the block to the lower
                // layer, whose plane may lie elsewhere: the walk then goes on to the block's end,
                // searching only where the rest of the ray is under the lower layer's bounds.
                let before_entry = entry.is_none();
                let layer = if before_entry { self } else { lower };
                let Some((ts, te)) = layer.below_block(bi, bj, origin, dir, t0, t1) else {
                    return false;
                };
                // After an entry in this block: the stretch of its rest under the lower bounds.
                let mut lower_span = (f64::NEG_INFINITY, f64::INFINITY);
                dda(
                    self.origin,
                    self.cell,
                    self.inv_cell,
                    self.nx - 1,
                    self.ny - 1,
                    origin,
                    dir,
                    inv_d,
                    ts,
                    if before_entry { t1 } else { te },
                    |i, j, c0, c1| {
                        let from = match entry {
                            Some(_) => c0,
                            // Past the upper plane's span of the block, unentered: no entry here.
                            None if c0 > te => return true,
                            None => match self.cell_root(i, j, origin, dir, c0, c1).map(|r| r.t) {
                                Some(t_in) => {
                                    entry = Some(t_in);
                                    match lower.below_block(bi, bj, origin, dir, t_in, t1) {
                                        Some(span) => lower_span = span,
                                        // The rest of the block lies above the lower layer.
                                        None => return true,
                                    }
                                    t_in
                                }
                                None => return false,
                            },
                        };
                        let (lo, hi) = lower_span;
                        if c0 > hi {
                            return true;
                        }
                        if c1 < lo {
                            return false;
                        }
                        if let Some(root) = lower.cell_root(i, j, origin, dir, from, c1) {
                            found = Some(root.surface_hit(lower));
                            true
                        } else {
                            false
                        }
                    },
                );
                found.is_some()
            },
        );
        (entry, found)
    }

    /// The part of `[t0, t1]` (the ray's span over block (bi, bj)) where the ray is not above
    /// the block's maximum and bounding plane, or `None` when there is none: the surface of the
    /// block can only be met there.
    #[inline(always)]
    fn below_block(
        &self,
        bi: usize,
        bj: usize,
        o: &Vector3<f64>,
        d: &Vector3<f64>,
        t0: f64,
        t1: f64,
    ) -> Option<(f64, f64)> {
        let [top, a, b, c] = self.blocks[bj * self.bnx + bi];
        if fmin(o.z + d.z * t0, o.z + d.z * t1) > top {
            return None;
        }
        // Height of the ray over the plane, linear in t (the origin's offset from the grid's
        // corner is the same for every block of a walk: computed once).
        let f0 = o.z - a - b * (o.x - self.origin[0]) - c * (o.y - self.origin[1]);
        let f1 = d.z - b * d.x - c * d.y;
        let (fa, fb) = (f0 + f1 * t0, f0 + f1 * t1);
        if fa > 0.0 && fb > 0.0 {
            return None;
        }
        let crossing = || fmin(fmax(t0 + (t1 - t0) * (fa / (fa - fb)), t0), t1);
        let ts = if fa > 0.0 { crossing() } else { t0 };
        let te = if fb > 0.0 { crossing() } else { t1 };
        Some((ts, te))
    }

    /// The part of `[t_min, t_max]` where the ray is over the grid's (x, y) box and not above
    /// the highest node, or `None` when that is empty.
    #[inline]
    fn clip(
        &self,
        origin: &Vector3<f64>,
        dir: &Vector3<f64>,
        inv_d: [f64; 2],
        t_min: f64,
        t_max: f64,
    ) -> Option<(f64, f64)> {
        let [[x0, y0], [x1, y1]] = self.bounds();
        // Clip to the grid's xy box and to the slab below z_max.
        let (mut ta, mut tb) = (t_min, t_max);
        for (o, d, inv, lo, hi) in [
            (origin.x, dir.x, inv_d[0], x0, x1),
            (origin.y, dir.y, inv_d[1], y0, y1),
        ] {
            if d.abs() < 1e-300 {
                if o < lo || o > hi {
                    return None;
                }
            } else {
                let (t0, t1) = ((lo - o) * inv, (hi - o) * inv);
                ta = fmax(ta, fmin(t0, t1));
                tb = fmin(tb, fmax(t0, t1));
            }
        }
        if dir.z.abs() > 1e-300 {
            let tz = (self.z_max - origin.z) / dir.z;
            if dir.z > 0.0 {
                tb = tb.min(tz);
            } else {
                ta = ta.max(tz);
            }
        } else if origin.z > self.z_max {
            return None;
        }
        (ta <= tb).then_some((ta, tb))
    }

    /// Exact first root of `z_ray − h` in cell (i, j) for `t ∈ [t0, t1]`, with the cell's
    /// coefficients and the ray's local coordinates at `t0` and their rates, from which the
    /// hit's gradient follows.
    #[inline(always)]
    fn cell_root(
        &self,
        i: usize,
        j: usize,
        o: &Vector3<f64>,
        d: &Vector3<f64>,
        t0: f64,
        t1: f64,
    ) -> Option<CellRoot> {
        let corners = self.cells[j * (self.nx - 1) + i];
        let (za, zb) = (o.z + d.z * t0, o.z + d.z * t1);
        if fmin(za, zb) > corners_top(corners) {
            return None;
        }
        let [a, b, c, dd] = patch_coeffs(corners);
        // Local coordinates at t0, and their rates per unit t.
        let u0 = (o.x + d.x * t0 - self.origin[0]) * self.inv_cell - index_to_f64(i);
        let v0 = (o.y + d.y * t0 - self.origin[1]) * self.inv_cell - index_to_f64(j);
        let (du, dv) = (d.x * self.inv_cell, d.y * self.inv_cell);
        // f(s) = z(t0 + s) − h(u0 + s du, v0 + s dv) = C + B s + A s².
        let cc = za - (a + b * u0 + c * v0 + dd * u0 * v0);
        let bb = d.z - (b * du + c * dv + dd * (u0 * dv + v0 * du));
        let aa = -dd * du * dv;
        let len = t1 - t0;
        let eps = 1e-12 * (1.0 + len);
        let s = if cc <= 0.0 {
            0.0
        } else {
            smallest_root_in(aa, bb, cc, len + eps)?.min(len)
        };
        Some(CellRoot {
            t: t0 + s,
            s,
            coeffs: [a, b, c, dd],
            uv: [u0, v0],
            duv: [du, dv],
        })
    }
}

/// The four nodes `[k, k + 1, k + nx, k + nx + 1]` of a row-major node array with `nx` nodes a
/// row (a cell's corners `[00, 10, 01, 11]`), as its two node pairs, one slice each: two
/// look-ups where four indexings had four bounds checks.
#[inline(always)]
pub(crate) fn cell_corners<T: Copy>(fields: &[T], k: usize, nx: usize) -> [T; 4] {
    let (lo, hi) = (&fields[k..k + 2], &fields[k + nx..k + nx + 2]);
    [lo[0], lo[1], hi[0], hi[1]]
}

/// A cell's bilinear patch `a + b u + c v + d u v` from its corners `[00, 10, 01, 11]`.
#[inline(always)]
fn patch_coeffs(corners: [f32; 4]) -> [f64; 4] {
    let [h00, h10, h01, h11] = corners.map(f64::from);
    [h00, h10 - h00, h01 - h00, h00 - h10 - h01 + h11]
}

/// The highest of a cell's corners (the bilinear patch's maximum), with one-instruction
/// maxima: heights are not NaN (were one, that cell's patch would have no root either way).
#[inline(always)]
fn corners_top(corners: [f32; 4]) -> f64 {
    let max = |a: f32, b: f32| if b > a { b } else { a };
    let [h00, h10, h01, h11] = corners;
    f64::from(max(max(h00, h10), max(h01, h11)))
}

/// A ray's first root in one cell ([`HeightField::cell_root`]).
struct CellRoot {
    /// Ray parameter of the root, and its offset from the search's start.
    t: f64,
    s: f64,
    /// The cell's bilinear coefficients `a + b u + c v + d u v`.
    coeffs: [f64; 4],
    /// Local coordinates at the search's start, and their rates per unit of ray parameter.
    uv: [f64; 2],
    duv: [f64; 2],
}

impl CellRoot {
    /// The hit with the surface gradient there, from the cell's own bilinear patch (the one
    /// the ray met; at a cell edge, where neighbouring patches' gradients differ, the patch it
    /// entered through). `field`: the field whose cell this is.
    #[inline(always)]
    fn surface_hit(&self, field: &HeightField) -> SurfaceHit {
        let (u, v) = (
            self.uv[0] + self.s * self.duv[0],
            self.uv[1] + self.s * self.duv[1],
        );
        SurfaceHit {
            t: self.t,
            gradient: field.patch_gradient(self.coeffs, u, v),
        }
    }
}

/// The upper bounding plane of block (bi, bj) (see `HeightField::block_plane`).
fn block_plane(z: &[f32], nx: usize, ny: usize, bi: usize, bj: usize, cell: f64) -> [f64; 3] {
    let (i0, j0) = (bi * BLOCK, bj * BLOCK);
    let (i1, j1) = ((i0 + BLOCK).min(nx - 1), (j0 + BLOCK).min(ny - 1));
    let centre = BLOCK as f64 / 2.0;
    let nodes = || {
        (j0..=j1).flat_map(move |j| {
            (i0..=i1).map(move |i| {
                (
                    (i as f64 - i0 as f64 - centre) * cell,
                    (j as f64 - j0 as f64 - centre) * cell,
                    f64::from(z[j * nx + i]),
                )
            })
        })
    };
    // Normal equations of z ≈ a + b x + c y.
    let (mut m, mut r) = (
        nalgebra::Matrix3::<f64>::zeros(),
        nalgebra::Vector3::<f64>::zeros(),
    );
    for (x, y, h) in nodes() {
        let v = nalgebra::Vector3::new(1.0, x, y);
        m += v * v.transpose();
        r += v * h;
    }
    let [a, b, c] = match m.lu().solve(&r) {
        Some(s) if s.iter().all(|v| v.is_finite()) => [s[0], s[1], s[2]],
        _ => [f64::NEG_INFINITY, 0.0, 0.0],
    };
    let lift = nodes()
        .map(|(x, y, h)| h - (a + b * x + c * y))
        .fold(f64::NEG_INFINITY, f64::max);
    let a = if lift.is_finite() {
        a + lift
    } else {
        f64::NEG_INFINITY
    };
    if !a.is_finite() {
        // Degenerate fit: the flat plane at the block's maximum.
        let top = nodes().map(|(_, _, h)| h).fold(f64::NEG_INFINITY, f64::max);
        return [top + PLANE_MARGIN_M, 0.0, 0.0];
    }
    // A margin far above the rounding of the ray–plane test (|z| ≲ 10³ m, ε ≈ 1e-16).
    [a + PLANE_MARGIN_M, b, c]
}

/// Height margin of the block planes above every node, metres.
const PLANE_MARGIN_M: f64 = 1e-6;

/// Smallest root `s ∈ [0, s_max]` of `A s² + B s + C` with `C > 0`.
#[inline]
fn smallest_root_in(a: f64, b: f64, c: f64, s_max: f64) -> Option<f64> {
    let scale = a.abs() * s_max * s_max + b.abs() * s_max;
    if a.abs() * s_max * s_max <= 1e-14 * scale.max(1e-300) || a == 0.0 {
        if b >= 0.0 {
            return None;
        }
        let s = -c / b;
        return (s <= s_max).then_some(s);
    }
    let disc = b * b - 4.0 * a * c;
    if disc < 0.0 {
        return None;
    }
    let sq = disc.sqrt();
    // Numerically stable pair: `q / a` and `c / q`, with `q = −(b + sign(b) √disc) / 2` (never
    // 0: b = 0 and disc = 0 would need ac = 0). Only one can be the answer, so one division.
    // For q > 0, `c / q > 0` is the smaller positive root when a > 0 (q² ≥ b²/4 ≥ ac), the only
    // one when a < 0 (the roots' product c/a < 0). For q < 0, `c / q < 0`, and `q / a` is the
    // other root (positive only when a < 0).
    let q = -0.5 * (b + b.signum() * sq);
    let s = if q > 0.0 { c / q } else { q / a };
    (s >= 0.0 && s <= s_max).then_some(s)
}

/// `[1 / d.x, 1 / d.y]` for [`dda`] (±∞ for a zero component, which the walk never uses).
#[inline]
pub(crate) fn inv_xy(d: &Vector3<f64>) -> [f64; 2] {
    [1.0 / d.x, 1.0 / d.y]
}

/// 2-D DDA over a grid of `nx × ny` cells of edge `cell` with corner `origin`: calls
/// `visit(i, j, t_enter, t_exit)` for each cell the ray crosses within `[ta, tb]`, in order, until
/// it returns `true`. Returns whether a visit returned `true`.
///
/// `inv_d` is `[1 / d.x, 1 / d.y]` (see [`inv_xy`]), computed once per ray by the caller: the
/// walk's set-up then multiplies where it divided.
#[allow(clippy::too_many_arguments)]
pub(crate) fn dda(
    origin: [f64; 2],
    cell: f64,
    inv_cell: f64,
    nx: usize,
    ny: usize,
    o: &Vector3<f64>,
    d: &Vector3<f64>,
    inv_d: [f64; 2],
    ta: f64,
    tb: f64,
    mut visit: impl FnMut(usize, usize, f64, f64) -> bool,
) -> bool {
    if ta > tb {
        return false;
    }
    let p = [o.x + d.x * ta, o.y + d.y * ta];
    let gx = (p[0] - origin[0]) * inv_cell;
    let gy = (p[1] - origin[1]) * inv_cell;
    // Clamped to the grid in floating point, then truncated: the same index as the floor
    // clamped to `0..n` (a NaN lands on 0), with one conversion and no rounding step.
    let first = |g: f64, n: usize| f64_to_index(fmin(fmax(g, 0.0), index_to_f64(n - 1))) as i64;
    let mut i = first(gx, nx);
    let mut j = first(gy, ny);
    let axis = |g: i64, dcomp: f64, inv: f64, o_comp: f64, org: f64| -> (i64, f64, f64) {
        if dcomp > 0.0 {
            (1, (org + (g + 1) as f64 * cell - o_comp) * inv, cell * inv)
        } else if dcomp < 0.0 {
            (-1, (org + g as f64 * cell - o_comp) * inv, -cell * inv)
        } else {
            (0, f64::INFINITY, f64::INFINITY)
        }
    };
    let (sx, mut tmx, tdx) = axis(i, d.x, inv_d[0], o.x, origin[0]);
    let (sy, mut tmy, tdy) = axis(j, d.y, inv_d[1], o.y, origin[1]);
    let mut t = ta;
    loop {
        let t_next = fmax(fmin(fmin(tmx, tmy), tb), t);
        if visit(i as usize, j as usize, t, t_next) {
            return true;
        }
        if t_next >= tb {
            return false;
        }
        if tmx < tmy {
            i += sx;
            tmx += tdx;
        } else {
            j += sy;
            tmy += tdy;
        }
        // One unsigned comparison per axis also rejects negative indices.
        if i as u64 >= nx as u64 || j as u64 >= ny as u64 {
            return false;
        }
        t = t_next;
    }
}

/// Azimuth sectors of a [`Horizon`].
const HORIZON_SECTORS: usize = 1024;

/// Horizontal distance from a [`Horizon`]'s origin within which its bounds come from single
/// cells rather than blocks (nearby, a block's maximum over its nearest distance is a loose
/// bound), metres.
const HORIZON_CELLS_WITHIN_M: f64 = 3.0;

/// Slack of the [`Horizon`] test (slope units): far above the rounding of the bounds.
const HORIZON_SLOPE_MARGIN: f64 = 1e-7;

/// Upper bounds, per azimuth sector around one origin, on the slope (rise over horizontal
/// run) at which a height field or a set of boxes can be seen from there: a ray from the
/// origin that rises more steeply than its sector's bound stays above all of it, so a cast of
/// it can be answered without a walk. Each box (a block of the field; near the origin, a cell)
/// contributes its top over its nearest horizontal distance (over its farthest where the top
/// lies below the origin) to every sector it spans, which bounds every point in it.
#[derive(Debug, Clone)]
pub(crate) struct Horizon {
    /// The origin, world frame.
    origin: [f64; 3],
    /// Per sector of the pseudo-angle [`pseudo_angle`] (`HORIZON_SECTORS` over [0, 4)): the
    /// bound (−∞: nothing in the sector; +∞: no ray of the sector is cleared).
    slope: Vec<f64>,
}

/// A ray direction as the [`Horizon`]s of one origin see it: its sector and slope, computed
/// once for all of them.
#[derive(Debug, Clone, Copy)]
pub(crate) struct HorizonRay {
    /// Sector, or `None` for a vertical (or NaN) direction, which no horizon clears.
    sector: Option<usize>,
    slope: f64,
}

impl HorizonRay {
    /// The sector and slope of direction `d`.
    #[inline]
    pub(crate) fn new(d: &Vector3<f64>) -> Self {
        let run = (d.x * d.x + d.y * d.y).sqrt();
        // (A NaN direction fails this too.)
        if run.is_nan() || run <= 1e-12 {
            return HorizonRay {
                sector: None,
                slope: 0.0,
            };
        }
        HorizonRay {
            sector: Some(sector(pseudo_angle(d.x, d.y))),
            slope: d.z / run,
        }
    }
}

/// A monotonic stand-in for the azimuth of (x, y), in [0, 4) (the "diamond angle": one
/// division, no trigonometry); opposite directions differ by exactly 2.
#[inline]
fn pseudo_angle(x: f64, y: f64) -> f64 {
    // (0, 0) gives NaN, which `sector` puts in sector 0; rays never ask for it.
    if y >= 0.0 {
        if x >= 0.0 {
            y / (x + y)
        } else {
            1.0 - x / (-x + y)
        }
    } else if x < 0.0 {
        2.0 - y / (-x - y)
    } else {
        3.0 + x / (x - y)
    }
}

#[inline]
fn sector(pseudo_angle: f64) -> usize {
    ((pseudo_angle * (HORIZON_SECTORS as f64 / 4.0)) as i64).clamp(0, HORIZON_SECTORS as i64 - 1)
        as usize
}

impl Horizon {
    /// Nothing seen from `origin` (every ray clears it) until boxes are added
    /// ([`Horizon::cover`]).
    pub(crate) fn empty(origin: &Vector3<f64>) -> Self {
        Horizon {
            origin: [origin.x, origin.y, origin.z],
            slope: vec![f64::NEG_INFINITY; HORIZON_SECTORS],
        }
    }

    /// Add the box `[lo, hi]` (x, y) with everything in it at or below `top` (z).
    pub(crate) fn cover(&mut self, lo: [f64; 2], hi: [f64; 2], top: f64) {
        let [ox, oy, oz] = self.origin;
        cover(&mut self.slope, [ox, oy], oz, lo, hi, top);
    }

    /// The bounds of `field` seen from `origin`.
    pub(crate) fn new(field: &HeightField, origin: &Vector3<f64>) -> Self {
        let mut h = Horizon::empty(origin);
        let (bsize, [_, [x_end, y_end]]) = (field.cell * BLOCK as f64, field.bounds());
        for bj in 0..field.bny {
            for bi in 0..field.bnx {
                let lo = [
                    field.origin[0] + bi as f64 * bsize,
                    field.origin[1] + bj as f64 * bsize,
                ];
                let hi = [(lo[0] + bsize).min(x_end), (lo[1] + bsize).min(y_end)];
                if box_distances([origin.x, origin.y], lo, hi).0 >= HORIZON_CELLS_WITHIN_M {
                    h.cover(lo, hi, field.blocks[bj * field.bnx + bi][0]);
                    continue;
                }
                let (i0, j0) = (bi * BLOCK, bj * BLOCK);
                for j in j0..(j0 + BLOCK).min(field.ny - 1) {
                    for i in i0..(i0 + BLOCK).min(field.nx - 1) {
                        let lo = [
                            field.origin[0] + i as f64 * field.cell,
                            field.origin[1] + j as f64 * field.cell,
                        ];
                        let hi = [lo[0] + field.cell, lo[1] + field.cell];
                        h.cover(lo, hi, field.cell_top(j * (field.nx - 1) + i));
                    }
                }
            }
        }
        h
    }

    /// The lowest of the sectors' slope bounds: a ray with a lower slope clears no sector.
    pub(crate) fn lowest_slope(&self) -> f64 {
        self.slope.iter().copied().fold(f64::INFINITY, fmin)
    }

    /// Whether the ray from the origin along `ray` stays above everything the horizon holds
    /// (`false`: it may meet it).
    #[inline]
    pub(crate) fn clears(&self, ray: &HorizonRay) -> bool {
        ray.sector
            .is_some_and(|k| ray.slope > self.slope[k] + HORIZON_SLOPE_MARGIN)
    }
}

/// Nearest and farthest horizontal distance from `o` to the box `[lo, hi]`.
fn box_distances(o: [f64; 2], lo: [f64; 2], hi: [f64; 2]) -> (f64, f64) {
    let gap = |k: usize| fmax(fmax(lo[k] - o[k], o[k] - hi[k]), 0.0);
    let reach = |k: usize| fmax((lo[k] - o[k]).abs(), (hi[k] - o[k]).abs());
    let (gx, gy, rx, ry) = (gap(0), gap(1), reach(0), reach(1));
    ((gx * gx + gy * gy).sqrt(), (rx * rx + ry * ry).sqrt())
}

/// Raise the sectors the box `[lo, hi]` spans (seen from `o`) to the steepest slope its
/// surface, no higher than `top`, can have from height `oz`.
fn cover(slope: &mut [f64], o: [f64; 2], oz: f64, lo: [f64; 2], hi: [f64; 2], top: f64) {
    let (near, far) = box_distances(o, lo, hi);
    let rise = top - oz;
    // Origin on or in the box: every direction.
    let inside = near < 1e-9;
    let bound = if rise > 0.0 {
        if inside { f64::INFINITY } else { rise / near }
    } else {
        rise / far
    };
    let mut raise = |k: usize| {
        let s = &mut slope[k % HORIZON_SECTORS];
        *s = fmax(*s, bound);
    };
    if inside {
        (0..HORIZON_SECTORS).for_each(raise);
        return;
    }
    let mut a = [
        pseudo_angle(lo[0] - o[0], lo[1] - o[1]),
        pseudo_angle(hi[0] - o[0], lo[1] - o[1]),
        pseudo_angle(lo[0] - o[0], hi[1] - o[1]),
        pseudo_angle(hi[0] - o[0], hi[1] - o[1]),
    ];
    let span = |a: &[f64; 4]| {
        let (mn, mx) = a
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(mn, mx), &v| {
                (fmin(mn, v), fmax(mx, v))
            });
        (mn, mx)
    };
    let (mut mn, mut mx) = span(&a);
    // A box seen from outside spans less than half a turn (2 in pseudo-angle): a wider span
    // is the one across the cut at 0.
    if mx - mn > 2.0 {
        for v in &mut a {
            if *v < 2.0 {
                *v += 4.0;
            }
        }
        (mn, mx) = span(&a);
    }
    // One sector of slack on either side for the rounding of the rays' pseudo-angles.
    let first = (mn * (HORIZON_SECTORS as f64 / 4.0)) as i64 - 1;
    let last = (mx * (HORIZON_SECTORS as f64 / 4.0)) as i64 + 1;
    for k in first..=last {
        raise(k.rem_euclid(HORIZON_SECTORS as i64) as usize);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wavy() -> HeightField {
        HeightField::from_fn([-5.0, -5.0], 0.1, 101, 101, |x, y| {
            0.3 * (0.9 * x).sin() * (0.7 * y).cos() + 0.05 * x
        })
    }

    #[test]
    fn ray_hits_lie_on_the_surface_to_a_micrometre() {
        let hf = wavy();
        let mut n = 0;
        for k in 0..400 {
            let a = k as f64 * 0.0157;
            let o = Vector3::new(
                -4.0 + (k % 7) as f64 * 0.3,
                -3.0 + (k % 5) as f64 * 0.5,
                1.2,
            );
            let d =
                Vector3::new(a.cos(), a.sin(), -0.15 - 0.4 * ((k % 11) as f64 / 11.0)).normalize();
            if let Some(hit) = hf.cast(&o, &d, 0.0, 100.0) {
                let p = o + d * hit.t;
                // Exact intersection: the only error is f64 rounding.
                assert!(
                    (p.z - hf.height(p.x, p.y)).abs() < 1e-6,
                    "{} vs {}",
                    p.z,
                    hf.height(p.x, p.y)
                );
                // The gradient is the analytic one at the hit (from the hit cell's patch; away
                // from cell edges, where neighbouring patches differ, that of any look-up).
                let cell_uv = [p.x, p.y].map(|c| (c * 10.0).rem_euclid(1.0));
                if cell_uv.iter().all(|f| (1e-6..1.0 - 1e-6).contains(f)) {
                    let (_, g) = hf.height_gradient(p.x, p.y);
                    assert!(
                        (g[0] - hit.gradient[0]).abs() < 1e-9
                            && (g[1] - hit.gradient[1]).abs() < 1e-9,
                        "{g:?} vs {:?}",
                        hit.gradient
                    );
                }
                // No earlier crossing: sample the ray densely before the hit.
                for s in 1..200 {
                    let q = o + d * (hit.t * s as f64 / 200.0);
                    assert!(q.z > hf.height(q.x, q.y) - 1e-9);
                }
                n += 1;
            } else {
                // A miss: the ray stays above the surface until it leaves the grid.
                for s in 0..2000 {
                    let q = o + d * (s as f64 * 0.01);
                    if q.x.abs() > 5.0 || q.y.abs() > 5.0 {
                        break;
                    }
                    assert!(q.z > hf.height(q.x, q.y), "missed a crossing at {q}");
                }
            }
        }
        assert!(n > 150, "only {n} hits");
    }

    #[test]
    fn layered_cast_equals_the_two_casts() {
        // An upper layer over `wavy`: a canopy 0–0.6 m tall with gaps (height 0) and steep
        // edges, on the same grid, so that block planes and entries inside blocks both occur.
        let lower = wavy();
        let upper = HeightField::from_fn([-5.0, -5.0], 0.1, 101, 101, |x, y| {
            let h = 0.6 * (1.3 * x + 0.4).sin().max(0.0) * (0.8 * y).cos().abs();
            lower.height(x, y) + if h > 0.1 { h } else { 0.0 }
        });
        let (mut entries, mut hits) = (0, 0);
        for k in 0..2000 {
            let a = k as f64 * 0.0311;
            let o = Vector3::new(
                -4.5 + (k % 13) as f64 * 0.7,
                -4.0 + (k % 7) as f64 * 1.1,
                0.4 + (k % 5) as f64 * 0.3,
            );
            let d =
                Vector3::new(a.cos(), a.sin(), -0.02 - 0.5 * ((k % 17) as f64 / 17.0)).normalize();
            let (entry, hit) = upper.cast_layered(&lower, &o, &d, 0.0, 30.0);
            // The same roots, solved from other cell-entry parameters: equal to rounding.
            let close = |a: Option<f64>, b: Option<f64>| match (a, b) {
                (Some(a), Some(b)) => (a - b).abs() < 1e-9,
                (a, b) => a.is_none() && b.is_none(),
            };
            let entry_2 = upper.cast(&o, &d, 0.0, 30.0).map(|h| h.t);
            assert!(close(entry, entry_2), "ray {k}: {entry:?} vs {entry_2:?}");
            let hit_2 = entry_2
                .and_then(|t| lower.cast(&o, &d, t, 30.0))
                .map(|h| h.t);
            assert!(
                close(hit.map(|h| h.t), hit_2),
                "ray {k}: {hit:?} vs {hit_2:?}"
            );
            // Independently of `cast`: each hit lies on its surface, with no crossing before
            // it (dense samples of the ray: before the entry above the upper layer, between
            // the entry and the hit above the lower one).
            let at = |t: f64| o + d * t;
            if let Some(te) = entry {
                let p = at(te);
                assert!(
                    (p.z - upper.height(p.x, p.y)).abs() < 1e-6 || te == 0.0,
                    "ray {k}"
                );
                // (An origin under the upper layer enters at 0.)
                for q in (1..200)
                    .filter(|_| te > 0.0)
                    .map(|s| at(te * s as f64 / 200.0))
                {
                    assert!(q.z > upper.height(q.x, q.y) - 1e-9, "ray {k}: early entry");
                }
                if let Some(h) = hit {
                    let p = at(h.t);
                    assert!((p.z - lower.height(p.x, p.y)).abs() < 1e-6, "ray {k}");
                    for q in (1..200).map(|s| at(te + (h.t - te) * s as f64 / 200.0)) {
                        assert!(q.z > lower.height(q.x, q.y) - 1e-9, "ray {k}: early hit");
                    }
                }
            }
            entries += usize::from(entry.is_some());
            hits += usize::from(hit.is_some());
        }
        assert!(
            entries > 1000 && hits > 800,
            "{entries} entries, {hits} hits"
        );
    }

    #[test]
    fn block_planes_bound_every_node() {
        let hf = wavy();
        for j in 0..hf.ny {
            for i in 0..hf.nx {
                let (x, y) = (-5.0 + i as f64 * 0.1, -5.0 + j as f64 * 0.1);
                // Every block touching the node.
                for bj in j.saturating_sub(1) / BLOCK..=(j / BLOCK).min(hf.bny - 1) {
                    for bi in i.saturating_sub(1) / BLOCK..=(i / BLOCK).min(hf.bnx - 1) {
                        let [_, a, b, c] = hf.blocks[bj * hf.bnx + bi];
                        // Relative to the grid's corner (−5, −5).
                        let plane = a + b * (x + 5.0) + c * (y + 5.0);
                        assert!(
                            plane >= hf.node(i, j),
                            "node ({i}, {j}), block ({bi}, {bj})"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn upward_and_outward_rays_miss() {
        let hf = wavy();
        let o = Vector3::new(0.0, 0.0, 1.0);
        assert!(
            hf.cast(&o, &Vector3::new(0.0, 0.6, 0.8), 0.0, 100.0)
                .is_none()
        );
        assert!(
            hf.cast(&o, &Vector3::new(1.0, 0.0, 0.0), 0.0, 100.0)
                .is_none()
        );
        // Straight down hits exactly at the height below.
        let hit = hf
            .cast(&o, &Vector3::new(0.0, 0.0, -1.0), 0.0, 100.0)
            .unwrap();
        assert!((hit.t - (1.0 - hf.height(0.0, 0.0))).abs() < 1e-9);
    }

    #[test]
    fn rays_the_horizon_clears_stay_above_the_field() {
        // A rough field (the wavy one plus 0.3 m spikes on a 0.7 m lattice, so that single
        // cells stick out) seen from origins below, level with and above its crests, inside
        // and outside the grid: every ray the horizon clears must miss (checked by the walk
        // and by dense samples), and it must clear most rising rays that do miss.
        let base = wavy();
        let hf = HeightField::from_fn([-5.0, -5.0], 0.1, 101, 101, |x, y| {
            let spike = ((x / 0.7).fract().abs() < 0.1 && (y / 0.7).fract().abs() < 0.1) as u8;
            base.height(x, y) + 0.3 * f64::from(spike)
        });
        let (mut cleared, mut rising_misses) = (0, 0);
        for (n, o) in [
            Vector3::new(0.3, -0.2, 0.5),
            Vector3::new(-3.7, 2.1, 0.9),
            Vector3::new(4.9, 4.9, 0.2),
            Vector3::new(-7.0, 1.0, 0.6),
            Vector3::new(1.0, 1.0, 3.0),
        ]
        .into_iter()
        .enumerate()
        {
            let horizon = Horizon::new(&hf, &o);
            for k in 0..3000 {
                let a = k as f64 * 0.0123 + n as f64;
                let e = -0.3 + 0.9 * ((k * 7919 % 1000) as f64 / 1000.0);
                let d = Vector3::new(a.cos(), a.sin(), e).normalize();
                let hit = hf.cast(&o, &d, 0.0, 100.0);
                if d.z > 0.0 && hit.is_none() {
                    rising_misses += 1;
                }
                if horizon.clears(&HorizonRay::new(&d)) {
                    cleared += 1;
                    assert!(hit.is_none(), "cleared ray {d} from {o} hits at {hit:?}");
                    for s in 0..3000 {
                        let q = o + d * (s as f64 * 0.005);
                        let [[x0, y0], [x1, y1]] = hf.bounds();
                        if (x0..=x1).contains(&q.x) && (y0..=y1).contains(&q.y) {
                            assert!(
                                q.z > hf.height(q.x, q.y),
                                "cleared ray {d} from {o} dips at {q}"
                            );
                        }
                    }
                }
            }
        }
        // The sharp side: rays aimed 0.1 mm under a node (every spike top and a lattice of
        // others, near and far) meet the field, and no horizon may clear them.
        for o in [Vector3::new(0.3, -0.2, 0.5), Vector3::new(-3.7, 2.1, 0.9)] {
            let horizon = Horizon::new(&hf, &o);
            for j in (0..101).step_by(3) {
                for i in (0..101).step_by(3) {
                    let node = Vector3::new(-5.0 + 0.1 * i as f64, -5.0 + 0.1 * j as f64, 0.0);
                    let target = node + Vector3::z() * (hf.height(node.x, node.y) - 1e-4);
                    let d = (target - o).normalize();
                    assert!(
                        !horizon.clears(&HorizonRay::new(&d)),
                        "cleared a ray into node {node} from {o}"
                    );
                }
            }
        }
        assert!(
            cleared * 10 > rising_misses * 7,
            "cleared {cleared} of {rising_misses} rising misses"
        );
        // A straight-up ray is left to the walk.
        assert!(
            !Horizon::new(&hf, &Vector3::new(0.0, 0.0, 5.0))
                .clears(&HorizonRay::new(&Vector3::z()))
        );
    }

    #[test]
    fn gradient_matches_finite_differences_inside_a_cell() {
        let hf = wavy();
        let (x, y, h) = (1.234, -2.345, 1e-6);
        let (_, g) = hf.height_gradient(x, y);
        let dx = (hf.height(x + h, y) - hf.height(x - h, y)) / (2.0 * h);
        let dy = (hf.height(x, y + h) - hf.height(x, y - h)) / (2.0 * h);
        assert!((g[0] - dx).abs() < 1e-6 && (g[1] - dy).abs() < 1e-6);
    }
}
