//! `candle_pool_parks_early` sets candle's spin limit unless the environment has one. Alone in
//! its test binary: it changes the process's environment.

use spf_kernels::threads::{SPIN_LIMIT, candle_pool_parks_early};

const VAR: &str = "CANDLE_BARRIER_POOL_SPIN_LIMIT";

#[test]
fn sets_the_spin_limit_unless_the_user_did() {
    // SAFETY: the only test of this binary; no other thread reads the environment.
    unsafe { std::env::remove_var(VAR) };
    assert!(candle_pool_parks_early());
    assert_eq!(std::env::var(VAR).unwrap(), SPIN_LIMIT.to_string());
    unsafe { std::env::set_var(VAR, "7") };
    assert!(!candle_pool_parks_early());
    assert_eq!(std::env::var(VAR).unwrap(), "7");
}
