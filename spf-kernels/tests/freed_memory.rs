//! `spf_kernels::memory::keep_freed_memory` on a worker thread: two live 40 MiB buffers, freed
//! and allocated again, come back without page faults (no `harness`: the settings are made
//! before any other thread exists, as a binary makes them at start-up).
//!
//! Without the one-arena setting the worker's arena puts the second buffer into an extra heap
//! (an arena's heaps hold at most 64 MiB) and unmaps that heap when the buffer is freed, so the
//! second round faults every one of its 10 240 pages in again.

#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn main() {
    use std::hint::black_box;

    if std::env::var_os("SPF_KEEP_FREED_MEMORY").is_some_and(|v| v == "0") {
        eprintln!("SPF_KEEP_FREED_MEMORY=0: nothing to test");
        return;
    }
    assert!(spf_kernels::memory::keep_freed_memory(), "mallopt refused");
    /// Minor page faults of the calling thread so far.
    fn minor_faults() -> i64 {
        // Linux's RUSAGE_THREAD (not exported by the libc crate for glibc targets).
        const RUSAGE_THREAD: libc::c_int = 1;
        // SAFETY: getrusage writes the struct it is given; zeroed is a valid rusage.
        let mut u: libc::rusage = unsafe { std::mem::zeroed() };
        assert_eq!(unsafe { libc::getrusage(RUSAGE_THREAD, &mut u) }, 0);
        u.ru_minflt
    }
    const LEN: usize = 40 << 20;
    let faults = std::thread::spawn(|| {
        // Non-zero fill: every page is written (a zero fill could be served by calloc).
        let round = || {
            let a = black_box(vec![1u8; LEN]);
            let b = black_box(vec![2u8; LEN]);
            assert_eq!(a[LEN - 1] as usize + b[LEN / 2] as usize, 3);
        };
        round();
        let before = minor_faults();
        round();
        minor_faults() - before
    })
    .join()
    .expect("the worker panicked");
    let pages = (2 * LEN / 4096) as i64;
    // Bound: a tenth of one buffer's pages (faulting one buffer in again is 10 240).
    assert!(
        faults < pages / 20,
        "the second round faulted {faults} pages in again (of {pages})"
    );
    eprintln!("second round: {faults} minor faults for {pages} pages");
}

#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
fn main() {}
