//! Building blocks shared by the encoders and the decoder: a convolution with its own padding
//! rule, batch normalisation, activations.

use candle_core::{ModuleT, Tensor};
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
}

/// Batch normalisation over channels (`weight`, `bias`, `running_mean`, `running_var`); batch
/// statistics and running-average updates in training, running statistics in inference.
#[derive(Debug, Clone)]
pub struct BatchNorm(candle_nn::BatchNorm);

impl BatchNorm {
    /// Create (or load) from `vb`, with `eps` (EfficientNet: 1e-3) and PyTorch's momentum 0.1.
    pub fn new(vb: VarBuilder, channels: usize, eps: f64) -> Result<Self> {
        let cfg = candle_nn::BatchNormConfig {
            eps,
            remove_mean: true,
            affine: true,
            momentum: 0.1,
        };
        candle_nn::batch_norm(channels, cfg, vb)
            .map(BatchNorm)
            .ctx("batch norm")
    }

    /// Apply; `train` selects batch statistics (and updates the running ones).
    pub fn forward_t(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        self.0.forward_t(x, train).ctx("batch norm")
    }
}

/// Global average pooling to [N, C, 1, 1].
pub fn global_avg_pool(x: &Tensor) -> Result<Tensor> {
    x.mean_keepdim(3)
        .and_then(|y| y.mean_keepdim(2))
        .ctx("global average pool")
}
