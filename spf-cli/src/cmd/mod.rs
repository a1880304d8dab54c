//! Subcommands.

/// `spf eval`.
pub mod eval;
/// `spf filter`.
pub mod filter;
/// `spf gp`.
pub mod gp;
/// `spf inspect`.
pub mod inspect;
/// `spf labels`.
pub mod labels;
/// `spf map`.
pub mod map;
/// `spf sim`.
pub mod sim;
/// `spf train`.
pub mod train;
