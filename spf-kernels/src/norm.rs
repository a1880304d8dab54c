//! Per-channel normalisation fused with the activation, forward and backward:
//!
//! - [`batch_norm_act`]: training-mode batch normalisation (statistics over N, H, W per channel,
//!   biased variance in the normalisation, as PyTorch) followed by an activation, in one pass
//!   after the statistics; its backward is one kernel for dx, dγ and dβ. candle's own batch norm
//!   composes a transpose copy, eight broadcast ops and a transpose back (each with its own
//!   backward), and the activation is one more op.
//! - [`channel_affine_act`]: `act(scale[c]·x + shift[c])` (inference batch norm, a conv bias),
//!   differentiable in x, scale and shift.
//!
//! The statistics are accumulated in f64 whatever the element type. Parallel over channels.

use std::mem::MaybeUninit;
use std::sync::{Arc, Mutex};

use candle_core::{CpuStorage, CustomOp2, CustomOp3, DType, Layout, Shape, Tensor};
use rayon::prelude::*;

use crate::conv_engine::{Activation, per_activation};
use crate::error::{KernelError, Result};
use crate::float::{Float, SyncPtr, assume_init, uninit};
use crate::util::{IntoStorage, PairKernel, data, dims4, dtype_err, run_pair, same_dtype};

/// The batch statistics of one [`batch_norm_act`] call, per channel.
#[derive(Debug, Clone, PartialEq)]
pub struct BatchStats {
    /// Mean over N·H·W.
    pub mean: Vec<f64>,
    /// Biased variance (÷ N·H·W), the one the normalisation uses.
    pub var: Vec<f64>,
    /// Elements per channel, N·H·W (the unbiased variance is `var · m / (m − 1)`).
    pub count: usize,
}

/// Sum of `f(v)` over `xs` with eight independent accumulators (vectorises, and rounds less
/// than one running sum).
#[inline]
fn lane_sum<T: Float>(xs: &[T], f: impl Fn(T) -> f64) -> f64 {
    let mut acc = [0f64; 8];
    let mut chunks = xs.chunks_exact(8);
    for ch in &mut chunks {
        for (a, v) in acc.iter_mut().zip(ch) {
            *a += f(*v);
        }
    }
    let tail: f64 = chunks.remainder().iter().map(|v| f(*v)).sum();
    acc.iter().sum::<f64>() + tail
}

/// Element (n, c) plane of an NCHW buffer.
#[inline]
fn plane<T>(x: &[T], n: usize, ch: usize, c: usize, hw: usize) -> &[T] {
    let o = (n * c + ch) * hw;
    &x[o..o + hw]
}

/// Channel means and biased variances (two passes: mean, then centred squares).
fn channel_stats<T: Float>(x: &[T], [n, c, hw]: [usize; 3]) -> (Vec<f64>, Vec<f64>) {
    let m = (n * hw) as f64;
    (0..c)
        .into_par_iter()
        .map(|ch| {
            let mean = (0..n)
                .map(|i| lane_sum(plane(x, i, ch, c, hw), |v| v.to_f64()))
                .sum::<f64>()
                / m;
            let var = (0..n)
                .map(|i| {
                    lane_sum(plane(x, i, ch, c, hw), |v| {
                        let d = v.to_f64() - mean;
                        d * d
                    })
                })
                .sum::<f64>()
                / m;
            (mean, var)
        })
        .unzip()
}

/// `y = act(a[c]·x + b[c])` into a new buffer.
fn affine_act<T: Float>(
    x: &[T],
    a: &[f64],
    b: &[f64],
    act: Activation,
    nchw: [usize; 3],
) -> Vec<T> {
    let [n, c, hw] = nchw;
    // Every element is written below.
    let mut y = uninit::<T>(x.len());
    y.par_chunks_mut(hw).enumerate().for_each(|(p, yp)| {
        let ch = p % c;
        let (ac, bc) = (T::from_f64(a[ch]), T::from_f64(b[ch]));
        let xp = &x[p * hw..(p + 1) * hw];
        per_activation!(act, act, {
            for (o, v) in yp.iter_mut().zip(xp) {
                o.write(act.apply(ac * *v + bc));
            }
        });
    });
    debug_assert_eq!(y.len(), n * c * hw);
    // SAFETY: the planes cover the buffer and each element of a plane was written.
    unsafe { assume_init(y) }
}

