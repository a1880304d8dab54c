//! The SPF U-Net (paper III-C, Fig. 3; reference notes B2): an encoder tapped at strides 2…32,
//! a decoder with a skip connection at every tap, and a head giving two mask logits (class 0
//! rigid obstacle, class 1 support surface) and the support-surface range in metres.
//!
//! Decoder: x = conv1×1(bottleneck); four times `x = Up(x, skip)` with
//! `Up(x, s) = LReLU(conv3×3(LReLU(conv3×3(concat[nearest(x → size of s), s]))))`;
//! then `y = conv1×1(conv3×3(x))` with 3 channels, resized (nearest) to the input size.
//! Differences from the reference code, on purpose: the bottleneck 1×1 conv has no padding
//! (the reference pads a 1×1 conv by 1, resampling a bias-only ring into the next stage), and no
//! affine is applied to logit 0 (the reference's "de-normalisation" quirk).

use std::collections::HashMap;

use candle_core::{D, Device, Tensor};
use candle_nn::VarBuilder;

use crate::config::{Ablation, EncoderConfig, ModelConfig, OutputUpsample, RangeOutput};
use crate::efficientnet::{EfficientNetConfig, EfficientNetEncoder, EfficientNetVariant};
use crate::encoder::{Encoder, PlainEncoder};
use crate::error::{CandleContext, NetError, Result};
use crate::layers::{Activation, Conv2d, Padding};
use crate::ops;
use crate::params::ParamStore;
use crate::reference::ReferencePlane;

/// What the network returns for a batch.
#[derive(Debug, Clone)]
pub struct NetForward {
    /// Mask logits [N, 2, H, W]: channel 0 rigid obstacle, channel 1 support surface.
    pub logits: Tensor,
    /// Support-surface range [N, 1, H, W], m along the pixel ray (unbounded).
    pub range_m: Tensor,
}

#[derive(Debug, Clone)]
struct UpStage {
    conv_a: Conv2d,
    conv_b: Conv2d,
}

/// The decoder of [`SpfNet`].
#[derive(Debug, Clone)]
struct Decoder {
    bottleneck: Conv2d,
    stages: Vec<UpStage>,
    head_conv: Conv2d,
    head_out: Conv2d,
    act: Activation,
}

impl Decoder {
    fn new(vb: VarBuilder, tap_channels: &[usize], cfg: &ModelConfig) -> Result<Self> {
        let conv = |vb: VarBuilder, c_in, c_out, k| {
            let pad = if k == 3 { 1 } else { 0 };
            Conv2d::new(vb, c_in, c_out, k, 1, Padding::Fixed(pad), 1, true)
        };
        let bottleneck = conv(
            vb.pp("bottleneck"),
            tap_channels[4],
            cfg.bottleneck_width,
            1,
        )?;
        let mut c = cfg.bottleneck_width;
        let mut stages = Vec::with_capacity(4);
        for (i, &w) in cfg.decoder_widths.iter().enumerate() {
            let skip = tap_channels[3 - i];
            let vb_s = vb.pp("up").pp(i);
            stages.push(UpStage {
                conv_a: conv(vb_s.pp("conv_a"), c + skip, w, 3)?,
                conv_b: conv(vb_s.pp("conv_b"), w, w, 3)?,
            });
            c = w;
        }
        Ok(Decoder {
            bottleneck,
            stages,
            head_conv: conv(vb.pp("head_conv"), c, cfg.head_width, 3)?,
            head_out: conv(vb.pp("head_out"), cfg.head_width, head_channels(cfg), 1)?,
            act: Activation::LeakyRelu(cfg.leaky_slope),
        })
    }

    fn forward(&self, taps: &[Tensor], train: bool) -> Result<Tensor> {
        let mut x = self
            .bottleneck
            .forward_act(&taps[4], Activation::Identity, train)?;
        for (i, st) in self.stages.iter().enumerate() {
            let cat = ops::upsample_cat(&x, &taps[3 - i])?;
            x = st.conv_a.forward_act(&cat, self.act, train)?;
            x = st.conv_b.forward_act(&x, self.act, train)?;
        }
        let x = self
            .head_conv
            .forward_act(&x, Activation::Identity, train)?;
        self.head_out.forward_act(&x, Activation::Identity, train)
    }
}

/// Output channels of the head: two mask logits, the range, and the gate logit of
/// [`RangeOutput::LidarGate`].
fn head_channels(cfg: &ModelConfig) -> usize {
    match cfg.range_output {
        RangeOutput::Absolute
        | RangeOutput::LidarResidual
        | RangeOutput::PlaneRatio
        | RangeOutput::PlaneOffset => 3,
        RangeOutput::LidarGate => 4,
    }
}

