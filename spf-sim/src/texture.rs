//! Procedural albedos (linear RGB, 0..1) of the materials and of grass blades.

use nalgebra::Vector3;

use crate::hit::Material;
use crate::noise::{value_fbm2, value_noise2, value_noise3};
use crate::rng::{hash2, mix64, unit_f64};

type Rgb = [f64; 3];

#[inline]
fn scale(c: Rgb, s: f64) -> Rgb {
    [c[0] * s, c[1] * s, c[2] * s]
}

#[inline]
fn mix(a: Rgb, b: Rgb, t: f64) -> Rgb {
    [
        a[0] + t * (b[0] - a[0]),
        a[1] + t * (b[1] - a[1]),
        a[2] + t * (b[2] - a[2]),
    ]
}

/// Albedo of an opaque surface of `material` at `p` (world frame).
pub fn surface_albedo(material: Material, p: &Vector3<f64>, seed: u64) -> Rgb {
    match material {
        Material::Soil => soil(p, seed),
        Material::Litter => {
            // Two offset layers of jittered, rotated elliptic leaves over dark soil.
            let palette: [Rgb; 5] = [
                [0.32, 0.16, 0.05],
                [0.42, 0.28, 0.09],
                [0.22, 0.13, 0.07],
                [0.46, 0.38, 0.17],
                [0.16, 0.11, 0.06],
            ];
            for layer in 0..2u64 {
                if let Some(h) = blob(
                    p.x,
                    p.y,
                    0.07,
                    0.5 * layer as f64,
                    seed ^ (0x1eaf + layer),
                    2.2,
                ) {
                    return scale(palette[(h % 5) as usize], 0.7 + 0.5 * unit_f64(mix64(h)));
                }
            }
            scale(soil(p, seed), 0.7)
        }
        Material::Gravel => {
            for layer in 0..2u64 {
                if let Some(h) = blob(
                    p.x,
                    p.y,
                    0.03,
                    0.5 * layer as f64,
                    seed ^ (0x96a + layer),
                    1.3,
                ) {
                    return scale([0.3, 0.28, 0.24], 0.6 + 0.7 * unit_f64(h));
                }
            }
            scale(
                [0.2, 0.17, 0.13],
                0.8 + 0.3 * value_noise2(seed ^ 0x96c, p.x / 0.01, p.y / 0.01),
            )
        }
        Material::Pavement => {
            let n = 0.85 + 0.3 * value_noise2(seed ^ 0x9a4, p.x / 0.02, p.y / 0.02);
            let stain = 0.8 + 0.3 * value_fbm2(seed ^ 0x9a5, p.x / 1.5, p.y / 1.5);
            let (fx, fy) = ((p.x / 0.6).rem_euclid(1.0), (p.y / 0.6).rem_euclid(1.0));
            let joint = if fx < 0.02 || fy < 0.02 { 0.55 } else { 1.0 };
            scale([0.3, 0.3, 0.31], n * stain * joint)
        }
        Material::Bark => {
            let ridge = value_noise3(seed ^ 0xba4c, p.x / 0.03, p.y / 0.03, p.z / 0.35);
            let moss = value_noise3(seed ^ 0xba4d, p.x / 0.3, p.y / 0.3, p.z / 0.5);
            let base = scale([0.2, 0.14, 0.1], 0.45 + 0.8 * ridge);
            if moss > 0.72 && p.z < 2.0 {
                mix(base, [0.12, 0.18, 0.05], 0.7)
            } else {
                base
            }
        }
        Material::Rock => {
            let n = value_noise3(seed ^ 0x20c, p.x / 0.08, p.y / 0.08, p.z / 0.08);
            let f = value_noise3(seed ^ 0x20d, p.x / 0.015, p.y / 0.015, p.z / 0.015);
            let lichen = value_noise3(seed ^ 0x20e, p.x / 0.12, p.y / 0.12, p.z / 0.12);
            let base = scale([0.4, 0.39, 0.37], 0.6 + 0.4 * n + 0.2 * f);
            if lichen > 0.75 {
                mix(base, [0.5, 0.52, 0.3], 0.6)
            } else {
                base
            }
        }
        Material::Wood => {
            let grain = value_noise3(seed ^ 0x300d, p.x / 0.15, p.y / 0.15, p.z / 0.008);
            scale([0.42, 0.3, 0.19], 0.7 + 0.45 * grain)
        }
        Material::Metal => scale(
            [0.45, 0.46, 0.48],
            0.85 + 0.3 * value_noise3(seed ^ 0x3e7a, p.x / 0.2, p.y / 0.2, p.z / 0.2),
        ),
        Material::Concrete => {
            let n = value_noise3(seed ^ 0xc0c, p.x / 0.01, p.y / 0.01, p.z / 0.01);
            let stain = value_noise3(seed ^ 0xc0d, p.x / 0.5, p.y / 0.5, p.z / 0.3);
            scale([0.5, 0.49, 0.46], (0.85 + 0.25 * n) * (0.75 + 0.35 * stain))
        }
        Material::Grass | Material::Leaves => grass_albedo(0, 0.5, 0.0, 0.0, 0.5, Flowering::NONE),
    }
}

