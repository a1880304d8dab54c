//! The camera's grass blades, found for a bundle of neighbouring rays from one origin at once.
//!
//! A blade cell of edge `s` holds at most one blade, whose axis lies in the cell's central half
//! square (see the parent module). A ray can only meet a blade whose axis passes within
//! `r_eff` of it, so the blades a bundle can meet lie in the cells whose centres are within
//! `R = s √2 / 4 + r_eff,max` of the rays' segments in the sheared plane. The bundle's segments
//! all start from the same origin, so in coordinates `(α, β)` along and across the bundle's mean
//! direction they lie in the wedge `α ∈ [α_min, α_max]`, `k_min α ≤ β ≤ k_max α`; its
//! `R`-neighbourhood is contained in the quadrilateral
//! `α ∈ [α_min − R, α_max + R]`, `k_min α − R (1 + |k_min|) ≤ β ≤ k_max α + R (1 + |k_max|)`.
//! The cells with centres in it are listed once per bundle, their blades drawn once, sorted by
//! α, and every ray tests the blades along its own stretch of α, nearest first, among those of
//! its angular strip (the blades some ray of the strip can pass within reach of). Each ray gets
//! exactly the first blade it meets: the same as a test against every blade of the world.

use nalgebra::Vector3;

use super::{Vegetation, VegetationHit, VegetationSample, unit_u16};
use crate::rng::{hash2, mix64, unit_f64};
use crate::world::heightfield::HeightField;
use spf_types::float::{f64_to_index, max as fmax, min as fmin};

/// Corner of the virtual blade grid (far outside any world), metres.
const CORNER: f64 = -1.0e4;

/// One camera ray of a bundle: the blade it meets first in `[t_min, t_max]` is wanted
/// (`t_min ≥ t_max`, or a bound that is not finite: none; the camera searches its first
/// metre and a half). `pixel_seed` draws the footprint acceptance per blade.
#[derive(Debug, Clone, Copy)]
pub struct BladeRay {
    /// Unit direction, world frame.
    pub d: Vector3<f64>,
    /// Start of the searched stretch, metres along the ray.
    pub t_min: f64,
    /// End of the searched stretch, metres along the ray.
    pub t_max: f64,
    /// Per-pixel hash seed.
    pub pixel_seed: u64,
}

/// One blade: a vertical cylinder in the sheared frame.
#[derive(Debug, Clone, Copy)]
struct Blade {
    /// Axis in the sheared plane, metres.
    axis: [f64; 2],
    /// Heights of its base (on the support surface) and tip, metres.
    z_base: f64,
    z_top: f64,
    /// Vegetation state at the blade (its nearest node).
    sample: VegetationSample,
    /// The cell's hash (appearance bits) and index (footprint acceptance).
    hash: u64,
    cell: [i64; 2],
    /// Position along the bundle's mean direction (sort key), metres.
    alpha: f64,
}

/// Reusable buffers of [`Vegetation::blade_hits`].
#[derive(Debug, Default)]
pub struct BladeScratch {
    blades: Vec<Blade>,
    /// The blades of each angular strip of the bundle ([`KEY_STRIPS`]; one strip when it is no
    /// wedge), strip after strip, each in `blades`' order: α, β and the axis, what the rays'
    /// first tests read, and the blade's index in `blades`.
    keys: Vec<[f64; 4]>,
    key_blade: Vec<usize>,
    /// Strip `m`'s entries are `strip_start[m]..strip_start[m + 1]` of `keys`.
    strip_start: Vec<usize>,
    rays: Vec<Prepared>,
}

/// Angular strips of a wedge bundle (by the rays' slope `β / α` across the mean direction): a
/// ray tests only the blades of its own strip, those that some ray of the strip can pass
/// within reach of. 16: the blade search took 487 → 378 M instructions over two meadow frames
/// (callgrind; 4 strips: 411, 8: 387, 32: 377), the same hits.
const KEY_STRIPS: usize = 16;

/// A ray in the sheared frame, with its stretch of α.
#[derive(Debug, Clone, Copy)]
struct Prepared {
    ds: [f64; 2],
    /// |ds_xy|² and its inverse.
    a: f64,
    inv_a: f64,
    /// dα/dt (0: the ray is not searched), and dβ/dt.
    alpha_rate: f64,
    beta_rate: f64,
    /// An upper bound of `a · r_eff²` over the bundle's blades: a blade whose axis is farther
    /// from the ray's line ((α, β) cross product² / a) cannot be met.
    reach2_a: f64,
}

