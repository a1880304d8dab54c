//! Foothold detection as the paper defines it (III-B.1), with windows in seconds.
//!
//! # The rule
//!
//! For one foot's contact-point heights `z(t)` (odom frame):
//!
//! - **Big window** `W_B`, two readings of "after evaluating all points, `W_B` is moved forward"
//!   ([`BigWindow`]):
//!   - [`BigWindow::Centred`] (default): `W_B` moves forward sample by sample, centred on the
//!     sample, `[t − t_B/2, t + t_B/2]` clipped to the recording; `mean_B` is the mean height in
//!     it. On a slope the terrain under a non-overlapping block rises (or falls) through it, so
//!     a block's mean lies up to half the block's height change away from the stance early or
//!     late in the block, and downhill stances at a block's start fail `mean_S ≤ mean_B`
//!     (measured on spf-sim's `meadow`: 4 of ~50 stance phases in 10 s lost with blocks, none
//!     centred). The centred window's mean follows a linear trend exactly.
//!   - [`BigWindow::Blocks`]: the literal reading, described next.
//! - **Blocks** (`BigWindow::Blocks`) tile the trajectory in time: block `k` holds the samples with
//!   `t0 + k·t_B ≤ t < t0 + (k+1)·t_B` (`t0` = first stamp). `mean_B` is the mean height of the
//!   block's samples. "After evaluating all points, `W_B` is moved forward": the blocks do not
//!   overlap. The trailing block is usually cut short by the end of the recording: if it spans
//!   less than `t_B / 2` (last stamp − block start) it is too short for a reliable reference and
//!   takes the previous block's `mean_B` (the authors' code likewise keeps the previous reference
//!   for its incomplete last window, notes A2); a recording shorter than that uses its own mean.
//! - **Short window** `W_S` "built around a point within `W_B`": centred on the sample,
//!   `[t − t_S/2, t + t_S/2]` (both ends inclusive), drawing on all samples of the trajectory
//!   (it may reach across a block boundary, as the authors' windows do). Samples whose short
//!   window would extend before the first or after the last stamp are not evaluated (an
//!   incomplete window has no trustworthy range).
//! - The sample is a **foothold** when `mean_S ≤ mean_B` and `r_S ≤ r_t`, with `mean_S` the mean
//!   and `r_S = max − min` the height range over `W_S`.
//!
//! Windows are durations, so the result does not depend on the joint-state rate, and irregular
//! stamps or dropped samples are handled. Cost: O(N) per foot (one prefix sum of the heights for
//! `mean_S` and the centred `mean_B`, one pairwise sum per block for block `mean_B`, window
//! edges found without data-dependent branches and the range from sparse min/max tables, see
//! `edges.rs`; a two-stack sliding-extrema queue takes the rare windows of another length).
//! Long trajectories are scanned in parallel runs of samples fixed by the trajectory, not by
//! the thread count (`chunks.rs`), so the output is the same on any machine.
//!
//! Paper values (Sec. IV-A): `t_B = 1.5 s`, `t_S = 0.07 s`, `r_t = 0.015 m`.

use serde::{Deserialize, Serialize};
use spf_types::Stamp;

use crate::edges::{
    ASK_QUEUE, BigMean, CHUNK, FOOTHOLD, PaddedStamps, SparseExtrema, classify, edges_into,
};
use crate::window::{SlidingExtrema, numpy_mean_z};
use crate::{FootTrajectory, FootholdError, Leg, Result};

/// One foot sample classified as in ground contact.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Foothold {
    /// Foot it belongs to.
    pub leg: Leg,
    /// Index of the sample in the foot's [`FootTrajectory`].
    pub index: usize,
    /// Stamp of that sample.
    pub stamp: Stamp,
    /// Contact point in the odom frame, m.
    pub position_odom: [f64; 3],
}

/// Parameters of the paper's foothold rule. `Default` = the paper's values (Sec. IV-A).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FootholdConfig {
    /// Duration `t_B` of the big window `W_B`, s (paper: 1.5).
    pub big_window_s: f64,
    /// Duration `t_S` of the short window `W_S` centred on each sample, s (paper: 0.07).
    pub short_window_s: f64,
    /// Height-range threshold `r_t` within `W_S`, m (paper: 0.015).
    pub range_threshold_m: f64,
    /// Placement of `W_B` (see the [module docs](self)).
    pub big_window: BigWindow,
}

