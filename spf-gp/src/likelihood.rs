//! Log marginal likelihood of the RBF GP and its maximisation over the hyper-parameters.
//!
//! `log p(z | X, θ) = −½ yᵀ(K + σₙ²I)⁻¹y − ½ log|K + σₙ²I| − n/2 log 2π` with `y = z − mean(z)`
//! (Rasmussen & Williams eq. 2.30). The gradient with respect to the log hyper-parameters is
//! `½ tr((ααᵀ − K_y⁻¹) ∂K_y/∂θ)` (R&W eq. 5.9). Fitting minimises the negative sum of the
//! likelihoods of independent data sets (one per tile) with L-BFGS (argmin) in log space.

use argmin::core::{CostFunction, Executor, Gradient, State};
use argmin::solver::linesearch::MoreThuenteLineSearch;
use argmin::solver::quasinewton::LBFGS;
use nalgebra::DMatrix;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::config::GpConfig;
use crate::error::{GpError, Result, check_positive};
use crate::exact::check_training_data;
use crate::kernel::Kernel;
use crate::linalg;

/// Log marginal likelihood and its gradient with respect to
/// `(ln length_scale_m, ln signal_variance_m2, ln noise_variance_m2)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LogMarginalLikelihood {
    /// `log p(z | X, θ)` (nats).
    pub value: f64,
    /// `∂ value / ∂ (ln l, ln σ_f², ln σₙ²)`.
    pub gradient_log: [f64; 3],
}

/// Settings of the hyper-parameter search.
///
/// Bounds default to the 2022 reference kernel's length-scale bounds (reference notes A4:
/// [1e-2, 1e2] cells = [1e-3, 10] m at 0.1 m cells) and its `C` upper bound 1e3; the signal
/// variance's lower bound is 1e-6 m² (1 mm std) instead of the reference's 1e-3 m², because
/// height residuals inside a 1 m tile are often only centimetres (the 10-minute benchmark walk's
/// fit sat on 1e-3). The noise spans 1e-8 to 1 m² (1e-4 to 1 m std).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HyperFitConfig {
    /// L-BFGS iteration limit.
    pub max_iters: u64,
    /// Fit σₙ² as well (otherwise it stays at the configured value).
    pub fit_noise: bool,
    /// `[min, max]` length scale, metres.
    pub length_scale_bounds_m: [f64; 2],
    /// `[min, max]` signal variance, m².
    pub signal_variance_bounds_m2: [f64; 2],
    /// `[min, max]` noise variance, m².
    pub noise_variance_bounds_m2: [f64; 2],
    /// Per-tile fitting only: tiles with fewer occupied cells keep the configured
    /// hyper-parameters (the 2022 reference needed more than 10 contact cells per tile).
    pub min_cells_per_tile_fit: usize,
}

impl Default for HyperFitConfig {
    fn default() -> Self {
        HyperFitConfig {
            max_iters: 50,
            fit_noise: true,
            length_scale_bounds_m: [1e-3, 10.0],
            signal_variance_bounds_m2: [1e-6, 1e3],
            noise_variance_bounds_m2: [1e-8, 1.0],
            min_cells_per_tile_fit: 11,
        }
    }
}

impl HyperFitConfig {
    /// Check the bounds once.
    ///
    /// # Errors
    /// [`GpError::InvalidParameter`] for a non-positive or inverted bound.
    pub fn validate(&self) -> Result<()> {
        for (name, [lo, hi]) in [
            ("length_scale_bounds_m", self.length_scale_bounds_m),
            ("signal_variance_bounds_m2", self.signal_variance_bounds_m2),
            ("noise_variance_bounds_m2", self.noise_variance_bounds_m2),
        ] {
            check_positive(name, lo, "finite lower bound > 0")?;
            check_positive(name, hi, "finite upper bound > 0")?;
            if hi < lo {
                return Err(GpError::InvalidParameter {
                    name,
                    value: hi,
                    expected: "upper bound >= lower bound",
                });
            }
        }
        if self.max_iters == 0 {
            return Err(GpError::InvalidParameter {
                name: "max_iters",
                value: 0.0,
                expected: ">= 1",
            });
        }
        Ok(())
    }

    fn log_bounds(&self) -> [[f64; 2]; 3] {
        let ln = |[a, b]: [f64; 2]| [a.ln(), b.ln()];
        [
            ln(self.length_scale_bounds_m),
            ln(self.signal_variance_bounds_m2),
            ln(self.noise_variance_bounds_m2),
        ]
    }
}

