//! Fast CPU kernels for candle (issue 6): dense, grouped and depthwise 2-D convolution,
//! pooling and resampling as differentiable candle custom ops, plus fused conv + bias +
//! activation for inference.
//!
//! Layout NCHW throughout; f32 runs SIMD microkernels (AVX-512F or AVX2+FMA, chosen at run time,
//! portable loops elsewhere), f64 runs the portable loops (used by the gradient checks). Every op
//! is parallel over rayon. Backward passes are kernels too (no autograd graph inside an op).
//!
//! ```
//! use candle_core::{Device, Tensor};
//! use spf_kernels::{Conv2dSpec, conv2d};
//! let x = Tensor::ones((1, 2, 5, 5), candle_core::DType::F32, &Device::Cpu)?;
//! let w = Tensor::ones((3, 2, 3, 3), candle_core::DType::F32, &Device::Cpu)?;
//! let y = conv2d(&x, &w, &Conv2dSpec::padded(1))?;
//! assert_eq!(y.dims(), &[1, 3, 5, 5]);
//! // the centre pixel sees all 2·3·3 ones, a corner 2·2·2
//! let flat = y.flatten_all()?.to_vec1::<f32>()?;
//! assert_eq!(flat[12], 18.0);
//! assert_eq!(flat[0], 8.0);
//! # Ok::<(), spf_kernels::KernelError>(())
//! ```

/// What the benchmarks share: timing selection and the serving mode of `cargo xtask bench`.
pub mod bench;
/// Channel concatenation ([`cat_channels`]).
pub mod cat;
/// Convolution as candle ops: [`conv2d`], [`conv2d_bias_act`] (dense, grouped, depthwise).
pub mod conv;
/// Process-wide allocator settings for tensor workloads ([`memory::keep_freed_memory`]).
pub mod memory;
/// Batch normalisation (training) and per-channel affine maps fused with the activation.
pub mod norm;
/// Max, average and global-average pooling.
pub mod pool;
/// Nearest and bilinear resampling (PyTorch semantics).
pub mod resize;
/// SIMD level selection.
pub mod simd;
/// candle's own thread pool beside the kernels' ([`threads::candle_pool_parks_early`]).
pub mod threads;

mod conv_engine;
mod conv_micro;
mod error;
mod float;
mod util;

pub use cat::{cat_channels, upsample_nearest_cat};
pub use conv::{Conv2dSpec, conv2d, conv2d_bias_act, conv2d_bias_act_train};
pub use conv_engine::Activation;
pub use error::{KernelError, Result};
pub use norm::{BatchStats, batch_norm_act, bias_act, channel_affine_act};
pub use pool::{avg_pool2d, global_avg_pool2d, max_pool2d};
pub use resize::{resize_bilinear, resize_nearest};
pub use simd::Level;
