//! O(N) sliding-window extrema used by both foothold detectors, with O(window) scratch memory.

/// Minimum and maximum of every fixed-width window `values[s .. s + width]`, `s` in
/// `0..=last_start`, produced in chunks of up to `width` consecutive starts (van Herk /
/// Gil-Werman: suffix extrema of one block of `width` samples combined with running prefix
/// extrema of the next; three comparisons per sample, no data-dependent branches, `4·width`
/// floats of scratch).
#[derive(Debug)]
pub(crate) struct FixedWindowExtrema<'a> {
    points: &'a [[f64; 3]],
    width: usize,
    last_start: usize,
    block: usize,
    suffix_min: Vec<f64>,
    suffix_max: Vec<f64>,
    mins: Vec<f64>,
    maxs: Vec<f64>,
}

impl<'a> FixedWindowExtrema<'a> {
    /// Windows over the z coordinates of `points` starting at `first ..= last_start` (none when
    /// `first > last_start`). Requires `width ≥ 1` and `last_start + width ≤ points.len()`.
    pub(crate) fn over_z(
        points: &'a [[f64; 3]],
        width: usize,
        first: usize,
        last_start: usize,
    ) -> Self {
        debug_assert!(width >= 1 && last_start + width <= points.len());
        Self {
            points,
            width,
            last_start,
            block: first,
            suffix_min: vec![0.0; width],
            suffix_max: vec![0.0; width],
            mins: vec![0.0; width],
            maxs: vec![0.0; width],
        }
    }

    /// The next chunk: `(first start s, mins, maxs)` with `mins[j]`, `maxs[j]` the extrema of the
    /// window starting at `s + j`; `None` after `last_start`.
    pub(crate) fn next_chunk(&mut self) -> Option<(usize, &[f64], &[f64])> {
        let (block, width) = (self.block, self.width);
        if block > self.last_start {
            return None;
        }
        let z = |i: usize| self.points[i][2];
        // Suffix extrema of [block, block + width): every index is < last_start + width.
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for j in (0..width).rev() {
            let v = z(block + j);
            lo = min(lo, v);
            hi = max(hi, v);
            self.suffix_min[j] = lo;
            self.suffix_max[j] = hi;
        }
        // Window block + j = suffix[j] ∪ the next block's first j samples.
        let count = width.min(self.last_start - block + 1);
        self.mins[0] = self.suffix_min[0];
        self.maxs[0] = self.suffix_max[0];
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for j in 1..count {
            let v = z(block + width + j - 1);
            lo = min(lo, v);
            hi = max(hi, v);
            self.mins[j] = min(self.suffix_min[j], lo);
            self.maxs[j] = max(self.suffix_max[j], hi);
        }
        self.block += width;
        Some((block, &self.mins[..count], &self.maxs[..count]))
    }
}

/// numpy's pairwise sum of a plain slice (tests and the reference brute force).
#[cfg(test)]
pub(crate) fn numpy_pairwise_sum(values: &[f64]) -> f64 {
    let points: Vec<[f64; 3]> = values.iter().map(|&v| [0.0, 0.0, v]).collect();
    pairwise_sum_z(&points)
}

/// numpy's `pairwise_sum` for float64 (`numpy/_core/src/umath/loops_utils.h.src`): blocks of
/// ≤ 128 summed with 8 interleaved accumulators, longer runs split in two at a multiple of 8.
/// `np.mean(x)` of a float64 array is exactly `(0.0 + pairwise_sum(x)) / len` (checked against
/// numpy 2.4 by the fixture `tests/fixtures/numpy_mean.txt`), so the reference mode's
/// big-window mean matches the authors' `np.mean` bit for bit. It is also faster and more accurate than a sequential sum.
///
/// Sums the z coordinates of `points` in place (no copy of the strided column).
fn pairwise_sum_z(points: &[[f64; 3]]) -> f64 {
    let n = points.len();
    if n < 8 {
        let mut res = 0.0;
        for p in points {
            res += p[2];
        }
        res
    } else if n <= 128 {
        let mut r = [0.0; 8];
        for (slot, p) in r.iter_mut().zip(&points[..8]) {
            *slot = p[2];
        }
        let full = n - n % 8;
        for chunk in points[8..full].chunks_exact(8) {
            for (slot, p) in r.iter_mut().zip(chunk) {
                *slot += p[2];
            }
        }
        let mut res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for p in &points[full..] {
            res += p[2];
        }
        res
    } else {
        let mut n2 = n / 2;
        n2 -= n2 % 8;
        pairwise_sum_z(&points[..n2]) + pairwise_sum_z(&points[n2..])
    }
}

/// `np.mean` of the z coordinates of `points` (see [`pairwise_sum_z`]).
pub(crate) fn numpy_mean_z(points: &[[f64; 3]]) -> f64 {
    (0.0 + pairwise_sum_z(points)) / points.len() as f64
}

pub(crate) use spf_types::float::{max, min};

/// Running minimum and maximum over a window of consecutive samples `[start, end)` whose ends
/// only move forward: the two-stack queue (a dynamic van Herk / Gil-Werman). New samples go on a
/// back stack with running extrema; when the front runs empty, the back stack is flipped onto it
/// as suffix extrema in one branch-free pass. Each sample is pushed, flipped and popped once:
/// amortised O(1), and — unlike monotonic deques — no branches that depend on the data, which
/// matters on noisy foot heights.
#[derive(Debug, Default)]
pub(crate) struct SlidingExtrema {
    /// Index of the oldest sample in the window.
    start: usize,
    /// One past the newest sample.
    end: usize,
    /// Values pushed since the last flip, oldest first.
    back: Vec<f64>,
    back_min: f64,
    back_max: f64,
    /// `(min, max)` of each front sample and everything newer in the front, newest first
    /// (so the oldest sample, the next to leave, is at the end).
    front: Vec<(f64, f64)>,
}