/// Gradient of `y = act(a[c]·x + b[c])`: returns the packed buffer
/// [dx (N·C·H·W) | Σ g·u (C) | Σ g (C)] where g = dy·act'(a·x + b), u = (x − μ_c)·r_c with
/// `(μ_c, r_c) = u_of(c)`, and dx = A·g + B·(x − μ_c) + C with `[A, B, C] = dx_of(c, sums)`.
/// Two passes per channel: g (kept in dx's place) and the sums, then dx from g. Arithmetic and
/// sums in f64 whatever the element type; eight lanes of independent sums, so that the loops
/// vectorise.
fn affine_act_grad<T: Float>(
    x: &[T],
    dy: &[T],
    a: &[f64],
    b: &[f64],
    act: Activation,
    [n, c, hw]: [usize; 3],
    u_of: impl Fn(usize) -> (f64, f64) + Sync,
    dx_of: impl Fn(usize, [f64; 2]) -> [f64; 3] + Sync,
) -> Vec<T> {
    const L: usize = 8;
    let total = n * c * hw;
    // dx is written plane by plane below, the sums after it.
    let mut out = uninit::<T>(total + 2 * c);
    let ptr = SyncPtr(out.as_mut_ptr().cast::<T>());
    let sums: Vec<[f64; 2]> = (0..c)
        .into_par_iter()
        .map(|ch| {
            let (ac, bc) = (a[ch], b[ch]);
            let (mu, r) = u_of(ch);
            let o = |i: usize| (i * c + ch) * hw;
            // SAFETY (both): plane (i, ch) of dx is this channel's task's alone; the first
            // pass writes it, the second reads and rewrites it.
            let dx_plane_uninit = |i: usize| unsafe {
                std::slice::from_raw_parts_mut(ptr.get().add(o(i)).cast::<MaybeUninit<T>>(), hw)
            };
            let dx_plane =
                |i: usize| unsafe { std::slice::from_raw_parts_mut(ptr.get().add(o(i)), hw) };
            // Lane l of a plane's sums takes its elements l, l + 8, …
            let (mut sgu, mut sg) = ([0f64; L], [0f64; L]);
            per_activation!(act, act, {
                for i in 0..n {
                    let (xp, gp) = (plane(x, i, ch, c, hw), plane(dy, i, ch, c, hw));
                    let dxp = dx_plane_uninit(i);
                    let mut d = dxp.chunks_exact_mut(L);
                    let (mut xc, mut gc) = (xp.chunks_exact(L), gp.chunks_exact(L));
                    // Whole chunks: the lane sums are locals of this loop (kept in registers,
                    // not stored and reloaded per element as through a closure's captures).
                    for ((d8, x8), g8) in (&mut d).zip(&mut xc).zip(&mut gc) {
                        for l in 0..L {
                            let xv = x8[l].to_f64();
                            let g = g8[l].to_f64() * act.derivative(ac * xv + bc);
                            d8[l].write(T::from_f64(g));
                            sgu[l] += g * ((xv - mu) * r);
                            sg[l] += g;
                        }
                    }
                    let rest = d.into_remainder().iter_mut().zip(xc.remainder());
                    for (l, ((d, xv), gv)) in rest.zip(gc.remainder()).enumerate() {
                        let xv = xv.to_f64();
                        let g = gv.to_f64() * act.derivative(ac * xv + bc);
                        d.write(T::from_f64(g));
                        sgu[l] += g * ((xv - mu) * r);
                        sg[l] += g;
                    }
                }
            });
            let s = [sgu.iter().sum::<f64>(), sg.iter().sum::<f64>()];
            let [ka, kb, kc] = dx_of(ch, s);
            for i in 0..n {
                for (d, xv) in dx_plane(i).iter_mut().zip(plane(x, i, ch, c, hw)) {
                    *d = T::from_f64(ka * d.to_f64() + kb * (xv.to_f64() - mu) + kc);
                }
            }
            s
        })
        .collect();
    for (ch, s) in sums.iter().enumerate() {
        out[total + ch].write(T::from_f64(s[0]));
        out[total + c + ch].write(T::from_f64(s[1]));
    }
    // SAFETY: every plane of dx and both sums of every channel were written.
    unsafe { assume_init(out) }
}

