//! NaN-free `min` / `max` for hot loops over values known not to be NaN (validated inputs, ray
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

#[cfg(test)]
mod tests {
    use super::{max, min};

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
