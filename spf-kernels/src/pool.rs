//! Max and average pooling (PyTorch semantics: floor output size, max padding with −∞, average
//! with `count_include_pad=True`) with kernel backward passes, and global average pooling.

use candle_core::{CpuStorage, CustomOp1, CustomOp2, Layout, Shape, Tensor};
use rayon::prelude::*;

use crate::error::{KernelError, Result};
use crate::float::Float;
use crate::util::{OneKernel, PairKernel, dims4, run_one, run_pair};

/// Window geometry of a pooling op.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Window {
    k: [usize; 2],
    stride: [usize; 2],
    pad: [usize; 2],
    in_hw: [usize; 2],
    out_hw: [usize; 2],
}

impl Window {
    fn new(
        op: &'static str,
        x: &Tensor,
        k: [usize; 2],
        stride: [usize; 2],
        pad: [usize; 2],
    ) -> Result<Window> {
        let [_, _, h, w] = dims4(op, "input", x)?;
        let param = |param, reason: String| KernelError::Param { op, param, reason };
        if k.contains(&0) || stride.contains(&0) {
            return Err(param(
                "kernel/stride",
                format!("{k:?} / {stride:?} must be ≥ 1"),
            ));
        }
        if pad[0] * 2 > k[0] || pad[1] * 2 > k[1] {
            return Err(param(
                "padding",
                format!("{pad:?} exceeds half the kernel {k:?}"),
            ));
        }
        if h + 2 * pad[0] < k[0] || w + 2 * pad[1] < k[1] {
            return Err(KernelError::Shape {
                op,
                what: "input",
                got: x.dims().to_vec(),
                expected: format!("padded size ≥ kernel {k:?}"),
            });
        }
        let out = |n: usize, i: usize| (n + 2 * pad[i] - k[i]) / stride[i] + 1;
        Ok(Window {
            k,
            stride,
            pad,
            in_hw: [h, w],
            out_hw: [out(h, 0), out(w, 1)],
        })
    }

    /// Window rows/cols clipped to the input, and the divisor with padding counted.
    #[inline]
    fn range(&self, o: usize, axis: usize) -> (usize, usize, usize) {
        let start = (o * self.stride[axis]) as isize - self.pad[axis] as isize;
        let end = (start + self.k[axis] as isize).min((self.in_hw[axis] + self.pad[axis]) as isize);
        let count = (end - start) as usize;
        let s = start.max(0) as usize;
        let e = (end as usize).min(self.in_hw[axis]);
        (s, e, count)
    }
}

/// Max pooling with window `k`, `stride`, zero-count padding `pad` (padded cells never win).
pub fn max_pool2d(
    x: &Tensor,
    k: [usize; 2],
    stride: [usize; 2],
    pad: [usize; 2],
) -> Result<Tensor> {
    let win = Window::new("max_pool2d", x, k, stride, pad)?;
    Ok(x.contiguous()?.apply_op1(Pool { win, max: true })?)
}

/// Average pooling (`count_include_pad=True`, as PyTorch's default).
pub fn avg_pool2d(
    x: &Tensor,
    k: [usize; 2],
    stride: [usize; 2],
    pad: [usize; 2],
) -> Result<Tensor> {
    let win = Window::new("avg_pool2d", x, k, stride, pad)?;
    Ok(x.contiguous()?.apply_op1(Pool { win, max: false })?)
}

/// Mean over H and W → [N, C, 1, 1]. candle's reductions are used: the op is one pass over
/// memory and their backward (a broadcast) is already exact.
pub fn global_avg_pool2d(x: &Tensor) -> Result<Tensor> {
    dims4("global_avg_pool2d", "input", x)?;
    Ok(x.mean_keepdim(3)?.mean_keepdim(2)?)
}

/// Index of the window maximum (first one in scan order; NaN wins, as in PyTorch) and its value.
#[inline]
fn argmax<T: Float>(win: &Window, xp: &[T], oy: usize, ox: usize) -> (usize, T) {
    let (y0, y1, _) = win.range(oy, 0);
    let (x0, x1, _) = win.range(ox, 1);
    let w = win.in_hw[1];
    let (mut best, mut bi) = (T::NEG_INFINITY, y0 * w + x0);
    for iy in y0..y1 {
        for ix in x0..x1 {
            let v = xp[iy * w + ix];
            if v > best || v.is_nan() {
                best = v;
                bi = iy * w + ix;
                if v.is_nan() {
                    return (bi, v);
                }
            }
        }
    }
    (bi, best)
}

