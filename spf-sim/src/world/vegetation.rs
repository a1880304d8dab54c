//! Penetrable vegetation: canopy height, blade density, bushes and grass colour on the terrain's
//! node grid; exact blade intersection (camera) and exponential free paths (LiDAR).
//!
//! Grass is a field of thin opaque blades (vertical cylinders of radius `r` in a sheared frame
//! `x' = x − L_x z`, `y' = y − L_y z`, so that every blade leans by the world's constant lean
//! vector `L`). One blade cell of edge `s = 1/√n_max` holds at most one blade, present with the
//! local relative density ρ; its height is `U[0.5, 1]` times the local canopy height `H`. Rays
//! then meet blades as a Poisson process with extinction coefficient (per metre of ray)
//!
//! `σ(p, d) = 2 r n_max ρ(p) · P(blade taller than z_rel) · |(d_x − L_x d_z, d_y − L_y d_z)|`,
//!
//! with `P = 1` for `z_rel ≤ 0.5`, `2 (1 − z_rel)` above. The camera intersects the blades
//! (deterministic, so grass edges are see-through); the LiDAR draws its free path from σ.

use nalgebra::Vector3;

use super::heightfield::{HeightField, cell_corners};
use crate::rng::{hash2, mix64, unit_f64};

mod blades;

pub use blades::{BladeRay, BladeScratch};

/// Vegetation fields and blade geometry.
#[derive(Debug, Clone)]
pub struct Vegetation {
    /// Per terrain node: canopy height (m), relative density (0..1), bushiness (0..1), dryness (0..1).
    nodes: Vec<[f32; 4]>,
    /// Per terrain node, what a free-path step reads: support height (m, the support field's
    /// own node value), canopy height (m), relative density, and 0: one look-up per corner.
    step_nodes: Vec<[f32; 4]>,
    /// Canopy top (support + canopy height + 1 cm), for entry casts; on the support's grid, whose
    /// look-ups ([`HeightField::cell_index`], [`HeightField::nearest_node`]) `nodes` shares.
    canopy_top: HeightField,
    /// Blade radius, metres.
    blade_radius_m: f64,
    /// Blades per m² at relative density 1.
    n_max: f64,
    /// Blade cell edge, metres.
    blade_cell_m: f64,
    /// Lean vector (tan along x, tan along y).
    lean: [f64; 2],
    seed: u64,
}

/// Local vegetation state at a point (bilinear in the node fields).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VegetationSample {
    /// Canopy height above the support surface, metres.
    pub height_m: f64,
    /// Relative blade density, 0..1.
    pub density: f64,
    /// Bushiness (0 grass, 1 bush), for appearance.
    pub bush: f64,
    /// Dryness (0 green, 1 straw), for appearance.
    pub dry: f64,
}

/// A ray's hit on a blade (camera) or its free-path end in the canopy (LiDAR).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VegetationHit {
    /// Ray parameter, metres.
    pub t: f64,
    /// Height of the hit above the support surface over its canopy height (0 ground .. 1 top).
    pub z_rel: f64,
    /// Local vegetation state.
    pub sample: VegetationSample,
    /// Hash of the blade hit (per-blade appearance).
    pub blade: u64,
    /// Height of the hit along the blade over the blade's length (0 base .. 1 tip).
    pub along_blade: f64,
    /// Outward blade normal (horizontal, unit), world frame.
    pub normal: Vector3<f64>,
}

/// Parameters for [`Vegetation::build`].
#[derive(Debug, Clone, Copy)]
pub(crate) struct VegetationParams {
    pub blade_radius_m: f64,
    pub n_max: f64,
    pub lean: [f64; 2],
    pub seed: u64,
}

/// Height above the canopy top below which a ray keeps stepping instead of re-casting the
/// canopy, metres. With the height field's block planes a cast costs a few steps, and rays
/// skimming the canopy towards the far ground would otherwise step for metres (meadow frame:
/// 0.3 m → 0.05 m, 3 % fewer instructions; 0 gives no more).
const SKIM_M: f64 = 0.05;

