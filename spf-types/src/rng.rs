//! Small deterministic random numbers: integer hashes and a SplitMix64 stream (no global state).

/// SplitMix64 finaliser: a bijective 64-bit mix with good avalanche.
#[inline]
pub fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Hash of a seed and two signed lattice coordinates.
#[inline]
pub fn hash2(seed: u64, i: i64, j: i64) -> u64 {
    mix64(
        seed ^ (i as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15)
            ^ (j as u64).wrapping_mul(0xc2b2_ae3d_27d4_eb4f),
    )
}

/// Hash of a seed and three signed lattice coordinates.
#[inline]
pub fn hash3(seed: u64, i: i64, j: i64, k: i64) -> u64 {
    mix64(hash2(seed, i, j) ^ (k as u64).wrapping_mul(0x1656_67b1_9e37_79f9))
}

/// FNV-1a hash of a string (per-name streams: `Rng::from_state(seed ^ fnv1a(name))`).
pub fn fnv1a(name: &str) -> u64 {
    name.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// Uniform in [0, 1) from the top 53 bits of a hash.
#[inline]
pub fn unit_f64(h: u64) -> f64 {
    // Through i64 (exact below 2⁵³): one conversion instruction, where u64 → f64 takes a
    // dozen on x86-64.
    (h >> 11) as i64 as f64 * (1.0 / (1u64 << 53) as f64)
}

/// The SplitMix64 stream's increment (2⁶⁴ / φ, odd).
const GAMMA: u64 = 0x9e37_79b9_7f4a_7c15;

/// Approximately standard normal from one 64-bit hash: the Irwin–Hall sum of its four 16-bit
/// quarters (uniforms), centred and scaled to unit variance (support ±3.46; for sensor noise).
#[inline]
pub fn normal_from_u64(h: u64) -> f64 {
    let s: u64 = (h & 0xffff) + ((h >> 16) & 0xffff) + ((h >> 32) & 0xffff) + (h >> 48);
    // Sum of 4 U(0,1): mean 2, variance 4/12.
    (s as i64 as f64 / 65536.0 - 2.0) * 3f64.sqrt()
}

/// A SplitMix64 random stream: seeded, `Copy`-free, reproducible.
#[derive(Debug, Clone)]
pub struct Rng {
    state: u64,
}

impl Rng {
    /// A stream from a seed (any value, 0 included).
    pub fn new(seed: u64) -> Self {
        Rng {
            state: mix64(seed ^ 0x6a09_e667_f3bc_c909),
        }
    }

    /// The stream's state (checkpoints: [`Rng::from_state`] resumes the stream exactly).
    pub fn state(&self) -> u64 {
        self.state
    }

    /// Resume a stream from a saved [`Rng::state`].
    pub fn from_state(state: u64) -> Self {
        Rng { state }
    }

    /// Uniform integer in `0..n` (`n > 0`; multiply-shift, bias < 2⁻³²·n).
    #[inline]
    pub fn below(&mut self, n: usize) -> usize {
        (((self.next_u64() >> 32) * n as u64) >> 32) as usize
    }

    /// Next raw 64-bit value.
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(GAMMA);
        mix64(self.state)
    }

    /// The raw value `k` draws ahead (`0`: what [`Rng::next_u64`] returns next), without
    /// advancing: SplitMix64's draws are independent hashes of an arithmetic sequence, so a
    /// block of them can be computed out of order (and in vector lanes).
    #[inline]
    pub fn peek_u64(&self, k: u64) -> u64 {
        mix64(
            self.state
                .wrapping_add(k.wrapping_add(1).wrapping_mul(GAMMA)),
        )
    }

    /// Uniform in [0, 1).
    #[inline]
    pub fn uniform(&mut self) -> f64 {
        unit_f64(self.next_u64())
    }

    /// Uniform in [lo, hi).
    #[inline]
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }

    /// Approximately standard normal sample, cheap: the Irwin–Hall sum of four 16-bit uniforms,
    /// centred and scaled to unit variance (support ±3.46; for sensor noise).
    #[inline]
    pub fn normal_fast(&mut self) -> f64 {
        normal_from_u64(self.next_u64())
    }

    /// Standard normal sample (Box–Muller, one of the pair).
    #[inline]
    pub fn normal(&mut self) -> f64 {
        let u1 = 1.0 - self.uniform(); // (0, 1]
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn from_state_is_the_reference_splitmix64() {
        // First outputs of SplitMix64 seeded with 0 (the reference C implementation,
        // https://prng.di.unimi.it/splitmix64.c): 0xe220a8397b1dcdaf, 0x6e789e6aa1b965f4.
        let mut r = Rng::from_state(0);
        assert_eq!(r.next_u64(), 0xe220_a839_7b1d_cdaf);
        assert_eq!(r.next_u64(), 0x6e78_9e6a_a1b9_65f4);
    }

    #[test]
    fn peeked_draws_are_the_streams_own() {
        // The stream itself is the reference: peek(k) is the (k+1)-th next_u64 (the reference
        // values above pin the stream).
        let r = Rng::new(11);
        let mut s = r.clone();
        for k in 0..100 {
            assert_eq!(r.peek_u64(k), s.next_u64(), "draw {k}");
        }
        assert_eq!(Rng::from_state(0).peek_u64(1), 0x6e78_9e6a_a1b9_65f4);
        let mut n = Rng::new(5);
        let h = n.clone().next_u64();
        assert_eq!(n.normal_fast().to_bits(), normal_from_u64(h).to_bits());
    }

    #[test]
    fn uniform_mean_and_normal_moments_match_their_distributions() {
        // Mean of U(0,1) is 1/2, of N(0,1) is 0 with variance 1; with 20 000 samples the standard
        // errors are 0.002 and 0.007, so the tolerances below are > 4 standard errors.
        let mut rng = Rng::new(7);
        let n = 20_000;
        let mean_u = (0..n).map(|_| rng.uniform()).sum::<f64>() / n as f64;
        assert!((mean_u - 0.5).abs() < 0.01, "{mean_u}");
        let xs: Vec<f64> = (0..n).map(|_| rng.normal()).collect();
        let m = xs.iter().sum::<f64>() / n as f64;
        let v = xs.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / n as f64;
        assert!(m.abs() < 0.03 && (v - 1.0).abs() < 0.05, "{m} {v}");
        let ys: Vec<f64> = (0..n).map(|_| rng.normal_fast()).collect();
        let m = ys.iter().sum::<f64>() / n as f64;
        let v = ys.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / n as f64;
        assert!(m.abs() < 0.03 && (v - 1.0).abs() < 0.05, "fast: {m} {v}");
        assert_eq!(Rng::new(3).next_u64(), Rng::new(3).next_u64());
        assert_ne!(Rng::new(3).next_u64(), Rng::new(4).next_u64());
        let mut a = Rng::new(9);
        a.next_u64();
        let mut b = Rng::from_state(a.state());
        assert_eq!(a.next_u64(), b.next_u64());
        // below(n): every value of 0..5 appears, none outside (20 000 draws, p(miss) ≈ 0).
        let mut seen = [0usize; 5];
        for _ in 0..20_000 {
            seen[rng.below(5)] += 1;
        }
        assert!(seen.iter().all(|&c| c > 3_000), "{seen:?}");
    }
}
