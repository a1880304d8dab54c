//! Splitting one foot's scan into runs of samples that rayon scans in parallel.
//!
//! Both detectors are streaming scans whose state at a sample (window pointers, the current
//! reference) can be rebuilt from the trajectory alone, so a run starts from a freshly built
//! state at its first sample, and the runs' outputs are concatenated in order. The reference
//! mode's output is then the serial loop's, element for element. The paper rule sums its windows
//! from a prefix sum per run; the runs are fixed by the trajectory (not by the thread count), so
//! the output is the same on any machine, and the tests check it against brute force.

use std::ops::Range;

use rayon::prelude::*;

use crate::Result;

/// Samples per run (≈ 80 s at 400 Hz), rounded up to the caller's alignment: each run amortises
/// its rebuilt state (a binary search and one window sum) over many samples, and a 10-minute
/// recording still splits into 7–8 runs. Runs do not depend on the thread count.
const RUN: usize = 1 << 15;

/// Runs of `0..n`, each starting at a multiple of `align` (where the caller's scan can rebuild
/// its state exactly); one run (the serial scan) below two runs' worth of samples.
pub(crate) fn runs(n: usize, align: usize) -> Vec<Range<usize>> {
    let align = align.max(1);
    let len = RUN.div_ceil(align) * align;
    if n < 2 * len {
        return std::iter::once(0..n).collect(); // one run: the serial scan
    }
    (0..n).step_by(len).map(|a| a..(a + len).min(n)).collect()
}

/// Scans `runs` with `scan(run, out)` — in parallel when there are several — and appends their
/// outputs to `out` (cleared first) in run order.
///
/// # Errors
/// The first error of any run.
pub(crate) fn scan_runs<T: Send>(
    runs: &[Range<usize>],
    out: &mut Vec<T>,
    scan: impl Fn(Range<usize>, &mut Vec<T>) -> Result<()> + Sync,
) -> Result<()> {
    out.clear();
    match runs {
        [] => Ok(()),
        [only] => scan(only.clone(), out),
        _ => {
            let parts = runs
                .par_iter()
                .map(|run| {
                    // Most samples of a stance-heavy run are footholds: one allocation.
                    let mut part = Vec::with_capacity(run.len());
                    scan(run.clone(), &mut part).map(|()| part)
                })
                .collect::<Result<Vec<Vec<T>>>>()?;
            out.reserve(parts.iter().map(Vec::len).sum());
            for part in parts {
                out.extend(part);
            }
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn runs_cover_every_sample_once_at_aligned_starts() {
        for (n, align) in [
            (0, 1),
            (10, 4096),
            (RUN * 2 - 1, 4096),
            (1_000_003, 4096),
            (987_654, 500),
        ] {
            let r = runs(n, align);
            assert_eq!(r.first().map_or(0, |r| r.start), 0);
            assert_eq!(r.last().map_or(0, |r| r.end), n);
            for w in r.windows(2) {
                assert_eq!(w[0].end, w[1].start);
            }
            assert!(
                r.iter()
                    .all(|r| r.start % align == 0 && !r.is_empty() || n == 0)
            );
        }
        assert_eq!(runs(RUN, 1).len(), 1);
        assert!(runs(1_000_003, 4096).len() >= 2);
    }
}
