//! The crate's error type.

use std::path::PathBuf;

/// Errors returned by `spf-gp`.
///
/// Per-item outcomes are not errors: a tile whose covariance cannot be factorised is skipped and
/// counted in [`crate::TileStats`], a cell nobody predicts is NaN in the map.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum GpError {
    /// Training inputs and targets have different lengths.
    #[error("got {inputs} training inputs but {targets} targets")]
    LengthMismatch {
        /// Number of `(x, y)` inputs.
        inputs: usize,
        /// Number of height targets.
        targets: usize,
    },

    /// Fewer training points than the call needs.
    #[error("need at least {min} training points, got {got}")]
    TooFewPoints {
        /// Minimum accepted.
        min: usize,
        /// Number supplied.
        got: usize,
    },

    /// An input coordinate or height is NaN or infinite.
    #[error("non-finite value {value} in {what} at index {index}")]
    NonFinite {
        /// Which input (e.g. "foothold", "training input", "query").
        what: &'static str,
        /// Index of the first offending item.
        index: usize,
        /// The offending value.
        value: f64,
    },

    /// A configuration value is outside its valid range.
    #[error("parameter `{name}` = {value} is invalid: expected {expected}")]
    InvalidParameter {
        /// Field name as written in the config file.
        name: &'static str,
        /// Value supplied.
        value: f64,
        /// Human-readable constraint, e.g. "> 0 m".
        expected: &'static str,
    },

    /// `K + σₙ² I` stayed non-positive-definite after the largest allowed jitter.
    #[error("covariance matrix ({n}x{n}) is not positive definite even with jitter {jitter:e}")]
    NotPositiveDefinite {
        /// Matrix size (number of training points).
        n: usize,
        /// Largest diagonal jitter tried, m².
        jitter: f64,
    },

    /// Hyper-parameter optimisation failed (the optimiser reported an error or a non-finite
    /// likelihood).
    #[error("hyper-parameter optimisation failed after {iterations} iterations: {reason}")]
    OptimisationFailed {
        /// Iterations performed.
        iterations: u64,
        /// What went wrong.
        reason: String,
    },

    /// The surface was asked for with no footholds.
    #[error("no footholds given ({what})")]
    NoFootholds {
        /// Context, e.g. "support surface" or "local maps".
        what: &'static str,
    },

    /// The map would be larger than the configured cell limit.
    #[error("map of {rows}x{cols} cells exceeds the limit of {max_cells} cells")]
    MapTooLarge {
        /// Rows (cells along y).
        rows: usize,
        /// Columns (cells along x).
        cols: usize,
        /// Configured limit.
        max_cells: usize,
    },

    /// A CSV file lacks a required column.
    #[error("{}: missing column `{column}` (header: {header:?})", path.display())]
    CsvMissingColumn {
        /// File involved.
        path: PathBuf,
        /// Column that was looked for.
        column: &'static str,
        /// The header line as read.
        header: String,
    },

    /// A CSV field is not a finite number, or a row has too few fields.
    #[error("{}:{line}: {reason}", path.display())]
    CsvBadField {
        /// File involved.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong with the field, with the text found.
        reason: String,
    },

    /// Reading or writing a file failed.
    #[error("cannot access {}", path.display())]
    Io {
        /// File involved.
        path: PathBuf,
        /// Underlying I/O error.
        #[source]
        source: std::io::Error,
    },
}

/// `Result` with [`GpError`] as the default error type.
pub type Result<T, E = GpError> = std::result::Result<T, E>;

/// `Err(InvalidParameter)` unless `value` is finite and `> 0`.
pub(crate) fn check_positive(name: &'static str, value: f64, expected: &'static str) -> Result<()> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(GpError::InvalidParameter {
            name,
            value,
            expected,
        })
    }
}

/// `Err(InvalidParameter)` unless `value` is finite and `>= 0`.
pub(crate) fn check_non_negative(
    name: &'static str,
    value: f64,
    expected: &'static str,
) -> Result<()> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(GpError::InvalidParameter {
            name,
            value,
            expected,
        })
    }
}
