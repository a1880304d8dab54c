//! Training data in memory: dataset samples resampled to the network's frame size, the
//! train/validation split, augmentation (random crop, horizontal flip, colour jitter) and
//! batches as tensors (reference notes C1–C2).
//!
//! Resampling to another frame size (the `cpu` preset runs at 180×240 on 360×270 recordings):
//! RGB is box-averaged over each output pixel's source block; the sparse LiDAR range keeps the
//! *nearest* return of the block (smallest positive range, as a z-buffer at the coarse
//! resolution would); labels, variances, classes and ground truth take the block's centre pixel.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use candle_core::{Device, Tensor};
use spf_dataset::{Manifest, Sample, read_sample};
use spf_types::CameraInfo;
use spf_types::rng::Rng;

use crate::config::{Ablation, TrainConfig};
use crate::error::{CandleContext, NetError, Result};

/// One frame at the network's size, planar f32 (row-major).
#[derive(Debug, Clone)]
pub struct Frame {
    /// Rows, cols.
    pub size: [usize; 2],
    /// R, G, B planes in [0, 1] (3·H·W).
    pub rgb: Vec<f32>,
    /// Raw LiDAR range x_d, m (0 = no return).
    pub lidar_range_m: Vec<f32>,
    /// Range label y_de, m (0 = none).
    pub label_range_m: Vec<f32>,
    /// Label variance, m² (NaN = none).
    pub label_variance_m2: Vec<f32>,
    /// Segmentation label (0 rigid, 1 support, 255 unknown), when the sample has one.
    pub seg_label: Option<Vec<u8>>,
    /// True range, m (NaN = none).
    pub gt_range_m: Option<Vec<f32>>,
    /// True class (0 rigid, 1 support, 255 none).
    pub gt_class: Option<Vec<u8>>,
    /// Environment name.
    pub environment: String,
    /// Source sample file.
    pub source: PathBuf,
    /// Unit rays of the pixels, camera optical frame, planar x, y, z (3·H·W; `[0, 0, 0]` where
    /// the camera has none), shared by the frames of one camera; `None` when the sample's
    /// camera info gives no camera model.
    pub rays_camera: Option<Arc<Vec<f32>>>,
    /// Gravity (unit, down) in the camera optical frame at the frame's stamp, when the
    /// sample's camera pose is finite.
    pub down_camera: Option<[f64; 3]>,
}

fn block(o: usize, n_out: usize, n_in: usize) -> (usize, usize) {
    let a = o * n_in / n_out;
    let b = ((o + 1) * n_in / n_out).max(a + 1);
    (a, b.min(n_in))
}

/// The network inputs of one frame resampled to `size` = [rows, cols] (see the module doc):
/// `rgb` is H×W×3 u8 (row-major, channels last), `lidar_range_m` H×W (0 or non-finite = no
/// return), `in_size` = [H, W]. Returns planar R, G, B in [0, 1], the LiDAR range (0 = none)
/// and, per output pixel, the source index of its block's centre.
pub fn resample_inputs(
    rgb: &[u8],
    lidar_range_m: &[f32],
    in_size: [usize; 2],
    size: [usize; 2],
) -> Result<(Vec<f32>, Vec<f32>, Vec<usize>)> {
    let [h_in, w_in] = in_size;
    if rgb.len() != 3 * h_in * w_in || lidar_range_m.len() != h_in * w_in {
        return Err(NetError::LengthMismatch {
            name: "resample inputs",
            got: rgb.len() + lidar_range_m.len(),
            expected: 4 * h_in * w_in,
        });
    }
    let [h, w] = size;
    let n = h * w;
    let same = (h_in, w_in) == (h, w);
    let mut rgb_out = vec![0f32; 3 * n];
    let mut lidar = vec![0f32; n];
    let mut centre = vec![0usize; n];
    for r in 0..h {
        let (r0, r1) = if same { (r, r + 1) } else { block(r, h, h_in) };
        for c in 0..w {
            let (c0, c1) = if same { (c, c + 1) } else { block(c, w, w_in) };
            let o = r * w + c;
            let mut acc = [0f32; 3];
            let mut best = f32::INFINITY;
            for rr in r0..r1 {
                for cc in c0..c1 {
                    let i = rr * w_in + cc;
                    for k in 0..3 {
                        acc[k] += rgb[3 * i + k] as f32;
                    }
                    let x = lidar_range_m[i];
                    if x.is_finite() && x > 0.0 && x < best {
                        best = x;
                    }
                }
            }
            let cnt = ((r1 - r0) * (c1 - c0)) as f32 * 255.0;
            for k in 0..3 {
                rgb_out[k * n + o] = acc[k] / cnt;
            }
            lidar[o] = if best.is_finite() { best } else { 0.0 };
            centre[o] = ((r0 + r1) / 2) * w_in + (c0 + c1) / 2;
        }
    }
    Ok((rgb_out, lidar, centre))
}

/// Resample a dataset sample to `size` = [rows, cols] (see the module doc).
pub fn frame_from_sample(s: &Sample, size: [usize; 2], source: &Path) -> Result<Frame> {
    frame_with_rays(s, size, source, &RayCache::default())
}

/// The pixel rays of one camera at one frame size (`None`: the camera info gives no model).
type CameraRays = (CameraInfo, [usize; 2], Option<Arc<Vec<f32>>>);

/// The pixel rays of the cameras met so far.
#[derive(Default)]
struct RayCache(Mutex<Vec<CameraRays>>);

impl RayCache {
    fn rays(&self, info: &CameraInfo, size: [usize; 2], centre: &[usize]) -> Option<Arc<Vec<f32>>> {
        let mut known = self.0.lock().expect("ray cache lock");
        if let Some((_, _, r)) = known
            .iter()
            .find(|(i, s, _)| i.same_camera(info) && *s == size)
        {
            return r.clone();
        }
        let rays = crate::reference::pixel_rays(info, centre).ok();
        known.push((info.clone(), size, rays.clone()));
        rays
    }
}

