//! A whole label image at once: the support surface rasterised in ray space, with an exact
//! ray–triangle test per candidate pixel.
//!
//! Casting one ray per pixel walks the grid from the camera out to the hit, so the cost grows
//! with the range (≈ 900 instructions per ray on a 20 m map). Drawing the surface instead
//! touches each quad once and each pixel a few times, whatever the range. The output is the
//! DDA's (`cast_ray`) up to rounding, because nothing is approximated:
//!
//! - **Candidates.** The pixel rays are sorted once per camera into square bins of a warped
//!   pinhole plane ([`RayBins`]): `(W(x/z), W(y/z))` with `W(a) = a / (1 + c|a|)`, `c` chosen
//!   per camera so that a fisheye's rays spread evenly (`c = 0` is the pinhole plane itself).
//!   Under the pinhole map a triangle in front of the camera stays a triangle, and `W` is
//!   monotone per axis, so for every bin row the exact extent of a primitive's projected edges
//!   within that row gives every bin whose rays can meet it. That holds for any camera model:
//!   distortion only decides where the rays are, not which bin a ray is in.
//! - **Test.** A ray `t·d` meets triangle `ABC` inside iff the three triple products
//!   `(A×B)·d, (B×C)·d, (C×A)·d` have the sign of `(A×B)·C`, at `t = (A×B)·C / (n·d)` with
//!   `n·d` the sum of the three (camera frame, f64). Unknown quads are boxes spanning the
//!   height slab of the known surface, as the DDA treats them (it stops where a ray enters an
//!   unknown quad within that slab); runs of them along a row are merged into one box.
//! - **Z-buffer.** The nearest candidate per pixel wins; a hit beats an unknown box at equal
//!   range (the lowest mantissa bit of the stored range says which it is).
//!
//! Not rasterised, and cast with the DDA instead: rays within 10° of the image plane
//! (`d_z < cos 80°`, wide fisheyes' rims), and the whole image when the camera is within
//! `CLIP_Z_M / cos 80°` (0.6 mm) of the surface, where geometry behind the clip plane that
//! bounds footprints could be hit.

use rayon::prelude::*;

use super::RaycastReport;
use super::dda::{CellLocator, SLAB_PAD_M, max, min};
use super::surface::{BLOCK_QUADS, SupportSurface};

/// Rays with `d_z` below this (more than 80° off the optical axis) are not binned.
pub(crate) const MIN_RAY_DZ: f64 = 0.173_648_177_666_930_35;
/// Footprints are computed for the part of a primitive with `z_cam ≥ CLIP_Z_M`, m. A binned ray
/// reaches `z_cam < CLIP_Z_M` only within `CLIP_Z_M / MIN_RAY_DZ` of the camera.
const CLIP_Z_M: f64 = 1e-4;
/// Ranges below which geometry behind the clip plane could be hit, m.
const NEAR_M: f64 = CLIP_Z_M / MIN_RAY_DZ;
/// Rays per bin aimed at (over the bounding box of the warped rays).
const RAYS_PER_BIN: f64 = 6.0;
/// Warp parameters tried per camera (the one with the most even bins is kept).
const WARP_C: [f64; 5] = [0.0, 0.15, 0.3, 0.6, 1.0];
/// Relative margin of footprints: covers the rounding of projections, warps and clip points,
/// so that a ray on a footprint's edge is never left out.
const PAD: f64 = 1e-9;
/// Bin rows per rayon task of the drawing pass.
const BAND_BIN_ROWS: usize = 4;

/// `floor` for the bin arithmetic (a libm call on baseline x86-64; this is two instructions).
#[inline(always)]
fn floor(v: f64) -> f64 {
    let t = v as i64 as f64;
    if t > v { t - 1.0 } else { t }
}

/// `v` moved outward by the relative margin.
#[inline(always)]
fn pad_down(v: f64) -> f64 {
    v - PAD * (1.0 + v.abs())
}

#[inline(always)]
fn pad_up(v: f64) -> f64 {
    v + PAD * (1.0 + v.abs())
}

/// The warp `W(a) = a / (1 + c|a|)` of a pinhole coordinate (monotone for `c ≥ 0`).
#[inline(always)]
fn warp(c: f64, a: f64) -> f64 {
    a / (1.0 + c * a.abs())
}

/// `W⁻¹(w) = w / (1 − c|w|)`; ±∞ where `c|w| ≥ 1` (beyond every finite `a`).
#[inline]
fn unwarp(c: f64, w: f64) -> f64 {
    let den = 1.0 - c * w.abs();
    if den <= 0.0 {
        f64::INFINITY.copysign(w)
    } else {
        w / den
    }
}

/// Bin layout of warped coordinates.
#[derive(Debug, Clone, Copy)]
struct Grid {
    c: f64,
    w0: [f64; 2],
    bin: f64,
    inv_bin: f64,
    nbx: usize,
    nby: usize,
}

impl Grid {
    /// Bins of edge ≈ `RAYS_PER_BIN` rays over the bounding box of `ab` under warp `c`.
    fn new(c: f64, ab: &[[f64; 2]]) -> Grid {
        let mut lo = [f64::INFINITY; 2];
        let mut hi = [f64::NEG_INFINITY; 2];
        for p in ab {
            for k in 0..2 {
                let w = warp(c, p[k]);
                lo[k] = lo[k].min(w);
                hi[k] = hi[k].max(w);
            }
        }
        let span = [(hi[0] - lo[0]).max(1e-9), (hi[1] - lo[1]).max(1e-9)];
        let bin = (span[0] * span[1] * RAYS_PER_BIN / ab.len() as f64).sqrt();
        // At most 4096 bins per axis (a 16 M-pixel camera at the target density).
        let bin = bin.max(span[0] / 4095.0).max(span[1] / 4095.0);
        let inv_bin = 1.0 / bin;
        // floor((w − lo)·inv) is monotone in w, so w ≤ hi never lands past the last bin.
        let nbx = ((hi[0] - lo[0]) * inv_bin) as usize + 1;
        let nby = ((hi[1] - lo[1]) * inv_bin) as usize + 1;
        Grid {
            c,
            w0: lo,
            bin,
            inv_bin,
            nbx,
            nby,
        }
    }

