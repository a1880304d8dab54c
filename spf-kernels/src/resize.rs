//! Nearest and bilinear resampling of NCHW tensors to an arbitrary size, with PyTorch's
//! `F.interpolate` index arithmetic (f32 source coordinates for f32 tensors), and their backward
//! passes (scatter-add of the output gradient onto the source pixels).

use candle_core::{CpuStorage, CustomOp1, Layout, Shape, Tensor};
use std::mem::MaybeUninit;

use rayon::prelude::*;

use crate::error::{KernelError, Result};
use crate::float::{Float, assume_init, uninit};
use crate::util::{OneKernel, dims4, run_one};

/// Nearest-neighbour resize to `out_h`×`out_w` (PyTorch `mode="nearest"`:
/// src = min(⌊dst·in/out⌋, in−1), with the scale in the tensor's float type).
pub fn resize_nearest(x: &Tensor, out_h: usize, out_w: usize) -> Result<Tensor> {
    let [_, _, h, w] = dims4("resize_nearest", "input", x)?;
    check_size("resize_nearest", out_h, out_w)?;
    Ok(x.contiguous()?.apply_op1(Resize {
        mode: Mode::Nearest,
        in_hw: [h, w],
        out_hw: [out_h, out_w],
    })?)
}

/// Bilinear resize to `out_h`×`out_w` (PyTorch `mode="bilinear"` with `align_corners` either way).
pub fn resize_bilinear(
    x: &Tensor,
    out_h: usize,
    out_w: usize,
    align_corners: bool,
) -> Result<Tensor> {
    let [_, _, h, w] = dims4("resize_bilinear", "input", x)?;
    check_size("resize_bilinear", out_h, out_w)?;
    Ok(x.contiguous()?.apply_op1(Resize {
        mode: Mode::Bilinear { align_corners },
        in_hw: [h, w],
        out_hw: [out_h, out_w],
    })?)
}

