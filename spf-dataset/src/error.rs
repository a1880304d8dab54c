use std::path::PathBuf;

/// Errors of `spf-dataset`.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DatasetError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    File {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// A sample file is not valid safetensors or lacks what a sample needs.
    #[error("{path}: {reason}")]
    BadSample {
        /// The file.
        path: PathBuf,
        /// What is wrong, naming the tensor or metadata key.
        reason: String,
    },
    /// The manifest is not valid.
    #[error("{path}: manifest: {reason}")]
    BadManifest {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A sample's images disagree in size.
    #[error(
        "sample at {stamp_ns} ns: `{name}` is {got:?}, expected {expected:?} (width, height, channels)"
    )]
    Inconsistent {
        /// Stamp of the sample.
        stamp_ns: i64,
        /// The tensor.
        name: &'static str,
        /// Its size.
        got: (u32, u32, u32),
        /// The size of `rgb` (with the tensor's channel count).
        expected: (u32, u32, u32),
    },
}

/// Result with [`DatasetError`].
pub type Result<T, E = DatasetError> = std::result::Result<T, E>;
