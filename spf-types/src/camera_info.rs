use serde::{Deserialize, Serialize};

use crate::Stamp;

/// The distortion model named by `CameraInfo.distortion_model`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub enum DistortionModel {
    /// `plumb_bob`: radial-tangential k1 k2 p1 p2 k3 (OpenCV `projectPoints`).
    PlumbBob,
    /// `rational_polynomial`: k1 k2 p1 p2 k3 k4 k5 k6 (OpenCV with the rational flag).
    RationalPolynomial,
    /// `equidistant`: Kannala–Brandt k1 k2 k3 k4 (OpenCV `cv2.fisheye`).
    Equidistant,
    /// Any other name, kept verbatim (an empty name with no coefficients means pinhole).
    Other(String),
}

impl DistortionModel {
    /// Parse the ROS name (case-insensitive; `fisheye` and `kannala_brandt` alias `equidistant`).
    pub fn from_ros_name(name: &str) -> Self {
        match name.trim().to_ascii_lowercase().as_str() {
            "plumb_bob" | "radtan" => Self::PlumbBob,
            "rational_polynomial" => Self::RationalPolynomial,
            "equidistant" | "fisheye" | "kannala_brandt" => Self::Equidistant,
            _ => Self::Other(name.to_owned()),
        }
    }

    /// The ROS name written into `CameraInfo.distortion_model`.
    pub fn ros_name(&self) -> &str {
        match self {
            Self::PlumbBob => "plumb_bob",
            Self::RationalPolynomial => "rational_polynomial",
            Self::Equidistant => "equidistant",
            Self::Other(s) => s,
        }
    }
}

/// `sensor_msgs/CameraInfo`: image size, intrinsics and distortion of one camera.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraInfo {
    /// Stamp of the header.
    pub stamp: Stamp,
    /// Optical frame of the camera (x right, y down, z forward).
    pub frame_id: String,
    /// Image width, px.
    pub width: u32,
    /// Image height, px.
    pub height: u32,
    /// Distortion model.
    pub distortion_model: DistortionModel,
    /// Distortion coefficients (`D`), in the order of the model.
    pub d: Vec<f64>,
    /// Intrinsic matrix (`K`), row-major 3×3, px.
    pub k: [f64; 9],
    /// Rectification rotation (`R`), row-major 3×3.
    pub r: [f64; 9],
    /// Projection matrix (`P`), row-major 3×4, px.
    pub p: [f64; 12],
    /// Horizontal binning (0 or 1 = none).
    pub binning_x: u32,
    /// Vertical binning (0 or 1 = none).
    pub binning_y: u32,
    /// Region of interest: x offset, y offset, width, height (px) and `do_rectify`.
    pub roi: [u32; 4],
    /// `roi.do_rectify`.
    pub roi_do_rectify: bool,
}

impl CameraInfo {
    /// Whether `other` describes the same camera model: size, distortion model and
    /// coefficients, intrinsics, binning and ROI equal (stamp, frame id, `R` and `P` aside).
    pub fn same_camera(&self, other: &CameraInfo) -> bool {
        (
            self.width,
            self.height,
            &self.distortion_model,
            &self.d,
            self.k,
            self.binning_x,
            self.binning_y,
            self.roi,
        ) == (
            other.width,
            other.height,
            &other.distortion_model,
            &other.d,
            other.k,
            other.binning_x,
            other.binning_y,
            other.roi,
        )
    }

    /// A camera with intrinsics `[fx, fy, cx, cy]` (px), distortion `d` of `model`, no
    /// rectification (`R` = I), `P = [K | 0]`, no binning and no ROI.
    pub fn new(
        frame_id: impl Into<String>,
        width: u32,
        height: u32,
        distortion_model: DistortionModel,
        fx_fy_cx_cy: [f64; 4],
        d: Vec<f64>,
    ) -> Self {
        let [fx, fy, cx, cy] = fx_fy_cx_cy;
        CameraInfo {
            stamp: Stamp::default(),
            frame_id: frame_id.into(),
            width,
            height,
            distortion_model,
            d,
            k: [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
            binning_x: 0,
            binning_y: 0,
            roi: [0; 4],
            roi_do_rectify: false,
        }
    }

    /// Focal lengths and principal point (fx, fy, cx, cy), px, from `K`.
    pub fn fx_fy_cx_cy(&self) -> [f64; 4] {
        [self.k[0], self.k[4], self.k[2], self.k[5]]
    }
}
