//! Dense Cholesky factorisation and triangular solves through faer, on nalgebra buffers.
//!
//! Everything runs with `Par::Seq`: the GP matrices of one tile are small, and the tiles are
//! already spread over threads by rayon.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::{self, LltRegularization};
use faer::linalg::triangular_solve;
use faer::{MatMut, MatRef, Par};
use nalgebra::DMatrix;

use crate::error::{GpError, Result};

/// The lower Cholesky factor `L` of `a + (noise + jitter) I`, with jitter escalated by factors of
/// 10 from `jitter_m2` (or from `1e-12 · mean diagonal` when `jitter_m2 == 0`) up to
/// `max_jitter_m2`. Returns `(L, jitter used)`.
pub(crate) fn cholesky_with_jitter(
    a: &DMatrix<f64>,
    noise_m2: f64,
    jitter_m2: f64,
    max_jitter_m2: f64,
) -> Result<(DMatrix<f64>, f64)> {
    let n = a.nrows();
    let mut jitter = jitter_m2;
    let mean_diag = if n == 0 { 1.0 } else { a.trace() / n as f64 };
    loop {
        let mut l = a.clone();
        for i in 0..n {
            l[(i, i)] += noise_m2 + jitter;
        }
        if cholesky_in_place(&mut l) {
            return Ok((l, jitter));
        }
        let next = if jitter == 0.0 {
            1e-12 * mean_diag.max(f64::MIN_POSITIVE)
        } else {
            jitter * 10.0
        };
        if next > max_jitter_m2 {
            return Err(GpError::NotPositiveDefinite { n, jitter });
        }
        jitter = next;
    }
}

/// Overwrite the symmetric matrix with its lower Cholesky factor (upper part zeroed).
/// `false` if a pivot is not positive (or not finite).
pub(crate) fn cholesky_in_place(a: &mut DMatrix<f64>) -> bool {
    let n = a.nrows();
    debug_assert_eq!(n, a.ncols());
    if a.iter().any(|v| !v.is_finite()) {
        return false;
    }
    let mut mem = MemBuffer::new(factor::cholesky_in_place_scratch::<f64>(
        n,
        Par::Seq,
        Default::default(),
    ));
    let stack = MemStack::new(&mut mem);
    let view = MatMut::from_column_major_slice_mut(a.as_mut_slice(), n, n);
    let ok = factor::cholesky_in_place(
        view,
        LltRegularization::default(),
        Par::Seq,
        stack,
        Default::default(),
    )
    .is_ok();
    if !ok {
        return false;
    }
    for j in 1..n {
        for i in 0..j {
            a[(i, j)] = 0.0;
        }
    }
    (0..n).all(|i| a[(i, i)].is_finite() && a[(i, i)] > 0.0)
}

/// Solve `L X = B` in place (`L` lower triangular n × n, `B` n × m).
pub(crate) fn solve_lower_in_place(l: &DMatrix<f64>, b: &mut DMatrix<f64>) {
    let n = l.nrows();
    let m = b.ncols();
    let lv = MatRef::from_column_major_slice(l.as_slice(), n, n);
    let bv = MatMut::from_column_major_slice_mut(b.as_mut_slice(), n, m);
    triangular_solve::solve_lower_triangular_in_place(lv, bv, Par::Seq);
}

/// Solve `Lᵀ X = B` in place.
pub(crate) fn solve_lower_transpose_in_place(l: &DMatrix<f64>, b: &mut DMatrix<f64>) {
    let n = l.nrows();
    let m = b.ncols();
    let lv = MatRef::from_column_major_slice(l.as_slice(), n, n);
    let bv = MatMut::from_column_major_slice_mut(b.as_mut_slice(), n, m);
    triangular_solve::solve_upper_triangular_in_place(lv.transpose(), bv, Par::Seq);
}

/// Solve `(L Lᵀ) X = B` in place.
pub(crate) fn cholesky_solve_in_place(l: &DMatrix<f64>, b: &mut DMatrix<f64>) {
    solve_lower_in_place(l, b);
    solve_lower_transpose_in_place(l, b);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn factor_of_known_matrix() {
        // [[4, 2], [2, 3]] = L Lᵀ with L = [[2, 0], [1, √2]] (by hand).
        let a = DMatrix::from_row_slice(2, 2, &[4.0, 2.0, 2.0, 3.0]);
        let (l, jitter) = cholesky_with_jitter(&a, 0.0, 0.0, 0.0).expect("spd");
        assert_eq!(jitter, 0.0);
        assert!((l[(0, 0)] - 2.0).abs() < 1e-15);
        assert!((l[(1, 0)] - 1.0).abs() < 1e-15);
        assert!((l[(1, 1)] - 2f64.sqrt()).abs() < 1e-15);
        assert_eq!(l[(0, 1)], 0.0);
        let mut x = DMatrix::from_column_slice(2, 1, &[1.0, 2.0]);
        cholesky_solve_in_place(&l, &mut x);
        // A⁻¹ = [[3, -2], [-2, 4]] / 8 → A⁻¹ [1, 2] = [-1/8, 6/8].
        assert!((x[0] + 0.125).abs() < 1e-15 && (x[1] - 0.75).abs() < 1e-15);
    }

    #[test]
    fn indefinite_matrix_is_a_typed_error_with_n_and_jitter() {
        // Eigenvalues 3 and -1: no jitter up to 1e-3 can fix it.
        let a = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0]);
        match cholesky_with_jitter(&a, 0.0, 1e-8, 1e-3) {
            Err(GpError::NotPositiveDefinite { n, jitter }) => {
                assert_eq!(n, 2);
                // 1e-8 · 10⁵ = 1e-3 is the last jitter tried.
                assert!((jitter - 1e-3).abs() < 1e-15, "{jitter}");
            }
            other => panic!("expected NotPositiveDefinite, got {other:?}"),
        }
    }

    #[test]
    fn singular_matrix_is_rescued_by_jitter() {
        // Rank one: [[1, 1], [1, 1]]; needs a positive jitter.
        let a = DMatrix::from_element(2, 2, 1.0);
        let (_, jitter) = cholesky_with_jitter(&a, 0.0, 0.0, 1e-6).expect("jitter rescues");
        assert!(jitter > 0.0 && jitter <= 1e-6);
    }
}
