//! The crate's error type.

/// Errors of `spf-kernels`: bad shapes, dtypes or geometry handed to a kernel.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum KernelError {
    /// A tensor has the wrong rank or a dimension that does not fit the operation.
    #[error("{op}: {what} has shape {got:?}, expected {expected}")]
    Shape {
        /// The operation.
        op: &'static str,
        /// Which operand.
        what: &'static str,
        /// Its shape.
        got: Vec<usize>,
        /// What was expected, in words.
        expected: String,
    },
    /// The operands do not share one dtype, or the dtype is not supported (f32, f64).
    #[error("{op}: unsupported dtype combination {got}")]
    DType {
        /// The operation.
        op: &'static str,
        /// The dtypes seen.
        got: String,
    },
    /// A geometry parameter (stride, dilation, groups, output size, window) is out of range.
    #[error("{op}: bad parameter `{param}`: {reason}")]
    Param {
        /// The operation.
        op: &'static str,
        /// The parameter.
        param: &'static str,
        /// Why it is rejected.
        reason: String,
    },
    /// The tensors live on a device these CPU kernels do not serve.
    #[error("{op}: tensors on {device}, the kernels run on the CPU only")]
    Device {
        /// The operation.
        op: &'static str,
        /// The device seen.
        device: String,
    },
    /// A candle operation around the kernel failed.
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
}

impl From<KernelError> for candle_core::Error {
    fn from(e: KernelError) -> Self {
        match e {
            KernelError::Candle(e) => e,
            other => candle_core::Error::wrap(other),
        }
    }
}

/// Result with [`KernelError`].
pub type Result<T, E = KernelError> = std::result::Result<T, E>;
