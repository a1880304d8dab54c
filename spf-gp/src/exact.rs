//! Exact GP regression (paper eqs. 1–2): fit once by Cholesky, predict mean and variance.

use nalgebra::{DMatrix, DVector};

use crate::config::GpConfig;
use crate::error::{GpError, Result};
use crate::kernel::{Kernel, RbfKernel};
use crate::linalg;

/// Posterior at a batch of query positions.
#[derive(Debug, Clone, PartialEq)]
pub struct Prediction {
    /// Posterior mean height `μ*` (training mean added back), metres.
    pub mean_m: Vec<f64>,
    /// Predictive variance `v* = k* + σₙ² − kᵀ(K + σₙ²I)⁻¹k` (paper eq. 2), m².
    pub variance_m2: Vec<f64>,
    /// Variance of the latent surface `f` (eq. 2 without the `σₙ²` term), m².
    pub latent_variance_m2: Vec<f64>,
}

/// A fitted exact GP: `z = μ + f(x, y) + ε`, `f ~ GP(0, k)`, `ε ~ N(0, σₙ²)`, with `μ` the mean
/// of the training heights (paper eq. 1).
///
/// Fitting costs O(n³) time and O(n²) memory in the number of training points.
#[derive(Debug, Clone)]
pub struct ExactGp<K: Kernel = RbfKernel> {
    kernel: K,
    noise_variance_m2: f64,
    train_xy_m: Vec<[f64; 2]>,
    mean_m: f64,
    /// Lower Cholesky factor of `K + (σₙ² + jitter) I`.
    chol_lower: DMatrix<f64>,
    /// `(K + σₙ² I)⁻¹ (z − μ)`.
    weights: DVector<f64>,
    jitter_m2: f64,
}

impl ExactGp<RbfKernel> {
    /// Fit the RBF GP described by `cfg` to heights `z_m` at positions `xy_m` (metres, one frame).
    ///
    /// # Errors
    /// [`GpError::InvalidParameter`] for a bad `cfg`, [`GpError::LengthMismatch`],
    /// [`GpError::TooFewPoints`] (no data), [`GpError::NonFinite`], and
    /// [`GpError::NotPositiveDefinite`] when even `cfg.max_jitter_m2` does not rescue the
    /// factorisation.
    pub fn fit(xy_m: &[[f64; 2]], z_m: &[f64], cfg: &GpConfig) -> Result<Self> {
        cfg.validate()?;
        Self::fit_with_kernel(
            xy_m,
            z_m,
            cfg.kernel()?,
            cfg.noise_variance_m2,
            cfg.jitter_m2,
            cfg.max_jitter_m2,
        )
    }
}

impl<K: Kernel> ExactGp<K> {
    /// Fit with any kernel; noise and jitter as in [`GpConfig`] (m²).
    ///
    /// # Errors
    /// As [`ExactGp::fit`].
    pub fn fit_with_kernel(
        xy_m: &[[f64; 2]],
        z_m: &[f64],
        kernel: K,
        noise_variance_m2: f64,
        jitter_m2: f64,
        max_jitter_m2: f64,
    ) -> Result<Self> {
        check_training_data(xy_m, z_m)?;
        let mean_m = z_m.iter().sum::<f64>() / z_m.len() as f64;
        let gram = kernel.gram_matrix(xy_m);
        let (chol_lower, jitter_m2) =
            linalg::cholesky_with_jitter(&gram, noise_variance_m2, jitter_m2, max_jitter_m2)?;
        let mut w = DMatrix::from_iterator(z_m.len(), 1, z_m.iter().map(|z| z - mean_m));
        linalg::cholesky_solve_in_place(&chol_lower, &mut w);
        Ok(ExactGp {
            kernel,
            noise_variance_m2,
            train_xy_m: xy_m.to_vec(),
            mean_m,
            chol_lower,
            weights: w.column(0).into_owned(),
            jitter_m2,
        })
    }

    /// Posterior mean and variances at `query_xy_m` (metres, the training frame).
    ///
    /// Variances are clamped at 0 against round-off (as scikit-learn does).
    ///
    /// # Errors
    /// [`GpError::NonFinite`] for a NaN/infinite query position.
    pub fn predict(&self, query_xy_m: &[[f64; 2]]) -> Result<Prediction> {
        check_finite_xy("query", query_xy_m)?;
        let m = query_xy_m.len();
        // k(X, X*): n × m.
        let mut v = self.kernel.cross_covariance(&self.train_xy_m, query_xy_m);
        let mean_m: Vec<f64> = (0..m)
            .map(|j| self.mean_m + v.column(j).dot(&self.weights))
            .collect();
        // V = L⁻¹ k(X, X*); kᵀ(K + σₙ²I)⁻¹k = column sums of V².
        linalg::solve_lower_in_place(&self.chol_lower, &mut v);
        let latent_variance_m2: Vec<f64> = query_xy_m
            .iter()
            .enumerate()
            .map(|(j, q)| (self.kernel.prior_variance(q) - v.column(j).norm_squared()).max(0.0))
            .collect();
        let variance_m2 = latent_variance_m2
            .iter()
            .map(|v| v + self.noise_variance_m2)
            .collect();
        Ok(Prediction {
            mean_m,
            variance_m2,
            latent_variance_m2,
        })
    }