impl Vegetation {
    /// The blade in blade cell (ci, cj), if the cell has one: its presence, height and axis
    /// jitter come from one hash of the cell (four 16-bit uniforms), its density and canopy
    /// height from the vegetation at its base.
    ///
    /// `z_ref` is a guess of the ground height there (the ground under the bundle's origin):
    /// the base, where the leaning axis `(x' + L_x z, y' + L_y z)` meets the ground, is the
    /// fixed point `z = g(x' + L_x z, y' + L_y z)`, which contracts by |L| · slope (< 0.15 on
    /// the presets' 25° slopes) per step: four steps from a guess a metre off put it within a
    /// fraction of a millimetre.
    #[inline]
    fn blade_in(&self, ground: &HeightField, ci: i64, cj: i64, z_ref: f64) -> Option<Blade> {
        let s = self.blade_cell_m;
        let h = hash2(self.seed, ci, cj);
        let u = |k: u32| unit_u16(h >> (16 * k));
        let bx = CORNER + (ci as f64 + 0.25 + 0.5 * u(2)) * s;
        let by = CORNER + (cj as f64 + 0.25 + 0.5 * u(3)) * s;
        let [lx, ly] = self.lean;
        let mut z_base = z_ref;
        for _ in 0..4 {
            z_base = ground.height(bx + lx * z_base, by + ly * z_base);
        }
        let sample = self.sample_nearest(bx + lx * z_base, by + ly * z_base);
        if u(0) >= sample.density || sample.height_m <= 1e-3 {
            return None;
        }
        Some(Blade {
            axis: [bx, by],
            z_base,
            z_top: z_base + (0.5 + 0.5 * u(1)) * sample.height_m,
            sample,
            hash: h,
            cell: [ci, cj],
            alpha: 0.0,
        })
    }

