//! The training loss of the paper (eq. 4–5): `L = L_seg + w·L_de` with
//! `L_seg` = mean cross-entropy of the two mask logits over pixels with a segmentation label
//! (weighted by class when [`crate::config::ClassWeights::Balanced`]: Σ w_c·CE / Σ w_c) and
//! `L_de = (1/N) Σ σ⁻² (ŷ_de − y_de)²` over the N pixels with a valid range label, σ² the
//! label's GP variance with a floor ([`crate::config::TrainConfig::variance_floor_m2`]).

use candle_core::{DType, Tensor};

use crate::data::Batch;
use crate::error::{CandleContext, Result};
use crate::model::{NetForward, return_mask};

/// The loss and its parts.
#[derive(Debug, Clone)]
pub struct Loss {
    /// L = L_seg + w·L_de (differentiable scalar).
    pub total: Tensor,
    /// L_seg value.
    pub seg: f64,
    /// L_de value (before the weight w).
    pub range: f64,
}

/// Compute the loss of `out` against `batch` with range weight `w`.
pub fn loss(out: &NetForward, batch: &Batch, w: f64) -> Result<Loss> {
    let ctx = "loss";
    let lsm = candle_nn::ops::log_softmax(&out.logits, 1).ctx(ctx)?;
    let seg = (lsm * &batch.seg_onehot)
        .and_then(|x| x.sum_all())
        .and_then(|x| x.affine(-1.0 / batch.seg_weight_sum.max(1e-12), 0.0))
        .ctx(ctx)?;
    let err = (&out.range_m - &batch.range_label_m).ctx(ctx)?;
    let range = (err.sqr().ctx(ctx)? * &batch.range_weight)
        .and_then(|x| x.sum_all())
        .and_then(|x| x.affine(1.0 / batch.range_pixels.max(1) as f64, 0.0))
        .ctx(ctx)?;
    let total = (&seg + range.affine(w, 0.0).ctx(ctx)?).ctx(ctx)?;
    // Read in f64 whatever the dtype (f32 in training, f64 in gradient checks).
    let value = |t: &Tensor| t.to_dtype(DType::F64).and_then(|t| t.to_scalar::<f64>());
    Ok(Loss {
        seg: value(&seg).ctx(ctx)?,
        range: value(&range).ctx(ctx)?,
        total,
    })
}

/// The free-space loss (not in the paper): `L_fs = (1/M) Σ max(0, x_d − ŷ_de)²` over the M
/// pixels of the batch with a LiDAR return x_d (the input's range channel, 0 elsewhere).
///
/// The LiDAR ray reached its return through free space, and the camera ray of the return's
/// pixel meets the support surface behind it, whether the return lies on the support surface,
/// in vegetation above it, or on a rigid obstacle in front of it: the support range is never
/// short of x_d (up to the range noise and the camera–LiDAR parallax). This holds on every
/// LiDAR pixel, not only on the path the robot walked, so it constrains the prediction where
/// the foothold labels cannot; being one-sided, it does not pull the prediction up to the
/// canopy returns. Returns the differentiable scalar.
pub fn free_space_loss(out: &NetForward, batch: &Batch) -> Result<Tensor> {
    let ctx = "free-space loss";
    let x_d = batch.input.narrow(1, 3, 1).ctx(ctx)?;
    let shortfall = (&x_d - &out.range_m).and_then(|d| d.relu()).ctx(ctx)?;
    masked_mean_square(&shortfall, &return_mask(&x_d)?, ctx)
}

/// `(1/M) Σ (d·mask)²` with M = Σ mask (at least 1): the mean square of `d` over the mask's
/// pixels, differentiable in `d`.
fn masked_mean_square(d: &Tensor, mask: &Tensor, ctx: &'static str) -> Result<Tensor> {
    let m = mask
        .sum_all()
        .and_then(|s| s.to_dtype(DType::F64))
        .and_then(|s| s.to_scalar::<f64>())
        .ctx(ctx)?;
    d.mul(mask)
        .and_then(|d| d.sqr())
        .and_then(|x| x.sum_all())
        .and_then(|x| x.affine(1.0 / m.max(1.0), 0.0))
        .ctx(ctx)
}

