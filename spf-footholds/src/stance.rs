//! Stance phases from foothold samples, and evaluation against a true-contact series.

use serde::{Deserialize, Serialize};
use spf_types::Stamp;

use crate::{Foothold, FootholdError, Leg, Result};

/// A run of foothold samples of one foot: one step's ground contact.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StancePhase {
    /// Foot.
    pub leg: Leg,
    /// Trajectory index of the first foothold sample.
    pub first_index: usize,
    /// Trajectory index of the last foothold sample.
    pub last_index: usize,
    /// Stamp of the first foothold sample.
    pub start: Stamp,
    /// Stamp of the last foothold sample.
    pub end: Stamp,
    /// Number of distinct foothold samples in the phase.
    pub samples: usize,
    /// Mean contact point of those samples, odom frame, m.
    pub mean_position_odom: [f64; 3],
}

/// Groups foothold samples into stance phases, per leg, ordered by (leg, index).
///
/// Samples of the same leg with consecutive trajectory indices belong to one phase; runs whose
/// stamps are at most `max_gap_s` apart (last of one run to first of the next) are merged too,
/// which bridges single samples lost to noise (`0.0` = consecutive samples only). Duplicate
/// samples (the reference mode emits window-boundary samples twice) count once. Accepts the
/// footholds of any number of legs, in any order.
pub fn stance_phases(footholds: &[Foothold], max_gap_s: f64) -> Vec<StancePhase> {
    let mut sorted: Vec<&Foothold> = footholds.iter().collect();
    sorted.sort_by_key(|f| (f.leg, f.index));
    sorted.dedup_by_key(|f| (f.leg, f.index));
    let max_gap_ns = if max_gap_s.is_finite() && max_gap_s > 0.0 {
        (max_gap_s * 1e9).round() as i64
    } else {
        0
    };
    let mut phases: Vec<StancePhase> = Vec::new();
    let mut sums = Vec::new();
    for f in sorted {
        let joins = phases.last().is_some_and(|p| {
            p.leg == f.leg
                && (f.index == p.last_index + 1 || f.stamp.ns() - p.end.ns() <= max_gap_ns)
        });
        if joins {
            let p = phases.last_mut().expect("checked above");
            p.last_index = f.index;
            p.end = f.stamp;
            p.samples += 1;
            let s: &mut [f64; 3] = sums.last_mut().expect("one sum per phase");
            for k in 0..3 {
                s[k] += f.position_odom[k];
            }
        } else {
            phases.push(StancePhase {
                leg: f.leg,
                first_index: f.index,
                last_index: f.index,
                start: f.stamp,
                end: f.stamp,
                samples: 1,
                mean_position_odom: [0.0; 3],
            });
            sums.push(f.position_odom);
        }
    }
    for (p, s) in phases.iter_mut().zip(sums) {
        let n = p.samples as f64;
        p.mean_position_odom = [s[0] / n, s[1] / n, s[2] / n];
    }
    phases
}

/// How well one foot's detected footholds match a true-contact series.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FootholdEvaluation {
    /// Distinct detected foothold samples.
    pub detected_samples: usize,
    /// Of those, samples truly in contact.
    pub true_positive_samples: usize,
    /// `true_positive_samples / detected_samples`; `None` when nothing was detected.
    pub precision: Option<f64>,
    /// Maximal runs of `true` in the truth series.
    pub true_stance_phases: usize,
    /// True stance phases containing at least one detected foothold sample.
    pub detected_stance_phases: usize,
    /// `detected_stance_phases / true_stance_phases`; `None` when the truth has no stance.
    pub recall: Option<f64>,
    /// Stance phases cut by the start or end of the series (not in `true_stance_phases`).
    pub clipped_stance_phases: usize,
}

