//! Building blocks shared by the encoders and the decoder: a convolution with its own padding
//! rule, batch normalisation, activations.

use candle_core::{DType, ModuleT, Tensor, Var};
use candle_nn::VarBuilder;
use serde::{Deserialize, Serialize};

use crate::error::{CandleContext, Result};
use crate::ops::{self, ConvSpec};

/// Activation functions used by the SPF networks.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Activation {
    /// y = x.
    Identity,
    /// max(x, 0).
    Relu,
    /// min(max(x, 0), 6) (EfficientNet-Lite).
    Relu6,
    /// x for x ≥ 0, slope·x otherwise (the SPF decoder: 0.01).
    LeakyRelu(f32),
    /// x·σ(x), "swish" (EfficientNet-B*).
    Silu,
}

impl Activation {
    /// Apply to `x`.
    pub fn apply(self, x: &Tensor) -> Result<Tensor> {
        let ctx = "activation";
        match self {
            Activation::Identity => Ok(x.clone()),
            Activation::Relu => x.relu().ctx(ctx),
            Activation::Relu6 => x.clamp(0f32, 6f32).ctx(ctx),
            Activation::LeakyRelu(slope) => {
                // max(x, slope·x) for 0 ≤ slope ≤ 1: differentiable through candle's maximum.
                x.maximum(&(x * slope as f64).ctx(ctx)?).ctx(ctx)
            }
            Activation::Silu => x.silu().ctx(ctx),
        }
    }

    /// The same activation in spf-kernels' terms (the fused epilogues).
    pub fn kernel(self) -> spf_kernels::Activation {
        match self {
            Activation::Identity => spf_kernels::Activation::None,
            Activation::Relu => spf_kernels::Activation::Relu,
            Activation::Relu6 => spf_kernels::Activation::Relu6,
            Activation::LeakyRelu(s) => spf_kernels::Activation::LeakyRelu(s),
            Activation::Silu => spf_kernels::Activation::Silu,
        }
    }
}

/// How a convolution pads its input.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Padding {
    /// Symmetric zero padding of this many pixels.
    Fixed(usize),
    /// TensorFlow "SAME" (output = ⌈in/stride⌉, extra pixel at the bottom/right), computed per
    /// input size.
    Same,
}

/// A 2-D convolution whose tensors are `weight` [Cout, Cin/groups, k, k] and optional `bias`.
#[derive(Debug, Clone)]
pub struct Conv2d {
    /// Filters.
    pub weight: Tensor,
    /// Per-output-channel bias.
    pub bias: Option<Tensor>,
    /// Kernel size.
    pub kernel: usize,
    /// Stride.
    pub stride: usize,
    /// Padding rule.
    pub padding: Padding,
    /// Channel groups.
    pub groups: usize,
}

impl Conv2d {
    /// Create (or load) from `vb` (`weight`, and `bias` if `bias`). New weights are
    /// Kaiming-uniform initialised, as PyTorch's default.
    pub fn new(
        vb: VarBuilder,
        c_in: usize,
        c_out: usize,
        kernel: usize,
        stride: usize,
        padding: Padding,
        groups: usize,
        bias: bool,
    ) -> Result<Self> {
        let fan_in = (c_in / groups * kernel * kernel) as f64;
        let bound = 1.0 / fan_in.sqrt();
        let weight = vb
            .get_with_hints(
                (c_out, c_in / groups, kernel, kernel),
                "weight",
                candle_nn::Init::Uniform {
                    lo: -bound,
                    up: bound,
                },
            )
            .ctx("conv weight")?;
        let bias = if bias {
            Some(
                vb.get_with_hints(
                    c_out,
                    "bias",
                    candle_nn::Init::Uniform {
                        lo: -bound,
                        up: bound,
                    },
                )
                .ctx("conv bias")?,
            )
        } else {
            None
        };
        Ok(Conv2d {
            weight,
            bias,
            kernel,
            stride,
            padding,
            groups,
        })
    }

    /// The convolution geometry for an input of `in_hw`.
    pub fn spec(&self, in_hw: [usize; 2]) -> ConvSpec {
        match self.padding {
            Padding::Fixed(p) => ConvSpec::new(p, self.stride).groups(self.groups),
            Padding::Same => ConvSpec::same([self.kernel; 2], [self.stride; 2], in_hw, self.groups),
        }
    }

    /// Output channels.
    pub fn out_channels(&self) -> usize {
        self.weight.dims()[0]
    }

    /// Apply to `x` [N, C, H, W].
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let (_, _, h, w) = x.dims4().ctx("conv input")?;
        ops::conv2d(x, &self.weight, self.bias.as_ref(), &self.spec([h, w]))
    }

    /// `act(conv(x) + bias)`: one kernel, in training differentiable (`ops::
    /// conv2d_bias_act_train`), in inference without a gradient.
    pub fn forward_act(&self, x: &Tensor, act: Activation, train: bool) -> Result<Tensor> {
        let (_, _, h, w) = x.dims4().ctx("conv input")?;
        let spec = self.spec([h, w]);
        if !train {
            return ops::conv2d_bias_act(x, &self.weight, self.bias.as_ref(), act, &spec);
        }
        match &self.bias {
            Some(b) => ops::conv2d_bias_act_train(x, &self.weight, b, act, &spec),
            None => act.apply(&ops::conv2d(x, &self.weight, None, &spec)?),
        }
    }
}