/// `[x_d > 0]` in `x_d`'s dtype: 1 on the pixels of the raw LiDAR channel `x_d` that have a
/// return, 0 elsewhere.
pub fn return_mask(x_d: &Tensor) -> Result<Tensor> {
    x_d.gt(0.0)
        .and_then(|m| m.to_dtype(x_d.dtype()))
        .ctx("LiDAR return mask")
}

/// The range ŷ [N, 1, H, W] from the head's output `y` [N, 3 or 4, H, W] (mask logits, range,
/// gate logit), the input's raw LiDAR channel `x_d` [N, 1, H, W] (0 where there is no return)
/// and, for [`RangeOutput::PlaneRatio`], the reference range `r_ref` [N, 1, H, W], as
/// [`RangeOutput`] says.
fn range_from_head(
    mode: RangeOutput,
    y: &Tensor,
    x_d: &Tensor,
    r_ref: Option<&Tensor>,
) -> Result<Tensor> {
    let ctx = "network head";
    let head_range = y.narrow(1, 2, 1).ctx(ctx)?;
    match mode {
        RangeOutput::Absolute => Ok(head_range),
        RangeOutput::LidarResidual => (head_range + x_d).ctx(ctx),
        RangeOutput::LidarGate => {
            // σ(s)·[x_d > 0], differentiable in s.
            let has_return = return_mask(x_d)?;
            let gate = y
                .narrow(1, 3, 1)
                .and_then(|s| candle_nn::ops::sigmoid(&s))
                .and_then(|g| g.mul(&has_return))
                .ctx(ctx)?;
            let step = (x_d - &head_range).and_then(|d| d.mul(&gate)).ctx(ctx)?;
            (head_range + step).ctx(ctx)
        }
        RangeOutput::PlaneRatio | RangeOutput::PlaneOffset => {
            let r_ref = r_ref.ok_or_else(|| NetError::BadConfig {
                field: "input".into(),
                reason: "a reference-plane head needs the pixels' rays and gravity".into(),
            })?;
            if mode == RangeOutput::PlaneRatio {
                head_range.exp().and_then(|e| e.mul(r_ref)).ctx(ctx)
            } else {
                (head_range + r_ref).ctx(ctx)
            }
        }
    }
}

/// Normalisation of the geometry input channel ([`ModelConfig::geometry_input`]).
const GEOMETRY_MEAN: f64 = 0.2;
const GEOMETRY_STD: f64 = 0.2;

/// The reference range of `plane` [N, 1, H, W] for the ray-gravity cosines `cos` [N, 1, H, W],
/// in the dtype and on the device of `like` (geometry: no gradient).
fn reference_range(
    plane: &ReferencePlane,
    cos: &Tensor,
    (n, h, w): (usize, usize, usize),
    like: &Tensor,
) -> Result<Tensor> {
    let ctx = "reference range";
    if cos.dims() != [n, 1, h, w] {
        return Err(NetError::BadConfig {
            field: "ray_down_cos".into(),
            reason: format!(
                "cosines are {:?}, the input needs [{n}, 1, {h}, {w}]",
                cos.dims()
            ),
        });
    }
    let v: Vec<f32> = cos
        .to_dtype(candle_core::DType::F32)
        .and_then(|t| t.flatten_all())
        .and_then(|t| t.to_vec1())
        .ctx(ctx)?;
    let out: Vec<f32> = v.iter().map(|&c| plane.range_m(c)).collect();
    Tensor::from_vec(out, (n, 1, h, w), like.device())
        .and_then(|t| t.to_dtype(like.dtype()))
        .ctx(ctx)
}

/// The SPF U-Net. Input: [N, 4, H, W] *un-normalised* (R, G, B in [0, 1], LiDAR range in m,
/// 0 = no return); the model applies its stored per-channel normalisation and its ablation.
pub struct SpfNet {
    config: ModelConfig,
    ablation: Ablation,
    encoder: Box<dyn Encoder>,
    /// [`ModelConfig::lidar_branch`]: a plain encoder on the normalised LiDAR (and geometry)
    /// channels.
    lidar_branch: Option<PlainEncoder>,
    decoder: Decoder,
    mean: Tensor,
    inv_std: Tensor,
    channel_keep: Option<Tensor>,
}

impl std::fmt::Debug for SpfNet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SpfNet")
            .field("config", &self.config)
            .field("ablation", &self.ablation)
            .finish_non_exhaustive()
    }
}

