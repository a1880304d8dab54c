//! Foot trajectories in the odom frame from joint states and base poses.

use spf_types::{Isometry, JointState, Stamp};

use crate::{FootholdError, Leg, LegModel, Result};

/// Time series of one foot's ground-contact point in the odom frame.
///
/// The point is the foot-sphere centre minus the foot radius in odom z
/// ([`LegModel::contact_in_odom`]), so in stance its z is the ground height. Invariants, checked
/// by [`FootTrajectory::new`]: as many points as stamps, stamps non-decreasing, points finite.
#[derive(Debug, Clone, PartialEq)]
pub struct FootTrajectory {
    leg: Leg,
    stamps: Vec<Stamp>,
    points_odom: Vec<[f64; 3]>,
}

impl FootTrajectory {
    /// A trajectory of `leg`'s contact point, `points_odom[i]` (m, odom) at `stamps[i]`.
    ///
    /// # Errors
    /// [`FootholdError::LengthMismatch`], [`FootholdError::UnsortedStamps`] or
    /// [`FootholdError::NonFinite`] when an invariant fails.
    pub fn new(leg: Leg, stamps: Vec<Stamp>, points_odom: Vec<[f64; 3]>) -> Result<Self> {
        if stamps.len() != points_odom.len() {
            return Err(FootholdError::LengthMismatch {
                what: "foot trajectory points vs stamps",
                expected: stamps.len(),
                got: points_odom.len(),
            });
        }
        check_sorted(&stamps)?;
        if let Some(index) = points_odom
            .iter()
            .position(|p| p.iter().any(|c| !c.is_finite()))
        {
            return Err(FootholdError::NonFinite {
                what: "foot position",
                index,
            });
        }
        Ok(Self {
            leg,
            stamps,
            points_odom,
        })
    }

    /// The leg this foot belongs to.
    pub fn leg(&self) -> Leg {
        self.leg
    }

    /// Sample stamps, non-decreasing.
    pub fn stamps(&self) -> &[Stamp] {
        &self.stamps
    }

    /// Contact points in the odom frame, m, one per stamp.
    pub fn points_odom(&self) -> &[[f64; 3]] {
        &self.points_odom
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.stamps.len()
    }

    /// True when the trajectory has no samples.
    pub fn is_empty(&self) -> bool {
        self.stamps.is_empty()
    }
}

pub(crate) fn check_sorted(stamps: &[Stamp]) -> Result<()> {
    match stamps.windows(2).position(|w| w[1] < w[0]) {
        Some(i) => Err(FootholdError::UnsortedStamps {
            index: i + 1,
            stamp_ns: stamps[i + 1].ns(),
            previous_ns: stamps[i].ns(),
        }),
        None => Ok(()),
    }
}

/// The four feet's trajectories, indexed by [`Leg`].
#[derive(Debug, Clone, PartialEq)]
pub struct FootTrajectories {
    /// Per leg, in [`Leg::ALL`] order.
    pub feet: [FootTrajectory; 4],
    /// Joint-state samples dropped because the pose lookup had no base pose at their stamp.
    pub skipped_without_pose: usize,
}

impl FootTrajectories {
    /// Trajectory of `leg`'s foot.
    pub fn foot(&self, leg: Leg) -> &FootTrajectory {
        &self.feet[leg.index()]
    }
}

impl std::ops::Index<Leg> for FootTrajectories {
    type Output = FootTrajectory;
    fn index(&self, leg: Leg) -> &FootTrajectory {
        self.foot(leg)
    }
}

/// Foot trajectories from joint states and the base pose `odom_from_base[i]` at each
/// `joint_states[i].stamp`.
///
/// # Errors
/// [`FootholdError::LengthMismatch`] when the slices differ in length; otherwise as
/// [`foot_trajectories_with`].
pub fn foot_trajectories(
    joint_states: &[JointState],
    odom_from_base: &[Isometry],
    model: &LegModel,
) -> Result<FootTrajectories> {
    if joint_states.len() != odom_from_base.len() {
        return Err(FootholdError::LengthMismatch {
            what: "base poses vs joint states",
            expected: joint_states.len(),
            got: odom_from_base.len(),
        });
    }
    let mut next = 0;
    foot_trajectories_with(
        joint_states,
        |_| {
            let pose = odom_from_base[next];
            next += 1;
            Some(pose)
        },
        model,
    )
}

