//! Cross-crate integration tests of spf.