fn soil(p: &Vector3<f64>, seed: u64) -> Rgb {
    let fine = value_noise2(seed ^ 0x5011, p.x / 0.015, p.y / 0.015);
    let coarse = value_fbm2(seed ^ 0x5012, p.x / 0.5, p.y / 0.5);
    let base = mix([0.2, 0.14, 0.09], [0.28, 0.21, 0.14], coarse);
    let base = scale(base, 0.65 + 0.5 * fine);
    // Sparse small pebbles.
    match blob(p.x, p.y, 0.04, 0.0, seed ^ 0x5013, 1.0) {
        Some(h) if unit_f64(mix64(h ^ 7)) < 0.12 => {
            scale([0.38, 0.36, 0.32], 0.7 + 0.5 * unit_f64(mix64(h)))
        }
        _ => base,
    }
}

/// A jittered, rotated ellipse (aspect `elong`) in the cell of edge `cell` (grid offset by
/// `offset` cells) containing (x, y): its hash if (x, y) lies inside.
fn blob(x: f64, y: f64, cell: f64, offset: f64, seed: u64, elong: f64) -> Option<u64> {
    let (gx, gy) = (x / cell + offset, y / cell + offset);
    let (i, j) = (crate::noise::ffloor(gx), crate::noise::ffloor(gy));
    let h = hash2(seed, i as i64, j as i64);
    let (cx, cy) = (
        i + 0.3 + 0.4 * unit_f64(h),
        j + 0.3 + 0.4 * unit_f64(mix64(h ^ 1)),
    );
    let (dx, dy) = (gx - cx, gy - cy);
    let r = 0.28 + 0.17 * unit_f64(mix64(h ^ 3));
    // The ellipse's semi-axes are r √elong and r / √elong: beyond the longer one the point is
    // outside whatever the rotation (most points; no sin_cos for them).
    if dx * dx + dy * dy > r * r * elong.max(1.0 / elong) {
        return None;
    }
    let a = std::f64::consts::PI * unit_f64(mix64(h ^ 2));
    let (sa, ca) = a.sin_cos();
    let (u, v) = (ca * dx + sa * dy, -sa * dx + ca * dy);
    (u * u + elong * elong * v * v < r * r * elong).then_some(h)
}

/// The flowering of grass at a canopy point: the share of its blades that carry a seed head
/// ([`crate::world::desc::VegetationDesc::flower_height_m`]) and the heads' length along the blade.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Flowering {
    /// Share of flowering blades, 0..1.
    pub share: f64,
    /// Length of a head as a fraction of its blade, 0..1.
    pub head_length: f64,
}

impl Flowering {
    /// None: leafy grass.
    pub const NONE: Flowering = Flowering {
        share: 0.0,
        head_length: 0.0,
    };

    /// The flowering of a canopy `height_m` tall, `bush` (0 grass .. 1 bush) as
    /// [`crate::world::desc::VegetationDesc`] says: a smoothstep over `flower_height_m` to
    /// `flower_share`, none in bushes.
    pub fn at(v: &crate::world::desc::VegetationDesc, height_m: f64, bush: f64) -> Flowering {
        let [h0, h1] = v.flower_height_m;
        Flowering {
            share: v.flower_share
                * crate::noise::smoothstep(h0, h1, height_m)
                * (1.0 - bush).clamp(0.0, 1.0),
            head_length: v.flower_head_length,
        }
    }
}

