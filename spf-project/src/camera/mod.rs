//! Camera models: the [`CameraModel`] trait, one file per model, and the [`Camera`] enum built
//! from a ROS `CameraInfo` by [`camera_from_info`].
//!
//! Pixel convention (OpenCV and ROS): integer coordinates are pixel *centres*; pixel
//! `(row, col)` covers `u ∈ [col − 0.5, col + 0.5)`, `v ∈ [row − 0.5, row + 0.5)`, so an image of
//! width `W` spans `u ∈ [−0.5, W − 0.5)`. The reference implementation builds rays at integer
//! coordinates but truncates projections (a half-pixel inconsistency); spf rounds instead, so
//! that projection and back-projection are exact inverses.
//!
//! The models project into the *raw* (distorted) image: `CameraInfo.R` and `.P` (rectification)
//! are not used.

mod equidistant;
mod pinhole;
mod radial_tangential;

pub use equidistant::Equidistant;
pub use pinhole::Pinhole;
pub use radial_tangential::RadialTangential;

use serde::{Deserialize, Serialize};
use spf_types::{CameraInfo, DistortionModel, Isometry};

use crate::{ProjectError, Result};

/// Why one point could not be projected or one pixel not unprojected (a value, not an error).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum ProjectionReject {
    /// A coordinate is NaN or infinite.
    NonFinite,
    /// The point is at or behind the camera: `z ≤ 0` for the perspective models, an angle from
    /// the optical axis beyond the model's field of view for the fisheye model.
    BehindCamera,
    /// The point is in front of the camera but so far off-axis that the distortion polynomial no
    /// longer maps angles to radii one-to-one (it folds back), so the model is not valid there.
    BeyondDistortionDomain,
    /// The projection falls outside the image.
    OutsideImage,
    /// Iterative undistortion did not converge.
    NotConverged,
}

/// Pinhole intrinsics and image size shared by all models.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Focal length along u, px.
    pub fx: f64,
    /// Focal length along v, px.
    pub fy: f64,
    /// Principal point u, px.
    pub cx: f64,
    /// Principal point v, px.
    pub cy: f64,
    /// Image width, px.
    pub width: u32,
    /// Image height, px.
    pub height: u32,
}

impl Intrinsics {
    /// Checked intrinsics.
    ///
    /// # Errors
    /// [`ProjectError::InvalidFocalLength`], [`ProjectError::NonFiniteParameter`] or
    /// [`ProjectError::EmptyImage`].
    pub fn new(fx: f64, fy: f64, cx: f64, cy: f64, width: u32, height: u32) -> Result<Self> {
        if !(fx.is_finite() && fy.is_finite() && fx > 0.0 && fy > 0.0) {
            return Err(ProjectError::InvalidFocalLength { fx, fy });
        }
        for (name, value) in [("cx", cx), ("cy", cy)] {
            if !value.is_finite() {
                return Err(ProjectError::NonFiniteParameter {
                    name: name.to_owned(),
                    value,
                });
            }
        }
        if width == 0 || height == 0 {
            return Err(ProjectError::EmptyImage { width, height });
        }
        Ok(Intrinsics {
            fx,
            fy,
            cx,
            cy,
            width,
            height,
        })
    }

    /// Normalised image coordinates → pixel, px.
    #[inline]
    pub fn to_pixel(&self, xy: [f64; 2]) -> [f64; 2] {
        [self.fx * xy[0] + self.cx, self.fy * xy[1] + self.cy]
    }

    /// Pixel → normalised image coordinates.
    #[inline]
    pub fn to_normalised(&self, uv: [f64; 2]) -> [f64; 2] {
        [(uv[0] - self.cx) / self.fx, (uv[1] - self.cy) / self.fy]
    }

    /// The pixel `(row, col)` containing `uv` (rounding to the nearest centre), or `None` outside
    /// the image.
    #[inline]
    pub fn pixel_of(&self, uv: [f64; 2]) -> Option<(u32, u32)> {
        let col = (uv[0] + 0.5).floor();
        let row = (uv[1] + 0.5).floor();
        // NaN fails both comparisons.
        if col >= 0.0 && row >= 0.0 && col < f64::from(self.width) && row < f64::from(self.height) {
            Some((row as u32, col as u32))
        } else {
            None
        }
    }
}