fn frame_with_rays(s: &Sample, size: [usize; 2], source: &Path, cache: &RayCache) -> Result<Frame> {
    s.validate()?;
    let in_size = [s.rgb.height as usize, s.rgb.width as usize];
    let (rgb, lidar, centre) = resample_inputs(&s.rgb.data, &s.lidar_range_m.data, in_size, size)?;
    let pick_f = |v: &[f32]| centre.iter().map(|&i| v[i]).collect::<Vec<f32>>();
    let pick_u = |v: &[u8]| centre.iter().map(|&i| v[i]).collect::<Vec<u8>>();
    let label: Vec<f32> = pick_f(&s.label_range_m.data)
        .into_iter()
        .map(|x| if x.is_finite() && x > 0.0 { x } else { 0.0 })
        .collect();
    // Gravity in the camera frame: the odom frame's −z seen from the camera.
    let down = s.odom_from_camera.rotation.inverse() * nalgebra::Vector3::new(0.0, 0.0, -1.0);
    Ok(Frame {
        size,
        rgb,
        lidar_range_m: lidar,
        label_range_m: label,
        label_variance_m2: pick_f(&s.label_variance_m2.data),
        seg_label: s.seg_label.as_ref().map(|m| pick_u(&m.data)),
        gt_range_m: s.gt_range_m.as_ref().map(|g| pick_f(&g.data)),
        gt_class: s.gt_class.as_ref().map(|g| pick_u(&g.data)),
        environment: s.environment.clone(),
        source: source.to_owned(),
        rays_camera: cache.rays(&s.camera_info, size, &centre),
        down_camera: down
            .iter()
            .all(|v| v.is_finite())
            .then(|| [down.x, down.y, down.z]),
    })
}

/// Every sample of the datasets in `dirs`, resampled to `size`, in manifest order.
pub fn load_frames(dirs: &[PathBuf], size: [usize; 2]) -> Result<Vec<Frame>> {
    use rayon::prelude::*;
    let mut files = Vec::new();
    for d in dirs {
        let m = Manifest::read(d)?;
        if m.samples.is_empty() {
            return Err(NetError::BadConfig {
                field: "dataset".into(),
                reason: format!("{} has no samples", d.display()),
            });
        }
        files.extend(m.samples.iter().map(|e| d.join(&e.file)));
    }
    let cache = RayCache::default();
    files
        .par_iter()
        .map(|p| frame_with_rays(&read_sample(p)?, size, p, &cache))
        .collect()
}

/// Check that every frame has its pixel rays and gravity (what the geometry input and the
/// reference-plane heads need).
///
/// # Errors
/// [`NetError::BadConfig`] naming the first frame whose camera info gives no camera model or
/// whose camera pose is not finite.
pub fn check_geometry(frames: &[Frame]) -> Result<()> {
    for f in frames {
        let missing = match (&f.rays_camera, f.down_camera) {
            (None, _) => "its camera info gives no camera model",
            (_, None) => "its camera pose is not finite",
            _ => continue,
        };
        return Err(NetError::BadConfig {
            field: "model.geometry_input".into(),
            reason: format!(
                "the model needs each pixel's ray and gravity, and {}: {missing}",
                f.source.display()
            ),
        });
    }
    Ok(())
}

/// Split frames into (train, validation) indices: every k-th frame, k = round(1/fraction),
/// goes to validation (time-interleaved, so both halves see every environment).
pub fn split(n: usize, validation_fraction: f64) -> (Vec<usize>, Vec<usize>) {
    if validation_fraction <= 0.0 || n < 2 {
        return ((0..n).collect(), Vec::new());
    }
    let k = (1.0 / validation_fraction).round().max(2.0) as usize;
    (0..n).partition(|i| i % k != k / 2)
}

/// Per-pixel label validity of the range loss (reference notes C2): label in (min, max) and
/// variance finite and ≤ max.
pub fn label_valid(label: f32, var: f32, t: &TrainConfig) -> bool {
    let [lo, hi] = t.label_range_m;
    (label as f64) > lo
        && (label as f64) < hi
        && var.is_finite()
        && (var as f64) <= t.max_label_variance_m2
}

/// The segmentation target of pixel `i` of `f` (0 rigid, 1 support), given whether its range
/// label is valid: the sample's label, or under the no-hand-label ablation the valid-label
/// region as support and everything else as rigid (paper IV-C).
fn seg_target(f: &Frame, i: usize, range_valid: bool, t: &TrainConfig) -> Option<u8> {
    match (t.ablation, &f.seg_label) {
        (Ablation::NoHandLabel, _) => Some(range_valid as u8),
        (_, Some(s)) => Some(s[i]).filter(|&s| s <= 1),
        (_, None) => None,
    }
}

/// Whether `f` gives any pixel a segmentation target under `t`'s ablation.
pub fn has_seg_target(f: &Frame, t: &TrainConfig) -> bool {
    t.ablation == Ablation::NoHandLabel || f.seg_label.is_some()
}

/// Pixels per segmentation class (rigid, support) over whole `frames`: what
/// [`crate::config::ClassWeights::weights`] balances.
pub fn seg_class_counts(frames: &[&Frame], t: &TrainConfig) -> [u64; 2] {
    let mut counts = [0u64; 2];
    for f in frames.iter().filter(|f| has_seg_target(f, t)) {
        for i in 0..f.size[0] * f.size[1] {
            let valid = label_valid(f.label_range_m[i], f.label_variance_m2[i], t);
            if let Some(s) = seg_target(f, i, valid, t) {
                counts[s as usize] += 1;
            }
        }
    }
    counts
}

/// A batch as tensors.
#[derive(Debug, Clone)]
pub struct Batch {
    /// [N, 4, h, w]: R, G, B, LiDAR range (un-normalised).
    pub input: Tensor,
    /// [N, 2, h, w] one-hot segmentation target scaled by its class weight (all zero where
    /// unknown).
    pub seg_onehot: Tensor,
    /// Pixels with a segmentation target.
    pub seg_pixels: usize,
    /// Σ of the class weights of those pixels (the cross-entropy's normaliser, as PyTorch's
    /// `CrossEntropyLoss(weight=…)`).
    pub seg_weight_sum: f64,
    /// [N, 1, h, w] range label, m (0 where unused).
    pub range_label_m: Tensor,
    /// [N, 1, h, w] σ⁻² weight of the range loss (0 where unused).
    pub range_weight: Tensor,
    /// Pixels with a range target.
    pub range_pixels: usize,
    /// [N, 1, h, w] cosine between each pixel's ray and gravity (the ray of the source pixel
    /// it was taken from: a flipped view keeps each pixel's own), when every frame has rays and
    /// gravity ([`crate::reference`]).
    pub ray_down_cos: Option<Tensor>,
}

