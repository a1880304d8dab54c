use std::path::PathBuf;

/// Errors returned by `spf-sim`.
///
/// Per-ray outcomes (a pixel that sees only sky, a LiDAR beam without return) are not errors: they
/// come back as `None`, NaN or a documented fill value.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SimError {
    /// A world description could not be parsed as TOML.
    #[error("cannot parse world description `{name}`: {message}")]
    WorldParse {
        /// Preset name or file path of the description.
        name: String,
        /// Parser message.
        message: String,
    },

    /// No built-in world has this name.
    #[error("unknown world preset `{name}` (known: {known})")]
    UnknownPreset {
        /// Name asked for.
        name: String,
        /// Comma-separated list of the built-in presets.
        known: String,
    },

    /// A parameter is outside its valid range.
    #[error("parameter `{name}` = {value} is invalid: expected {expected}")]
    InvalidParameter {
        /// Field name as written in the TOML file or config struct.
        name: &'static str,
        /// Value supplied.
        value: f64,
        /// Human-readable constraint, e.g. "> 0 m".
        expected: &'static str,
    },

    /// A query region lies (partly) outside the world or is empty.
    #[error("region x [{x0:.2}, {x1:.2}] m, y [{y0:.2}, {y1:.2}] m is empty or outside the world")]
    BadRegion {
        /// Smallest x, metres.
        x0: f64,
        /// Largest x, metres.
        x1: f64,
        /// Smallest y, metres.
        y0: f64,
        /// Largest y, metres.
        y1: f64,
    },

    /// The robot path could not be laid out clear of the world's rigid obstacles and borders.
    #[error("robot path does not fit the world: {reason}")]
    PathDoesNotFit {
        /// What went wrong.
        reason: String,
    },

    /// Reading or writing a file failed.
    #[error("cannot access {}: {source}", path.display())]
    Io {
        /// File involved.
        path: PathBuf,
        /// Underlying I/O error.
        #[source]
        source: std::io::Error,
    },

    /// Encoding a preview image failed.
    #[error("cannot write image {}: {message}", path.display())]
    Image {
        /// File involved.
        path: PathBuf,
        /// Encoder message.
        message: String,
    },
}

/// `Result` with [`SimError`] as the default error type.
pub type Result<T, E = SimError> = std::result::Result<T, E>;

/// Check `lo <= value <= hi` (and finite) or return [`SimError::InvalidParameter`].
pub(crate) fn check_range(
    name: &'static str,
    value: f64,
    lo: f64,
    hi: f64,
    expected: &'static str,
) -> Result<()> {
    if value.is_finite() && value >= lo && value <= hi {
        Ok(())
    } else {
        Err(SimError::InvalidParameter {
            name,
            value,
            expected,
        })
    }
}

/// Check `value > 0` (and finite) or return [`SimError::InvalidParameter`].
pub(crate) fn check_positive(name: &'static str, value: f64) -> Result<()> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(SimError::InvalidParameter {
            name,
            value,
            expected: "> 0",
        })
    }
}