    /// Bin of a binned ray's pinhole coordinates.
    #[inline]
    fn bin_of(&self, p: [f64; 2]) -> usize {
        let bx = ((warp(self.c, p[0]) - self.w0[0]) * self.inv_bin) as usize;
        let by = ((warp(self.c, p[1]) - self.w0[1]) * self.inv_bin) as usize;
        by * self.nbx + bx.min(self.nbx - 1)
    }

    /// Inclusive bin range along axis `k` of the pinhole interval `[lo, hi]` (padded), or
    /// `None` when no bin of that axis meets it.
    #[inline]
    fn range(&self, k: usize, lo: f64, hi: f64) -> Option<[u32; 2]> {
        let n = if k == 0 { self.nbx } else { self.nby } as f64;
        // Finite bounds (NaN → the widest), so that the warp and `floor` stay defined.
        let (lo, hi) = (lo.max(-1e300), hi.min(1e300));
        let cell = |a: f64| floor((warp(self.c, a) - self.w0[k]) * self.inv_bin);
        let (i0, i1) = (cell(pad_down(lo)), cell(pad_up(hi)));
        if !(i1 >= 0.0 && i0 < n) {
            return None;
        }
        Some([i0.max(0.0) as u32, i1.min(n - 1.0) as u32])
    }
}

/// The pixel rays of one camera sorted into bins of the warped pinhole plane (built once per
/// camera by [`crate::PixelRays`]).
#[derive(Debug, Clone)]
pub(crate) struct RayBins {
    grid: Grid,
    /// CSR offsets: the rays of bin `(bx, by)` are at `offsets[i]..offsets[i + 1]`,
    /// `i = by·nbx + bx`; within a bin, in pixel order.
    offsets: Vec<u32>,
    /// Binned unit rays (camera frame), in bin order, by component.
    xs: Vec<f64>,
    ys: Vec<f64>,
    zs: Vec<f64>,
    /// Pinhole `y/z` at the lower edge of each bin row (`nby + 1` values, ±∞ past the warp's
    /// range).
    row_b: Vec<f64>,
    /// Per binned ray: its pixel (row-major).
    pixel: Vec<u32>,
    /// Pixels of the camera.
    pixels: usize,
    /// The pixels without a binned ray (no ray, or one the rasteriser leaves to the walk), in
    /// pixel order.
    pub(crate) unbinned: Vec<u32>,
}

impl RayBins {
    /// Sort `rays_cam` (row-major, `None` = no ray) into bins.
    pub(crate) fn new(rays_cam: &[Option<[f64; 3]>]) -> Self {
        let binned: Vec<(u32, [f64; 2])> = rays_cam
            .iter()
            .enumerate()
            .filter_map(|(i, r)| {
                let d = (*r)?;
                (d.iter().all(|v| v.is_finite()) && d[2] >= MIN_RAY_DZ)
                    .then(|| (i as u32, [d[0] / d[2], d[1] / d[2]]))
            })
            .collect();
        let mut binned_pixel = vec![false; rays_cam.len()];
        for (i, _) in &binned {
            binned_pixel[*i as usize] = true;
        }
        let unbinned = (0..rays_cam.len() as u32)
            .filter(|&i| !binned_pixel[i as usize])
            .collect();
        if binned.is_empty() {
            return RayBins {
                grid: Grid::new(0.0, &[[0.0; 2]]),
                offsets: vec![0, 0],
                xs: Vec::new(),
                ys: Vec::new(),
                zs: Vec::new(),
                row_b: vec![f64::NEG_INFINITY, f64::INFINITY],
                pixel: Vec::new(),
                pixels: rays_cam.len(),
                unbinned,
            };
        }
        let ab: Vec<[f64; 2]> = binned.iter().map(|(_, p)| *p).collect();
        // The warp whose bins are most even: least Σ n² (the rays a bin shows each of its rays).
        let grid = WARP_C
            .iter()
            .map(|&c| {
                let grid = Grid::new(c, &ab);
                let mut counts = vec![0u32; grid.nbx * grid.nby];
                for p in &ab {
                    counts[grid.bin_of(*p)] += 1;
                }
                let cost: f64 = counts.iter().map(|&n| f64::from(n) * f64::from(n)).sum();
                (cost, grid)
            })
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map(|(_, grid)| grid)
            .expect("warps tried");
        let mut offsets = vec![0u32; grid.nbx * grid.nby + 1];
        for p in &ab {
            offsets[grid.bin_of(*p) + 1] += 1;
        }
        for i in 1..offsets.len() {
            offsets[i] += offsets[i - 1];
        }
        let mut fill = offsets.clone();
        let n = binned.len();
        let (mut xs, mut ys, mut zs) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        let mut pixel = vec![0u32; n];
        for (pixel_index, p) in &binned {
            let b = grid.bin_of(*p);
            let k = fill[b] as usize;
            fill[b] += 1;
            let d = rays_cam[*pixel_index as usize].expect("binned rays exist");
            (xs[k], ys[k], zs[k]) = (d[0], d[1], d[2]);
            pixel[k] = *pixel_index;
        }
        let row_b = (0..=grid.nby)
            .map(|i| unwarp(grid.c, grid.w0[1] + i as f64 * grid.bin))
            .collect();
        RayBins {
            grid,
            offsets,
            xs,
            ys,
            zs,
            row_b,
            pixel,
            pixels: rays_cam.len(),
            unbinned,
        }
    }

    /// Index range of the rays in bins `bx0..=bx1` of row `by`.
    #[inline]
    fn slice(&self, by: usize, bx0: usize, bx1: usize) -> (usize, usize) {
        let row = by * self.grid.nbx;
        (
            self.offsets[row + bx0] as usize,
            self.offsets[row + bx1 + 1] as usize,
        )
    }