/// Blades reach `U[0.5, 1]` of the canopy height: probability that a blade reaches `z_rel`.
#[inline]
pub fn taller_fraction(z_rel: f64) -> f64 {
    if z_rel <= 0.5 {
        1.0
    } else if z_rel >= 1.0 {
        0.0
    } else {
        2.0 * (1.0 - z_rel)
    }
}

impl Vegetation {
    pub(crate) fn build(
        ground: &HeightField,
        node_fn: impl Fn(f64, f64) -> [f32; 4] + Sync,
        p: VegetationParams,
    ) -> Self {
        use rayon::prelude::*;
        let [[x0, y0], [x1, y1]] = ground.bounds();
        let cell = ground.cell_m();
        let nx = ((x1 - x0) / cell).round() as usize + 1;
        let ny = ((y1 - y0) / cell).round() as usize + 1;
        let nodes: Vec<[f32; 4]> = (0..ny)
            .into_par_iter()
            .flat_map_iter(|j| {
                let f = &node_fn;
                (0..nx).map(move |i| f(x0 + i as f64 * cell, y0 + j as f64 * cell))
            })
            .collect();
        let bound: Vec<f32> = (0..ny * nx)
            .map(|k| {
                let (i, j) = (k % nx, k / nx);
                let g = ground.height(x0 + i as f64 * cell, y0 + j as f64 * cell);
                let h = nodes[k][0] as f64;
                if h <= 0.0 {
                    g as f32
                } else {
                    (g + h + 0.01) as f32
                }
            })
            .collect();
        // The vegetation lives on the support's node grid.
        assert_eq!(
            ground.node_heights().len(),
            nx * ny,
            "vegetation grid ≠ support grid"
        );
        let step_nodes = ground
            .node_heights()
            .iter()
            .zip(&nodes)
            .map(|(&z, n)| [z, n[0], n[1], 0.0])
            .collect();
        let canopy_top = HeightField::from_nodes([x0, y0], cell, nx, ny, bound);
        let blade_cell_m = if p.n_max > 0.0 {
            1.0 / p.n_max.sqrt()
        } else {
            1.0
        };
        Vegetation {
            nodes,
            step_nodes,
            canopy_top,
            blade_radius_m: p.blade_radius_m,
            n_max: p.n_max,
            blade_cell_m,
            lean: p.lean,
            seed: p.seed,
        }
    }

    /// The index of node `[i, j]` of the cell around (x, y) (its other nodes: `+ 1`, `+ nx`,
    /// `+ nx + 1`) and the local coordinates (u, v) in [0, 1], clamped to the grid: the canopy
    /// top's look-up, as the vegetation lives on its grid.
    #[inline(always)]
    fn cell_index(&self, x: f64, y: f64) -> (usize, f64, f64) {
        self.canopy_top.cell_index(x, y)
    }

    /// The four nodes of `fields` (on the vegetation's grid) around (x, y) (`[i, j]`,
    /// `[i+1, j]`, `[i, j+1]`, `[i+1, j+1]`) and the local coordinates (u, v).
    #[inline(always)]
    fn cell_nodes<T: Copy>(&self, fields: &[T], x: f64, y: f64) -> ([T; 4], f64, f64) {
        let (k, u, v) = self.cell_index(x, y);
        (self.corners(fields, k), u, v)
    }

    /// The nodes `[k, k + 1, k + nx, k + nx + 1]` of `fields` (on the vegetation's grid).
    #[inline(always)]
    fn corners<T: Copy>(&self, fields: &[T], k: usize) -> [T; 4] {
        cell_corners(fields, k, self.canopy_top.nodes_per_row())
    }

    /// The vegetation state at (x, y).
    #[inline]
    pub fn sample(&self, x: f64, y: f64) -> VegetationSample {
        let ([n00, n10, n01, n11], u, v) = self.cell_nodes(&self.nodes, x, y);
        let f = |k: usize| lerp2([n00[k], n10[k], n01[k], n11[k]], u, v);
        VegetationSample {
            height_m: f(0),
            density: f(1),
            bush: f(2),
            dry: f(3),
        }
    }

