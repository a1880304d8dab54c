//! EfficientNet architecture descriptions: the B0 base table, compound scaling (width, depth)
//! and the Lite rules, expanded into one [`BlockConfig`] per MBConv block.

use serde::{Deserialize, Serialize};

use crate::error::Result;
use crate::layers::Activation;

/// The EfficientNet variants: B0…B7 (Tan & Le 2019) and Lite0…Lite4 (no squeeze-excite,
/// ReLU6, stem and head not scaled).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EfficientNetVariant {
    /// width 1.0, depth 1.0
    B0,
    /// width 1.0, depth 1.1
    B1,
    /// width 1.1, depth 1.2
    B2,
    /// width 1.2, depth 1.4
    B3,
    /// width 1.4, depth 1.8
    B4,
    /// width 1.6, depth 2.2 (the paper's encoder)
    B5,
    /// width 1.8, depth 2.6
    B6,
    /// width 2.0, depth 3.1
    B7,
    /// width 1.0, depth 1.0 (the pretrained weights of `cargo xtask weights`)
    Lite0,
    /// width 1.0, depth 1.1
    Lite1,
    /// width 1.1, depth 1.2
    Lite2,
    /// width 1.2, depth 1.4
    Lite3,
    /// width 1.4, depth 1.8
    Lite4,
}

impl EfficientNetVariant {
    /// Every variant, B0…B7 then Lite0…Lite4.
    pub const ALL: [EfficientNetVariant; 13] = [
        Self::B0,
        Self::B1,
        Self::B2,
        Self::B3,
        Self::B4,
        Self::B5,
        Self::B6,
        Self::B7,
        Self::Lite0,
        Self::Lite1,
        Self::Lite2,
        Self::Lite3,
        Self::Lite4,
    ];

    /// The short name: `b0`…`b7`, `lite0`…`lite4` (the packages' names without
    /// `efficientnet-`).
    pub fn name(self) -> &'static str {
        match self {
            Self::B0 => "b0",
            Self::B1 => "b1",
            Self::B2 => "b2",
            Self::B3 => "b3",
            Self::B4 => "b4",
            Self::B5 => "b5",
            Self::B6 => "b6",
            Self::B7 => "b7",
            Self::Lite0 => "lite0",
            Self::Lite1 => "lite1",
            Self::Lite2 => "lite2",
            Self::Lite3 => "lite3",
            Self::Lite4 => "lite4",
        }
    }

    /// Parse `b5`, `lite0`, or the same with an `efficientnet-` prefix (case-insensitive).
    pub fn from_name(name: &str) -> Result<Self> {
        let lower = name.to_ascii_lowercase();
        let short = lower.strip_prefix("efficientnet-").unwrap_or(&lower);
        Self::ALL
            .into_iter()
            .find(|v| v.name() == short)
            .ok_or_else(|| crate::NetError::BadConfig {
                field: "efficientnet variant".into(),
                reason: format!("unknown variant `{name}` (b0…b7, lite0…lite4)"),
            })
    }

    /// Whether this is a Lite variant.
    pub fn is_lite(self) -> bool {
        matches!(
            self,
            Self::Lite0 | Self::Lite1 | Self::Lite2 | Self::Lite3 | Self::Lite4
        )
    }

    /// (width, depth) multipliers of compound scaling (`efficientnet_params` of the packages).
    pub fn multipliers(self) -> (f64, f64) {
        match self {
            Self::B0 | Self::Lite0 => (1.0, 1.0),
            Self::B1 | Self::Lite1 => (1.0, 1.1),
            Self::B2 | Self::Lite2 => (1.1, 1.2),
            Self::B3 => (1.2, 1.4),
            Self::Lite3 => (1.2, 1.4),
            Self::B4 | Self::Lite4 => (1.4, 1.8),
            Self::B5 => (1.6, 2.2),
            Self::B6 => (1.8, 2.6),
            Self::B7 => (2.0, 3.1),
        }
    }
}

/// One stage of the B0 base network: `repeats` MBConv blocks of the same output width.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct BaseStage {
    repeats: usize,
    kernel: usize,
    stride: usize,
    expand: usize,
    in_channels: usize,
    out_channels: usize,
}

/// The B0 / Lite0 stages (`r1_k3_s11_e1_i32_o16` … `r1_k3_s11_e6_i192_o320`).
const BASE: [BaseStage; 7] = [
    stage(1, 3, 1, 1, 32, 16),
    stage(2, 3, 2, 6, 16, 24),
    stage(2, 5, 2, 6, 24, 40),
    stage(3, 3, 2, 6, 40, 80),
    stage(3, 5, 1, 6, 80, 112),
    stage(4, 5, 2, 6, 112, 192),
    stage(1, 3, 1, 6, 192, 320),
];

