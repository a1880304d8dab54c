//! The RBF kernel tabulated over integer cell offsets, for inputs on a regular grid.

use nalgebra::DMatrix;

use super::{Kernel, RbfKernel};

/// [`RbfKernel`] evaluated through a table indexed by the squared cell offset
/// `dx² + dy²` (in cells): exact for inputs that are cell centres of one grid, and ~10× cheaper
/// than `exp`. Offsets beyond the table fall back to the closed form. Only for cell centres:
/// the matrix methods convert each input to its cell index once.
#[derive(Debug, Clone)]
pub(crate) struct GridRbf {
    rbf: RbfKernel,
    inv_resolution: f64,
    /// `table[k] = σ_f² exp(−k res² / (2 l²))`.
    table: Vec<f64>,
}

impl GridRbf {
    /// Table for offsets up to `max_offset_cells` along each axis.
    pub fn new(rbf: RbfKernel, resolution_m: f64, max_offset_cells: usize) -> Self {
        let n = 2 * max_offset_cells * max_offset_cells + 1;
        let f = rbf.exponent_factor() * resolution_m * resolution_m;
        GridRbf {
            rbf,
            inv_resolution: 1.0 / resolution_m,
            table: (0..n)
                .map(|k| rbf.signal_variance_m2 * (k as f64 * f).exp())
                .collect(),
        }
    }
}

impl GridRbf {
    #[inline]
    fn cell(&self, p: &[f64; 2]) -> (i64, i64) {
        (
            floor_i64(p[0] * self.inv_resolution),
            floor_i64(p[1] * self.inv_resolution),
        )
    }
}

/// `floor(v) as i64` without a libm call (`as` truncates towards zero and saturates).
#[inline]
fn floor_i64(v: f64) -> i64 {
    let t = v as i64;
    if (t as f64) > v { t - 1 } else { t }
}

impl Kernel for GridRbf {
    fn gram_matrix(&self, xs: &[[f64; 2]]) -> DMatrix<f64> {
        self.cross_covariance(xs, xs)
    }

    fn cross_covariance(&self, xs: &[[f64; 2]], ys: &[[f64; 2]]) -> DMatrix<f64> {
        let n = xs.len();
        let xc: Vec<(i64, i64)> = xs.iter().map(|p| self.cell(p)).collect();
        let mut out = DMatrix::zeros(n, ys.len());
        if n == 0 {
            return out;
        }
        let table = self.table.as_slice();
        for (j, col) in out.as_mut_slice().chunks_exact_mut(n).enumerate() {
            let (bx, by) = self.cell(&ys[j]);
            for (i, (v, &(ax, ay))) in col.iter_mut().zip(&xc).enumerate() {
                let (dx, dy) = ((ax - bx).unsigned_abs(), (ay - by).unsigned_abs());
                // Offsets past the table (or absurdly large) use the closed form.
                *v = if dx < 1 << 20 && dy < 1 << 20 && ((dx * dx + dy * dy) as usize) < table.len()
                {
                    table[(dx * dx + dy * dy) as usize]
                } else {
                    self.rbf.eval(&xs[i], &ys[j])
                };
            }
        }
        out
    }

    #[inline]
    fn eval(&self, a: &[f64; 2], b: &[f64; 2]) -> f64 {
        // |offset| rounded to whole cells; `as` truncates (one instruction, unlike `round`), and
        // saturates for huge offsets, which then miss the table.
        let i = ((a[0] - b[0]).abs() * self.inv_resolution + 0.5) as u64;
        let j = ((a[1] - b[1]).abs() * self.inv_resolution + 0.5) as u64;
        let k = i.saturating_mul(i).saturating_add(j.saturating_mul(j)) as usize;
        match self.table.get(k) {
            Some(&v) => v,
            None => self.rbf.eval(a, b),
        }
    }

    #[inline]
    fn prior_variance(&self, _x: &[f64; 2]) -> f64 {
        self.rbf.signal_variance_m2
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_equals_closed_form_on_cell_centres() {
        let rbf = RbfKernel::new(0.37, 0.8).expect("valid");
        let g = GridRbf::new(rbf, 0.1, 4);
        for i in -6i32..=6 {
            for j in -6i32..=6 {
                let a = [0.05, 0.15];
                let b = [0.05 + 0.1 * f64::from(i), 0.15 + 0.1 * f64::from(j)];
                let (t, e) = (g.eval(&a, &b), rbf.eval(&a, &b));
                assert!(
                    (t - e).abs() <= 1e-15 * e.max(1e-300) + 1e-300,
                    "({i}, {j}): {t} vs {e}"
                );
            }
        }
    }
}
