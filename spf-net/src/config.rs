//! Model and training configuration, with the presets `paper`, `cpu` and `quick`.
//!
//! `SpfConfig::default()` is the paper (Sec. IV-B; reference notes B, C): EfficientNet-B5,
//! 540×720 frames cropped to 352×704 for training, batch 6, 9000 steps, AdamW with a OneCycle
//! schedule (max lr 3.57e-4), w = 0.02 for the range loss.

use serde::{Deserialize, Serialize};

use crate::error::{NetError, Result};

/// Which encoder the U-Net uses.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum EncoderConfig {
    /// [`crate::encoder::PlainEncoder`]: five stride-2 stages of conv3×3+BN+ReLU.
    Plain {
        /// Channels of the five stages.
        widths: Vec<usize>,
        /// Convolutions per stage.
        depth: usize,
    },
    /// EfficientNet-B0…B7 (`b0`…`b7`) or EfficientNet-Lite0…Lite4 (`lite0`…`lite4`).
    EfficientNet {
        /// `b5`, `lite0`, ….
        variant: String,
        /// Start from the ImageNet weights (`cargo xtask weights`); only Lite0 ships them.
        pretrained: bool,
    },
}

/// The U-Net's architecture and input normalisation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ModelConfig {
    /// The encoder.
    pub encoder: EncoderConfig,
    /// Channels of the 1×1 convolution on the bottleneck (paper: 2048).
    pub bottleneck_width: usize,
    /// Output channels of the four up-sampling stages, coarsest first (paper: 1024, 512, 256, 128).
    pub decoder_widths: Vec<usize>,
    /// Channels of the conv3×3 before the 1×1 output head (paper: 64).
    pub head_width: usize,
    /// LeakyReLU slope of the decoder (paper: 0.01).
    pub leaky_slope: f32,
    /// Per-channel input mean: R, G, B in [0, 1], LiDAR range in m (reference notes B3, RGB order).
    pub input_mean: [f32; 4],
    /// Per-channel input standard deviation, same order.
    pub input_std: [f32; 4],
    /// Frame size the network sees, [rows, cols] px; recordings of another size are resampled.
    pub image_size: [usize; 2],
    /// Initial stem filters of the LiDAR channel when the encoder starts from an RGB
    /// checkpoint (paper: Glorot).
    pub lidar_stem_init: LidarStemInit,
    /// How the decoder's stride-2 output is brought to the input size (reference: nearest).
    pub output_upsample: OutputUpsample,
    /// What the range channel of the head means (paper: the absolute range).
    pub range_output: RangeOutput,
    /// The plane of a [`RangeOutput::PlaneRatio`] head; fitted to the training frames before
    /// training when absent ([`crate::reference::ReferencePlane::fit`]).
    pub reference_plane: Option<crate::reference::ReferencePlane>,
    /// A fifth input channel: the cosine between each pixel's ray and gravity
    /// ([`crate::reference::ray_down_cosines`]), so that the network knows where each pixel
    /// looks (CoordConv-like; not in the paper). Along one row of a fisheye image the ground's
    /// range varies twofold, and random column crops hide the column; the cosine is the same
    /// function of the range over flat ground in every column. Needs the camera model and
    /// gravity at inference.
    pub geometry_input: bool,
    /// A second, plain encoder on the LiDAR channel alone (with the geometry channel when
    /// [`ModelConfig::geometry_input`]), whose taps are concatenated with the main encoder's
    /// at every stride before the decoder: late fusion beside the paper's early fusion, so the
    /// decoder sees LiDAR features that the pretrained RGB stem cannot drown (not in the paper).
    ///
    /// Measured on the standard preset's data before the flowering grass (cpu preset, w = 0.1,
    /// batch 2, 1500 steps, branch 16/24/32/48/64 × 2, fused output against the truth, the three
    /// test worlds per environment pooled, 2026-12-24): SPF All 0.307 ± 0.012 over seeds 0–2
    /// against 0.313 ± 0.005 without (forest 0.304 vs 0.313, hillside 0.428 vs 0.415, meadow
    /// 0.181 vs 0.215, urban 0.211 vs 0.234); with a failed camera 0.344 ± 0.019 against 0.393 ±
    /// 0.133 — the network keeps a working LiDAR path. only-lidar with the branch 0.278 ± 0.004
    /// (seeds 0–1), so the fused model still trails it; fine-tuned from those only-lidar weights
    /// (`spf train --init-from`, 1500 more steps) SPF reaches 0.294 ± 0.005, worse than where it
    /// started (the camera's arrival costs the LiDAR fit: validation 0.085 → 0.22 m at step 100,
    /// 0.103–0.109 at the end). An option.
    pub lidar_branch: Option<LidarBranch>,
}

/// The plain encoder of [`ModelConfig::lidar_branch`].
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LidarBranch {
    /// Channels of its five stride-2 stages.
    pub widths: Vec<usize>,
    /// Convolutions per stage.
    pub depth: usize,
}

impl ModelConfig {
    /// Channels of the encoder's input: R, G, B, LiDAR range, and the ray-gravity cosine with
    /// [`ModelConfig::geometry_input`].
    pub fn input_channels(&self) -> usize {
        4 + usize::from(self.geometry_input)
    }