/// Batch normalisation over channels (`weight`, `bias`, `running_mean`, `running_var`); batch
/// statistics and running-average updates (PyTorch's: momentum 0.1, unbiased batch variance) in
/// training, running statistics in inference.
#[derive(Debug, Clone)]
pub struct BatchNorm {
    weight: Tensor,
    bias: Tensor,
    running_mean: Var,
    running_var: Var,
    eps: f64,
    momentum: f64,
    /// candle's own, sharing the tensors above: the path off the CPU kernels.
    builtin: candle_nn::BatchNorm,
}

impl BatchNorm {
    /// Create (or load) from `vb`, with `eps` (EfficientNet: 1e-3) and PyTorch's momentum 0.1.
    pub fn new(vb: VarBuilder, channels: usize, eps: f64) -> Result<Self> {
        let ctx = "batch norm";
        let get = |name, init| vb.get_with_hints(channels, name, init).ctx(ctx);
        let running_mean = get("running_mean", candle_nn::Init::Const(0.0))?;
        let running_var = get("running_var", candle_nn::Init::Const(1.0))?;
        let weight = get("weight", candle_nn::Init::Const(1.0))?;
        let bias = get("bias", candle_nn::Init::Const(0.0))?;
        let momentum = 0.1;
        // `Var::from_tensor` shares the store's variables (they are variables already), so
        // running-average updates land in the checkpoint.
        let running_mean = Var::from_tensor(&running_mean).ctx(ctx)?;
        let running_var = Var::from_tensor(&running_var).ctx(ctx)?;
        let builtin = candle_nn::BatchNorm::new_with_momentum(
            channels,
            running_mean.as_tensor().clone(),
            running_var.as_tensor().clone(),
            weight.clone(),
            bias.clone(),
            eps,
            momentum,
        )
        .ctx(ctx)?;
        Ok(BatchNorm {
            weight,
            bias,
            running_mean,
            running_var,
            eps,
            momentum,
            builtin,
        })
    }

    /// Apply; `train` selects batch statistics (and updates the running ones).
    pub fn forward_t(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        self.forward_act(x, Activation::Identity, train)
    }

    /// `act(bn(x))`, one kernel each way on the CPU.
    pub fn forward_act(&self, x: &Tensor, act: Activation, train: bool) -> Result<Tensor> {
        let ctx = "batch norm";
        if !train {
            let (scale, shift) = self.inference_affine()?;
            return ops::channel_affine_act(x, &scale, &shift, act);
        }
        match ops::batch_norm_act(x, &self.weight, &self.bias, self.eps, act)? {
            Some((y, stats)) => {
                let m = stats.count as f64;
                let dev = x.device();
                let blend = |var: &Var, batch: Vec<f64>| -> Result<()> {
                    let batch = Tensor::from_vec(batch, var.dims(), dev)
                        .and_then(|t| t.to_dtype(var.dtype()))
                        .ctx(ctx)?;
                    let new = ((var.as_tensor() * (1.0 - self.momentum)).ctx(ctx)?
                        + (batch * self.momentum).ctx(ctx)?)
                    .ctx(ctx)?;
                    var.set(&new).ctx(ctx)
                };
                blend(&self.running_mean, stats.mean)?;
                let unbiased = stats.var.iter().map(|v| v * m / (m - 1.0)).collect();
                blend(&self.running_var, unbiased)?;
                Ok(y)
            }
            None => act.apply(&self.builtin.forward_t(x, true).ctx(ctx)?),
        }
    }

    /// The inference map as `x·scale + shift` per channel: scale = γ/√(σ²_run + eps),
    /// shift = β − μ_run·scale (detached from the graph).
    pub fn inference_affine(&self) -> Result<(Tensor, Tensor)> {
        let ctx = "batch norm inference";
        let var = self.running_var.as_detached_tensor();
        let scale = (self.weight.detach()
            / (var.to_dtype(DType::F64).ctx(ctx)? + self.eps)
                .and_then(|v| v.sqrt())
                .and_then(|v| v.to_dtype(self.weight.dtype()))
                .ctx(ctx)?)
        .ctx(ctx)?;
        let shift = (self.bias.detach()
            - (self.running_mean.as_detached_tensor() * &scale).ctx(ctx)?)
        .ctx(ctx)?;
        Ok((scale, shift))
    }
}

/// `act(bn(conv(x)))`. In training: the convolution, then [`BatchNorm::forward_act`]. In
/// inference the batch norm is folded into the filters (w·scale per output channel, bias
/// shift + conv bias·scale) and the three run as one kernel.
pub fn conv_bn_act(
    conv: &Conv2d,
    bn: &BatchNorm,
    act: Activation,
    x: &Tensor,
    train: bool,
) -> Result<Tensor> {
    if train {
        return bn.forward_act(&conv.forward(x)?, act, true);
    }
    let ctx = "conv + batch norm (folded)";
    let (_, _, h, w) = x.dims4().ctx("conv input")?;
    let (scale, shift) = bn.inference_affine()?;
    let weight = conv
        .weight
        .detach()
        .broadcast_mul(&scale.reshape(((), 1, 1, 1)).ctx(ctx)?)
        .ctx(ctx)?;
    let bias = match &conv.bias {
        Some(b) => ((b.detach() * &scale).ctx(ctx)? + shift).ctx(ctx)?,
        None => shift,
    };
    ops::conv2d_bias_act(x, &weight, Some(&bias), act, &conv.spec([h, w]))
}

/// Global average pooling to [N, C, 1, 1].
pub fn global_avg_pool(x: &Tensor) -> Result<Tensor> {
    x.mean_keepdim(3)
        .and_then(|y| y.mean_keepdim(2))
        .ctx("global average pool")
}
