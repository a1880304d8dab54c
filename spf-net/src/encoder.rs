//! The encoder interface of the SPF U-Net: an image-to-features network tapped at strides 2, 4,
//! 8, 16 and 32 (reference notes B1), and the small plain-convolution encoder used by tests and
//! the `quick` preset.

use candle_core::Tensor;
use candle_nn::VarBuilder;

use crate::error::{CandleContext, Result};
use crate::layers::{Activation, BatchNorm, Conv2d, Padding, conv_bn_act};

/// Encoder features, finest first: `taps[i]` has stride 2^(i+1) relative to the input; the
/// last one (stride 32) is the bottleneck.
#[derive(Debug, Clone)]
pub struct Features {
    /// [N, C_i, H_i, W_i] per tap, strides 2, 4, 8, 16, 32.
    pub taps: Vec<Tensor>,
}

/// An encoder of the SPF U-Net.
pub trait Encoder: Send + Sync {
    /// Input channels (4: RGB + LiDAR range).
    fn in_channels(&self) -> usize;
    /// Channels of each tap, finest first (strides 2, 4, 8, 16, 32).
    fn tap_channels(&self) -> Vec<usize>;
    /// Run on `x` [N, in_channels, H, W]; `train` selects batch statistics in batch norms.
    fn forward_t(&self, x: &Tensor, train: bool) -> Result<Features>;
    /// Name of the first convolution's filters [C_out, in_channels, k, k] in the encoder's
    /// variables (the one that reads the input channels).
    fn stem_weight_name(&self) -> &'static str;
}

/// conv3×3 (stride 1 or 2) + BN + ReLU.
#[derive(Debug, Clone)]
struct ConvBnAct {
    conv: Conv2d,
    bn: BatchNorm,
}

impl ConvBnAct {
    fn new(vb: VarBuilder, c_in: usize, c_out: usize, stride: usize) -> Result<Self> {
        Ok(ConvBnAct {
            conv: Conv2d::new(
                vb.pp("conv"),
                c_in,
                c_out,
                3,
                stride,
                Padding::Fixed(1),
                1,
                false,
            )?,
            bn: BatchNorm::new(vb.pp("bn"), c_out, 1e-5)?,
        })
    }

    fn forward_t(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        conv_bn_act(&self.conv, &self.bn, Activation::Relu, x, train)
    }
}

/// A plain convolutional encoder: five stages, each a stride-2 conv3×3+BN+ReLU followed by
/// `depth - 1` stride-1 ones; stage i has `widths[i]` channels. Small and fast: tests, CI.
#[derive(Debug, Clone)]
pub struct PlainEncoder {
    in_channels: usize,
    widths: Vec<usize>,
    stages: Vec<Vec<ConvBnAct>>,
}

impl PlainEncoder {
    /// Build (or load) from `vb` (names `stages.I.J.conv.weight`, `stages.I.J.bn.*`).
    pub fn new(vb: VarBuilder, in_channels: usize, widths: &[usize], depth: usize) -> Result<Self> {
        if widths.len() != 5 || depth == 0 {
            return Err(crate::NetError::BadConfig {
                field: "plain encoder".into(),
                reason: format!("needs 5 stage widths and depth ≥ 1, got {widths:?} × {depth}"),
            });
        }
        let mut stages = Vec::new();
        let mut c_in = in_channels;
        for (i, &c) in widths.iter().enumerate() {
            let vb_s = vb.pp("stages").pp(i);
            let mut stage = Vec::new();
            for j in 0..depth {
                let stride = if j == 0 { 2 } else { 1 };
                stage.push(ConvBnAct::new(vb_s.pp(j), c_in, c, stride)?);
                c_in = c;
            }
            stages.push(stage);
        }
        Ok(PlainEncoder {
            in_channels,
            widths: widths.to_vec(),
            stages,
        })
    }
}

impl Encoder for PlainEncoder {
    fn in_channels(&self) -> usize {
        self.in_channels
    }

    fn stem_weight_name(&self) -> &'static str {
        "stages.0.0.conv.weight"
    }

    fn tap_channels(&self) -> Vec<usize> {
        self.widths.clone()
    }

    fn forward_t(&self, x: &Tensor, train: bool) -> Result<Features> {
        x.dims4().ctx("plain encoder input")?;
        let mut taps = Vec::with_capacity(5);
        let mut y = x.clone();
        for stage in &self.stages {
            for layer in stage {
                y = layer.forward_t(&y, train)?;
            }
            taps.push(y.clone());
        }
        Ok(Features { taps })
    }
}