/// How the big window `W_B` moves forward.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BigWindow {
    /// Sliding, centred on each sample (default).
    #[default]
    Centred,
    /// Non-overlapping blocks of `t_B` from the first stamp.
    Blocks,
}

impl Default for FootholdConfig {
    fn default() -> Self {
        Self {
            big_window_s: 1.5,
            short_window_s: 0.07,
            range_threshold_m: 0.015,
            big_window: BigWindow::Centred,
        }
    }
}

impl FootholdConfig {
    /// Checks that both windows are positive and finite and the threshold is ≥ 0.
    ///
    /// # Errors
    /// [`FootholdError::InvalidParameter`] naming the first bad field.
    pub fn validate(&self) -> Result<()> {
        for (name, value) in [
            ("big_window_s", self.big_window_s),
            ("short_window_s", self.short_window_s),
        ] {
            if !(value.is_finite() && value >= 1e-9) {
                return Err(FootholdError::InvalidParameter {
                    name,
                    value,
                    expected: ">= 1 ns and finite",
                });
            }
        }
        if !(self.range_threshold_m.is_finite() && self.range_threshold_m >= 0.0) {
            return Err(FootholdError::InvalidParameter {
                name: "range_threshold_m",
                value: self.range_threshold_m,
                expected: ">= 0 m and finite",
            });
        }
        Ok(())
    }

    /// Big-window length in nanoseconds.
    pub(crate) fn big_window_ns(&self) -> i64 {
        ((self.big_window_s * 1e9).round() as i64).max(1)
    }

    /// Half the short window in nanoseconds.
    pub(crate) fn half_short_window_ns(&self) -> i64 {
        (self.short_window_s * 0.5e9).round() as i64
    }
}

/// The paper's foothold samples of one foot, in sample order (see the [module docs](self)).
///
/// # Errors
/// [`FootholdError::InvalidParameter`] when `config` fails [`FootholdConfig::validate`].
pub fn detect_footholds(
    trajectory: &FootTrajectory,
    config: &FootholdConfig,
) -> Result<Vec<Foothold>> {
    let mut out = Vec::new();
    detect_footholds_into(trajectory, config, &mut out)?;
    Ok(out)
}

/// The footholds of all four feet, leg after leg ([`Leg::ALL`] order), each in sample order.
///
/// # Errors
/// As [`detect_footholds`].
pub fn detect_footholds_all(
    trajectories: &crate::FootTrajectories,
    config: &FootholdConfig,
) -> Result<Vec<Foothold>> {
    let mut all = Vec::new();
    for leg in Leg::ALL {
        all.extend(detect_footholds(trajectories.foot(leg), config)?);
    }
    Ok(all)
}

/// [`detect_footholds`] writing into `out` (cleared first), so that a caller processing many
/// trajectories reuses one allocation.
///
/// # Errors
/// As [`detect_footholds`].
pub fn detect_footholds_into(
    trajectory: &FootTrajectory,
    config: &FootholdConfig,
    out: &mut Vec<Foothold>,
) -> Result<()> {
    let (points, stamps, leg) = (
        trajectory.points_odom(),
        trajectory.stamps(),
        trajectory.leg(),
    );
    scan_paper(trajectory, config, out, |i| Foothold {
        leg,
        index: i,
        stamp: stamps[i],
        position_odom: points[i],
    })
}

/// The paper's foothold samples as trajectory indices only (`out` cleared first), for callers
/// that need no positions (evaluation, masks) — 8 bytes per sample instead of a [`Foothold`].
///
/// # Errors
/// As [`detect_footholds`].
pub fn foothold_indices_into(
    trajectory: &FootTrajectory,
    config: &FootholdConfig,
    out: &mut Vec<usize>,
) -> Result<()> {
    scan_paper(trajectory, config, out, |i| i)
}

/// The paper rule: `out` (cleared first) receives `make(i)` for every foothold sample `i`, in
/// order. Long trajectories are scanned in parallel runs ([`crate::chunks`]).
fn scan_paper<T: Send>(
    trajectory: &FootTrajectory,
    config: &FootholdConfig,
    out: &mut Vec<T>,
    make: impl Fn(usize) -> T + Sync,
) -> Result<()> {
    out.clear();
    config.validate()?;
    let n = trajectory.len();
    if n == 0 {
        return Ok(());
    }
    let blocks = match config.big_window {
        BigWindow::Blocks => big_window_blocks(
            trajectory.stamps(),
            trajectory.points_odom(),
            config.big_window_ns(),
        ),
        BigWindow::Centred => Vec::new(),
    };
    let runs = crate::chunks::runs(n, 1);
    crate::chunks::scan_runs(&runs, out, |run, part| {
        scan_paper_run(trajectory, config, &blocks, run, |i| part.push(make(i)));
        Ok(())
    })
}

