//! Camera models, LiDAR range images and support-surface ray casting (paper III-B.3, III-C).
//!
//! `spf-project` moves data between 3-D and the image plane of one camera:
//!
//! - a LiDAR cloud becomes the sparse range image `x_d` the network reads
//!   ([`range_image_from_cloud`]: nearest return per pixel);
//! - the GP support-surface map becomes the label `y_de` with its per-pixel variance and the
//!   validity mask `σ ≤ τ_max` ([`raycast_support`]: one ray per pixel);
//! - a (filtered) range image becomes points again ([`points_from_range_image`]), the exact
//!   inverse of the projection.
//!
//! # Frames and units
//!
//! Camera optical frame: x right, y down, z forward. Transforms are `target_from_source`
//! ([`spf_types::Isometry`], metres). "Range" is always the Euclidean distance from the camera
//! centre along the pixel ray (m), never z-depth. Pixel `(row, col)` has its centre at
//! `(u, v) = (col, row)` px (OpenCV/ROS); projections round to the nearest centre. Range images
//! are one-channel `f32` with **0 for "no value"**; the label variance is NaN where there is no
//! hit. Distortion is always applied (the reference ignored it, notes §0).
//!
//! ```
//! use spf_project::{Camera, CameraModel, RangeImageConfig, camera_from_info,
//!                   points_from_range_image, range_image_from_cloud, PixelRays};
//! use spf_types::{CameraInfo, DistortionModel, Isometry, PointCloud, Stamp};
//!
//! let info = CameraInfo {
//!     stamp: Stamp::default(), frame_id: "cam".into(), width: 720, height: 540,
//!     distortion_model: DistortionModel::Equidistant, d: vec![-0.013, 0.004, -0.003, 0.0005],
//!     k: [350.0, 0.0, 360.0, 0.0, 350.0, 270.0, 0.0, 0.0, 1.0],
//!     r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0], p: [0.0; 12],
//!     binning_x: 0, binning_y: 0, roi: [0; 4], roi_do_rectify: false,
//! };
//! let camera = camera_from_info(&info)?;
//! // A point 4 m ahead, 1 m right of the optical axis, given in the camera frame.
//! let cloud = PointCloud::unorganised(Stamp::default(), "cam", vec![[1.0, 0.0, 4.0]]);
//! let (x_d, report) =
//!     range_image_from_cloud(&cloud, &Isometry::identity(), &camera, &RangeImageConfig::default())?;
//! assert_eq!(report.pixels_written, 1);
//! let points = points_from_range_image(&x_d, &PixelRays::new(&camera), &Isometry::identity())?;
//! // Back on the ray through the pixel centre, at the same range (17.0_f32.sqrt() m).
//! assert!((points[0][2] - 4.0).abs() < 0.02);
//! # Ok::<(), spf_project::ProjectError>(())
//! ```
//!
//! # Ray casting: why a dedicated DDA
//!
//! The height map is a triangulated surface through the cell centres (the same triangulation as
//! parry3d's `HeightField`, against which the tests check it). [`raycast_support`] walks the
//! grid with a two-level Amanatides–Woo traversal (8×8-quad blocks with height bounds, then
//! quads) after clipping each ray to the map and to the height range of the known surface, and
//! intersects only the quads whose height range the ray crosses. It is the default rather than
//! parry3d because parry's `HeightField` (i) is `f32` and centred on its own origin, (ii) cannot
//! represent unknown cells except by removing triangles, so a ray would pass through unknown
//! ground instead of stopping, (iii) tests both triangles of every cell on the path with no
//! height bounds, and (iv) would make a physics library a runtime dependency of label
//! generation. parry3d is a dev-dependency only (tests and the benchmark peer).
//!
//! # Cost
//!
//! `benches/raycast.rs` (540×720 equidistant image, 20 m × 20 m map at 0.1 m, 388 800 rays;
//! measured on 2 cores shared with other builds, load ≈ 5): 51 ms per image with prepared rays
//! and surface (7.6 M rays/s; 32 ms CPU on one thread, ≈ 80 ns per ray, so ≈ 16 ms expected on
//! two idle cores), 5.9× faster than parry3d's `HeightField` on the same rays (299 ms; 200 ms
//! CPU), with identical hit/miss decisions and ranges within 2e-4 m (parry is `f32`). Building
//! the per-camera ray table ([`PixelRays`], Newton undistortion per pixel) costs ≈ 30 ms
//! CPU once per camera. Projecting a 64 k-point cloud into a range image takes ≈ 4.3 ms.

/// Back-projection of range images to points.
pub mod backproject;
/// Camera models (pinhole, plumb_bob, rational_polynomial, equidistant) and `CameraInfo` parsing.
pub mod camera;
/// Crate error type.
pub mod error;
/// LiDAR cloud → sparse range image with a z-buffer.
pub mod range_image;
/// Support-surface ray casting against a height map.
pub mod raycast;
/// Per-pixel unit rays of a camera, computed once.
pub mod rays;

pub use backproject::{points_and_pixels_from_range_image, points_from_range_image};
pub use camera::{Camera, CameraModel, Intrinsics, ProjectionReject, camera_from_info};
pub use error::{ProjectError, Result};
pub use range_image::{ProjectionReport, RangeImageConfig, range_image_from_cloud};
pub use raycast::dda::RayHit;
pub use raycast::surface::SupportSurface;
pub use raycast::{
    RaycastConfig, RaycastMethod, RaycastReport, SupportLabel, raycast_support,
    raycast_support_with,
};
pub use rays::PixelRays;