fn forward<T: Float>(win: &Window, max: bool, x: &[T]) -> Vec<T> {
    let ([h, w], [oh, ow]) = (win.in_hw, win.out_hw);
    let mut y = vec![T::ZERO; x.len() / (h * w) * oh * ow];
    y.par_chunks_mut(oh * ow)
        .zip(x.par_chunks(h * w))
        .for_each(|(yp, xp)| {
            for oy in 0..oh {
                for ox in 0..ow {
                    yp[oy * ow + ox] = if max {
                        argmax(win, xp, oy, ox).1
                    } else {
                        let (y0, y1, cy) = win.range(oy, 0);
                        let (x0, x1, cx) = win.range(ox, 1);
                        let mut s = T::ZERO;
                        for iy in y0..y1 {
                            for v in &xp[iy * w + x0..iy * w + x1] {
                                s += *v;
                            }
                        }
                        s / T::from_f64((cy * cx) as f64)
                    };
                }
            }
        });
    y
}

fn backward<T: Float>(win: &Window, max: bool, x: Option<&[T]>, dy: &[T]) -> Vec<T> {
    let ([h, w], [oh, ow]) = (win.in_hw, win.out_hw);
    let mut dx = vec![T::ZERO; dy.len() / (oh * ow) * h * w];
    dx.par_chunks_mut(h * w).enumerate().for_each(|(p, dp)| {
        let gp = &dy[p * oh * ow..(p + 1) * oh * ow];
        for oy in 0..oh {
            for ox in 0..ow {
                let g = gp[oy * ow + ox];
                if max {
                    let xp =
                        &x.expect("max pooling backward has its input")[p * h * w..(p + 1) * h * w];
                    dp[argmax(win, xp, oy, ox).0] += g;
                } else {
                    let (y0, y1, cy) = win.range(oy, 0);
                    let (x0, x1, cx) = win.range(ox, 1);
                    let gv = g / T::from_f64((cy * cx) as f64);
                    for iy in y0..y1 {
                        for v in &mut dp[iy * w + x0..iy * w + x1] {
                            *v += gv;
                        }
                    }
                }
            }
        }
    });
    dx
}

#[derive(Debug, Clone, Copy)]
struct Pool {
    win: Window,
    max: bool,
}

impl Pool {
    fn check(
        &self,
        op: &'static str,
        l: &Layout,
        hw: [usize; 2],
    ) -> candle_core::Result<(usize, usize)> {
        let (n, c, h, w) = l.shape().dims4()?;
        if [h, w] != hw {
            return Err(crate::resize::shape_err(op, l, hw).into());
        }
        Ok((n, c))
    }
}

impl OneKernel for Pool {
    fn run<T: Float>(&self, x: &[T]) -> Vec<T> {
        forward(&self.win, self.max, x)
    }
}

impl CustomOp1 for Pool {
    fn name(&self) -> &'static str {
        if self.max {
            "spf-max-pool2d"
        } else {
            "spf-avg-pool2d"
        }
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let op = "pool2d";
        let (n, c) = self.check(op, l, self.win.in_hw)?;
        let out = run_one(self, op, (s, l))?;
        Ok((
            out,
            Shape::from((n, c, self.win.out_hw[0], self.win.out_hw[1])),
        ))
    }

    fn bwd(&self, x: &Tensor, _y: &Tensor, grad: &Tensor) -> candle_core::Result<Option<Tensor>> {
        let grad = grad.contiguous()?;
        Ok(Some(
            x.contiguous()?.apply_op2_no_bwd(&grad, &PoolGrad(*self))?,
        ))
    }
}

/// (input, output gradient) → input gradient of a [`Pool`].
#[derive(Debug, Clone, Copy)]
struct PoolGrad(Pool);

impl PairKernel for PoolGrad {
    fn run<T: Float>(&self, x: &[T], dy: &[T]) -> Vec<T> {
        backward(&self.0.win, self.0.max, Some(x), dy)
    }
}

impl CustomOp2 for PoolGrad {
    fn name(&self) -> &'static str {
        "spf-pool2d-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let op = "pool2d gradient";
        let p = self.0;
        let (n, c) = p.check(op, l1, p.win.in_hw)?;
        if p.check(op, l2, p.win.out_hw)? != (n, c) {
            return Err(crate::resize::shape_err(op, l2, p.win.out_hw).into());
        }
        let out = run_pair(self, op, (s1, l1), (s2, l2))?;
        Ok((out, Shape::from((n, c, p.win.in_hw[0], p.win.in_hw[1]))))
    }
}