    /// For each ray of a bundle from `o`, the first blade it meets in its stretch, intersected
    /// exactly. `footprint_per_m` is the pixel's angular size (rad): blades are widened by half
    /// the footprint at the ray's closest approach and accepted with probability `r / r_eff`
    /// (hashed with the ray's `pixel_seed` and the cell), which keeps the mean extinction σ and
    /// anti-aliases. `out[k]` answers `rays[k]`.
    pub fn blade_hits(
        &self,
        ground: &HeightField,
        o: &Vector3<f64>,
        rays: &[BladeRay],
        footprint_per_m: f64,
        out: &mut [Option<VegetationHit>],
        scratch: &mut BladeScratch,
    ) {
        assert_eq!(rays.len(), out.len(), "one answer per ray");
        out.fill(None);
        if self.n_max <= 0.0 {
            return;
        }
        let [lx, ly] = self.lean;
        let os = [o.x - lx * o.z, o.y - ly * o.z];
        let prep = &mut scratch.rays;
        prep.clear();
        // The bundle's mean direction in the sheared plane, and the farthest reach.
        let (mut ux, mut uy, mut t_far) = (0.0, 0.0, 0.0f64);
        for r in rays {
            let ds = [r.d.x - lx * r.d.z, r.d.y - ly * r.d.z];
            let a = ds[0] * ds[0] + ds[1] * ds[1];
            // A stretch must be finite: its blades are listed cell by cell.
            let live =
                a >= 1e-18 && r.t_min < r.t_max && r.t_min.is_finite() && r.t_max.is_finite();
            if live {
                let n = a.sqrt();
                ux += ds[0] / n;
                uy += ds[1] / n;
                t_far = t_far.max(r.t_max);
            }
            prep.push(Prepared {
                ds,
                a,
                inv_a: 1.0 / a,
                alpha_rate: if live { 1.0 } else { 0.0 },
                beta_rate: 0.0,
                reach2_a: f64::INFINITY,
            });
        }
        if !prep.iter().any(|p| p.alpha_rate > 0.0) {
            return;
        }
        let un = (ux * ux + uy * uy).sqrt();
        let (ux, uy) = if un > 1e-12 {
            (ux / un, uy / un)
        } else {
            (1.0, 0.0)
        };
        let s = self.blade_cell_m;
        let r = self.blade_radius_m;
        let reach = s * std::f64::consts::SQRT_2 / 4.0 + r + 0.5 * footprint_per_m * t_far + 1e-9;
        // The wedge of the segments in (α, β); it is usable when every ray heads along u.
        let (mut a_lo, mut a_hi) = (f64::INFINITY, f64::NEG_INFINITY);
        let (mut k_lo, mut k_hi) = (f64::INFINITY, f64::NEG_INFINITY);
        let mut wedge = true;
        let (mut x_lo, mut x_hi, mut y_lo, mut y_hi) = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        for (p, ray) in prep.iter_mut().zip(rays) {
            if p.alpha_rate == 0.0 {
                continue;
            }
            let along = p.ds[0] * ux + p.ds[1] * uy;
            let across = -p.ds[0] * uy + p.ds[1] * ux;
            let n = p.a.sqrt();
            if along <= 0.2 * n {
                wedge = false;
            }
            p.alpha_rate = along;
            p.beta_rate = across;
            a_lo = a_lo.min(ray.t_min * along);
            a_hi = a_hi.max(ray.t_max * along);
            let k = across / along;
            k_lo = k_lo.min(k);
            k_hi = k_hi.max(k);
            for t in [ray.t_min, ray.t_max] {
                let (x, y) = (os[0] + t * p.ds[0], os[1] + t * p.ds[1]);
                x_lo = x_lo.min(x);
                x_hi = x_hi.max(x);
                y_lo = y_lo.min(y);
                y_hi = y_hi.max(y);
            }
        }
        let bbox = [
            [x_lo - reach, y_lo - reach],
            [x_hi + reach, y_lo - reach],
            [x_hi + reach, y_hi + reach],
            [x_lo - reach, y_hi + reach],
        ];
        let region = if wedge {
            let (a0, a1) = (a_lo - reach, a_hi + reach);
            let (w_lo, w_hi) = (reach * (1.0 + k_lo.abs()), reach * (1.0 + k_hi.abs()));
            let at = |alpha: f64, beta: f64| {
                [
                    os[0] + alpha * ux - beta * uy,
                    os[1] + alpha * uy + beta * ux,
                ]
            };
            let quad = [
                at(a0, k_lo * a0 - w_lo),
                at(a1, k_lo * a1 - w_lo),
                at(a1, k_hi * a1 + w_hi),
                at(a0, k_hi * a0 + w_hi),
            ];
            // The smaller of the two regions (both contain every segment's neighbourhood).
            if area(&quad) < (x_hi - x_lo + 2.0 * reach) * (y_hi - y_lo + 2.0 * reach) {
                quad
            } else {
                bbox
            }
        } else {
            bbox
        };
        // Per ray, the widest a blade of the region can be: r_eff grows with the closest
        // approach t_c = (axis − os)·ds / a, linear in the axis, so its largest value over
        // the region is at a vertex, plus the axis' jitter from its cell centre (s √2 / 4).
        let jitter = s * std::f64::consts::SQRT_2 / 4.0;
        for p in prep.iter_mut().filter(|p| p.alpha_rate != 0.0) {
            let proj = region
                .iter()
                .map(|v| (v[0] - os[0]) * p.ds[0] + (v[1] - os[1]) * p.ds[1])
                .fold(f64::NEG_INFINITY, f64::max)
                + jitter * p.a.sqrt();
            let r_hi = r + 0.5 * footprint_per_m * fmax(proj * p.inv_a, 0.0);
            // A relative margin far above rounding: the exact test decides every blade kept.
            p.reach2_a = p.a * r_hi * r_hi * (1.0 + 1e-9);
        }
        // The blades of the cells whose centres lie in the region, sorted along u.
        let blades = &mut scratch.blades;
        blades.clear();
        let x_major = ux.abs() >= uy.abs();
        let z_ref = ground.height(o.x, o.y);
        for_cell_centres(&region, s, x_major, |ci, cj| {
            if let Some(mut b) = self.blade_in(ground, ci, cj, z_ref) {
                b.alpha = (b.axis[0] - os[0]) * ux + (b.axis[1] - os[1]) * uy;
                blades.push(b);
            }
        });
        if wedge {
            blades.sort_unstable_by(|a, b| a.alpha.total_cmp(&b.alpha));
        }
        // Angular strips: a ray of slope k = β_rate / α_rate passes blade (α, β) within its
        // reach only if |β − k α| ≤ w, w = √reach2_a / α_rate ≤ `w_max`; so a blade with
        // α > 0 concerns the slopes (β ± w_max) / α only, and the strips those overlap.
        let strips = if wedge && k_hi > k_lo { KEY_STRIPS } else { 1 };
        let strip_of = |k: f64| -> usize {
            let m = ((k - k_lo) * (strips as f64 / (k_hi - k_lo))).max(0.0);
            // (NaN lands in strip 0.)
            f64_to_index(m).min(strips - 1)
        };
        let w_max = prep
            .iter()
            .filter(|p| p.alpha_rate > 0.0)
            .map(|p| p.reach2_a.sqrt() / p.alpha_rate)
            .fold(0.0, f64::max)
            // A margin far above the rounding of the tests (the exact test decides).
            * (1.0 + 1e-6)
            + 1e-12;
        let span = |b: &Blade, beta: f64| -> (usize, usize) {
            if strips == 1 || b.alpha <= 1e-9 || !w_max.is_finite() {
                (0, strips - 1)
            } else {
                (
                    strip_of((beta - w_max) / b.alpha),
                    strip_of((beta + w_max) / b.alpha),
                )
            }
        };
        let betas = blades
            .iter()
            .map(|b| -(b.axis[0] - os[0]) * uy + (b.axis[1] - os[1]) * ux);
        let starts = &mut scratch.strip_start;
        starts.clear();
        starts.resize(strips + 1, 0);
        for (b, beta) in blades.iter().zip(betas.clone()) {
            let (m0, m1) = span(b, beta);
            for m in m0..=m1 {
                starts[m + 1] += 1;
            }
        }
        for m in 0..strips {
            starts[m + 1] += starts[m];
        }
        let (keys, key_blade) = (&mut scratch.keys, &mut scratch.key_blade);
        keys.clear();
        keys.resize(starts[strips], [0.0; 4]);
        key_blade.clear();
        key_blade.resize(starts[strips], 0);
        {
            let mut fill: [usize; KEY_STRIPS] = [0; KEY_STRIPS];
            fill[..strips].copy_from_slice(&starts[..strips]);
            for (k, (b, beta)) in blades.iter().zip(betas).enumerate() {
                let (m0, m1) = span(b, beta);
                for f in &mut fill[m0..=m1] {
                    keys[*f] = [b.alpha, beta, b.axis[0], b.axis[1]];
                    key_blade[*f] = k;
                    *f += 1;
                }
            }
        }
        for ((p, ray), slot) in prep.iter().zip(rays).zip(out.iter_mut()) {
            if p.alpha_rate == 0.0 {
                continue;
            }
            let m = if strips > 1 {
                strip_of(p.beta_rate / p.alpha_rate)
            } else {
                0
            };
            let (keys, key_blade) = (
                &keys[starts[m]..starts[m + 1]],
                &key_blade[starts[m]..starts[m + 1]],
            );
            // Along u the ray advances at `alpha_rate` > 0 (wedge): a blade farther along than
            // the best hit so far (by more than its reach) cannot be met earlier.
            let first = if wedge {
                let a_min = ray.t_min * p.alpha_rate - reach;
                keys.partition_point(|k| k[0] < a_min)
            } else {
                0
            };
            let mut best: Option<(f64, usize)> = None;
            let mut t_end = ray.t_max;
            for (&k, &[alpha, beta, ax, ay]) in key_blade[first..].iter().zip(&keys[first..]) {
                if wedge && alpha - reach > t_end * p.alpha_rate {
                    break;
                }
                // Farther from the ray's line than any blade of the bundle reaches: 4 flops.
                let cross = p.alpha_rate * beta - p.beta_rate * alpha;
                if cross * cross > p.reach2_a {
                    continue;
                }
                // Most blades are passed at a distance: the chord's discriminant first, from
                // the compact keys.
                if self.chord(ax, ay, os, p, footprint_per_m).0 < 0.0 {
                    continue;
                }
                if let Some(t) = self.blade_ray_t(
                    &blades[k],
                    o,
                    os,
                    &ray.d,
                    p,
                    ray.t_min,
                    t_end,
                    footprint_per_m,
                    ray.pixel_seed,
                ) {
                    best = Some((t, k));
                    t_end = t;
                }
            }
            *slot = best.map(|(t, k)| self.blade_vegetation_hit(&blades[k], o, os, &ray.d, p, t));
        }
    }