    /// Bins of row `by` that the polygon edges `edges` over pinhole points `ab` reach: the
    /// extent of the edges clipped to the row's strip of `y/z`. `slope[e]` is edge `e`'s
    /// `da/db` (unused for an edge with `db = 0`).
    fn scan_row(
        &self,
        ab: &[[f64; 2]],
        edges: &[[u8; 2]],
        slope: &[f64],
        by: usize,
    ) -> Option<[u32; 2]> {
        let (b_lo, b_hi) = (pad_down(self.row_b[by]), pad_up(self.row_b[by + 1]));
        let mut a_lo = f64::INFINITY;
        let mut a_hi = f64::NEG_INFINITY;
        // Branch-free: which edges meet which rows is data, not a pattern a predictor learns.
        for (&[i, j], &k) in edges.iter().zip(slope) {
            let (p, q) = (ab[i as usize], ab[j as usize]);
            let (e_lo, e_hi) = (min(p[1], q[1]), max(p[1], q[1]));
            let (lo, hi) = (max(b_lo, e_lo), min(b_hi, e_hi));
            // The edge's part inside the strip, by its slope (no division per row); a
            // horizontal edge (inside or not) keeps its end points.
            let flat = e_lo == e_hi;
            let a0 = if flat { p[0] } else { p[0] + (lo - p[1]) * k };
            let a1 = if flat { q[0] } else { p[0] + (hi - p[1]) * k };
            let inside = lo <= hi;
            a_lo = if inside { min(a_lo, min(a0, a1)) } else { a_lo };
            a_hi = if inside { max(a_hi, max(a0, a1)) } else { a_hi };
        }
        if a_lo > a_hi {
            return None;
        }
        self.grid.range(0, a_lo, a_hi)
    }
}

/// Edges of a quad `[A, B, C, D]` = corners `(u, v) = (0,0), (1,0), (0,1), (1,1)`: the outline
/// and the diagonal `B–C`.
const QUAD_EDGES: [[u8; 2]; 5] = [[0, 1], [1, 3], [3, 2], [2, 0], [1, 2]];
/// Edges of a box with corner `i` at `(i & 1, (i >> 1) & 1, (i >> 2) & 1)`.
const BOX_EDGES: [[u8; 2]; 12] = [
    [0, 1],
    [2, 3],
    [4, 5],
    [6, 7],
    [0, 2],
    [1, 3],
    [4, 6],
    [5, 7],
    [0, 4],
    [1, 5],
    [2, 6],
    [3, 7],
];

/// Which bins a primitive may cover.
// Inline on purpose: nearly every primitive is a `Scan`, and boxing it would add an allocation
// and a pointer chase per primitive.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy)]
enum Footprint {
    /// All of the bins `[x0, x1] × [y0, y1]` (primitives that reach behind the clip plane).
    Rect([u32; 4]),
    /// Bin rows `[y0, y1]`, each scanned for the edges of the polygon with pinhole vertices
    /// `ab` (a footprint of one row takes the bins `cols` of the whole polygon's extent).
    Scan {
        rows: [u32; 2],
        cols: [u32; 2],
        ab: [[f64; 2]; 8],
        edges: &'static [[u8; 2]],
        /// `da/db` of each edge.
        slope: [f64; 12],
    },
}

impl Footprint {
    fn rows(&self) -> [u32; 2] {
        match self {
            Footprint::Rect([_, _, y0, y1]) => [*y0, *y1],
            Footprint::Scan { rows, .. } => *rows,
        }
    }
}

/// What is drawn, in grid coordinates: `X`, `Y` in cells from the centre of cell (0, 0), `Z`
/// in metres, relative to the camera centre; rays are `t·D` with `t` in metres.
#[derive(Debug, Clone, Copy)]
enum Shape {
    /// The two triangles of a known quad whose corner `(u, v) = (0, 0)` is at grid offset
    /// `−o` from the camera: `A` (`u + v ≤ 1`) is `z = h00 + a₀u + b₀v`, `B` (`u + v ≥ 1`) is
    /// `z = h11 + a₁(u − 1) + b₁(v − 1)`; `c` = the planes' heights above the camera at
    /// `(u, v) = o`, so that a ray meets plane `i` at `t = cᵢ / (D_z − aᵢD_u − bᵢD_v)`.
    Quad {
        o: [f64; 2],
        a: [f64; 2],
        b: [f64; 2],
        c: [f64; 2],
    },
    /// An unknown box `[lo, hi]` relative to the camera.
    Box { lo: [f64; 3], hi: [f64; 3] },
}

/// A primitive and its footprint.
#[derive(Debug, Clone, Copy)]
struct Prim {
    footprint: Footprint,
    shape: Shape,
}

/// The camera and surface of one image.
struct Scene<'a> {
    surface: &'a SupportSurface,
    bins: &'a RayBins,
    /// World (map) position of the camera centre, m.
    origin: [f64; 3],
    /// `world_from_cam` rotation, row-major.
    r: [[f64; 3]; 3],
    max_range_m: f64,
    /// Height slab of the unknown boxes, m (as the DDA clips rays).
    slab: [f64; 2],
    /// The camera centre in grid units (`CellLocator`'s origin).
    grid_o: [f64; 2],
}

