//! NaN-free `min` / `max`, and index ↔ f64 conversions, for hot loops over values known not to be NaN (validated inputs, ray
//! parameters, heights): each is one `minsd` / `maxsd`, where `f64::min`'s NaN handling costs
//! several more instructions. If an argument is NaN the first one is returned.

/// `a.min(b)` for non-NaN inputs (returns `a` when the two are unordered).
#[inline(always)]
pub fn min(a: f64, b: f64) -> f64 {
    if b < a { b } else { a }
}

/// `a.max(b)` for non-NaN inputs (returns `a` when the two are unordered).
#[inline(always)]
pub fn max(a: f64, b: f64) -> f64 {
    if b > a { b } else { a }
}

/// `n as f64` for indices and counts below 2⁶³, through i64: one conversion instruction, where
/// `usize → f64` takes several on x86-64 without AVX-512.
#[inline(always)]
pub fn index_to_f64(n: usize) -> f64 {
    n as i64 as f64
}

/// `x as usize` for grid indices, `x` in [0, 2³²) (truncation toward zero; beyond, 2³² − 1,
/// and 0 for NaN or below 0), through u32: a clamp and one conversion instruction, where
/// `f64 → usize` takes several on x86-64 without AVX-512 and `f64 → i64` a conversion and four
/// instructions of saturation.
#[inline(always)]
pub fn f64_to_index(x: f64) -> usize {
    x as u32 as usize
}

#[cfg(test)]
mod tests {
    use super::{f64_to_index, index_to_f64, max, min};

    #[test]
    fn index_conversions_agree_with_the_plain_casts() {
        for n in [0usize, 1, 7, 1 << 20, (1 << 53) + 2] {
            assert_eq!(index_to_f64(n), n as f64);
        }
        for x in [0.0, 0.3, 1.0, 2.999, 1e6 + 0.5, 4_294_967_295.0] {
            assert_eq!(f64_to_index(x), x as usize);
        }
        // Saturating beyond the range, 0 for NaN and negatives.
        assert_eq!(f64_to_index(9.0e15), u32::MAX as usize);
        assert_eq!(f64_to_index(f64::NAN), 0);
        assert_eq!(f64_to_index(-3.0), 0);
    }

    #[test]
    fn agree_with_std_on_ordered_values() {
        let v = [-f64::INFINITY, -2.5, -0.0, 1e-300, 3.0, f64::INFINITY];
        for &a in &v {
            for &b in &v {
                assert_eq!(min(a, b), a.min(b), "min({a}, {b})");
                assert_eq!(max(a, b), a.max(b), "max({a}, {b})");
            }
        }
        assert!(min(f64::NAN, 1.0).is_nan() && max(f64::NAN, 1.0).is_nan());
        assert_eq!((min(1.0, f64::NAN), max(1.0, f64::NAN)), (1.0, 1.0));
    }
}
