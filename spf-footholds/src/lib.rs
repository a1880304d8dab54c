//! Leg kinematics, foot trajectories and foothold detection (paper III-B.1).
//!
//! `spf-footholds` turns an ANYmal-like robot's joint states and base poses into foot
//! trajectories in the world (`odom`) frame and extracts the footholds — foot samples in ground
//! contact — that `spf-gp` turns into a support surface.
//!
//! # Frames and units
//!
//! `base`: x forward, y left, z up. `odom`: world, z up. Metres, radians, [`spf_types::Stamp`]
//! nanoseconds; detection windows are configured in seconds (paper mode) or samples (reference
//! mode). Leg geometry, joint sign conventions and the knee branch are documented in
//! [`kinematics`]; the foot point is the foot-sphere centre, the contact point the centre minus
//! the foot radius in odom z.
//!
//! # Pipeline
//!
//! 1. [`LegModel`] (ANYmal C by default, TOML-configurable): [`LegModel::foot_in_base`] (FK) and
//!    [`LegModel::joints_for_foot`] (analytic IK, for the simulator).
//! 2. [`foot_trajectories`] / [`foot_trajectories_with`]: joint states + `odom_from_base` poses →
//!    one [`FootTrajectory`] of contact points per leg.
//! 3. [`detect_footholds`] with [`FootholdConfig`] (paper rule, `Default` = paper values), or
//!    [`detect_footholds_reference`] with [`ReferenceFootholdConfig`] (the authors' code,
//!    contact for contact). Both O(N) per foot; `*_into` / `*_indices_into` variants reuse buffers.
//! 4. [`stance_phases`] groups foothold samples into steps; [`evaluate_against_truth`] scores
//!    them against a true-contact series (precision of samples, recall of stance phases).
//!
//! ```
//! use spf_footholds::synthetic::{SyntheticTrotConfig, synthetic_trot};
//! use spf_footholds::{FootholdConfig, Leg, LegModel, detect_footholds, stance_phases};
//!
//! let model = LegModel::default(); // ANYmal C
//! let q = [0.0, 0.4, -0.8]; // LF_HAA, LF_HFE, LF_KFE (rad): nominal stance
//! let p_base = model.foot_in_base(Leg::LF, q);
//! let q_back = model.joints_for_foot(Leg::LF, p_base)?;
//! assert!((q_back[2] - q[2]).abs() < 1e-9);
//!
//! let trot = synthetic_trot(&SyntheticTrotConfig { duration_s: 4.0, ..Default::default() })?;
//! let footholds = detect_footholds(trot.feet.foot(Leg::RH), &FootholdConfig::default())?;
//! let steps = stance_phases(&footholds, 0.05);
//! assert!(steps.len() >= 4); // 4 s of a 0.8 s trot
//! # Ok::<(), spf_footholds::FootholdError>(())
//! ```

/// The paper's foothold rule (windows in seconds), O(N) per foot.
pub mod detect;
/// Leg geometry, forward and analytic inverse kinematics.
pub mod kinematics;
/// The four legs, joint names, knee configuration.
pub mod leg;
/// The authors' sample-count foothold algorithm (reference-compatible mode).
pub mod reference;
/// Stance phases and evaluation against true contacts.
pub mod stance;
/// Seeded synthetic trot trajectories with known stance phases.
pub mod synthetic;
/// Foot trajectories in the odom frame from joint states and base poses.
pub mod trajectory;

mod chunks;
mod edges;
mod error;
mod window;

pub use detect::{
    BigWindow, Foothold, FootholdConfig, detect_footholds, detect_footholds_all,
    detect_footholds_into, foothold_indices_into,
};
pub use error::{FootholdError, Result};
pub use kinematics::LegModel;
pub use leg::{JOINT_NAMES, KneeConfiguration, KneeDirection, Leg};
pub use reference::{
    ReferenceFootholdConfig, detect_footholds_reference, detect_footholds_reference_into,
    reference_foothold_indices_into,
};
pub use stance::{FootholdEvaluation, StancePhase, evaluate_against_truth, stance_phases};
pub use trajectory::{FootTrajectories, FootTrajectory, foot_trajectories, foot_trajectories_with};