impl Scene<'_> {
    /// Camera-frame coordinates of a world point.
    #[inline]
    fn to_cam(&self, p: [f64; 3]) -> [f64; 3] {
        let q = [
            p[0] - self.origin[0],
            p[1] - self.origin[1],
            p[2] - self.origin[2],
        ];
        let r = &self.r;
        [
            r[0][0] * q[0] + r[1][0] * q[1] + r[2][0] * q[2],
            r[0][1] * q[0] + r[1][1] * q[1] + r[2][1] * q[2],
            r[0][2] * q[0] + r[1][2] * q[1] + r[2][2] * q[2],
        ]
    }

    /// Distance from the camera centre to the world box `[lo, hi]`, m.
    fn distance_to_box(&self, lo: [f64; 3], hi: [f64; 3]) -> f64 {
        (0..3)
            .map(|k| {
                let o = self.origin[k];
                let d = (lo[k] - o).max(o - hi[k]).max(0.0);
                d * d
            })
            .sum::<f64>()
            .sqrt()
    }

    /// Footprint of the convex polytope (or quad) with camera-frame vertices `points` and
    /// edges `edges`. In front of the clip plane: scanned rows. Otherwise the bins of the part
    /// in front (its vertices there and the edges' crossings of the plane).
    fn footprint(&self, points: &[[f64; 3]], edges: &'static [[u8; 2]]) -> Option<Footprint> {
        let grid = &self.bins.grid;
        if points.iter().all(|p| p[2] >= CLIP_Z_M) {
            let mut ab = [[0.0; 2]; 8];
            let mut lo = [f64::INFINITY; 2];
            let mut hi = [f64::NEG_INFINITY; 2];
            for (q, p) in ab.iter_mut().zip(points) {
                let inv_z = 1.0 / p[2];
                *q = [p[0] * inv_z, p[1] * inv_z];
                for k in 0..2 {
                    lo[k] = min(lo[k], q[k]);
                    hi[k] = max(hi[k], q[k]);
                }
            }
            let rows = grid.range(1, lo[1], hi[1])?;
            let cols = grid.range(0, lo[0], hi[0])?;
            let mut slope = [0.0; 12];
            if rows[0] != rows[1] {
                for (k, &[i, j]) in slope.iter_mut().zip(edges) {
                    let (p, q) = (ab[i as usize], ab[j as usize]);
                    *k = (q[0] - p[0]) / (q[1] - p[1]);
                }
            }
            return Some(Footprint::Scan {
                rows,
                cols,
                ab,
                edges,
                slope,
            });
        }
        let mut lo = [f64::INFINITY; 2];
        let mut hi = [f64::NEG_INFINITY; 2];
        let mut add = |p: [f64; 3]| {
            for k in 0..2 {
                let a = p[k] / p[2];
                lo[k] = lo[k].min(a);
                hi[k] = hi[k].max(a);
            }
        };
        for p in points {
            if p[2] >= CLIP_Z_M {
                add(*p);
            }
        }
        for &[a, b] in edges {
            let (pa, pb) = (points[a as usize], points[b as usize]);
            if (pa[2] >= CLIP_Z_M) != (pb[2] >= CLIP_Z_M) {
                let s = (CLIP_Z_M - pa[2]) / (pb[2] - pa[2]);
                add([
                    pa[0] + s * (pb[0] - pa[0]),
                    pa[1] + s * (pb[1] - pa[1]),
                    CLIP_Z_M,
                ]);
            }
        }
        if lo[0] > hi[0] {
            return None; // Wholly behind the clip plane.
        }
        let [x0, x1] = grid.range(0, lo[0], hi[0])?;
        let [y0, y1] = grid.range(1, lo[1], hi[1])?;
        Some(Footprint::Rect([x0, x1, y0, y1]))
    }

    /// Footprint of the world box `[lo, hi]`: every bin when the camera is within `NEAR_M`.
    fn box_footprint(&self, lo: [f64; 3], hi: [f64; 3]) -> Option<Footprint> {
        if self.distance_to_box(lo, hi) < NEAR_M {
            let g = &self.bins.grid;
            return Some(Footprint::Rect([0, g.nbx as u32 - 1, 0, g.nby as u32 - 1]));
        }
        let corners: [[f64; 3]; 8] = std::array::from_fn(|i| {
            let pick = |k: usize| if (i >> k) & 1 == 0 { lo[k] } else { hi[k] };
            self.to_cam([pick(0), pick(1), pick(2)])
        });
        self.footprint(&corners, &BOX_EDGES)
    }

    /// World x of cell column `c` and y of cell row `r` (cell centres = quad corners), m.
    fn xy(&self, r: usize, c: usize) -> [f64; 2] {
        let s = self.surface;
        [
            s.first_centre_xy_m[0] + c as f64 * s.resolution_m,
            s.first_centre_xy_m[1] + r as f64 * s.resolution_m,
        ]
    }

    /// Primitives of block `(bx, by)`; `Err(())` when the camera is within `NEAR_M` of a quad
    /// that reaches behind the clip plane (the image is then cast with the DDA).
    fn block_prims(&self, bx: usize, by: usize, out: &mut Vec<Prim>) -> Result<(), ()> {
        let s = self.surface;
        let block = s.blocks[by * s.block_cols + bx];
        let (qc0, qr0) = (bx * BLOCK_QUADS, by * BLOCK_QUADS);
        let qc1 = (qc0 + BLOCK_QUADS).min(s.cols - 1);
        let qr1 = (qr0 + BLOCK_QUADS).min(s.rows - 1);
        let [x0, y0] = self.xy(qr0, qc0);
        let [x1, y1] = self.xy(qr1, qc1);
        let (z0, z1) = if block.has_unknown {
            (self.slab[0], self.slab[1])
        } else {
            (f64::from(block.z_min), f64::from(block.z_max))
        };
        let (lo, hi) = ([x0, y0, z0], [x1, y1, z1]);
        let dist = self.distance_to_box(lo, hi);
        if dist > self.max_range_m || (dist >= NEAR_M && self.box_footprint(lo, hi).is_none()) {
            return Ok(());
        }
        // Corner cache of the block: camera-frame points (NaN where unknown).
        let (nr, nc) = (qr1 - qr0 + 1, qc1 - qc0 + 1);
        let mut corner = [[f64::NAN; 3]; (BLOCK_QUADS + 1) * (BLOCK_QUADS + 1)];
        for r in 0..nr {
            for c in 0..nc {
                let h = s.elevation_m[(qr0 + r) * s.cols + qc0 + c];
                if h.is_finite() {
                    let [x, y] = self.xy(qr0 + r, qc0 + c);
                    corner[r * nc + c] = self.to_cam([x, y, f64::from(h)]);
                }
            }
        }
        for qr in qr0..qr1 {
            let mut qc = qc0;
            while qc < qc1 {
                let q = qr * (s.cols - 1) + qc;
                let [q_lo, q_hi] = s.quad_bounds[q];
                if q_lo.is_nan() {
                    // A run of unknown quads along the row: one box.
                    let start = qc;
                    while qc < qc1 && s.quad_bounds[qr * (s.cols - 1) + qc][0].is_nan() {
                        qc += 1;
                    }
                    let [bx0, by0] = self.xy(qr, start);
                    let [bx1, by1] = self.xy(qr + 1, qc);
                    let (lo, hi) = ([bx0, by0, self.slab[0]], [bx1, by1, self.slab[1]]);
                    if self.distance_to_box(lo, hi) > self.max_range_m {
                        continue;
                    }
                    if let Some(footprint) = self.box_footprint(lo, hi) {
                        let (o, oz) = (self.grid_o, self.origin[2]);
                        out.push(Prim {
                            footprint,
                            shape: Shape::Box {
                                lo: [start as f64 - o[0], qr as f64 - o[1], self.slab[0] - oz],
                                hi: [qc as f64 - o[0], (qr + 1) as f64 - o[1], self.slab[1] - oz],
                            },
                        });
                    }
                    continue;
                }
                let (r, c) = (qr - qr0, qc - qc0);
                let idx = [
                    r * nc + c,
                    r * nc + c + 1,
                    (r + 1) * nc + c,
                    (r + 1) * nc + c + 1,
                ];
                let p = idx.map(|i| corner[i]);
                let [xa, ya] = self.xy(qr, qc);
                let [xb, yb] = self.xy(qr + 1, qc + 1);
                let (lo, hi) = ([xa, ya, f64::from(q_lo)], [xb, yb, f64::from(q_hi)]);
                let col = qc;
                qc += 1;
                let dist = self.distance_to_box(lo, hi);
                if dist > self.max_range_m {
                    continue;
                }
                if dist < NEAR_M && p.iter().any(|p| p[2] < CLIP_Z_M) {
                    return Err(());
                }
                let Some(footprint) = self.footprint(&p, &QUAD_EDGES) else {
                    continue;
                };
                let i = qr * s.cols + col;
                let e = &s.elevation_m;
                let [h00, h10, h01, h11] =
                    [e[i], e[i + 1], e[i + s.cols], e[i + s.cols + 1]].map(f64::from);
                let o = [self.grid_o[0] - col as f64, self.grid_o[1] - qr as f64];
                let a = [h10 - h00, h11 - h01];
                let b = [h01 - h00, h11 - h10];
                let oz = self.origin[2];
                let c = [
                    h00 + a[0] * o[0] + b[0] * o[1] - oz,
                    h11 + a[1] * (o[0] - 1.0) + b[1] * (o[1] - 1.0) - oz,
                ];
                out.push(Prim {
                    footprint,
                    shape: Shape::Quad { o, a, b, c },
                });
            }
        }
        Ok(())
    }

    /// The primitives of each block; `None` when the image must be cast with the DDA.
    fn prims(&self) -> Option<Vec<Vec<Prim>>> {
        let s = self.surface;
        (0..s.block_rows * s.block_cols)
            .into_par_iter()
            .map(|i| {
                let mut out = Vec::new();
                self.block_prims(i % s.block_cols, i / s.block_cols, &mut out)
                    .map(|()| out)
            })
            .collect::<Result<Vec<_>, ()>>()
            .ok()
    }
}

