//! How candle's own CPU thread pool shares the cores with the spf kernels.
//!
//! candle 0.11 runs its large element-wise ops (the `add` of every gradient sum in backprop,
//! the optimiser's updates, broadcasts) on a pool of its own, `candle-bp-*` threads, one fewer
//! than the cores. After each op its workers spin for `CANDLE_BARRIER_POOL_SPIN_LIMIT` rounds
//! (default 25 000 `pause`s, about half a millisecond) before they park. The spf kernels run on
//! rayon's pool, usually right after such an op, so on a machine with few cores the spinning
//! worker takes a core from them: profiled on a `cpu` model training step on 2 cores, the
//! spinning loop was 14 % of all samples. [`candle_pool_parks_early`] makes the workers park
//! after a few rounds; waking one costs a few microseconds per op of ≥ 64 k elements.

/// The spin limit set by [`candle_pool_parks_early`].
pub const SPIN_LIMIT: u32 = 64;

/// The environment variable candle reads (once, when its pool starts).
const VAR: &str = "CANDLE_BARRIER_POOL_SPIN_LIMIT";

/// Set `CANDLE_BARRIER_POOL_SPIN_LIMIT` to [`SPIN_LIMIT`] unless the environment sets it already
/// (a user's value wins). Returns whether it was set here.
///
/// Call it at the very start of `main`, before any thread is started and before the first
/// candle op (candle reads the variable when its pool starts, and changing the environment
/// while another thread reads it is undefined behaviour in C's `getenv`). The `spf` binary and
/// the benchmarks do.
pub fn candle_pool_parks_early() -> bool {
    if std::env::var_os(VAR).is_some() {
        return false;
    }
    // SAFETY: the documented contract: called at start-up, before other threads exist.
    unsafe { std::env::set_var(VAR, SPIN_LIMIT.to_string()) };
    true
}