    /// The vegetation state of the node nearest to (x, y) (blade look-ups: cheaper than
    /// [`Vegetation::sample`], and constant per blade).
    #[inline]
    pub fn sample_nearest(&self, x: f64, y: f64) -> VegetationSample {
        let n = self.nodes[self.canopy_top.nearest_node(x, y)];
        VegetationSample {
            height_m: f64::from(n[0]),
            density: f64::from(n[1]),
            bush: f64::from(n[2]),
            dry: f64::from(n[3]),
        }
    }

    /// Support height, its gradient (dz/dx, dz/dy), canopy height and relative density at
    /// (x, y) (`ground`: the support surface this vegetation was built on, whose node heights
    /// `step_nodes` holds), with one cell look-up: the same values as
    /// [`HeightField::height_gradient`] of the support and [`Vegetation::sample`].
    #[inline(always)]
    fn step_fields(&self, ground: &HeightField, x: f64, y: f64) -> (f64, [f64; 2], f64, f64) {
        debug_assert_eq!(ground.node_heights().len(), self.step_nodes.len());
        let (k, u, v) = self.cell_index(x, y);
        let [n00, n10, n01, n11] = self.corners(&self.step_nodes, k);
        let [z00, z10, z01, z11] = [n00[0], n10[0], n01[0], n11[0]].map(f64::from);
        // Support: the height field's coefficient form.
        let (b, c) = (z10 - z00, z01 - z00);
        let dd = z00 - z10 - z01 + z11;
        let g = z00 + b * u + c * v + dd * u * v;
        let inv_cell = self.canopy_top.inv_cell_m();
        let grad = [(b + dd * v) * inv_cell, (c + dd * u) * inv_cell];
        // Vegetation: the sample's lerp form.
        let f = |k: usize| lerp2([n00[k], n10[k], n01[k], n11[k]], u, v);
        (g, grad, f(1), f(2))
    }

    /// The first crossing of the canopy top (support + canopy height + 1 cm) in
    /// `[t_min, t_max]`, and the first support-surface hit after it (`ground`: the support
    /// surface this vegetation was built on; it lies below the canopy top everywhere, so no
    /// support hit comes earlier), in one walk of the shared grid.
    #[inline]
    pub fn canopy_entry_and_support(
        &self,
        ground: &HeightField,
        o: &Vector3<f64>,
        d: &Vector3<f64>,
        t_min: f64,
        t_max: f64,
    ) -> (Option<f64>, Option<super::heightfield::SurfaceHit>) {
        self.canopy_top.cast_layered(ground, o, d, t_min, t_max)
    }

    /// The canopy top (support + canopy height + 1 cm), on the support surface's grid.
    pub(crate) fn canopy_top(&self) -> &HeightField {
        &self.canopy_top
    }

    /// Extinction coefficient (1/m of ray) at `p` for direction `d`, given the support height
    /// `ground_z` below `p`. Zero above the canopy and below the ground.
    #[inline]
    pub fn extinction(&self, p: &Vector3<f64>, d: &Vector3<f64>, ground_z: f64) -> f64 {
        let s = self.sample(p.x, p.y);
        if s.height_m <= 1e-3 || p.z < ground_z {
            return 0.0;
        }
        let z_rel = (p.z - ground_z) / s.height_m;
        let (hx, hy) = (d.x - self.lean[0] * d.z, d.y - self.lean[1] * d.z);
        let horiz = (hx * hx + hy * hy).sqrt();
        2.0 * self.blade_radius_m * self.n_max * s.density * taller_fraction(z_rel) * horiz
    }

    /// Lean vector of the blades (tan along x, tan along y).
    pub fn lean(&self) -> [f64; 2] {
        self.lean
    }

