//! The reference mapper's learned traversability (notes E7; Wellhausen & Hutter, IROS 2021):
//! three parallel dilated 3×3 convolutions `1 → 4` (dilation 1, 2, 3, no padding, no biases),
//! absolute value, a 1×1 convolution `12 → 1`, and `exp(−·)`, in plain loops.
//!
//! # Weights file
//! A [safetensors](https://huggingface.co/docs/safetensors) file with four `F32` tensors:
//! `conv1.weight`, `conv2.weight`, `conv3.weight` of shape `[4, 1, 3, 3]` (dilation 1, 2, 3)
//! and `conv_final.weight` of shape `[1, 12, 1, 1]` (input channels: conv1's four, then conv2's,
//! then conv3's). This is PyTorch's `[out, in, kH, kW]` layout of the reference's
//! `weights.dat`: the first kernel axis runs along the map's **x** (the reference map is
//! x-major), so `w[o][0][a][b]` multiplies the height at `(x + (a − 1)·d, y + (b − 1)·d)`
//! cells. Converting the reference pickle is one `safetensors.torch.save_file` of its dict.

use std::path::Path;

use rayon::prelude::*;
use safetensors::{Dtype, SafeTensors, tensor::TensorView};
use spf_types::GridMap;

use crate::error::{MapError, Result};
use crate::map::ElevationMap;

/// Dilations of the three branches.
const DILATIONS: [usize; 3] = [1, 2, 3];
/// Names of the branch tensors in the weights file.
const BRANCH_NAMES: [&str; 3] = ["conv1.weight", "conv2.weight", "conv3.weight"];
/// Name of the 1×1 convolution in the weights file.
const FINAL_NAME: &str = "conv_final.weight";

/// The learned traversability network (notes E7).
#[derive(Debug, Clone, PartialEq)]
pub struct LearnedTraversability {
    /// `branch[i][o][a][b]`: branch `i` (dilation `i + 1`), output channel `o`, kernel tap `a`
    /// along x, `b` along y.
    pub branch: [[[[f32; 3]; 3]; 4]; 3],
    /// Weights of the 1×1 convolution over the 12 absolute branch outputs.
    pub final_weight: [f32; 12],
}

