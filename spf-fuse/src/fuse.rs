use serde::{Deserialize, Serialize};
use spf_types::{Image, ImageF32, ImageU8};

use crate::error::{FuseError, Result};

/// How the two ranges are combined.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FuseMode {
    /// Paper eq. 3: raw range where P(support) ≤ 0.5 (rigid), predicted range otherwise.
    #[default]
    Hard,
    /// `p · ŷ_de + (1 − p) · x_d` with p = P(support) (where both exist).
    Soft,
}

/// Which pixels produce output.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Coverage {
    /// Only pixels with a LiDAR return (the paper's deploy node).
    #[default]
    Lidar,
    /// Every pixel: LiDAR-less support pixels take the predicted range (a dense surface);
    /// LiDAR-less rigid pixels stay empty (there is no measurement to keep).
    All,
}

/// Fusion settings (`[fuse]` in `spf.toml`); `Default` = the paper's deploy node.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FuseConfig {
    /// Combination rule.
    pub mode: FuseMode,
    /// Which pixels produce output.
    pub coverage: Coverage,
    /// LiDAR ranges above this are ignored, metres (reference deploy node: 10 m).
    pub max_range_m: f32,
    /// Predicted ranges below this are treated as no prediction, metres.
    pub min_predicted_range_m: f32,
    /// Free-space constraint: a support pixel's predicted range is raised to the LiDAR range
    /// where it falls short of it (the LiDAR ray passed through that point, so the support
    /// surface cannot lie in front of the return). Not in the paper; off by default.
    pub clamp_to_lidar: bool,
}

impl Default for FuseConfig {
    fn default() -> Self {
        FuseConfig {
            mode: FuseMode::Hard,
            coverage: Coverage::Lidar,
            max_range_m: 10.0,
            min_predicted_range_m: 0.05,
            clamp_to_lidar: false,
        }
    }
}

impl FuseConfig {
    /// Check the values.
    pub fn validate(&self) -> Result<()> {
        if !(self.max_range_m > 0.0 && self.max_range_m.is_finite()) {
            return Err(FuseError::InvalidConfig {
                name: "max_range_m",
                value: self.max_range_m as f64,
                reason: "must be positive and finite",
            });
        }
        if !(self.min_predicted_range_m >= 0.0 && self.min_predicted_range_m < self.max_range_m) {
            return Err(FuseError::InvalidConfig {
                name: "min_predicted_range_m",
                value: self.min_predicted_range_m as f64,
                reason: "must be in [0, max_range_m)",
            });
        }
        Ok(())
    }
}

/// What the network gives for one frame (all H×W×1, camera image grid).
#[derive(Debug, Clone, PartialEq)]
pub struct NetOutput {
    /// Predicted support-surface range ŷ_de, metres.
    pub range_m: ImageF32,
    /// P(support surface) per pixel in [0, 1] (softmax of the two mask logits).
    pub support_probability: ImageF32,
    /// Predicted range standard deviation, metres, if the model gives one.
    pub range_std_m: Option<ImageF32>,
}

/// The fused range image ŷ and its per-pixel class.
#[derive(Debug, Clone, PartialEq)]
pub struct FusedImage {
    /// ŷ, metres; 0 = no value.
    pub range_m: ImageF32,
    /// 0 = rigid (raw range kept), 1 = support (predicted range), 255 = no value.
    pub class: ImageU8,
    /// Raw LiDAR range x_d of the pixel (0 = none), carried for the output cloud.
    pub raw_range_m: ImageF32,
    /// Predicted range std where the pixel took the prediction (NaN elsewhere or when the
    /// model gives none), metres.
    pub range_std_m: ImageF32,
}

/// P(support) from the two mask logits (class 0 rigid, class 1 support): a numerically stable
/// two-class softmax, `σ(l₁ − l₀)`.
pub fn support_probability_from_logits(
    rigid_logit: &ImageF32,
    support_logit: &ImageF32,
) -> Result<ImageF32> {
    check(
        support_logit,
        "support_logit",
        rigid_logit.width,
        rigid_logit.height,
    )?;
    let data = rigid_logit
        .data
        .iter()
        .zip(&support_logit.data)
        .map(|(&l0, &l1)| {
            let d = l1 - l0;
            if d >= 0.0 {
                1.0 / (1.0 + (-d).exp())
            } else {
                d.exp() / (1.0 + d.exp())
            }
        })
        .collect();
    Ok(Image {
        data,
        ..rigid_logit.clone()
    })
}

