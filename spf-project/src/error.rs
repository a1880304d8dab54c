/// Errors returned by `spf-project`: the whole call failed (bad intrinsics, a map without the
/// needed layer, an image that does not match the camera).
///
/// Per-point and per-pixel outcomes (a point behind the camera, a ray that misses the map) are not
/// errors: they are [`crate::ProjectionReject`] values or counts in a report.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ProjectError {
    /// A focal length is zero, negative or not finite.
    #[error("focal lengths must be finite and positive, got fx = {fx} px, fy = {fy} px")]
    InvalidFocalLength {
        /// `K[0]`, px.
        fx: f64,
        /// `K[4]`, px.
        fy: f64,
    },

    /// An intrinsic or distortion value is NaN or infinite.
    #[error("camera parameter `{name}` is not finite: {value}")]
    NonFiniteParameter {
        /// Which parameter (`cx`, `cy`, `d[2]`, …).
        name: String,
        /// Value supplied.
        value: f64,
    },

    /// The intrinsic matrix has a non-zero skew `K[1]`, which OpenCV's models do not support.
    #[error("intrinsic skew K[1] = {skew} is not supported (only 0)")]
    UnsupportedSkew {
        /// `K[1]`, px.
        skew: f64,
    },

    /// `K` is not of the form `[fx 0 cx; 0 fy cy; 0 0 1]`.
    #[error("intrinsic matrix bottom rows must be [0 fy cy; 0 0 1], got K = {k:?}")]
    MalformedIntrinsics {
        /// The 9 entries, row-major.
        k: [f64; 9],
    },

    /// The number of distortion coefficients does not fit the model.
    #[error("distortion model `{model}` needs {expected} coefficients, got {got}")]
    CoefficientCount {
        /// ROS model name.
        model: String,
        /// Number the model needs.
        expected: usize,
        /// Number supplied.
        got: usize,
    },

    /// A distortion model this crate does not implement.
    #[error("unsupported distortion model `{name}` with {coefficients} coefficients")]
    UnsupportedModel {
        /// Name as given in `CameraInfo`.
        name: String,
        /// Number of coefficients supplied.
        coefficients: usize,
    },

    /// The image has zero width or height (after ROI and binning).
    #[error("image size must be positive, got {width}×{height} px")]
    EmptyImage {
        /// Width, px.
        width: u32,
        /// Height, px.
        height: u32,
    },

    /// The region of interest does not fit inside the sensor.
    #[error("roi {roi:?} (x, y, w, h) does not fit the {width}×{height} px sensor")]
    InvalidRoi {
        /// x offset, y offset, width, height, px.
        roi: [u32; 4],
        /// Sensor width, px.
        width: u32,
        /// Sensor height, px.
        height: u32,
    },

    /// An image does not have the size or channel count the camera needs.
    #[error("image is {width}×{height}×{channels}, expected {expected_width}×{expected_height}×1")]
    ImageMismatch {
        /// Width of the image, px.
        width: u32,
        /// Height of the image, px.
        height: u32,
        /// Channels of the image.
        channels: u32,
        /// Camera width, px.
        expected_width: u32,
        /// Camera height, px.
        expected_height: u32,
    },

    /// The grid map lacks a layer the caller named.
    #[error("grid map has no layer `{name}` (layers: {available:?})")]
    MissingLayer {
        /// Layer asked for.
        name: String,
        /// Layers present.
        available: Vec<String>,
    },

    /// The grid map geometry is unusable (layer length, resolution, size).
    #[error("invalid grid map: {reason}")]
    InvalidGrid {
        /// What is wrong, with the numbers.
        reason: String,
    },

    /// A configuration value is outside its valid range.
    #[error("config `{name}` = {value} is invalid: expected {expected}")]
    InvalidConfig {
        /// Field name as written in the config file.
        name: &'static str,
        /// Value supplied.
        value: f64,
        /// Constraint, e.g. "> 0 m".
        expected: &'static str,
    },
}

/// `Result` with [`ProjectError`] as the default error type.
pub type Result<T, E = ProjectError> = std::result::Result<T, E>;