    /// Channels of the LiDAR branch's input: the LiDAR range, and the ray-gravity cosine with
    /// [`ModelConfig::geometry_input`].
    pub fn lidar_branch_channels(&self) -> usize {
        1 + usize::from(self.geometry_input)
    }

    /// Whether the network needs its pixels' ray-gravity cosines.
    pub fn needs_geometry(&self) -> bool {
        self.geometry_input || self.range_output.uses_reference_plane()
    }
}

/// What the head's range channel predicts.
///
/// The LiDAR-covered pixels are the ones the filter moves and the ones Table I scores. Where
/// the LiDAR already saw the support surface (bare soil, a path, leaf litter, short lawn) the
/// best output is the return itself, which a decoder ending at stride 2 cannot copy from a
/// sparse input channel: it predicts a smooth range field and loses the exact returns. With
/// [`RangeOutput::LidarResidual`] the head predicts the correction to the pixel's LiDAR return
/// instead (the reference code's off-by-default `sprase_traj_mask` option, reference notes
/// C2): ŷ = x_d + Δ where x_d > 0, trained on the labelled pixels that have a return only.
/// Pixels without a return get no range (NaN from `predict`); the fused output (eq. 3, the
/// deploy node's LiDAR coverage) never uses them. A model that does not see the LiDAR (the
/// only-rgb ablation, or a training view whose LiDAR image is blanked) predicts the absolute
/// range, as there is no return to correct.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RangeOutput {
    /// The range along the pixel ray, m (paper).
    #[default]
    Absolute,
    /// The correction to the pixel's LiDAR return, m.
    LidarResidual,
    /// A gated choice between the return and an absolute range: the head gives the range y and
    /// a fourth channel, a gate logit s, and ŷ = y + σ(s)·(x_d − y) where x_d > 0 (y elsewhere,
    /// so every labelled pixel trains y). The gate learns where the return is the support
    /// surface (σ → 1: the exact return is kept) and where it is not (σ → 0: the absolute,
    /// spatially smoothed prediction, which also averages the canopy returns' scatter). Not in
    /// the paper or the reference code. Ignored (ŷ = y) by a model that does not see the LiDAR.
    LidarGate,
    /// The range relative to where the pixel's ray meets a reference plane below the camera:
    /// ŷ = r_ref · exp(s) for the head's output s ([`crate::reference`]). Over flat ground s is
    /// the same in every column of a fisheye image, whose range along a row varies twofold, so
    /// the labels of the path's columns teach the others. Needs the pixel rays (the camera
    /// model and gravity) at inference. Not in the paper or the reference code.
    ///
    /// Measured on the standard preset's data (cpu model, batch 2, 1500 steps, seed 0, fused
    /// output against the truth, 2026-12-24), against the absolute head's 0.349 m on All:
    /// with one fixed plane normal (the training frames' mean gravity) All 0.618, meadow 0.701
    /// — a degree of roll moves a grazing ray's r_ref by a tenth — which led to the per-frame
    /// gravity of [`crate::reference`]. Worse than the absolute head; an option only.
    PlaneRatio,
    /// The range as an offset from where the pixel's ray meets the reference plane of
    /// [`RangeOutput::PlaneRatio`]: ŷ = r_ref + s, in metres (as well conditioned as the
    /// absolute head at long range, where a unit of the ratio head's s is metres of range).
    /// Measured as [`RangeOutput::PlaneRatio`]: with the frames' own gravity All 0.830 m —
    /// meadow 0.245 (absolute: 0.251) but hillside 1.455: on slopes the horizontal plane is
    /// metres off, and the network keeps close to it. An option only.
    PlaneOffset,
}

impl RangeOutput {
    /// Whether the head's range is relative to the reference plane ([`crate::reference`]).
    pub fn uses_reference_plane(self) -> bool {
        matches!(self, RangeOutput::PlaneRatio | RangeOutput::PlaneOffset)
    }
}

/// Resampling of the decoder's stride-2 output (logits and range) to the input size.
///
/// The reference decoder ends at stride 2 and resizes by nearest neighbour (reference notes B2),
/// so the range image is constant over 2×2 blocks. Near the horizon the true range changes fast
/// from row to row (≈ d²/h per radian: ≈ 0.5 m per row at 5 m for a camera 0.6 m up on a
/// 180-row fisheye), so those blocks cost accuracy where the range is largest; bilinear
/// interpolation (PyTorch `align_corners = false`) follows a smooth range field between the
/// samples at no cost in parameters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OutputUpsample {
    /// Nearest neighbour (reference code).
    #[default]
    Nearest,
    /// Bilinear, `align_corners = false` (CPU kernels only).
    Bilinear,
}