impl LearnedTraversability {
    /// Load the weights file described in the [module docs](self).
    pub fn from_file(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|source| MapError::Io {
            path: path.to_owned(),
            source,
        })?;
        Self::from_safetensors_bytes(&bytes)
    }

    /// Parse safetensors bytes.
    pub fn from_safetensors_bytes(bytes: &[u8]) -> Result<Self> {
        let st = SafeTensors::deserialize(bytes)
            .map_err(|e| MapError::Weights(format!("not a safetensors file: {e}")))?;
        let read = |name: &str, shape: &[usize]| -> Result<Vec<f32>> {
            let t = st
                .tensor(name)
                .map_err(|_| MapError::Weights(format!("missing tensor `{name}`")))?;
            if t.dtype() != Dtype::F32 {
                return Err(MapError::Weights(format!(
                    "tensor `{name}` has dtype {:?}, expected F32",
                    t.dtype()
                )));
            }
            if t.shape() != shape {
                return Err(MapError::Weights(format!(
                    "tensor `{name}` has shape {:?}, expected {shape:?}",
                    t.shape()
                )));
            }
            Ok(t.data()
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect())
        };
        let mut branch = [[[[0.0f32; 3]; 3]; 4]; 3];
        for (i, name) in BRANCH_NAMES.iter().enumerate() {
            let w = read(name, &[4, 1, 3, 3])?;
            for o in 0..4 {
                for a in 0..3 {
                    for b in 0..3 {
                        branch[i][o][a][b] = w[o * 9 + a * 3 + b];
                    }
                }
            }
        }
        let f = read(FINAL_NAME, &[1, 12, 1, 1])?;
        let mut final_weight = [0.0f32; 12];
        final_weight.copy_from_slice(&f);
        let all_finite = branch
            .iter()
            .flatten()
            .flatten()
            .flatten()
            .all(|v| v.is_finite())
            && final_weight.iter().all(|v| v.is_finite());
        if !all_finite {
            return Err(MapError::Weights("non-finite weight".into()));
        }
        Ok(LearnedTraversability {
            branch,
            final_weight,
        })
    }

    /// The weights as safetensors bytes (the format of [`from_file`](Self::from_file)).
    pub fn to_safetensors_bytes(&self) -> Result<Vec<u8>> {
        let le = |v: &mut dyn Iterator<Item = f32>| -> Vec<u8> {
            v.flat_map(f32::to_le_bytes).collect()
        };
        let branches: Vec<Vec<u8>> = self
            .branch
            .iter()
            .map(|b| le(&mut b.iter().flatten().flatten().copied()))
            .collect();
        let fin = le(&mut self.final_weight.iter().copied());
        let err = |e: safetensors::SafeTensorError| MapError::Weights(e.to_string());
        let mut views = Vec::new();
        for (name, data) in BRANCH_NAMES.iter().zip(&branches) {
            views.push((
                name.to_string(),
                TensorView::new(Dtype::F32, vec![4, 1, 3, 3], data).map_err(err)?,
            ));
        }
        views.push((
            FINAL_NAME.to_string(),
            TensorView::new(Dtype::F32, vec![1, 12, 1, 1], &fin).map_err(err)?,
        ));
        safetensors::serialize(views, None).map_err(err)
    }

    /// Write the weights file.
    pub fn write_file(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        std::fs::write(path, self.to_safetensors_bytes()?).map_err(|source| MapError::Io {
            path: path.to_owned(),
            source,
        })
    }

    /// Traversability in (0, 1] of a height grid (`rows × cols`, row along y, NaN = unknown),
    /// heights relative to a reference height (the map centre in the reference; the network is
    /// nearly offset invariant). Unknown cells are first filled by [`dilation_fill`] with
    /// `dilation_size`; the result is NaN on the 3-cell border, where the input was unknown, and
    /// where the filled input still has a gap under the kernels.
    pub fn evaluate(
        &self,
        heights: &[f32],
        rows: usize,
        cols: usize,
        dilation_size: usize,
    ) -> Result<Vec<f32>> {
        if heights.len() != rows * cols {
            return Err(MapError::SizeMismatch {
                name: "heights",
                len: heights.len(),
                rows,
                cols,
            });
        }
        if rows < 7 || cols < 7 {
            return Err(MapError::GridTooSmall {
                rows,
                cols,
                reason: "the dilated 3×3 kernels need at least 7×7 cells",
            });
        }
        let filled = dilation_fill_unchecked(heights, rows, cols, dilation_size);
        let mut out = vec![f32::NAN; rows * cols];
        out.par_chunks_mut(cols)
            .enumerate()
            .skip(3)
            .take(rows - 6)
            .for_each(|(row, out_row)| {
                for col in 3..cols - 3 {
                    if heights[row * cols + col].is_nan() {
                        continue;
                    }
                    let mut y = 0.0f32;
                    for (i, &d) in DILATIONS.iter().enumerate() {
                        for o in 0..4 {
                            let w = &self.branch[i][o];
                            let mut acc = 0.0f32;
                            for a in 0..3 {
                                let c = col + a * d - d;
                                for b in 0..3 {
                                    let r = row + b * d - d;
                                    acc += w[a][b] * filled[r * cols + c];
                                }
                            }
                            y += self.final_weight[i * 4 + o] * acc.abs();
                        }
                    }
                    out_row[col] = (-y).exp();
                }
            });
        Ok(out)
    }

    /// [`evaluate`](Self::evaluate) on a layer of a [`GridMap`], heights taken relative to
    /// `reference_z_m`.
    pub fn evaluate_grid(
        &self,
        map: &GridMap,
        layer: &str,
        reference_z_m: f64,
        dilation_size: usize,
    ) -> Result<Vec<f32>> {
        let h = crate::plugins::layer(map, layer)?;
        let rel: Vec<f32> = h
            .iter()
            .map(|&v| (f64::from(v) - reference_z_m) as f32)
            .collect();
        self.evaluate(&rel, map.rows, map.cols, dilation_size)
    }

    /// The map's traversability layer: [`evaluate`](Self::evaluate) on its upper-bound layer
    /// relative to `c_z` (the reference's input).
    pub(crate) fn evaluate_map(&self, map: &ElevationMap) -> Vec<f32> {
        let input = traversability_input_rel(map);
        let n = map.n;
        self.evaluate(&input, n, n, map.cfg.dilation_size)
            .unwrap_or_else(|_| vec![f32::NAN; n * n])
    }
}

