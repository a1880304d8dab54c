//! The library behind the `spf` binary: the commands that tie several crates together
//! (`spf labels`), so that tests and `cargo xtask pipeline` can call them directly.

/// `spf.toml` sections.
pub mod config;
/// `spf eval`: the paper's tables for trained models.
pub mod eval;
/// `spf filter`: the online filter over a recording.
pub mod filter;
/// `spf labels`: recording → self-supervised labels → dataset.
pub mod labels;
/// `spf map`: elevation maps with the paper's baselines and their errors.
pub mod map;
/// A trained SPF U-Net as the online filter's network.
pub mod net_support;
/// PNG renderings with colour maps.
pub mod png;
/// `spf sim`: a simulation recorded like a real robot's MCAP, with ground truth.
pub mod record;