/// How the stem filters of the LiDAR channel start when the rest of the stem is a pretrained
/// RGB stem.
///
/// ImageNet stems are far larger than a Glorot draw: Lite0's RGB filters have a standard
/// deviation of 0.76, a Glorot-uniform 4→32 3×3 stem 0.077. The stem's batch norm then sees
/// the LiDAR channel at about a tenth of the RGB channels' scale, and AdamW's steps (≈ `lr`
/// per step) barely change that over a CPU-sized training run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LidarStemInit {
    /// Glorot (Xavier) uniform over the new stem's fans (paper IV-B).
    #[default]
    Glorot,
    /// The same Glorot draw rescaled to the standard deviation of the pretrained RGB filters.
    ///
    /// Measured with the cpu preset (the geometry channel rescaled too) on the standard
    /// preset's data, batch 2, 1500 steps, fused output against the truth (2026-12-24). The
    /// three test worlds per environment pooled, seeds 0–3 against Glorot's 0–2: All 0.314 ±
    /// 0.015 against 0.313 ± 0.005 (forest 0.325 ± 0.032 vs 0.313 ± 0.005, hillside 0.412 vs
    /// 0.415, meadow 0.203 vs 0.215); with a failed camera (black image, LiDAR kept) 0.330 ±
    /// 0.021 against 0.393 ± 0.133 — the network then uses its LiDAR channel — and validation on
    /// held-out training frames 0.097–0.108 m against 0.119–0.142. In the standard pipeline
    /// (seeds 0–1, first test world) against the Glorot run: All 0.313 ± 0.030 vs 0.306 ±
    /// 0.004, forest 0.376 ± 0.068 vs 0.333, on the label pixels 0.189 ± 0.022 vs 0.165 ±
    /// 0.005 (forest 0.239 ± 0.057 vs 0.174 ± 0.010), camera failed 0.344 vs 0.422, meadow map
    /// SPF / Raw 0.42 vs 0.48 (FoV). The same mean with a larger spread between seeds on the
    /// fused output, the paper's measure: an option, not the preset.
    MatchRgb,
}

impl Default for ModelConfig {
    fn default() -> Self {
        ModelConfig {
            encoder: EncoderConfig::EfficientNet {
                variant: "b5".into(),
                pretrained: false,
            },
            bottleneck_width: 2048,
            decoder_widths: vec![1024, 512, 256, 128],
            head_width: 64,
            leaky_slope: 0.01,
            input_mean: [0.404, 0.394, 0.387, 0.120],
            input_std: [0.300, 0.320, 0.322, 1.17],
            image_size: [540, 720],
            lidar_stem_init: LidarStemInit::Glorot,
            output_upsample: OutputUpsample::Nearest,
            reference_plane: None,
            geometry_input: false,
            range_output: RangeOutput::Absolute,
            lidar_branch: None,
        }
    }
}

/// Training ablations (paper IV-C).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Ablation {
    /// SPF as published.
    #[default]
    None,
    /// The LiDAR channel zeroed (after normalisation) in training and inference.
    OnlyRgb,
    /// The RGB channels zeroed.
    OnlyLidar,
    /// No hand labels: the segmentation label of every sample is "support where a range
    /// label exists, rigid elsewhere".
    NoHandLabel,
}

impl Ablation {
    /// Parse `none`, `only-rgb`, `only-lidar`, `no-hand-label`.
    pub fn parse(s: &str) -> Result<Self> {
        Ok(match s {
            "none" => Ablation::None,
            "only-rgb" => Ablation::OnlyRgb,
            "only-lidar" => Ablation::OnlyLidar,
            "no-hand-label" => Ablation::NoHandLabel,
            _ => {
                return Err(NetError::BadConfig {
                    field: "ablation".into(),
                    reason: format!("`{s}` is not none|only-rgb|only-lidar|no-hand-label"),
                });
            }
        })
    }

    /// The name `parse` accepts.
    pub fn name(self) -> &'static str {
        match self {
            Ablation::None => "none",
            Ablation::OnlyRgb => "only-rgb",
            Ablation::OnlyLidar => "only-lidar",
            Ablation::NoHandLabel => "no-hand-label",
        }
    }
}

/// Class weights of the segmentation cross-entropy.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ClassWeights {
    /// Every labelled pixel counts once (the paper).
    #[default]
    Uniform,
    /// scikit-learn's "balanced" weights from the training frames' labelled pixels,
    /// `w_c = n / (2 · n_c)`: a rare class (rigid obstacles are 0.2 % of a meadow frame) is
    /// not learned away as "always support".
    Balanced,
}

impl ClassWeights {
    /// Parse `uniform`, `balanced`.
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "uniform" => Ok(ClassWeights::Uniform),
            "balanced" => Ok(ClassWeights::Balanced),
            _ => Err(NetError::BadConfig {
                field: "train.seg_class_weights".into(),
                reason: format!("`{s}` is not uniform|balanced"),
            }),
        }
    }

    /// The weights of classes 0 (rigid) and 1 (support) given their pixel counts; a class with
    /// no pixels gets weight 1 (it never enters the loss).
    pub fn weights(self, counts: [u64; 2]) -> [f32; 2] {
        match self {
            ClassWeights::Uniform => [1.0; 2],
            ClassWeights::Balanced => {
                let n = (counts[0] + counts[1]) as f64;
                counts.map(|c| {
                    if c == 0 {
                        1.0
                    } else {
                        (n / (2.0 * c as f64)) as f32
                    }
                })
            }
        }
    }
}