/// Build the encoder of `cfg` from `vb` (prefix `encoder`).
fn build_encoder(vb: VarBuilder, cfg: &ModelConfig) -> Result<Box<dyn Encoder>> {
    match &cfg.encoder {
        EncoderConfig::Plain { widths, depth } => Ok(Box::new(PlainEncoder::new(
            vb,
            cfg.input_channels(),
            widths,
            *depth,
        )?)),
        EncoderConfig::EfficientNet { variant, .. } => {
            let c = EfficientNetConfig::new(EfficientNetVariant::from_name(variant)?);
            Ok(Box::new(EfficientNetEncoder::new(
                vb,
                &c,
                cfg.input_channels(),
            )?))
        }
    }
}

/// The initial tensors of a model whose encoder starts from ImageNet weights (names prefixed
/// `encoder.`, the 4-channel stem built as paper IV-B says), or none when it starts from
/// random weights. The weights come from `weights` or [`crate::efficientnet::default_weights_path`].
pub fn pretrained_initial(
    cfg: &ModelConfig,
    seed: u64,
    weights: Option<&std::path::Path>,
    device: &Device,
) -> Result<HashMap<String, Tensor>> {
    let EncoderConfig::EfficientNet {
        variant,
        pretrained: true,
    } = &cfg.encoder
    else {
        return Ok(HashMap::new());
    };
    let v = EfficientNetVariant::from_name(variant)?;
    let path = match weights {
        Some(p) => p.to_owned(),
        None => crate::efficientnet::default_weights_path()?,
    };
    if !path.exists() {
        return Err(NetError::BadConfig {
            field: "model.encoder.pretrained".into(),
            reason: format!(
                "{} is missing: run `cargo xtask weights` (or set pretrained = false)",
                path.display()
            ),
        });
    }
    let (varmap, _) = EfficientNetEncoder::from_pretrained(
        &path,
        &EfficientNetConfig::new(v),
        cfg.input_channels(),
        cfg.lidar_stem_init,
        seed,
        device,
    )?;
    let map = varmap.data().lock().expect("varmap lock");
    Ok(map
        .iter()
        .map(|(k, var)| (format!("encoder.{k}"), var.as_tensor().clone()))
        .collect())
}

impl SpfNet {
    /// Build (or load) the network from `params`; new variables are seeded by the store.
    pub fn new(
        cfg: &ModelConfig,
        ablation: Ablation,
        params: &ParamStore,
        device: &Device,
    ) -> Result<Self> {
        let vb = params.var_builder(device);
        let encoder = build_encoder(vb.pp("encoder"), cfg)?;
        let mut taps = encoder.tap_channels();
        if taps.len() != 5 {
            return Err(NetError::BadConfig {
                field: "model.encoder".into(),
                reason: format!("the encoder has {} taps, the decoder needs 5", taps.len()),
            });
        }
        let lidar_branch = cfg
            .lidar_branch
            .as_ref()
            .map(|b| {
                PlainEncoder::new(
                    vb.pp("lidar_branch"),
                    cfg.lidar_branch_channels(),
                    &b.widths,
                    b.depth,
                )
            })
            .transpose()?;
        if let Some(b) = &lidar_branch {
            for (t, c) in taps.iter_mut().zip(b.tap_channels()) {
                *t += c;
            }
        }
        let decoder = Decoder::new(vb.pp("decoder"), &taps, cfg)?;
        let ctx = "normalisation";
        // In the parameters' dtype (f32, or f64 in gradient checks).
        let constant = |v: &[f32]| {
            Tensor::from_slice(v, (1, 4, 1, 1), device).and_then(|t| t.to_dtype(params.dtype()))
        };
        let mean = constant(&cfg.input_mean).ctx(ctx)?;
        let inv: Vec<f32> = cfg.input_std.iter().map(|s| 1.0 / s).collect();
        let inv_std = constant(&inv).ctx(ctx)?;
        let keep = match ablation {
            Ablation::OnlyRgb => Some([1f32, 1.0, 1.0, 0.0]),
            Ablation::OnlyLidar => Some([0f32, 0.0, 0.0, 1.0]),
            Ablation::None | Ablation::NoHandLabel => None,
        };
        let channel_keep = keep.map(|k| constant(&k)).transpose().ctx(ctx)?;
        if cfg.range_output.uses_reference_plane() && cfg.reference_plane.is_none() {
            return Err(NetError::BadConfig {
                field: "model.reference_plane".into(),
                reason: "the plane-ratio head needs its plane (fitted before training)".into(),
            });
        }
        Ok(SpfNet {
            config: cfg.clone(),
            ablation,
            encoder,
            lidar_branch,
            decoder,
            mean,
            inv_std,
            channel_keep,
        })
    }

    /// The architecture.
    pub fn config(&self) -> &ModelConfig {
        &self.config
    }

    /// The variable name of the encoder's first convolution filters (the ones reading the
    /// input channels, R, G, B first).
    pub fn stem_weight_name(&self) -> String {
        format!("encoder.{}", self.encoder.stem_weight_name())
    }

