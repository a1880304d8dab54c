//! Reference-compatible foothold extraction: the authors' `GFT.getContactPoints` as described
//! in the reference notes (A2), in O(N).
//!
//! Windows count **samples**, not seconds (500 ≈ 1.25 s and 40 ≈ 0.1 s at ANYmal's 400 Hz), and
//! the rule differs from the paper's in three ways: the small window *starts* at the sample
//! instead of being centred on it, the window **minimum** (not its mean) is compared with the
//! big-window mean, and both comparisons are strict. With `N` samples, `B` = big and `S` = small
//! window, per foot on z only:
//!
//! ```text
//! for k = 0, 1, 2, …:                              big window [B·k, B·k + B)
//!     if B·k + B < N − 1: ref = mean(z[B·k .. B·k + B])   (else keep the previous ref)
//!     for s = B·k ..= B·k + B:                     (inclusive: the boundary sample is visited twice)
//!         if s + S ≥ N − 1: stop
//!         w = z[s .. s + S]
//!         if max(w) − min(w) < r_t and min(w) < ref: emit sample s
//! ```
//!
//! The output is exactly that list, in that order, **including duplicates**: sample `B·(k+1)`
//! is tested once with block `k`'s reference and once with block `k+1`'s, and is emitted once
//! per passing test. The authors' code crashes on trajectories shorter than `B + 2` samples
//! (no reference yet); here that is [`FootholdError::TooShortForReference`].
//!
//! This crate's trajectories hold contact points (sphere centre − radius in world z), while the
//! authors ran the rule on the URDF `*_FOOT` frame, 0.0225 m below the sphere centre along the
//! shank (notes A1): 7.5 mm higher for a vertical shank, varying by a few mm with its tilt. The
//! rule ignores a constant offset; "exactly the reference's contacts" holds for the same input
//! heights (checked against the Python peer in `bench/`).
//!
//! The small-window extrema come from a streaming van Herk / Gil-Werman pass, each block mean
//! from numpy's pairwise summation (so it equals the authors' `np.mean` bit for bit): O(N) time,
//! O(window) scratch memory. Long trajectories are scanned in parallel runs of window starts
//! that begin on big-window boundaries, concatenated in order: the same list as the serial loop.

use serde::{Deserialize, Serialize};

use crate::window::{FixedWindowExtrema, numpy_mean_z};
use crate::{FootTrajectory, Foothold, FootholdError, Result};

/// Parameters of the reference algorithm. `Default` = the authors' code constants (notes A2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReferenceFootholdConfig {
    /// Big window, samples (authors: 500).
    pub big_window_samples: usize,
    /// Small window, samples (authors: 40).
    pub small_window_samples: usize,
    /// Strict height-range threshold, m (authors: 0.015).
    pub range_threshold_m: f64,
}

impl Default for ReferenceFootholdConfig {
    fn default() -> Self {
        Self {
            big_window_samples: 500,
            small_window_samples: 40,
            range_threshold_m: 0.015,
        }
    }
}

impl ReferenceFootholdConfig {
    /// Checks that both windows hold at least one sample and the threshold is finite.
    ///
    /// # Errors
    /// [`FootholdError::InvalidParameter`] naming the first bad field.
    pub fn validate(&self) -> Result<()> {
        for (name, value) in [
            ("big_window_samples", self.big_window_samples),
            ("small_window_samples", self.small_window_samples),
        ] {
            if value == 0 {
                return Err(FootholdError::InvalidParameter {
                    name,
                    value: 0.0,
                    expected: ">= 1 sample",
                });
            }
        }
        if !self.range_threshold_m.is_finite() {
            return Err(FootholdError::InvalidParameter {
                name: "range_threshold_m",
                value: self.range_threshold_m,
                expected: "finite",
            });
        }
        Ok(())
    }
}

/// The reference algorithm's contacts of one foot (see the [module docs](self)); each foothold's
/// position is the sample at the small window's **start**.
///
/// # Errors
/// - [`FootholdError::InvalidParameter`] when `config` fails validation;
/// - [`FootholdError::TooShortForReference`] for fewer than `big_window_samples + 2` samples.
pub fn detect_footholds_reference(
    trajectory: &FootTrajectory,
    config: &ReferenceFootholdConfig,
) -> Result<Vec<Foothold>> {
    let mut out = Vec::new();
    detect_footholds_reference_into(trajectory, config, &mut out)?;
    Ok(out)
}

/// [`detect_footholds_reference`] writing into `out` (cleared first), so that a caller
/// processing many trajectories reuses one allocation.
///
/// # Errors
/// As [`detect_footholds_reference`].
pub fn detect_footholds_reference_into(
    trajectory: &FootTrajectory,
    config: &ReferenceFootholdConfig,
    out: &mut Vec<Foothold>,
) -> Result<()> {
    let (points, stamps, leg) = (
        trajectory.points_odom(),
        trajectory.stamps(),
        trajectory.leg(),
    );
    scan_reference(trajectory, config, out, |s| Foothold {
        leg,
        index: s,
        stamp: stamps[s],
        position_odom: points[s],
    })
}

