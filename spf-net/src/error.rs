/// Errors of `spf-net`.
#[derive(Debug, thiserror::Error, PartialEq)]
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
}

/// Result with [`NetError`].
pub type Result<T, E = NetError> = std::result::Result<T, E>;
