//! Runtime-selected SIMD back ends for the f32 microkernels (AVX-512F, AVX2+FMA) and the portable
//! fallback used on other CPUs and for f64.

use std::sync::OnceLock;

/// The instruction set a kernel runs with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Level {
    /// Plain Rust loops (compiler auto-vectorisation only); every CPU, and the f64 path.
    Portable,
    /// x86-64 AVX2 with FMA, 8 f32 lanes.
    Avx2,
    /// x86-64 AVX-512F, 16 f32 lanes.
    Avx512,
}

impl Level {
    /// The best level this CPU supports (detected once). `SPF_KERNELS_SIMD=portable|avx2|avx512`
    /// lowers it (a level the CPU lacks is never chosen).
    pub fn detected() -> Level {
        static LEVEL: OnceLock<Level> = OnceLock::new();
        *LEVEL.get_or_init(|| {
            let best = Level::best_supported();
            match std::env::var("SPF_KERNELS_SIMD").as_deref() {
                Ok("portable") => Level::Portable,
                Ok("avx2") if best != Level::Portable => Level::Avx2,
                _ => best,
            }
        })
    }

    /// Every level this CPU can run, portable first.
    pub fn available() -> Vec<Level> {
        let best = Level::best_supported();
        let mut v = vec![Level::Portable];
        if best != Level::Portable {
            v.push(Level::Avx2);
        }
        if best == Level::Avx512 {
            v.push(Level::Avx512);
        }
        v
    }

    fn best_supported() -> Level {
        #[cfg(target_arch = "x86_64")]
        {
            if is_x86_feature_detected!("avx512f") {
                return Level::Avx512;
            }
            if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
                return Level::Avx2;
            }
        }
        Level::Portable
    }
}

/// One SIMD register type and the handful of operations the microkernels use. Every method is
/// `unsafe`: the caller guarantees the CPU feature and valid pointers.
pub(crate) trait Simd: Copy {
    /// f32 lanes per register.
    const LANES: usize;
    /// Most registers of output columns one forward microkernel tile holds (register budget).
    const NV_MAX: usize;
    /// Output channels of one forward microkernel tile (4 or 2: a divisor of the packing's 4).
    const MR: usize;
    type V: Copy;
    unsafe fn zero() -> Self::V;
    unsafe fn splat(x: f32) -> Self::V;
    unsafe fn load(p: *const f32) -> Self::V;
    unsafe fn store(p: *mut f32, v: Self::V);
    /// The first `n` (< LANES) lanes from `p`, zeros in the others; memory past them is not
    /// touched.
    unsafe fn load_first(p: *const f32, n: usize) -> Self::V;
    /// The first `n` (< LANES) lanes of `v` to `p`; memory past them is not touched.
    unsafe fn store_first(p: *mut f32, v: Self::V, n: usize);
    /// a·b + c, fused.
    unsafe fn fmadd(a: Self::V, b: Self::V, c: Self::V) -> Self::V;
    unsafe fn hsum(v: Self::V) -> f32;
}

#[cfg(target_arch = "x86_64")]
pub(crate) use x86::{Avx2, Avx512};

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::Simd;
    use std::arch::x86_64::*;

    /// Eight all-ones lanes, then eight zeros: the AVX2 mask of the first `n` lanes is the
    /// eight lanes from index `8 − n`.
    static MASK8: [i32; 16] = [-1, -1, -1, -1, -1, -1, -1, -1, 0, 0, 0, 0, 0, 0, 0, 0];

    /// The AVX2 lane mask of the first `n` ≤ 8 lanes.
    #[inline(always)]
    unsafe fn mask8(n: usize) -> __m256i {
        // SAFETY: 8 − n ∈ 0..=8, so the 8 lanes read lie inside MASK8.
        unsafe { _mm256_loadu_si256(MASK8.as_ptr().add(8 - n).cast()) }
    }

    #[derive(Debug, Clone, Copy)]
    pub(crate) struct Avx2;
    #[derive(Debug, Clone, Copy)]
    pub(crate) struct Avx512;

    impl Simd for Avx2 {
        const LANES: usize = 8;
        const NV_MAX: usize = 6;
        const MR: usize = 2;
        type V = __m256;
        #[inline(always)]
        unsafe fn zero() -> __m256 {
            unsafe { _mm256_setzero_ps() }
        }
        #[inline(always)]
        unsafe fn splat(x: f32) -> __m256 {
            unsafe { _mm256_set1_ps(x) }
        }
        #[inline(always)]
        unsafe fn load(p: *const f32) -> __m256 {
            unsafe { _mm256_loadu_ps(p) }
        }
        #[inline(always)]
        unsafe fn store(p: *mut f32, v: __m256) {
            unsafe { _mm256_storeu_ps(p, v) }
        }
        #[inline(always)]
        unsafe fn load_first(p: *const f32, n: usize) -> __m256 {
            unsafe { _mm256_maskload_ps(p, mask8(n)) }
        }
        #[inline(always)]
        unsafe fn store_first(p: *mut f32, v: __m256, n: usize) {
            unsafe { _mm256_maskstore_ps(p, mask8(n), v) }
        }
        #[inline(always)]
        unsafe fn fmadd(a: __m256, b: __m256, c: __m256) -> __m256 {
            unsafe { _mm256_fmadd_ps(a, b, c) }
        }
        #[inline(always)]
        unsafe fn hsum(v: __m256) -> f32 {
            unsafe {
                let lo = _mm256_castps256_ps128(v);
                let hi = _mm256_extractf128_ps(v, 1);
                let s = _mm_add_ps(lo, hi);
                let s = _mm_add_ps(s, _mm_movehl_ps(s, s));
                let s = _mm_add_ss(s, _mm_shuffle_ps(s, s, 1));
                _mm_cvtss_f32(s)
            }
        }
    }

    impl Simd for Avx512 {
        const LANES: usize = 16;
        const NV_MAX: usize = 4;
        const MR: usize = 4;
        type V = __m512;
        #[inline(always)]
        unsafe fn zero() -> __m512 {
            unsafe { _mm512_setzero_ps() }
        }
        #[inline(always)]
        unsafe fn splat(x: f32) -> __m512 {
            unsafe { _mm512_set1_ps(x) }
        }
        #[inline(always)]
        unsafe fn load(p: *const f32) -> __m512 {
            unsafe { _mm512_loadu_ps(p) }
        }
        #[inline(always)]
        unsafe fn store(p: *mut f32, v: __m512) {
            unsafe { _mm512_storeu_ps(p, v) }
        }
        #[inline(always)]
        unsafe fn load_first(p: *const f32, n: usize) -> __m512 {
            unsafe { _mm512_maskz_loadu_ps(((1u32 << n) - 1) as __mmask16, p) }
        }
        #[inline(always)]
        unsafe fn store_first(p: *mut f32, v: __m512, n: usize) {
            unsafe { _mm512_mask_storeu_ps(p, ((1u32 << n) - 1) as __mmask16, v) }
        }
        #[inline(always)]
        unsafe fn fmadd(a: __m512, b: __m512, c: __m512) -> __m512 {
            unsafe { _mm512_fmadd_ps(a, b, c) }
        }
        #[inline(always)]
        unsafe fn hsum(v: __m512) -> f32 {
            unsafe { _mm512_reduce_add_ps(v) }
        }
    }
}