    /// The kernel.
    pub fn kernel(&self) -> &K {
        &self.kernel
    }

    /// Mean of the training heights `μ`, metres (subtracted before fitting, added back).
    pub fn mean_m(&self) -> f64 {
        self.mean_m
    }

    /// Lower Cholesky factor `L` of `K + (σₙ² + jitter) I`.
    pub fn cholesky_lower(&self) -> &DMatrix<f64> {
        &self.chol_lower
    }

    /// Diagonal jitter that made the factorisation succeed, m².
    pub fn jitter_m2(&self) -> f64 {
        self.jitter_m2
    }

    /// Number of training points.
    pub fn len(&self) -> usize {
        self.train_xy_m.len()
    }

    /// Always `false`: a fitted GP has at least one training point.
    pub fn is_empty(&self) -> bool {
        self.train_xy_m.is_empty()
    }
}

/// Training inputs and heights: same length, at least one, all finite.
pub(crate) fn check_training_data(xy_m: &[[f64; 2]], z_m: &[f64]) -> Result<()> {
    if xy_m.len() != z_m.len() {
        return Err(GpError::LengthMismatch {
            inputs: xy_m.len(),
            targets: z_m.len(),
        });
    }
    if xy_m.is_empty() {
        return Err(GpError::TooFewPoints { min: 1, got: 0 });
    }
    check_finite_xy("training input", xy_m)?;
    if let Some((index, &value)) = z_m.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(GpError::NonFinite {
            what: "training height",
            index,
            value,
        });
    }
    Ok(())
}