/// Result of a hyper-parameter search.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HyperFit {
    /// The configuration with the fitted hyper-parameters (jitter settings unchanged).
    pub config: GpConfig,
    /// Summed log marginal likelihood at the fitted hyper-parameters.
    pub log_marginal_likelihood: f64,
    /// Summed log marginal likelihood at the starting hyper-parameters.
    pub initial_log_marginal_likelihood: f64,
    /// L-BFGS iterations performed.
    pub iterations: u64,
}

/// Log marginal likelihood of heights `z_m` at `xy_m` under the RBF GP of `cfg` (mean of `z_m`
/// subtracted first), with its gradient.
///
/// # Errors
/// As [`crate::ExactGp::fit`].
pub fn log_marginal_likelihood(
    xy_m: &[[f64; 2]],
    z_m: &[f64],
    cfg: &GpConfig,
) -> Result<LogMarginalLikelihood> {
    cfg.validate()?;
    check_training_data(xy_m, z_m)?;
    let n = xy_m.len();
    let kernel = cfg.kernel()?;
    let mean = z_m.iter().sum::<f64>() / n as f64;
    let k_f = kernel.gram_matrix(xy_m);
    let (l, _) = linalg::cholesky_with_jitter(
        &k_f,
        cfg.noise_variance_m2,
        cfg.jitter_m2,
        cfg.max_jitter_m2,
    )?;
    let y = DMatrix::from_iterator(n, 1, z_m.iter().map(|z| z - mean));
    let mut alpha = y.clone();
    linalg::cholesky_solve_in_place(&l, &mut alpha);
    let log_det_half: f64 = (0..n).map(|i| l[(i, i)].ln()).sum();
    let value =
        -0.5 * y.dot(&alpha) - log_det_half - 0.5 * n as f64 * (2.0 * std::f64::consts::PI).ln();

    let mut k_inv = DMatrix::identity(n, n);
    linalg::cholesky_solve_in_place(&l, &mut k_inv);
    let inv_l2 = 1.0 / (cfg.length_scale_m * cfg.length_scale_m);
    let (mut g_l, mut g_s, mut trace_w) = (0.0, 0.0, 0.0);
    for j in 0..n {
        for i in 0..n {
            let w = alpha[i] * alpha[j] - k_inv[(i, j)];
            let dx = xy_m[i][0] - xy_m[j][0];
            let dy = xy_m[i][1] - xy_m[j][1];
            g_l += w * k_f[(i, j)] * (dx * dx + dy * dy) * inv_l2;
            g_s += w * k_f[(i, j)];
            if i == j {
                trace_w += w;
            }
        }
    }
    Ok(LogMarginalLikelihood {
        value,
        gradient_log: [0.5 * g_l, 0.5 * g_s, 0.5 * cfg.noise_variance_m2 * trace_w],
    })
}

/// Maximise the summed log marginal likelihood of independent data sets (e.g. one per tile) over
/// the RBF hyper-parameters, starting from `start`.
///
/// # Errors
/// [`GpError::InvalidParameter`] for bad settings (including `start.noise_variance_m2 == 0` when
/// the noise is fitted), [`GpError::TooFewPoints`] when no set has data, and
/// [`GpError::OptimisationFailed`] when the optimiser fails.
pub fn fit_hyperparameters(
    sets: &[(Vec<[f64; 2]>, Vec<f64>)],
    start: &GpConfig,
    fit: &HyperFitConfig,
) -> Result<HyperFit> {
    start.validate()?;
    fit.validate()?;
    if fit.fit_noise {
        check_positive(
            "noise_variance_m2",
            start.noise_variance_m2,
            "> 0 m² when the noise is fitted",
        )?;
    }
    let sets: Vec<&(Vec<[f64; 2]>, Vec<f64>)> = sets.iter().filter(|s| !s.0.is_empty()).collect();
    if sets.is_empty() {
        return Err(GpError::TooFewPoints { min: 1, got: 0 });
    }
    for (xy, z) in &sets {
        if xy.len() != z.len() {
            return Err(GpError::LengthMismatch {
                inputs: xy.len(),
                targets: z.len(),
            });
        }
    }
    let problem = Problem {
        sets,
        start: *start,
        fit: *fit,
        bounds: fit.log_bounds(),
    };
    let mut theta0 = vec![start.length_scale_m.ln(), start.signal_variance_m2.ln()];
    if fit.fit_noise {
        theta0.push(start.noise_variance_m2.ln());
    }
    let initial = problem.total(&problem.clamped(&theta0))?.value;
    let solver = LBFGS::new(MoreThuenteLineSearch::new(), 7)
        .with_tolerance_grad(1e-6)
        .and_then(|s| s.with_tolerance_cost(1e-9))
        .map_err(|e| GpError::OptimisationFailed {
            iterations: 0,
            reason: e.to_string(),
        })?;
    let res = Executor::new(problem.clone(), solver)
        .configure(|s| s.param(theta0.clone()).max_iters(fit.max_iters))
        .run()
        .map_err(|e| GpError::OptimisationFailed {
            iterations: 0,
            reason: e.to_string(),
        })?;
    let state = res.state();
    let iterations = state.get_iter();
    let best = state
        .get_best_param()
        .cloned()
        .ok_or_else(|| GpError::OptimisationFailed {
            iterations,
            reason: "no parameter evaluated".into(),
        })?;
    let best = problem.clamped(&best);
    let config = problem.config(&best);
    let value = problem.total(&best)?.value;
    if !value.is_finite() {
        return Err(GpError::OptimisationFailed {
            iterations,
            reason: format!("log marginal likelihood {value} at the optimum"),
        });
    }
    // L-BFGS keeps the best point it saw; the start is always a candidate too.
    let (config, value) = if value >= initial {
        (config, value)
    } else {
        (problem.config(&problem.clamped(&theta0)), initial)
    };
    Ok(HyperFit {
        config,
        log_marginal_likelihood: value,
        initial_log_marginal_likelihood: initial,
        iterations,
    })
}