impl Batch {
    /// Keep the range targets only on pixels whose input has a LiDAR return (range > 0 after
    /// the view's modality dropout): the training targets of a
    /// [`crate::config::RangeOutput::LidarResidual`] head, whose range at the other pixels is
    /// not defined. The segmentation targets stay.
    pub fn keep_range_targets_on_lidar_pixels(&mut self) -> Result<()> {
        let ctx = "range targets on LiDAR pixels";
        let (n, _, h, w) = self.input.dims4().ctx(ctx)?;
        let lidar: Vec<f32> = self
            .input
            .narrow(1, 3, 1)
            .and_then(|t| t.flatten_all())
            .and_then(|t| t.to_dtype(candle_core::DType::F32))
            .and_then(|t| t.to_vec1())
            .ctx(ctx)?;
        let dtype = self.range_weight.dtype();
        let mut weight: Vec<f32> = self
            .range_weight
            .flatten_all()
            .and_then(|t| t.to_dtype(candle_core::DType::F32))
            .and_then(|t| t.to_vec1())
            .ctx(ctx)?;
        let mut kept = 0usize;
        for (wt, &x) in weight.iter_mut().zip(&lidar) {
            if x > 0.0 {
                kept += usize::from(*wt > 0.0);
            } else {
                *wt = 0.0;
            }
        }
        let device = self.input.device();
        self.range_weight = Tensor::from_vec(weight, (n, 1, h, w), device)
            .and_then(|t| t.to_dtype(dtype))
            .ctx(ctx)?;
        self.range_pixels = kept;
        Ok(())
    }
}

/// How a batch is cut from its frames.
#[derive(Debug, Clone, Copy)]
pub struct View {
    /// First row and column of the crop.
    pub origin: [usize; 2],
    /// Mirror left–right.
    pub flip: bool,
    /// Colour jitter: gamma, brightness, per-channel gain (all 1 = none).
    pub jitter: [f32; 5],
    /// Blank the camera image (RGB 0) / the LiDAR image (range 0): modality dropout.
    pub blank: [bool; 2],
    /// Patch mixing: rows `[r0, r1)` and columns `[c0, c1)` of the crop (input and labels)
    /// come from the next sample of the batch, at the same pixels.
    pub patch: Option<[usize; 4]>,
}

impl View {
    /// The whole frame, unchanged.
    pub const IDENTITY: View = View {
        origin: [0, 0],
        flip: false,
        jitter: [1.0; 5],
        blank: [false; 2],
        patch: None,
    };

    /// A random view of a `size` frame cropped to `crop` (seeded by `rng`).
    pub fn random(rng: &mut Rng, size: [usize; 2], crop: [usize; 2], t: &TrainConfig) -> View {
        let origin = [
            rng.below(size[0] - crop[0] + 1),
            rng.below(size[1] - crop[1] + 1),
        ];
        let flip = rng.uniform() < t.flip_probability;
        let mut jitter = [1.0f32; 5];
        if t.colour_jitter && rng.uniform() < 0.5 {
            let s = t.colour_jitter_strength;
            for j in &mut jitter {
                *j = rng.range(1.0 - s, 1.0 + s) as f32;
            }
        }
        // Drawn only when on, so that runs without it keep their random streams; the
        // single-modal ablations see one modality only and have nothing to drop.
        let mut blank = [false; 2];
        let [p_rgb, p_lidar] = match t.ablation {
            Ablation::None | Ablation::NoHandLabel => t.modality_dropout,
            Ablation::OnlyRgb | Ablation::OnlyLidar => [0.0; 2],
        };
        if p_rgb + p_lidar > 0.0 {
            let u = rng.uniform();
            blank = [u < p_rgb, u >= p_rgb && u < p_rgb + p_lidar];
        }
        // Drawn last and only when on, for the same reason.
        let mut patch = None;
        if t.patch_mix_probability > 0.0 && rng.uniform() < t.patch_mix_probability {
            // 15–50 % of the crop's area, at the crop's aspect ratio.
            let side = rng.range(0.15, 0.5).sqrt();
            let rows = ((crop[0] as f64 * side).round() as usize).clamp(1, crop[0]);
            let cols = ((crop[1] as f64 * side).round() as usize).clamp(1, crop[1]);
            let r0 = rng.below(crop[0] - rows + 1);
            let c0 = rng.below(crop[1] - cols + 1);
            patch = Some([r0, r0 + rows, c0, c0 + cols]);
        }
        // Drawn after everything else and only when on, for the same reason.
        let mut origin = origin;
        if t.crop_edge_probability > 0.0 && rng.uniform() < t.crop_edge_probability {
            origin[1] = if rng.uniform() < 0.5 {
                0
            } else {
                size[1] - crop[1]
            };
        }
        View {
            origin,
            flip,
            jitter,
            blank,
            patch,
        }
    }
}

