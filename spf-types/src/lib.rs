//! Shared data types of spf — data only, no algorithms.
//!
//! Every crate of the chain (io → footholds → gp → project → net → fuse → map) speaks these types,
//! so none of them needs to know where the data came from.
//!
//! Conventions (see `docs/architecture.md`):
//! - frames: `odom` (world, z up), `base` (x forward, z up), `camera_optical` (x right, y down,
//!   z forward), `lidar`; a transform is named `target_from_source`;
//! - units: SI (m, s, rad); timestamps are integer nanoseconds ([`Stamp`]);
//! - images are row-major H×W with channels last.
//!
//! ```
//! use spf_types::{Stamp, GridMap};
//! let t = Stamp::from_sec_nsec(12, 500_000_000);
//! assert_eq!(t.as_secs_f64(), 12.5);
//! let mut map = GridMap::new("odom", 0.1, [0.0, 0.0], 20, 30);
//! map.add_layer("elevation");
//! assert!(map.layer("elevation").unwrap()[0].is_nan());
//! ```

/// Camera intrinsics as ROS `sensor_msgs/CameraInfo` carries them.
pub mod camera_info;
/// NaN-free `min` / `max` for hot loops.
pub mod float;
/// 2.5-D grid maps with named layers.
pub mod grid_map;
/// Row-major images with channels last.
pub mod image;
/// Joint states, poses, odometry.
pub mod motion;
/// Point clouds with xyz and named per-point channels.
pub mod point_cloud;
/// Deterministic hashes and a seeded SplitMix64 stream whose state can be saved.
pub mod rng;
/// Timestamps in integer nanoseconds.
pub mod stamp;

pub use camera_info::{CameraInfo, DistortionModel};
pub use grid_map::GridMap;
pub use image::{Image, ImageF32, ImageU8, ImageU16};
pub use motion::{JointState, Odometry, PoseStamped, StampedTransform};
pub use point_cloud::PointCloud;
pub use stamp::Stamp;

/// Rigid transform `target_from_source` (rotation + translation, metres), f64.
pub type Isometry = nalgebra::Isometry3<f64>;