/// Foot trajectories from joint states and a base-pose lookup `odom_from_base(stamp)` (e.g. an
/// interpolating TF buffer), called once per joint state in order. Samples for which the lookup
/// returns `None` are skipped and counted in [`FootTrajectories::skipped_without_pose`].
///
/// Joint positions are looked up by name ([`crate::JOINT_NAMES`]); the name→index mapping of the
/// previous sample is reused while the names stay in the same places, so the cost is O(N).
///
/// # Errors
/// - [`FootholdError::MissingJoint`] naming the first joint a sample lacks (or whose position
///   entry is missing);
/// - [`FootholdError::NonFinite`] for a NaN/infinite joint angle or base pose;
/// - [`FootholdError::UnsortedStamps`] when stamps go backwards;
/// - [`FootholdError::InvalidParameter`] when `model` fails [`LegModel::validate`].
pub fn foot_trajectories_with<F>(
    joint_states: &[JointState],
    mut odom_from_base: F,
    model: &LegModel,
) -> Result<FootTrajectories>
where
    F: FnMut(Stamp) -> Option<Isometry>,
{
    model.validate()?;
    let mut stamps = Vec::with_capacity(joint_states.len());
    let mut points: [Vec<[f64; 3]>; 4] =
        std::array::from_fn(|_| Vec::with_capacity(joint_states.len()));
    let mut skipped = 0;
    let mut columns: Option<[usize; 12]> = None;
    for (index, state) in joint_states.iter().enumerate() {
        let cols = match columns {
            Some(c) if same_layout(state, &c) => c,
            _ => {
                let c = resolve_columns(state, index)?;
                columns = Some(c);
                c
            }
        };
        let Some(pose) = odom_from_base(state.stamp) else {
            skipped += 1;
            continue;
        };
        if !pose_is_finite(&pose) {
            return Err(FootholdError::NonFinite {
                what: "base pose",
                index,
            });
        }
        for leg in Leg::ALL {
            let j = 3 * leg.index();
            let q = [
                state.position[cols[j]],
                state.position[cols[j + 1]],
                state.position[cols[j + 2]],
            ];
            if q.iter().any(|a| !a.is_finite()) {
                return Err(FootholdError::NonFinite {
                    what: "joint angle",
                    index,
                });
            }
            points[leg.index()].push(model.contact_in_odom(&pose, leg, q));
        }
        stamps.push(state.stamp);
    }
    check_sorted(&stamps)?;
    let [lf, rf, lh, rh] = points;
    let feet = [
        FootTrajectory {
            leg: Leg::LF,
            stamps: stamps.clone(),
            points_odom: lf,
        },
        FootTrajectory {
            leg: Leg::RF,
            stamps: stamps.clone(),
            points_odom: rf,
        },
        FootTrajectory {
            leg: Leg::LH,
            stamps: stamps.clone(),
            points_odom: lh,
        },
        FootTrajectory {
            leg: Leg::RH,
            stamps,
            points_odom: rh,
        },
    ];
    Ok(FootTrajectories {
        feet,
        skipped_without_pose: skipped,
    })
}

fn same_layout(state: &JointState, cols: &[usize; 12]) -> bool {
    crate::JOINT_NAMES
        .iter()
        .zip(cols)
        .all(|(name, &c)| state.names.get(c).is_some_and(|n| n == name) && c < state.position.len())
}

fn resolve_columns(state: &JointState, index: usize) -> Result<[usize; 12]> {
    let mut cols = [0; 12];
    for (slot, name) in cols.iter_mut().zip(crate::JOINT_NAMES) {
        match state.names.iter().position(|n| n == name) {
            Some(c) if c < state.position.len() => *slot = c,
            _ => {
                return Err(FootholdError::MissingJoint {
                    joint: name.to_string(),
                    index,
                    stamp_ns: state.stamp.ns(),
                });
            }
        }
    }
    Ok(cols)
}

