//! The SPF network, its training and its evaluation (paper III-C, IV; issue 5).
//!
//! - **The U-Net** ([`model::SpfNet`], paper III-C, Fig. 3): an encoder tapped at strides 2…32
//!   ([`efficientnet`]: EfficientNet-B0…B7 and -Lite0…Lite4 with the PyTorch packages' weight
//!   names and ImageNet weights for Lite0, the 4-channel stem of paper IV-B; [`encoder`]: the
//!   plain test encoder), a decoder with a skip at every tap, and a head giving two mask logits
//!   (rigid / support) and the support-surface range. Input: R, G, B in [0, 1] and the LiDAR
//!   range image in m, normalised inside the model (the ablations `only-rgb` / `only-lidar`
//!   zero a modality there), and optionally the cosine between each pixel's ray and gravity
//!   ([`mod@reference`]; the `cpu` preset uses it). Convolutions, resampling and batch norm
//!   run on `spf-kernels` on the CPU ([`ops`]), candle's built-ins elsewhere
//!   (`--features cuda`).
//! - **Training** ([`train::train`], paper IV-B): the loss L = L_seg + w·L_de of eq. 4–5
//!   ([`loss`], with optional free-space and LiDAR terms), AdamW with the OneCycle schedule and
//!   global gradient-norm clipping, optionally an average of the weights ([`optim`]), random
//!   crops, flips and colour jitter, optional modality dropout and patch mixing ([`data`]); seeded
//!   ([`params`]: every variable from a stream of the seed and its name), validated every
//!   `validate_every` steps with the best weights kept, and resumable bit for bit from its
//!   checkpoint. The presets `paper`, `cpu` and `quick` are in [`config`].
//! - **Model folders** ([`checkpoint`]): `config.json`, the resumable `checkpoint.safetensors`,
//!   `best.safetensors`, `model.safetensors`, `train_log.csv`, `summary.json`; loading back for
//!   inference ([`checkpoint::load_model`], [`model::SpfNet::predict`]).
//! - **Metrics** ([`metrics`], Sec. IV-C; reference notes C5), which validation and `spf eval`
//!   report: support-surface range RMSE and REL over the pooled pixels of an environment,
//!   absolute error binned by distance (Fig. 5), and the two-class mIoU of the rigid/support
//!   mask (Table II).
//!
//! Units: ranges in metres along the pixel ray; masks 0 = rigid obstacle, 1 = support surface,
//! 255 = unknown (ignored).
//!
//! A `quick` network (random weights) on one 64×88 frame:
//!
//! ```
//! use spf_net::config::{Ablation, Preset};
//! use spf_net::{Device, model::SpfNet, params::ParamStore};
//! let cfg = Preset::Quick.config().model; // plain encoder, 64×88 frames
//! let net = SpfNet::new(&cfg, Ablation::None, &ParamStore::new(0), &Device::Cpu)?;
//! let [h, w] = cfg.image_size;
//! let rgb = vec![0.5; 3 * h * w];            // planar R, G, B in [0, 1]
//! let lidar = vec![0.0; h * w];              // no returns
//! let p = net.predict(&rgb, &lidar, [h, w], &Device::Cpu)?;
//! assert_eq!(p.range_m.len(), h * w);        // support-surface range, m
//! assert!(p.support_probability.iter().all(|q| (0.0..=1.0).contains(q)));
//! # Ok::<(), spf_net::NetError>(())
//! ```
//!
//! The metrics:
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
/// The reference ground plane of the plane-ratio range head, and per-pixel camera rays.
pub mod reference;
/// The training loop, validation and single-frame prediction.
pub mod train;

mod error;

pub use candle_core::Device;
pub use error::{NetError, Result};