thread_local! {
    /// Per-thread band buffers (world rays, z-buffer, cells), kept between bands and images.
    static SCRATCH: std::cell::RefCell<[Vec<f64>; 5]> = Default::default();
}

/// The three label images of one camera (row-major, the size of the camera), which [`draw`]
/// writes at the pixels of the binned rays.
pub(crate) struct LabelImages<'a> {
    /// Range, m (0 without a hit).
    pub(crate) range_m: &'a mut [f32],
    /// The hit cell's variance (NaN without a hit).
    pub(crate) variance: &'a mut [f32],
    /// 1 where the variance is at most the threshold.
    pub(crate) valid: &'a mut [u8],
}

/// Raw pointers into [`LabelImages`] for the bands, which write disjoint pixels.
#[derive(Clone, Copy)]
struct PixelWriter {
    range_m: *mut f32,
    variance: *mut f32,
    valid: *mut u8,
}

// SAFETY: the bands write through it only at the pixels of their own rays, and every pixel has
// at most one ray (`RayBins::pixel` is injective), so no two threads touch the same element.
unsafe impl Send for PixelWriter {}
unsafe impl Sync for PixelWriter {}

impl PixelWriter {
    /// Write one pixel.
    ///
    /// # Safety
    /// `pixel` is inside the images, and no other thread writes it meanwhile.
    #[inline(always)]
    unsafe fn write(&self, pixel: usize, range_m: f32, variance: f32, valid: bool) {
        // SAFETY: the caller's contract.
        unsafe {
            *self.range_m.add(pixel) = range_m;
            *self.variance.add(pixel) = variance;
            *self.valid.add(pixel) = u8::from(valid);
        }
    }
}