    /// The ablation the network was built with.
    pub fn ablation(&self) -> Ablation {
        self.ablation
    }

    /// Normalised (and ablated) input.
    pub fn normalise(&self, x: &Tensor) -> Result<Tensor> {
        let ctx = "normalise input";
        let y = x
            .broadcast_sub(&self.mean)
            .and_then(|y| y.broadcast_mul(&self.inv_std))
            .ctx(ctx)?;
        match &self.channel_keep {
            Some(k) => y.broadcast_mul(k).ctx(ctx),
            None => Ok(y),
        }
    }

    /// Run on `x` [N, 4, H, W] (H, W ≥ 32); `train` selects batch statistics in batch norms.
    /// A reference-plane head needs its pixels' geometry: [`SpfNet::forward_geo`].
    pub fn forward_t(&self, x: &Tensor, train: bool) -> Result<NetForward> {
        self.forward_geo(x, None, train)
    }

    /// [`SpfNet::forward_t`] with the cosine between each input pixel's ray and gravity,
    /// `ray_down_cos` [N, 1, H, W] (what the reference range of a [`RangeOutput::PlaneRatio`] or
    /// [`RangeOutput::PlaneOffset`] head is computed from; other heads ignore it).
    pub fn forward_geo(
        &self,
        x: &Tensor,
        ray_down_cos: Option<&Tensor>,
        train: bool,
    ) -> Result<NetForward> {
        let (n, c, h, w) = x.dims4().ctx("network input")?;
        if c != 4 || h < 32 || w < 32 {
            return Err(NetError::BadConfig {
                field: "input".into(),
                reason: format!("input is {c}×{h}×{w}, the network needs 4 channels and ≥ 32×32"),
            });
        }
        let r_ref = match (&self.config.reference_plane, ray_down_cos) {
            (Some(plane), Some(cos)) if self.config.range_output.uses_reference_plane() => {
                Some(reference_range(plane, cos, (n, h, w), x)?)
            }
            _ => None,
        };
        let input = self.normalise(x)?;
        let input = if self.config.geometry_input {
            let cos = ray_down_cos.ok_or_else(|| NetError::BadConfig {
                field: "input".into(),
                reason: "the geometry input needs the pixels' rays and gravity".into(),
            })?;
            if cos.dims() != [n, 1, h, w] {
                return Err(NetError::BadConfig {
                    field: "ray_down_cos".into(),
                    reason: format!("cosines are {:?}, the input is {n}×{h}×{w}", cos.dims()),
                });
            }
            // Centred and scaled like the other channels (a camera tilted ≈ 20° down sees
            // cosines of about 0.2 ± 0.2 on the ground).
            let cos = cos
                .to_dtype(input.dtype())
                .and_then(|c| c.affine(1.0 / GEOMETRY_STD, -GEOMETRY_MEAN / GEOMETRY_STD))
                .ctx("geometry input")?;
            Tensor::cat(&[&input, &cos], 1).ctx("geometry input")?
        } else {
            input
        };
        let mut taps = self.encoder.forward_t(&input, train)?.taps;
        if let Some(branch) = &self.lidar_branch {
            let c_in = input.dim(1).ctx("LiDAR branch input")?;
            let lidar = input.narrow(1, 3, c_in - 3).ctx("LiDAR branch input")?;
            let late = branch.forward_t(&lidar, train)?.taps;
            for (i, (main, l)) in taps.iter_mut().zip(&late).enumerate() {
                if main.dims()[2..] != l.dims()[2..] {
                    return Err(NetError::BadConfig {
                        field: "model.lidar_branch".into(),
                        reason: format!(
                            "tap {i} is {:?} in the encoder and {:?} in the LiDAR branch",
                            main.dims(),
                            l.dims()
                        ),
                    });
                }
                *main = Tensor::cat(&[&*main, l], 1).ctx("LiDAR branch taps")?;
            }
        }
        let y = self.decoder.forward(&taps, train)?;
        let y = match self.config.output_upsample {
            OutputUpsample::Nearest => ops::resize_nearest(&y, h, w)?,
            OutputUpsample::Bilinear => ops::resize_bilinear(&y, h, w, false)?,
        };
        let ctx = "network head";
        let mode = match self.config.range_output {
            // The LiDAR heads correct a return that a model without the LiDAR does not have.
            RangeOutput::LidarResidual | RangeOutput::LidarGate if !self.sees_lidar() => {
                RangeOutput::Absolute
            }
            m => m,
        };
        let range_m = range_from_head(mode, &y, &x.narrow(1, 3, 1).ctx(ctx)?, r_ref.as_ref())?;
        Ok(NetForward {
            logits: y.narrow(1, 0, 2).ctx(ctx)?,
            range_m,
        })
    }

