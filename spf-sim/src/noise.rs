//! Seeded 2-D gradient noise with analytic gradients, fractal sums and ridges; cheap value noise
//! for textures. Pure functions of (seed, position): no global state.

use crate::rng::{hash2, hash3, unit_f64};

/// `x.floor()` for |x| < 2⁵²: one rounding instruction where the target has one (SSE4.1, in
/// the workspace's native builds and x86-64-v2 up), else by conversions without a libm call.
#[inline(always)]
pub fn ffloor(x: f64) -> f64 {
    #[cfg(any(target_feature = "sse4.1", not(target_arch = "x86_64")))]
    {
        x.floor()
    }
    #[cfg(not(any(target_feature = "sse4.1", not(target_arch = "x86_64"))))]
    {
        let t = x as i64 as f64;
        if t > x { t - 1.0 } else { t }
    }
}

/// 16 unit gradient directions (every 22.5°).
const GRAD: [[f64; 2]; 16] = {
    let mut g = [[0.0; 2]; 16];
    // cos/sin of k·22.5°, written out because `const fn` has no trigonometry.
    let c = [
        1.0,
        0.923_879_532_511_286_7,
        std::f64::consts::FRAC_1_SQRT_2,
        0.382_683_432_365_089_8,
        0.0,
        -0.382_683_432_365_089_8,
        -std::f64::consts::FRAC_1_SQRT_2,
        -0.923_879_532_511_286_7,
        -1.0,
        -0.923_879_532_511_286_7,
        -std::f64::consts::FRAC_1_SQRT_2,
        -0.382_683_432_365_089_8,
        0.0,
        0.382_683_432_365_089_8,
        std::f64::consts::FRAC_1_SQRT_2,
        0.923_879_532_511_286_7,
    ];
    let mut k = 0;
    while k < 16 {
        g[k] = [c[k], c[(k + 12) % 16]];
        k += 1;
    }
    g
};

#[inline]
fn fade(t: f64) -> (f64, f64) {
    // Quintic 6t⁵ − 15t⁴ + 10t³ and its derivative 30t²(t − 1)².
    let t2 = t * t;
    (
        t2 * t * (t * (t * 6.0 - 15.0) + 10.0),
        30.0 * t2 * (t - 1.0) * (t - 1.0),
    )
}

/// Gradient (Perlin) noise at (x, y) in lattice units: value in about [-1, 1] and its gradient
/// (d/dx, d/dy) in 1/lattice units.
#[inline]
pub fn gradient_noise(seed: u64, x: f64, y: f64) -> (f64, [f64; 2]) {
    let (xf, yf) = (ffloor(x), ffloor(y));
    let (i, j) = (xf as i64, yf as i64);
    let (fx, fy) = (x - xf, y - yf);
    let g = |di: i64, dj: i64| GRAD[(hash2(seed, i + di, j + dj) & 15) as usize];
    let (g00, g10, g01, g11) = (g(0, 0), g(1, 0), g(0, 1), g(1, 1));
    let n00 = g00[0] * fx + g00[1] * fy;
    let n10 = g10[0] * (fx - 1.0) + g10[1] * fy;
    let n01 = g01[0] * fx + g01[1] * (fy - 1.0);
    let n11 = g11[0] * (fx - 1.0) + g11[1] * (fy - 1.0);
    let (u, du) = fade(fx);
    let (v, dv) = fade(fy);
    let nx0 = n00 + u * (n10 - n00);
    let nx1 = n01 + u * (n11 - n01);
    let value = nx0 + v * (nx1 - nx0);
    // d/dx: gradients interpolated plus the fade derivative terms.
    let gx0 = g00[0] + u * (g10[0] - g00[0]) + du * (n10 - n00);
    let gx1 = g01[0] + u * (g11[0] - g01[0]) + du * (n11 - n01);
    let gy0 = g00[1] + u * (g10[1] - g00[1]);
    let gy1 = g01[1] + u * (g11[1] - g01[1]);
    let dx = gx0 + v * (gx1 - gx0);
    let dy = gy0 + v * (gy1 - gy0) + dv * (nx1 - nx0);
    // Scale so that the value range is about [-1, 1] (2-D Perlin peaks at √½).
    const S: f64 = std::f64::consts::SQRT_2;
    (value * S, [dx * S, dy * S])
}

/// Parameters of a fractal (multi-octave) sum.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fractal {
    /// Seed of the first octave (each octave derives its own).
    pub seed: u64,
    /// Number of octaves (≥ 1).
    pub octaves: u32,
    /// Wavelength of the first octave, metres.
    pub wavelength_m: f64,
    /// Amplitude ratio between successive octaves.
    pub persistence: f64,
    /// Frequency ratio between successive octaves.
    pub lacunarity: f64,
}

impl Fractal {
    /// Sum of octaves at (x, y) metres: value (about [-1, 1] times the amplitude sum, normalised
    /// to 1 for the first octave) and gradient in 1/m.
    pub fn fbm(&self, x: f64, y: f64) -> (f64, [f64; 2]) {
        let (mut v, mut g) = (0.0, [0.0, 0.0]);
        let mut freq = 1.0 / self.wavelength_m;
        let mut amp = 1.0;
        let mut norm = 0.0;
        for o in 0..self.octaves {
            let s = crate::rng::mix64(self.seed.wrapping_add(u64::from(o) * 0x5851_f42d));
            let (n, d) = gradient_noise(s, x * freq + 0.37 * o as f64, y * freq - 0.61 * o as f64);
            v += amp * n;
            g[0] += amp * d[0] * freq;
            g[1] += amp * d[1] * freq;
            norm += amp;
            amp *= self.persistence;
            freq *= self.lacunarity;
        }
        (v / norm, [g[0] / norm, g[1] / norm])
    }

