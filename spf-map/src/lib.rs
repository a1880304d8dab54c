//! Robot-centric 2.5-D elevation mapping on the CPU: a deterministic re-implementation of the
//! `elevation_mapping_cupy` mapper the paper feeds with raw and SPF-filtered clouds (paper
//! IV-D/E; reference notes D, E), the paper's *Smooth* and *Foothold* baselines, geometric and
//! learned traversability, map error metrics against a true support surface, and PNG output.
//!
//! Frames and units: the map lives in a world frame (`cfg.frame_id`, usually `odom`, z up),
//! metres; variances in m²; stamps in integer nanoseconds. Clouds come in any frame with
//! `map_from_cloud`; the sensor origin (ray origin, noise and gating reference) is given in the
//! map frame. Output maps are [`spf_types::GridMap`]s: cell `(row, col)` has its centre at
//! `x = origin_x + (col + 0.5)·res`, `y = origin_y + (row + 0.5)·res`. The *Raw* and *SPF*
//! maps of the paper are two [`ElevationMap`] instances fed with the raw and filtered clouds.
//!
//! Deviations from the GPU mapper (all to make results independent of thread scheduling; see
//! [`fusion`] and [`cleanup`]): outlier variance increments apply after the scan's fusion pass,
//! a cell's post-fusion upper bound is its last point's estimate in cloud order, clean-up rays
//! run after the averaging, the time layer and variance growth come from update stamps instead
//! of ROS timers, and f64 maths (f32 point heights) replaces the kernels' fp16 arguments.
//! Reference quirks that define its numbers (variance-times-threshold outlier test,
//! sensor-frame-z noise, map-centre ramp) are
//! the defaults; [`OutlierTest`], [`NoiseModel`] and `ramp_from_sensor` select corrected modes.
//!
//! Cost (bench `update`: 60 000 points into 200 × 200 cells, default config, shared 2-core
//! machine): 1.8–1.9 ms CPU per update on one rayon thread (`SPF_CPU_TIME=1`), 1.3 ms wall on two
//! threads when the machine is quiet; a learned traversability model adds about 3.5 ms; the ROS
//! preset's visibility clean-up (every point's ray marched) costs about 86 ms CPU.
//!
//! ```
//! use spf_map::{ElevationMap, ElevationMapConfig, smooth_layer};
//! use spf_types::{Isometry, PointCloud, Stamp};
//!
//! let mut map = ElevationMap::new(ElevationMapConfig::default())?;
//! map.move_to([0.0, 0.0, 0.5])?;
//! // A 1 m × 1 m patch of ground at z = 0.1 m, 2 m ahead, seen from a sensor at 0.5 m.
//! let pts: Vec<[f32; 3]> = (0..2500)
//!     .map(|i| [1.5 + (i % 50) as f32 * 0.02, -0.5 + (i / 50) as f32 * 0.02, 0.1])
//!     .collect();
//! let cloud = PointCloud::unorganised(Stamp(0), "odom", pts);
//! let report = map.update(&cloud, &Isometry::identity(), [0.0, 0.0, 0.5], Stamp(0))?;
//! assert_eq!(report.points_fused, 2500);
//! let (h, _var) = map.height_at(2.0, 0.0).unwrap();
//! assert!((h - 0.1).abs() < 1e-4); // one Kalman step from v = 1000 m²
//! let grid = map.grid_map();
//! let smooth = smooth_layer(&grid, "elevation")?; // the paper's Smooth baseline
//! assert_eq!(smooth.len(), 200 * 200);
//! # Ok::<(), spf_map::MapError>(())
//! ```

/// Visibility clean-up along rays and overlap clearance.
pub mod cleanup;
/// Mapper configuration (paper/reference defaults) and noise/outlier model choices.
pub mod config;
mod error;
/// Per-scan point fusion (`ElevationMap::update`).
pub mod fusion;
/// The robot-centric grid, re-centring and `GridMap` output.
pub mod map;
/// Error of a map against a ground-truth surface, accumulated in the robot frame.
pub mod metrics;
/// Map baselines: min-filter + smoothing (*Smooth*) and foothold completion (*Foothold*).
pub mod plugins;
/// PNG renderings with a colour bar.
pub mod render;
/// Geometric and learned traversability.
pub mod traversability;

pub use config::{ElevationMapConfig, NoiseModel, OutlierTest};
pub use error::{MapError, Result};
pub use fusion::{PoseNoise, UpdateReport};
pub use map::ElevationMap;
pub use metrics::{ErrorSummary, FovSector, MapErrorAccumulator, TrackRegion, TrackRegions};
pub use plugins::{foothold_layer, min_filter_layer, smooth_layer};
pub use render::{Colormap, RenderOptions, draw_text, render_png};
pub use traversability::{
    GeometricTraversabilityConfig, LearnedTraversability, traversability_geometric,
};