fn check_size(op: &'static str, h: usize, w: usize) -> Result<()> {
    if h == 0 || w == 0 {
        return Err(KernelError::Param {
            op,
            param: "output size",
            reason: format!("{h}×{w} is empty"),
        });
    }
    Ok(())
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Mode {
    Nearest,
    Bilinear { align_corners: bool },
}

/// Per output index along one axis: two source indices and their weights.
fn taps<T: Float>(mode: Mode, n_in: usize, n_out: usize) -> Vec<(usize, usize, T, T)> {
    (0..n_out)
        .map(|d| match mode {
            Mode::Nearest => {
                let i = if n_out == n_in {
                    d
                } else if n_out == 2 * n_in {
                    d >> 1
                } else {
                    let scale = T::from_f64(n_in as f64) / T::from_f64(n_out as f64);
                    ((T::from_f64(d as f64) * scale).floor().to_f64() as usize).min(n_in - 1)
                };
                (i, i, T::ONE, T::ZERO)
            }
            Mode::Bilinear { align_corners } => {
                let df = T::from_f64(d as f64);
                let src = if align_corners {
                    let scale = if n_out > 1 {
                        T::from_f64((n_in - 1) as f64) / T::from_f64((n_out - 1) as f64)
                    } else {
                        T::ZERO
                    };
                    scale * df
                } else {
                    let scale = T::from_f64(n_in as f64) / T::from_f64(n_out as f64);
                    let s = scale * (df + T::from_f64(0.5)) - T::from_f64(0.5);
                    if s < T::ZERO { T::ZERO } else { s }
                };
                let i0 = (src.to_f64() as usize).min(n_in - 1);
                let i1 = if i0 < n_in - 1 { i0 + 1 } else { i0 };
                let mut l1 = src - T::from_f64(i0 as f64);
                if l1 < T::ZERO {
                    l1 = T::ZERO;
                }
                if l1 > T::ONE {
                    l1 = T::ONE;
                }
                (i0, i1, T::ONE - l1, l1)
            }
        })
        .collect()
}

fn forward<T: Float>(mode: Mode, x: &[T], in_hw: [usize; 2], out_hw: [usize; 2]) -> Vec<T> {
    let ([h, w], [oh, ow]) = (in_hw, out_hw);
    if mode == Mode::Nearest {
        let map = NearestMap::new::<T>(in_hw, out_hw);
        // Every element is written: each task writes its whole plane.
        let mut y = uninit::<T>(x.len() / (h * w) * oh * ow);
        y.par_chunks_mut(oh * ow)
            .zip(x.par_chunks(h * w))
            .for_each(|(yp, xp)| map.plane_forward(xp, yp));
        // SAFETY: see above.
        return unsafe { assume_init(y) };
    }
    let ty = taps::<T>(mode, h, oh);
    let tx = taps::<T>(mode, w, ow);
    let planes = x.len() / (h * w);
    let mut y = vec![T::ZERO; planes * oh * ow];
    y.par_chunks_mut(oh * ow)
        .zip(x.par_chunks(h * w))
        .for_each(|(yp, xp)| {
            for (oy, &(y0, y1, a0, a1)) in ty.iter().enumerate() {
                let (r0, r1) = (&xp[y0 * w..(y0 + 1) * w], &xp[y1 * w..(y1 + 1) * w]);
                let yr = &mut yp[oy * ow..(oy + 1) * ow];
                for (v, &(x0, x1, b0, b1)) in yr.iter_mut().zip(&tx) {
                    *v = a0 * (b0 * r0[x0] + b1 * r0[x1]) + a1 * (b0 * r1[x0] + b1 * r1[x1]);
                }
            }
        });
    y
}

fn backward<T: Float>(mode: Mode, dy: &[T], in_hw: [usize; 2], out_hw: [usize; 2]) -> Vec<T> {
    let ([h, w], [oh, ow]) = (in_hw, out_hw);
    if mode == Mode::Nearest {
        let map = NearestMap::new::<T>(in_hw, out_hw);
        let mut dx = vec![T::ZERO; dy.len() / (oh * ow) * h * w];
        dx.par_chunks_mut(h * w)
            .zip(dy.par_chunks(oh * ow))
            .for_each(|(dp, gp)| map.plane_backward(gp, dp));
        return dx;
    }
    let ty = taps::<T>(mode, h, oh);
    let tx = taps::<T>(mode, w, ow);
    let planes = dy.len() / (oh * ow);
    let mut dx = vec![T::ZERO; planes * h * w];
    dx.par_chunks_mut(h * w)
        .zip(dy.par_chunks(oh * ow))
        .for_each(|(dp, gp)| {
            for (oy, &(y0, y1, a0, a1)) in ty.iter().enumerate() {
                let gr = &gp[oy * ow..(oy + 1) * ow];
                for (&g, &(x0, x1, b0, b1)) in gr.iter().zip(&tx) {
                    dp[y0 * w + x0] += a0 * b0 * g;
                    dp[y0 * w + x1] += a0 * b1 * g;
                    dp[y1 * w + x0] += a1 * b0 * g;
                    dp[y1 * w + x1] += a1 * b1 * g;
                }
            }
        });
    dx
}

/// Nearest resampling of one plane, `in_hw` → `out_hw`: the source row and column of every
/// output row and column (PyTorch's, [`taps`]). Shared by [`resize_nearest`] and the fused
/// upsample + concatenation (`cat::upsample_nearest_cat`), so both give the same bits.
pub(crate) struct NearestMap {
    in_w: usize,
    rows: Vec<usize>,
    cols: Vec<usize>,
    /// The exact ×2 case (output (y, x) is input (y/2, x/2)), with its own loops.
    x2: bool,
}

impl NearestMap {
    pub(crate) fn new<T: Float>([h, w]: [usize; 2], [oh, ow]: [usize; 2]) -> NearestMap {
        let index = |n_in, n_out| {
            taps::<T>(Mode::Nearest, n_in, n_out)
                .iter()
                .map(|t| t.0)
                .collect()
        };
        NearestMap {
            in_w: w,
            rows: index(h, oh),
            cols: index(w, ow),
            x2: [oh, ow] == [2 * h, 2 * w],
        }
    }

    /// Write the output plane `yp` (every element) from the input plane `xp`. An output row
    /// with the same source row as the one above is a copy of it.
    pub(crate) fn plane_forward<T: Float>(&self, xp: &[T], yp: &mut [MaybeUninit<T>]) {
        let (w, ow) = (self.in_w, self.cols.len());
        for (oy, &sy) in self.rows.iter().enumerate() {
            let (done, rest) = yp.split_at_mut(oy * ow);
            let yr = &mut rest[..ow];
            if oy > 0 && self.rows[oy - 1] == sy {
                // SAFETY: the row above was written in full on the previous iteration.
                unsafe {
                    std::ptr::copy_nonoverlapping(
                        done[(oy - 1) * ow..].as_ptr(),
                        yr.as_mut_ptr(),
                        ow,
                    )
                };
                continue;
            }
            let xr = &xp[sy * w..(sy + 1) * w];
            if self.x2 {
                for (d, &v) in yr.chunks_exact_mut(2).zip(xr) {
                    d[0].write(v);
                    d[1].write(v);
                }
            } else {
                for (d, &sx) in yr.iter_mut().zip(&self.cols) {
                    d.write(xr[sx]);
                }
            }
        }
    }

    /// Add the output-gradient plane `gp` onto the input-gradient plane `dp` (zeroed by the
    /// caller): each source pixel sums its output pixels row by row, left to right (the ×2 case
    /// gathers its 2×2 block in that order, so the same bits).
    pub(crate) fn plane_backward<T: Float>(&self, gp: &[T], dp: &mut [T]) {
        let (w, ow) = (self.in_w, self.cols.len());
        if self.x2 {
            for (dr, g) in dp.chunks_exact_mut(w).zip(gp.chunks_exact(2 * ow)) {
                let (g0, g1) = g.split_at(ow);
                for (ix, d) in dr.iter_mut().enumerate() {
                    *d += g0[2 * ix] + g0[2 * ix + 1] + g1[2 * ix] + g1[2 * ix + 1];
                }
            }
            return;
        }
        for (oy, &sy) in self.rows.iter().enumerate() {
            let gr = &gp[oy * ow..(oy + 1) * ow];
            let dr = &mut dp[sy * w..(sy + 1) * w];
            for (&g, &sx) in gr.iter().zip(&self.cols) {
                dr[sx] += g;
            }
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Resize {
    mode: Mode,
    in_hw: [usize; 2],
    out_hw: [usize; 2],
}

impl CustomOp1 for Resize {
    fn name(&self) -> &'static str {
        "spf-resize"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let (n, c, h, w) = l.shape().dims4()?;
        if [h, w] != self.in_hw {
            return Err(shape_err("resize", l, self.in_hw).into());
        }
        let out = run_one(&Pass::Forward(*self), "resize", (s, l))?;
        Ok((out, Shape::from((n, c, self.out_hw[0], self.out_hw[1]))))
    }

    fn bwd(&self, _x: &Tensor, _y: &Tensor, grad: &Tensor) -> candle_core::Result<Option<Tensor>> {
        Ok(Some(
            grad.contiguous()?.apply_op1_no_bwd(&ResizeGrad(*self))?,
        ))
    }
}

/// Output gradient → input gradient of a [`Resize`].
#[derive(Debug, Clone, Copy)]
struct ResizeGrad(Resize);

impl CustomOp1 for ResizeGrad {
    fn name(&self) -> &'static str {
        "spf-resize-grad"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let r = self.0;
        let (n, c, h, w) = l.shape().dims4()?;
        if [h, w] != r.out_hw {
            return Err(shape_err("resize gradient", l, r.out_hw).into());
        }
        let out = run_one(&Pass::Backward(r), "resize gradient", (s, l))?;
        Ok((out, Shape::from((n, c, r.in_hw[0], r.in_hw[1]))))
    }
}

pub(crate) fn shape_err(op: &'static str, l: &Layout, hw: [usize; 2]) -> KernelError {
    KernelError::Shape {
        op,
        what: "input",
        got: l.dims().to_vec(),
        expected: format!("[N, C, {}, {}]", hw[0], hw[1]),
    }
}

/// One pass of a [`Resize`] on its operand: the input (forward) or the output gradient.
enum Pass {
    Forward(Resize),
    Backward(Resize),
}

impl OneKernel for Pass {
    fn run<T: Float>(&self, x: &[T]) -> Vec<T> {
        match *self {
            Pass::Forward(r) => forward(r.mode, x, r.in_hw, r.out_hw),
            Pass::Backward(r) => backward(r.mode, x, r.in_hw, r.out_hw),
        }
    }
}
