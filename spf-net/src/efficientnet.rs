//! EfficientNet-B0…B7 and EfficientNet-Lite0…Lite4 encoders (paper III-C, IV-B; reference notes
//! B1), with the checkpoint layout of the PyTorch packages `efficientnet_pytorch` (B) and
//! `efficientnet-lite-pytorch` (Lite): every [`candle_nn::VarBuilder`] name equals a
//! state-dict key (`_conv_stem.weight`, `_bn0.*`, `_blocks.N._expand_conv.weight`,
//! `_blocks.N._bn0.*`, `_blocks.N._depthwise_conv.weight`, `_blocks.N._bn1.*`,
//! `_blocks.N._se_reduce.{weight,bias}` and `_se_expand` (B only),
//! `_blocks.N._project_conv.weight`, `_blocks.N._bn2.*`, `_conv_head.weight`).
//!
//! All convolutions use TensorFlow "SAME" padding computed from the actual input size (the
//! packages' `Conv2dDynamicSamePadding`, i.e. `image_size=None`). The packages' default static
//! padding is computed once for the ImageNet size (224 for Lite0) and, on an input such as
//! 50 × 86, already gives different tap sizes (24 × 12 × 21 instead of 24 × 13 × 22 at stride
//! 4); the two agree on inputs whose size is even at every stride-2 layer. The SPF authors'
//! 4-channel stem used padding 0 instead (reference notes B1); this port keeps SAME, so a tap at
//! stride s has ⌈H/s⌉ × ⌈W/s⌉ pixels.
//!
//! # Taps
//! The [`Encoder`](crate::encoder::Encoder) taps are the output of the LAST stage ending at
//! strides 2, 4, 8 and 16, and the head conv output BEFORE its batch norm and activation at
//! stride 32 (reference notes B1). The head batch norm (`_bn1`) and the classifier (`_fc`) are
//! therefore not part of the encoder and are not created (no parameters without gradients);
//! they stay in the weight file.
//!
//! | tap | stride | Lite0: module (blocks) | ch | B5: module (blocks) | ch | 264 × 352 input |
//! |---|---|---|---|---|---|---|
//! | 0 | 2 | stage 0 (`_blocks.0`) | 16 | stage 0 (`_blocks.0–2`) | 24 | 132 × 176 |
//! | 1 | 4 | stage 1 (`_blocks.1–2`) | 24 | stage 1 (`_blocks.3–7`) | 40 | 66 × 88 |
//! | 2 | 8 | stage 2 (`_blocks.3–4`) | 40 | stage 2 (`_blocks.8–12`) | 64 | 33 × 44 |
//! | 3 | 16 | stage 4 (`_blocks.8–10`) | 112 | stage 4 (`_blocks.20–26`) | 176 | 17 × 22 |
//! | 4 | 32 | `_conv_head` (pre-BN) | 1280 | `_conv_head` (pre-BN) | 2048 | 9 × 11 |
//!
//! Lite0 has 16 blocks (stages of 1, 2, 2, 3, 3, 4, 1; stem 32 channels), B5 has 39 (3, 5, 5,
//! 7, 7, 9, 3; stem 48). Stage 3 (stride 16, Lite0 80 / B5 128 channels), stage 5 and 6 (stride
//! 32) feed the next stage but are not tapped.
//!
//! # 4-channel stem
//! [`from_pretrained`](crate::efficientnet::EfficientNetEncoder::from_pretrained) loads a
//! 3-channel (RGB) checkpoint into a network with `in_channels ≥ 3`: the RGB filters of
//! `_conv_stem.weight` are kept and the filters of the extra channels (the LiDAR range, paper
//! IV-B) are Glorot (Xavier) uniform, U(±√(6 / (fan_in + fan_out))) with the fans of the whole
//! new stem (fan_in = in_channels · 9, fan_out = stem channels · 9), from a seeded generator.
//!
//! # Training
//! `forward_t(x, true)` uses batch statistics in every batch norm (and updates the running
//! ones). Drop-connect (stochastic depth) is not implemented, so training is deterministic.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use spf_types::rng::{Rng, fnv1a};

use crate::NetError;
use crate::config::LidarStemInit;
use crate::encoder::{Encoder, Features};
use crate::error::{CandleContext, Result};
use crate::layers::{Conv2d, Padding};

mod block;
mod config;

pub use block::{MbConv, Stem};
pub use config::{
    BlockConfig, EfficientNetConfig, EfficientNetVariant, round_filters, round_repeats,
};

