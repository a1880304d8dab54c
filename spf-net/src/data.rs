//! Training data in memory: dataset samples resampled to the network's frame size, the
//! train/validation split, augmentation (random crop, horizontal flip, colour jitter) and
//! batches as tensors (reference notes C1–C2).
//!
//! Resampling to another frame size (the `cpu` preset runs at 180×240 on 360×270 recordings):
//! RGB is box-averaged over each output pixel's source block; the sparse LiDAR range keeps the
//! *nearest* return of the block (smallest positive range, as a z-buffer at the coarse
//! resolution would); labels, variances, classes and ground truth take the block's centre pixel.

use std::path::{Path, PathBuf};

use candle_core::{Device, Tensor};
use spf_dataset::{Manifest, Sample, read_sample};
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
    s.validate()?;
    let in_size = [s.rgb.height as usize, s.rgb.width as usize];
    let (rgb, lidar, centre) = resample_inputs(&s.rgb.data, &s.lidar_range_m.data, in_size, size)?;
    let pick_f = |v: &[f32]| centre.iter().map(|&i| v[i]).collect::<Vec<f32>>();
    let pick_u = |v: &[u8]| centre.iter().map(|&i| v[i]).collect::<Vec<u8>>();
    let label: Vec<f32> = pick_f(&s.label_range_m.data)
        .into_iter()
        .map(|x| if x.is_finite() && x > 0.0 { x } else { 0.0 })
        .collect();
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
    files
        .par_iter()
        .map(|p| frame_from_sample(&read_sample(p)?, size, p))
        .collect()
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
}

impl View {
    /// The whole frame, unchanged.
    pub const IDENTITY: View = View {
        origin: [0, 0],
        flip: false,
        jitter: [1.0; 5],
        blank: [false; 2],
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
            for j in &mut jitter {
                *j = rng.range(0.9, 1.1) as f32;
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
        View {
            origin,
            flip,
            jitter,
            blank,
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
    let (mut seg_pixels, mut range_pixels) = (0usize, 0usize);
    let mut seg_weight_sum = 0f64;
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
                let (y, var) = (f.label_range_m[i], f.label_variance_m2[i]);
                let valid = label_valid(y, var, t);
                if valid {
                    label[b * np + o] = y;
                    weight[b * np + o] = (1.0 / (var as f64).max(t.variance_floor_m2)) as f32;
                    range_pixels += 1;
                }
                if let Some(s) = seg_target(f, i, valid, t) {
                    let w = seg_weights[s as usize];
                    onehot[(b * 2 + s as usize) * np + o] = w;
                    seg_pixels += 1;
                    seg_weight_sum += w as f64;
                }
            }
        }
    }
    let ctx = "batch tensors";
    Ok(Batch {
        input: Tensor::from_vec(input, (nb, 4, h, w), device).ctx(ctx)?,
        seg_onehot: Tensor::from_vec(onehot, (nb, 2, h, w), device).ctx(ctx)?,
        seg_pixels,
        seg_weight_sum,
        range_label_m: Tensor::from_vec(label, (nb, 1, h, w), device).ctx(ctx)?,
        range_weight: Tensor::from_vec(weight, (nb, 1, h, w), device).ctx(ctx)?,
        range_pixels,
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
