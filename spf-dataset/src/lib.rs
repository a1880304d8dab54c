//! The spf training dataset on disk, written by `spf labels` and read by `spf train`/`spf eval`.
//!
//! A dataset is a folder with `manifest.json` and one safetensors file per sample
//! (`samples/<stamp_ns>.safetensors`), readable from Python with `safetensors.numpy.load_file`.
//! Tensors (row-major, H×W image grid of the camera):
//!
//! | name | dtype | shape | content |
//! |---|---|---|---|
//! | `rgb` | U8 | H×W×3 | camera image, RGB |
//! | `lidar_range_m` | F32 | H×W | sparse LiDAR range image x_d, m (0 = no return) |
//! | `label_range_m` | F32 | H×W | support-surface range label y_de, m (0 = no label) |
//! | `label_variance_m2` | F32 | H×W | GP variance of the label's hit cell, m² (NaN = no hit) |
//! | `seg_label` | U8 | H×W | 0 not support (rigid, and the sky unless labelled 255), 1 support, 255 unknown (optional) |
//! | `gt_range_m` | F32 | H×W | true range to support surface / rigid obstacle, m (NaN = none; optional) |
//! | `gt_class` | U8 | H×W | true class, 0 rigid, 1 support, 255 none (optional) |
//!
//! Metadata (string → string): `stamp_ns`, `camera_info` (JSON of [`spf_types::CameraInfo`]),
//! `odom_from_camera` (JSON `[tx, ty, tz, qx, qy, qz, qw]`, metres), `recording`, `environment`.
//!
//! ```
//! use spf_dataset::{Sample, read_sample, write_sample};
//! # let dir = tempfile::tempdir().unwrap();
//! let s = Sample::example(4, 3);
//! let path = dir.path().join("s.safetensors");
//! write_sample(&path, &s)?;
//! let back = read_sample(&path)?;
//! assert_eq!((back.rgb, back.label_range_m), (s.rgb, s.label_range_m));
//! # Ok::<(), spf_dataset::DatasetError>(())
//! ```

mod error;
mod manifest;
mod sample;

pub use error::{DatasetError, Result};
pub use manifest::{MANIFEST_FORMAT, Manifest, SampleEntry};
pub use sample::{Sample, canonical_header, read_sample, write_sample};