fn check_channel_vec(op: &'static str, what: &'static str, t: &Tensor, c: usize) -> Result<()> {
    if t.dims() != [c] {
        return Err(KernelError::Shape {
            op,
            what,
            got: t.dims().to_vec(),
            expected: format!("[{c}] (one value per channel)"),
        });
    }
    Ok(())
}

fn to_f64_vec(t: &Tensor) -> candle_core::Result<Vec<f64>> {
    t.to_dtype(DType::F64)?.to_vec1::<f64>()
}

/// Training-mode batch normalisation + activation: per channel c,
/// `y = act(γ_c·(x − μ_c)/√(σ²_c + eps) + β_c)` with μ, σ² (biased) over N, H, W of this batch.
/// Differentiable in `x`, `gamma` and `beta`. Returns the statistics too, for the caller's
/// running averages.
pub fn batch_norm_act(
    x: &Tensor,
    gamma: &Tensor,
    beta: &Tensor,
    eps: f64,
    act: Activation,
) -> Result<(Tensor, BatchStats)> {
    let op = "batch_norm_act";
    let [n, c, h, w] = dims4(op, "input", x)?;
    same_dtype(op, x, gamma)?;
    same_dtype(op, x, beta)?;
    check_channel_vec(op, "gamma", gamma, c)?;
    check_channel_vec(op, "beta", beta, c)?;
    if n * h * w < 2 || eps.is_nan() || eps <= 0.0 {
        return Err(KernelError::Param {
            op,
            param: "input/eps",
            reason: format!(
                "needs ≥ 2 values per channel (got {}) and eps > 0 (got {eps})",
                n * h * w
            ),
        });
    }
    let stats = Arc::new(Mutex::new(None));
    let bn = BatchNormAct {
        eps,
        act,
        stats: stats.clone(),
    };
    let y = x
        .contiguous()?
        .apply_op3(&gamma.contiguous()?, &beta.contiguous()?, bn)?;
    let s = stats
        .lock()
        .map_err(|_| KernelError::Param {
            op,
            param: "statistics",
            reason: "a kernel thread panicked".into(),
        })?
        .clone()
        .ok_or(KernelError::Param {
            op,
            param: "statistics",
            reason: "the forward pass did not run".into(),
        })?;
    Ok((y, s))
}

/// `act(scale[c]·x + shift[c])`, differentiable in all three.
pub fn channel_affine_act(
    x: &Tensor,
    scale: &Tensor,
    shift: &Tensor,
    act: Activation,
) -> Result<Tensor> {
    let op = "channel_affine_act";
    let [_, c, _, _] = dims4(op, "input", x)?;
    same_dtype(op, x, scale)?;
    same_dtype(op, x, shift)?;
    check_channel_vec(op, "scale", scale, c)?;
    check_channel_vec(op, "shift", shift, c)?;
    Ok(x.contiguous()?.apply_op3(
        &scale.contiguous()?,
        &shift.contiguous()?,
        ChannelAffineAct { act },
    )?)
}

/// `act(x + bias[c])`, differentiable in both (a conv's bias and activation in one pass).
pub fn bias_act(x: &Tensor, bias: &Tensor, act: Activation) -> Result<Tensor> {
    let ones = Tensor::ones(bias.dims(), bias.dtype(), bias.device())?;
    channel_affine_act(x, &ones, bias, act)
}

#[derive(Debug, Clone)]
struct Saved {
    mean: Vec<f64>,
    rstd: Vec<f64>,
}