/// Draw the surface into the binned rays of one image (`r` = `world_from_cam` rotation,
/// row-major) and write their pixels of `out` (the others, [`RayBins::unbinned`], are left as
/// they are); hits keep the variance of their cell, valid where it is `≤ max_variance`.
/// Returns the outcomes of the binned rays (`pixels` and `no_ray` are the caller's), or `None`,
/// having written nothing, when the image must be cast ray by ray: nothing known, or the camera
/// within `NEAR_M` of the surface.
pub(crate) fn draw(
    surface: &SupportSurface,
    bins: &RayBins,
    origin_m: [f64; 3],
    r: [[f64; 3]; 3],
    max_range_m: f64,
    max_variance: f64,
    out: &mut LabelImages<'_>,
) -> Option<RaycastReport> {
    assert!(
        out.range_m.len() == bins.pixels
            && out.variance.len() == bins.pixels
            && out.valid.len() == bins.pixels,
        "label images of the camera's size"
    );
    if surface.z_min > surface.z_max {
        return None;
    }
    let cells = CellLocator::new(surface, origin_m);
    let inv_res = 1.0 / surface.resolution_m;
    let scene = Scene {
        surface,
        bins,
        origin: origin_m,
        r,
        max_range_m,
        slab: [surface.z_min - SLAB_PAD_M, surface.z_max + SLAB_PAD_M],
        grid_o: [
            (origin_m[0] - surface.first_centre_xy_m[0]) * inv_res,
            (origin_m[1] - surface.first_centre_xy_m[1]) * inv_res,
        ],
    };
    let prims = if bins.xs.is_empty() {
        Vec::new()
    } else {
        scene.prims()?
    };
    let grid = &bins.grid;
    let writer = PixelWriter {
        range_m: out.range_m.as_mut_ptr(),
        variance: out.variance.as_mut_ptr(),
        valid: out.valid.as_mut_ptr(),
    };
    // Bands of bin rows, each with the primitives that reach it.
    let n_bands = grid.nby.div_ceil(BAND_BIN_ROWS);
    let mut band_prims: Vec<Vec<&Prim>> = vec![Vec::new(); n_bands];
    for prim in prims.iter().flatten() {
        let [y0, y1] = prim.footprint.rows();
        for band in band_prims
            .iter_mut()
            .take(y1 as usize / BAND_BIN_ROWS + 1)
            .skip(y0 as usize / BAND_BIN_ROWS)
        {
            band.push(prim);
        }
    }
    let bands: Vec<_> = band_prims
        .iter()
        .enumerate()
        .map(|(b, list)| {
            let y0 = b * BAND_BIN_ROWS;
            let y1 = (y0 + BAND_BIN_ROWS).min(grid.nby);
            (y0, y1, list)
        })
        .collect();
    let kernels = Kernels::detect();
    let report = bands
        .into_par_iter()
        .map(|(y0, y1, list)| {
            SCRATCH.with_borrow_mut(|scratch| {
                let base = bins.offsets[y0 * grid.nbx] as usize;
                let m = bins.offsets[y1 * grid.nbx] as usize - base;
                let pixels = &bins.pixel[base..base + m];
                // (Grown, never cleared: every entry used is written below.)
                for v in scratch.iter_mut() {
                    if v.len() < m {
                        v.resize(m, 0.0);
                    }
                }
                let [du, dv, dz, best_t, cell] = scratch;
                let (du, dv, dz) = (&mut du[..m], &mut dv[..m], &mut dz[..m]);
                let (best_t, cell) = (&mut best_t[..m], &mut cell[..m]);
                best_t.fill(f64::INFINITY);
                // The band's rays in world grid units: D = (R·d / res, R·d / res, R·d).
                let cam = [
                    &bins.xs[base..base + m],
                    &bins.ys[base..base + m],
                    &bins.zs[base..base + m],
                ];
                kernels.run(|| rotate_kernel(cam, [du, dv, dz], &r, inv_res));
                for prim in list {
                    let [r0, r1] = prim.footprint.rows().map(|v| v as usize);
                    for by in r0.max(y0)..=r1.min(y1 - 1) {
                        let cols = match &prim.footprint {
                            Footprint::Rect([x0, x1, _, _]) => Some([*x0, *x1]),
                            Footprint::Scan { cols, .. } if r0 == r1 => Some(*cols),
                            Footprint::Scan {
                                ab, edges, slope, ..
                            } => bins.scan_row(ab, edges, slope, by),
                        };
                        let Some([x0, x1]) = cols else { continue };
                        let (start, end) = bins.slice(by, x0 as usize, x1 as usize);
                        // Whole vectors: the extra rays of neighbouring bins are tested too,
                        // which is harmless (the test is exact for any ray) and cheaper than a
                        // scalar tail.
                        let i0 = (start - base) & !(LANES - 1);
                        let i1 = (end - base).next_multiple_of(LANES).min(m);
                        let rays = [&du[i0..i1], &dv[i0..i1], &dz[i0..i1]];
                        let t_out = &mut best_t[i0..i1];
                        match &prim.shape {
                            Shape::Quad { o, a, b, c } => kernels
                                .run(|| quad_kernel(rays, t_out, *o, *a, *b, *c, max_range_m)),
                            Shape::Box { lo, hi } => {
                                kernels.run(|| box_kernel(rays, t_out, *lo, *hi, max_range_m))
                            }
                        }
                    }
                }
                // Labels: the cell of each hit (as the DDA finds it) and its variance.
                kernels.run(|| cells_kernel(best_t, [du, dv], cell, &cells));
                let mut rep = RaycastReport::default();
                for k in 0..m {
                    let t = best_t[k];
                    let drawn = t < f64::INFINITY;
                    let unknown = t.to_bits() & 1 == 1;
                    rep.misses += usize::from(!drawn);
                    rep.unknown += usize::from(drawn & unknown);
                    let (range, var, valid) = if drawn & !unknown {
                        // The integer `cell[k]` (< 2⁵²) is the low mantissa of `cell + 2⁵²`.
                        let index = (cell[k] + TWO_52).to_bits() & ((1 << 52) - 1);
                        let var = surface.variance[index as usize];
                        let valid = f64::from(var) <= max_variance;
                        rep.valid += usize::from(valid);
                        rep.above_max_variance += usize::from(!valid);
                        (t as f32, var, valid)
                    } else {
                        (0.0, f32::NAN, false)
                    };
                    // SAFETY: `pixels[k] < bins.pixels` (the images' length, asserted above),
                    // and ray `k` is this band's alone (see `PixelWriter`).
                    unsafe { writer.write(pixels[k] as usize, range, var, valid) };
                }
                rep.hits = rep.valid + rep.above_max_variance;
                rep
            })
        })
        .reduce(RaycastReport::default, RaycastReport::add);
    Some(report)
}

