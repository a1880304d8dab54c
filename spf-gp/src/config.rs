//! Hyper-parameters and numerical safeguards of one exact GP.

use serde::{Deserialize, Serialize};

use crate::error::{GpError, Result, check_non_negative, check_positive};
use crate::kernel::RbfKernel;

/// Hyper-parameters of one exact GP with the RBF kernel (paper eqs. 1–3), plus the diagonal
/// jitter used to keep the Cholesky factorisation alive.
///
/// Defaults, and where they come from:
/// - `length_scale_m = 0.5`: the 2022 reference kernel's initial length scale (5 cells of 0.1 m,
///   reference notes A4). The paper's printed `l = 1e-5` is in *cell units* and disables all
///   spatial correlation (notes A4, quirk G1); it lives in [`crate::TiledGpConfig::reference_compat`].
/// - `signal_variance_m2 = 1.0`: the paper's eq. 3 has no amplitude, i.e. σ_f² = 1 (also the
///   2022 reference's `ConstantKernel(1.0)` start value).
/// - `noise_variance_m2 = 2.25e-4`: σₙ = 0.015 m, the paper's foothold height threshold `r_t`
///   (section IV-A): a foothold height is a local minimum known to within about `r_t`.
/// - `jitter_m2 = 1e-10`: scikit-learn's default `alpha`, the reference's only noise term.
/// - `max_jitter_m2 = 1e-6`: at most 1 mm std of extra regularisation before giving up.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GpConfig {
    /// RBF length scale `l`, metres.
    pub length_scale_m: f64,
    /// RBF signal variance σ_f², m² (prior variance of the height residual).
    pub signal_variance_m2: f64,
    /// Observation noise variance σₙ², m². It enters the training covariance and the predictive
    /// variance `v*` of eq. 2.
    pub noise_variance_m2: f64,
    /// First diagonal jitter added to the *training* covariance only (scikit-learn's `alpha`), m².
    pub jitter_m2: f64,
    /// Largest jitter tried (multiplying by 10 from `jitter_m2`) before
    /// [`GpError::NotPositiveDefinite`], m².
    pub max_jitter_m2: f64,
}

impl Default for GpConfig {
    fn default() -> Self {
        GpConfig {
            length_scale_m: 0.5,
            signal_variance_m2: 1.0,
            noise_variance_m2: 0.015 * 0.015,
            jitter_m2: 1e-10,
            max_jitter_m2: 1e-6,
        }
    }
}

impl GpConfig {
    /// Check every field's range once.
    ///
    /// # Errors
    /// [`GpError::InvalidParameter`] naming the first bad field.
    pub fn validate(&self) -> Result<()> {
        check_positive("length_scale_m", self.length_scale_m, "finite and > 0 m")?;
        check_positive(
            "signal_variance_m2",
            self.signal_variance_m2,
            "finite and > 0 m²",
        )?;
        check_non_negative(
            "noise_variance_m2",
            self.noise_variance_m2,
            "finite and >= 0 m²",
        )?;
        check_non_negative("jitter_m2", self.jitter_m2, "finite and >= 0 m²")?;
        check_non_negative("max_jitter_m2", self.max_jitter_m2, "finite and >= 0 m²")?;
        if self.max_jitter_m2 < self.jitter_m2 {
            return Err(GpError::InvalidParameter {
                name: "max_jitter_m2",
                value: self.max_jitter_m2,
                expected: ">= jitter_m2",
            });
        }
        Ok(())
    }

    /// The RBF kernel these hyper-parameters describe.
    ///
    /// # Errors
    /// [`GpError::InvalidParameter`] if the length scale or signal variance is not positive.
    pub fn kernel(&self) -> Result<RbfKernel> {
        RbfKernel::new(self.length_scale_m, self.signal_variance_m2)
    }
}