    /// Exponential free path (LiDAR, and the camera beyond its blade range): the point in
    /// `[t_min, t_max]` (t_max: the opaque hit) where the optical depth `∫σ dt` reaches
    /// `tau_star` (draw it as `−ln U`). Along steps of at most `max_step_m` the fields are
    /// frozen at the step midpoint and the ground linearised, so `z_rel` is linear in t and the
    /// piecewise-linear profile is integrated (and inverted) exactly.
    ///
    /// `beam_radius_per_m` widens the ray into a diverging beam whose footprint radius grows
    /// as `beam_radius_per_m · t` (half the full divergence angle): the first blade within the
    /// footprint returns it, so a blade of radius r stops it across a width 2(r + β t) and the
    /// extinction grows to σ·(1 + β t / r) (frozen at each step's midpoint, which integrates
    /// the linear growth exactly over whole steps). 0 is the ideal ray.
    #[allow(clippy::too_many_arguments)]
    pub fn free_path_hit(
        &self,
        ground: &HeightField,
        o: &Vector3<f64>,
        d: &Vector3<f64>,
        t_min: f64,
        t_max: f64,
        mut tau_star: f64,
        max_step_m: f64,
        beam_radius_per_m: f64,
    ) -> Option<VegetationHit> {
        if self.n_max <= 0.0 {
            return None;
        }
        let (hx, hy) = (d.x - self.lean[0] * d.z, d.y - self.lean[1] * d.z);
        let horiz = (hx * hx + hy * hy).sqrt();
        let c_unit = 2.0 * self.blade_radius_m * self.n_max * horiz;
        // The beam's widening relative to the blade radius, per metre (a division per step
        // saved).
        let widening = beam_radius_per_m / self.blade_radius_m;
        // Starting above the canopy costs one step: the loop then jumps to the canopy entry.
        let mut t = t_min;
        let mut tau = 0.0;
        for _ in 0..100_000 {
            if t >= t_max {
                return None;
            }
            let dt = max_step_m.min(t_max - t);
            let tm = t + 0.5 * dt;
            let pm = o + d * tm;
            let (g, grad, s_height, s_density) = self.step_fields(ground, pm.x, pm.y);
            let (k, zm) = if s_height > 1e-3 {
                let inv_h = 1.0 / s_height;
                (
                    (d.z - grad[0] * d.x - grad[1] * d.y) * inv_h,
                    (pm.z - g) * inv_h,
                )
            } else {
                (0.0, f64::INFINITY)
            };
            let (za, zb) = (zm - 0.5 * k * dt, zm + 0.5 * k * dt);
            if za.min(zb) >= 1.0 {
                // Above the canopy (or over a gap). Close above it, stepping on is cheaper than
                // a cast; farther up, jump to where the ray enters the canopy again.
                let clearance = pm.z - g - s_height.max(0.0);
                if clearance < SKIM_M {
                    t += dt;
                } else {
                    t = self.canopy_top.cast(o, d, t + dt, t_max)?.t.max(t + 1e-6);
                }
                continue;
            }
            let mut c = c_unit * s_density;
            if beam_radius_per_m > 0.0 {
                c *= 1.0 + widening * tm;
            }
            if c <= 0.0 {
                t += dt;
                continue;
            }
            // ∫ P over [za, zb] / k. Where both ends lie on one linear piece of P (below 0.5,
            // or in [0.5, 1]) that is P at the midpoint times dt, without the division.
            let (z_lo, z_hi) = (za.min(zb), za.max(zb));
            let one_piece = z_lo >= 0.0 && (z_hi <= 0.5 || (z_lo >= 0.5 && z_hi <= 1.0));
            let dtau = if one_piece || k.abs() <= 1e-9 {
                c * taller_fraction(zm) * dt
            } else {
                c * (profile_integral(zb) - profile_integral(za)) / k
            };
            if tau + dtau >= tau_star {
                let need = (tau_star - tau) / c;
                let th = if k.abs() > 1e-9 {
                    let target = profile_integral(za) + k * need;
                    t + (profile_integral_inverse(target) - za) / k
                } else {
                    t + need / taller_fraction(zm).max(1e-12)
                };
                let th = th.clamp(t, t + dt);
                let ph = o + d * th;
                // The fields were frozen at the step midpoint; where they change fast (gap and
                // patch edges) the end point can fall outside the true local canopy. Then the
                // blade met is not there: continue with a fresh (memoryless) free path.
                // (The support height and canopy height there, as `HeightField::height` and
                // `Vegetation::sample` give them.)
                let (gh, _, sh, _) = self.step_fields(ground, ph.x, ph.y);
                if ph.z > gh + sh || ph.z < gh {
                    tau_star = -(1.0 - unit_f64(mix64(tau_star.to_bits()))).ln();
                    tau = 0.0;
                    t = th + 1e-6;
                    continue;
                }
                let z_rel = (za + k * (th - t)).clamp(0.0, 1.0);
                let n = Vector3::new(-d.x, -d.y, 0.0);
                let n = if n.norm() > 1e-9 {
                    n.normalize()
                } else {
                    Vector3::x()
                };
                let [lx, ly] = self.lean;
                let cell = self.blade_cell_m;
                let cell_hash = hash2(
                    self.seed,
                    crate::noise::ffloor((ph.x - lx * ph.z) / cell) as i64,
                    crate::noise::ffloor((ph.y - ly * ph.z) / cell) as i64,
                );
                // The blade's height fraction, drawn as in `blade_hit`.
                let along = (z_rel / (0.5 + 0.5 * unit_u16(cell_hash >> 16))).min(1.0);
                return Some(VegetationHit {
                    t: th,
                    z_rel,
                    // The fields the step was frozen at (its midpoint).
                    sample: self.sample(pm.x, pm.y),
                    blade: mix64(cell_hash),
                    along_blade: along,
                    normal: n,
                });
            }
            tau += dtau;
            t += dt;
        }
        None
    }
}