/// `t` marked as a hit: lowest mantissa bit 0 (1 ulp, far below the `f32` of the output).
/// Positive floats order as their bits, so a hit and an unknown at the same range compare
/// hit-first, and the z-buffer is a plain minimum.
#[inline(always)]
fn as_hit(t: f64) -> f64 {
    f64::from_bits(t.to_bits() & !1)
}

/// `t` marked as an unknown box: lowest mantissa bit 1.
#[inline(always)]
fn as_unknown(t: f64) -> f64 {
    f64::from_bits(t.to_bits() | 1)
}

/// Rays per vector of the kernels (AVX2 `f64`); slices are widened to multiples of it.
const LANES: usize = 4;

/// Tolerance of the inside tests in grid units: a ray through a shared edge must not slip
/// between two triangles by rounding (the overlap costs nothing: both planes agree there).
const EDGE_TOL: f64 = 1e-9;

/// The two-triangle test of one quad against a run of rays (branch-free, so that it
/// vectorises); see [`Shape::Quad`].
#[inline(always)]
fn quad_kernel(
    [du, dv, dz]: [&[f64]; 3],
    t_out: &mut [f64],
    o: [f64; 2],
    a: [f64; 2],
    b: [f64; 2],
    c: [f64; 2],
    max_range_m: f64,
) {
    let n = t_out.len().min(du.len()).min(dv.len()).min(dz.len());
    for k in 0..n {
        let (du, dv, dz) = (du[k], dv[k], dz[k]);
        let t0 = c[0] / (dz - a[0] * du - b[0] * dv);
        let t1 = c[1] / (dz - a[1] * du - b[1] * dv);
        let (u0, v0) = (o[0] + t0 * du, o[1] + t0 * dv);
        let (u1, v1) = (o[0] + t1 * du, o[1] + t1 * dv);
        // `t ≥ 0` also rejects the NaN of a ray parallel to a plane.
        let in0 = (u0 >= -EDGE_TOL)
            & (v0 >= -EDGE_TOL)
            & (u0 + v0 <= 1.0 + EDGE_TOL)
            & (t0 >= 0.0)
            & (t0 <= max_range_m);
        let in1 = (u1 <= 1.0 + EDGE_TOL)
            & (v1 <= 1.0 + EDGE_TOL)
            & (u1 + v1 >= 1.0 - EDGE_TOL)
            & (t1 >= 0.0)
            & (t1 <= max_range_m);
        let t0 = if in0 { t0 } else { f64::INFINITY };
        let t1 = if in1 { t1 } else { f64::INFINITY };
        let t = as_hit(if t1 < t0 { t1 } else { t0 });
        let best = t_out[k];
        t_out[k] = if t < best { t } else { best };
    }
}

/// Entry of each ray into an unknown box (relative to the camera), clipped to
/// `[0, max_range_m]`, as the DDA clips rays.
#[inline(always)]
fn box_kernel(
    [du, dv, dz]: [&[f64]; 3],
    t_out: &mut [f64],
    lo: [f64; 3],
    hi: [f64; 3],
    max_range_m: f64,
) {
    let n = t_out.len().min(du.len()).min(dv.len()).min(dz.len());
    'ray: for k in 0..n {
        let d = [du[k], dv[k], dz[k]];
        let (mut t0, mut t1) = (0.0f64, max_range_m);
        for i in 0..3 {
            if d[i].abs() < 1e-300 {
                if lo[i] > 0.0 || hi[i] < 0.0 {
                    continue 'ray;
                }
            } else {
                let inv = 1.0 / d[i];
                let (a, b) = (lo[i] * inv, hi[i] * inv);
                t0 = max(t0, min(a, b));
                t1 = min(t1, max(a, b));
            }
        }
        if t0 <= t1 {
            let t = as_unknown(t0);
            if t < t_out[k] {
                t_out[k] = t;
            }
        }
    }
}

/// 2⁵²: from here on, `f64` holds integers only.
const TWO_52: f64 = 4_503_599_627_370_496.0;

/// `floor(clamp(v, 0, hi))` for `hi < 2⁵²` without a float-to-int conversion (those do not
/// vectorise with saturation): adding and removing 2⁵² rounds to an integer, then one step
/// down where that rounded up. NaN gives 0, as `clamp_cell`'s cast does.
#[inline(always)]
fn floor_clamped(v: f64, hi: f64) -> f64 {
    let v = if v > 0.0 { v } else { 0.0 };
    let v = if v < hi { v } else { hi };
    let r = (v + TWO_52) - TWO_52;
    if r > v { r - 1.0 } else { r }
}

/// `cell[k]` = index (`row · cols + col`, as an `f64`) of the cell containing the point at
/// `t[k]` along ray `k`, exactly as `CellLocator::cell_of_scaled` finds it (anything for rays
/// without a hit); branch-free.
#[inline(always)]
fn cells_kernel(t: &[f64], [du, dv]: [&[f64]; 2], cell: &mut [f64], cells: &CellLocator) {
    let n = t.len().min(du.len()).min(dv.len()).min(cell.len());
    let (cols, hi_col, hi_row) = (
        cells.cols as f64,
        (cells.cols - 1) as f64,
        (cells.rows - 1) as f64,
    );
    for k in 0..n {
        let x = cells.o[0] + t[k] * du[k];
        let y = cells.o[1] + t[k] * dv[k];
        cell[k] = floor_clamped(y + 0.5, hi_row) * cols + floor_clamped(x + 0.5, hi_col);
    }
}

/// `out = (R·d / res, R·d / res, R·d)` for each camera ray `d`: world grid directions,
/// computed as the DDA scales its rays.
#[inline(always)]
fn rotate_kernel(
    [xs, ys, zs]: [&[f64]; 3],
    [du, dv, dz]: [&mut [f64]; 3],
    r: &[[f64; 3]; 3],
    inv_res: f64,
) {
    let n = xs.len().min(ys.len()).min(zs.len());
    let n = n.min(du.len()).min(dv.len()).min(dz.len());
    for k in 0..n {
        let d = [xs[k], ys[k], zs[k]];
        du[k] = (r[0][0] * d[0] + r[0][1] * d[1] + r[0][2] * d[2]) * inv_res;
        dv[k] = (r[1][0] * d[0] + r[1][1] * d[1] + r[1][2] * d[2]) * inv_res;
        dz[k] = r[2][0] * d[0] + r[2][1] * d[1] + r[2][2] * d[2];
    }
}

