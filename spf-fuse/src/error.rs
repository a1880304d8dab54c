/// Errors of `spf-fuse`.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FuseError {
    /// Two images that must share a size do not.
    #[error(
        "image `{name}` is {width}×{height}×{channels}, expected {expected_width}×{expected_height}×1"
    )]
    SizeMismatch {
        /// Which input.
        name: &'static str,
        /// Its width, px.
        width: u32,
        /// Its height, px.
        height: u32,
        /// Its channels.
        channels: u32,
        /// Expected width, px.
        expected_width: u32,
        /// Expected height, px.
        expected_height: u32,
    },
    /// A configuration value is out of range.
    #[error("fuse config: `{name}` = {value}: {reason}")]
    InvalidConfig {
        /// Field.
        name: &'static str,
        /// Value.
        value: f64,
        /// Why it is invalid.
        reason: &'static str,
    },
    /// Projection or back-projection failed as a whole.
    #[error(transparent)]
    Project(#[from] spf_project::ProjectError),
}

/// Result with [`FuseError`].
pub type Result<T, E = FuseError> = std::result::Result<T, E>;
