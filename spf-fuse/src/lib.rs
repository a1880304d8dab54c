//! Output fusion: the network's support-surface range and rigid/support mask, and the raw LiDAR
//! range image, become the filtered range image ŷ and the filtered point cloud P̂ (paper III-C,
//! eq. 3; reference notes B3).
//!
//! Per pixel, ŷ = x_d where the mask says *rigid obstacle* and ŷ = ŷ_de where it says *support
//! surface* ([`FuseMode::Hard`], the paper); [`FuseMode::Soft`] blends the two by the support
//! probability. By default only LiDAR-covered pixels are kept ([`Coverage::Lidar`], the paper's
//! deploy node), so rigid points keep their raw range and support points move along their
//! *pixel* ray onto the predicted surface. [`filtered_cloud`] back-projects the support pixels
//! of ŷ through the camera model (distortion included) into any frame, one point per pixel,
//! replacing the raw points of those pixels; every other raw point is kept unchanged — rigid
//! ones exactly as measured (not snapped to their pixel's ray), those outside the camera's
//! field of view or without a fused value flagged — so the result replaces the raw cloud.
//!
//! Online use ([`OnlineFilter`]): one synchronised frame ([`SyncedFrame`]: image, camera info,
//! LiDAR cloud, transforms) in, the filtered cloud, the mask, the fused range image and the
//! per-stage latency ([`FilteredFrame`]) out. The network plugs in through [`SupportNet`]
//! (this crate does not depend on the network crate); [`PassThrough`] (every pixel rigid, the
//! output equals the raw cloud) and [`Oracle`] (the true range and class of a simulation: the
//! perfect network) are built in.
//!
//! Frames and units: camera optical frame (x right, y down, z forward); ranges in metres along
//! the pixel ray; range images use 0 for "no value"; class 0 = rigid, 1 = support, 255 = none.
//!
//! ```
//! use spf_fuse::{FuseConfig, NetOutput, fuse};
//! use spf_types::Image;
//! let img = |v: Vec<f32>| Image { stamp: Default::default(), frame_id: "cam".into(), width: 2, height: 1, channels: 1, data: v };
//! let x_d = img(vec![3.0, 4.0]);                 // raw LiDAR: grass tops
//! let out = NetOutput { range_m: img(vec![3.5, 4.6]), support_probability: img(vec![0.1, 0.9]), range_std_m: None };
//! let fused = fuse(&x_d, &out, &FuseConfig::default())?;
//! assert_eq!(fused.range_m.data, vec![3.0, 4.6]); // rigid keeps 3.0, support moves to 4.6
//! assert_eq!(fused.class.data, vec![0, 1]);
//! # Ok::<(), spf_fuse::FuseError>(())
//! ```

/// The filtered point cloud P̂: back-projection and pass-through of raw points.
mod cloud;
/// Crate error type.
mod error;
/// Paper eq. 3 on images.
mod fuse;
/// One synchronised frame in, the filtered cloud out; the [`SupportNet`] trait.
pub mod online;

pub use cloud::{CHANNELS, CLASS_PASS_THROUGH, CloudFrame, FilteredCloudReport, filtered_cloud};
pub use error::{FuseError, Result};
pub use fuse::{
    Coverage, FuseConfig, FuseMode, FusedImage, NetOutput, fuse, support_probability_from_logits,
};
pub use online::{
    FilteredFrame, NetInput, OnlineConfig, OnlineFilter, Oracle, OracleFeed, OracleTruth,
    PassThrough, StageLatency, SupportNet, SyncedFrame,
};