/// The paper rule over the samples `run`; calls `emit(i)` for every foothold in order.
/// `blocks` are the [`big_window_blocks`] for [`BigWindow::Blocks`] (unused when centred).
///
/// The run works on its span (every sample a window of the run reaches), chunk by chunk:
/// - the window edges of a chunk's samples come from [`edges_into`] (no data-dependent
///   branches, so jittered stamps cost what regular ones do);
/// - window sums are differences of one prefix sum of `z − z₀` over the span (`z₀` the span's
///   first height, so the sums stay small);
/// - the range comes from [`SparseExtrema`] at the level of the run's nominal short window, and
///   only where the mean test passes; windows of other lengths (gaps, bursts) fall back to a
///   two-stack queue that catches up lazily, so each sample is still pushed and popped at most
///   once.
fn scan_paper_run(
    trajectory: &FootTrajectory,
    config: &FootholdConfig,
    blocks: &[(usize, f64)],
    run: std::ops::Range<usize>,
    mut emit: impl FnMut(usize),
) {
    let n = trajectory.len();
    let stamps = trajectory.stamps();
    let points = trajectory.points_odom();
    if run.is_empty() || run.end > n {
        return;
    }
    let centred = config.big_window == BigWindow::Centred;
    let half = config.half_short_window_ns();
    // Centred W_B = [t − t_B/2, t + t_B/2]; with blocks it is not needed (an empty window).
    let half_big = if centred {
        config.big_window_ns() / 2
    } else {
        -1
    };
    let (t_first, t_last) = (stamps[0].ns(), stamps[n - 1].ns());
    // Window = [lo, next): lo the first sample at or after t − h, next the first after t + h.
    let window = |t: i64, h: i64| {
        (
            stamps.partition_point(|s| s.ns() < t - h),
            stamps.partition_point(|s| s.ns() <= t + h),
        )
    };
    let (t_a, t_b) = (stamps[run.start].ns(), stamps[run.end - 1].ns());
    let ((lo0, next0), (big_lo0, big_next0)) = (window(t_a, half), window(t_a, half_big.max(0)));
    let span_start = lo0.min(big_lo0);
    let span_end = window(t_b, half).1.max(window(t_b, half_big.max(0)).1);
    let span = &points[span_start..span_end];
    let z0 = span[0][2];
    let ts = PaddedStamps::new(stamps[span_start..span_end].iter().map(|s| s.ns()));
    // prefix[k] = Σ (z − z₀) over the span's first k samples.
    let mut prefix = Vec::with_capacity(span.len() + 1);
    prefix.push(0.0);
    let mut acc = 0.0;
    prefix.extend(span.iter().map(|p| {
        acc += p[2] - z0;
        acc
    }));
    // Level of the sparse extrema: the short window of the run's middle sample (at the
    // recording's ends the windows are cut short).
    let nominal = {
        let (a, b) = window(stamps[(run.start + run.end) / 2].ns(), half);
        b - a
    };
    let mut sparse = SparseExtrema::new(SparseExtrema::level_for(nominal));
    let mut queue = SlidingExtrema::starting_at(lo0 - span_start);
    // Each edge's previous value (span indices): at most the next sample's edge.
    let mut prev = [lo0, next0, big_lo0, big_next0].map(|e| (e - span_start).saturating_sub(1));
    let offsets = [-half, half + 1, -half_big, half_big + 1];
    let n_edges = if centred { 4 } else { 2 };
    let mut edge = [[0usize; CHUNK]; 4];
    let mut flags = [0u8; CHUNK];
    let mut block_mean = [0f64; CHUNK];
    let mut block = 0;
    // Evaluated samples: short window inside the recording, t − h ≥ t_first and t + h ≤ t_last.
    let t_range = [t_first.saturating_add(half), t_last.saturating_sub(half)];
    let run_stamps = &stamps[run.clone()];
    for (c, chunk) in run_stamps.chunks(CHUNK).enumerate() {
        let m = chunk.len();
        let first = run.start + c * CHUNK - span_start;
        for e in 0..n_edges {
            edges_into(&ts, first, offsets[e], prev[e], &mut edge[e][..m]);
            prev[e] = edge[e][m - 1];
        }
        // The short windows of this chunk reach [edge[0][0], edge[1][m − 1]).
        let reach = edge[0][0]..edge[1][m - 1];
        sparse.fill(reach.start, span[reach].iter().map(|p| p[2]));
        let big = if centred {
            BigMean::Centred {
                lo: &edge[2][..m],
                next: &edge[3][..m],
            }
        } else {
            for (k, mb) in block_mean[..m].iter_mut().enumerate() {
                let i = run.start + c * CHUNK + k;
                while i >= blocks[block].0 {
                    block += 1;
                }
                *mb = blocks[block].1 - z0;
            }
            BigMean::Blocks(&block_mean[..m])
        };
        classify(
            &prefix,
            &edge[0][..m],
            &edge[1][..m],
            big,
            &ts.span()[first..first + m],
            t_range,
            &sparse,
            config.range_threshold_m,
            &mut flags[..m],
        );
        for k in 0..m {
            let foothold = match flags[k] {
                FOOTHOLD => true,
                ASK_QUEUE => {
                    let (lo, next) = (edge[0][k], edge[1][k]);
                    if queue.end() < lo {
                        queue.restart_at(lo);
                    }
                    for j in queue.end()..next {
                        queue.push(j, span[j][2]);
                    }
                    queue.advance_start(lo);
                    queue.extrema().is_some_and(|(lowest, highest)| {
                        highest - lowest <= config.range_threshold_m
                    })
                }
                _ => false,
            };
            if foothold {
                emit(run.start + c * CHUNK + k);
            }
        }
    }
}