    /// Whether the range channel is a correction to the LiDAR return
    /// ([`RangeOutput::LidarResidual`] on a model that sees the LiDAR): its range is defined
    /// only where the input has a return.
    pub fn lidar_residual(&self) -> bool {
        self.config.range_output == RangeOutput::LidarResidual && self.sees_lidar()
    }

    fn sees_lidar(&self) -> bool {
        self.ablation != Ablation::OnlyRgb
    }

    /// Set the range of the pixels without a LiDAR return (`lidar_range_m` ≤ 0 or not finite)
    /// to NaN where the range channel is not defined there ([`SpfNet::lidar_residual`]).
    pub fn clear_undefined_range(&self, range_m: &mut [f32], lidar_range_m: &[f32]) {
        if self.lidar_residual() {
            for (r, &x) in range_m.iter_mut().zip(lidar_range_m) {
                if !(x > 0.0 && x.is_finite()) {
                    *r = f32::NAN;
                }
            }
        }
    }
}

impl NetForward {
    /// P(support) [N, 1, H, W] = softmax(logits)₁.
    pub fn support_probability(&self) -> Result<Tensor> {
        candle_nn::ops::softmax(&self.logits, 1)
            .and_then(|p| p.narrow(1, 1, 1))
            .ctx("support probability")
    }