/// The reference's input to the network: the upper bound relative to `c_z` where the cell is
/// valid or bounded, NaN elsewhere.
pub(crate) fn traversability_input_rel(map: &ElevationMap) -> Vec<f32> {
    map.cells
        .iter()
        .map(|c| map.upper_bound_rel(c).map_or(f32::NAN, |u| u as f32))
        .collect()
}

/// The reference's "dilation" fill (notes E7): every unknown (NaN) cell takes the value of a
/// known cell within ±`size` cells along x and y — the one with the smallest **signed**
/// `dx + dy` (the reference's quirk, not the nearest); ties go to the smallest `dx`. Only
/// originally known cells are sources. Cells with no known neighbour stay NaN.
pub fn dilation_fill(values: &[f32], rows: usize, cols: usize, size: usize) -> Result<Vec<f32>> {
    if values.len() != rows * cols {
        return Err(MapError::SizeMismatch {
            name: "values",
            len: values.len(),
            rows,
            cols,
        });
    }
    Ok(dilation_fill_unchecked(values, rows, cols, size))
}

/// [`dilation_fill`] for `values.len() == rows * cols`.
pub(crate) fn dilation_fill_unchecked(
    values: &[f32],
    rows: usize,
    cols: usize,
    size: usize,
) -> Vec<f32> {
    if values.is_empty() {
        return Vec::new();
    }
    let s = size as isize;
    let mut out = values.to_vec();
    out.par_chunks_mut(cols)
        .enumerate()
        .for_each(|(row, out_row)| {
            for col in 0..cols {
                if !values[row * cols + col].is_nan() {
                    continue;
                }
                let mut best: Option<(isize, f32)> = None;
                for dx in -s..=s {
                    let c = col as isize + dx;
                    if c < 0 || c >= cols as isize {
                        continue;
                    }
                    for dy in -s..=s {
                        let r = row as isize + dy;
                        if r < 0 || r >= rows as isize {
                            continue;
                        }
                        let v = values[r as usize * cols + c as usize];
                        if !v.is_nan() && best.is_none_or(|(k, _)| dx + dy < k) {
                            best = Some((dx + dy, v));
                        }
                    }
                }
                if let Some((_, v)) = best {
                    out_row[col] = v;
                }
            }
        });
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn zero() -> LearnedTraversability {
        LearnedTraversability {
            branch: [[[[0.0; 3]; 3]; 4]; 3],
            final_weight: [0.0; 12],
        }
    }

    #[test]
    fn hand_set_weights_give_hand_computed_values() {
        // Branch 1, channel 0: a pure x-difference kernel h(x+1) − h(x−1) (tap a = 2 minus
        // tap a = 0 at b = 1); final weight 2 on that channel only. Input: a ramp h = 0.1·col
        // (x). Then y = 2·|0.1·(col+1) − 0.1·(col−1)| = 0.4 and trav = exp(−0.4).
        let mut m = zero();
        m.branch[0][0][2][1] = 1.0;
        m.branch[0][0][0][1] = -1.0;
        m.final_weight[0] = 2.0;
        let (rows, cols) = (9, 10);
        let h: Vec<f32> = (0..rows * cols).map(|k| 0.1 * (k % cols) as f32).collect();
        let t = m.evaluate(&h, rows, cols, 3).unwrap();
        let expect = (-0.4f32).exp();
        for row in 0..rows {
            for col in 0..cols {
                let v = t[row * cols + col];
                if (3..rows - 3).contains(&row) && (3..cols - 3).contains(&col) {
                    assert!((v - expect).abs() < 1e-5, "({row},{col}) {v}");
                } else {
                    assert!(v.is_nan());
                }
            }
        }
        // The same kernel along y sees no change on an x-ramp: trav = exp(0) = 1. Branch 3
        // (dilation 3) channel 2, kernel taps b = 2 minus b = 0, weight 5.
        let mut m = zero();
        m.branch[2][2][1][2] = 1.0;
        m.branch[2][2][1][0] = -1.0;
        m.final_weight[10] = 5.0;
        let t = m.evaluate(&h, rows, cols, 3).unwrap();
        assert!((t[4 * cols + 4] - 1.0).abs() < 1e-6);
        // On a y-ramp h = 0.1·row it sees 0.1·(r+3) − 0.1·(r−3) = 0.6: trav = exp(−5·0.6).
        let hy: Vec<f32> = (0..rows * cols).map(|k| 0.1 * (k / cols) as f32).collect();
        let t = m.evaluate(&hy, rows, cols, 3).unwrap();
        assert!((t[4 * cols + 4] - (-3.0f32).exp()).abs() < 1e-5);
    }

    #[test]
    fn weights_round_trip_through_safetensors_and_bad_files_are_errors() {
        let mut m = zero();
        for (i, v) in m.final_weight.iter_mut().enumerate() {
            *v = 3.6 + 0.01 * i as f32;
        }
        m.branch[1][3][0][2] = -0.25;
        let bytes = m.to_safetensors_bytes().unwrap();
        assert_eq!(
            LearnedTraversability::from_safetensors_bytes(&bytes).unwrap(),
            m
        );
        assert!(LearnedTraversability::from_safetensors_bytes(b"junk").is_err());
        // A file lacking conv_final.weight.
        let data = vec![0u8; 4 * 36];
        let views: Vec<(String, TensorView)> = BRANCH_NAMES
            .iter()
            .map(|n| {
                (
                    n.to_string(),
                    TensorView::new(Dtype::F32, vec![4, 1, 3, 3], &data).unwrap(),
                )
            })
            .collect();
        let partial = safetensors::serialize(views, None).unwrap();
        let err = LearnedTraversability::from_safetensors_bytes(&partial).unwrap_err();
        assert!(err.to_string().contains("conv_final.weight"), "{err}");
    }

    #[test]
    fn dilation_fill_prefers_smallest_signed_offset_sum() {
        // 5×5, known: (row 2, col 4) = 1 (dx=+2, dy=0 from the centre) and (row 3, col 2) = 2
        // (dx=0, dy=+1). For the centre (2,2): sums 2 and 1 → takes 2. Cell (0,0) sees only
        // (row 2, col 2)? no — it is unknown; it sees (3,2) at dx=2, dy=3 → sum 5 with size 3,
        // and (2,4) at dx=4 → out of reach → 2.
        let mut v = vec![f32::NAN; 25];
        v[2 * 5 + 4] = 1.0;
        v[3 * 5 + 2] = 2.0;
        let f = dilation_fill(&v, 5, 5, 3).unwrap();
        assert_eq!(f[2 * 5 + 2], 2.0);
        assert_eq!(f[0], 2.0);
        // Cell (4,4): (2,4) has dx=0, dy=−2 → −2; (3,2) has dx=−2, dy=−1 → −3 → takes 2.
        assert_eq!(f[4 * 5 + 4], 2.0);
        // Cell (2,3): (2,4) → dx=1,dy=0 → 1; (3,2) → dx=−1, dy=1 → 0 → takes 2.
        assert_eq!(f[2 * 5 + 3], 2.0);
        // Cell (0,4): (2,4) → dx 0, dy 2 → 2; (3,2) → dx −2, dy 3 → 1 → 2.
        assert_eq!(f[4], 2.0);
        // Cell (1,4) with size 1: only (2,4) in reach → 1.
        assert_eq!(dilation_fill(&v, 5, 5, 1).unwrap()[5 + 4], 1.0);
        assert!(dilation_fill(&v, 5, 5, 1).unwrap()[0].is_nan());
        assert!(dilation_fill(&v, 4, 5, 1).is_err());
    }
}
