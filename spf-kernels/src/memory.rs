//! Process-wide allocator settings for tensor workloads.
//!
//! Every candle op allocates its output as a fresh `Vec`, and a training step frees and
//! re-allocates the same few dozen buffers of 1–50 MB each step. glibc's malloc serves blocks
//! above its mmap threshold (at most 32 MB) with `mmap` and returns them with `munmap`, and it
//! trims the top of the heap once more than twice that threshold is free. Either way the next
//! step's buffer is new memory: the kernel zeroes it and maps it one 4 KiB page fault at a time.
//! Profiled (`perf record -e cpu-clock`) on a 3×3 16→16 convolution at 352×704, page faults,
//! zeroing and unmapping were a third of the samples, more than half the microkernel's share.
//! [`keep_freed_memory`] turns both off, so freed buffers are reused from the heap.
//!
//! Threads other than the first allocate from arenas of their own, and those grow by extra
//! heaps of at most 64 MiB that glibc unmaps as soon as one is empty, whatever the trim
//! threshold: a training step run on a worker thread (as `spf train` runs its steps) then maps,
//! faults in and unmaps its large buffers every step all the same. Profiled on the `cpu` SPF
//! model's training step at batch 4 (`cargo bench -p spf-net --bench model`, 2026-12-24, AMD
//! EPYC, 2 threads): about 40 heaps created and unmapped per step, 12 000 page faults per step
//! and a quarter of the time in the kernel; the step took 153–195 ms, and 153–155 ms with one
//! arena. So [`keep_freed_memory`] also limits malloc to the one (main) arena.

/// Whether [`keep_freed_memory`] is skipped: `SPF_KEEP_FREED_MEMORY=0` (for comparisons against
/// the allocator's defaults).
fn disabled() -> bool {
    std::env::var_os("SPF_KEEP_FREED_MEMORY").is_some_and(|v| v == "0")
}

/// Make freed memory stay in the process for reuse: glibc's malloc no longer serves large blocks
/// with `mmap` (`M_MMAP_MAX` = 0, so they come from the heap), no longer trims the heap
/// (`M_TRIM_THRESHOLD` at its maximum) and serves every thread from the main arena
/// (`M_ARENA_MAX` = 1: the per-thread arenas unmap their empty extra heaps regardless of the
/// trim threshold; see the module docs). The process's resident memory then stays at its peak
/// rather than following each step's allocations up and down.
///
/// Call it once, early, in a binary that trains or runs the network (the `spf` binary and the
/// benchmarks do), before it starts threads: a thread that has already allocated keeps the
/// arena it has. It affects the whole process. Returns whether the settings were applied:
/// `false` on platforms other than Linux with glibc (there it does nothing), when
/// `SPF_KEEP_FREED_MEMORY=0` is set, or when glibc refuses a setting.
pub fn keep_freed_memory() -> bool {
    if disabled() {
        return false;
    }
    apply()
}

#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn apply() -> bool {
    // SAFETY: mallopt only changes malloc's parameters; it is thread-safe (it takes the arena
    // locks) and these two are documented to take any non-negative value.
    unsafe {
        let mmap = libc::mallopt(libc::M_MMAP_MAX, 0);
        let trim = libc::mallopt(libc::M_TRIM_THRESHOLD, libc::c_int::MAX);
        let arenas = libc::mallopt(libc::M_ARENA_MAX, 1);
        mmap == 1 && trim == 1 && arenas == 1
    }
}

#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
fn apply() -> bool {
    false
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settings_apply_on_glibc_and_large_buffers_still_allocate() {
        let applied = keep_freed_memory();
        assert_eq!(
            applied,
            cfg!(all(target_os = "linux", target_env = "gnu")) && !disabled()
        );
        // With mmap off, blocks above the old 32 MB ceiling come from the heap: they must still
        // allocate, be writable and be freed.
        for len in [1usize << 10, 40 << 20, 80 << 20] {
            let mut v = vec![0u8; len];
            v[len - 1] = 1;
            assert_eq!(v.iter().map(|&b| b as usize).sum::<usize>(), 1);
        }
    }
}
