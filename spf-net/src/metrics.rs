//! Paper IV-C metrics, pooled over all pixels of an environment (reference notes C5):
//! `RMSE = √(Σe²/n)`, `REL = Σ(|e|/y)/n` with `e = ŷ − y`, on the pixels where the label
//! `0 < y ≤ D`, the evaluated range `0 < ŷ ≤ D` and the label variance ≤ V (paper: D = 5 m,
//! V = 0.03); |e| binned by label range in 2 m bins to 10 m (Fig. 5); and the two-class mIoU of
//! the mask, per image then averaged over images (Table II).

use serde::{Deserialize, Serialize};

use crate::{NetError, Result};

/// Which pixels count for the range metrics.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RangeFilter {
    /// Largest label and predicted range, m (paper: 5).
    pub max_range_m: f64,
    /// Largest label variance, m² (paper: τ_max = 0.03).
    pub max_variance: f64,
}

impl Default for RangeFilter {
    fn default() -> Self {
        RangeFilter {
            max_range_m: 5.0,
            max_variance: 0.03,
        }
    }
}

fn check(name: &'static str, got: usize, expected: usize) -> Result<()> {
    if got != expected {
        return Err(NetError::LengthMismatch {
            name,
            got,
            expected,
        });
    }
    Ok(())
}

/// Pooled range errors with the paper's 2 m distance bins.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct RangeErrors {
    sum_sq: f64,
    sum_rel: f64,
    n: u64,
    /// |e| per label-range bin (0–2, 2–4, 4–6, 6–8, 8–10 m), for box plots.
    pub abs_by_distance: [Vec<f32>; 5],
}

impl RangeErrors {
    /// Add one image: `label_m`, `pred_m` and `variance` share the image's pixel order.
    pub fn add(
        &mut self,
        label_m: &[f32],
        pred_m: &[f32],
        variance: &[f32],
        filter: &RangeFilter,
    ) -> Result<()> {
        check("pred_m", pred_m.len(), label_m.len())?;
        check("variance", variance.len(), label_m.len())?;
        for ((&y, &p), &v) in label_m.iter().zip(pred_m).zip(variance) {
            let (y, p, v) = (y as f64, p as f64, v as f64);
            let ok = |r: f64| r > 0.0 && r <= filter.max_range_m;
            // NaN fails every comparison, so NaN pixels never count.
            if !(ok(y) && ok(p) && v <= filter.max_variance) {
                continue;
            }
            let e = p - y;
            self.sum_sq += e * e;
            self.sum_rel += e.abs() / y;
            self.n += 1;
            let bin = ((y / 2.0) as usize).min(4);
            if y < 10.0 {
                self.abs_by_distance[bin].push(e.abs() as f32);
            }
        }
        Ok(())
    }

    /// Add the pixels where `select` is true, whatever their values (the caller applied the
    /// protocol's pixel mask): a non-finite or non-positive prediction counts as a prediction
    /// of 0 m, so a model cannot drop its bad pixels.
    pub fn add_selected(&mut self, label_m: &[f32], pred_m: &[f32], select: &[bool]) -> Result<()> {
        check("pred_m", pred_m.len(), label_m.len())?;
        check("select", select.len(), label_m.len())?;
        for ((&y, &p), _) in label_m.iter().zip(pred_m).zip(select).filter(|(_, s)| **s) {
            let (y, p) = (
                y as f64,
                if p.is_finite() && p > 0.0 {
                    p as f64
                } else {
                    0.0
                },
            );
            let e = p - y;
            self.sum_sq += e * e;
            self.sum_rel += e.abs() / y;
            self.n += 1;
            if y < 10.0 && y > 0.0 {
                self.abs_by_distance[((y / 2.0) as usize).min(4)].push(e.abs() as f32);
            }
        }
        Ok(())
    }

    /// Pool `other` into `self` (environments into "All").
    pub fn merge(&mut self, other: &RangeErrors) {
        self.sum_sq += other.sum_sq;
        self.sum_rel += other.sum_rel;
        self.n += other.n;
        for (a, b) in self.abs_by_distance.iter_mut().zip(&other.abs_by_distance) {
            a.extend_from_slice(b);
        }
    }

    /// Pixels counted.
    pub fn pixels(&self) -> u64 {
        self.n
    }

    /// `√(Σe²/n)`, m.
    pub fn rmse_m(&self) -> Option<f64> {
        (self.n > 0).then(|| (self.sum_sq / self.n as f64).sqrt())
    }

    /// `Σ(|e|/y)/n`.
    pub fn rel(&self) -> Option<f64> {
        (self.n > 0).then(|| self.sum_rel / self.n as f64)
    }
}

/// Mean IoU of the two classes (rigid 0, support 1) over images.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct MeanIou {
    sum: f64,
    images: u64,
}

