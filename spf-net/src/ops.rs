//! The one place where the networks call convolutions and resampling, so that the kernels of
//! issue 6 (`spf-kernels`) replace candle's built-ins for every model at once.

use candle_core::{DType, Tensor};

use crate::error::{CandleContext, Result};
use crate::layers::Activation;

/// Geometry of a 2-D convolution.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConvSpec {
    /// Stride (rows, cols).
    pub stride: [usize; 2],
    /// Dilation (rows, cols).
    pub dilation: [usize; 2],
    /// Zero padding (top, bottom, left, right); asymmetric for TF "SAME".
    pub padding: [usize; 4],
    /// Channel groups (1 = dense, C = depthwise).
    pub groups: usize,
}

impl ConvSpec {
    /// Symmetric padding `pad`, stride `stride`, no dilation, dense.
    pub fn new(pad: usize, stride: usize) -> Self {
        ConvSpec {
            stride: [stride, stride],
            dilation: [1, 1],
            padding: [pad; 4],
            groups: 1,
        }
    }

    /// With `groups` channel groups.
    pub fn groups(mut self, groups: usize) -> Self {
        self.groups = groups;
        self
    }

    /// TensorFlow "SAME" padding for a `kernel` at `stride` on an `in_hw` input: the output is
    /// ceil(in / stride) and the extra padding goes to the bottom/right.
    pub fn same(kernel: [usize; 2], stride: [usize; 2], in_hw: [usize; 2], groups: usize) -> Self {
        let pad = |k: usize, s: usize, n: usize| {
            let out = n.div_ceil(s);
            let total = ((out - 1) * s + k).saturating_sub(n);
            (total / 2, total - total / 2)
        };
        let (t, b) = pad(kernel[0], stride[0], in_hw[0]);
        let (l, r) = pad(kernel[1], stride[1], in_hw[1]);
        ConvSpec {
            stride,
            dilation: [1, 1],
            padding: [t, b, l, r],
            groups,
        }
    }
}

impl ConvSpec {
    fn kernels(&self) -> spf_kernels::Conv2dSpec {
        spf_kernels::Conv2dSpec {
            stride: self.stride,
            dilation: self.dilation,
            padding: self.padding,
            groups: self.groups,
        }
    }
}

/// The spf kernels serve f32/f64 tensors on the CPU; anything else takes candle's built-ins.
fn on_kernels(x: &Tensor) -> bool {
    x.device().is_cpu() && matches!(x.dtype(), DType::F32 | DType::F64)
}

fn kernel_ctx<T>(r: spf_kernels::Result<T>, ctx: &str) -> Result<T> {
    r.map_err(candle_core::Error::from).ctx(ctx)
}

/// `x` \[N, Cin, H, W\] ⊛ `weight` \[Cout, Cin/groups, kh, kw\] (+ `bias` \[Cout\]),
/// differentiable.
pub fn conv2d(
    x: &Tensor,
    weight: &Tensor,
    bias: Option<&Tensor>,
    spec: &ConvSpec,
) -> Result<Tensor> {
    let ctx = "conv2d";
    let y = if on_kernels(x) {
        kernel_ctx(spf_kernels::conv2d(x, weight, &spec.kernels()), ctx)?
    } else {
        conv2d_builtin(x, weight, spec)?
    };
    match bias {
        Some(bias) => y
            .broadcast_add(&bias.reshape((1, (), 1, 1)).ctx(ctx)?)
            .ctx(ctx),
        None => Ok(y),
    }
}

/// Inference-only `act(conv2d(x, weight) + bias)` in one pass on the CPU (no gradient flows);
/// other devices compose candle's built-ins.
pub fn conv2d_bias_act(
    x: &Tensor,
    weight: &Tensor,
    bias: Option<&Tensor>,
    act: Activation,
    spec: &ConvSpec,
) -> Result<Tensor> {
    let ctx = "conv2d_bias_act";
    if on_kernels(x) {
        return kernel_ctx(
            spf_kernels::conv2d_bias_act(x, weight, bias, act.kernel(), &spec.kernels()),
            ctx,
        );
    }
    act.apply(&conv2d(x, weight, bias, spec)?)
}

/// `act(conv2d(x, weight) + bias)`, differentiable: on the CPU one kernel forward that keeps
/// only the activated output, and a backward that takes act' from it
/// (`spf_kernels::conv2d_bias_act_train`); other devices compose candle's built-ins.
pub fn conv2d_bias_act_train(
    x: &Tensor,
    weight: &Tensor,
    bias: &Tensor,
    act: Activation,
    spec: &ConvSpec,
) -> Result<Tensor> {
    if on_kernels(x) {
        return kernel_ctx(
            spf_kernels::conv2d_bias_act_train(x, weight, bias, act.kernel(), &spec.kernels()),
            "conv2d_bias_act_train",
        );
    }
    act.apply(&conv2d(x, weight, Some(bias), spec)?)
}

/// `cat([resize_nearest(x, H, W), skip], 1)` with (H, W) the skip's size, differentiable: on
/// the CPU one kernel each way that writes the upsampled channels straight into the
/// concatenation (`spf_kernels::upsample_nearest_cat`; the same values as the composition),
/// elsewhere the composition.
pub fn upsample_cat(x: &Tensor, skip: &Tensor) -> Result<Tensor> {
    let (_, _, h, w) = skip.dims4().ctx("upsample_cat skip")?;
    if on_kernels(x) && skip.device().is_cpu() {
        return kernel_ctx(spf_kernels::upsample_nearest_cat(x, skip), "upsample_cat");
    }
    cat_channels(&resize_nearest(x, h, w)?, skip)
}

