//! The crate's error type.

use crate::Leg;

/// Errors returned by `spf-footholds`.
///
/// Per-sample outcomes are not errors: a joint-state sample without a base pose is skipped and
/// counted ([`crate::FootTrajectories::skipped_without_pose`]); a sample that fails the foothold
/// rule is simply not a foothold.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum FootholdError {
    /// A configuration or model parameter is outside its valid range.
    #[error("parameter `{name}` = {value} is invalid: expected {expected}")]
    InvalidParameter {
        /// Field name as written in the config file.
        name: &'static str,
        /// Value supplied.
        value: f64,
        /// Human-readable constraint, e.g. "> 0 s".
        expected: &'static str,
    },

    /// The IK target is too close to the HAA axis: the lateral offset of the leg cannot be
    /// realised by any HAA angle.
    #[error(
        "{leg:?} foot target is {distance_m:.4} m from the haa axis, less than the leg's lateral offset {min_m:.4} m"
    )]
    HipUnreachable {
        /// Leg asked for.
        leg: Leg,
        /// Distance of the target from the HAA axis (in the base y-z plane), m.
        distance_m: f64,
        /// Lateral offset of the leg (HAA→foot along the HFE axis), m.
        min_m: f64,
    },

    /// The IK target is outside the annulus the thigh and shank can span.
    #[error(
        "{leg:?} foot target is {distance_m:.4} m from the hfe joint, outside the reachable range [{min_m:.4}, {max_m:.4}] m"
    )]
    KneeUnreachable {
        /// Leg asked for.
        leg: Leg,
        /// Distance of the target from the HFE joint in the leg's sagittal plane, m.
        distance_m: f64,
        /// Shortest reachable distance |thigh − shank|, m.
        min_m: f64,
        /// Longest reachable distance thigh + shank, m.
        max_m: f64,
    },

    /// A joint angle, position or pose component is NaN or infinite.
    #[error("non-finite {what} at sample {index}")]
    NonFinite {
        /// What was non-finite ("joint angle", "foot target", "base pose", "foot position").
        what: &'static str,
        /// Index of the first offending sample (0 for single-value calls).
        index: usize,
    },

    /// A joint-state sample lacks one of the twelve leg joints.
    #[error("joint state {index} (stamp {stamp_ns} ns) has no joint named `{joint}`")]
    MissingJoint {
        /// Joint name looked for, e.g. `LF_KFE`.
        joint: String,
        /// Index of the joint-state sample.
        index: usize,
        /// Its stamp, ns.
        stamp_ns: i64,
    },

    /// Two sequences that must have the same length do not.
    #[error("{what}: expected {expected} entries, got {got}")]
    LengthMismatch {
        /// Which pair of sequences.
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Length supplied.
        got: usize,
    },

    /// Stamps go backwards in time.
    #[error(
        "stamps must be non-decreasing: sample {index} at {stamp_ns} ns follows {previous_ns} ns"
    )]
    UnsortedStamps {
        /// Index of the sample that goes backwards.
        index: usize,
        /// Its stamp, ns.
        stamp_ns: i64,
        /// The stamp before it, ns.
        previous_ns: i64,
    },

    /// The reference (sample-count) algorithm needs one full big window plus two samples; its
    /// big-window mean is undefined on shorter trajectories.
    #[error("reference foothold mode needs at least {required} samples, got {samples}")]
    TooShortForReference {
        /// Samples in the trajectory.
        samples: usize,
        /// Samples required (`big_window_samples + 2`).
        required: usize,
    },

    /// A foothold refers to a sample index the truth series does not have.
    #[error("foothold at sample {index} is outside the truth series of {len} samples")]
    TruthIndexOutOfRange {
        /// Sample index of the foothold.
        index: usize,
        /// Length of the truth series.
        len: usize,
    },
}

/// `Result` with [`FootholdError`] as the default error type.
pub type Result<T, E = FootholdError> = std::result::Result<T, E>;