/// File name of the ImageNet-pretrained Lite0 weights written by `cargo xtask weights`.
pub const LITE0_WEIGHTS_FILE: &str = "efficientnet_lite0.safetensors";

/// Environment variable overriding the weights directory.
pub const WEIGHTS_DIR_ENV: &str = "SPF_WEIGHTS_DIR";

/// Directory of the pretrained weights: `$SPF_WEIGHTS_DIR`, else `$HOME/.cache/spf/weights`.
pub fn default_weights_dir() -> Result<PathBuf> {
    if let Some(dir) = std::env::var_os(WEIGHTS_DIR_ENV).filter(|d| !d.is_empty()) {
        return Ok(PathBuf::from(dir));
    }
    match std::env::var_os("HOME").filter(|d| !d.is_empty()) {
        Some(home) => Ok(PathBuf::from(home).join(".cache/spf/weights")),
        None => Err(NetError::BadConfig {
            field: "weights directory".into(),
            reason: format!("neither ${WEIGHTS_DIR_ENV} nor $HOME is set"),
        }),
    }
}

/// Where `cargo xtask weights` writes (and the trainer looks for) the pretrained Lite0
/// weights: [`default_weights_dir`]`/efficientnet_lite0.safetensors`.
pub fn default_weights_path() -> Result<PathBuf> {
    Ok(default_weights_dir()?.join(LITE0_WEIGHTS_FILE))
}

/// Read every tensor of a safetensors file (on the CPU).
pub fn read_weights(path: &Path) -> Result<HashMap<String, Tensor>> {
    if !path.exists() {
        return Err(NetError::File {
            path: path.to_owned(),
            source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such weight file"),
        });
    }
    candle_core::safetensors::load(path, &Device::Cpu).map_err(|e| NetError::BadCheckpoint {
        path: path.to_owned(),
        reason: e.to_string(),
    })
}

/// Check that `path` holds every tensor the RGB `variant` encoder needs with the right shapes
/// (by building the encoder from it); returns the number of tensors in the file.
pub fn verify_weights(path: &Path, variant: EfficientNetVariant) -> Result<usize> {
    let tensors = read_weights(path)?;
    let n = tensors.len();
    let vb = VarBuilder::from_tensors(tensors, DType::F32, &Device::Cpu);
    EfficientNetEncoder::new(vb, &EfficientNetConfig::new(variant), 3).map_err(|e| {
        NetError::BadCheckpoint {
            path: path.to_owned(),
            reason: e.to_string(),
        }
    })?;
    Ok(n)
}

/// An EfficientNet (B or Lite) image encoder tapped at strides 2, 4, 8, 16, 32 (see the module
/// documentation for the taps).
#[derive(Debug, Clone)]
pub struct EfficientNetEncoder {
    config: EfficientNetConfig,
    in_channels: usize,
    stem: Stem,
    blocks: Vec<MbConv>,
    head: Conv2d,
    /// Index of the block after which taps 0…3 are taken.
    tap_blocks: [usize; 4],
}

impl EfficientNetEncoder {
    /// Create (or load) from `vb` with the checkpoint names (see the module documentation).
    /// New tensors take `layers`' initialisations (candle's unseeded generator); use
    /// [`EfficientNetEncoder::seeded`] or [`EfficientNetEncoder::from_pretrained`] for
    /// reproducible weights.
    pub fn new(vb: VarBuilder, config: &EfficientNetConfig, in_channels: usize) -> Result<Self> {
        if in_channels == 0 {
            return Err(NetError::BadConfig {
                field: "efficientnet in_channels".into(),
                reason: "must be at least 1".into(),
            });
        }
        let stages = config.tap_stages()?;
        let mut tap_blocks = [0; 4];
        for (t, s) in stages.into_iter().enumerate() {
            tap_blocks[t] = config.last_block_of(s).ok_or_else(|| NetError::BadConfig {
                field: "efficientnet stages".into(),
                reason: format!("stage {s} has no blocks"),
            })?;
        }
        let stem = Stem::new(vb.clone(), config, in_channels)?;
        let vb_blocks = vb.pp("_blocks");
        let blocks = config
            .blocks
            .iter()
            .map(|b| MbConv::new(vb_blocks.pp(b.index), b))
            .collect::<Result<Vec<_>>>()?;
        let last = config
            .blocks
            .last()
            .map_or(config.stem_channels, |b| b.out_channels);
        let head = Conv2d::new(
            vb.pp("_conv_head"),
            last,
            config.head_channels,
            1,
            1,
            Padding::Fixed(0),
            1,
            false,
        )?;
        Ok(EfficientNetEncoder {
            config: config.clone(),
            in_channels,
            stem,
            blocks,
            head,
            tap_blocks,
        })
    }

