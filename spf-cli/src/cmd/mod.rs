//! Subcommands.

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