/// The reference contacts as trajectory sample indices only (`out` cleared first; same order
/// and duplicates as [`detect_footholds_reference`]), for callers that need no positions
/// (evaluation, counting) — 8 bytes per contact instead of a [`Foothold`].
///
/// # Errors
/// As [`detect_footholds_reference`].
pub fn reference_foothold_indices_into(
    trajectory: &FootTrajectory,
    config: &ReferenceFootholdConfig,
    out: &mut Vec<usize>,
) -> Result<()> {
    scan_reference(trajectory, config, out, |s| s)
}

/// The reference loop: `out` (cleared first) receives `make(s)` for every contact in output
/// order. Long trajectories are scanned in parallel runs of window starts that begin on
/// big-window boundaries ([`crate::chunks`]).
fn scan_reference<T: Send>(
    trajectory: &FootTrajectory,
    config: &ReferenceFootholdConfig,
    out: &mut Vec<T>,
    make: impl Fn(usize) -> T + Sync,
) -> Result<()> {
    out.clear();
    config.validate()?;
    let n = trajectory.len();
    let (big, small) = (config.big_window_samples, config.small_window_samples);
    if n < big + 2 {
        return Err(FootholdError::TooShortForReference {
            samples: n,
            required: big + 2,
        });
    }
    // Valid window starts: s + S < N − 1.
    let Some(last_start) = n.checked_sub(small + 2) else {
        return Ok(());
    };
    let runs = crate::chunks::runs(last_start + 1, big);
    crate::chunks::scan_runs(&runs, out, |run, part| {
        scan_reference_run(trajectory.points_odom(), config, run, |s| {
            part.push(make(s))
        });
        Ok(())
    })
}