impl MeanIou {
    /// Add one image: predicted classes (0/1) against the label (0, 1, 255 = ignored). The
    /// image's mIoU is the mean of the classes present in the label or the prediction (a class
    /// absent from both is skipped); an image without labelled pixels is skipped.
    pub fn add(&mut self, pred: &[u8], label: &[u8]) -> Result<()> {
        check("pred", pred.len(), label.len())?;
        let mut inter = [0u64; 2];
        let mut union = [0u64; 2];
        let mut labelled = 0;
        for (&p, &l) in pred.iter().zip(label) {
            if l > 1 {
                continue;
            }
            labelled += 1;
            let p = (p == 1) as usize;
            let l = l as usize;
            if p == l {
                inter[l] += 1;
                union[l] += 1;
            } else {
                union[l] += 1;
                union[p] += 1;
            }
        }
        if labelled == 0 {
            return Ok(());
        }
        let ious: Vec<f64> = (0..2)
            .filter(|&c| union[c] > 0)
            .map(|c| inter[c] as f64 / union[c] as f64)
            .collect();
        self.sum += ious.iter().sum::<f64>() / ious.len() as f64;
        self.images += 1;
        Ok(())
    }

    /// Pool `other`'s images into `self`.
    pub fn merge(&mut self, other: &MeanIou) {
        self.sum += other.sum;
        self.images += other.images;
    }

    /// Mean over images ×100 (the paper's convention), or `None` before any image.
    pub fn miou_percent(&self) -> Option<f64> {
        (self.images > 0).then(|| 100.0 * self.sum / self.images as f64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn range_filter_excludes_far_high_variance_and_nan_pixels() {
        let mut e = RangeErrors::default();
        let label = [1.0, 6.0, 3.0, f32::NAN, 3.0, 9.0];
        let pred = [1.5, 6.0, 3.0, 3.0, f32::NAN, 9.0];
        let var = [0.0, 0.0, 0.5, 0.0, 0.0, 0.0];
        e.add(&label, &pred, &var, &RangeFilter::default()).unwrap();
        // Only pixel 0 passes: 6 and 9 m are beyond 5 m, pixel 2's variance is above 0.03.
        assert_eq!(e.pixels(), 1);
        assert_eq!(e.rmse_m(), Some(0.5));
        assert_eq!(e.rel(), Some(0.5));
        assert_eq!(e.abs_by_distance[0], vec![0.5]);
        let wide = RangeFilter {
            max_range_m: 10.0,
            max_variance: 1.0,
        };
        let mut e = RangeErrors::default();
        e.add(&label, &pred, &var, &wide).unwrap();
        assert_eq!(e.pixels(), 4);
        assert_eq!(
            (e.abs_by_distance[3].len(), e.abs_by_distance[4].len()),
            (1, 1)
        );
        assert!(e.add(&label, &pred[..2], &var, &wide).is_err());
    }

    #[test]
    fn selected_pixels_count_even_with_bad_predictions() {
        let mut e = RangeErrors::default();
        // Pixel 0: label 2, pred 3 → e = 1; pixel 1: NaN prediction counts as 0 → e = −4;
        // pixel 2 not selected. RMSE = √((1 + 16)/2), REL = (1/2 + 4/4)/2.
        e.add_selected(
            &[2.0, 4.0, 1.0],
            &[3.0, f32::NAN, 9.0],
            &[true, true, false],
        )
        .unwrap();
        assert_eq!(e.pixels(), 2);
        assert!((e.rmse_m().unwrap() - 8.5f64.sqrt()).abs() < 1e-12);
        assert!((e.rel().unwrap() - 0.75).abs() < 1e-12);
        assert_eq!(e.abs_by_distance[1], vec![1.0]);
        assert_eq!(e.abs_by_distance[2], vec![4.0]);
    }

    #[test]
    fn miou_by_hand() {
        // Label: 2 rigid, 2 support, 1 unknown; prediction right on 3 of the 4 labelled pixels.
        // Rigid: inter 1, union 2 → 0.5; support: inter 2, union 3 → 2/3; mIoU = 7/12.
        let mut m = MeanIou::default();
        m.add(&[0, 1, 1, 1, 0], &[0, 0, 1, 1, 255]).unwrap();
        assert!((m.miou_percent().unwrap() - 100.0 * 7.0 / 12.0).abs() < 1e-12);
        // A perfect all-support image: only the support class is present → IoU 1.
        m.add(&[1, 1], &[1, 1]).unwrap();
        assert!((m.miou_percent().unwrap() - 100.0 * (7.0 / 12.0 + 1.0) / 2.0).abs() < 1e-12);
        // Unlabelled images are skipped.
        m.add(&[0, 1], &[255, 255]).unwrap();
        assert!((m.miou_percent().unwrap() - 100.0 * (7.0 / 12.0 + 1.0) / 2.0).abs() < 1e-12);
        assert_eq!(MeanIou::default().miou_percent(), None);
    }
}