/// Optimiser, schedule, loss and augmentation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// Optimiser steps.
    pub steps: usize,
    /// Samples per step.
    pub batch_size: usize,
    /// Training crop [rows, cols] px, taken from the `image_size` frame (paper: 352×704).
    pub crop: [usize; 2],
    /// Peak learning rate of the OneCycle schedule.
    pub max_lr: f64,
    /// Initial lr = max_lr / div_factor.
    pub div_factor: f64,
    /// Final lr = initial lr / final_div_factor.
    pub final_div_factor: f64,
    /// Fraction of the steps spent warming up.
    pub pct_start: f64,
    /// AdamW β1 cycles from `beta1_max` (start, end) to `beta1_min` (peak lr).
    pub beta1_min: f64,
    /// See `beta1_min`.
    pub beta1_max: f64,
    /// AdamW β2.
    pub beta2: f64,
    /// AdamW ε.
    pub eps: f64,
    /// AdamW decoupled weight decay.
    pub weight_decay: f64,
    /// Learning rate of the encoder's parameters (names `encoder.*`) relative to the schedule's
    /// (1 = the paper's single rate). Below 1 the pretrained encoder moves less than the fresh
    /// decoder: the usual discriminative fine-tuning, not in the paper.
    pub encoder_lr_scale: f64,
    /// Global gradient-norm clip (0 = off).
    pub clip_grad_norm: f64,
    /// w of L = L_seg + w·L_de (paper eq. 4: 0.02).
    pub range_loss_weight: f64,
    /// Weight λ of the free-space loss, L += λ·L_fs (`loss::free_space_loss`; not in the
    /// paper; 0 = off). Measured with the `cpu` preset on the standard preset's data (1500
    /// steps at batch 2, seed 0, fused output against the truth on the test recordings,
    /// 2026-12-24): λ = 1 gives All 0.510 m against 0.331 without, forest 0.780 against 0.359
    /// (urban 0.538 against 0.215); the same constraint as the post-processing clamp of
    /// `spf-fuse` (`FuseConfig::clamp_to_lidar`) improves every variant instead.
    pub free_space_loss_weight: f64,
    /// Weight of the LiDAR loss on returns without a label, L += λ·L_pc (`loss::lidar_loss`;
    /// the reference code's 2022 branches, not in the paper; 0 = off). Measured on the standard
    /// preset's data (cpu model, 1500 steps at batch 2, seeds 0–1, fused output against the
    /// truth on the test recordings, 2026-12-23): λ = 0.5 gives All 0.534 ± 0.011 m against
    /// 0.334 ± 0.005 without (meadow 0.523 vs 0.218): in grass it pulls the range up to the
    /// canopy returns.
    pub lidar_loss_weight: f64,
    /// Weight λ of the distillation loss, L += λ·L_kd (`loss::distill_loss`; not in the paper;
    /// 0 = off): the mean square between the range channel and the per-pixel average of the
    /// teacher models' ranges ([`crate::train::TrainRun::teachers`], e.g. the only-rgb and
    /// only-lidar ablations) over the batch's LiDAR pixels within `label_range_m`, labelled or
    /// not. The teachers see the training batch as the student does, modality dropout included;
    /// a single-modal teacher sits out the samples that lost its modality. Measured
    /// on the standard preset's data with its own only-rgb and only-lidar models as teachers
    /// (cpu preset, 1500 steps at batch 2, seeds 0–1, the fused output against the truth, All,
    /// first test world / the three test worlds per environment pooled; 2026-12-25): λ = 10
    /// gives 0.300 ± 0.003 / 0.303 ± 0.011 m against 0.325 ± 0.003 / 0.330 ± 0.004 without
    /// teachers (dropout off alike), λ = 30 0.300 ± 0.027 / 0.299 ± 0.020; the urban
    /// domain-shift recording gets worse (0.331 and 0.313 against 0.243). λ = 10 with the cpu
    /// preset's RGB dropout 0.5 (the only-rgb teacher sitting out the blanked samples): 0.327 ±
    /// 0.038 / 0.328 ± 0.035, and 0.304 ± 0.095 on the first world with a failed camera
    /// (0.811 ± 0.163 with the dropout off).
    pub distill_weight: f64,
    /// Weight μ of the mask distillation loss, L += μ·L_kd,seg (`loss::distill_seg_loss`; not in
    /// the paper; 0 = off): the cross-entropy of the mask logits against the teachers' mean class
    /// probabilities on the same pixels as `distill_weight`'s (the LiDAR pixels the fusion
    /// decides on), with the same teachers.
    pub distill_seg_weight: f64,
    /// Decay d of the exponential moving average of the weights ([`crate::optim::WeightAverage`];
    /// not in the paper; 0 = off). When on, validation, `best.safetensors` and
    /// `model.safetensors` use the average, which spans the last ≈ 1/(1 − d) steps. Measured as
    /// for `lidar_loss_weight`: d = 0.998 gives All 0.339 ± 0.009 m against 0.334 ± 0.005
    /// without, no change: the OneCycle schedule's long low-rate tail already averages.
    pub weight_average_decay: f64,
    /// σ² floor of the range loss, m² (σ⁻² would explode on exact foothold cells). Measured as
    /// for `free_space_loss_weight`: 0.01 and 0.04 instead of the cpu preset's 0.001 give All
    /// 0.333 and 0.335 m against 0.331, the hillside better (0.399, 0.378 against 0.430) and
    /// the forest worse (0.397, 0.400 against 0.359).
    pub variance_floor_m2: f64,
    /// Label pixels with a variance above this are not used, m² (reference: 1.0).
    pub max_label_variance_m2: f64,
    /// Label pixels outside (min, max) range are not used, m (reference: 0.001, 10).
    pub label_range_m: [f64; 2],
    /// Class weights of L_seg (the paper: uniform).
    pub seg_class_weights: ClassWeights,
    /// At least this many frames of every batch carry a segmentation label, drawn from their
    /// own shuffled stream (0 = one shuffle of all frames, the paper). With one hand-labelled
    /// frame in seven, a plain shuffle at batch 2 leaves 3 steps in 4 without any L_seg.
    pub seg_frames_per_batch: usize,
    /// Horizontal flip probability.
    pub flip_probability: f64,
    /// Colour jitter with p = 0.5 per training sample: x' = clamp(x^γ · b · g_c, 0, 1) on the
    /// R, G, B channels with γ, b, g_R, g_G, g_B each U(1 − s, 1 + s), s =
    /// [`TrainConfig::colour_jitter_strength`]; the LiDAR channel and the labels are untouched.
    /// On by default; `false` turns it off (in `spf train --config FILE`:
    /// `{"train": {"colour_jitter": false}}`).
    pub colour_jitter: bool,
    /// Half-width s of the colour jitter's factors (0.1: U(0.9, 1.1)); in (0, 1). Measured as
    /// `crop_edge_probability`: s = 0.3 gives All 0.335, 0.311 m against 0.331, 0.301 at 0.1.
    pub colour_jitter_strength: f64,
    /// Modality dropout (not in the paper; [0, 0] = off): the probabilities that a training
    /// sample's camera image is blanked (RGB 0) or its LiDAR image (range 0: no returns). A
    /// sample loses at most one of the two; the labels stay. It keeps the network from leaning
    /// on one modality where the other carries the signal. The single-modal ablations ignore it.
    pub modality_dropout: [f64; 2],
    /// Patch mixing (CutMix-like, Yun et al. 2019; not in the paper; 0 = off): the probability
    /// that a training sample takes a random rectangle of its crop (15–50 % of the area, the
    /// crop's aspect ratio) — input and labels — from the next sample of its batch, at the
    /// same pixels. Each pixel keeps its ray, so input and label still agree there; the mixed
    /// context keeps the network from recalling a training frame as a whole. Measured as for
    /// `lidar_loss_weight`, over seeds 0–3: p = 0.5 improves forest (0.369 m, the seeds 0.329–
    /// 0.439, against 0.408, 0.404–0.412, without) but not All (0.365, 0.317–0.421, against
    /// 0.344, 0.329–0.365; meadow 0.22–0.34 against 0.22–0.26). p = 0.25 did better: All
    /// 0.319 over seeds 0–3 (0.299–0.329), forest 0.353, meadow 0.195–0.239; but only-lidar
    /// gains as much (0.300 over seeds 0–3 against 0.327 without; forest 0.319), so SPF's gap
    /// to it stays (0.019 m). The `cpu` preset uses p = 0.25.
    pub patch_mix_probability: f64,
    /// Probability that a training crop narrower than the frame is put at the frame's left or
    /// right edge (each half the time) instead of a uniform column (not in the paper; 0 = off).
    /// Uniform origins put the outermost columns into 1 / (W − w + 1) of the crops (1/81 for
    /// 160 of 240 columns), where a fisheye sees the ground farthest along each row; at p the
    /// outer columns are in at least p / 2 of them. Measured with the cpu preset's geometry
    /// input (standard preset's data, seeds 0–1, 2026-12-24): p = 0.5 gives All 0.323, 0.331 m
    /// against 0.331, 0.301 without; off in the presets.
    pub crop_edge_probability: f64,
    /// Validate (and keep the best checkpoint) every this many steps.
    pub validate_every: usize,
    /// Write the resumable checkpoint every this many steps.
    pub checkpoint_every: usize,
    /// Seed of initialisation, shuffling and augmentation.
    pub seed: u64,
    /// Ablation.
    pub ablation: Ablation,
    /// Fraction of each dataset's samples held out for validation (every k-th sample).
    pub validation_fraction: f64,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            steps: 9000,
            batch_size: 6,
            crop: [352, 704],
            max_lr: 3.57e-4,
            div_factor: 25.0,
            final_div_factor: 100.0,
            pct_start: 0.3,
            beta1_min: 0.85,
            beta1_max: 0.95,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay: 0.1,
            encoder_lr_scale: 1.0,
            clip_grad_norm: 0.1,
            range_loss_weight: 0.02,
            free_space_loss_weight: 0.0,
            lidar_loss_weight: 0.0,
            distill_weight: 0.0,
            distill_seg_weight: 0.0,
            weight_average_decay: 0.0,
            variance_floor_m2: 1e-3,
            max_label_variance_m2: 1.0,
            label_range_m: [0.001, 10.0],
            seg_class_weights: ClassWeights::Uniform,
            seg_frames_per_batch: 0,
            flip_probability: 0.5,
            colour_jitter: true,
            colour_jitter_strength: 0.1,
            modality_dropout: [0.0, 0.0],
            patch_mix_probability: 0.0,
            crop_edge_probability: 0.0,
            validate_every: 100,
            checkpoint_every: 100,
            seed: 0,
            ablation: Ablation::None,
            validation_fraction: 0.1,
        }
    }
}