/// The kernels compiled for the CPU found at run time (AVX2 where there is one: 4 lanes
/// instead of SSE2's 2; no FMA contraction, so both give the same bits).
#[derive(Debug, Clone, Copy)]
struct Kernels {
    #[cfg(target_arch = "x86_64")]
    avx2: bool,
}

impl Kernels {
    fn detect() -> Self {
        Kernels {
            #[cfg(target_arch = "x86_64")]
            avx2: std::is_x86_feature_detected!("avx2"),
        }
    }

    /// Run `f` (one of the `*_kernel` functions, which are `#[inline(always)]`) compiled for
    /// AVX2 where the CPU has it.
    #[inline(always)]
    fn run<R>(&self, f: impl FnOnce() -> R) -> R {
        #[cfg(target_arch = "x86_64")]
        if self.avx2 {
            // SAFETY: `avx2` was detected on this CPU.
            return unsafe { with_avx2(f) };
        }
        f()
    }
}

/// `f()` with AVX2 enabled: `f` and the kernel inlined into it are compiled (and vectorised)
/// for AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
fn with_avx2<R>(f: impl FnOnce() -> R) -> R {
    f()
}

#[cfg(test)]
mod tests {
    use super::super::dda::clamp_cell;
    use super::*;

    /// Seeded xorshift64*: uniform numbers in [lo, hi).
    fn rng(state: &mut u64, lo: f64, hi: f64) -> f64 {
        *state ^= *state >> 12;
        *state ^= *state << 25;
        *state ^= *state >> 27;
        let u = (state.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64;
        lo + (hi - lo) * u
    }

    #[test]
    fn floor_clamped_is_the_cast_of_clamp_cell() {
        let n = 37usize;
        let mut state = 99u64;
        let mut values = vec![
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            -0.0,
            0.0,
            -0.5,
            0.5,
            1.0 - 1e-16,
            1.0,
            35.999_999_999,
            36.0,
            36.5,
            1e12,
            -1e12,
        ];
        values.extend((0..2000).map(|_| rng(&mut state, -5.0, 45.0)));
        values.extend((0..80).map(|i| f64::from(i) * 0.5 - 2.0));
        for x in values {
            let ours = floor_clamped(x + 0.5, (n - 1) as f64);
            assert_eq!(ours, clamp_cell(x, n) as f64, "x = {x}");
        }
    }

    /// The kernels give the same bits with and without AVX2 (no FMA contraction either way),
    /// so labels do not depend on the CPU.
    #[test]
    fn kernels_agree_with_and_without_avx2() {
        let mut state = 7u64;
        let n = 203;
        let mut sample = |lo, hi| (0..n).map(|_| rng(&mut state, lo, hi)).collect::<Vec<_>>();
        // Rays from above a quad, mostly down through it.
        let (du, dv, dz) = (sample(-0.6, 0.6), sample(-0.6, 0.6), sample(-1.0, -0.2));
        let rays = [&du[..], &dv[..], &dz[..]];
        let scalar = Kernels {
            #[cfg(target_arch = "x86_64")]
            avx2: false,
        };
        let detected = Kernels::detect();
        let mut quad_hits = 0;
        for round in 0..20 {
            let mut p = |lo, hi| rng(&mut state, lo, hi);
            let o = [p(0.1, 0.9), p(0.1, 0.9)];
            let a = [p(-0.5, 0.5), p(-0.5, 0.5)];
            let b = [p(-0.5, 0.5), p(-0.5, 0.5)];
            let c = [p(-1.5, -0.2), p(-1.5, -0.2)];
            let (mut t1, mut t2) = (vec![f64::INFINITY; n], vec![f64::INFINITY; n]);
            scalar.run(|| quad_kernel(rays, &mut t1, o, a, b, c, 10.0));
            detected.run(|| quad_kernel(rays, &mut t2, o, a, b, c, 10.0));
            assert_eq!(
                t1.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                t2.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                "quad, round {round}"
            );
            quad_hits += t1.iter().filter(|v| v.is_finite()).count();
            let lo = [p(-4.0, 0.0), p(-4.0, 0.0), p(-1.0, 0.0)];
            let hi = [
                lo[0] + p(0.5, 3.0),
                lo[1] + p(0.5, 3.0),
                lo[2] + p(0.1, 1.0),
            ];
            scalar.run(|| box_kernel(rays, &mut t1, lo, hi, 10.0));
            detected.run(|| box_kernel(rays, &mut t2, lo, hi, 10.0));
            assert_eq!(t1, t2, "box, round {round}");
        }
        // Something was hit, so the comparisons are not vacuous.
        assert!(quad_hits > 100, "{quad_hits} quad hits");
        let mut t = vec![f64::INFINITY; n];
        detected.run(|| box_kernel(rays, &mut t, [-1.0, -1.0, -1.0], [1.0, 1.0, 1.0], 10.0));
        assert!(t.iter().filter(|v| v.is_finite()).count() > n / 2);
        let cells = CellLocator {
            o: [3.2, -1.7],
            inv_res: 10.0,
            rows: 50,
            cols: 40,
        };
        let (mut c1, mut c2) = (vec![0.0; n], vec![0.0; n]);
        scalar.run(|| cells_kernel(&t, [&du, &dv], &mut c1, &cells));
        detected.run(|| cells_kernel(&t, [&du, &dv], &mut c2, &cells));
        assert_eq!(c1, c2);
        for k in 0..n {
            if t[k].is_finite() {
                let (row, col) = cells.cell_of_scaled([du[k], dv[k]], t[k]);
                assert_eq!(c1[k], (row * 40 + col) as f64);
            }
        }
    }
}