const fn stage(
    repeats: usize,
    kernel: usize,
    stride: usize,
    expand: usize,
    in_channels: usize,
    out_channels: usize,
) -> BaseStage {
    BaseStage {
        repeats,
        kernel,
        stride,
        expand,
        in_channels,
        out_channels,
    }
}

/// Scale a channel count by `width` and round to a multiple of 8, never down by more than 10 %
/// (`round_filters` of the original TensorFlow code).
pub fn round_filters(filters: usize, width: f64) -> usize {
    const DIVISOR: f64 = 8.0;
    let scaled = filters as f64 * width;
    let mut rounded = (((scaled + DIVISOR / 2.0).floor() / DIVISOR).floor() * DIVISOR).max(DIVISOR);
    if rounded < 0.9 * scaled {
        rounded += DIVISOR;
    }
    rounded as usize
}

/// Scale a repeat count by `depth`, rounding up (`round_repeats`; the same f64 product as the
/// Python packages, so that their block counts are reproduced exactly).
pub fn round_repeats(repeats: usize, depth: f64) -> usize {
    (repeats as f64 * depth).ceil() as usize
}

/// One MBConv block: expansion 1×1 (when `expand > 1`), depthwise k×k at `stride`,
/// squeeze-excite (B variants), projection 1×1, and the identity skip when `stride == 1` and
/// `in_channels == out_channels`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BlockConfig {
    /// Index of the block in `_blocks` (checkpoint key `_blocks.{index}.…`).
    pub index: usize,
    /// The stage the block belongs to (0…6).
    pub stage: usize,
    /// Input channels.
    pub in_channels: usize,
    /// Output channels.
    pub out_channels: usize,
    /// Expansion ratio (hidden channels = `in_channels · expand`).
    pub expand: usize,
    /// Depthwise kernel size.
    pub kernel: usize,
    /// Depthwise stride (1 or 2).
    pub stride: usize,
    /// Squeeze-excite bottleneck channels (`max(1, ⌊in · 0.25⌋)`), `None` for Lite.
    pub se_channels: Option<usize>,
    /// Activation after the expansion, the depthwise conv and inside squeeze-excite.
    pub activation: Activation,
    /// Batch-norm epsilon.
    pub bn_eps: f64,
}

impl BlockConfig {
    /// Hidden (expanded) channels.
    pub fn hidden_channels(&self) -> usize {
        self.in_channels * self.expand
    }

    /// Whether the block adds its input to its output.
    pub fn has_skip(&self) -> bool {
        self.stride == 1 && self.in_channels == self.out_channels
    }
}

/// A fully expanded EfficientNet: stem, blocks, head and where the encoder taps sit.
#[derive(Debug, Clone, PartialEq)]
pub struct EfficientNetConfig {
    /// The variant this was built from.
    pub variant: EfficientNetVariant,
    /// Stem conv (3×3, stride 2) output channels.
    pub stem_channels: usize,
    /// Every MBConv block in order.
    pub blocks: Vec<BlockConfig>,
    /// Head conv (1×1) output channels.
    pub head_channels: usize,
    /// Activation of the whole network (Swish for B, ReLU6 for Lite).
    pub activation: Activation,
    /// Batch-norm epsilon (1e-3 everywhere).
    pub bn_eps: f64,
}

impl EfficientNetConfig {
    /// The architecture of `variant`, following the `efficientnet_pytorch` (B) and
    /// `efficientnet-lite-pytorch` (Lite) packages, whose checkpoints it loads:
    /// - B: every stage's channels scaled by [`round_filters`], its repeats by
    ///   [`round_repeats`], the stem (32) and head (1280) channels scaled, squeeze-excite with
    ///   ratio 0.25 of the block's input channels, Swish;
    /// - Lite: stem 32 and head 1280 channels not scaled, the first stage's input fixed to 32,
    ///   the first and last stages' repeats not scaled (their channels are), no squeeze-excite,
    ///   ReLU6.
    pub fn new(variant: EfficientNetVariant) -> Self {
        let (width, depth) = variant.multipliers();
        let lite = variant.is_lite();
        let activation = if lite {
            Activation::Relu6
        } else {
            Activation::Silu
        };
        let bn_eps = 1e-3;
        let stem_channels = if lite { 32 } else { round_filters(32, width) };
        let head_channels = if lite {
            1280
        } else {
            round_filters(1280, width)
        };
        let mut blocks = Vec::new();
        for (s, base) in BASE.iter().enumerate() {
            let fixed = lite && (s == 0 || s == BASE.len() - 1);
            let repeats = if fixed {
                base.repeats
            } else {
                round_repeats(base.repeats, depth)
            };
            let stage_in = if lite && s == 0 {
                32
            } else {
                round_filters(base.in_channels, width)
            };
            let out = round_filters(base.out_channels, width);
            for r in 0..repeats {
                let in_channels = if r == 0 { stage_in } else { out };
                blocks.push(BlockConfig {
                    index: blocks.len(),
                    stage: s,
                    in_channels,
                    out_channels: out,
                    expand: base.expand,
                    kernel: base.kernel,
                    stride: if r == 0 { base.stride } else { 1 },
                    se_channels: (!lite).then(|| ((in_channels as f64 * 0.25) as usize).max(1)),
                    activation,
                    bn_eps,
                });
            }
        }
        EfficientNetConfig {
            variant,
            stem_channels,
            blocks,
            head_channels,
            activation,
            bn_eps,
        }
    }