fn pose_is_finite(pose: &Isometry) -> bool {
    pose.translation.vector.iter().all(|c| c.is_finite())
        && pose.rotation.coords.iter().all(|c| c.is_finite())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    fn state(stamp_ns: i64, names: &[&str], q: &[f64]) -> JointState {
        JointState {
            stamp: Stamp(stamp_ns),
            names: names.iter().map(|n| n.to_string()).collect(),
            position: q.to_vec(),
            velocity: vec![],
            effort: vec![],
        }
    }

    #[test]
    fn ik_joint_states_reproduce_world_feet() {
        // A tilted, moving base; feet targets fixed on the ground in odom. IK (base frame) →
        // joint states → foot_trajectories (FK + pose) must give the targets back to < 1 µm.
        let model = LegModel::default();
        let targets = [
            [0.45, 0.3, -0.03],
            [0.45, -0.3, -0.03],
            [-0.45, 0.3, 0.02],
            [-0.45, -0.3, 0.0],
        ];
        let mut states = Vec::new();
        let mut poses = Vec::new();
        for i in 0..50 {
            let t = f64::from(i) * 0.0025;
            let pose = Isometry::from_parts(
                Translation3::new(0.1 * t, 0.02 * t, 0.52 + 0.01 * t),
                UnitQuaternion::from_euler_angles(0.05, -0.04 + 0.1 * t, 0.3),
            );
            let mut names = Vec::new();
            let mut q = Vec::new();
            // Joint order deliberately reversed: lookup is by name.
            for leg in Leg::ALL.iter().rev() {
                let mut p = targets[leg.index()];
                p[2] += model.foot_radius_m; // contact point → sphere centre
                let p_base = pose.inverse() * nalgebra::Point3::from(p);
                let angles = model
                    .joints_for_foot(*leg, [p_base.x, p_base.y, p_base.z])
                    .unwrap();
                for (name, a) in leg.joint_names().iter().zip(angles).rev() {
                    names.push(*name);
                    q.push(a);
                }
            }
            states.push(state(i64::from(i) * 2_500_000, &names, &q));
            poses.push(pose);
        }
        let feet = foot_trajectories(&states, &poses, &model).unwrap();
        assert_eq!(feet.skipped_without_pose, 0);
        for leg in Leg::ALL {
            let traj = &feet[leg];
            assert_eq!(traj.len(), 50);
            for p in traj.points_odom() {
                let e = (0..3)
                    .map(|k| (p[k] - targets[leg.index()][k]).powi(2))
                    .sum::<f64>();
                assert!(e.sqrt() < 1e-6, "{leg:?}: {p:?}");
            }
        }
    }

    #[test]
    fn missing_joint_is_named() {
        let mut names: Vec<&str> = crate::JOINT_NAMES.to_vec();
        names.retain(|n| *n != "RH_HFE");
        let s = state(7, &names, &[0.0; 11]);
        let err =
            foot_trajectories(&[s], &[Isometry::identity()], &LegModel::default()).unwrap_err();
        assert_eq!(
            err,
            FootholdError::MissingJoint {
                joint: "RH_HFE".into(),
                index: 0,
                stamp_ns: 7
            }
        );
        assert!(err.to_string().contains("RH_HFE"));
        // A name without a position entry is missing too.
        let s = state(8, &crate::JOINT_NAMES, &[0.0; 11]);
        let err =
            foot_trajectories(&[s], &[Isometry::identity()], &LegModel::default()).unwrap_err();
        assert!(matches!(err, FootholdError::MissingJoint { ref joint, .. } if joint == "RH_KFE"));
    }

    #[test]
    fn lookup_without_pose_skips_and_bad_input_errors() {
        let model = LegModel::default();
        let states: Vec<_> = (0..4)
            .map(|i| state(i * 10, &crate::JOINT_NAMES, &[0.0; 12]))
            .collect();
        let feet =
            foot_trajectories_with(&states, |t| (t.ns() != 20).then(Isometry::identity), &model)
                .unwrap();
        assert_eq!(feet.skipped_without_pose, 1);
        assert_eq!(feet[Leg::LF].stamps(), &[Stamp(0), Stamp(10), Stamp(30)]);
        // q = 0: contact = sum of offsets − radius (kinematics module table).
        let z = feet[Leg::RH].points_odom()[0][2];
        assert!((z - (-0.285 - 0.31547 - 0.03)).abs() < 1e-12);

        let err = foot_trajectories(&states, &[Isometry::identity()], &model).unwrap_err();
        assert!(matches!(
            err,
            FootholdError::LengthMismatch {
                expected: 4,
                got: 1,
                ..
            }
        ));
        let backwards = vec![states[1].clone(), states[0].clone()];
        let err = foot_trajectories(&backwards, &[Isometry::identity(); 2], &model).unwrap_err();
        assert!(matches!(
            err,
            FootholdError::UnsortedStamps { index: 1, .. }
        ));
        let mut nan = states[0].clone();
        nan.position[4] = f64::NAN;
        let err = foot_trajectories(&[nan], &[Isometry::identity()], &model).unwrap_err();
        assert!(matches!(
            err,
            FootholdError::NonFinite {
                what: "joint angle",
                index: 0
            }
        ));
    }
}