    /// Hard mask [N, 1, H, W]: 1 where logit₁ > logit₀ (support), else 0.
    pub fn support_mask(&self) -> Result<Tensor> {
        self.logits.argmax_keepdim(D::Minus(3)).ctx("support mask")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Preset;

    /// The reference-plane heads are r_ref · exp(s) and r_ref + s: the same weights as an
    /// absolute head (whose range channel is s itself) give exactly that, pixel by pixel, with
    /// r_ref from `ReferencePlane::range_m` of each pixel's cosine; they refuse to run without
    /// the cosines or a plane.
    #[test]
    fn reference_plane_heads_scale_and_shift_the_reference_range() {
        let dev = Device::Cpu;
        let params = ParamStore::new(9);
        let (h, w) = (64, 88);
        let x = Tensor::rand(0f32, 1f32, (1, 4, h, w), &dev).unwrap();
        let np = h * w;
        // Cosines from above the horizon to straight down.
        let cos: Vec<f32> = (0..np)
            .map(|i| -0.4 + 1.4 * (i / w) as f32 / h as f32)
            .collect();
        let plane = ReferencePlane {
            height_m: 0.6,
            max_range_m: 10.0,
        };
        let range =
            |out: NetForward| -> Vec<f32> { out.range_m.flatten_all().unwrap().to_vec1().unwrap() };
        let mut cfg = Preset::Quick.config().model;
        let absolute = SpfNet::new(&cfg, Ablation::None, &params, &dev).unwrap();
        let s = range(absolute.forward_t(&x, false).unwrap());
        let t = Tensor::from_slice(&cos, (1, 1, h, w), &dev).unwrap();
        let flat: Vec<f32> = x.flatten_all().unwrap().to_vec1().unwrap();
        let (rgb, lidar) = flat.split_at(3 * np);
        for head in [RangeOutput::PlaneRatio, RangeOutput::PlaneOffset] {
            cfg.range_output = head;
            cfg.reference_plane = None;
            assert!(
                SpfNet::new(&cfg, Ablation::None, &params, &dev).is_err(),
                "no plane"
            );
            cfg.reference_plane = Some(plane);
            let net = SpfNet::new(&cfg, Ablation::None, &params, &dev).unwrap();
            assert!(net.forward_t(&x, false).is_err(), "no cosines");
            let y = range(net.forward_geo(&x, Some(&t), false).unwrap());
            let mut clamped = 0;
            for i in 0..np {
                let r_ref = plane.range_m(cos[i]);
                clamped += usize::from(r_ref == 10.0);
                let expected = match head {
                    RangeOutput::PlaneRatio => r_ref * s[i].exp(),
                    _ => r_ref + s[i],
                };
                assert!(
                    (y[i] - expected).abs() <= 1e-5 * expected.abs().max(1.0),
                    "{head:?} {i}: {} vs {expected}",
                    y[i]
                );
            }
            assert!(
                clamped > 0 && clamped < np,
                "pixels on both sides of the horizon"
            );
            // `predict_geo` gives the same; `predict` (no cosines) fails; wrong counts fail.
            let p = net
                .predict_geo(rgb, lidar, Some(&cos), [h, w], &dev)
                .unwrap();
            for i in (0..np).step_by(97) {
                assert!((p.range_m[i] - y[i]).abs() <= 1e-5 * y[i].abs().max(1.0));
            }
            assert!(net.predict(rgb, lidar, [h, w], &dev).is_err());
            assert!(
                net.predict_geo(rgb, lidar, Some(&cos[1..]), [h, w], &dev)
                    .is_err()
            );
        }
    }

    /// With `geometry_input` the ray-gravity cosines enter as a fifth input channel: the
    /// network refuses to run without them, sees them (other cosines, other outputs), and its
    /// first convolution has five input channels.
    #[test]
    fn geometry_input_is_a_fifth_channel() {
        let dev = Device::Cpu;
        let (h, w) = (64, 88);
        let x = Tensor::rand(0f32, 1f32, (1, 4, h, w), &dev).unwrap();
        let mut cfg = Preset::Quick.config().model;
        cfg.geometry_input = true;
        assert_eq!(cfg.input_channels(), 5);
        let params = ParamStore::new(3);
        let net = SpfNet::new(&cfg, Ablation::OnlyLidar, &params, &dev).unwrap();
        assert!(net.forward_t(&x, false).is_err(), "no cosines");
        let run = |c: f32| -> Vec<f32> {
            let cos = Tensor::full(c, (1, 1, h, w), &dev).unwrap();
            let out = net.forward_geo(&x, Some(&cos), false).unwrap();
            out.range_m.flatten_all().unwrap().to_vec1().unwrap()
        };
        let (a, b) = (run(0.1), run(0.6));
        assert!(
            a.iter().zip(&b).any(|(p, q)| (p - q).abs() > 1e-6),
            "the cosines are unused"
        );
        assert_eq!(a, run(0.1), "deterministic");
        // Wrong-sized cosines are refused.
        let small = Tensor::full(0.1f32, (1, 1, h, w - 1), &dev).unwrap();
        assert!(net.forward_geo(&x, Some(&small), false).is_err());
        // The first convolution reads five channels.
        let five = params
            .tensors()
            .into_iter()
            .filter(|(k, t)| k.starts_with("encoder.") && t.dims().len() == 4 && t.dims()[1] == 5)
            .count();
        assert_eq!(five, 1);
    }

    /// With a LiDAR branch, a plain encoder reads the normalised LiDAR and geometry channels
    /// (two input channels), the decoder's skips widen by its taps, and its filters get
    /// gradients from the range.
    #[test]
    fn lidar_branch_reads_the_lidar_and_widens_the_skips() {
        let dev = Device::Cpu;
        let (h, w) = (64, 88);
        let x = Tensor::rand(0f32, 1f32, (1, 4, h, w), &dev).unwrap();
        let cos = Tensor::full(0.3f32, (1, 1, h, w), &dev).unwrap();
        let mut cfg = Preset::Quick.config().model;
        cfg.geometry_input = true;
        cfg.lidar_branch = Some(crate::config::LidarBranch {
            widths: vec![4, 6, 8, 10, 12],
            depth: 1,
        });
        let params = ParamStore::new(4);
        let net = SpfNet::new(&cfg, Ablation::None, &params, &dev).unwrap();
        let shape = |name: &str| -> Vec<usize> {
            let t = params.tensors();
            let (_, t) = t
                .iter()
                .find(|(k, _)| k == name)
                .unwrap_or_else(|| panic!("{name}"));
            t.dims().to_vec()
        };
        assert_eq!(shape("lidar_branch.stages.0.0.conv.weight"), [4, 2, 3, 3]);
        // The coarsest skip (stride 16): the plain encoder's 32 channels, the branch's 10,
        // after the bottleneck's 48.
        assert_eq!(shape("decoder.up.0.conv_a.weight")[1], 48 + 32 + 10);
        let out = net.forward_geo(&x, Some(&cos), true).unwrap();
        assert_eq!(out.range_m.dims(), &[1, 1, h, w]);
        let grads = out.range_m.sum_all().unwrap().backward().unwrap();
        let branch_grad: f32 = params
            .trainable()
            .iter()
            .filter(|(k, _)| k.starts_with("lidar_branch.") && k.ends_with("conv.weight"))
            .map(|(_, v)| {
                let g = grads
                    .get(v.as_tensor())
                    .expect("branch filters get a gradient");
                g.abs()
                    .unwrap()
                    .sum_all()
                    .unwrap()
                    .to_scalar::<f32>()
                    .unwrap()
            })
            .sum();
        assert!(branch_grad > 0.0);
        // The branch is built with the config: none without it.
        let plain = ParamStore::new(4);
        cfg.lidar_branch = None;
        SpfNet::new(&cfg, Ablation::None, &plain, &dev).unwrap();
        assert!(
            plain
                .tensors()
                .iter()
                .all(|(k, _)| !k.starts_with("lidar_branch."))
        );
    }

    /// `Nearest` repeats each stride-2 output over a 2×2 block (the reference); `Bilinear`
    /// interpolates between the same samples: same weights, same block means in the interior
    /// up to the interpolation, but no constant blocks.
    #[test]
    fn output_upsample_nearest_repeats_blocks_and_bilinear_interpolates() {
        let dev = Device::Cpu;
        let mut cfg = Preset::Quick.config().model;
        let params = ParamStore::new(5);
        let (h, w) = (64, 88);
        let x = Tensor::rand(0f32, 1f32, (1, 4, h, w), &dev).unwrap();
        let mut range = |up| {
            cfg.output_upsample = up;
            let net = SpfNet::new(&cfg, Ablation::None, &params, &dev).unwrap();
            let out = net.forward_t(&x, false).unwrap();
            assert_eq!(out.range_m.dims(), &[1, 1, h, w]);
            out.range_m.flatten_all().unwrap().to_vec1::<f32>().unwrap()
        };
        let (near, bil) = (
            range(OutputUpsample::Nearest),
            range(OutputUpsample::Bilinear),
        );
        // Largest difference inside the 2×2 blocks of the output.
        let block_spread = |r: &[f32]| {
            let mut s = 0f32;
            for i in (0..h).step_by(2) {
                for j in (0..w).step_by(2) {
                    let v = [
                        r[i * w + j],
                        r[i * w + j + 1],
                        r[(i + 1) * w + j],
                        r[(i + 1) * w + j + 1],
                    ];
                    let (lo, hi) = v
                        .iter()
                        .fold((f32::MAX, f32::MIN), |(a, b), &x| (a.min(x), b.max(x)));
                    s = s.max(hi - lo);
                }
            }
            s
        };
        assert_eq!(block_spread(&near), 0.0);
        assert!(block_spread(&bil) > 1e-6, "bilinear output is blocky");
        // A bilinear sample with weights (3/4, 1/4) per axis lies within the range of the
        // stride-2 samples, i.e. of the nearest output: same extremes or inside them.
        let (nl, nh) = near
            .iter()
            .fold((f32::MAX, f32::MIN), |(a, b), &x| (a.min(x), b.max(x)));
        assert!(bil.iter().all(|&v| v >= nl - 1e-5 && v <= nh + 1e-5));
    }

    #[test]
    fn quick_model_maps_any_input_size_to_the_same_output_size() {
        let cfg = Preset::Quick.config().model;
        let dev = Device::Cpu;
        let params = ParamStore::new(3);
        let net = SpfNet::new(&cfg, Ablation::None, &params, &dev).unwrap();
        for (h, w) in [(64, 88), (45, 77)] {
            let x = Tensor::ones((2, 4, h, w), candle_core::DType::F32, &dev).unwrap();
            let out = net.forward_t(&x, false).unwrap();
            assert_eq!(out.logits.dims(), &[2, 2, h, w]);
            assert_eq!(out.range_m.dims(), &[2, 1, h, w]);
            let p = out
                .support_probability()
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap();
            assert!(p.iter().all(|p| (0.0..=1.0).contains(p)));
        }
        assert!(params.parameter_count() > 10_000);
        let bad = Tensor::ones((1, 3, 64, 64), candle_core::DType::F32, &dev).unwrap();
        assert!(net.forward_t(&bad, false).is_err());
    }

    /// `only-rgb` zeroes the LiDAR channel and `only-lidar` the RGB channels after the
    /// normalisation (paper IV-C; `Ablation`'s doc): inputs that differ only there give the
    /// same output, bit for bit, while the kept channels still change it.
    #[test]
    fn ablations_remove_their_channels() {
        let cfg = Preset::Quick.config().model;
        let dev = Device::Cpu;
        let a = Tensor::rand(0f32, 1.0, (1, 4, 64, 64), &dev).unwrap();
        // `a` with channels `range` multiplied by 7 (U(0, 1) values: none stays the same).
        let scaled = |range: std::ops::Range<usize>| {
            let parts: Vec<Tensor> = (0..4)
                .map(|c| {
                    let x = a.narrow(1, c, 1).unwrap();
                    if range.contains(&c) {
                        (x * 7.0).unwrap()
                    } else {
                        x
                    }
                })
                .collect();
            Tensor::cat(&parts, 1).unwrap()
        };
        let max_diff = |x: &Tensor, y: &Tensor| {
            (x - y)
                .unwrap()
                .abs()
                .unwrap()
                .max_all()
                .unwrap()
                .to_scalar::<f32>()
                .unwrap()
        };
        for (ablation, removed, kept) in [
            (Ablation::OnlyRgb, 3..4, 0..3),
            (Ablation::OnlyLidar, 0..3, 3..4),
        ] {
            let params = ParamStore::new(1);
            let net = SpfNet::new(&cfg, ablation, &params, &dev).unwrap();
            let n = net.normalise(&scaled(removed.clone())).unwrap();
            for c in removed.clone() {
                let zero = n.narrow(1, c, 1).unwrap().abs().unwrap().max_all().unwrap();
                assert_eq!(zero.to_scalar::<f32>().unwrap(), 0.0, "{ablation:?} {c}");
            }
            let ya = net.forward_t(&a, false).unwrap();
            let yb = net.forward_t(&scaled(removed.clone()), false).unwrap();
            assert_eq!(max_diff(&ya.range_m, &yb.range_m), 0.0, "{ablation:?}");
            assert_eq!(max_diff(&ya.logits, &yb.logits), 0.0, "{ablation:?}");
            let yc = net.forward_t(&scaled(kept), false).unwrap();
            assert!(max_diff(&ya.range_m, &yc.range_m) > 0.0, "{ablation:?}");
        }
    }

    /// `LidarResidual` adds the input's LiDAR channel (un-normalised, 0 without a return) to
    /// the head's range: with the same weights, the two heads differ by exactly x_d; the
    /// only-rgb ablation, which does not see the LiDAR, keeps the absolute head; `predict`
    /// leaves the pixels without a return without a range.
    #[test]
    fn lidar_residual_head_adds_the_lidar_return() {
        let dev = Device::Cpu;
        let (h, w) = (64, 88);
        let rgb: Vec<f32> = (0..3 * h * w).map(|i| (i % 17) as f32 / 17.0).collect();
        // Returns at every third pixel, 1–4 m.
        let lidar: Vec<f32> = (0..h * w)
            .map(|i| {
                if i % 3 == 0 {
                    1.0 + (i % 31) as f32 / 10.0
                } else {
                    0.0
                }
            })
            .collect();
        let mut cfg = Preset::Quick.config().model;
        for ablation in [Ablation::None, Ablation::OnlyLidar, Ablation::OnlyRgb] {
            let params = ParamStore::new(4);
            let mut run = |out| {
                cfg.range_output = out;
                let net = SpfNet::new(&cfg, ablation, &params, &dev).unwrap();
                (
                    net.lidar_residual(),
                    net.predict(&rgb, &lidar, [h, w], &dev).unwrap(),
                )
            };
            let (abs_flag, abs) = run(RangeOutput::Absolute);
            let (res_flag, res) = run(RangeOutput::LidarResidual);
            assert!(!abs_flag);
            assert_eq!(res_flag, ablation != Ablation::OnlyRgb, "{ablation:?}");
            assert_eq!(abs.support_probability, res.support_probability);
            for (i, &x) in lidar.iter().enumerate() {
                let (a, r) = (abs.range_m[i], res.range_m[i]);
                assert!(a.is_finite());
                if !res_flag {
                    assert_eq!(a, r, "{ablation:?} pixel {i}");
                } else if x > 0.0 {
                    assert!(
                        (r - (a + x)).abs() < 1e-5,
                        "{ablation:?} pixel {i}: {r} vs {a} + {x}"
                    );
                } else {
                    assert!(
                        r.is_nan(),
                        "{ablation:?} pixel {i} has no return but a range {r}"
                    );
                }
            }
        }
    }

    /// `LidarGate`: ŷ = y + σ(s)·(x_d − y) where x_d > 0, y elsewhere; `LidarResidual`:
    /// y + x_d; `Absolute`: y (hand-computed values).
    #[test]
    fn range_from_head_follows_its_formulas() {
        let dev = Device::Cpu;
        // Three pixels: (y, s, x_d) = (2, 0, 3), (1, ln 3, 5), (4, 9, 0).
        let y = Tensor::from_slice(
            &[
                0f32,
                0.0,
                0.0,
                0.0,
                0.0,
                0.0,
                2.0,
                1.0,
                4.0,
                0.0,
                3f32.ln(),
                9.0,
            ],
            (1, 4, 1, 3),
            &dev,
        )
        .unwrap();
        let x_d = Tensor::from_slice(&[3f32, 5.0, 0.0], (1, 1, 1, 3), &dev).unwrap();
        let got = |m| {
            range_from_head(m, &y, &x_d, None)
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap()
        };
        let close = |a: Vec<f32>, b: [f32; 3]| {
            assert!(
                a.iter().zip(&b).all(|(a, b)| (a - b).abs() < 1e-6),
                "{a:?} vs {b:?}"
            )
        };
        close(got(RangeOutput::Absolute), [2.0, 1.0, 4.0]);
        close(got(RangeOutput::LidarResidual), [5.0, 6.0, 4.0]);
        // σ(0) = 1/2: 2 + (3 − 2)/2; σ(ln 3) = 3/4: 1 + 3/4·4; no return: y whatever s.
        close(got(RangeOutput::LidarGate), [2.5, 4.0, 4.0]);
    }
}