#[derive(Debug, Clone)]
struct BatchNormAct {
    eps: f64,
    act: Activation,
    /// Written by the forward pass: read by the caller (running statistics) and the backward.
    stats: Arc<Mutex<Option<BatchStats>>>,
}

fn nchw(l: &Layout) -> candle_core::Result<[usize; 3]> {
    let (n, c, h, w) = l.shape().dims4()?;
    Ok([n, c, h * w])
}

impl BatchNormAct {
    fn saved(&self) -> candle_core::Result<Saved> {
        let guard = self
            .stats
            .lock()
            .map_err(|_| candle_core::Error::Msg("batch_norm_act: poisoned statistics".into()))?;
        let s = guard.as_ref().ok_or_else(|| {
            candle_core::Error::Msg("batch_norm_act: backward before forward".into())
        })?;
        Ok(Saved {
            mean: s.mean.clone(),
            rstd: s.var.iter().map(|v| 1.0 / (v + self.eps).sqrt()).collect(),
        })
    }

    fn fwd<T: Float>(&self, x: &[T], gamma: &[T], beta: &[T], dims: [usize; 3]) -> Vec<T> {
        let (mean, var) = channel_stats(x, dims);
        let (a, b): (Vec<f64>, Vec<f64>) = (0..dims[1])
            .map(|ch| {
                let a = gamma[ch].to_f64() / (var[ch] + self.eps).sqrt();
                (a, beta[ch].to_f64() - mean[ch] * a)
            })
            .unzip();
        let y = affine_act(x, &a, &b, self.act, dims);
        if let Ok(mut s) = self.stats.lock() {
            *s = Some(BatchStats {
                mean,
                var,
                count: dims[0] * dims[2],
            });
        }
        y
    }
}

impl CustomOp3 for BatchNormAct {
    fn name(&self) -> &'static str {
        "spf-batch-norm-act"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        cpu_fwd3(self, "batch_norm_act", [(s1, l1), (s2, l2), (s3, l3)])
    }

    fn bwd(
        &self,
        x: &Tensor,
        gamma: &Tensor,
        beta: &Tensor,
        _y: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let s = self.saved()?;
        let g = to_f64_vec(gamma)?;
        let bt = to_f64_vec(beta)?;
        let a: Vec<f64> = g.iter().zip(&s.rstd).map(|(g, r)| g * r).collect();
        let b: Vec<f64> = (0..g.len()).map(|c| bt[c] - s.mean[c] * a[c]).collect();
        let op = AffineGrad {
            act: self.act,
            a,
            b,
            kind: GradKind::BatchNorm {
                mean: s.mean,
                rstd: s.rstd,
                gamma: g,
            },
        };
        unpack(x, &grad.contiguous()?, op)
    }
}

/// A per-channel op on (x, per-channel a, per-channel b), for either float type.
trait ChannelOp3 {
    fn run<T: Float>(&self, x: &[T], a: &[T], b: &[T], dims: [usize; 3]) -> Vec<T>;
}

impl ChannelOp3 for BatchNormAct {
    fn run<T: Float>(&self, x: &[T], gamma: &[T], beta: &[T], dims: [usize; 3]) -> Vec<T> {
        self.fwd(x, gamma, beta, dims)
    }
}

impl ChannelOp3 for ChannelAffineAct {
    fn run<T: Float>(&self, x: &[T], scale: &[T], shift: &[T], dims: [usize; 3]) -> Vec<T> {
        let a: Vec<f64> = scale.iter().map(|v| v.to_f64()).collect();
        let b: Vec<f64> = shift.iter().map(|v| v.to_f64()).collect();
        affine_act(x, &a, &b, self.act, dims)
    }
}