/// Model + training: what `spf train` writes into `MODEL_DIR/config.json`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SpfConfig {
    /// Architecture.
    pub model: ModelConfig,
    /// Training.
    pub train: TrainConfig,
}

/// Named configurations.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Preset {
    /// The paper: B5, 540×720 → 352×704 crops, batch 6, 9000 steps (a GPU job).
    Paper,
    /// The robot's CPU: pretrained Lite0 on 180×240 frames (see [`Preset::config`]).
    Cpu,
    /// Tiny: a plain encoder on 64×88 frames, 600 steps (≈ 50 s on 2 cores) — tests and CI.
    Quick,
}

impl Preset {
    /// Parse `paper`, `cpu`, `quick`.
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "paper" => Ok(Preset::Paper),
            "cpu" => Ok(Preset::Cpu),
            "quick" => Ok(Preset::Quick),
            _ => Err(NetError::BadConfig {
                field: "preset".into(),
                reason: format!("`{s}` is not paper|cpu|quick"),
            }),
        }
    }

    /// The configuration.
    ///
    /// `cpu`: EfficientNet-Lite0 (ImageNet weights, ReLU6, no SE) at 180×240 — the standard
    /// 360×270 camera halved (the 720×540 one divided by 3), which keeps the aspect ratio and
    /// still puts a 0.5 m grass tuft 3 m ahead at ~10 px — with a decoder of 128/64/32/16
    /// (bottleneck 128, head 16), and the ray-gravity cosine as a fifth input
    /// ([`ModelConfig::geometry_input`]: the camera model and pose are needed at inference).
    /// Chosen by measuring the forward on this project's 2-core
    /// machine (2026-12-17, `cargo bench -p spf-net --bench model` and its PyTorch peer):
    ///
    /// | input | decoder | spf-kernels | PyTorch |
    /// |---|---|---|---|
    /// | 264×352 | 256/128/64/32 | 332 ms | 264 ms |
    /// | 192×256 | 256/128/64/32 | 191 ms | 112 ms |
    /// | 192×256 | 128/64/32/16 | 144 ms | 99 ms |
    /// | 180×240 | 128/64/32/16 | 99–114 ms | 79–98 ms |
    /// | 144×192 | 128/64/32/16 | 77 ms | 72 ms |
    ///
    /// The decoder's 3×3 convolutions at strides 2–16 were 2/3 of the old model's FLOPs; below
    /// 180×240 the encoder's fixed per-layer costs dominate and the gain is small. On one
    /// thread the forward takes ≈ 130 ms, so the online filter reaches camera rate by running
    /// two frames at once, one per core (`spf filter --jobs`). Training crops keep every row
    /// (180×160; crops that cut rows hide which row is which, and the support range depends
    /// mostly on the row), batch 4, with RGB modality dropout 0.5 (below).
    pub fn config(self) -> SpfConfig {
        match self {
            Preset::Paper => SpfConfig::default(),
            Preset::Cpu => SpfConfig {
                model: ModelConfig {
                    encoder: EncoderConfig::EfficientNet {
                        variant: "lite0".into(),
                        pretrained: true,
                    },
                    bottleneck_width: 128,
                    decoder_widths: vec![128, 64, 32, 16],
                    head_width: 16,
                    image_size: [180, 240],
                    // The ray-gravity cosine as a fifth input (`ModelConfig::geometry_input`,
                    // not in the paper). Standard preset's data, batch 2, 1500 steps, fused
                    // output against the truth on the test recordings (2026-12-24), seeds 0–3
                    // against the same seeds without it: All 0.331, 0.301, 0.309, 0.317
                    // (mean 0.315) against 0.349, 0.359, 0.368, 0.345 (0.355), better in every
                    // seed; means over seeds 0–3 meadow 0.216, hillside 0.387, forest 0.352,
                    // urban 0.240 (seeds 0–1 without: 0.251, 0.455, 0.374, 0.208). The outer
                    // image columns' support, predicted 0.18–0.74 m short without it (forest),
                    // is 0.12–0.62 m short with it (seed 0). only-lidar does not gain (0.288,
                    // 0.308 against 0.285, 0.297): the LiDAR returns already tell it where it
                    // looks. Crops at the frame edges (`crop_edge_probability` 0.5) on top: 0.323,
                    // 0.331, no better.
                    geometry_input: true,
                    // The paper's absolute range head. The gated LiDAR head
                    // (`RangeOutput::LidarGate`, not in the paper) was measured on the standard
                    // preset's data, 600 steps at batch 2, fused output against the truth on
                    // the test recordings (2026-12-18), over four independent seed pairs
                    // against two for this head: All 0.393 vs 0.392, forest 0.400 vs 0.448,
                    // urban 0.225 vs 0.309, but meadow 0.302 vs 0.276 and hillside 0.494 vs
                    // 0.464. It keeps exact returns on bare ground and loses in grass, the
                    // paper's case, so it stays an option.
                    ..ModelConfig::default()
                },
                train: TrainConfig {
                    steps: 1500,
                    batch_size: 4,
                    crop: [180, 160],
                    validate_every: 100,
                    checkpoint_every: 50,
                    seg_class_weights: ClassWeights::Balanced,
                    seg_frames_per_batch: 1,
                    // Half the training views without the camera image (not in the paper;
                    // the single-modal ablations ignore it). Standard preset, 600 steps at
                    // batch 2, RMSE against the truth on the test recordings (2026-12-17):
                    // All 0.384 → 0.334 (seed 0) and 0.409 → 0.342 (seed 1), forest 0.493 →
                    // 0.365 and 0.463 → 0.381; with bilinear output 0.395 → 0.398 (forest
                    // 0.465 → 0.437). Without it the fused model leans on the training
                    // worlds' appearance: it fits held-out frames of the training recordings
                    // better (validation 0.12 vs 0.19 m) and the new test worlds worse.
                    // 0.7 went too far (All 0.490). Re-run on another CPU (AMD EPYC, same data
                    // and seeds; the kernels round differently): All 0.391 ± 0.029, forest
                    // 0.456 ± 0.069, against only-lidar's 0.318 — so the gain above is within
                    // the spread between machines, and RGB still costs SPF against LiDAR alone.
                    // Measured again with today's preset (its 120 s training recordings, batch
                    // 2, 1500 steps, seeds 0–3, the three test worlds per environment pooled,
                    // fused output against the truth, 2026-12-24): P_RGB = 0.5 gives All 0.338
                    // (seeds 0–1 0.318 ± 0.006, 2–3 0.359 ± 0.031), 0.25 gives 0.319 ± 0.018
                    // and 0 (the paper) 0.318 ± 0.018; held-out training frames 0.145, 0.130
                    // and 0.118 m. With the camera failed (first test world, `spf eval
                    // --camera-failure`) they give 0.314 ± 0.034 (seeds 0–1), 0.657 ± 0.195
                    // and 0.790 ± 0.220: below 0.5 the fused model has no working LiDAR-only
                    // mode. Kept at 0.5: ≈ 0.02 m with the camera (about one standard deviation
                    // of four seeds) for a dead camera at the LiDAR-only ablation's accuracy.
                    modality_dropout: [0.5, 0.0],
                    // Patch mixing at p = 0.25 (see `TrainConfig::patch_mix_probability`):
                    // SPF All 0.344 → 0.319 m over seeds 0–3, forest 0.408 → 0.353. In the
                    // standard pipeline (`--seeds 2`, 2026-12-24) against the run without it:
                    // SPF All 0.333 → 0.314, forest 0.407 → 0.344, only-rgb 0.387 → 0.328,
                    // only-lidar 0.318 → 0.310; meadow map SPF / Raw 0.48 → 0.47 (FoV). The
                    // gain is smaller than those seeds say: a 1500-step training's test-world
                    // RMSE spreads by ±0.04 m with seeds 4–5 too (0.411, 0.334), and with
                    // rounding-level changes (the fused training convolution: 0.310–0.372 over
                    // seeds 0–5, mean 0.351, against 0.299–0.411, mean 0.337, before it).
                    patch_mix_probability: 0.25,
                    // w = 0.1 in L = L_seg + w·L_de (the paper's 0.02 weighs the range loss for
                    // its label scale; not the paper's value). Standard preset's data, batch 2,
                    // 1500 steps, seeds 0–2, fused output against the truth on the three test
                    // worlds per environment pooled (2026-12-24): All 0.313 ± 0.005 against
                    // 0.326 ± 0.005 at 0.02 (forest 0.313 vs 0.324, hillside 0.415 vs 0.434,
                    // meadow 0.215 vs 0.224; on the label pixels 0.181 vs 0.190), the unseen
                    // urban lawn worse (0.234 vs 0.203); mIoU vs truth 95.2 vs 95.8. The
                    // ablations gain as much or more (standard pipeline, seeds 0–1, same pooled
                    // worlds): only-lidar 0.313 → 0.285, only-rgb 0.328 → 0.330, so SPF's lead
                    // over only-rgb narrows (0.316 vs 0.330) and only-lidar's over SPF grows.
                    range_loss_weight: 0.1,
                    ..TrainConfig::default()
                },
            },
            Preset::Quick => SpfConfig {
                model: ModelConfig {
                    encoder: EncoderConfig::Plain {
                        widths: vec![8, 16, 24, 32, 48],
                        depth: 1,
                    },
                    bottleneck_width: 48,
                    decoder_widths: vec![32, 24, 16, 16],
                    head_width: 16,
                    image_size: [64, 88],
                    ..ModelConfig::default()
                },
                train: TrainConfig {
                    steps: 600,
                    batch_size: 4,
                    // Every row, as the `cpu` preset: the support range depends mostly on
                    // the row (48×88 crops, which cut rows, left the range channel behind the
                    // raw LiDAR on meadow once the sky was labelled: 0.87 vs 0.75 m).
                    crop: [64, 64],
                    // A short run needs a higher peak to get anywhere.
                    max_lr: 3e-3,
                    validate_every: 100,
                    checkpoint_every: 100,
                    seg_class_weights: ClassWeights::Balanced,
                    seg_frames_per_batch: 1,
                    ..TrainConfig::default()
                },
            },
        }
    }
}