/// Negative summed log marginal likelihood in log space, with a quadratic wall outside the bounds
/// (the likelihood itself is evaluated at the clamped point so it stays finite).
#[derive(Clone)]
struct Problem<'a> {
    sets: Vec<&'a (Vec<[f64; 2]>, Vec<f64>)>,
    start: GpConfig,
    fit: HyperFitConfig,
    bounds: [[f64; 2]; 3],
}

const WALL: f64 = 1e3;

impl Problem<'_> {
    fn clamped(&self, theta: &[f64]) -> Vec<f64> {
        theta
            .iter()
            .zip(&self.bounds)
            .map(|(t, [lo, hi])| t.clamp(*lo, *hi))
            .collect()
    }

    fn config(&self, theta: &[f64]) -> GpConfig {
        GpConfig {
            length_scale_m: theta[0].exp(),
            signal_variance_m2: theta[1].exp(),
            noise_variance_m2: if self.fit.fit_noise {
                theta[2].exp()
            } else {
                self.start.noise_variance_m2
            },
            ..self.start
        }
    }

    /// Summed likelihood at a clamped `theta`; sets evaluated in parallel, summed in order.
    fn total(&self, theta: &[f64]) -> Result<LogMarginalLikelihood> {
        let cfg = self.config(theta);
        let parts: Vec<Result<LogMarginalLikelihood>> = self
            .sets
            .par_iter()
            .map(|(xy, z)| log_marginal_likelihood(xy, z, &cfg))
            .collect();
        let mut total = LogMarginalLikelihood {
            value: 0.0,
            gradient_log: [0.0; 3],
        };
        for p in parts {
            let p = p?;
            total.value += p.value;
            for (t, g) in total.gradient_log.iter_mut().zip(p.gradient_log) {
                *t += g;
            }
        }
        Ok(total)
    }

    fn wall(&self, theta: &[f64]) -> (f64, Vec<f64>) {
        let c = self.clamped(theta);
        let cost = theta
            .iter()
            .zip(&c)
            .map(|(t, c)| WALL * (t - c) * (t - c))
            .sum();
        let grad = theta
            .iter()
            .zip(&c)
            .map(|(t, c)| 2.0 * WALL * (t - c))
            .collect();
        (cost, grad)
    }
}

fn to_argmin(e: GpError) -> argmin::core::Error {
    argmin::core::Error::msg(e.to_string())
}

impl CostFunction for Problem<'_> {
    type Param = Vec<f64>;
    type Output = f64;

    fn cost(&self, theta: &Self::Param) -> std::result::Result<f64, argmin::core::Error> {
        let lml = self.total(&self.clamped(theta)).map_err(to_argmin)?;
        Ok(-lml.value + self.wall(theta).0)
    }
}