/// Bilinear interpolation of corner values (`[00, 10, 01, 11]`) at (u, v), lerp form.
#[inline]
fn lerp2(c: [f32; 4], u: f64, v: f64) -> f64 {
    let a = f64::from(c[0]) + u * f64::from(c[1] - c[0]);
    let b = f64::from(c[2]) + u * f64::from(c[3] - c[2]);
    a + v * (b - a)
}

/// Uniform in (0, 1) from the low 16 bits of `h` (cell centres: never exactly 0 or 1).
#[inline]
fn unit_u16(h: u64) -> f64 {
    ((h & 0xffff) as i64 as f64 + 0.5) * (1.0 / 65_536.0)
}

/// `∫₀^z P(u) du` of the profile [`taller_fraction`] (z clamped to [0, 1]; total 0.75).
#[inline]
pub fn profile_integral(z: f64) -> f64 {
    let z = z.clamp(0.0, 1.0);
    if z <= 0.5 {
        z
    } else {
        0.5 + 2.0 * (z - 0.5) - (z * z - 0.25)
    }
}

/// Inverse of [`profile_integral`] on [0, 0.75].
#[inline]
pub fn profile_integral_inverse(y: f64) -> f64 {
    let y = y.clamp(0.0, 0.75);
    if y <= 0.5 {
        y
    } else {
        1.0 - (0.75 - y).max(0.0).sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn profile_integral_matches_quadrature_and_inverts() {
        // Midpoint quadrature of the piecewise-linear profile with 10⁵ intervals is exact to
        // ~1e-10 except at the kink, far below the 1e-6 tolerance.
        let n = 100_000;
        for &z in &[0.2, 0.5, 0.7, 0.95, 1.0] {
            let q: f64 = (0..n)
                .map(|k| taller_fraction((k as f64 + 0.5) / n as f64 * z))
                .sum::<f64>()
                * z
                / n as f64;
            assert!(
                (q - profile_integral(z)).abs() < 1e-6,
                "{z}: {q} vs {}",
                profile_integral(z)
            );
            assert!((profile_integral_inverse(profile_integral(z)) - z).abs() < 1e-12);
        }
        assert!((profile_integral(1.0) - 0.75).abs() < 1e-15);
    }
}