/// A camera model: maps points in the camera optical frame (x right, y down, z forward, metres)
/// to pixels `[u, v]` (px) and pixels back to unit rays.
///
/// One required method per direction; [`CameraModel::project`] is provided.
pub trait CameraModel {
    /// Intrinsics and image size.
    fn intrinsics(&self) -> &Intrinsics;

    /// Project a point in the camera optical frame (m) to a pixel `[u, v]` (px) inside the image.
    fn project_local(&self, p_cam: [f64; 3]) -> Result<[f64; 2], ProjectionReject>;

    /// Unit ray in the camera optical frame through pixel `[u, v]` (px), distortion removed.
    /// Pixels outside the image are accepted (sub-pixel borders, padding); only the model's
    /// domain and the convergence of undistortion are checked.
    fn unproject(&self, pixel_uv: [f64; 2]) -> Result<[f64; 3], ProjectionReject>;

    /// Project a point given in another frame: `p_cam = cam_from_world · p_world`.
    fn project(
        &self,
        cam_from_world: &Isometry,
        p_world: [f64; 3],
    ) -> Result<[f64; 2], ProjectionReject> {
        let p = cam_from_world * nalgebra::Point3::from(p_world);
        self.project_local([p.x, p.y, p.z])
    }
}

/// Every model this crate implements, as one value (static dispatch in the hot loops).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Camera {
    /// No distortion.
    Pinhole(Pinhole),
    /// ROS `plumb_bob`: k1 k2 p1 p2 k3.
    PlumbBob(RadialTangential),
    /// ROS `rational_polynomial`: k1 k2 p1 p2 k3 k4 k5 k6.
    RationalPolynomial(RadialTangential),
    /// ROS `equidistant`: Kannala–Brandt k1 k2 k3 k4.
    Equidistant(Equidistant),
}

impl Camera {
    /// Image width, px.
    pub fn width(&self) -> u32 {
        self.intrinsics().width
    }

    /// Image height, px.
    pub fn height(&self) -> u32 {
        self.intrinsics().height
    }
}

impl CameraModel for Camera {
    fn intrinsics(&self) -> &Intrinsics {
        match self {
            Camera::Pinhole(m) => m.intrinsics(),
            Camera::PlumbBob(m) | Camera::RationalPolynomial(m) => m.intrinsics(),
            Camera::Equidistant(m) => m.intrinsics(),
        }
    }

    #[inline]
    fn project_local(&self, p_cam: [f64; 3]) -> Result<[f64; 2], ProjectionReject> {
        match self {
            Camera::Pinhole(m) => m.project_local(p_cam),
            Camera::PlumbBob(m) | Camera::RationalPolynomial(m) => m.project_local(p_cam),
            Camera::Equidistant(m) => m.project_local(p_cam),
        }
    }

    fn unproject(&self, pixel_uv: [f64; 2]) -> Result<[f64; 3], ProjectionReject> {
        match self {
            Camera::Pinhole(m) => m.unproject(pixel_uv),
            Camera::PlumbBob(m) | Camera::RationalPolynomial(m) => m.unproject(pixel_uv),
            Camera::Equidistant(m) => m.unproject(pixel_uv),
        }
    }
}