    /// Number of stages (7).
    pub fn num_stages(&self) -> usize {
        self.blocks.last().map_or(0, |b| b.stage + 1)
    }

    /// Output stride (relative to the input) after each stage.
    pub fn stage_strides(&self) -> Vec<usize> {
        let mut stride = 2; // the stem
        let mut out = vec![0; self.num_stages()];
        for b in &self.blocks {
            stride *= b.stride;
            out[b.stage] = stride;
        }
        out
    }

    /// The stages whose outputs are the taps at strides 2, 4, 8 and 16: for each, the LAST
    /// stage ending at that stride (reference notes B1; B5 and Lite0: stages 0, 1, 2, 4). The
    /// stride-32 tap is the head conv. Error if a stride is missing.
    pub fn tap_stages(&self) -> Result<[usize; 4]> {
        let strides = self.stage_strides();
        let mut taps = [0; 4];
        for (t, level) in [2, 4, 8, 16].into_iter().enumerate() {
            taps[t] = strides.iter().rposition(|&s| s == level).ok_or_else(|| {
                crate::NetError::BadConfig {
                    field: "efficientnet stages".into(),
                    reason: format!("no stage ends at stride {level} (strides {strides:?})"),
                }
            })?;
        }
        if strides.last() != Some(&32) {
            return Err(crate::NetError::BadConfig {
                field: "efficientnet stages".into(),
                reason: format!("the last stage must end at stride 32 (strides {strides:?})"),
            });
        }
        Ok(taps)
    }

    /// Index of the last block of `stage`.
    pub fn last_block_of(&self, stage: usize) -> Option<usize> {
        self.blocks.iter().rposition(|b| b.stage == stage)
    }

    /// Channels of the five taps (strides 2, 4, 8, 16, 32).
    pub fn tap_channels(&self) -> Result<Vec<usize>> {
        let stages = self.tap_stages()?;
        let mut out = Vec::with_capacity(5);
        for s in stages {
            let b = self
                .last_block_of(s)
                .ok_or_else(|| crate::NetError::BadConfig {
                    field: "efficientnet stages".into(),
                    reason: format!("stage {s} has no blocks"),
                })?;
            out.push(self.blocks[b].out_channels);
        }
        out.push(self.head_channels);
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_filters_matches_the_tensorflow_rule() {
        // Hand-evaluated `max(8, int(f·w + 4) // 8 · 8)` (+8 if below 0.9·f·w):
        assert_eq!(round_filters(32, 1.6), 48); // 51.2 → int(55.2) = 55 → 48
        assert_eq!(round_filters(112, 1.6), 176); // 179.2 → 183 → 176 ≥ 161.3
        assert_eq!(round_filters(16, 1.1), 16); // 17.6 → 21 → 16 ≥ 15.8
        assert_eq!(round_filters(40, 1.1), 48); // 44 → 48
        assert_eq!(round_filters(1280, 2.0), 2560);
        assert_eq!(round_filters(1, 1.0), 8); // the floor of 8
    }

    #[test]
    fn b5_matches_the_reference_notes() {
        // Reference notes B1: stem 48; stages 24/3, 40/5, 64/5, 128/7, 176/7, 304/9, 512/3;
        // head 2048.
        let c = EfficientNetConfig::new(EfficientNetVariant::B5);
        assert_eq!(c.stem_channels, 48);
        assert_eq!(c.head_channels, 2048);
        let per_stage: Vec<(usize, usize)> = (0..7)
            .map(|s| {
                let bs: Vec<_> = c.blocks.iter().filter(|b| b.stage == s).collect();
                (bs[0].out_channels, bs.len())
            })
            .collect();
        assert_eq!(
            per_stage,
            [
                (24, 3),
                (40, 5),
                (64, 5),
                (128, 7),
                (176, 7),
                (304, 9),
                (512, 3)
            ]
        );
        assert_eq!(c.tap_stages().unwrap(), [0, 1, 2, 4]);
        assert_eq!(c.tap_channels().unwrap(), [24, 40, 64, 176, 2048]);
    }

    #[test]
    fn names_round_trip() {
        for v in EfficientNetVariant::ALL {
            assert_eq!(EfficientNetVariant::from_name(v.name()).unwrap(), v);
        }
        assert_eq!(
            EfficientNetVariant::from_name("EfficientNet-Lite0").unwrap(),
            EfficientNetVariant::Lite0
        );
        assert!(EfficientNetVariant::from_name("b9").is_err());
    }
}
