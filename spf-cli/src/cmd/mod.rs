//! Subcommands.

/// `spf gp`.
pub mod gp;
/// `spf inspect`.
pub mod inspect;
/// `spf labels`.
pub mod labels;
/// `spf sim`.
pub mod sim;
