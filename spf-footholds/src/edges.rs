//! Window edges and window extrema for many samples at once (the paper rule's inner loops).
//!
//! # Edges
//!
//! A window edge of sample `i` is the first sample whose stamp is at or after `t_i + offset`.
//! Walking it forward sample by sample is a loop whose trip count (0, 1 or 2) the branch
//! predictor must guess, and with jittered stamps it cannot: when the window's half-width is a
//! whole number of sample periods (0.035 s at 400 Hz), whether the edge moves decides on the
//! sign of the difference of two jitters, a coin toss, and the scan ran 2–3× slower on stamps
//! with 0.1 ms of jitter than on exact ones. [`edges_into`] instead guesses each edge of a
//! chunk as "one sample further per sample" and checks the guess by counting how many of the
//! six stamps around it lie before the threshold. The count *is* the exact edge whenever it is
//! strictly between 0 and 6 (stamps are sorted), there is no loop-carried dependency, and the
//! counting loop vectorises. Only where a guess fails (gaps, bursts, rate changes) is the edge
//! walked from the previous sample's, so every sample still costs O(1) amortised.
//!
//! # Extrema
//!
//! [`SparseExtrema`] holds `min` and `max` over every `2^k` consecutive samples, built by `k`
//! doubling passes that vectorise; any window with `2^k ≤ len ≤ 2^(k+1)` is then the union of
//! two overlapping such blocks (a sparse-table query). `k` is chosen from the run's nominal
//! short window, so windows of other lengths are rare and left to the caller.

use crate::window::{max as greater, min as lesser};

/// Stamps before the span: `i64::MIN`, so an edge never lands on them.
const FRONT_PAD: usize = 3;
/// Candidates counted per guess: three before it and three from it on.
const CANDIDATES: usize = 6;
/// Samples per chunk of [`edges_into`].
pub(crate) const CHUNK: usize = 256;

/// A span's sorted stamps (ns) between padding: [`FRONT_PAD`] × `i64::MIN` before, and after
/// them `i64::MAX` as a sentinel and as the candidates of guesses past the end.
pub(crate) struct PaddedStamps {
    v: Vec<i64>,
    len: usize,
}

impl PaddedStamps {
    /// `stamps` (non-decreasing) of a span of `stamps.len()` samples.
    pub(crate) fn new(stamps: impl ExactSizeIterator<Item = i64>) -> Self {
        let len = stamps.len();
        let mut v = Vec::with_capacity(FRONT_PAD + len + CHUNK + CANDIDATES);
        v.extend(std::iter::repeat_n(i64::MIN, FRONT_PAD));
        v.extend(stamps);
        v.extend(std::iter::repeat_n(i64::MAX, CHUNK + CANDIDATES));
        PaddedStamps { v, len }
    }

    /// First span index `p ≥ from` with stamp `≥ thr` (`len` if none), by walking; `from`
    /// must be at most the answer (edges only move forward).
    fn walk(&self, from: usize, thr: i64) -> usize {
        let mut p = from.min(self.len);
        // The stamp after the last is i64::MAX, which no threshold exceeds.
        while self.v[FRONT_PAD + p] < thr {
            p += 1;
        }
        p
    }

    /// The span's stamps.
    pub(crate) fn span(&self) -> &[i64] {
        &self.v[FRONT_PAD..FRONT_PAD + self.len]
    }

    /// First span index with stamp `≥ thr` (binary search).
    #[cfg(test)]
    fn first_at_or_after(&self, thr: i64) -> usize {
        self.v[FRONT_PAD..FRONT_PAD + self.len].partition_point(|&s| s < thr)
    }
}

/// `out[k]` = first span index with stamp `≥ t_k + offset`, where `t_k` is the stamp of span
/// sample `first + k` (`k < out.len() ≤ CHUNK`), and `prev` is at most the edge of sample
/// `first` (the edge of the sample before, say). Thresholds wrap on i64 overflow (stamps
/// within ±292 years of the epoch never do).
pub(crate) fn edges_into(
    ts: &PaddedStamps,
    first: usize,
    offset: i64,
    prev: usize,
    out: &mut [usize],
) {
    let n = out.len().min(CHUNK).min(ts.len.saturating_sub(first));
    let prev = prev.min(ts.len);
    let stamps = &ts.v[FRONT_PAD + first..FRONT_PAD + first + n];
    // Guess g_k = prev + k + 1; candidates g_k − 3 ..= g_k + 2, i.e. padded indices
    // prev + k + 1 ..= prev + k + 6 (the front pad shifts by 3).
    let window = &ts.v[prev + 1..prev + n + CANDIDATES];
    if guess_edges(window, stamps, offset, prev, &mut out[..n]) {
        return;
    }
    // Some guess failed: redo those by walking on from the sample before.
    let mut count = [0i64; CHUNK];
    let mut last = prev;
    for k in 0..n {
        let thr = stamps[k].wrapping_add(offset);
        count[k] = window[k..k + CANDIDATES]
            .iter()
            .map(|&c| i64::from(c < thr))
            .sum();
        let p = if (1..CANDIDATES as i64).contains(&count[k]) {
            out[k]
        } else {
            ts.walk(last, thr)
        };
        out[k] = p;
        last = p;
    }
}