    /// Ridged sum: each octave contributes `1 − |n|` squared (sharp crests), mapped to [-1, 1];
    /// value and gradient in 1/m.
    pub fn ridged(&self, x: f64, y: f64) -> (f64, [f64; 2]) {
        let (mut v, mut g) = (0.0, [0.0, 0.0]);
        let mut freq = 1.0 / self.wavelength_m;
        let mut amp = 1.0;
        let mut norm = 0.0;
        for o in 0..self.octaves {
            let s = crate::rng::mix64(self.seed.wrapping_add(u64::from(o) * 0x2545_f491));
            let (n, d) = gradient_noise(s, x * freq, y * freq);
            let r = 1.0 - n.abs().min(1.0);
            let sign = if n >= 0.0 { -1.0 } else { 1.0 };
            // value r², d(r²) = 2 r dr, dr = sign · dn.
            v += amp * r * r;
            g[0] += amp * 2.0 * r * sign * d[0] * freq;
            g[1] += amp * 2.0 * r * sign * d[1] * freq;
            norm += amp;
            amp *= self.persistence;
            freq *= self.lacunarity;
        }
        (2.0 * v / norm - 1.0, [2.0 * g[0] / norm, 2.0 * g[1] / norm])
    }
}

#[inline]
fn smooth(t: f64) -> f64 {
    t * t * (3.0 - 2.0 * t)
}

/// Value noise in [0, 1) at (x, y) in lattice units (textures; no gradient).
#[inline]
pub fn value_noise2(seed: u64, x: f64, y: f64) -> f64 {
    let (xf, yf) = (ffloor(x), ffloor(y));
    let (i, j) = (xf as i64, yf as i64);
    let (u, v) = (smooth(x - xf), smooth(y - yf));
    let h = |di, dj| unit_f64(hash2(seed, i + di, j + dj));
    let a = h(0, 0) + u * (h(1, 0) - h(0, 0));
    let b = h(0, 1) + u * (h(1, 1) - h(0, 1));
    a + v * (b - a)
}

/// Value noise in [0, 1) at (x, y, z) in lattice units (textures on 3-D surfaces).
#[inline]
pub fn value_noise3(seed: u64, x: f64, y: f64, z: f64) -> f64 {
    let (xf, yf, zf) = (ffloor(x), ffloor(y), ffloor(z));
    let (i, j, k) = (xf as i64, yf as i64, zf as i64);
    let (u, v, w) = (smooth(x - xf), smooth(y - yf), smooth(z - zf));
    let h = |di, dj, dk| unit_f64(hash3(seed, i + di, j + dj, k + dk));
    let lerp = |a: f64, b: f64, t: f64| a + t * (b - a);
    let x00 = lerp(h(0, 0, 0), h(1, 0, 0), u);
    let x10 = lerp(h(0, 1, 0), h(1, 1, 0), u);
    let x01 = lerp(h(0, 0, 1), h(1, 0, 1), u);
    let x11 = lerp(h(0, 1, 1), h(1, 1, 1), u);
    lerp(lerp(x00, x10, v), lerp(x01, x11, v), w)
}

/// Two-octave value noise in [0, 1) (textures).
#[inline]
pub fn value_fbm2(seed: u64, x: f64, y: f64) -> f64 {
    (value_noise2(seed, x, y) * 2.0 + value_noise2(seed ^ 0xabcd, 2.03 * x, 2.03 * y)) / 3.0
}

/// Hermite smoothstep: 0 below `e0`, 1 above `e1`, 3t² − 2t³ between (t the position in
/// [e0, e1]).
pub fn smoothstep(e0: f64, e1: f64, x: f64) -> f64 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn analytic_gradients_match_central_differences() {
        // Central differences with h = 1e-6 m have truncation error O(h²·f''') ≈ 1e-10, far below
        // the 1e-5 tolerance; a wrong derivative term would be off by O(1/wavelength).
        let f = Fractal {
            seed: 11,
            octaves: 4,
            wavelength_m: 7.0,
            persistence: 0.5,
            lacunarity: 2.1,
        };
        let h = 1e-6;
        for k in 0..200 {
            let (x, y) = (
                k as f64 * 0.731 - 40.0,
                (k * 37 % 200) as f64 * 0.377 - 30.0,
            );
            for fun in [Fractal::fbm, Fractal::ridged] {
                let (_, g) = fun(&f, x, y);
                let dx = (fun(&f, x + h, y).0 - fun(&f, x - h, y).0) / (2.0 * h);
                let dy = (fun(&f, x, y + h).0 - fun(&f, x, y - h).0) / (2.0 * h);
                // The ridge has a kink where n = 0; skip points within reach of it.
                if (dx - g[0]).abs() > 1e-5 || (dy - g[1]).abs() > 1e-5 {
                    let kinked = (fun(&f, x + 1e-3, y).0 + fun(&f, x - 1e-3, y).0
                        - 2.0 * fun(&f, x, y).0)
                        .abs()
                        > 1e-4;
                    assert!(
                        kinked,
                        "gradient mismatch at ({x}, {y}): {g:?} vs [{dx}, {dy}]"
                    );
                }
            }
        }
    }

    #[test]
    fn noise_is_a_pure_function_of_seed_and_position() {
        assert_eq!(gradient_noise(5, 1.3, -2.7), gradient_noise(5, 1.3, -2.7));
        assert_ne!(
            gradient_noise(5, 1.3, -2.7).0,
            gradient_noise(6, 1.3, -2.7).0
        );
        // Gradient noise vanishes on lattice points by construction.
        assert_eq!(gradient_noise(9, 3.0, -4.0).0, 0.0);
        let v = value_noise3(1, 0.5, 0.25, 0.125);
        assert!((0.0..1.0).contains(&v));
    }
}