impl SpfConfig {
    /// Check sizes and ranges; the error names the field.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &str, reason: String| {
            Err(NetError::BadConfig {
                field: field.into(),
                reason,
            })
        };
        let m = &self.model;
        let t = &self.train;
        if m.decoder_widths.len() != 4 || m.decoder_widths.contains(&0) {
            return bad(
                "model.decoder_widths",
                format!("needs 4 positive widths, got {:?}", m.decoder_widths),
            );
        }
        if m.bottleneck_width == 0 || m.head_width == 0 {
            return bad("model.head_width", "widths must be positive".into());
        }
        if m.image_size[0] < 32 || m.image_size[1] < 32 {
            return bad(
                "model.image_size",
                format!("{:?} is below 32×32 (five stride-2 stages)", m.image_size),
            );
        }
        if m.input_std.iter().any(|s| !(s.is_finite() && *s > 0.0))
            || m.input_mean.iter().any(|x| !x.is_finite())
        {
            return bad(
                "model.input_std",
                "means must be finite and stds positive".into(),
            );
        }
        if let Some(p) = &m.reference_plane {
            p.validate()?;
        }
        if let Some(b) = &m.lidar_branch
            && (b.widths.len() != 5 || b.widths.contains(&0) || b.depth == 0)
        {
            return bad(
                "model.lidar_branch",
                format!(
                    "needs 5 positive stage widths and depth ≥ 1, got {:?} × {}",
                    b.widths, b.depth
                ),
            );
        }
        if t.crop[0] < 32
            || t.crop[1] < 32
            || t.crop[0] > m.image_size[0]
            || t.crop[1] > m.image_size[1]
        {
            return bad(
                "train.crop",
                format!(
                    "{:?} must lie within 32×32 … image_size {:?}",
                    t.crop, m.image_size
                ),
            );
        }
        if t.steps == 0 || t.batch_size == 0 {
            return bad(
                "train.steps",
                "steps and batch_size must be positive".into(),
            );
        }
        if !(t.encoder_lr_scale.is_finite() && t.encoder_lr_scale >= 0.0) {
            return bad(
                "train.encoder_lr_scale",
                format!("{} is not a finite scale ≥ 0", t.encoder_lr_scale),
            );
        }
        for (field, w) in [
            ("train.free_space_loss_weight", t.free_space_loss_weight),
            ("train.lidar_loss_weight", t.lidar_loss_weight),
            ("train.distill_weight", t.distill_weight),
            ("train.distill_seg_weight", t.distill_seg_weight),
        ] {
            if !(w.is_finite() && w >= 0.0) {
                return bad(field, format!("{w} is not a finite weight ≥ 0"));
            }
        }
        if !(t.colour_jitter_strength > 0.0 && t.colour_jitter_strength < 1.0) {
            return bad(
                "train.colour_jitter_strength",
                format!("{} is not in (0, 1)", t.colour_jitter_strength),
            );
        }
        for (field, p) in [
            ("train.patch_mix_probability", t.patch_mix_probability),
            ("train.crop_edge_probability", t.crop_edge_probability),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return bad(field, format!("{p} is not a probability"));
            }
        }
        if !(0.0..1.0).contains(&t.weight_average_decay) {
            return bad(
                "train.weight_average_decay",
                format!("{} is not a decay in [0, 1)", t.weight_average_decay),
            );
        }
        if !(t.max_lr > 0.0 && t.div_factor > 0.0 && t.final_div_factor > 0.0) {
            return bad(
                "train.max_lr",
                "max_lr and the div factors must be positive".into(),
            );
        }
        if !(0.0..1.0).contains(&t.pct_start) {
            return bad(
                "train.pct_start",
                format!("{} is not in [0, 1)", t.pct_start),
            );
        }
        if t.seg_frames_per_batch > t.batch_size {
            return bad(
                "train.seg_frames_per_batch",
                format!(
                    "{} exceeds the batch size {}",
                    t.seg_frames_per_batch, t.batch_size
                ),
            );
        }
        if t.variance_floor_m2.is_nan() || t.variance_floor_m2 <= 0.0 {
            return bad("train.variance_floor_m2", "must be positive".into());
        }
        let [p_rgb, p_lidar] = t.modality_dropout;
        if !(p_rgb >= 0.0 && p_lidar >= 0.0 && p_rgb + p_lidar <= 1.0) {
            return bad(
                "train.modality_dropout",
                format!("{:?}: each ≥ 0, their sum ≤ 1", t.modality_dropout),
            );
        }
        if !(0.0..1.0).contains(&t.validation_fraction) {
            return bad(
                "train.validation_fraction",
                format!("{} is not in [0, 1)", t.validation_fraction),
            );
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_validate_and_round_trip_through_json() {
        for p in [Preset::Paper, Preset::Cpu, Preset::Quick] {
            let c = p.config();
            c.validate().unwrap();
            let back: SpfConfig =
                serde_json::from_str(&serde_json::to_string(&c).unwrap()).unwrap();
            assert_eq!(back, c);
        }
        // The paper's numbers (Sec. IV-B).
        let d = SpfConfig::default();
        assert_eq!(
            (d.train.batch_size, d.train.steps, d.train.crop),
            (6, 9000, [352, 704])
        );
        assert_eq!(d.train.range_loss_weight, 0.02);
    }

    #[test]
    fn bad_values_name_their_field() {
        let mut c = Preset::Quick.config();
        c.train.crop = [500, 88];
        let e = c.validate().unwrap_err().to_string();
        assert!(e.contains("train.crop"), "{e}");
        for decay in [1.0, -0.1, f64::NAN] {
            let mut c = Preset::Quick.config();
            c.train.weight_average_decay = decay;
            let e = c.validate().unwrap_err().to_string();
            assert!(e.contains("train.weight_average_decay"), "{decay}: {e}");
        }
        assert!(Ablation::parse("rgb").is_err());
        assert_eq!(Ablation::parse("only-lidar").unwrap().name(), "only-lidar");
    }
}
