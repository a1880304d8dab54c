//! Covariance functions behind the [`Kernel`] trait.
//!
//! A kernel implements one method, [`Kernel::eval`]; the Gram and cross-covariance matrices the
//! GP needs are derived from it. Inputs are `(x, y)` positions in metres (any fixed planar frame,
//! usually `odom`); outputs are covariances in m².

use nalgebra::DMatrix;

mod grid_rbf;
mod rbf;

pub(crate) use grid_rbf::GridRbf;

pub use rbf::RbfKernel;

/// A stationary or non-stationary covariance function `k(a, b)` on planar positions.
pub trait Kernel {
    /// Covariance between positions `a` and `b` (metres), m².
    fn eval(&self, a: &[f64; 2], b: &[f64; 2]) -> f64;

    /// Prior variance `k(x, x)` at `x`, m².
    fn prior_variance(&self, x: &[f64; 2]) -> f64 {
        self.eval(x, x)
    }

    /// Gram matrix `K[i, j] = k(xs[i], xs[j])` (n × n, symmetric).
    fn gram_matrix(&self, xs: &[[f64; 2]]) -> DMatrix<f64> {
        let n = xs.len();
        let mut k = DMatrix::zeros(n, n);
        for j in 0..n {
            for i in j..n {
                let v = self.eval(&xs[i], &xs[j]);
                k[(i, j)] = v;
                k[(j, i)] = v;
            }
        }
        k
    }

    /// Cross-covariance `K[i, j] = k(xs[i], ys[j])` (`xs.len()` × `ys.len()`).
    fn cross_covariance(&self, xs: &[[f64; 2]], ys: &[[f64; 2]]) -> DMatrix<f64> {
        DMatrix::from_fn(xs.len(), ys.len(), |i, j| self.eval(&xs[i], &ys[j]))
    }
}

/// A shared reference to a kernel is a kernel (lets many GPs borrow one tabulated kernel).
impl<K: Kernel + ?Sized> Kernel for &K {
    #[inline]
    fn eval(&self, a: &[f64; 2], b: &[f64; 2]) -> f64 {
        (**self).eval(a, b)
    }

    #[inline]
    fn prior_variance(&self, x: &[f64; 2]) -> f64 {
        (**self).prior_variance(x)
    }

    fn gram_matrix(&self, xs: &[[f64; 2]]) -> DMatrix<f64> {
        (**self).gram_matrix(xs)
    }

    fn cross_covariance(&self, xs: &[[f64; 2]], ys: &[[f64; 2]]) -> DMatrix<f64> {
        (**self).cross_covariance(xs, ys)
    }
}
