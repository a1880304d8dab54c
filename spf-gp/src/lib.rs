//! Sparse foothold grid and tiled Gaussian-process support surface (paper III-B.2).
//!
//! Footholds `[x, y, z]` (metres, `odom` frame, z up) are binned into a sparse grid whose cell
//! value is the mean foothold height ([`FootholdGrid`]); exact GPs with the RBF kernel
//! ([`ExactGp`], paper eqs. 1–3) are fitted on small overlapping tiles of that grid and merged
//! into one [`spf_types::GridMap`] with layers `elevation` (m, mean of the tiles' predictions)
//! and `variance` (m², maximum of the tiles' variances) ([`SupportSurface`]). Cells farther than
//! a radius from every foothold are NaN. [`LocalMaps`] builds one surface per time window and
//! picks the window for a camera frame. Variances are variances (m²), not standard deviations:
//! the reference code's "variance" and the paper's label threshold `τ_max = 0.03` are on the GP
//! standard deviation (notes A6.7, quirk G2), so compare `sqrt(variance)` against it.
//!
//! ```
//! use spf_gp::{SupportSurface, TiledGpConfig};
//!
//! // Footholds on the plane z = 0.1·x, a 2 m strip along x.
//! let footholds: Vec<[f64; 3]> = (0..40)
//!     .map(|i| [0.05 * i as f64, if i % 2 == 0 { 0.15 } else { -0.15 }, 0.005 * i as f64])
//!     .collect();
//! let surface = SupportSurface::build(&footholds, &TiledGpConfig::default())?;
//! let map = &surface.map;
//! let (row, col) = map.cell_of(1.0, 0.0).expect("inside the map");
//! let z = map.layer("elevation").expect("layer")[row * map.cols + col];
//! assert!((z - 0.1).abs() < 0.02);
//! # Ok::<(), spf_gp::GpError>(())
//! ```
//!
//! Hyper-parameters are fixed by default ([`GpConfig`] documents the choice); they can be fitted
//! by maximising the log marginal likelihood ([`HyperParameters`], [`likelihood`]).
//! [`TiledGpConfig::reference_compat`] reproduces the authors' code instead of the paper.

/// Hyper-parameters of one exact GP.
pub mod config;
/// CSV entry points for `spf gp`.
pub mod csv_tool;
/// The crate error.
pub mod error;
/// Exact GP regression: fit, predict.
pub mod exact;
/// The sparse foothold grid.
pub mod grid;
/// Covariance functions.
pub mod kernel;
/// Log marginal likelihood and hyper-parameter fitting.
pub mod likelihood;
mod linalg;
/// Support maps over time windows.
pub mod local_maps;
/// Tiled GP support surface.
pub mod surface;

pub use config::GpConfig;
pub use error::{GpError, Result};
pub use exact::{ExactGp, Prediction};
pub use grid::FootholdGrid;
pub use kernel::{Kernel, RbfKernel};
pub use local_maps::{LocalMap, LocalMaps, WindowConfig};
pub use surface::{HyperParameters, MergeRule, SupportSurface, TileStats, TiledGpConfig};