    /// The first blade met by a camera ray in `[t_min, t_max]` ([`Vegetation::blade_hits`] for
    /// one ray).
    #[allow(clippy::too_many_arguments)]
    pub fn blade_hit(
        &self,
        ground: &HeightField,
        o: &Vector3<f64>,
        d: &Vector3<f64>,
        t_min: f64,
        t_max: f64,
        footprint_per_m: f64,
        pixel_seed: u64,
    ) -> Option<VegetationHit> {
        let mut out = [None];
        let ray = BladeRay {
            d: *d,
            t_min,
            t_max,
            pixel_seed,
        };
        self.blade_hits(
            ground,
            o,
            &[ray],
            footprint_per_m,
            &mut out,
            &mut BladeScratch::default(),
        );
        out[0]
    }

    /// Where the ray meets blade `b` first in `[t_lo, t_hi]`, if it does and the footprint
    /// draw accepts it.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn blade_ray_t(
        &self,
        b: &Blade,
        o: &Vector3<f64>,
        os: [f64; 2],
        d: &Vector3<f64>,
        p: &Prepared,
        t_lo: f64,
        t_hi: f64,
        footprint_per_m: f64,
        pixel_seed: u64,
    ) -> Option<f64> {
        let (disc, bq, r_eff) = self.chord(b.axis[0], b.axis[1], os, p, footprint_per_m);
        if disc < 0.0 {
            return None;
        }
        let r = self.blade_radius_m;
        let sq = disc.sqrt();
        let (mut lo, mut hi) = (
            fmax((-bq - sq) * p.inv_a, t_lo),
            fmin((-bq + sq) * p.inv_a, t_hi),
        );
        // Within the blade's height span.
        if d.z.abs() > 1e-12 {
            let (za, zb) = ((b.z_base - o.z) / d.z, (b.z_top - o.z) / d.z);
            lo = fmax(lo, fmin(za, zb));
            hi = fmin(hi, fmax(za, zb));
        } else if o.z < b.z_base || o.z > b.z_top {
            return None;
        }
        if lo > hi || unit_f64(hash2(pixel_seed, b.cell[0], b.cell[1])) * r_eff >= r {
            return None;
        }
        Some(lo)
    }

    /// The ray's line against the (widened) circle of the blade with axis (ax, ay) in the
    /// sheared plane: the quadratic's discriminant (negative: no meeting), its half linear
    /// coefficient and the widened radius.
    #[inline(always)]
    fn chord(
        &self,
        ax: f64,
        ay: f64,
        os: [f64; 2],
        p: &Prepared,
        footprint_per_m: f64,
    ) -> (f64, f64, f64) {
        let (px, py) = (os[0] - ax, os[1] - ay);
        let bq = px * p.ds[0] + py * p.ds[1];
        // Cone tracing: widen by half the pixel footprint at the closest approach.
        let r_eff = self.blade_radius_m + 0.5 * footprint_per_m * fmax(-bq * p.inv_a, 0.0);
        let c = px * px + py * py - r_eff * r_eff;
        (bq * bq - p.a * c, bq, r_eff)
    }

    /// The hit record of blade `b` at ray parameter `t`.
    fn blade_vegetation_hit(
        &self,
        b: &Blade,
        o: &Vector3<f64>,
        os: [f64; 2],
        d: &Vector3<f64>,
        p: &Prepared,
        t: f64,
    ) -> VegetationHit {
        let z = o.z + d.z * t;
        let (nx, ny) = (
            os[0] - b.axis[0] + p.ds[0] * t,
            os[1] - b.axis[1] + p.ds[1] * t,
        );
        let nn = (nx * nx + ny * ny).sqrt().max(1e-12);
        VegetationHit {
            t,
            z_rel: ((z - b.z_base) / b.sample.height_m).clamp(0.0, 1.0),
            sample: b.sample,
            // Appearance bits independent of the cell's geometry bits.
            blade: mix64(b.hash),
            along_blade: ((z - b.z_base) / (b.z_top - b.z_base).max(1e-6)).clamp(0.0, 1.0),
            normal: Vector3::new(nx / nn, ny / nn, 0.0),
        }
    }
}