/// Big-window blocks as `(end index (exclusive), mean_B)`, in order, with the short-trailing-
/// block rule of the module docs. One pairwise sum per block: O(N).
pub(crate) fn big_window_blocks(
    stamps: &[Stamp],
    points: &[[f64; 3]],
    big_ns: i64,
) -> Vec<(usize, f64)> {
    let n = points.len();
    let t0 = stamps[0].ns();
    let mut blocks: Vec<(usize, f64)> = Vec::new();
    let mut last_block_start_ns = t0;
    let mut start = 0;
    while start < n {
        let k = (stamps[start].ns() - t0) / big_ns;
        last_block_start_ns = t0 + k * big_ns;
        let block_end_ns = last_block_start_ns + big_ns;
        // Linear scan (sequential memory access; O(N) over all blocks).
        let mut end = start;
        while end < n && stamps[end].ns() < block_end_ns {
            end += 1;
        }
        blocks.push((end, numpy_mean_z(&points[start..end])));
        start = end;
    }
    let last = blocks.len() - 1;
    if last >= 1 && 2 * (stamps[n - 1].ns() - last_block_start_ns) < big_ns {
        blocks[last].1 = blocks[last - 1].1;
    }
    blocks
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::{SyntheticTrotConfig, synthetic_trot};

    /// The paper rule written out directly, O(N·W): for every sample, scan for its block and its
    /// short window. Independent of the O(N) code's pointers, two-stack queue and running sum.
    fn brute_force(traj: &FootTrajectory, cfg: &FootholdConfig) -> Vec<usize> {
        let t: Vec<i64> = traj.stamps().iter().map(|s| s.ns()).collect();
        let z: Vec<f64> = traj.points_odom().iter().map(|p| p[2]).collect();
        let n = t.len();
        let big = cfg.big_window_ns();
        let half = cfg.half_short_window_ns();
        let block_of = |i: usize| (t[i] - t[0]) / big;
        let block_mean = |k: i64| {
            let members: Vec<f64> = (0..n).filter(|&j| block_of(j) == k).map(|j| z[j]).collect();
            members.iter().sum::<f64>() / members.len() as f64
        };
        let last_block = block_of(n - 1);
        let previous_block = (0..n).rev().map(block_of).find(|&k| k < last_block);
        let trailing_short = 2 * (t[n - 1] - (t[0] + last_block * big)) < big;
        let mut out = Vec::new();
        for i in 0..n {
            if t[i] - half < t[0] || t[i] + half > t[n - 1] {
                continue;
            }
            let k = block_of(i);
            let mean_b = match (cfg.big_window, previous_block) {
                (BigWindow::Centred, _) => {
                    let w: Vec<f64> = (0..n)
                        .filter(|&j| (t[j] - t[i]).abs() <= big / 2)
                        .map(|j| z[j])
                        .collect();
                    w.iter().sum::<f64>() / w.len() as f64
                }
                (BigWindow::Blocks, Some(p)) if k == last_block && trailing_short => block_mean(p),
                (BigWindow::Blocks, _) => block_mean(k),
            };
            let w: Vec<f64> = (0..n)
                .filter(|&j| (t[j] - t[i]).abs() <= half)
                .map(|j| z[j])
                .collect();
            let mean_s = w.iter().sum::<f64>() / w.len() as f64;
            let max = w.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let min = w.iter().copied().fold(f64::INFINITY, f64::min);
            if mean_s <= mean_b && max - min <= cfg.range_threshold_m {
                out.push(i);
            }
        }
        out
    }

    fn indices(f: &[Foothold]) -> Vec<usize> {
        f.iter().map(|f| f.index).collect()
    }

    #[test]
    fn linear_time_equals_brute_force() {
        // Irregular stamps (±1 ms jitter at 400 Hz) over 4.3 s: the trailing block is 1.3 s
        // (own mean) for t_B = 1.5 and 0.3 s (previous mean) for t_B = 2.0.
        let trot = synthetic_trot(&SyntheticTrotConfig {
            duration_s: 4.3,
            stamp_jitter_s: 0.001,
            noise_m: 0.002,
            ..Default::default()
        })
        .unwrap();
        let configs = [
            FootholdConfig::default(),
            FootholdConfig {
                big_window_s: 2.0,
                ..Default::default()
            },
            FootholdConfig {
                big_window_s: 0.5,
                short_window_s: 0.02,
                range_threshold_m: 0.005,
                ..Default::default()
            },
            FootholdConfig {
                big_window_s: 3.0,
                short_window_s: 0.2,
                range_threshold_m: 0.03,
                ..Default::default()
            },
        ];
        let mut total = 0;
        let both: Vec<FootholdConfig> = configs
            .iter()
            .flat_map(|c| {
                [BigWindow::Centred, BigWindow::Blocks].map(|b| FootholdConfig {
                    big_window: b,
                    ..c.clone()
                })
            })
            .collect();
        for cfg in &both {
            for traj in &trot.feet.feet {
                let fast = detect_footholds(traj, cfg).unwrap();
                let slow = brute_force(traj, cfg);
                assert_eq!(indices(&fast), slow, "{:?} {cfg:?}", traj.leg());
                let mut only = vec![usize::MAX]; // cleared by the call
                foothold_indices_into(traj, cfg, &mut only).unwrap();
                assert_eq!(only, slow);
                total += slow.len();
            }
        }
        assert!(total > 1000, "the comparison must not be vacuous: {total}");
    }

    /// `traj` with the samples `gap` dropped (a hole in the stamps).
    fn without(traj: &FootTrajectory, gap: std::ops::Range<usize>) -> FootTrajectory {
        let keep: Vec<usize> = (0..traj.len()).filter(|i| !gap.contains(i)).collect();
        FootTrajectory::new(
            traj.leg(),
            keep.iter().map(|&i| traj.stamps()[i]).collect(),
            keep.iter().map(|&i| traj.points_odom()[i]).collect(),
        )
        .unwrap()
    }

    /// The centred paper rule by binary search and direct sums per sample, O(N·W): for long
    /// trajectories, where [`brute_force`] (O(N²)) is too slow.
    fn windowed_brute_force(traj: &FootTrajectory, cfg: &FootholdConfig) -> Vec<usize> {
        let t: Vec<i64> = traj.stamps().iter().map(|s| s.ns()).collect();
        let z: Vec<f64> = traj.points_odom().iter().map(|p| p[2]).collect();
        let n = t.len();
        let window = |i: usize, h: i64| {
            &z[t.partition_point(|&s| s < t[i] - h)..t.partition_point(|&s| s <= t[i] + h)]
        };
        let mean = |w: &[f64]| w.iter().sum::<f64>() / w.len() as f64;
        let half = cfg.half_short_window_ns();
        (0..n)
            .filter(|&i| t[i] - half >= t[0] && t[i] + half <= t[n - 1])
            .filter(|&i| {
                let w = window(i, half);
                let max = w.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                let min = w.iter().copied().fold(f64::INFINITY, f64::min);
                mean(w) <= mean(window(i, cfg.big_window_ns() / 2))
                    && max - min <= cfg.range_threshold_m
            })
            .collect()
    }

    #[test]
    fn parallel_runs_equal_brute_force() {
        // 210 s at 400 Hz with ±1 ms jitter = 84 000 samples: three runs of 32 768, with a gap
        // of 0.5 s across the first run boundary.
        let trot = synthetic_trot(&SyntheticTrotConfig {
            duration_s: 210.0,
            stamp_jitter_s: 0.001,
            noise_m: 0.002,
            ..Default::default()
        })
        .unwrap();
        let gapped = without(trot.feet.foot(Leg::RF), 32_700..32_900);
        assert!(crate::chunks::runs(gapped.len(), 1).len() >= 3);
        let cfg = FootholdConfig::default();
        let slow = windowed_brute_force(&gapped, &cfg);
        let mut fast = Vec::new();
        foothold_indices_into(&gapped, &cfg, &mut fast).unwrap();
        assert_eq!(fast, slow);
        assert!(slow.len() > 10_000, "{}", slow.len());
        assert_eq!(indices(&detect_footholds(&gapped, &cfg).unwrap()), slow);
        // Blocks: the serial scan over the whole trajectory (itself checked against
        // brute force on short ones) equals the parallel runs.
        let cfg = FootholdConfig {
            big_window: BigWindow::Blocks,
            ..Default::default()
        };
        let blocks = big_window_blocks(gapped.stamps(), gapped.points_odom(), cfg.big_window_ns());
        let mut serial = Vec::new();
        scan_paper_run(&gapped, &cfg, &blocks, 0..gapped.len(), |i| serial.push(i));
        foothold_indices_into(&gapped, &cfg, &mut fast).unwrap();
        assert_eq!(fast, serial);
        assert!(serial.len() > 10_000);
    }

    #[test]
    fn gaps_in_the_stamps_are_handled_like_brute_force() {
        // Drop 0.4 s (a whole block of 0.3 s included) from the middle of a trajectory.
        let trot = synthetic_trot(&SyntheticTrotConfig {
            duration_s: 3.0,
            ..Default::default()
        })
        .unwrap();
        let gapped = without(trot.feet.foot(Leg::LH), 400..560);
        let cfg = FootholdConfig {
            big_window_s: 0.3,
            ..Default::default()
        };
        let fast = detect_footholds(&gapped, &cfg).unwrap();
        assert_eq!(indices(&fast), brute_force(&gapped, &cfg));
        assert!(!fast.is_empty());
    }

    #[test]
    fn flat_stance_is_a_foothold_and_swing_is_not() {
        // 2 s at 100 Hz: ground at z = 0 for the first second, then a 0.2 m ramp per second.
        // Paper rule by hand: block 0 (t < 1.5 s) has mean_B = (100·0 + 50·0.1 avg)/150 > 0, so
        // flat samples with complete short windows are footholds; ramp samples change by 0.2 m/s
        // · 0.07 s = 14 mm < 15 mm within W_S but lie above mean_B late in the ramp.
        let stamps: Vec<Stamp> = (0..200).map(|i| Stamp(i * 10_000_000)).collect();
        let points: Vec<[f64; 3]> = (0..200)
            .map(|i| {
                [
                    0.0,
                    0.0,
                    if i < 100 {
                        0.0
                    } else {
                        0.002 * (i - 100) as f64
                    },
                ]
            })
            .collect();
        let traj = FootTrajectory::new(Leg::RF, stamps, points).unwrap();
        let f = detect_footholds(&traj, &FootholdConfig::default()).unwrap();
        let idx = indices(&f);
        // Half window 35 ms at 10 ms spacing: the first evaluated sample is index 4 (t = 40 ms).
        assert_eq!(idx.first(), Some(&4));
        assert!(idx.contains(&99));
        assert!(!idx.iter().any(|&i| i > 190));
        assert_eq!(idx, brute_force(&traj, &FootholdConfig::default()));
    }

    #[test]
    fn invalid_config_is_rejected_and_toml_parses() {
        let traj = FootTrajectory::new(Leg::LF, vec![Stamp(0)], vec![[0.0; 3]]).unwrap();
        let bad = FootholdConfig {
            short_window_s: 0.0,
            ..Default::default()
        };
        assert!(matches!(
            detect_footholds(&traj, &bad),
            Err(FootholdError::InvalidParameter {
                name: "short_window_s",
                ..
            })
        ));
        let cfg: FootholdConfig = toml::from_str("range_threshold_m = 0.02").unwrap();
        assert_eq!(
            cfg,
            FootholdConfig {
                range_threshold_m: 0.02,
                ..Default::default()
            }
        );
        let empty = FootTrajectory::new(Leg::LF, vec![], vec![]).unwrap();
        assert!(
            detect_footholds(&empty, &FootholdConfig::default())
                .unwrap()
                .is_empty()
        );
    }
}