fn check(img: &ImageF32, name: &'static str, w: u32, h: u32) -> Result<()> {
    if img.width != w
        || img.height != h
        || img.channels != 1
        || img.data.len() != w as usize * h as usize
    {
        return Err(FuseError::SizeMismatch {
            name,
            width: img.width,
            height: img.height,
            channels: img.channels,
            expected_width: w,
            expected_height: h,
        });
    }
    Ok(())
}

/// Fuse one frame (paper eq. 3 in [`FuseMode::Hard`]).
///
/// # Errors
/// [`FuseError::SizeMismatch`] when the images differ in size, [`FuseError::InvalidConfig`].
pub fn fuse(x_d: &ImageF32, out: &NetOutput, cfg: &FuseConfig) -> Result<FusedImage> {
    cfg.validate()?;
    let (w, h) = (x_d.width, x_d.height);
    check(x_d, "x_d", w, h)?;
    check(&out.range_m, "range_m", w, h)?;
    check(&out.support_probability, "support_probability", w, h)?;
    if let Some(s) = &out.range_std_m {
        check(s, "range_std_m", w, h)?;
    }
    let n = x_d.data.len();
    let mut range = vec![0.0f32; n];
    let mut class = vec![255u8; n];
    let mut raw = vec![0.0f32; n];
    let mut std = vec![f32::NAN; n];
    let clamp = |y: f32, r: f32| if cfg.clamp_to_lidar { y.max(r) } else { y };
    for i in 0..n {
        let r = x_d.data[i];
        let lidar = (r > 0.0 && r.is_finite() && r <= cfg.max_range_m).then_some(r);
        let pred = out.range_m.data[i];
        let pred = (pred >= cfg.min_predicted_range_m && pred.is_finite()).then_some(pred);
        let p = out.support_probability.data[i];
        let p = if p.is_finite() {
            p.clamp(0.0, 1.0)
        } else {
            0.0
        };
        let support = p > 0.5;
        if let Some(r) = lidar {
            raw[i] = r;
        }
        let value = match (lidar, pred, cfg.coverage) {
            (None, _, Coverage::Lidar) => None,
            (None, Some(y), Coverage::All) if support => Some((y, 1)),
            (None, _, Coverage::All) => None,
            (Some(r), None, _) => Some((r, 0)), // no prediction: the measurement stands
            (Some(r), Some(y), _) => match cfg.mode {
                FuseMode::Hard => Some(if support { (clamp(y, r), 1) } else { (r, 0) }),
                FuseMode::Soft => Some((p * clamp(y, r) + (1.0 - p) * r, support as u8)),
            },
        };
        if let Some((v, c)) = value {
            range[i] = v;
            class[i] = c;
            if c == 1
                && let Some(s) = &out.range_std_m
            {
                std[i] = s.data[i];
            }
        }
    }
    let like = |data| Image {
        data,
        ..x_d.clone()
    };
    Ok(FusedImage {
        range_m: like(range),
        class: Image {
            stamp: x_d.stamp,
            frame_id: x_d.frame_id.clone(),
            width: w,
            height: h,
            channels: 1,
            data: class,
        },
        raw_range_m: like(raw),
        range_std_m: like(std),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn img(v: Vec<f32>) -> ImageF32 {
        Image {
            stamp: Default::default(),
            frame_id: "cam".into(),
            width: v.len() as u32,
            height: 1,
            channels: 1,
            data: v,
        }
    }

    fn out(range: Vec<f32>, p: Vec<f32>) -> NetOutput {
        NetOutput {
            range_m: img(range),
            support_probability: img(p),
            range_std_m: Some(img(vec![0.1; 4])),
        }
    }

    #[test]
    fn hard_fusion_is_eq_3_on_lidar_pixels() {
        // Pixels: rigid+lidar, support+lidar, support without lidar, lidar beyond 10 m.
        let x_d = img(vec![2.0, 3.0, 0.0, 12.0]);
        let o = out(vec![2.5, 3.4, 5.0, 12.5], vec![0.2, 0.8, 0.9, 0.9]);
        let f = fuse(&x_d, &o, &FuseConfig::default()).unwrap();
        assert_eq!(f.range_m.data, vec![2.0, 3.4, 0.0, 0.0]);
        assert_eq!(f.class.data, vec![0, 1, 255, 255]);
        assert_eq!(f.raw_range_m.data, vec![2.0, 3.0, 0.0, 0.0]);
        assert!(f.range_std_m.data[0].is_nan() && f.range_std_m.data[1] == 0.1);
    }

    #[test]
    fn all_pixels_fills_support_but_not_rigid_without_lidar() {
        let x_d = img(vec![0.0, 0.0, 3.0, 0.0]);
        let o = out(vec![4.0, 4.0, 3.5, 0.0], vec![0.9, 0.1, 0.6, 0.9]);
        let cfg = FuseConfig {
            coverage: Coverage::All,
            ..Default::default()
        };
        let f = fuse(&x_d, &o, &cfg).unwrap();
        // Support without lidar → prediction; rigid without lidar → nothing; a prediction
        // below min_predicted_range_m is no prediction.
        assert_eq!(f.range_m.data, vec![4.0, 0.0, 3.5, 0.0]);
    }

    #[test]
    fn free_space_clamp_raises_support_ranges_short_of_the_lidar_return() {
        // Support, predicted in front of the return (2.5 < 3.0) → 3.0; support, beyond it →
        // kept; rigid → the raw range as always; support without LiDAR → nothing.
        let x_d = img(vec![3.0, 3.0, 3.0, 0.0]);
        let o = out(vec![2.5, 3.4, 2.0, 2.0], vec![0.9, 0.9, 0.1, 0.9]);
        let cfg = FuseConfig {
            clamp_to_lidar: true,
            ..Default::default()
        };
        let f = fuse(&x_d, &o, &cfg).unwrap();
        assert_eq!(f.range_m.data, vec![3.0, 3.4, 3.0, 0.0]);
        assert_eq!(f.class.data, vec![1, 1, 0, 255]);
        // Soft: p·max(ŷ, x_d) + (1 − p)·x_d = x_d when ŷ < x_d.
        let soft = FuseConfig {
            mode: FuseMode::Soft,
            ..cfg
        };
        let f = fuse(&x_d, &o, &soft).unwrap();
        assert!((f.range_m.data[0] - 3.0).abs() < 1e-6);
        assert!((f.range_m.data[1] - (0.9 * 3.4 + 0.1 * 3.0)).abs() < 1e-6);
    }

    #[test]
    fn soft_fusion_blends_by_probability() {
        let x_d = img(vec![2.0, 2.0, 2.0, 2.0]);
        let o = out(vec![3.0, 3.0, 3.0, 3.0], vec![0.0, 0.25, 0.5, 1.0]);
        let f = fuse(
            &x_d,
            &o,
            &FuseConfig {
                mode: FuseMode::Soft,
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(f.range_m.data, vec![2.0, 2.25, 2.5, 3.0]);
        assert_eq!(f.class.data, vec![0, 0, 0, 1]);
    }

    #[test]
    fn logits_give_a_stable_softmax_and_sizes_are_checked() {
        let p = support_probability_from_logits(
            &img(vec![0.0, 100.0, -100.0, 1.0]),
            &img(vec![0.0, -100.0, 100.0, 1.0 + 2f32.ln()]),
        )
        .unwrap();
        assert_eq!(p.data[0], 0.5);
        assert!(p.data[1] < 1e-30 && p.data[2] == 1.0);
        assert!((p.data[3] - 2.0 / 3.0).abs() < 1e-6); // σ(ln 2) = 2/3
        let err = fuse(
            &img(vec![1.0; 3]),
            &out(vec![1.0; 4], vec![0.5; 4]),
            &FuseConfig::default(),
        )
        .unwrap_err();
        assert!(matches!(
            err,
            FuseError::SizeMismatch {
                name: "range_m",
                ..
            }
        ));
        assert!(
            FuseConfig {
                max_range_m: -1.0,
                ..Default::default()
            }
            .validate()
            .is_err()
        );
    }
}