impl Gradient for Problem<'_> {
    type Param = Vec<f64>;
    type Gradient = Vec<f64>;

    fn gradient(&self, theta: &Self::Param) -> std::result::Result<Vec<f64>, argmin::core::Error> {
        let c = self.clamped(theta);
        let lml = self.total(&c).map_err(to_argmin)?;
        let (_, wall) = self.wall(theta);
        Ok((0..theta.len())
            .map(|i| {
                // Inside the box the likelihood's own slope; outside, only the wall pushes back.
                let inside = (theta[i] - c[i]).abs() == 0.0;
                let g = if inside { -lml.gradient_log[i] } else { 0.0 };
                g + wall[i]
            })
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn data() -> (Vec<[f64; 2]>, Vec<f64>) {
        // A smooth surface z = 0.2 sin(1.5 x) + 0.1 cos(2 y) sampled on a jittered 6 × 6 grid.
        let mut xy = Vec::new();
        let mut z = Vec::new();
        for i in 0..6 {
            for j in 0..6 {
                let x = 0.2 * i as f64 + 0.013 * ((i * 7 + j * 3) % 5) as f64;
                let y = 0.2 * j as f64 + 0.011 * ((i * 2 + j * 5) % 7) as f64;
                xy.push([x, y]);
                z.push(0.2 * (1.5 * x).sin() + 0.1 * (2.0 * y).cos());
            }
        }
        (xy, z)
    }

    #[test]
    fn gradient_matches_finite_differences() -> Result<()> {
        let (xy, z) = data();
        let base = GpConfig {
            length_scale_m: 0.4,
            signal_variance_m2: 0.05,
            noise_variance_m2: 1e-3,
            ..GpConfig::default()
        };
        let g = log_marginal_likelihood(&xy, &z, &base)?.gradient_log;
        let h = 1e-5;
        for k in 0..3 {
            let at = |d: f64| {
                let mut c = base;
                match k {
                    0 => c.length_scale_m *= d.exp(),
                    1 => c.signal_variance_m2 *= d.exp(),
                    _ => c.noise_variance_m2 *= d.exp(),
                }
                log_marginal_likelihood(&xy, &z, &c).map(|l| l.value)
            };
            // Central difference in log space: (f(θ+h) − f(θ−h)) / 2h.
            let fd = (at(h)? - at(-h)?) / (2.0 * h);
            assert!(
                (fd - g[k]).abs() <= 1e-5 * (1.0 + fd.abs()),
                "param {k}: analytic {} vs numeric {fd}",
                g[k]
            );
        }
        Ok(())
    }

    #[test]
    fn fitting_increases_the_likelihood_and_stops_at_a_stationary_point() -> Result<()> {
        let (xy, z) = data();
        let start = GpConfig {
            length_scale_m: 0.1,
            signal_variance_m2: 1.0,
            noise_variance_m2: 1e-2,
            ..GpConfig::default()
        };
        let fit = fit_hyperparameters(
            &[(xy.clone(), z.clone())],
            &start,
            &HyperFitConfig::default(),
        )?;
        assert!(fit.log_marginal_likelihood > fit.initial_log_marginal_likelihood + 1.0);
        let at_opt = log_marginal_likelihood(&xy, &z, &fit.config)?;
        assert!((at_opt.value - fit.log_marginal_likelihood).abs() < 1e-9);
        // A smooth noiseless surface: the fitted length scale is longer than the 0.1 m start.
        assert!(fit.config.length_scale_m > 0.3, "{:?}", fit.config);
        // Interior optimum of l and σ_f²: their slopes vanish (noise may sit on its lower bound).
        let [gl, gs, _] = at_opt.gradient_log;
        assert!(
            gl.abs() < 1e-2 && gs.abs() < 1e-2,
            "{:?}",
            at_opt.gradient_log
        );
        Ok(())
    }

    #[test]
    fn summing_two_copies_doubles_the_likelihood() -> Result<()> {
        let (xy, z) = data();
        let cfg = GpConfig::default();
        let one = log_marginal_likelihood(&xy, &z, &cfg)?;
        let set = (xy, z);
        let p = Problem {
            sets: vec![&set, &set],
            start: cfg,
            fit: HyperFitConfig::default(),
            bounds: HyperFitConfig::default().log_bounds(),
        };
        let theta = [
            cfg.length_scale_m.ln(),
            cfg.signal_variance_m2.ln(),
            cfg.noise_variance_m2.ln(),
        ];
        let two = p.total(&theta)?;
        assert!((two.value - 2.0 * one.value).abs() < 1e-9 * one.value.abs());
        Ok(())
    }
}