/// Cut a batch of `crop` size from `frames` with one view per frame; `seg_weights` weighs the
/// segmentation classes (rigid, support).
pub fn make_batch(
    frames: &[&Frame],
    views: &[View],
    crop: [usize; 2],
    t: &TrainConfig,
    seg_weights: [f32; 2],
    device: &Device,
) -> Result<Batch> {
    let [h, w] = crop;
    let np = h * w;
    let nb = frames.len();
    let mut input = vec![0f32; nb * 4 * np];
    let mut onehot = vec![0f32; nb * 2 * np];
    let mut label = vec![0f32; nb * np];
    let mut weight = vec![0f32; nb * np];
    // Which pixels carry a range label / a segmentation label (of which class).
    let mut has_range = vec![false; nb * np];
    let mut seg_class = vec![None::<u8>; nb * np];
    let with_rays = frames
        .iter()
        .all(|f| f.rays_camera.is_some() && f.down_camera.is_some());
    let mut cosines = vec![0f32; if with_rays { nb * np } else { 0 }];
    for (b, (f, v)) in frames.iter().zip(views).enumerate() {
        let [fh, fw] = f.size;
        if v.origin[0] + h > fh || v.origin[1] + w > fw {
            return Err(NetError::BadConfig {
                field: "crop".into(),
                reason: format!(
                    "crop {crop:?} at {:?} exceeds the {fh}×{fw} frame",
                    v.origin
                ),
            });
        }
        let fnp = fh * fw;
        let [gamma, bright, g0, g1, g2] = v.jitter;
        let gains = [g0, g1, g2];
        for r in 0..h {
            for c in 0..w {
                let src_c = if v.flip { w - 1 - c } else { c };
                let i = (v.origin[0] + r) * fw + v.origin[1] + src_c;
                let o = r * w + c;
                for k in 0..3 {
                    let x = f.rgb[k * fnp + i];
                    let x = if v.blank[0] {
                        0.0
                    } else if v.jitter == [1.0; 5] {
                        x
                    } else {
                        (x.powf(gamma) * bright * gains[k]).clamp(0.0, 1.0)
                    };
                    input[(b * 4 + k) * np + o] = x;
                }
                input[(b * 4 + 3) * np + o] = if v.blank[1] { 0.0 } else { f.lidar_range_m[i] };
                if let (Some(fr), Some(g), true) =
                    (f.rays_camera.as_deref(), f.down_camera, with_rays)
                {
                    cosines[b * np + o] = crate::reference::ray_down_cos_at(fr, i, g);
                }
                let (y, var) = (f.label_range_m[i], f.label_variance_m2[i]);
                let valid = label_valid(y, var, t);
                if valid {
                    label[b * np + o] = y;
                    weight[b * np + o] = (1.0 / (var as f64).max(t.variance_floor_m2)) as f32;
                    has_range[b * np + o] = true;
                }
                if let Some(s) = seg_target(f, i, valid, t) {
                    onehot[(b * 2 + s as usize) * np + o] = seg_weights[s as usize];
                    seg_class[b * np + o] = Some(s);
                }
            }
        }
    }
    // Patch mixing reads the samples as cut above, whatever the order of the samples.
    if nb > 1 && views.iter().any(|v| v.patch.is_some()) {
        let (input0, onehot0, label0, weight0) =
            (input.clone(), onehot.clone(), label.clone(), weight.clone());
        let (has_range0, seg_class0, cosines0) =
            (has_range.clone(), seg_class.clone(), cosines.clone());
        for (b, v) in views.iter().enumerate().take(nb) {
            let Some([r0, r1, c0, c1]) = v.patch else {
                continue;
            };
            let n = (b + 1) % nb;
            for r in r0..r1.min(h) {
                for c in c0..c1.min(w) {
                    let o = r * w + c;
                    for k in 0..4 {
                        input[(b * 4 + k) * np + o] = input0[(n * 4 + k) * np + o];
                    }
                    for k in 0..2 {
                        onehot[(b * 2 + k) * np + o] = onehot0[(n * 2 + k) * np + o];
                    }
                    if with_rays {
                        cosines[b * np + o] = cosines0[n * np + o];
                    }
                    label[b * np + o] = label0[n * np + o];
                    weight[b * np + o] = weight0[n * np + o];
                    has_range[b * np + o] = has_range0[n * np + o];
                    seg_class[b * np + o] = seg_class0[n * np + o];
                }
            }
        }
    }
    let range_pixels = has_range.iter().filter(|&&x| x).count();
    let seg_pixels = seg_class.iter().flatten().count();
    let seg_weight_sum: f64 = seg_class
        .iter()
        .flatten()
        .map(|&s| seg_weights[s as usize] as f64)
        .sum();
    let ctx = "batch tensors";
    Ok(Batch {
        input: Tensor::from_vec(input, (nb, 4, h, w), device).ctx(ctx)?,
        seg_onehot: Tensor::from_vec(onehot, (nb, 2, h, w), device).ctx(ctx)?,
        seg_pixels,
        seg_weight_sum,
        range_label_m: Tensor::from_vec(label, (nb, 1, h, w), device).ctx(ctx)?,
        range_weight: Tensor::from_vec(weight, (nb, 1, h, w), device).ctx(ctx)?,
        range_pixels,
        ray_down_cos: if with_rays {
            Some(Tensor::from_vec(cosines, (nb, 1, h, w), device).ctx(ctx)?)
        } else {
            None
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ClassWeights;

    #[test]
    fn resampling_keeps_the_nearest_lidar_return_and_averages_colour() {
        let s = Sample::example(8, 6);
        let f = frame_from_sample(&s, [3, 4], Path::new("x")).unwrap();
        // Output pixel (0, 0) covers source rows 0..2, cols 0..2: source indices 0, 1, 8, 9.
        // Example LiDAR: 0 where i % 3 == 0, else 0.5·i → returns 0.5 (i=1), 4.0 (i=8) → 0.5.
        assert_eq!(f.lidar_range_m[0], 0.5);
        // Example RGB channel 0 at pixel i is (3i·7) mod 256: i = 0, 1, 8, 9 → 0, 21, 168, 189.
        let mean = (0.0 + 21.0 + 168.0 + 189.0) / 4.0 / 255.0;
        assert!((f.rgb[0] - mean).abs() < 1e-6, "{}", f.rgb[0]);
        // Same size: an exact copy.
        let g = frame_from_sample(&s, [6, 8], Path::new("x")).unwrap();
        assert_eq!(g.lidar_range_m, s.lidar_range_m.data);
    }

    /// Modality dropout blanks one modality of a sample and keeps its labels; the draw
    /// frequencies follow the configured probabilities; without it the random stream is the
    /// one of a run without the option.
    #[test]
    fn modality_dropout_blanks_one_modality_and_keeps_the_labels() {
        let s = Sample::example(8, 6);
        let f = frame_from_sample(&s, [6, 8], Path::new("x")).unwrap();
        let t = TrainConfig::default();
        let full =
            make_batch(&[&f], &[View::IDENTITY], [6, 8], &t, [1.0; 2], &Device::Cpu).unwrap();
        for (blank, zeroed) in [([true, false], 0..3), ([false, true], 3..4)] {
            let v = View {
                blank,
                ..View::IDENTITY
            };
            let b = make_batch(&[&f], &[v], [6, 8], &t, [1.0; 2], &Device::Cpu).unwrap();
            let x = b.input.flatten_all().unwrap().to_vec1::<f32>().unwrap();
            let x0 = full.input.flatten_all().unwrap().to_vec1::<f32>().unwrap();
            for c in 0..4 {
                let (got, was) = (&x[c * 48..(c + 1) * 48], &x0[c * 48..(c + 1) * 48]);
                if zeroed.contains(&c) {
                    assert!(got.iter().all(|&v| v == 0.0), "channel {c} not blanked");
                    assert!(
                        was.iter().any(|&v| v != 0.0),
                        "channel {c} was blank already"
                    );
                } else {
                    assert_eq!(got, was, "channel {c} changed");
                }
            }
            assert_eq!(b.range_pixels, full.range_pixels);
            assert_eq!(b.seg_pixels, full.seg_pixels);
        }
        // Frequencies: 4000 draws at (0.2, 0.3); binomial std ≤ √(4000·0.25) ≈ 32 → ±5σ = 160.
        let mut t2 = t.clone();
        t2.modality_dropout = [0.2, 0.3];
        let mut rng = Rng::new(7);
        let mut n = [0usize; 2];
        for _ in 0..4000 {
            let v = View::random(&mut rng, [6, 8], [6, 8], &t2);
            assert!(!(v.blank[0] && v.blank[1]), "both modalities blanked");
            n[0] += v.blank[0] as usize;
            n[1] += v.blank[1] as usize;
        }
        assert!((n[0] as f64 - 800.0).abs() < 160.0, "{n:?}");
        assert!((n[1] as f64 - 1200.0).abs() < 160.0, "{n:?}");
        // The single-modal ablations drop nothing.
        t2.ablation = Ablation::OnlyLidar;
        assert!((0..100).all(|_| View::random(&mut rng, [6, 8], [6, 8], &t2).blank == [false; 2]));
        // Off: the same draws as before the option existed — crop row, crop column, flip (no
        // colour jitter here), and no fourth random number.
        let t_off = TrainConfig {
            colour_jitter: false,
            ..t.clone()
        };
        let (mut a, mut b) = (Rng::new(3), Rng::new(3));
        let _ = View::random(&mut a, [6, 8], [6, 8], &t_off);
        for _ in 0..3 {
            b.uniform();
        }
        assert_eq!(a.state(), b.state());
        // Sum above 1 is a configuration error.
        let mut c = crate::config::Preset::Quick.config();
        c.train.modality_dropout = [0.6, 0.5];
        assert!(c.validate().is_err());
    }

    /// The frames of one camera share one ray table, whatever their stamps; another camera
    /// (other intrinsics) gets its own.
    #[test]
    fn frames_of_one_camera_share_their_rays() {
        let cache = RayCache::default();
        let mut s = Sample::example(8, 6);
        let a = frame_with_rays(&s, [6, 8], Path::new("a"), &cache).unwrap();
        s.camera_info.stamp = spf_types::Stamp(99);
        s.stamp = spf_types::Stamp(99);
        let b = frame_with_rays(&s, [6, 8], Path::new("b"), &cache).unwrap();
        let (ra, rb) = (a.rays_camera.unwrap(), b.rays_camera.unwrap());
        assert!(Arc::ptr_eq(&ra, &rb));
        s.camera_info.k[0] *= 1.1;
        let c = frame_with_rays(&s, [6, 8], Path::new("c"), &cache).unwrap();
        let rc = c.rays_camera.unwrap();
        assert!(!Arc::ptr_eq(&ra, &rc));
        assert_ne!(*ra, *rc);
        assert_eq!(cache.0.lock().unwrap().len(), 2);
    }

    /// Edge crops (`TrainConfig::crop_edge_probability`): at p = 1 every crop touches the left
    /// or the right edge, both about half the time; at p = 0.5 the outermost column is in about
    /// 0.5 / 2 + 0.5 / 81 of the 160-of-240 crops (uniform: 1/81); off, the random stream is
    /// unchanged (without colour jitter: row, column, flip).
    #[test]
    fn edge_crops_cover_the_outer_columns() {
        let mut t = TrainConfig {
            crop_edge_probability: 1.0,
            ..TrainConfig::default()
        };
        let mut rng = Rng::new(11);
        let cols: Vec<usize> = (0..2000)
            .map(|_| View::random(&mut rng, [180, 240], [180, 160], &t).origin[1])
            .collect();
        assert!(cols.iter().all(|&c| c == 0 || c == 80));
        let left = cols.iter().filter(|&&c| c == 0).count();
        // Binomial(2000, 1/2): 5 σ ≈ 112.
        assert!((left as i64 - 1000).abs() < 112, "{left}");
        t.crop_edge_probability = 0.5;
        let covered = (0..20_000)
            .filter(|_| View::random(&mut rng, [180, 240], [180, 160], &t).origin[1] == 0)
            .count() as f64
            / 20_000.0;
        let expected = 0.25 + 0.5 / 81.0;
        // Binomial(20000, 0.256): σ ≈ 0.003.
        assert!(
            (covered - expected).abs() < 0.015,
            "{covered} vs {expected}"
        );
        t.crop_edge_probability = 0.0;
        t.colour_jitter = false;
        let (mut a, mut b) = (Rng::new(3), Rng::new(3));
        let _ = View::random(&mut a, [180, 240], [180, 160], &t);
        for _ in 0..3 {
            b.uniform();
        }
        assert_eq!(a.state(), b.state());
        let mut c = crate::config::Preset::Quick.config();
        c.train.crop_edge_probability = 1.5;
        assert!(c.validate().is_err());
    }

    /// Patch mixing (`TrainConfig::patch_mix_probability`): inside its rectangle a sample holds
    /// the next sample's input and targets at the same pixels, outside its own; the label
    /// counts are those of the mixed batch; drawn rectangles lie in the crop and cover 15–50 %
    /// of it (up to rounding); off, no rectangle is drawn and the random stream is unchanged.
    #[test]
    fn patch_mixing_takes_the_next_samples_pixels_inside_its_rectangle() {
        let s = Sample::example(8, 6);
        let f = frame_from_sample(&s, [6, 8], Path::new("x")).unwrap();
        // A second frame that differs everywhere: other colours, ranges, labels and classes.
        let mut g = f.clone();
        g.rgb.iter_mut().for_each(|x| *x = 1.0 - *x);
        g.lidar_range_m.iter_mut().for_each(|x| *x += 1.0);
        g.label_range_m.iter_mut().for_each(|x| *x += 2.0);
        // (No label on every fourth pixel: the rectangle below holds fewer labels of g than of f.)
        g.label_variance_m2 = (0..48)
            .map(|i| if i % 4 == 0 { f32::NAN } else { 0.04 })
            .collect();
        g.seg_label = Some(vec![0; 48]);
        let t = TrainConfig::default();
        let flat = |x: &Tensor| x.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let w = [1.5f32, 0.5];
        let plain =
            make_batch(&[&f, &g], &[View::IDENTITY; 2], [6, 8], &t, w, &Device::Cpu).unwrap();
        let rect = [1, 4, 2, 7]; // rows 1..4, columns 2..7
        let mixed_view = View {
            patch: Some(rect),
            ..View::IDENTITY
        };
        let mixed = make_batch(
            &[&f, &g],
            &[mixed_view, View::IDENTITY],
            [6, 8],
            &t,
            w,
            &Device::Cpu,
        )
        .unwrap();
        let inside = |o: usize| (1..4).contains(&(o / 8)) && (2..7).contains(&(o % 8));
        let np = 48;
        for (x0, x1, channels) in [
            (flat(&plain.input), flat(&mixed.input), 4),
            (flat(&plain.seg_onehot), flat(&mixed.seg_onehot), 2),
            (flat(&plain.range_label_m), flat(&mixed.range_label_m), 1),
            (flat(&plain.range_weight), flat(&mixed.range_weight), 1),
        ] {
            for k in 0..channels {
                for o in 0..np {
                    let own = x0[k * np + o];
                    let next = x0[(channels + k) * np + o];
                    let want = if inside(o) { next } else { own };
                    assert_eq!(x1[k * np + o], want, "channel {k}, pixel {o}");
                    // The second sample (no rectangle) is unchanged.
                    assert_eq!(x1[(channels + k) * np + o], next);
                }
            }
        }
        // Counts of the mixed batch, from its own targets.
        let wt = flat(&mixed.range_weight);
        assert_eq!(mixed.range_pixels, wt.iter().filter(|&&x| x > 0.0).count());
        assert_ne!(mixed.range_pixels, plain.range_pixels);
        let oh = flat(&mixed.seg_onehot);
        let (mut n, mut sum) = (0, 0f64);
        for b in 0..2 {
            for o in 0..np {
                for k in 0..2 {
                    let x = oh[(b * 2 + k) * np + o];
                    if x > 0.0 {
                        n += 1;
                        sum += x as f64;
                    }
                }
            }
        }
        assert_eq!(mixed.seg_pixels, n);
        assert!((mixed.seg_weight_sum - sum).abs() < 1e-9);
        assert_ne!(mixed.seg_pixels, plain.seg_pixels);
        // A batch of one has no next sample: the rectangle changes nothing.
        let alone = make_batch(&[&f], &[mixed_view], [6, 8], &t, w, &Device::Cpu).unwrap();
        assert_eq!(flat(&alone.input), flat(&plain.input)[..4 * np].to_vec());
        // Draws: p = 1 gives a rectangle in the crop every time, 15–50 % of its area (the
        // side is rounded to whole pixels: on a 60×80 crop at most ±1 row and column).
        let on = TrainConfig {
            patch_mix_probability: 1.0,
            ..TrainConfig::default()
        };
        let mut rng = Rng::new(5);
        for _ in 0..500 {
            let v = View::random(&mut rng, [60, 100], [60, 80], &on);
            let [r0, r1, c0, c1] = v.patch.expect("p = 1");
            assert!(r0 < r1 && r1 <= 60 && c0 < c1 && c1 <= 80, "{:?}", v.patch);
            let area = ((r1 - r0) * (c1 - c0)) as f64 / 4800.0;
            assert!((0.13..=0.53).contains(&area), "{area}");
        }
        // Off (the default): never a rectangle, and the draws of a run without the option.
        let off = TrainConfig {
            colour_jitter: false,
            ..TrainConfig::default()
        };
        let (mut a, mut b) = (Rng::new(3), Rng::new(3));
        assert!(View::random(&mut a, [6, 8], [6, 8], &off).patch.is_none());
        for _ in 0..3 {
            b.uniform();
        }
        assert_eq!(a.state(), b.state());
    }

    /// Colour jitter (`TrainConfig::colour_jitter`): with p = 0.5 a view scales the colours by
    /// x' = clamp(x^γ · b · g_c, 0, 1), γ, b, g_R, g_G, g_B each U(0.9, 1.1); the LiDAR channel
    /// and the targets stay; the draws are a function of the seed; off, nothing changes.
    #[test]
    fn colour_jitter_changes_only_rgb_within_range_seeded_and_can_be_off() {
        let s = Sample::example(8, 6);
        let f = frame_from_sample(&s, [6, 8], Path::new("x")).unwrap();
        // No flip and a crop of the whole frame: only the jitter differs between views.
        let t = TrainConfig {
            flip_probability: 0.0,
            ..TrainConfig::default()
        };
        assert!(t.colour_jitter, "on by default (the paper's augmentation)");
        let flat = |x: &Tensor| x.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let batch = |v: View, t: &TrainConfig| {
            make_batch(&[&f], &[v], [6, 8], t, [1.0; 2], &Device::Cpu).unwrap()
        };
        let plain = batch(View::IDENTITY, &t);
        let x0 = flat(&plain.input);
        // Example RGB byte of pixel p, channel c is (7·(3p + c)) mod 256: 255 at 3p + c = 73
        // (7·73 = 511 = 255 + 256), i.e. pixel 24, green: x = 1.0, which the clamp must keep.
        assert_eq!(x0[48 + 24], 1.0);
        let draw = |seed: u64, t: &TrainConfig| -> Vec<View> {
            let mut rng = Rng::new(seed);
            (0..400)
                .map(|_| View::random(&mut rng, [6, 8], [6, 8], t))
                .collect()
        };
        let views = draw(11, &t);
        let jittered: Vec<&View> = views.iter().filter(|v| v.jitter != [1.0; 5]).collect();
        // p = 0.5 of 400 draws: binomial σ = √(400·0.25) = 10 → 200 ± 5σ.
        assert!(
            (jittered.len() as f64 - 200.0).abs() < 50.0,
            "{}",
            jittered.len()
        );
        let (mut clamped, mut below) = (0, 0);
        for v in &jittered {
            assert!(v.jitter.iter().all(|j| (0.9..=1.1).contains(j)), "{v:?}");
            let b = batch(**v, &t);
            let x = flat(&b.input);
            let [gamma, bright, gains @ ..] = v.jitter;
            for c in 0..3 {
                for p in 0..48 {
                    let (got, was) = (x[c * 48 + p], x0[c * 48 + p]);
                    assert!((0.0..=1.0).contains(&got), "channel {c} pixel {p}: {got}");
                    let want = (was.powf(gamma) * bright * gains[c]).clamp(0.0, 1.0);
                    assert_eq!(got, want, "channel {c} pixel {p}");
                }
            }
            assert_ne!(&x[..3 * 48], &x0[..3 * 48], "RGB unchanged by {v:?}");
            // The white pixel: 1^γ·b·g_G is clamped to 1 when b·g_G > 1.
            if bright * gains[1] > 1.0 {
                assert_eq!(x[48 + 24], 1.0);
                clamped += 1;
            } else {
                assert!(x[48 + 24] < 1.0);
                below += 1;
            }
            assert_eq!(&x[3 * 48..], &x0[3 * 48..], "LiDAR channel changed");
            assert_eq!(flat(&b.range_label_m), flat(&plain.range_label_m));
            assert_eq!(flat(&b.range_weight), flat(&plain.range_weight));
            assert_eq!(flat(&b.seg_onehot), flat(&plain.seg_onehot));
        }
        assert!(clamped > 0 && below > 0, "{clamped} clamped, {below} not");
        // Seeded: the same seed draws the same views and batches, another seed others.
        let again = draw(11, &t);
        for (a, b) in views.iter().zip(&again).take(20) {
            assert_eq!(a.jitter, b.jitter);
            assert_eq!(flat(&batch(*a, &t).input), flat(&batch(*b, &t).input));
        }
        let other = draw(12, &t);
        assert!(views.iter().zip(&other).any(|(a, b)| a.jitter != b.jitter));
        // A stronger jitter: the same draws, factors spread over U(0.6, 1.4) about 1.
        let strong = TrainConfig {
            colour_jitter_strength: 0.4,
            ..t.clone()
        };
        let wide = draw(11, &strong);
        for (a, b) in views.iter().zip(&wide) {
            for (x, y) in a.jitter.iter().zip(&b.jitter) {
                assert!((0.6..=1.4).contains(y));
                // x = 1 + 0.1·(2u − 1), y = 1 + 0.4·(2u − 1).
                assert!(((y - 1.0) - 4.0 * (x - 1.0)).abs() < 1e-5, "{x} {y}");
            }
        }
        assert!(
            wide.iter()
                .any(|v| v.jitter.iter().any(|j| (*j - 1.0).abs() > 0.2))
        );
        for bad in [0.0, 1.0, f64::NAN] {
            let mut c = crate::config::Preset::Quick.config();
            c.train.colour_jitter_strength = bad;
            assert!(c.validate().is_err(), "{bad}");
        }
        // Off (`colour_jitter = false`, as a configuration file sets it): no view is jittered
        // and RGB is the frame's.
        let file: crate::config::SpfConfig =
            serde_json::from_str(r#"{"train": {"colour_jitter": false, "flip_probability": 0.0}}"#)
                .unwrap();
        let off = file.train;
        assert!(!off.colour_jitter);
        for v in draw(11, &off) {
            assert_eq!(v.jitter, [1.0; 5]);
            assert_eq!(flat(&batch(v, &off).input), x0);
        }
    }

    #[test]
    fn batches_flip_and_mask_as_configured() {
        let s = Sample::example(8, 6);
        let f = frame_from_sample(&s, [6, 8], Path::new("x")).unwrap();
        let t = TrainConfig::default();
        let v = View {
            flip: true,
            ..View::IDENTITY
        };
        let b = make_batch(&[&f], &[v], [6, 8], &t, [1.0; 2], &Device::Cpu).unwrap();
        let x = b.input.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        // Flipped: output (0, 0) is source (0, 7); LiDAR channel at offset 3·48.
        assert_eq!(x[3 * 48], s.lidar_range_m.data[7]);
        // Example labels 0.25·i with variance 0.01 (NaN at i = 0) are valid for
        // 0.001 < 0.25·i < 10, i.e. i = 1..=39: 39 pixels.
        assert_eq!(b.range_pixels, 39);
        // Example seg labels cycle 0, 1, 255: two thirds of 48 pixels are known.
        assert_eq!(b.seg_pixels, 32);
        let mut t2 = t.clone();
        t2.ablation = Ablation::NoHandLabel;
        let b2 = make_batch(
            &[&f],
            &[View::IDENTITY],
            [6, 8],
            &t2,
            [1.0; 2],
            &Device::Cpu,
        )
        .unwrap();
        assert_eq!(b2.seg_pixels, 48);
        assert!(
            make_batch(
                &[&f],
                &[View {
                    origin: [1, 0],
                    ..View::IDENTITY
                }],
                [6, 8],
                &t,
                [1.0; 2],
                &Device::Cpu
            )
            .is_err()
        );
    }

    /// Each frame carries the rays of its pixels (the camera model's unprojection of the
    /// source pixel a resampled pixel takes its labels from) and gravity; a batch keeps each
    /// pixel's own ray-gravity cosine under crops, flips and patch mixing; a camera without a
    /// model gives no rays, and a batch with such a frame no cosines.
    #[test]
    fn batches_carry_the_ray_gravity_cosines_of_their_source_pixels() {
        use spf_project::{CameraModel, camera_from_info};
        let s = Sample::example(8, 6);
        let camera = camera_from_info(&s.camera_info).unwrap();
        // Resampled 6×8 → 3×4: every pixel's ray is its block centre's.
        let f = frame_from_sample(&s, [3, 4], Path::new("x")).unwrap();
        let (_, _, centre) =
            resample_inputs(&s.rgb.data, &s.lidar_range_m.data, [6, 8], [3, 4]).unwrap();
        let rays = f.rays_camera.as_deref().unwrap();
        for (o, &i) in centre.iter().enumerate() {
            let u = camera.unproject([(i % 8) as f64, (i / 8) as f64]).unwrap();
            for k in 0..3 {
                assert!((f64::from(rays[k * 12 + o]) - u[k]).abs() < 1e-6);
            }
        }
        // The example's pose is a translation: the odom frame's −z is the camera's −z.
        assert_eq!(f.down_camera, Some([0.0, 0.0, -1.0]));
        let f = frame_from_sample(&s, [6, 8], Path::new("x")).unwrap();
        let fr = f.rays_camera.clone().unwrap();
        // A second frame with gravity along the optical frame's y axis (the camera level).
        let mut g = f.clone();
        g.down_camera = Some([0.0, 1.0, 0.0]);
        let t = TrainConfig::default();
        let v = View {
            origin: [1, 2],
            flip: true,
            patch: Some([0, 2, 0, 3]),
            ..View::IDENTITY
        };
        let b = make_batch(
            &[&f, &g],
            &[v, View::IDENTITY],
            [4, 5],
            &t,
            [1.0; 2],
            &Device::Cpu,
        )
        .unwrap();
        let c = b
            .ray_down_cos
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        for row in 0..4 {
            for col in 0..5 {
                // Sample 0: flipped crop at (1, 2); its patch (rows 0..2, cols 0..3) from
                // sample 1, cut unflipped at (0, 0).
                let want = if row < 2 && col < 3 {
                    fr[48 + row * 8 + col]
                } else {
                    -fr[2 * 48 + (1 + row) * 8 + 2 + (4 - col)]
                };
                assert_eq!(c[row * 5 + col], want, "({row}, {col})");
            }
        }
        // No camera model: no rays, and a batch with such a frame has no cosines.
        let mut bad = s.clone();
        bad.camera_info.k[0] = 0.0;
        let h = frame_from_sample(&bad, [6, 8], Path::new("bad.safetensors")).unwrap();
        assert!(h.rays_camera.is_none());
        assert!(check_geometry(&[f.clone(), g.clone()]).is_ok());
        let err = check_geometry(&[f.clone(), h.clone()])
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("bad.safetensors") && err.contains("camera model"),
            "{err}"
        );
        let b = make_batch(
            &[&f, &h],
            &[View::IDENTITY; 2],
            [6, 8],
            &t,
            [1.0; 2],
            &Device::Cpu,
        )
        .unwrap();
        assert!(b.ray_down_cos.is_none());
    }

    /// The LiDAR-residual head's targets: range labels only where the input has a return.
    #[test]
    fn range_targets_can_be_kept_on_lidar_pixels_only() {
        let s = Sample::example(8, 6);
        let f = frame_from_sample(&s, [6, 8], Path::new("x")).unwrap();
        let t = TrainConfig::default();
        let flat = |x: &Tensor| x.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let mut b =
            make_batch(&[&f], &[View::IDENTITY], [6, 8], &t, [1.0; 2], &Device::Cpu).unwrap();
        let (seg, weight) = (flat(&b.seg_onehot), flat(&b.range_weight));
        b.keep_range_targets_on_lidar_pixels().unwrap();
        // Valid labels at i = 1..=39 (see above); the example has no return at i % 3 = 0,
        // which removes the 13 multiples of 3 among them: 26 left.
        assert_eq!(b.range_pixels, 26);
        let kept = flat(&b.range_weight);
        for (i, (&k, &w)) in kept.iter().zip(&weight).enumerate() {
            assert_eq!(k, if i % 3 == 0 { 0.0 } else { w }, "pixel {i}");
        }
        assert_eq!(flat(&b.seg_onehot), seg, "segmentation targets changed");
        // A view whose LiDAR image is blanked has no return, so no range target.
        let blank = View {
            blank: [false, true],
            ..View::IDENTITY
        };
        let mut b = make_batch(&[&f], &[blank], [6, 8], &t, [1.0; 2], &Device::Cpu).unwrap();
        b.keep_range_targets_on_lidar_pixels().unwrap();
        assert_eq!(b.range_pixels, 0);
        assert!(flat(&b.range_weight).iter().all(|&w| w == 0.0));
    }

    #[test]
    fn balanced_class_weights_equalise_the_classes() {
        let s = Sample::example(8, 6);
        let f = frame_from_sample(&s, [6, 8], Path::new("x")).unwrap();
        let t = TrainConfig {
            ablation: Ablation::NoHandLabel,
            ..TrainConfig::default()
        };
        // No hand labels: the 39 valid-label pixels (see above) are support, the other 9 rigid.
        let counts = seg_class_counts(&[&f], &t);
        assert_eq!(counts, [9, 39]);
        // scikit-learn's "balanced": n / (2·n_c) = 48/18 and 48/78.
        let w = ClassWeights::Balanced.weights(counts);
        assert!((w[0] - 48.0 / 18.0).abs() < 1e-6 && (w[1] - 48.0 / 78.0).abs() < 1e-6);
        let b = make_batch(&[&f], &[View::IDENTITY], [6, 8], &t, w, &Device::Cpu).unwrap();
        // Each class then weighs n/2 in total: Σ w = 9·48/18 + 39·48/78 = 48.
        assert!(
            (b.seg_weight_sum - 48.0).abs() < 1e-4,
            "{}",
            b.seg_weight_sum
        );
        let onehot = b
            .seg_onehot
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        // Pixel 0 (NaN variance) is rigid: channel 0 holds its weight.
        assert!((onehot[0] - w[0]).abs() < 1e-6 && onehot[48] == 0.0);
        assert_eq!(ClassWeights::Uniform.weights(counts), [1.0; 2]);
        // An absent class gets 1 (unused); the present one n / (2·n) = 0.5, which the Σ w
        // normaliser cancels.
        assert_eq!(ClassWeights::Balanced.weights([0, 5]), [1.0, 0.5]);
        // Without hand labels in `f`, only the ablation gives it a target.
        let mut g = f.clone();
        g.seg_label = None;
        assert!(!has_seg_target(&g, &TrainConfig::default()) && has_seg_target(&g, &t));
    }

    #[test]
    fn split_is_interleaved() {
        let (tr, va) = split(20, 0.1);
        assert_eq!(va, vec![5, 15]);
        assert_eq!(tr.len(), 18);
        assert_eq!(split(5, 0.0).1.len(), 0);
    }
}
