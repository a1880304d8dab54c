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
    /// An input image of an online frame has the wrong size or channel count.
    #[error(
        "frame input `{name}` is {width}×{height}×{channels}, expected {expected_width}×{expected_height}×{expected_channels}"
    )]
    FrameMismatch {
        /// Which input (`rgb`, `net.range_m`, …).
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
        /// Expected channels.
        expected_channels: u32,
    },
    /// The network failed on a frame (the source is the network crate's own error).
    #[error("support network failed on the frame stamped {stamp_ns} ns: {source}")]
    Net {
        /// Stamp of the image, ns.
        stamp_ns: i64,
        /// The network's error.
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// A transform of an online frame has a non-finite entry.
    #[error("transform `{name}` is not finite (translation {translation:?})")]
    NonFiniteTransform {
        /// Which transform (`camera_from_cloud`, `output_from_camera`).
        name: &'static str,
        /// Its translation, m (the rotation may be the non-finite part).
        translation: [f64; 3],
    },
    /// Projection or back-projection failed as a whole.
    #[error(transparent)]
    Project(#[from] spf_project::ProjectError),
}

impl FuseError {
    /// Wrap a network crate's error for [`crate::SupportNet::infer`].
    pub fn net(
        stamp: spf_types::Stamp,
        source: impl Into<Box<dyn std::error::Error + Send + Sync>>,
    ) -> Self {
        FuseError::Net {
            stamp_ns: stamp.0,
            source: source.into(),
        }
    }
}

/// Result with [`FuseError`].
pub type Result<T, E = FuseError> = std::result::Result<T, E>;