/// The f32/f64 dispatch of a [`ChannelOp3`]'s forward; the output has x's shape.
fn cpu_fwd3(
    o: &impl ChannelOp3,
    op: &'static str,
    [(s1, l1), (s2, l2), (s3, l3)]: [(&CpuStorage, &Layout); 3],
) -> candle_core::Result<(CpuStorage, Shape)> {
    let dims = nchw(l1)?;
    let out = match s1 {
        CpuStorage::F32(_) => o
            .run(
                data::<f32>(op, s1, l1)?,
                data::<f32>(op, s2, l2)?,
                data::<f32>(op, s3, l3)?,
                dims,
            )
            .into_storage(),
        CpuStorage::F64(_) => o
            .run(
                data::<f64>(op, s1, l1)?,
                data::<f64>(op, s2, l2)?,
                data::<f64>(op, s3, l3)?,
                dims,
            )
            .into_storage(),
        other => return Err(dtype_err(op, other).into()),
    };
    Ok((out, l1.shape().clone()))
}

#[derive(Debug, Clone, Copy)]
struct ChannelAffineAct {
    act: Activation,
}

impl CustomOp3 for ChannelAffineAct {
    fn name(&self) -> &'static str {
        "spf-channel-affine-act"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        cpu_fwd3(self, "channel_affine_act", [(s1, l1), (s2, l2), (s3, l3)])
    }

    fn bwd(
        &self,
        x: &Tensor,
        scale: &Tensor,
        shift: &Tensor,
        _y: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let op = AffineGrad {
            act: self.act,
            a: to_f64_vec(scale)?,
            b: to_f64_vec(shift)?,
            kind: GradKind::Affine,
        };
        unpack(x, &grad.contiguous()?, op)
    }
}

/// Run an [`AffineGrad`] on (x, dy) and split its packed output into (dx, d_first, d_second).
fn unpack(
    x: &Tensor,
    grad: &Tensor,
    op: AffineGrad,
) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
    let c = op.a.len();
    let total = x.elem_count();
    let packed = x.contiguous()?.apply_op2_no_bwd(grad, &op)?;
    let dx = packed.narrow(0, 0, total)?.reshape(x.shape())?;
    let d1 = packed.narrow(0, total, c)?;
    let d2 = packed.narrow(0, total + c, c)?;
    Ok((Some(dx), Some(d1), Some(d2)))
}

#[derive(Debug, Clone)]
enum GradKind {
    /// Gradients of (x, scale, shift).
    Affine,
    /// Gradients of (x, γ, β) through the batch statistics.
    BatchNorm {
        mean: Vec<f64>,
        rstd: Vec<f64>,
        gamma: Vec<f64>,
    },
}

/// Run a per-channel gradient kernel on (an NCHW operand, its output gradient of the same
/// shape) whose result packs the operand's gradient and `extra` per-channel values after it.
fn packed_grad(
    k: &impl PairKernel,
    op: &'static str,
    [(s1, l1), (s2, l2)]: [(&CpuStorage, &Layout); 2],
    extra: usize,
) -> candle_core::Result<(CpuStorage, Shape)> {
    if l2.shape() != l1.shape() {
        return Err(KernelError::Shape {
            op,
            what: "output gradient",
            got: l2.shape().dims().to_vec(),
            expected: format!("{:?}", l1.shape().dims()),
        }
        .into());
    }
    let out = run_pair(k, op, (s1, l1), (s2, l2))?;
    Ok((out, Shape::from(l1.shape().elem_count() + extra)))
}

/// (x, dy) → packed [dx | d scale-or-γ | d shift-or-β] of `act(a[c]·x + b[c])`.
#[derive(Debug, Clone)]
struct AffineGrad {
    act: Activation,
    a: Vec<f64>,
    b: Vec<f64>,
    kind: GradKind,
}

impl AffineGrad {
    fn run<T: Float>(&self, x: &[T], dy: &[T], dims: [usize; 3]) -> Vec<T> {
        let m = (dims[0] * dims[2]) as f64;
        match &self.kind {
            GradKind::Affine => affine_act_grad(
                x,
                dy,
                &self.a,
                &self.b,
                self.act,
                dims,
                // u = x, dx = a·g
                |_| (0.0, 1.0),
                |ch, _| [self.a[ch], 0.0, 0.0],
            ),
            GradKind::BatchNorm { mean, rstd, gamma } => affine_act_grad(
                x,
                dy,
                &self.a,
                &self.b,
                self.act,
                dims,
                // u = x̂ = (x − μ)·rstd
                |ch| (mean[ch], rstd[ch]),
                // dx = γ·rstd·(g − Σg/m − x̂·Σg·x̂/m)
                //    = γ·rstd·g − γ·rstd²·(Σg·x̂/m)·(x − μ) − γ·rstd·Σg/m
                |ch, [sgx, sg]| {
                    let k = gamma[ch] * rstd[ch];
                    [k, -k * rstd[ch] * sgx / m, -k * sg / m]
                },
            ),
        }
    }
}

