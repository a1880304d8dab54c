use std::path::PathBuf;

/// Errors of `spf-map`.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum MapError {
    /// A configuration value is out of range.
    #[error("map config: `{name}` = {value}: {reason}")]
    InvalidConfig {
        /// Field.
        name: &'static str,
        /// Value.
        value: f64,
        /// Why it is invalid.
        reason: &'static str,
    },
    /// A pose, position or transform argument is not finite.
    #[error("`{name}` is not finite: {value:?}")]
    NonFinite {
        /// Argument.
        name: &'static str,
        /// Its components.
        value: Vec<f64>,
    },
    /// An update's stamp lies before the previous update's.
    #[error("update stamp {stamp_ns} ns is before the previous update at {previous_ns} ns")]
    StampNotMonotonic {
        /// The new stamp, ns.
        stamp_ns: i64,
        /// The previous stamp, ns.
        previous_ns: i64,
    },
    /// A cloud has more points than the per-point indices can address.
    #[error("cloud has {points} points, at most {max} are supported")]
    TooManyPoints {
        /// Points in the cloud.
        points: usize,
        /// The limit.
        max: usize,
    },
    /// A grid map lacks a layer.
    #[error("grid map has no layer `{name}` (layers: {available:?})")]
    MissingLayer {
        /// The layer asked for.
        name: String,
        /// The layers it has.
        available: Vec<String>,
    },
    /// A buffer's length does not match `rows * cols`.
    #[error("`{name}` has {len} values, expected {rows}×{cols} = {}", rows * cols)]
    SizeMismatch {
        /// Which buffer.
        name: &'static str,
        /// Its length.
        len: usize,
        /// Expected rows.
        rows: usize,
        /// Expected columns.
        cols: usize,
    },
    /// A grid is too small for an operation.
    #[error("grid of {rows}×{cols} cells is too small: {reason}")]
    GridTooSmall {
        /// Rows.
        rows: usize,
        /// Columns.
        cols: usize,
        /// Why.
        reason: &'static str,
    },
    /// A weights file is malformed (missing tensor, wrong shape or dtype).
    #[error("traversability weights: {0}")]
    Weights(String),
    /// Reading or writing a file failed.
    #[error("i/o on {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// Encoding a PNG failed.
    #[error("png encoding of {path}: {source}")]
    Image {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: image::ImageError,
    },
}

/// Result with [`MapError`].
pub type Result<T, E = MapError> = std::result::Result<T, E>;

/// `Err(InvalidConfig)` unless `ok`.
pub(crate) fn check(ok: bool, name: &'static str, value: f64, reason: &'static str) -> Result<()> {
    if ok {
        Ok(())
    } else {
        Err(MapError::InvalidConfig {
            name,
            value,
            reason,
        })
    }
}