/// `cat([a, b], 1)`, differentiable: one parallel copy each way on the CPU (candle's cat copies
/// on one thread), candle's cat elsewhere.
pub fn cat_channels(a: &Tensor, b: &Tensor) -> Result<Tensor> {
    kernel_ctx(spf_kernels::cat_channels(a, b), "cat_channels")
}

/// `act(scale[c]·x + shift[c])`, differentiable (one kernel each way on the CPU).
pub fn channel_affine_act(
    x: &Tensor,
    scale: &Tensor,
    shift: &Tensor,
    act: Activation,
) -> Result<Tensor> {
    let ctx = "channel_affine_act";
    if on_kernels(x) {
        return kernel_ctx(
            spf_kernels::channel_affine_act(x, scale, shift, act.kernel()),
            ctx,
        );
    }
    let r = |t: &Tensor| t.reshape((1, (), 1, 1)).ctx(ctx);
    let (scale, shift) = (r(scale)?, r(shift)?);
    act.apply(
        &x.broadcast_mul(&scale)
            .and_then(|y| y.broadcast_add(&shift))
            .ctx(ctx)?,
    )
}

/// Training-mode batch norm + activation with the batch statistics, on the CPU kernels
/// (`None` elsewhere: the caller composes candle's).
pub fn batch_norm_act(
    x: &Tensor,
    gamma: &Tensor,
    beta: &Tensor,
    eps: f64,
    act: Activation,
) -> Result<Option<(Tensor, spf_kernels::BatchStats)>> {
    if !on_kernels(x) {
        return Ok(None);
    }
    kernel_ctx(
        spf_kernels::batch_norm_act(x, gamma, beta, eps, act.kernel()),
        "batch_norm_act",
    )
    .map(Some)
}

/// candle's own convolution (devices other than the CPU).
fn conv2d_builtin(x: &Tensor, weight: &Tensor, spec: &ConvSpec) -> Result<Tensor> {
    let [t, b, l, r] = spec.padding;
    let ctx = "conv2d";
    let (x, pad) = if t == b && l == r && t == l {
        (x.clone(), t)
    } else {
        let x = x.pad_with_zeros(2, t, b).ctx(ctx)?;
        (x.pad_with_zeros(3, l, r).ctx(ctx)?, 0)
    };
    if spec.stride[0] != spec.stride[1] || spec.dilation[0] != spec.dilation[1] {
        return Err(crate::NetError::BadConfig {
            field: "conv stride/dilation".into(),
            reason: format!(
                "unequal row/col values {:?} {:?}",
                spec.stride, spec.dilation
            ),
        });
    }
    x.conv2d(weight, pad, spec.stride[0], spec.dilation[0], spec.groups)
        .ctx(ctx)
}

/// Nearest-neighbour resize to `out_h` × `out_w` (PyTorch's `nearest`: src = ⌊dst·in/out⌋).
pub fn resize_nearest(x: &Tensor, out_h: usize, out_w: usize) -> Result<Tensor> {
    let (_, _, h, w) = x.dims4().ctx("resize_nearest")?;
    if (h, w) == (out_h, out_w) {
        return Ok(x.clone());
    }
    if on_kernels(x) {
        return kernel_ctx(
            spf_kernels::resize_nearest(x, out_h, out_w),
            "resize_nearest",
        );
    }
    let idx = |n_in: usize, n_out: usize| -> Result<Tensor> {
        let v: Vec<u32> = (0..n_out).map(|d| ((d * n_in) / n_out) as u32).collect();
        Tensor::from_vec(v, n_out, x.device()).ctx("resize_nearest")
    };
    let rows = idx(h, out_h)?;
    let cols = idx(w, out_w)?;
    x.index_select(&rows, 2)
        .and_then(|y| y.index_select(&cols, 3))
        .ctx("resize_nearest")
}

/// Bilinear resize to `out_h` × `out_w` (PyTorch's `bilinear`, `align_corners` either way);
/// CPU only (spf-kernels).
pub fn resize_bilinear(
    x: &Tensor,
    out_h: usize,
    out_w: usize,
    align_corners: bool,
) -> Result<Tensor> {
    kernel_ctx(
        spf_kernels::resize_bilinear(x, out_h, out_w, align_corners),
        "resize_bilinear",
    )
}

/// Max pooling (`kernel`, `stride`, padding `pad` that never wins), PyTorch semantics, with a
/// correct backward; other devices than the CPU use candle's (unpadded only).
pub fn max_pool2d(x: &Tensor, kernel: usize, stride: usize, pad: usize) -> Result<Tensor> {
    if on_kernels(x) {
        return kernel_ctx(
            spf_kernels::max_pool2d(x, [kernel; 2], [stride; 2], [pad; 2]),
            "max_pool2d",
        );
    }
    if pad != 0 {
        return Err(crate::NetError::BadConfig {
            field: "max_pool2d padding".into(),
            reason: format!("{pad} needs the CPU kernels"),
        });
    }
    x.max_pool2d_with_stride(kernel, stride).ctx("max_pool2d")
}