impl SlidingExtrema {
    /// An empty window whose first sample will be `i`.
    pub(crate) fn starting_at(i: usize) -> Self {
        Self {
            start: i,
            end: i,
            ..Self::default()
        }
    }

    /// One past the newest sample.
    #[inline]
    pub(crate) fn end(&self) -> usize {
        self.end
    }

    /// Empties the window (keeping its memory); its next sample will be `i`.
    pub(crate) fn restart_at(&mut self, i: usize) {
        self.back.clear();
        self.front.clear();
        self.start = i;
        self.end = i;
    }

    /// Adds sample `i` with value `v`; `i` must be the next index (`end` of the window).
    #[inline]
    pub(crate) fn push(&mut self, i: usize, v: f64) {
        debug_assert_eq!(i, self.end);
        if self.back.is_empty() {
            self.back_min = v;
            self.back_max = v;
        } else {
            self.back_min = min(self.back_min, v);
            self.back_max = max(self.back_max, v);
        }
        self.back.push(v);
        self.end = i + 1;
    }

    /// Drops samples with index `< lo` (`lo ≤ end`).
    #[inline]
    pub(crate) fn advance_start(&mut self, lo: usize) {
        while self.start < lo {
            if self.front.is_empty() {
                self.flip();
            }
            self.front.pop();
            self.start += 1;
        }
    }

    #[cold]
    fn flip(&mut self) {
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for &v in self.back.iter().rev() {
            lo = min(lo, v);
            hi = max(hi, v);
            self.front.push((lo, hi));
        }
        self.back.clear();
    }

    /// `(min, max)` of the current window, `None` when it is empty.
    #[inline]
    pub(crate) fn extrema(&self) -> Option<(f64, f64)> {
        match (self.front.last(), self.back.is_empty()) {
            (Some(&(lo, hi)), true) => Some((lo, hi)),
            (Some(&(lo, hi)), false) => Some((min(lo, self.back_min), max(hi, self.back_max))),
            (None, false) => Some((self.back_min, self.back_max)),
            (None, true) => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fixed_windows_match_direct_scan() {
        let points: Vec<[f64; 3]> = (0..97)
            .map(|i| [0.0, 0.0, ((i * 37 % 23) as f64).sin()])
            .collect();
        for width in [1, 2, 5, 40, 96, 97] {
            for (first, last_start) in [0, 1, points.len() / 2, points.len() - width]
                .into_iter()
                .flat_map(|last| [(0, last), (last / 3, last), (last + 1, last)])
            {
                if last_start + width > points.len() {
                    continue;
                }
                let mut seen = Vec::new();
                let mut ext = FixedWindowExtrema::over_z(&points, width, first, last_start);
                while let Some((first, mins, maxs)) = ext.next_chunk() {
                    for j in 0..mins.len() {
                        let w: Vec<f64> = points[first + j..first + j + width]
                            .iter()
                            .map(|p| p[2])
                            .collect();
                        assert_eq!(mins[j], w.iter().copied().fold(f64::INFINITY, f64::min));
                        assert_eq!(maxs[j], w.iter().copied().fold(f64::NEG_INFINITY, f64::max));
                        seen.push(first + j);
                    }
                }
                assert_eq!(
                    seen,
                    (first..=last_start).collect::<Vec<_>>(),
                    "width {width}"
                );
            }
        }
    }

    #[test]
    fn mean_matches_numpy_bit_for_bit() {
        // Fixture from tests/fixtures/make_numpy_mean.py: `n np.mean(z) z...` per line.
        let text = include_str!("../tests/fixtures/numpy_mean.txt");
        let (mut cases, mut sequential_differs) = (0, 0);
        for line in text.lines().filter(|l| !l.starts_with('#')) {
            let nums: Vec<f64> = line.split(' ').map(|t| t.parse().expect("float")).collect();
            let (n, expected, z) = (nums[0] as usize, nums[1], &nums[2..]);
            assert_eq!(z.len(), n);
            let points: Vec<[f64; 3]> = z.iter().map(|&v| [0.0, 0.0, v]).collect();
            assert_eq!(
                numpy_mean_z(&points).to_bits(),
                expected.to_bits(),
                "n = {n}"
            );
            if (z.iter().sum::<f64>() / n as f64).to_bits() != expected.to_bits() {
                sequential_differs += 1;
            }
            cases += 1;
        }
        assert_eq!(cases, 18);
        // The summation order matters: a plain sequential mean misses numpy in some cases.
        assert!(sequential_differs > 0);
    }

    #[test]
    fn pairwise_sum_splits_like_numpy() {
        // Exactly representable values: any order gives the same sum, so this checks coverage
        // (every element summed once) for the sequential, blocked and split paths.
        for n in [0, 1, 7, 8, 9, 127, 128, 129, 500, 1000] {
            let v: Vec<f64> = (0..n).map(|i| f64::from(i % 13) - 6.0).collect();
            assert_eq!(numpy_pairwise_sum(&v), v.iter().sum::<f64>(), "n = {n}");
        }
    }

    #[test]
    fn two_stack_queue_tracks_a_moving_window() {
        let values: Vec<f64> = (0..60).map(|i| ((i * 13 % 17) as f64) - 8.0).collect();
        let mut ext = SlidingExtrema::default();
        let (mut lo, mut hi) = (0, 0);
        ext.push(0, values[0]);
        for step in 0..100 {
            // Grow by 0–2, shrink by 0–1, deterministically.
            for _ in 0..(step % 3) {
                if hi + 1 < values.len() {
                    hi += 1;
                    ext.push(hi, values[hi]);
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
            assert_eq!(ext.extrema(), Some(expected));
        }
    }
}
