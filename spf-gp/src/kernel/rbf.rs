//! The squared-exponential (RBF) kernel of the paper's eq. 3.

use serde::{Deserialize, Serialize};

use super::Kernel;
use crate::error::{Result, check_positive};

/// `k(a, b) = σ_f² · exp(-‖a − b‖² / (2 l²))` — the paper's eq. 3 with a signal variance σ_f²
/// (the paper writes σ_f² = 1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RbfKernel {
    /// Length scale `l`, metres.
    pub length_scale_m: f64,
    /// Signal variance `σ_f²`, m².
    pub signal_variance_m2: f64,
}

impl RbfKernel {
    /// A validated kernel.
    ///
    /// # Errors
    /// [`crate::GpError::InvalidParameter`] if either value is not finite and positive.
    pub fn new(length_scale_m: f64, signal_variance_m2: f64) -> Result<Self> {
        check_positive("length_scale_m", length_scale_m, "finite and > 0 m")?;
        check_positive(
            "signal_variance_m2",
            signal_variance_m2,
            "finite and > 0 m²",
        )?;
        Ok(RbfKernel {
            length_scale_m,
            signal_variance_m2,
        })
    }

    /// `-1 / (2 l²)`, the factor multiplying the squared distance in the exponent.
    #[inline]
    pub(crate) fn exponent_factor(&self) -> f64 {
        -0.5 / (self.length_scale_m * self.length_scale_m)
    }
}

impl Kernel for RbfKernel {
    #[inline]
    fn eval(&self, a: &[f64; 2], b: &[f64; 2]) -> f64 {
        let dx = a[0] - b[0];
        let dy = a[1] - b[1];
        self.signal_variance_m2 * ((dx * dx + dy * dy) * self.exponent_factor()).exp()
    }

    #[inline]
    fn prior_variance(&self, _x: &[f64; 2]) -> f64 {
        self.signal_variance_m2
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rbf_matches_closed_form() -> Result<()> {
        let k = RbfKernel::new(0.5, 2.0)?;
        // Distance 0.5 m = one length scale: 2 · exp(-1/2) (paper eq. 3 scaled by σ_f² = 2).
        let v = k.eval(&[0.0, 0.0], &[0.3, 0.4]);
        assert!((v - 2.0 * (-0.5f64).exp()).abs() < 1e-15);
        assert_eq!(k.eval(&[1.0, 2.0], &[1.0, 2.0]), 2.0);
        Ok(())
    }

    #[test]
    fn rejects_bad_values() {
        assert!(RbfKernel::new(0.0, 1.0).is_err());
        assert!(RbfKernel::new(1.0, f64::NAN).is_err());
        assert!(RbfKernel::new(-1.0, 1.0).is_err());
    }

    #[test]
    fn gram_is_symmetric_with_prior_on_diagonal() -> Result<()> {
        let k = RbfKernel::new(0.7, 0.3)?;
        let xs = [[0.0, 0.0], [0.2, 0.1], [1.0, -0.5]];
        let g = k.gram_matrix(&xs);
        for i in 0..3 {
            assert_eq!(g[(i, i)], 0.3);
            for j in 0..3 {
                assert_eq!(g[(i, j)], g[(j, i)]);
            }
        }
        let c = k.cross_covariance(&xs[..2], &xs);
        assert_eq!(c.shape(), (2, 3));
        assert_eq!(c[(1, 2)], g[(1, 2)]);
        Ok(())
    }
}
