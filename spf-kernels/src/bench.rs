//! What the spf benchmarks share (`cargo bench -p spf-kernels --bench kernels`, `cargo bench -p
//! spf-net --bench model`, run by `cargo xtask bench kernels`): which timings a run takes, and a
//! serving mode that keeps one process alive for many timings.
//!
//! A bench names each timing; [`wanted`] says whether a name is selected. Run once, the filter
//! is the first command-line argument that is not a flag (a substring of the names; none: all).
//! With `--serve` ([`run`]) the bench reads filters from standard input, one per line, runs the
//! timings each selects and then prints `{"end": true}`: the driver times an op on both sides
//! (spf and its PyTorch peer) back to back, many times, without a process start per timing.

use std::io::{BufRead, Write};
use std::sync::Mutex;

/// The filter of the request being served (`None` outside [`run`]'s serving loop).
static SERVED: Mutex<Option<String>> = Mutex::new(None);

/// Whether the timing `name` is selected (see the module docs).
pub fn wanted(name: &str) -> bool {
    if let Some(f) = SERVED.lock().unwrap_or_else(|e| e.into_inner()).as_deref() {
        return name.contains(f);
    }
    std::env::args()
        .skip(1)
        .find(|a| !a.starts_with("--"))
        .is_none_or(|f| name.contains(&f))
}

/// Run `body` once, or with `--serve` among the arguments once per line of standard input with
/// that line as the filter (an empty line selects every timing), each followed by the line
/// `{"end": true}` on standard output. Ends at the end of the input.
pub fn run<E: From<std::io::Error>>(mut body: impl FnMut() -> Result<(), E>) -> Result<(), E> {
    if !std::env::args().any(|a| a == "--serve") {
        return body();
    }
    for line in std::io::stdin().lock().lines() {
        let filter = line?.trim().to_owned();
        *SERVED.lock().unwrap_or_else(|e| e.into_inner()) = Some(filter);
        body()?;
        let mut out = std::io::stdout().lock();
        writeln!(out, r#"{{"end": true}}"#)?;
        out.flush()?;
    }
    Ok(())
}