/// Precision of `leg`'s detected foothold samples and recall of its true stance phases, given
/// `truth_in_contact[i]` = "sample `i` of that foot's trajectory is truly in contact" (e.g. from
/// the simulator's ground truth). Footholds of other legs are ignored; duplicates count once.
/// Stance phases cut by the start or the end of the series (in contact at its first or last
/// sample) are not counted in the recall: the recording holds only part of them, too little for
/// a complete short window; they are reported in `clipped_stance_phases`.
///
/// # Errors
/// [`FootholdError::TruthIndexOutOfRange`] when a foothold of `leg` indexes past the truth.
pub fn evaluate_against_truth(
    footholds: &[Foothold],
    leg: Leg,
    truth_in_contact: &[bool],
) -> Result<FootholdEvaluation> {
    let len = truth_in_contact.len();
    let mut detected = vec![false; len];
    for f in footholds.iter().filter(|f| f.leg == leg) {
        if f.index >= len {
            return Err(FootholdError::TruthIndexOutOfRange {
                index: f.index,
                len,
            });
        }
        detected[f.index] = true;
    }
    let detected_samples = detected.iter().filter(|&&d| d).count();
    let true_positive_samples = detected
        .iter()
        .zip(truth_in_contact)
        .filter(|&(&d, &t)| d && t)
        .count();
    let (mut true_phases, mut hit_phases, mut clipped) = (0, 0, 0);
    let mut i = 0;
    while i < len {
        if !truth_in_contact[i] {
            i += 1;
            continue;
        }
        let start = i;
        while i < len && truth_in_contact[i] {
            i += 1;
        }
        if start == 0 || i == len {
            clipped += 1;
            continue;
        }
        true_phases += 1;
        if detected[start..i].iter().any(|&d| d) {
            hit_phases += 1;
        }
    }
    let ratio = |a: usize, b: usize| (b > 0).then(|| a as f64 / b as f64);
    Ok(FootholdEvaluation {
        detected_samples,
        true_positive_samples,
        precision: ratio(true_positive_samples, detected_samples),
        true_stance_phases: true_phases,
        detected_stance_phases: hit_phases,
        recall: ratio(hit_phases, true_phases),
        clipped_stance_phases: clipped,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fh(leg: Leg, index: usize, z: f64) -> Foothold {
        Foothold {
            leg,
            index,
            stamp: Stamp(index as i64 * 2_500_000),
            position_odom: [0.0, 0.0, z],
        }
    }

    #[test]
    fn consecutive_samples_form_phases() {
        let f = vec![
            fh(Leg::RF, 5, 1.0),
            fh(Leg::LF, 2, 0.1),
            fh(Leg::LF, 3, 0.3),
            fh(Leg::LF, 3, 0.3),
            fh(Leg::LF, 9, 0.5),
        ];
        let p = stance_phases(&f, 0.0);
        assert_eq!(p.len(), 3);
        assert_eq!(
            (p[0].leg, p[0].first_index, p[0].last_index, p[0].samples),
            (Leg::LF, 2, 3, 2)
        );
        assert!((p[0].mean_position_odom[2] - 0.2).abs() < 1e-12); // (0.1 + 0.3) / 2
        assert_eq!((p[1].first_index, p[2].leg), (9, Leg::RF));
        // A 15 ms gap (index 3 → 9 at 2.5 ms) merges with max_gap 0.015 s, not with 0.01 s.
        assert_eq!(stance_phases(&f, 0.015).len(), 2);
        assert_eq!(stance_phases(&f, 0.01).len(), 3);
    }

    #[test]
    fn evaluation_counts_samples_and_phases() {
        // truth: two stance phases [1..=3] and [6..=7]; detections at 2, 3 (true) and 5 (false).
        let truth = [false, true, true, true, false, false, true, true, false];
        let f = vec![
            fh(Leg::LH, 2, 0.0),
            fh(Leg::LH, 3, 0.0),
            fh(Leg::LH, 5, 0.0),
            fh(Leg::RH, 7, 0.0),
        ];
        let e = evaluate_against_truth(&f, Leg::LH, &truth).unwrap();
        assert_eq!((e.detected_samples, e.true_positive_samples), (3, 2));
        assert_eq!(e.precision, Some(2.0 / 3.0));
        assert_eq!((e.true_stance_phases, e.detected_stance_phases), (2, 1));
        assert_eq!(e.recall, Some(0.5));
        let e = evaluate_against_truth(&[], Leg::LF, &[false; 3]).unwrap();
        assert_eq!((e.precision, e.recall), (None, None));
        // Phases cut by either end of the series are not counted in the recall.
        let e = evaluate_against_truth(&[], Leg::LF, &[true, false, true, false, true]).unwrap();
        assert_eq!(
            (e.true_stance_phases, e.clipped_stance_phases, e.recall),
            (1, 2, Some(0.0))
        );
        let err = evaluate_against_truth(&f, Leg::RH, &truth[..4]).unwrap_err();
        assert_eq!(
            err,
            FootholdError::TruthIndexOutOfRange { index: 7, len: 4 }
        );
    }
}