/// The guesses of [`edges_into`]: `out[k]` from the count `c` of candidates before the
/// threshold, exact where `1 ≤ c ≤ 5` (the first candidate is before it and the last is not,
/// so the edge is the first candidate not before it). Returns whether every guess was exact.
fn guess_edges(
    window: &[i64],
    stamps: &[i64],
    offset: i64,
    prev: usize,
    out: &mut [usize],
) -> bool {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: AVX2 was detected on this CPU.
        return unsafe { guess_edges_avx2(window, stamps, offset, prev, out) };
    }
    guess_edges_portable(window, stamps, offset, prev, out)
}

/// [`guess_edges_portable`] compiled for AVX2: 64-bit compares in 4-lane registers (SSE2 has
/// none); the same values.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn guess_edges_avx2(
    window: &[i64],
    stamps: &[i64],
    offset: i64,
    prev: usize,
    out: &mut [usize],
) -> bool {
    guess_edges_portable(window, stamps, offset, prev, out)
}

#[inline(always)]
fn guess_edges_portable(
    window: &[i64],
    stamps: &[i64],
    offset: i64,
    prev: usize,
    out: &mut [usize],
) -> bool {
    let n = out.len().min(stamps.len()).min(CHUNK);
    let (stamps, out) = (&stamps[..n], &mut out[..n]);
    let window = &window[..n + CANDIDATES - 1];
    // Padded index prev + k + 1 + c is span index prev + k + c − 2 (≥ 0 where exact: the front
    // pads count as before any threshold).
    let base = prev as i64 - 2;
    let mut exact = true;
    // One pass, the six comparisons unrolled and the samples in SIMD lanes.
    for k in 0..n {
        let thr = stamps[k].wrapping_add(offset);
        let cand = &window[k..k + CANDIDATES];
        let mut c = 0i64;
        for &x in cand {
            c += i64::from(x < thr);
        }
        exact &= (c >= 1) & (c < CANDIDATES as i64);
        out[k] = (base + k as i64 + c) as usize;
    }
    exact
}

/// `min` and `max` over every block of `2^k` consecutive values of one chunk's reach: the
/// values `[start, start + len)` of the span, refilled per chunk (so it stays in L1).
pub(crate) struct SparseExtrema {
    k: u32,
    start: usize,
    /// Values with a whole block from them on.
    blocks: usize,
    min: Vec<f64>,
    max: Vec<f64>,
    scratch: Vec<f64>,
}

impl SparseExtrema {
    /// Level chosen for windows of about `nominal_len` samples: the largest `2^k ≤ nominal_len`.
    pub(crate) fn level_for(nominal_len: usize) -> u32 {
        nominal_len.max(1).ilog2()
    }

    /// An empty table of level `k`.
    pub(crate) fn new(k: u32) -> Self {
        SparseExtrema {
            k,
            start: 0,
            blocks: 0,
            min: Vec::new(),
            max: Vec::new(),
            scratch: Vec::new(),
        }
    }

    /// Refill with the values `values` of span samples `start ..`.
    pub(crate) fn fill(&mut self, start: usize, values: impl Iterator<Item = f64>) {
        self.min.clear();
        self.min.extend(values);
        self.max.clear();
        self.max.extend_from_slice(&self.min);
        self.start = start;
        let n = self.min.len();
        self.scratch.resize(2 * n, 0.0);
        let (a, b) = self.scratch.split_at_mut(n);
        self.blocks = double(&mut self.min, &mut self.max, a, b, self.k);
    }

    /// `(min, max)` over span samples `[lo, next)` when its length is within `[2^k, 2^(k+1)]`
    /// and it lies in the filled values, else `None`.
    #[cfg(test)]
    fn query(&self, lo: usize, next: usize) -> Option<(f64, f64)> {
        let block = 1usize << self.k;
        let len = next.checked_sub(lo)?;
        if len < block || len > 2 * block {
            return None;
        }
        let a = lo.checked_sub(self.start)?;
        let b = next - block - self.start;
        if b >= self.blocks {
            return None;
        }
        Some((
            lesser(self.min[a], self.min[b]),
            greater(self.max[a], self.max[b]),
        ))
    }
}

