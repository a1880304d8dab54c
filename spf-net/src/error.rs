use std::path::PathBuf;

/// Errors of `spf-net`.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum NetError {
    /// Inputs that must be the same length are not.
    #[error("`{name}` has {got} values, expected {expected}")]
    LengthMismatch {
        /// Which input.
        name: &'static str,
        /// Its length.
        got: usize,
        /// The expected length.
        expected: usize,
    },
    /// A tensor operation failed (shape mismatch, device, …).
    #[error("tensor operation failed in {context}: {source}")]
    Candle {
        /// What was being computed.
        context: String,
        /// candle's error.
        #[source]
        source: candle_core::Error,
    },
    /// A configuration value is out of range.
    #[error("bad configuration `{field}`: {reason}")]
    BadConfig {
        /// The field.
        field: String,
        /// Why it is rejected.
        reason: String,
    },
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    File {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// A checkpoint or weight file is missing a tensor or holds the wrong shape.
    #[error("{path}: {reason}")]
    BadCheckpoint {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A dataset could not be read.
    #[error(transparent)]
    Dataset(#[from] spf_dataset::DatasetError),
    /// The requested device is not available in this build.
    #[error("device `{0}` is not available: {1}")]
    Device(String, String),
}

/// Attach a context to candle results: `x.conv2d(..).ctx("decoder stage 2")?`.
pub(crate) trait CandleContext<T> {
    fn ctx(self, context: &str) -> Result<T>;
}

impl<T> CandleContext<T> for std::result::Result<T, candle_core::Error> {
    fn ctx(self, context: &str) -> Result<T> {
        self.map_err(|source| NetError::Candle {
            context: context.to_owned(),
            source,
        })
    }
}

/// Result with [`NetError`].
pub type Result<T, E = NetError> = std::result::Result<T, E>;