/// The reference loop over the window starts `run` (beginning at 0 or on a big-window boundary
/// `B·k`; ending at most one past the last valid start); calls `emit(s)` per contact in order.
fn scan_reference_run(
    points: &[[f64; 3]],
    config: &ReferenceFootholdConfig,
    run: std::ops::Range<usize>,
    mut emit: impl FnMut(usize),
) {
    let n = points.len();
    let (big, small) = (config.big_window_samples, config.small_window_samples);
    debug_assert!(run.start.is_multiple_of(big) && run.end + small < n);
    if run.is_empty() {
        return;
    }
    let threshold = config.range_threshold_m;
    let block_mean = |k: usize| -> Option<f64> {
        let first = big * k;
        (first + big < n - 1).then(|| numpy_mean_z(&points[first..first + big]))
    };
    // State at s = run.start. From 0: block 0's reference (it exists because n ≥ B + 2), next
    // boundary B samples ahead. From B·k (k ≥ 1): block k − 1's reference, which exists because
    // B·k is a valid start (B·k < N − 1), and the boundary is this sample.
    let (mut reference, mut next_boundary_in) = match run.start / big {
        0 => (block_mean(0).unwrap_or(f64::NAN), big),
        k => (block_mean(k - 1).unwrap_or(f64::NAN), 0),
    };
    let mut windows = FixedWindowExtrema::over_z(points, small, run.start, run.end - 1);
    while let Some((first, mins, maxs)) = windows.next_chunk() {
        for (j, (&min, &max)) in mins.iter().zip(maxs).enumerate() {
            let s = first + j;
            let range_ok = max - min < threshold;
            if next_boundary_in == 0 {
                next_boundary_in = big;
                // Boundary sample: last of block k − 1's loop, then first of block k's.
                if range_ok && min < reference {
                    emit(s);
                }
                reference = block_mean(s / big).unwrap_or(reference);
            }
            next_boundary_in -= 1;
            if range_ok && min < reference {
                emit(s);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Leg;
    use crate::synthetic::{SyntheticTrotConfig, synthetic_trot};
    use spf_types::Stamp;

    /// The reference algorithm exactly as notes A2 write it: O(N·W), slices rescanned per sample.
    fn brute_force(z: &[f64], cfg: &ReferenceFootholdConfig) -> Vec<usize> {
        let n = z.len();
        let (big, small) = (cfg.big_window_samples, cfg.small_window_samples);
        let mut out = Vec::new();
        let mut reference = None;
        let mut k = 0;
        'outer: while big * k < n {
            if big * k + big < n - 1 {
                // np.mean, as the authors' code computes it (numpy_pairwise_sum is checked
                // against numpy itself in tests/numpy_mean.rs).
                let w = &z[big * k..big * k + big];
                reference = Some((0.0 + crate::window::numpy_pairwise_sum(w)) / big as f64);
            }
            for s in big * k..=big * k + big {
                if s + small >= n - 1 {
                    break 'outer;
                }
                let w = &z[s..s + small];
                let max = w.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                let min = w.iter().copied().fold(f64::INFINITY, f64::min);
                let r = reference.expect("the authors' code crashes here");
                if max - min < cfg.range_threshold_m && min < r {
                    out.push(s);
                }
            }
            k += 1;
        }
        out
    }

    #[test]
    fn linear_time_equals_the_reference_loop() {
        let trot = synthetic_trot(&SyntheticTrotConfig {
            duration_s: 13.0,
            noise_m: 0.002,
            ..Default::default()
        })
        .unwrap();
        let mut duplicates = 0;
        // Lengths around the block arithmetic: N = B + 2 (minimum), N ≡ 0, 1, 41, 42 (mod 500).
        for n in [502, 1000, 1001, 1041, 1042, 2543, 5200] {
            for traj in &trot.feet.feet {
                let cut = FootTrajectory::new(
                    traj.leg(),
                    traj.stamps()[..n].to_vec(),
                    traj.points_odom()[..n].to_vec(),
                )
                .unwrap();
                let z: Vec<f64> = cut.points_odom().iter().map(|p| p[2]).collect();
                let cfg = ReferenceFootholdConfig::default();
                let fast: Vec<usize> = detect_footholds_reference(&cut, &cfg)
                    .unwrap()
                    .iter()
                    .map(|f| f.index)
                    .collect();
                let slow = brute_force(&z, &cfg);
                assert_eq!(fast, slow, "{:?} n = {n}", traj.leg());
                let mut only = vec![usize::MAX]; // cleared by the call
                reference_foothold_indices_into(&cut, &cfg, &mut only).unwrap();
                assert_eq!(only, slow);
                duplicates += fast.windows(2).filter(|w| w[0] == w[1]).count();
            }
        }
        // Stance phases cover some block boundaries, so boundary samples come out twice.
        assert!(duplicates > 0);
        // Other window sizes.
        let traj = trot.feet.foot(Leg::RH);
        let z: Vec<f64> = traj.points_odom().iter().map(|p| p[2]).collect();
        for (big, small) in [(1, 1), (7, 3), (250, 20), (800, 100)] {
            let cfg = ReferenceFootholdConfig {
                big_window_samples: big,
                small_window_samples: small,
                ..Default::default()
            };
            let fast: Vec<usize> = detect_footholds_reference(traj, &cfg)
                .unwrap()
                .iter()
                .map(|f| f.index)
                .collect();
            assert_eq!(fast, brute_force(&z, &cfg), "big {big} small {small}");
        }
    }

    #[test]
    fn parallel_runs_equal_the_reference_loop() {
        // 210 s at 400 Hz = 84 000 samples: three runs of 33 000 window starts (32 768 rounded up
        // to a multiple of B = 500), so two run starts fall on block boundaries.
        let trot = synthetic_trot(&SyntheticTrotConfig {
            duration_s: 210.0,
            noise_m: 0.002,
            ..Default::default()
        })
        .unwrap();
        let cfg = ReferenceFootholdConfig::default();
        let traj = trot.feet.foot(Leg::LF);
        let starts = traj.len() - cfg.small_window_samples - 1;
        let runs = crate::chunks::runs(starts, cfg.big_window_samples);
        assert!(runs.len() >= 3, "{runs:?}");
        let z: Vec<f64> = traj.points_odom().iter().map(|p| p[2]).collect();
        let slow = brute_force(&z, &cfg);
        let mut fast = Vec::new();
        reference_foothold_indices_into(traj, &cfg, &mut fast).unwrap();
        assert_eq!(fast, slow);
        // The loop's duplicates (boundary samples tested with two references) survive the
        // split, and some stance phases cross a run start.
        let dups = |v: &[usize]| v.windows(2).filter(|w| w[0] == w[1]).count();
        assert!(dups(&slow) > 0 && dups(&fast) == dups(&slow));
        let crossing = runs[1..]
            .iter()
            .filter(|r| fast.contains(&(r.start - 1)) && fast.contains(&r.start))
            .count();
        assert!(crossing >= 1, "{runs:?}");
    }

    #[test]
    fn short_trajectories_and_bad_configs_are_errors() {
        let traj = FootTrajectory::new(
            Leg::LF,
            (0..501).map(|i| Stamp(i * 2_500_000)).collect(),
            vec![[0.0; 3]; 501],
        )
        .unwrap();
        let err =
            detect_footholds_reference(&traj, &ReferenceFootholdConfig::default()).unwrap_err();
        assert_eq!(
            err,
            FootholdError::TooShortForReference {
                samples: 501,
                required: 502
            }
        );
        let cfg = ReferenceFootholdConfig {
            small_window_samples: 0,
            ..Default::default()
        };
        assert!(matches!(
            detect_footholds_reference(&traj, &cfg),
            Err(FootholdError::InvalidParameter {
                name: "small_window_samples",
                ..
            })
        ));
        // Flat ground (z = 0 everywhere): range 0 < r_t, but min = ref = 0 is not < ref.
        let cfg = ReferenceFootholdConfig {
            big_window_samples: 100,
            ..Default::default()
        };
        assert!(detect_footholds_reference(&traj, &cfg).unwrap().is_empty());
    }
}