/// The LiDAR loss of the reference code's 2022 branches (reference notes C2, `L_pc`; not in the
/// paper): `L_pc = (1/M) Σ (ŷ_de − x_d)²` over the M pixels of the batch with a LiDAR return x_d
/// and no range label.
///
/// Where the footholds give no label, the raw return is the only range measurement; a small
/// weight pulls the prediction there towards it (the branches used 0.5/(1e-3 + 1) ≈ 0.5 against
/// the labels' σ⁻²-weighted 0.02), which is right on bare ground and a bias towards the canopy
/// in grass. Returns the differentiable scalar.
pub fn lidar_loss(out: &NetForward, batch: &Batch) -> Result<Tensor> {
    let ctx = "LiDAR loss";
    let x_d = batch.input.narrow(1, 3, 1).ctx(ctx)?;
    let unlabelled = batch
        .range_weight
        .le(0.0)
        .and_then(|m| m.to_dtype(x_d.dtype()))
        .ctx(ctx)?;
    let mask = (return_mask(&x_d)? * unlabelled).ctx(ctx)?;
    let d = (&out.range_m - &x_d).ctx(ctx)?;
    masked_mean_square(&d, &mask, ctx)
}

/// 1 on the pixels of `x_d` (the input's range channel) with a LiDAR return within
/// `max_range_m`, 0 elsewhere: where the distillation losses count.
fn near_lidar_mask(x_d: &Tensor, max_range_m: f64, ctx: &'static str) -> Result<Tensor> {
    let near = x_d
        .le(max_range_m)
        .and_then(|m| m.to_dtype(x_d.dtype()))
        .ctx(ctx)?;
    (return_mask(x_d)? * near).ctx(ctx)
}

/// The distillation loss (not in the paper): `L_kd = (1/M) Σ (ŷ_de − ȳ)²` over the M pixels of
/// the batch with a LiDAR return x_d in `(0, max_range_m]` and a finite target, ȳ =
/// `target_m` (the teachers' mean range, [N, 1, H, W], detached; NaN where undefined).
///
/// The labels cover the footholds' surroundings; the LiDAR pixels the filter moves, and Table I
/// scores, reach beyond them. There the single-modal models' average is a dense pseudo-label
/// whose errors are less alike between the modalities than between seeds of one model (see
/// `TrainRun::teachers`). Returns the differentiable scalar.
pub fn distill_loss(
    out: &NetForward,
    batch: &Batch,
    target_m: &Tensor,
    max_range_m: f64,
) -> Result<Tensor> {
    let ctx = "distillation loss";
    let x_d = batch.input.narrow(1, 3, 1).ctx(ctx)?;
    // NaN compares false: undefined targets drop out of the mask, and are zeroed before the
    // difference so that no NaN reaches the sum.
    let defined = target_m.abs().and_then(|a| a.lt(1e6)).ctx(ctx)?;
    let target = defined
        .where_cond(target_m, &target_m.zeros_like().ctx(ctx)?)
        .ctx(ctx)?;
    let mask =
        (near_lidar_mask(&x_d, max_range_m, ctx)? * defined.to_dtype(x_d.dtype())).ctx(ctx)?;
    let d = (&out.range_m - target.detach()).ctx(ctx)?;
    masked_mean_square(&d, &mask, ctx)
}