/// Area of a simple polygon.
fn area(poly: &[[f64; 2]]) -> f64 {
    let n = poly.len();
    0.5 * (0..n)
        .map(|k| {
            let (p, q) = (poly[k], poly[(k + 1) % n]);
            p[0] * q[1] - q[0] * p[1]
        })
        .sum::<f64>()
        .abs()
}

/// Calls `visit(ci, cj)` for every blade cell of edge `s` whose centre lies in the convex
/// polygon `poly`, column by column along x (`x_major`) or y.
fn for_cell_centres(poly: &[[f64; 2]], s: f64, x_major: bool, mut visit: impl FnMut(i64, i64)) {
    let (m, n) = if x_major { (0, 1) } else { (1, 0) };
    let lo = poly.iter().map(|p| p[m]).fold(f64::INFINITY, f64::min);
    let hi = poly.iter().map(|p| p[m]).fold(f64::NEG_INFINITY, f64::max);
    if !(lo.is_finite() && hi.is_finite()) {
        return;
    }
    // Centre of index k along an axis: CORNER + (k + 0.5) s.
    let first = |v: f64| ((v - CORNER) / s - 0.5).ceil() as i64;
    let last = |v: f64| ((v - CORNER) / s - 0.5).floor() as i64;
    for ki in first(lo)..=last(hi) {
        let c = CORNER + (ki as f64 + 0.5) * s;
        // The polygon's extent across, on the line through the column's centres.
        let (mut e_lo, mut e_hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for k in 0..poly.len() {
            let (p, q) = (poly[k], poly[(k + 1) % poly.len()]);
            let (pm, qm) = (p[m], q[m]);
            if (pm - c) * (qm - c) > 0.0 {
                continue;
            }
            if pm == qm {
                e_lo = e_lo.min(p[n].min(q[n]));
                e_hi = e_hi.max(p[n].max(q[n]));
            } else {
                let v = p[n] + (q[n] - p[n]) * (c - pm) / (qm - pm);
                e_lo = e_lo.min(v);
                e_hi = e_hi.max(v);
            }
        }
        if e_lo > e_hi {
            continue;
        }
        for kj in first(e_lo)..=last(e_hi) {
            if x_major {
                visit(ki, kj);
            } else {
                visit(kj, ki);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::World;
    use crate::rng::Rng;

    /// Every blade cell in a box 1 m around the ray's stretch, each tested: the first blade.
    fn brute_force(
        v: &Vegetation,
        ground: &HeightField,
        o: &Vector3<f64>,
        ray: &BladeRay,
        footprint: f64,
    ) -> Option<VegetationHit> {
        let [lx, ly] = v.lean;
        let os = [o.x - lx * o.z, o.y - ly * o.z];
        let ds = [ray.d.x - lx * ray.d.z, ray.d.y - ly * ray.d.z];
        let a = ds[0] * ds[0] + ds[1] * ds[1];
        let p = Prepared {
            ds,
            a,
            inv_a: 1.0 / a,
            alpha_rate: 1.0,
            beta_rate: 0.0,
            reach2_a: f64::INFINITY,
        };
        let ends = [ray.t_min, ray.t_max].map(|t| [os[0] + t * ds[0], os[1] + t * ds[1]]);
        let s = v.blade_cell_m;
        let cell = |x: f64| ((x - CORNER) / s).floor() as i64;
        let mut best: Option<(f64, Blade)> = None;
        for ci in cell(ends[0][0].min(ends[1][0]) - 1.0)..=cell(ends[0][0].max(ends[1][0]) + 1.0) {
            for cj in
                cell(ends[0][1].min(ends[1][1]) - 1.0)..=cell(ends[0][1].max(ends[1][1]) + 1.0)
            {
                let Some(b) = v.blade_in(ground, ci, cj, ground.height(o.x, o.y)) else {
                    continue;
                };
                let t_hi = best.map_or(ray.t_max, |(t, _)| t);
                if let Some(t) = v.blade_ray_t(
                    &b,
                    o,
                    os,
                    &ray.d,
                    &p,
                    ray.t_min,
                    t_hi,
                    footprint,
                    ray.pixel_seed,
                ) && best.is_none_or(|(bt, _)| t < bt)
                {
                    best = Some((t, b));
                }
            }
        }
        best.map(|(t, b)| v.blade_vegetation_hit(&b, o, os, &ray.d, &p, t))
    }

    #[test]
    fn blade_bases_sit_on_the_ground_under_their_leaning_axes() {
        // Hillside: 25° slopes and heights of metres, where the sheared axis position is far
        // from the base; the guess is the ground a few metres away.
        let w = World::preset("hillside").unwrap();
        let (v, g) = (w.vegetation(), w.terrain());
        let [lx, ly] = v.lean;
        let mut rng = Rng::new(8);
        let mut n = 0;
        for _ in 0..3000 {
            let (x, y) = (rng.range(-40.0, 40.0), rng.range(-40.0, 40.0));
            let z_ref = g.height(x + rng.range(-2.0, 2.0), y + rng.range(-2.0, 2.0));
            let z = g.height(x, y);
            let s = v.blade_cell_m;
            let cell = |c: f64| ((c - CORNER) / s).floor() as i64;
            let (ci, cj) = (cell(x - lx * z), cell(y - ly * z));
            if let Some(b) = v.blade_in(g, ci, cj, z_ref) {
                let (wx, wy) = (b.axis[0] + lx * b.z_base, b.axis[1] + ly * b.z_base);
                // 1 mm: after four steps the residual is (|L| · slope)⁴ ≈ 5e-4 of the guess's error.
                assert!(
                    (b.z_base - g.height(wx, wy)).abs() < 1e-3,
                    "{x} {y}: {} vs {}, ref {z_ref}, lean {lx} {ly}",
                    b.z_base,
                    g.height(wx, wy)
                );
                n += 1;
            }
        }
        assert!(n > 1000, "{n} blades");
    }

    #[test]
    fn bundles_find_the_first_blade_of_every_ray() {
        let w = World::preset("meadow").unwrap();
        let (v, g) = (w.vegetation(), w.terrain());
        let mut rng = Rng::new(3);
        let footprint = 1.0 / 350.0;
        let (mut hits, mut rays_n) = (0, 0);
        let mut scratch = BladeScratch::default();
        for bundle_k in 0..60 {
            // A camera-like tile: 8 × 8 rays within ~0.02 rad of a random downward direction
            // (some bundles nearly straight down, where the wedge gives way to the box).
            let (x, y) = (rng.range(-20.0, 20.0), rng.range(-20.0, 20.0));
            let o = Vector3::new(x, y, g.height(x, y) + rng.range(0.3, 0.9));
            let az = rng.range(0.0, std::f64::consts::TAU);
            let el = if bundle_k % 6 == 0 {
                rng.range(-1.57, -1.4)
            } else {
                rng.range(-1.2, -0.05)
            };
            let spread = 0.0025 * (1 + bundle_k % 4) as f64;
            let rays: Vec<BladeRay> = (0..64)
                .map(|k| {
                    let (a, e) = (az + spread * (k % 8) as f64, el + spread * (k / 8) as f64);
                    let d = Vector3::new(e.cos() * a.cos(), e.cos() * a.sin(), e.sin());
                    BladeRay {
                        d,
                        t_min: rng.range(0.0, 0.5),
                        t_max: if k % 9 == 0 { 0.1 } else { rng.range(0.6, 1.5) },
                        pixel_seed: rng.next_u64(),
                    }
                })
                .collect();
            let mut out = vec![None; rays.len()];
            v.blade_hits(g, &o, &rays, footprint, &mut out, &mut scratch);
            for (ray, got) in rays.iter().zip(&out) {
                let want = brute_force(v, g, &o, ray, footprint);
                assert_eq!(*got, want, "bundle {bundle_k}");
                // The one-ray form gives the same.
                let one = v.blade_hit(
                    g,
                    &o,
                    &ray.d,
                    ray.t_min,
                    ray.t_max,
                    footprint,
                    ray.pixel_seed,
                );
                assert_eq!(one, want, "bundle {bundle_k}, single ray");
                hits += usize::from(want.is_some());
                rays_n += 1;
            }
        }
        // A stretch without a finite end is not searched (rather than listing endless cells).
        let d = Vector3::new(0.6, 0.0, -0.8);
        let o = Vector3::new(0.0, 0.0, g.height(0.0, 0.0) + 0.5);
        assert_eq!(
            v.blade_hit(g, &o, &d, 0.0, f64::INFINITY, footprint, 1),
            None
        );
        assert_eq!(v.blade_hit(g, &o, &d, f64::NAN, 1.0, footprint, 1), None);
        // Many stretches end above the canopy (shallow rays, or t_max = 0.1): about a quarter
        // of the rays meet a blade, enough to exercise the search.
        assert!(hits > rays_n / 8 && hits < rays_n, "{hits} of {rays_n}");
    }
}
