//! The SPF network and its evaluation (paper III-C, IV).
//!
//! So far this crate holds the evaluation metrics of the paper (Sec. IV-C; reference notes C5),
//! which the training loop and `spf eval` report: support-surface range RMSE and REL over the
//! pooled pixels of an environment, absolute error binned by distance (Fig. 5), and the
//! two-class mIoU of the rigid/support mask (Table II). The U-Net and training (issue 5) come
//! next.
//!
//! Units: ranges in metres along the pixel ray; masks 0 = rigid obstacle, 1 = support surface,
//! 255 = unknown (ignored).
//!
//! ```
//! use spf_net::metrics::{RangeErrors, RangeFilter};
//! let mut e = RangeErrors::default();
//! let f = RangeFilter::default(); // label and prediction in (0, 5] m, variance ≤ 0.03
//! e.add(&[2.0, 4.0, 0.0], &[2.5, 4.0, 1.0], &[0.01, 0.01, 0.01], &f)?;
//! assert_eq!(e.pixels(), 2);                       // the unlabelled pixel is skipped
//! assert!((e.rmse_m().unwrap() - (0.125f64).sqrt()).abs() < 1e-12);
//! assert!((e.rel().unwrap() - 0.125).abs() < 1e-12); // (0.5/2 + 0/4) / 2
//! # Ok::<(), spf_net::NetError>(())
//! ```

/// Model folders and safetensors checkpoints.
pub mod checkpoint;
/// Model and training configuration, presets `paper`, `cpu`, `quick`.
pub mod config;
/// Frames in memory, split, augmentation, batches.
pub mod data;
/// EfficientNet-B* and -Lite* encoders with pretrained-weight loading.
pub mod efficientnet;
/// The encoder interface (taps at strides 2…32) and the plain test encoder.
pub mod encoder;
/// Building blocks: convolution with TF "SAME" padding, batch norm, activations.
pub mod layers;
/// The loss of paper eq. 4–5.
pub mod loss;
/// Evaluation metrics of the paper (RMSE, REL, error vs distance, mIoU).
pub mod metrics;
/// The SPF U-Net.
pub mod model;
/// The single call site of convolutions and resampling (spf-kernels or candle built-ins).
pub mod ops;
/// AdamW, OneCycle, gradient clipping.
pub mod optim;
/// Seeded named parameters, safetensors names = VarBuilder names.
pub mod params;
/// The training loop, validation and single-frame prediction.
pub mod train;

mod error;

pub use candle_core::Device;
pub use error::{NetError, Result};