/// The mask distillation loss (not in the paper): `L_kd,seg = −(1/M) Σ Σ_c p̄_c log q_c` over
/// the M pixels of [`distill_loss`] (a LiDAR return x_d in `(0, max_range_m]` and a defined
/// target), q the softmax of the mask logits and p̄ = `target_p` the teachers' mean class
/// probabilities ([N, 2, H, W], detached; NaN where undefined). Returns the differentiable scalar.
pub fn distill_seg_loss(
    out: &NetForward,
    batch: &Batch,
    target_p: &Tensor,
    max_range_m: f64,
) -> Result<Tensor> {
    let ctx = "mask distillation loss";
    let x_d = batch.input.narrow(1, 3, 1).ctx(ctx)?;
    // NaN compares false: a pixel counts where both classes' targets are defined.
    let defined = target_p
        .abs()
        .and_then(|a| a.le(1.0))
        .and_then(|m| m.to_dtype(x_d.dtype()))
        .and_then(|m| m.min_keepdim(1))
        .ctx(ctx)?;
    let keep = defined
        .ge(0.5)
        .and_then(|d| d.broadcast_as(target_p.shape()))
        .and_then(|d| d.contiguous())
        .ctx(ctx)?;
    let target = keep
        .where_cond(target_p, &target_p.zeros_like().ctx(ctx)?)
        .ctx(ctx)?;
    let mask = (near_lidar_mask(&x_d, max_range_m, ctx)? * defined).ctx(ctx)?;
    let m = mask
        .sum_all()
        .and_then(|s| s.to_dtype(DType::F64))
        .and_then(|s| s.to_scalar::<f64>())
        .ctx(ctx)?;
    let lsm = candle_nn::ops::log_softmax(&out.logits, 1).ctx(ctx)?;
    (lsm * target.detach())
        .and_then(|x| x.sum_keepdim(1))
        .and_then(|x| x * mask)
        .and_then(|x| x.sum_all())
        .and_then(|x| x.affine(-1.0 / m.max(1.0), 0.0))
        .ctx(ctx)
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    #[test]
    fn loss_matches_the_formula_on_a_two_pixel_batch() {
        let dev = Device::Cpu;
        let t = |v: &[f32], c: usize| Tensor::from_slice(v, (1, c, 1, 2), &dev).unwrap();
        // Pixel 0: logits (0, ln 3) → p(support) = 3/4, label support; pixel 1: unknown.
        let out = NetForward {
            logits: t(&[0.0, 0.0, 3f32.ln(), 0.0], 2),
            range_m: t(&[2.0, 5.0], 1),
        };
        let batch = Batch {
            input: t(&[0.0; 8], 4),
            seg_onehot: t(&[0.0, 0.0, 1.0, 0.0], 2),
            seg_pixels: 1,
            seg_weight_sum: 1.0,
            // Pixel 0 label 2.5 m with σ² = 0.01 → weight 100; pixel 1 unused.
            range_label_m: t(&[2.5, 0.0], 1),
            range_weight: t(&[100.0, 0.0], 1),
            range_pixels: 1,
            ray_down_cos: None,
        };
        let l = loss(&out, &batch, 0.02).unwrap();
        // L_seg = −ln(3/4); L_de = 100·0.5² / 1 = 25; L = L_seg + 0.02·25.
        assert!((l.seg - (-(0.75f64).ln())).abs() < 1e-6, "{}", l.seg);
        assert!((l.range - 25.0).abs() < 1e-4, "{}", l.range);
        let total = l.total.to_scalar::<f32>().unwrap() as f64;
        assert!((total - (-(0.75f64).ln() + 0.5)).abs() < 1e-5);
    }

    /// Two returns at 3 m and 4 m, one pixel without: predictions 2.5 m (0.5 m short),
    /// 4.5 m (behind the return: no cost) and 1 m (no return: no cost) give
    /// L_fs = 0.5² / 2.
    #[test]
    fn free_space_loss_counts_only_shortfalls_on_lidar_pixels() {
        let dev = Device::Cpu;
        let t = |v: &[f32], c: usize| Tensor::from_slice(v, (1, c, 1, 3), &dev).unwrap();
        let out = NetForward {
            logits: t(&[0.0; 6], 2),
            range_m: t(&[2.5, 4.5, 1.0], 1),
        };
        let mut input = vec![0.5f32; 9];
        input.extend_from_slice(&[3.0, 4.0, 0.0]);
        let batch = Batch {
            input: t(&input, 4),
            seg_onehot: t(&[0.0; 6], 2),
            seg_pixels: 0,
            seg_weight_sum: 0.0,
            range_label_m: t(&[0.0; 3], 1),
            range_weight: t(&[0.0; 3], 1),
            range_pixels: 0,
            ray_down_cos: None,
        };
        let l = free_space_loss(&out, &batch).unwrap();
        let v = l.to_scalar::<f32>().unwrap();
        assert!((v - 0.125).abs() < 1e-6, "{v}");
        // The LiDAR loss on the same pixels: both returns unlabelled, (2.5 − 3)² + (4.5 − 4)²
        // over M = 2; with the first one labelled only the second counts, over M = 1.
        let v = lidar_loss(&out, &batch)
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert!((v - 0.25).abs() < 1e-6, "{v}");
        let labelled = Batch {
            range_label_m: t(&[2.9, 0.0, 0.0], 1),
            range_weight: t(&[100.0, 0.0, 0.0], 1),
            range_pixels: 1,
            ..batch.clone()
        };
        let v = lidar_loss(&out, &labelled)
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert!((v - 0.25).abs() < 1e-6, "{v}");
        // ∂L/∂ŷ = −2·max(0, x_d − ŷ)/M on return pixels: (−0.5, 0, 0).
        let range = candle_core::Var::from_tensor(&out.range_m).unwrap();
        let out = NetForward {
            range_m: range.as_tensor().clone(),
            ..out
        };
        let l = free_space_loss(&out, &batch).unwrap();
        let g = l.backward().unwrap();
        let g = g.get(range.as_tensor()).unwrap().flatten_all().unwrap();
        let g = g.to_vec1::<f32>().unwrap();
        assert!(
            (g[0] + 0.5).abs() < 1e-6 && g[1] == 0.0 && g[2] == 0.0,
            "{g:?}"
        );
    }

    /// A 1×5 batch without labels whose LiDAR returns are at pixels 0 (3 m), 1 (4 m), 3 (6 m:
    /// beyond a 5 m range) and 4 (2 m); none at 2. The distillation tests' targets leave pixel 4
    /// undefined.
    fn five_pixel_lidar_batch() -> Batch {
        let dev = Device::Cpu;
        let t = |v: &[f32], c: usize| Tensor::from_slice(v, (1, c, 1, 5), &dev).unwrap();
        let mut input = vec![0.5f32; 15];
        input.extend_from_slice(&[3.0, 4.0, 0.0, 6.0, 2.0]);
        Batch {
            input: t(&input, 4),
            seg_onehot: t(&[0.0; 10], 2),
            seg_pixels: 0,
            seg_weight_sum: 0.0,
            range_label_m: t(&[0.0; 5], 1),
            range_weight: t(&[0.0; 5], 1),
            range_pixels: 0,
            ray_down_cos: None,
        }
    }

    /// The distillation loss: the mean square to the target over the LiDAR pixels within the
    /// range whose target is defined, gradient 2(ŷ − ȳ)/M there and 0 elsewhere.
    #[test]
    fn distill_loss_counts_defined_targets_on_near_lidar_pixels() {
        let dev = Device::Cpu;
        let t = |v: &[f32], c: usize| Tensor::from_slice(v, (1, c, 1, 5), &dev).unwrap();
        let range = candle_core::Var::from_tensor(&t(&[2.5, 4.5, 1.0, 7.0, 3.0], 1)).unwrap();
        let out = NetForward {
            logits: t(&[0.0; 10], 2),
            range_m: range.as_tensor().clone(),
        };
        let batch = five_pixel_lidar_batch();
        let target = t(&[3.0, 4.0, 9.0, 1.0, f32::NAN], 1);
        let l = distill_loss(&out, &batch, &target, 5.0).unwrap();
        // ((2.5 − 3)² + (4.5 − 4)²) / 2.
        let v = l.to_scalar::<f32>().unwrap();
        assert!((v - 0.25).abs() < 1e-6, "{v}");
        let g = l.backward().unwrap();
        let g = g.get(range.as_tensor()).unwrap().flatten_all().unwrap();
        let g = g.to_vec1::<f32>().unwrap();
        // 2(ŷ − ȳ)/M = (−0.5, 0.5) on the two counted pixels.
        assert_eq!(g.len(), 5);
        assert!(
            (g[0] + 0.5).abs() < 1e-6 && (g[1] - 0.5).abs() < 1e-6,
            "{g:?}"
        );
        assert!(g[2..].iter().all(|&x| x == 0.0), "{g:?}");
    }

    #[test]
    fn mask_distillation_is_the_soft_cross_entropy_on_near_lidar_pixels() {
        let dev = Device::Cpu;
        let t = |v: &[f32], c: usize| Tensor::from_slice(v, (1, c, 1, 5), &dev).unwrap();
        // Logits (rigid, support): pixel 0 (0, ln 3) → q = (1/4, 3/4); the others (0, 0) → ½.
        let l3 = 3f32.ln();
        let logits = candle_core::Var::from_tensor(&t(
            &[0.0, 0.0, 0.0, 0.0, 0.0, l3, 0.0, 0.0, 0.0, 0.0],
            2,
        ))
        .unwrap();
        let out = NetForward {
            logits: logits.as_tensor().clone(),
            range_m: t(&[0.0; 5], 1),
        };
        let batch = five_pixel_lidar_batch();
        let nan = f32::NAN;
        let target = t(&[0.5, 0.2, 1.0, 1.0, nan, 0.5, 0.8, 0.0, 0.0, nan], 2);
        let l = distill_seg_loss(&out, &batch, &target, 5.0).unwrap();
        // −[½ ln ¼ + ½ ln ¾ + 0.2 ln ½ + 0.8 ln ½] / 2.
        let want = -(0.5 * 0.25f32.ln() + 0.5 * 0.75f32.ln() + 0.5f32.ln()) / 2.0;
        let v = l.to_scalar::<f32>().unwrap();
        assert!((v - want).abs() < 1e-6, "{v} vs {want}");
        // ∂/∂logit_c = (q_c − p̄_c)/M on the two counted pixels, 0 elsewhere.
        let g = l.backward().unwrap();
        let g = g.get(logits.as_tensor()).unwrap().flatten_all().unwrap();
        let g = g.to_vec1::<f32>().unwrap();
        let want = [-0.125, 0.15, 0.0, 0.0, 0.0, 0.125, -0.15, 0.0, 0.0, 0.0];
        for (k, (a, b)) in g.iter().zip(want).enumerate() {
            assert!((a - b).abs() < 1e-6, "{k}: {g:?}");
        }
    }
}