    /// A trainable encoder with reproducible random weights: convolutions Kaiming-uniform
    /// U(±1/√fan_in) (PyTorch's default, as `layers::Conv2d`), squeeze-excite biases
    /// U(±1/√fan_in), batch norms weight 1, bias 0, running mean 0, running variance 1; each
    /// tensor from its own stream of a generator seeded by `seed` and the tensor's name.
    pub fn seeded(
        config: &EfficientNetConfig,
        in_channels: usize,
        seed: u64,
        device: &Device,
    ) -> Result<(VarMap, Self)> {
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, device);
        let encoder = Self::new(vb, config, in_channels)?;
        for (name, var) in sorted_vars(&varmap)? {
            let init = seeded_init(&name, var.dims(), &varmap, seed, device)?;
            var.set(&init).ctx("seeded init")?;
        }
        Ok((varmap, encoder))
    }

    /// A trainable encoder initialised from the RGB checkpoint at `path` (safetensors with the
    /// checkpoint names, e.g. [`default_weights_path`]). With `in_channels > 3` the stem's RGB
    /// filters are kept and the extra channels' filters are Glorot-uniform from `seed` (module
    /// documentation), rescaled to the RGB filters' standard deviation with
    /// [`LidarStemInit::MatchRgb`]. Errors: missing file, missing tensor, wrong shape,
    /// `in_channels < 3`.
    pub fn from_pretrained(
        path: &Path,
        config: &EfficientNetConfig,
        in_channels: usize,
        extra_init: LidarStemInit,
        seed: u64,
        device: &Device,
    ) -> Result<(VarMap, Self)> {
        if in_channels < 3 {
            return Err(NetError::BadConfig {
                field: "efficientnet in_channels".into(),
                reason: format!("a pretrained RGB stem needs at least 3 inputs, got {in_channels}"),
            });
        }
        let tensors = read_weights(path)?;
        let bad = |reason: String| NetError::BadCheckpoint {
            path: path.to_owned(),
            reason,
        };
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, device);
        let encoder = Self::new(vb, config, in_channels)?;
        for (name, var) in sorted_vars(&varmap)? {
            let src = tensors
                .get(&name)
                .ok_or_else(|| bad(format!("missing tensor `{name}`")))?
                .to_dtype(DType::F32)
                .and_then(|t| t.to_device(device))
                .ctx("loading weights")?;
            let value = if name == "_conv_stem.weight" && in_channels != 3 {
                let (c_out, c_in, kh, kw) = src.dims4().ctx("stem weight")?;
                if c_in != 3 || [c_out, kh, kw] != [var.dims()[0], var.dims()[2], var.dims()[3]] {
                    return Err(bad(format!(
                        "`{name}` is {:?}, expected [{}, 3, {}, {}]",
                        src.dims(),
                        var.dims()[0],
                        var.dims()[2],
                        var.dims()[3]
                    )));
                }
                let fan_in = (in_channels * kh * kw) as f64;
                let fan_out = (c_out * kh * kw) as f64;
                let bound = (6.0 / (fan_in + fan_out)).sqrt();
                let mut extra = uniform(
                    &mut Rng::from_state(seed ^ fnv1a(&name)),
                    &[c_out, in_channels - 3, kh, kw],
                    bound,
                    device,
                )?;
                if extra_init == LidarStemInit::MatchRgb {
                    let std = |t: &Tensor| -> Result<f64> {
                        let v = t
                            .flatten_all()
                            .and_then(|t| t.to_vec1::<f32>())
                            .ctx("stem")?;
                        let n = v.len() as f64;
                        let mean = v.iter().map(|&x| f64::from(x)).sum::<f64>() / n;
                        let var = v
                            .iter()
                            .map(|&x| (f64::from(x) - mean).powi(2))
                            .sum::<f64>();
                        Ok((var / n).sqrt())
                    };
                    let (rgb, new) = (std(&src)?, std(&extra)?);
                    if new > 0.0 {
                        extra = (extra * (rgb / new)).ctx("stem rescale")?;
                    }
                }
                Tensor::cat(&[&src, &extra], 1).ctx("4-channel stem")?
            } else {
                src
            };
            if value.dims() != var.dims() {
                return Err(bad(format!(
                    "`{name}` is {:?}, expected {:?}",
                    value.dims(),
                    var.dims()
                )));
            }
            var.set(&value).ctx("loading weights")?;
        }
        Ok((varmap, encoder))
    }

    /// The architecture.
    pub fn config(&self) -> &EfficientNetConfig {
        &self.config
    }

    /// The stem.
    pub fn stem(&self) -> &Stem {
        &self.stem
    }

    /// The MBConv blocks in order.
    pub fn blocks(&self) -> &[MbConv] {
        &self.blocks
    }
}

