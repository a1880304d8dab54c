//! O(N) sliding-window extrema used by both foothold detectors.

use std::collections::VecDeque;

/// Minimum and maximum of `values[s..s + width]` for every start `s` in `0..=len - width`
/// (van Herk / Gil-Werman: per-block prefix and suffix extrema, three passes, no branches on
/// the data). Empty when `width == 0` or `width > len`.
pub(crate) fn fixed_width_extrema(values: &[f64], width: usize) -> (Vec<f64>, Vec<f64>) {
    let n = values.len();
    if width == 0 || width > n {
        return (Vec::new(), Vec::new());
    }
    // prefix_*[i]: extremum from the start of i's block to i; suffix_*[i]: from i to block end.
    let mut prefix_min = vec![0.0; n];
    let mut prefix_max = vec![0.0; n];
    let mut suffix_min = vec![0.0; n];
    let mut suffix_max = vec![0.0; n];
    for block in (0..n).step_by(width) {
        let end = (block + width).min(n);
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for i in block..end {
            lo = lo.min(values[i]);
            hi = hi.max(values[i]);
            prefix_min[i] = lo;
            prefix_max[i] = hi;
        }
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for i in (block..end).rev() {
            lo = lo.min(values[i]);
            hi = hi.max(values[i]);
            suffix_min[i] = lo;
            suffix_max[i] = hi;
        }
    }
    let starts = n - width + 1;
    let mins = (0..starts)
        .map(|s| suffix_min[s].min(prefix_min[s + width - 1]))
        .collect();
    let maxs = (0..starts)
        .map(|s| suffix_max[s].max(prefix_max[s + width - 1]))
        .collect();
    (mins, maxs)
}

/// Running minimum and maximum over a window `[lo, hi]` of sample indices whose ends only move
/// forward (monotonic deques; amortised O(1) per push/pop).
#[derive(Debug, Default)]
pub(crate) struct MonotonicExtrema {
    /// Indices with decreasing values: front is the window maximum.
    max: VecDeque<usize>,
    /// Indices with increasing values: front is the window minimum.
    min: VecDeque<usize>,
}

impl MonotonicExtrema {
    /// Adds sample `i` (must be larger than every index pushed before).
    pub(crate) fn push(&mut self, values: &[f64], i: usize) {
        let v = values[i];
        while self.max.back().is_some_and(|&j| values[j] <= v) {
            self.max.pop_back();
        }
        self.max.push_back(i);
        while self.min.back().is_some_and(|&j| values[j] >= v) {
            self.min.pop_back();
        }
        self.min.push_back(i);
    }

    /// Drops samples with index `< lo`.
    pub(crate) fn advance_start(&mut self, lo: usize) {
        while self.max.front().is_some_and(|&j| j < lo) {
            self.max.pop_front();
        }
        while self.min.front().is_some_and(|&j| j < lo) {
            self.min.pop_front();
        }
    }

    /// `(min, max)` of the current window, `None` when it is empty.
    pub(crate) fn extrema(&self, values: &[f64]) -> Option<(f64, f64)> {
        Some((values[*self.min.front()?], values[*self.max.front()?]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fixed_width_matches_direct_scan() {
        let values: Vec<f64> = (0..97).map(|i| ((i * 37 % 23) as f64).sin()).collect();
        for width in [1, 2, 5, 40, 96, 97] {
            let (mins, maxs) = fixed_width_extrema(&values, width);
            assert_eq!(mins.len(), values.len() - width + 1);
            for s in 0..mins.len() {
                let w = &values[s..s + width];
                assert_eq!(mins[s], w.iter().copied().fold(f64::INFINITY, f64::min));
                assert_eq!(maxs[s], w.iter().copied().fold(f64::NEG_INFINITY, f64::max));
            }
        }
        assert!(fixed_width_extrema(&values, 98).0.is_empty());
    }

    #[test]
    fn monotonic_deques_track_a_moving_window() {
        let values: Vec<f64> = (0..60).map(|i| ((i * 13 % 17) as f64) - 8.0).collect();
        let mut ext = MonotonicExtrema::default();
        let (mut lo, mut hi) = (0, 0);
        ext.push(&values, 0);
        for step in 0..100 {
            // Grow by 0–2, shrink by 0–1, deterministically.
            for _ in 0..(step % 3) {
                if hi + 1 < values.len() {
                    hi += 1;
                    ext.push(&values, hi);
                }
            }
            if step % 2 == 1 && lo < hi {
                lo += 1;
                ext.advance_start(lo);
            }
            let w = &values[lo..=hi];
            let expected = (
                w.iter().copied().fold(f64::INFINITY, f64::min),
                w.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            );
            assert_eq!(ext.extrema(&values), Some(expected));
        }
    }
}
