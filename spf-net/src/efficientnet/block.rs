//! The EfficientNet building blocks: the stem (conv3×3/2 + BN + activation) and the MBConv
//! block, with the checkpoint names of `efficientnet_pytorch` / `efficientnet-lite-pytorch`.

use candle_core::Tensor;
use candle_nn::VarBuilder;

use super::config::{BlockConfig, EfficientNetConfig};
use crate::error::{CandleContext, Result};
use crate::layers::{Activation, BatchNorm, Conv2d, Padding, conv_bn_act, global_avg_pool};

/// The stem: `_conv_stem` (3×3, stride 2, TF "SAME", no bias) → `_bn0` → activation.
#[derive(Debug, Clone)]
pub struct Stem {
    conv: Conv2d,
    bn: BatchNorm,
    activation: Activation,
}

impl Stem {
    /// Create (or load) from `vb` (the network root: `_conv_stem.weight`, `_bn0.*`).
    pub fn new(vb: VarBuilder, config: &EfficientNetConfig, in_channels: usize) -> Result<Self> {
        Ok(Stem {
            conv: Conv2d::new(
                vb.pp("_conv_stem"),
                in_channels,
                config.stem_channels,
                3,
                2,
                Padding::Same,
                1,
                false,
            )?,
            bn: BatchNorm::new(vb.pp("_bn0"), config.stem_channels, config.bn_eps)?,
            activation: config.activation,
        })
    }

    /// Apply to `x` [N, C_in, H, W] → [N, C_stem, ⌈H/2⌉, ⌈W/2⌉].
    pub fn forward_t(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        conv_bn_act(&self.conv, &self.bn, self.activation, x, train)
    }
}

/// Squeeze-excite: global average pool → `_se_reduce` (1×1, bias) → activation →
/// `_se_expand` (1×1, bias) → sigmoid → channel-wise scale.
#[derive(Debug, Clone)]
struct SqueezeExcite {
    reduce: Conv2d,
    expand: Conv2d,
}

/// Mobile inverted bottleneck (MBConv): `_expand_conv` 1×1 + `_bn0` + act (when expand > 1),
/// `_depthwise_conv` k×k/stride + `_bn1` + act, squeeze-excite (B), `_project_conv` 1×1 +
/// `_bn2` (no activation), plus the input when stride 1 and the channels agree.
///
/// Drop-connect (stochastic depth, rate 0.2 scaled by block index in the packages) is NOT
/// applied in training: the forward pass is deterministic in both modes.
#[derive(Debug, Clone)]
pub struct MbConv {
    config: BlockConfig,
    expand: Option<(Conv2d, BatchNorm)>,
    depthwise: Conv2d,
    bn1: BatchNorm,
    se: Option<SqueezeExcite>,
    project: Conv2d,
    bn2: BatchNorm,
}

impl MbConv {
    /// Create (or load) from `vb` (the block's prefix, `_blocks.{index}`).
    pub fn new(vb: VarBuilder, config: &BlockConfig) -> Result<Self> {
        let c = config;
        let hidden = c.hidden_channels();
        let expand = if c.expand != 1 {
            Some((
                Conv2d::new(
                    vb.pp("_expand_conv"),
                    c.in_channels,
                    hidden,
                    1,
                    1,
                    Padding::Fixed(0),
                    1,
                    false,
                )?,
                BatchNorm::new(vb.pp("_bn0"), hidden, c.bn_eps)?,
            ))
        } else {
            None
        };
        let depthwise = Conv2d::new(
            vb.pp("_depthwise_conv"),
            hidden,
            hidden,
            c.kernel,
            c.stride,
            Padding::Same,
            hidden,
            false,
        )?;
        let bn1 = BatchNorm::new(vb.pp("_bn1"), hidden, c.bn_eps)?;
        let se = match c.se_channels {
            Some(se) => Some(SqueezeExcite {
                reduce: Conv2d::new(
                    vb.pp("_se_reduce"),
                    hidden,
                    se,
                    1,
                    1,
                    Padding::Fixed(0),
                    1,
                    true,
                )?,
                expand: Conv2d::new(
                    vb.pp("_se_expand"),
                    se,
                    hidden,
                    1,
                    1,
                    Padding::Fixed(0),
                    1,
                    true,
                )?,
            }),
            None => None,
        };
        let project = Conv2d::new(
            vb.pp("_project_conv"),
            hidden,
            c.out_channels,
            1,
            1,
            Padding::Fixed(0),
            1,
            false,
        )?;
        let bn2 = BatchNorm::new(vb.pp("_bn2"), c.out_channels, c.bn_eps)?;
        Ok(MbConv {
            config: *config,
            expand,
            depthwise,
            bn1,
            se,
            project,
            bn2,
        })
    }

    /// The block's configuration.
    pub fn config(&self) -> &BlockConfig {
        &self.config
    }

    /// Apply to `x` [N, C_in, H, W] → [N, C_out, ⌈H/s⌉, ⌈W/s⌉].
    pub fn forward_t(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        let act = self.config.activation;
        let mut y = x.clone();
        if let Some((conv, bn)) = &self.expand {
            y = conv_bn_act(conv, bn, act, &y, train)?;
        }
        y = conv_bn_act(&self.depthwise, &self.bn1, act, &y, train)?;
        if let Some(se) = &self.se {
            let s = global_avg_pool(&y)?;
            let s = act.apply(&se.reduce.forward(&s)?)?;
            let s = candle_nn::ops::sigmoid(&se.expand.forward(&s)?).ctx("squeeze-excite")?;
            y = y.broadcast_mul(&s).ctx("squeeze-excite")?;
        }
        y = conv_bn_act(&self.project, &self.bn2, Activation::Identity, &y, train)?;
        if self.config.has_skip() {
            y = (y + x).ctx("mbconv skip")?;
        }
        Ok(y)
    }
}