/// `k` doubling passes: afterwards `min[j]`, `max[j]` cover values `j .. j + 2^k`, for the
/// returned number of `j`. Each pass writes a scratch buffer from the current one (distinct
/// buffers, so the loops vectorise); the result is copied back when `k` is odd.
fn double(min: &mut [f64], max: &mut [f64], s_min: &mut [f64], s_max: &mut [f64], k: u32) -> usize {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: AVX2 was detected on this CPU.
        return unsafe { double_avx2(min, max, s_min, s_max, k) };
    }
    double_portable(min, max, s_min, s_max, k)
}

/// [`double_portable`] compiled for AVX2 (4-lane `f64` min/max); the same values.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn double_avx2(
    min: &mut [f64],
    max: &mut [f64],
    s_min: &mut [f64],
    s_max: &mut [f64],
    k: u32,
) -> usize {
    double_portable(min, max, s_min, s_max, k)
}

#[inline(always)]
fn double_portable(
    min: &mut [f64],
    max: &mut [f64],
    s_min: &mut [f64],
    s_max: &mut [f64],
    k: u32,
) -> usize {
    let len = min.len().min(max.len()).min(s_min.len()).min(s_max.len());
    let mut valid = len;
    let mut in_scratch = false;
    for level in 0..k {
        let s = 1usize << level;
        if valid <= s {
            return 0;
        }
        let n = valid - s;
        let (src_min, src_max, dst_min, dst_max) = if in_scratch {
            (&*s_min, &*s_max, &mut *min, &mut *max)
        } else {
            (&*min, &*max, &mut *s_min, &mut *s_max)
        };
        step(&src_min[..valid], &mut dst_min[..n], s, lesser);
        step(&src_max[..valid], &mut dst_max[..n], s, greater);
        in_scratch = !in_scratch;
        valid = n;
    }
    if in_scratch {
        min[..valid].copy_from_slice(&s_min[..valid]);
        max[..valid].copy_from_slice(&s_max[..valid]);
    }
    valid
}

/// `dst[j] = op(src[j], src[j + s])` for every `j` of `dst` (`src.len() = dst.len() + s`).
#[inline(always)]
fn step(src: &[f64], dst: &mut [f64], s: usize, op: fn(f64, f64) -> f64) {
    let n = dst.len();
    let (a, b) = (&src[..n], &src[s..s + n]);
    for j in 0..n {
        dst[j] = op(a[j], b[j]);
    }
}

/// [`classify`]: not a foothold (or not evaluated).
pub(crate) const REJECT: u8 = 0;
/// [`classify`]: a foothold.
pub(crate) const FOOTHOLD: u8 = 1;
/// [`classify`]: the mean test passes, but the window's length is outside the sparse
/// extrema's band; the caller decides the range.
pub(crate) const ASK_QUEUE: u8 = 2;

/// The big window's mean, per sample of a chunk.
pub(crate) enum BigMean<'a> {
    /// Centred windows: their edges (span indices), the sum comes from the prefix sums.
    Centred { lo: &'a [usize], next: &'a [usize] },
    /// Blocks: `mean_B − z₀` of each sample's block.
    Blocks(&'a [f64]),
}

/// One chunk of the paper rule, branch-free: the short windows `[lo[k], next[k])` (span
/// indices), the stamps `stamps[k]` of the chunk's samples, the span's prefix sums of
/// `z − z₀`; `flags[k]` becomes [`REJECT`], [`FOOTHOLD`] or [`ASK_QUEUE`]. A sample is
/// evaluated when `t_lo ≤ t ≤ t_hi` (its short window lies inside the recording).
#[allow(clippy::too_many_arguments)]
pub(crate) fn classify(
    prefix: &[f64],
    lo: &[usize],
    next: &[usize],
    big: BigMean,
    stamps: &[i64],
    [t_lo, t_hi]: [i64; 2],
    sparse: &SparseExtrema,
    range_threshold_m: f64,
    flags: &mut [u8],
) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: AVX2 was detected on this CPU.
        unsafe {
            classify_avx2(
                prefix,
                lo,
                next,
                big,
                stamps,
                [t_lo, t_hi],
                sparse,
                range_threshold_m,
                flags,
            )
        };
        return;
    }
    classify_portable(
        prefix,
        lo,
        next,
        big,
        stamps,
        [t_lo, t_hi],
        sparse,
        range_threshold_m,
        flags,
    );
}