impl PairKernel for (&AffineGrad, [usize; 3]) {
    fn run<T: Float>(&self, x: &[T], dy: &[T]) -> Vec<T> {
        self.0.run(x, dy, self.1)
    }
}

impl CustomOp2 for AffineGrad {
    fn name(&self) -> &'static str {
        "spf-channel-affine-act-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let dims = nchw(l1)?;
        packed_grad(
            &(self, dims),
            "channel affine gradient",
            [(s1, l1), (s2, l2)],
            2 * dims[1],
        )
    }
}

/// (y, dy) → packed [dz (N·C·H·W) | Σ dz per channel (C)] for `y = act(z)`, with act'(z) read
/// from the output y ([`Activation::derivative_from_output`]): the backward of an op that keeps
/// only its activated output (`conv::conv2d_bias_act_train`). One pass per plane, parallel over
/// channels; the sums in f64 lanes, as [`affine_act_grad`]'s.
#[derive(Debug, Clone, Copy)]
pub(crate) struct OutputActGrad {
    pub act: Activation,
}

impl OutputActGrad {
    fn run<T: Float>(&self, y: &[T], dy: &[T], [n, c, hw]: [usize; 3]) -> Vec<T> {
        const L: usize = 8;
        let total = n * c * hw;
        let mut out = uninit::<T>(total + c);
        let ptr = SyncPtr(out.as_mut_ptr().cast::<T>());
        let sums: Vec<f64> = (0..c)
            .into_par_iter()
            .map(|ch| {
                let mut s = [0f64; L];
                per_activation!(self.act, act, {
                    for i in 0..n {
                        let (yp, gp) = (plane(y, i, ch, c, hw), plane(dy, i, ch, c, hw));
                        // SAFETY: plane (i, ch) of dz is this channel's task's alone.
                        let dz = unsafe {
                            std::slice::from_raw_parts_mut(
                                ptr.get().add((i * c + ch) * hw).cast::<MaybeUninit<T>>(),
                                hw,
                            )
                        };
                        let mut d = dz.chunks_exact_mut(L);
                        let (mut yc, mut gc) = (yp.chunks_exact(L), gp.chunks_exact(L));
                        for ((d8, y8), g8) in (&mut d).zip(&mut yc).zip(&mut gc) {
                            for l in 0..L {
                                let g = g8[l] * act.derivative_from_output(y8[l]);
                                d8[l].write(g);
                                s[l] += g.to_f64();
                            }
                        }
                        let rest = d.into_remainder().iter_mut().zip(yc.remainder());
                        for (l, ((d, &yv), &gv)) in rest.zip(gc.remainder()).enumerate() {
                            let g = gv * act.derivative_from_output(yv);
                            d.write(g);
                            s[l] += g.to_f64();
                        }
                    }
                });
                s.iter().sum::<f64>()
            })
            .collect();
        for (ch, s) in sums.iter().enumerate() {
            out[total + ch].write(T::from_f64(*s));
        }
        // SAFETY: every plane of dz and every channel's sum were written.
        unsafe { assume_init(out) }
    }
}

impl PairKernel for (&OutputActGrad, [usize; 3]) {
    fn run<T: Float>(&self, y: &[T], dy: &[T]) -> Vec<T> {
        self.0.run(y, dy, self.1)
    }
}

impl CustomOp2 for OutputActGrad {
    fn name(&self) -> &'static str {
        "spf-output-act-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let dims = nchw(l1)?;
        let op = "activation gradient from the output";
        packed_grad(&(self, dims), op, [(s1, l1), (s2, l2)], dims[1])
    }
}