/// Build the camera model a ROS `CameraInfo` describes.
///
/// - `plumb_bob` needs 5 coefficients, `rational_polynomial` 8, `equidistant` 4 (ROS order);
///   an empty model name (or `pinhole`/`none`) with no or all-zero coefficients is a pinhole.
/// - A region of interest (`roi` with non-zero width and height) shifts the principal point and
///   sets the image size; binning divides focal lengths, principal point and size (as ROS
///   `image_geometry` does).
///
/// # Errors
/// [`ProjectError::InvalidFocalLength`], [`ProjectError::NonFiniteParameter`],
/// [`ProjectError::UnsupportedSkew`], [`ProjectError::MalformedIntrinsics`],
/// [`ProjectError::CoefficientCount`], [`ProjectError::UnsupportedModel`],
/// [`ProjectError::InvalidRoi`], [`ProjectError::EmptyImage`].
pub fn camera_from_info(info: &CameraInfo) -> Result<Camera> {
    let k = info.k;
    for (i, &v) in k.iter().enumerate() {
        if !v.is_finite() {
            return Err(ProjectError::NonFiniteParameter {
                name: format!("k[{i}]"),
                value: v,
            });
        }
    }
    if k[1] != 0.0 {
        return Err(ProjectError::UnsupportedSkew { skew: k[1] });
    }
    if k[3] != 0.0 || k[6] != 0.0 || k[7] != 0.0 || k[8] != 1.0 {
        return Err(ProjectError::MalformedIntrinsics { k });
    }
    for (i, &v) in info.d.iter().enumerate() {
        if !v.is_finite() {
            return Err(ProjectError::NonFiniteParameter {
                name: format!("d[{i}]"),
                value: v,
            });
        }
    }
    let [mut fx, mut fy, mut cx, mut cy] = info.fx_fy_cx_cy();
    let (mut width, mut height) = (info.width, info.height);
    let [rx, ry, rw, rh] = info.roi;
    if rw > 0 && rh > 0 {
        if u64::from(rx) + u64::from(rw) > u64::from(width)
            || u64::from(ry) + u64::from(rh) > u64::from(height)
        {
            return Err(ProjectError::InvalidRoi {
                roi: info.roi,
                width,
                height,
            });
        }
        cx -= f64::from(rx);
        cy -= f64::from(ry);
        width = rw;
        height = rh;
    }
    let bx = info.binning_x.max(1);
    let by = info.binning_y.max(1);
    if bx > 1 || by > 1 {
        // Plain division, as ROS `image_geometry::PinholeCameraModel` does.
        fx /= f64::from(bx);
        fy /= f64::from(by);
        cx /= f64::from(bx);
        cy /= f64::from(by);
        width /= bx;
        height /= by;
    }
    let intrinsics = Intrinsics::new(fx, fy, cx, cy, width, height)?;
    let d = &info.d;
    let need = |model: &str, expected: usize| -> Result<()> {
        if d.len() == expected {
            Ok(())
        } else {
            Err(ProjectError::CoefficientCount {
                model: model.to_owned(),
                expected,
                got: d.len(),
            })
        }
    };
    match &info.distortion_model {
        DistortionModel::PlumbBob => {
            need("plumb_bob", 5)?;
            Ok(Camera::PlumbBob(RadialTangential::plumb_bob(
                intrinsics,
                [d[0], d[1], d[2], d[3], d[4]],
            )))
        }
        DistortionModel::RationalPolynomial => {
            need("rational_polynomial", 8)?;
            Ok(Camera::RationalPolynomial(RadialTangential::rational(
                intrinsics,
                [d[0], d[1], d[2], d[3], d[4], d[5], d[6], d[7]],
            )))
        }
        DistortionModel::Equidistant => {
            need("equidistant", 4)?;
            Ok(Camera::Equidistant(Equidistant::new(
                intrinsics,
                [d[0], d[1], d[2], d[3]],
            )))
        }
        DistortionModel::Other(name) => {
            let n = name.trim().to_ascii_lowercase();
            if (n.is_empty() || n == "pinhole" || n == "none") && d.iter().all(|&c| c == 0.0) {
                Ok(Camera::Pinhole(Pinhole::new(intrinsics)))
            } else {
                Err(ProjectError::UnsupportedModel {
                    name: name.clone(),
                    coefficients: d.len(),
                })
            }
        }
    }
}

/// Check `pixel_uv` against the image and pass it on, for the models' `project_local`.
#[inline]
pub(crate) fn inside_image(
    intrinsics: &Intrinsics,
    uv: [f64; 2],
) -> Result<[f64; 2], ProjectionReject> {
    if !(uv[0].is_finite() && uv[1].is_finite()) {
        return Err(ProjectionReject::NonFinite);
    }
    if intrinsics.pixel_of(uv).is_some() {
        Ok(uv)
    } else {
        Err(ProjectionReject::OutsideImage)
    }
}

#[cfg(test)]
mod tests;