/// Albedo of a grass blade: per-blade hue and brightness (`blade` hash), lighter and yellower
/// tips (`along` 0 base .. 1 tip), straw where `dry`, darker leaves where `bush`, and a seed
/// head over the tip of the share of blades that `flower` says; `z_rel` is the height in the
/// canopy (0..1).
pub fn grass_albedo(
    blade: u64,
    along: f64,
    dry: f64,
    bush: f64,
    z_rel: f64,
    flower: Flowering,
) -> Rgb {
    let u1 = unit_f64(blade);
    let u2 = unit_f64(mix64(blade ^ 0x51));
    let u3 = unit_f64(mix64(blade ^ 0x52));
    let fresh = [0.085, 0.2, 0.035];
    let dark = [0.045, 0.12, 0.03];
    let yellow = [0.2, 0.24, 0.05];
    let straw = [0.4, 0.34, 0.17];
    let leaf = [0.05, 0.13, 0.035];
    let mut c = if u1 < 0.5 {
        mix(fresh, dark, u1 * 2.0)
    } else {
        mix(fresh, yellow, (u1 - 0.5) * 1.4)
    };
    // Dry patches: most blades straw, a few green ones left.
    if u3 < dry * 0.85 {
        c = mix(c, scale(straw, 0.75 + 0.5 * u2), 0.85);
    }
    c = mix(c, leaf, bush * 0.8);
    // Tips lighter and yellower; the base shaded by the blade's own sheath.
    let tip = along.powi(3);
    c = mix(
        c,
        [c[0] * 1.6 + 0.05, c[1] * 1.3 + 0.03, c[2] * 1.1],
        tip * 0.6,
    );
    // A seed head: a panicle from straw to purple-brown, its own hue per blade.
    let u4 = unit_f64(mix64(blade ^ 0x53));
    if u4 < flower.share && along > 1.0 - flower.head_length {
        let u5 = unit_f64(mix64(blade ^ 0x54));
        c = mix([0.34, 0.28, 0.16], [0.25, 0.16, 0.15], u5);
    }
    scale(c, (0.7 + 0.6 * u2) * (0.75 + 0.25 * z_rel))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::desc::VegetationDesc;

    /// The flowering share follows the smoothstep over `flower_height_m` to `flower_share`
    /// (0 below, half way at the midpoint, all of it above), none in a bush; a flowering
    /// blade's head is the panicle colour (red over green and bluish, unlike any leafy blade), its stem
    /// below the head and the blades beyond the share are not.
    #[test]
    fn tall_grass_flowers_and_its_heads_are_brown() {
        let v = VegetationDesc::default();
        let [h0, h1] = v.flower_height_m;
        assert_eq!(Flowering::at(&v, h0 - 0.05, 0.0).share, 0.0);
        let mid = Flowering::at(&v, 0.5 * (h0 + h1), 0.0).share;
        assert!((mid - 0.5 * v.flower_share).abs() < 1e-12, "{mid}");
        assert_eq!(Flowering::at(&v, h1 + 0.2, 0.0).share, v.flower_share);
        assert_eq!(Flowering::at(&v, h1 + 0.2, 1.0).share, 0.0);
        let all = Flowering {
            share: 1.0,
            head_length: 0.25,
        };
        // Redder than green and bluer than any leaf or tip (which are yellow-green).
        let reddish = |c: Rgb| c[0] > c[1] && c[2] > 0.5 * c[1];
        let (mut heads, mut leafy) = (0, 0);
        for blade in 0..2000u64 {
            let b = mix64(blade);
            heads += usize::from(reddish(grass_albedo(b, 0.9, 0.0, 0.0, 1.0, all)));
            leafy += usize::from(reddish(grass_albedo(
                b,
                0.9,
                0.0,
                0.0,
                1.0,
                Flowering::NONE,
            )));
            assert!(
                !reddish(grass_albedo(b, 0.5, 0.0, 0.0, 1.0, all)),
                "stem {blade}"
            );
        }
        assert_eq!(heads, 2000);
        assert_eq!(leafy, 0);
        // A share of 0.3 flowers about 30 % of the blades (binomial σ ≈ 1 %).
        let some = Flowering {
            share: 0.3,
            head_length: 0.25,
        };
        let n = (0..2000u64)
            .filter(|&k| reddish(grass_albedo(mix64(k), 0.9, 0.0, 0.0, 1.0, some)))
            .count();
        assert!((540..660).contains(&n), "{n}");
    }
}