/// [`classify_portable`] compiled for AVX2; the same values.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
fn classify_avx2(
    prefix: &[f64],
    lo: &[usize],
    next: &[usize],
    big: BigMean,
    stamps: &[i64],
    t_range: [i64; 2],
    sparse: &SparseExtrema,
    range_threshold_m: f64,
    flags: &mut [u8],
) {
    classify_portable(
        prefix,
        lo,
        next,
        big,
        stamps,
        t_range,
        sparse,
        range_threshold_m,
        flags,
    );
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn classify_portable(
    prefix: &[f64],
    lo: &[usize],
    next: &[usize],
    big: BigMean,
    stamps: &[i64],
    [t_lo, t_hi]: [i64; 2],
    sparse: &SparseExtrema,
    range_threshold_m: f64,
    flags: &mut [u8],
) {
    let n = flags.len().min(lo.len()).min(next.len()).min(stamps.len());
    let (lo, next, stamps, flags) = (&lo[..n], &next[..n], &stamps[..n], &mut flags[..n]);
    if prefix.is_empty() {
        flags.fill(REJECT);
        return;
    }
    let last = prefix.len() - 1;
    // Σ over [a, b) from the prefix sums; indices clamped into the table, which they already
    // are (window edges never pass the span's end).
    let sum = |a: usize, b: usize| {
        let (a, b) = (a.min(last), b.min(last));
        // SAFETY: both indices are ≤ last < prefix.len() after the clamp.
        unsafe { *prefix.get_unchecked(b) - *prefix.get_unchecked(a) }
    };
    // mean_S ≤ mean_B, multiplied out (both counts are positive); counts fit i32.
    let mut mean_ok = [false; CHUNK];
    let mean_ok = &mut mean_ok[..n];
    match big {
        BigMean::Centred {
            lo: big_lo,
            next: big_next,
        } => {
            let (big_lo, big_next) = (&big_lo[..n], &big_next[..n]);
            for k in 0..n {
                let count = f64::from((next[k] - lo[k]) as i32);
                let big_count = f64::from((big_next[k] - big_lo[k]) as i32);
                mean_ok[k] = sum(lo[k], next[k]) * big_count <= sum(big_lo[k], big_next[k]) * count;
            }
        }
        BigMean::Blocks(mean_b) => {
            let mean_b = &mean_b[..n];
            for k in 0..n {
                let count = f64::from((next[k] - lo[k]) as i32);
                mean_ok[k] = sum(lo[k], next[k]) <= mean_b[k] * count;
            }
        }
    }
    let block = 1usize << sparse.k;
    let blocks_last = sparse.blocks.saturating_sub(1);
    let has_blocks = sparse.blocks > 0;
    let (t_min, t_max) = (&sparse.min, &sparse.max);
    let at = |v: &Vec<f64>, j: usize| {
        let j = j.min(blocks_last);
        // SAFETY: j ≤ blocks − 1 < v.len() (or v holds at least one value when blocks is 0:
        // then the result is unused, and the guard below keeps it from being read).
        if has_blocks {
            unsafe { *v.get_unchecked(j) }
        } else {
            0.0
        }
    };
    for k in 0..n {
        let len = next[k] - lo[k];
        let in_band = has_blocks & (len >= block) & (len <= 2 * block);
        let a = lo[k].saturating_sub(sparse.start);
        let b = (next[k].saturating_sub(block)).saturating_sub(sparse.start);
        let lowest = lesser(at(t_min, a), at(t_min, b));
        let highest = greater(at(t_max, a), at(t_max, b));
        let flat = highest - lowest <= range_threshold_m;
        let evaluated = (stamps[k] >= t_lo) & (stamps[k] <= t_hi) & mean_ok[k];
        let decided = if in_band { u8::from(flat) } else { ASK_QUEUE };
        flags[k] = if evaluated { decided } else { REJECT };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Seeded xorshift.
    fn next(state: &mut u64) -> u64 {
        *state ^= *state << 13;
        *state ^= *state >> 7;
        *state ^= *state << 17;
        *state
    }

    fn stamps(seed: u64, n: usize, period: i64, jitter: i64, gaps: bool) -> Vec<i64> {
        let mut state = seed | 1;
        let mut t = 1_000_000i64;
        let mut out = Vec::with_capacity(n);
        for i in 0..n {
            let j = (next(&mut state) % (2 * jitter as u64 + 1)) as i64 - jitter;
            let gap = if gaps && next(&mut state).is_multiple_of(97) {
                period * (next(&mut state) % 40) as i64
            } else {
                0
            };
            // Bursts: sometimes several samples on the same stamp.
            let burst = gaps && i % 211 < 3;
            if !burst {
                t += period + gap;
            }
            out.push((t + j).max(out.last().copied().unwrap_or(i64::MIN)));
        }
        out
    }

    #[test]
    fn edges_equal_a_binary_search_for_any_stamps() {
        for (seed, jitter, gaps) in [
            (1, 0, false),
            (2, 100_000, false),
            (3, 1_200_000, false),
            (4, 300_000, true),
        ] {
            let n = 3000;
            let s = stamps(seed, n, 2_500_000, jitter, gaps);
            let ts = PaddedStamps::new(s.iter().copied());
            for offset in [-35_000_000i64, 35_000_001, -750_000_000, 750_000_001, 0, 1] {
                let mut prev = ts.first_at_or_after(s[0] + offset - 1);
                let mut out = vec![0; CHUNK];
                let mut fallbacks_only = true;
                for chunk in (0..n).collect::<Vec<_>>().chunks(CHUNK) {
                    edges_into(&ts, chunk[0], offset, prev, &mut out[..chunk.len()]);
                    for (k, &i) in chunk.iter().enumerate() {
                        let want = s.partition_point(|&x| x < s[i] + offset);
                        assert_eq!(out[k], want, "seed {seed} offset {offset} sample {i}");
                        fallbacks_only &= out[k] != prev + k + 1;
                    }
                    prev = out[chunk.len() - 1];
                }
                assert!(!fallbacks_only, "the guesses were never right");
            }
        }
    }

    /// The dispatched kernels (AVX2 where the CPU has it) give what the portable code gives.
    #[test]
    fn simd_kernels_equal_the_portable_code() {
        let s = stamps(5, 2000, 2_500_000, 600_000, true);
        let ts = PaddedStamps::new(s.iter().copied());
        for (first, prev) in [(0, 0), (100, 80), (700, 680), (1900, 1890)] {
            let n = CHUNK.min(s.len() - first);
            let window = &ts.v[prev + 1..prev + n + CANDIDATES];
            let stamps = &ts.span()[first..first + n];
            let (mut a, mut b) = (vec![0; n], vec![0; n]);
            let exact_a = guess_edges(window, stamps, -35_000_000, prev, &mut a);
            let exact_b = guess_edges_portable(window, stamps, -35_000_000, prev, &mut b);
            assert_eq!((exact_a, &a), (exact_b, &b));
        }
        let mut state = 3u64;
        let v: Vec<f64> = (0..300).map(|_| next(&mut state) as f64 * 1e-19).collect();
        for k in 0..5 {
            let (mut min_a, mut max_a, mut min_b, mut max_b) =
                (v.clone(), v.clone(), v.clone(), v.clone());
            let (mut s1, mut s2) = (vec![0.0; 300], vec![0.0; 300]);
            let na = double(&mut min_a, &mut max_a, &mut s1, &mut s2, k);
            let nb = double_portable(&mut min_b, &mut max_b, &mut s1, &mut s2, k);
            assert_eq!(na, nb);
            assert_eq!((&min_a[..na], &max_a[..na]), (&min_b[..nb], &max_b[..nb]));
        }
    }

    #[test]
    fn sparse_extrema_cover_windows_of_one_to_two_blocks() {
        let mut state = 9u64;
        let v: Vec<f64> = (0..500)
            .map(|_| (next(&mut state) % 10_000) as f64 * 1e-3)
            .collect();
        for k in 0..6 {
            let mut t = SparseExtrema::new(k);
            let block = 1usize << k;
            // Filled with values 40.. only: windows reaching outside give None.
            let start = 40;
            t.fill(start, v[start..].iter().copied());
            for lo in 0..v.len() {
                for len in 1..=3 * block {
                    let next = lo + len;
                    let got = t.query(lo, next);
                    if len < block || len > 2 * block || next > v.len() || lo < start {
                        assert_eq!(got, None);
                        continue;
                    }
                    let w = &v[lo..next];
                    let want = (
                        w.iter().copied().fold(f64::INFINITY, f64::min),
                        w.iter().copied().fold(f64::NEG_INFINITY, f64::max),
                    );
                    assert_eq!(got, Some(want), "k {k} lo {lo} len {len}");
                }
            }
        }
        assert_eq!(SparseExtrema::level_for(29), 4);
        assert_eq!(SparseExtrema::level_for(1), 0);
        assert_eq!(SparseExtrema::level_for(0), 0);
    }
}
