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
//! # Ray casting: a rasteriser, a DDA, and why not parry3d
//!
//! The height map is a triangulated surface through the cell centres (the same triangulation as
//! parry3d's `HeightField`, against which the tests check it). A label image is computed in one
//! of two ways that give the same labels up to rounding ([`RaycastMethod`]):
//!
//! - **Raster** (default): the surface is drawn in ray space. Each pixel ray is sorted once per
//!   camera into bins of a warped pinhole plane; each known quad (two triangles) and each run of
//!   unknown quads (a box over the height slab) finds the rays it can meet through the exact
//!   extent of its projected edges per bin row, and tests them exactly (plane intersection and
//!   inside test in grid coordinates, `f64`, AVX2 where the CPU has it); a z-buffer keeps the
//!   nearest. The cost follows the quads in view, not the ranges walked.
//! - **Dda**: a two-level Amanatides–Woo walk per pixel (8×8-quad blocks with height bounds, then
//!   quads) after clipping each ray to the map and to the height range of the known surface;
//!   it also serves the rays the rasteriser does not take (more than 80° off the optical axis)
//!   and single rays ([`SupportSurface::cast_ray`]).
//!
//! Both stop at unknown quads within the height range of the known surface. parry3d's
//! `HeightField` is not used because it (i) is `f32` and centred on its own origin, (ii) cannot
//! represent unknown cells except by removing triangles, so a ray would pass through unknown
//! ground instead of stopping, (iii) tests both triangles of every cell on the path with no
//! height bounds, and (iv) would make a physics library a runtime dependency of label
//! generation. parry3d is a dev-dependency only (tests and the benchmark peer).
//!
//! # Cost
//!
//! `benches/raycast.rs` (540×720 equidistant image, 20 m × 20 m map at 0.1 m, 388 800 rays, 2
//! cores of a 2.0 GHz Xeon shared with other work; all in one run, 2026-12-16): raster 17.8 ms
//! per image with prepared rays and surface, DDA 43.8 ms (2.5× slower), parry3d's
//! `HeightField` 223 ms (12.6× slower), with identical hit/miss decisions (ranges within
//! 2e-4 m of parry, which is `f32`; raster and DDA agree to the `f32` of the output). On one
//! thread: raster 24.8 ms, DDA 63.5 ms, parry 430 ms of CPU. Building the per-camera ray table
//! ([`PixelRays`], Newton undistortion per pixel) and its bins costs ≈ 100 ms CPU once per
//! camera. Projecting a 64 k-point cloud into a range image takes ≈ 4.3 ms.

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