impl Encoder for EfficientNetEncoder {
    fn stem_weight_name(&self) -> &'static str {
        "_conv_stem.weight"
    }

    fn in_channels(&self) -> usize {
        self.in_channels
    }

    fn tap_channels(&self) -> Vec<usize> {
        let mut c: Vec<usize> = self
            .tap_blocks
            .iter()
            .map(|&b| self.config.blocks[b].out_channels)
            .collect();
        c.push(self.config.head_channels);
        c
    }

    fn forward_t(&self, x: &Tensor, train: bool) -> Result<Features> {
        let (_, c, _, _) = x.dims4().ctx("efficientnet input")?;
        if c != self.in_channels {
            return Err(NetError::LengthMismatch {
                name: "efficientnet input channels",
                got: c,
                expected: self.in_channels,
            });
        }
        let mut taps = Vec::with_capacity(5);
        let mut y = self.stem.forward_t(x, train)?;
        let mut next = 0;
        for (i, block) in self.blocks.iter().enumerate() {
            y = block.forward_t(&y, train)?;
            if next < 4 && i == self.tap_blocks[next] {
                taps.push(y.clone());
                next += 1;
            }
        }
        taps.push(self.head.forward(&y)?);
        Ok(Features { taps })
    }
}

/// The variables of `varmap`, sorted by name.
fn sorted_vars(varmap: &VarMap) -> Result<Vec<(String, candle_core::Var)>> {
    let data = varmap.data().lock().map_err(|_| NetError::BadConfig {
        field: "var map".into(),
        reason: "poisoned lock".into(),
    })?;
    let mut vars: Vec<(String, candle_core::Var)> =
        data.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
    vars.sort_by(|a, b| a.0.cmp(&b.0));
    Ok(vars)
}

/// The seeded initial value of the variable `name` (see [`EfficientNetEncoder::seeded`]).
fn seeded_init(
    name: &str,
    dims: &[usize],
    varmap: &VarMap,
    seed: u64,
    device: &Device,
) -> Result<Tensor> {
    let ctx = "seeded init";
    let is_bn = name
        .rsplit('.')
        .nth(1)
        .is_some_and(|m| m.starts_with("_bn"));
    let leaf = name.rsplit('.').next().unwrap_or("");
    let mut rng = Rng::from_state(seed ^ fnv1a(name));
    match (is_bn, leaf, dims.len()) {
        (true, "weight" | "running_var", 1) => Tensor::ones(dims, DType::F32, device).ctx(ctx),
        (true, "bias" | "running_mean", 1) => Tensor::zeros(dims, DType::F32, device).ctx(ctx),
        (false, "weight", 4) => {
            let fan_in = (dims[1] * dims[2] * dims[3]) as f64;
            uniform(&mut rng, dims, 1.0 / fan_in.sqrt(), device)
        }
        (false, "bias", 1) => {
            let weight = format!("{}weight", name.strip_suffix("bias").unwrap_or(name));
            let fan_in = varmap
                .data()
                .lock()
                .ok()
                .and_then(|d| {
                    d.get(&weight)
                        .map(|w| w.dims()[1..].iter().product::<usize>())
                })
                .ok_or_else(|| NetError::BadConfig {
                    field: "seeded init".into(),
                    reason: format!("bias `{name}` without `{weight}`"),
                })?;
            uniform(&mut rng, dims, 1.0 / (fan_in as f64).sqrt(), device)
        }
        _ => Err(NetError::BadConfig {
            field: "seeded init".into(),
            reason: format!("no initialisation rule for `{name}` {dims:?}"),
        }),
    }
}

/// U(−bound, bound) of `dims` from `rng`.
fn uniform(rng: &mut Rng, dims: &[usize], bound: f64, device: &Device) -> Result<Tensor> {
    let n: usize = dims.iter().product();
    let v: Vec<f32> = (0..n)
        .map(|_| ((2.0 * rng.uniform() - 1.0) * bound) as f32)
        .collect();
    Tensor::from_vec(v, dims, device).ctx("uniform init")
}
