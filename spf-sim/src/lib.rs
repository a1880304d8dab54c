//! Synthetic worlds and sensors for spf: a trotting quadruped with a fisheye camera and a dome
//! LiDAR walking through tall grass, with exact ground truth.
//!
//! - [`World`]: a seeded world from a TOML [`WorldDesc`] (presets `meadow`, `hillside`,
//!   `forest`, `urban`): bilinear support surface with exact ray casts, grass as a field of
//!   thin blades, bushes, rigid obstacles, the robot's path and the sun.
//! - [`Simulation`]: the robot's trot ([`RobotState`]), camera frames with true range and class
//!   ([`CameraFrame`]), LiDAR scans ([`spf_types::PointCloud`]), true height maps.
//!
//! Frames and units: `odom` (world, z up), `base` (x forward, z up), `camera_optical` (x right,
//! y down, z forward), `lidar` (z along the dome axis); transforms are `target_from_source`;
//! metres, seconds, radians. Simulation time `t_s` is seconds since the start; every message is
//! stamped `SimConfig::start_stamp_ns + t_s`.
//!
//! Ground truth conventions:
//! - camera pixel (col, row) is the ray through image point (col, row) of the `equidistant`
//!   model (integer coordinates are pixel centres);
//! - `CameraFrame::gt_range_m`: Euclidean range from the camera centre along the pixel ray to
//!   the support surface or a rigid obstacle, vegetation ignored, **NaN** for sky;
//! - `CameraFrame::gt_class`: **0** rigid obstacle, **1** support surface, **255** sky;
//! - LiDAR clouds are organised (row = beam, column = azimuth), NaN for no return, channel
//!   `intensity`; `LidarScan::class` gives 0 rigid, 1 support, 2 vegetation, 255 none;
//! - `RobotState::feet_world` are foot-sphere centres (what `spf_footholds::LegModel` FK gives);
//!   `soles_world` (centre − foot radius in z) lie exactly on the support surface in stance.
//!
//! Grass is calibrated so that raw LiDAR against the true support surface (paper Table I
//! protocol, pixels within 5 m) errs by 0.5–0.8 m RMSE on `meadow`, `hillside` and `forest`.
//!
//! ```
//! use spf_sim::{World, WorldDesc, world::desc::PathDesc};
//! use nalgebra::Vector3;
//! let desc = WorldDesc { size_m: [24.0, 24.0], path: PathDesc { radius_m: 6.0, ..Default::default() }, ..Default::default() };
//! let world = World::build(&desc)?;
//! let hit = world.cast(&Vector3::new(1.0, 2.0, 50.0), &Vector3::new(0.0, 0.0, -1.0), 100.0).unwrap();
//! assert!((hit.point.z - world.support_height(1.0, 2.0)).abs() < 1e-6);
//! # Ok::<(), spf_sim::SimError>(())
//! ```

#![warn(missing_docs)]

/// The fisheye camera model, mount and `CameraInfo`.
pub mod camera;
/// The trot: base pose, feet, contacts, joint angles.
pub mod gait;
/// Hits, classes and materials.
pub mod hit;
/// The dome LiDAR.
pub mod lidar;
/// Seeded gradient and value noise.
pub mod noise;
/// PNG previews of frames, scans and ground truth.
pub mod preview;
/// Image formation and the camera's ground truth.
pub mod render;
/// Deterministic hashes and random streams (shared with spf-net: `spf_types::rng`).
pub use spf_types::rng;
/// The simulation API a recorder drives.
pub mod sim;
/// Procedural material albedos.
pub mod texture;
/// Worlds: terrain, vegetation, obstacles, path, sun.
pub mod world;

mod error;

pub use camera::{CameraConfig, FisheyeCamera};
pub use error::{Result, SimError};
pub use gait::{GaitConfig, RobotState};
pub use hit::{Hit, HitClass, MASK_NONE, Material};
pub use lidar::{LidarConfig, LidarScan};
pub use render::CameraFrame;
pub use sim::{SimConfig, Simulation};
pub use world::{World, WorldDesc};