pub(crate) fn check_finite_xy(what: &'static str, xy: &[[f64; 2]]) -> Result<()> {
    for (index, p) in xy.iter().enumerate() {
        if let Some(&value) = p.iter().find(|v| !v.is_finite()) {
            return Err(GpError::NonFinite { what, index, value });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn cfg(l: f64, s: f64, n: f64) -> GpConfig {
        GpConfig {
            length_scale_m: l,
            signal_variance_m2: s,
            noise_variance_m2: n,
            ..GpConfig::default()
        }
    }

    #[test]
    fn single_point_posterior_by_hand() -> Result<()> {
        // One point: μ = z, weights = 0, v*(x) = s + n − s²e²/(s + n + jitter) with
        // e = exp(−d²/2l²) (eq. 2 with n = 1).
        let (s, n, l) = (0.5, 0.01, 0.4);
        let gp = ExactGp::fit(&[[1.0, 2.0]], &[0.3], &cfg(l, s, n))?;
        let q = [[1.0, 2.0], [1.3, 2.4]];
        let p = gp.predict(&q)?;
        assert!((p.mean_m[0] - 0.3).abs() < 1e-15 && (p.mean_m[1] - 0.3).abs() < 1e-15);
        let e = (-(0.25) / (2.0 * l * l)).exp();
        let expected = s + n - s * s * e * e / (s + n + 1e-10);
        assert!((p.variance_m2[1] - expected).abs() < 1e-12);
        assert!((p.variance_m2[1] - p.latent_variance_m2[1] - n).abs() < 1e-15);
        Ok(())
    }

    #[test]
    fn two_points_interpolate_by_hand() -> Result<()> {
        // Two points, no noise: mean at a training input reproduces its height (up to jitter).
        let c = GpConfig {
            noise_variance_m2: 0.0,
            ..cfg(0.5, 1.0, 0.0)
        };
        let gp = ExactGp::fit(&[[0.0, 0.0], [0.3, 0.0]], &[0.1, 0.2], &c)?;
        let p = gp.predict(&[[0.0, 0.0], [0.3, 0.0]])?;
        assert!((p.mean_m[0] - 0.1).abs() < 1e-8, "{}", p.mean_m[0]);
        assert!((p.mean_m[1] - 0.2).abs() < 1e-8);
        assert!(p.variance_m2[0] < 1e-8);
        Ok(())
    }

    #[test]
    fn bad_inputs_are_typed_errors() {
        let c = GpConfig::default();
        assert!(matches!(
            ExactGp::fit(&[[0.0, 0.0]], &[1.0, 2.0], &c),
            Err(GpError::LengthMismatch {
                inputs: 1,
                targets: 2
            })
        ));
        assert!(matches!(
            ExactGp::fit(&[], &[], &c),
            Err(GpError::TooFewPoints { .. })
        ));
        assert!(matches!(
            ExactGp::fit(&[[0.0, f64::NAN]], &[1.0], &c),
            Err(GpError::NonFinite { index: 0, .. })
        ));
        assert!(matches!(
            ExactGp::fit(&[[0.0, 0.0]], &[f64::INFINITY], &c),
            Err(GpError::NonFinite { .. })
        ));
        let bad = GpConfig {
            length_scale_m: -1.0,
            ..c
        };
        assert!(matches!(
            ExactGp::fit(&[[0.0, 0.0]], &[1.0], &bad),
            Err(GpError::InvalidParameter {
                name: "length_scale_m",
                ..
            })
        ));
    }

    #[test]
    fn duplicate_inputs_without_noise_need_jitter_or_fail() {
        // Two identical inputs with zero noise: K is singular; jitter 1e-10 rescues it.
        let c = GpConfig {
            noise_variance_m2: 0.0,
            jitter_m2: 0.0,
            max_jitter_m2: 0.0,
            ..GpConfig::default()
        };
        let r = ExactGp::fit(&[[0.0, 0.0], [0.0, 0.0]], &[1.0, 1.0], &c);
        assert!(
            matches!(r, Err(GpError::NotPositiveDefinite { n: 2, jitter }) if jitter == 0.0),
            "{r:?}"
        );
        let c = GpConfig {
            max_jitter_m2: 1e-8,
            ..c
        };
        let gp = ExactGp::fit(&[[0.0, 0.0], [0.0, 0.0]], &[1.0, 1.0], &c).expect("jitter");
        assert!(gp.jitter_m2() > 0.0);
    }

    fn points() -> impl Strategy<Value = Vec<([f64; 2], f64)>> {
        prop::collection::vec(((-2.0..2.0f64, -2.0..2.0f64), -1.0..1.0f64), 1..25)
            .prop_map(|v| v.into_iter().map(|((x, y), z)| ([x, y], z)).collect())
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

        /// Posterior variance never exceeds the prior: conditioning on data cannot add
        /// uncertainty (Rasmussen & Williams eq. 2.26: the subtracted term is a quadratic form of
        /// a positive-definite matrix).
        #[test]
        fn posterior_variance_le_prior(
            pts in points(),
            queries in prop::collection::vec((-3.0..3.0f64, -3.0..3.0f64), 1..20),
            l in 0.05..2.0f64, s in 0.01..2.0f64, n in 1e-4..0.1f64,
        ) {
            let xy: Vec<[f64; 2]> = pts.iter().map(|p| p.0).collect();
            let z: Vec<f64> = pts.iter().map(|p| p.1).collect();
            let gp = ExactGp::fit(&xy, &z, &cfg(l, s, n)).expect("noise keeps K positive definite");
            let q: Vec<[f64; 2]> = queries.iter().map(|&(x, y)| [x, y]).collect();
            let p = gp.predict(&q).expect("finite queries");
            for (lat, tot) in p.latent_variance_m2.iter().zip(&p.variance_m2) {
                prop_assert!(*lat >= 0.0);
                prop_assert!(*lat <= s * (1.0 + 1e-12));
                prop_assert!(*tot <= s + n + 1e-12);
            }
        }

        /// The stored factor reproduces the regularised Gram matrix: K + σₙ²I ≈ L·Lᵀ.
        #[test]
        fn gram_equals_l_lt(pts in points(), l in 0.05..2.0f64, s in 0.01..2.0f64, n in 1e-4..0.1f64) {
            let xy: Vec<[f64; 2]> = pts.iter().map(|p| p.0).collect();
            let z: Vec<f64> = pts.iter().map(|p| p.1).collect();
            let gp = ExactGp::fit(&xy, &z, &cfg(l, s, n)).expect("positive definite");
            let mut k = gp.kernel().gram_matrix(&xy);
            for i in 0..xy.len() {
                k[(i, i)] += n + gp.jitter_m2();
            }
            let lower = gp.cholesky_lower();
            let llt = lower * lower.transpose();
            let err = (&k - &llt).abs().max();
            prop_assert!(err <= 1e-12 * (s + n), "max |K − LLᵀ| = {err}");
            for j in 1..xy.len() {
                for i in 0..j {
                    prop_assert_eq!(lower[(i, j)], 0.0);
                }
            }
        }
    }
}
