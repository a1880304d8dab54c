//! ANYmal C-like leg model: forward and analytic inverse kinematics of one HAA–HFE–KFE leg.
//!
//! # Geometry (all in the `base` frame: x forward, y left, z up; metres, radians)
//!
//! Every leg is the same serial chain; the model stores the **left-front (LF)** offsets and
//! mirrors them: x components are multiplied by [`Leg::x_sign`] (−1 for hind legs), y components
//! by [`Leg::y_sign`] (−1 for right legs), z is unchanged. With `Rx`, `Ry` the right-handed
//! rotations about the base x and y axes,
//!
//! ```text
//! p_foot_base = hip + Rx(q_HAA) · ( haa_to_hfe + Ry(q_HFE) · ( hfe_to_kfe + Ry(q_KFE) · kfe_to_foot ) )
//! ```
//!
//! - HAA (hip abduction/adduction) rotates about the base **+x** axis, HFE (hip flexion/extension)
//!   and KFE (knee flexion/extension) about the HAA-rotated **+y** axis; positive angles follow
//!   the right-hand rule. This is exactly the convention of ANYmal's published URDF for all four
//!   legs (its per-leg frame rotations and `axis="-1 0 0"` entries cancel out; checked joint by
//!   joint in `tests/urdf_chain.rs`). Consequence of the mirroring: for the same physical
//!   abduction, left and right HAA angles have opposite signs (URDF limits LF `[-0.72, 0.49]`,
//!   RF `[-0.49, 0.72]` rad), while HFE/KFE signs are shared by left and right legs.
//! - All angles zero: every link hangs straight down (thigh and shank along −z).
//! - `foot` is the **centre of the foot sphere**; the ground contact point is the sphere centre
//!   minus [`LegModel::foot_radius_m`] along the world z axis (see
//!   [`LegModel::contact_in_odom`]).
//!
//! # Default numbers (ANYmal C)
//!
//! From ANYbotics' public `anymal_c_simple_description/urdf/anymal.urdf` (BSD-3-Clause,
//! © 2020 ANYbotics), LF leg:
//!
//! | field | value (m) | URDF source |
//! |---|---|---|
//! | `hip_in_base_m` | (0.2999, 0.104, 0.0) | joint `base_LF_HAA` origin |
//! | `haa_to_hfe_m` | (0.0599, 0.08381, 0.0) | joint `LF_hip_fixed_LF_HFE` origin |
//! | `hfe_to_kfe_m` | (0.0, 0.1003, −0.285) | joint `LF_thigh_fixed_LF_KFE` origin (thigh 0.285 m) |
//! | `kfe_to_foot_m` | (0.08795, 0.01305, −0.31547) | `LF_shank_fixed_LF_FOOT` origin (0.08795, 0.01305, −0.33797) plus the foot collision sphere's origin (0, 0, 0.0225) |
//! | `foot_radius_m` | 0.03 | `LF_FOOT` collision sphere radius |
//!
//! The shank's sagittal length (KFE → sphere centre) is √(0.08795² + 0.31547²) ≈ 0.3275 m. The
//! URDF `*_FOOT` frame (what the authors' `extractFeetTrajsFromRosbag.py` records, notes A1) lies
//! 0.0225 m below the sphere centre along the shank and 0.0075 m above the sole when the shank is
//! vertical.
//!
//! # Inverse kinematics
//!
//! [`LegModel::joints_for_foot`] is closed-form: HAA from the lateral offset (the foot must lie
//! on the plane swept by the HFE/KFE axes at distance `haa_to_hfe.y + hfe_to_kfe.y +
//! kfe_to_foot.y` from the HAA axis; the branch with the foot below the hip is taken), KFE from the
//! law of cosines in the sagittal plane (branch chosen by [`LegModel::knees`], default ANYmal's
//! "X" stance: front knees backward, hind knees forward), then HFE. Targets out of reach are a
//! typed error ([`FootholdError::HipUnreachable`], [`FootholdError::KneeUnreachable`]), never
//! clamped. Angles come back wrapped to [−π, π). Joint limits (URDF: LF/LH HAA [−0.72, 0.49],
//! RF/RH HAA [−0.49, 0.72] rad; HFE/KFE ±3π) are not enforced: the caller decides.

use serde::{Deserialize, Serialize};
use spf_types::Isometry;

use crate::{FootholdError, KneeConfiguration, KneeDirection, Leg, Result};

/// Geometry of an ANYmal C-like quadruped's legs (see the [module docs](self) for the
/// conventions). `Default` is ANYmal C; deserialisable from a TOML `[legs]` section in which
/// missing fields keep their defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LegModel {
    /// Position of the LF HAA joint in the base frame, m (mirrored for the other legs).
    pub hip_in_base_m: [f64; 3],
    /// Offset HAA → HFE joint in the (HAA-rotated) hip frame, LF leg, m.
    pub haa_to_hfe_m: [f64; 3],
    /// Offset HFE → KFE joint in the thigh frame, LF leg, m (the thigh).
    pub hfe_to_kfe_m: [f64; 3],
    /// Offset KFE → foot-sphere centre in the shank frame, LF leg, m (the shank).
    pub kfe_to_foot_m: [f64; 3],
    /// Radius of the spherical foot, m.
    pub foot_radius_m: f64,
    /// Which way the knees point; selects the IK branch.
    pub knees: KneeConfiguration,
}

impl Default for LegModel {
    fn default() -> Self {
        Self::anymal_c()
    }
}

/// Tolerance on the cosine arguments of the IK: targets this close to the workspace boundary
/// are treated as on it (a relative 1e-9 is ~0.3 nm of foot position for ANYmal's links).
const BOUNDARY_TOLERANCE: f64 = 1e-9;

impl LegModel {
    /// ANYmal C (numbers in the [module docs](self)).
    pub fn anymal_c() -> Self {
        Self {
            hip_in_base_m: [0.2999, 0.104, 0.0],
            haa_to_hfe_m: [0.0599, 0.08381, 0.0],
            hfe_to_kfe_m: [0.0, 0.1003, -0.285],
            kfe_to_foot_m: [0.08795, 0.01305, -0.33797 + 0.0225],
            foot_radius_m: 0.03,
            knees: KneeConfiguration::Inward,
        }
    }

    /// Checks that every offset is finite, the thigh and shank have non-zero sagittal length and
    /// the foot radius is ≥ 0.
    ///
    /// # Errors
    /// [`FootholdError::InvalidParameter`] naming the first bad field.
    pub fn validate(&self) -> Result<()> {
        let vectors = [
            ("hip_in_base_m", self.hip_in_base_m),
            ("haa_to_hfe_m", self.haa_to_hfe_m),
            ("hfe_to_kfe_m", self.hfe_to_kfe_m),
            ("kfe_to_foot_m", self.kfe_to_foot_m),
        ];
        for (name, v) in vectors {
            if let Some(&value) = v.iter().find(|c| !c.is_finite()) {
                return Err(FootholdError::InvalidParameter {
                    name,
                    value,
                    expected: "finite",
                });
            }
        }
        let sagittal = [
            ("hfe_to_kfe_m", self.hfe_to_kfe_m),
            ("kfe_to_foot_m", self.kfe_to_foot_m),
        ];
        for (name, v) in sagittal {
            let len = v[0].hypot(v[2]);
            if len <= 1e-6 {
                return Err(FootholdError::InvalidParameter {
                    name,
                    value: len,
                    expected: "x-z length > 1e-6 m",
                });
            }
        }
        if !(self.foot_radius_m >= 0.0 && self.foot_radius_m.is_finite()) {
            return Err(FootholdError::InvalidParameter {
                name: "foot_radius_m",
                value: self.foot_radius_m,
                expected: ">= 0 m and finite",
            });
        }
        Ok(())
    }

    /// Position of `leg`'s HAA joint in the base frame, m.
    pub fn hip_in_base(&self, leg: Leg) -> [f64; 3] {
        mirror(self.hip_in_base_m, leg)
    }

    /// Thigh length in the sagittal plane (HFE → KFE), m.
    pub fn thigh_length_m(&self) -> f64 {
        self.hfe_to_kfe_m[0].hypot(self.hfe_to_kfe_m[2])
    }

    /// Shank length in the sagittal plane (KFE → foot-sphere centre), m.
    pub fn shank_length_m(&self) -> f64 {
        self.kfe_to_foot_m[0].hypot(self.kfe_to_foot_m[2])
    }

    /// Lateral offset of `leg`'s foot from its HAA axis along the HFE axis (signed, + left), m.
    pub fn lateral_offset_m(&self, leg: Leg) -> f64 {
        leg.y_sign() * (self.haa_to_hfe_m[1] + self.hfe_to_kfe_m[1] + self.kfe_to_foot_m[1])
    }

    /// Forward kinematics: foot-sphere centre of `leg` in the base frame, m, from the joint
    /// angles `q = [HAA, HFE, KFE]`, rad. Non-finite angles give a non-finite position.
    pub fn foot_in_base(&self, leg: Leg, q: [f64; 3]) -> [f64; 3] {
        let hip = mirror(self.hip_in_base_m, leg);
        let h = mirror(self.haa_to_hfe_m, leg);
        let t = mirror(self.hfe_to_kfe_m, leg);
        let s = mirror(self.kfe_to_foot_m, leg);
        let k = add(t, rot_y(q[2], s));
        let v = add(h, rot_y(q[1], k));
        add(hip, rot_x(q[0], v))
    }

    /// Forward kinematics: position of `leg`'s KFE joint (the knee) in the base frame, m.
    pub fn knee_in_base(&self, leg: Leg, q: [f64; 3]) -> [f64; 3] {
        let hip = mirror(self.hip_in_base_m, leg);
        let h = mirror(self.haa_to_hfe_m, leg);
        let t = mirror(self.hfe_to_kfe_m, leg);
        add(hip, rot_x(q[0], add(h, rot_y(q[1], t))))
    }

    /// Foot-sphere centre of `leg` in the odom frame: `odom_from_base · foot_in_base(q)`, m.
    pub fn foot_in_odom(&self, odom_from_base: &Isometry, leg: Leg, q: [f64; 3]) -> [f64; 3] {
        let p = self.foot_in_base(leg, q);
        let p = odom_from_base * nalgebra::Point3::new(p[0], p[1], p[2]);
        [p.x, p.y, p.z]
    }

    /// Ground contact point of `leg` in the odom frame: the foot-sphere centre minus
    /// [`LegModel::foot_radius_m`] in odom z (the lowest point of the sphere, which is where it
    /// touches level ground; on a slope of angle θ the true contact is off by
    /// `r·(1 − cos θ)` in height, 0.5 mm at 10° for r = 3 cm), m.
    pub fn contact_in_odom(&self, odom_from_base: &Isometry, leg: Leg, q: [f64; 3]) -> [f64; 3] {
        let mut p = self.foot_in_odom(odom_from_base, leg, q);
        p[2] -= self.foot_radius_m;
        p
    }

    /// Analytic inverse kinematics: joint angles `[HAA, HFE, KFE]` (rad, wrapped to [−π, π))
    /// that put `leg`'s foot-sphere centre at `p_base` (base frame, m), on the knee branch given
    /// by [`LegModel::knees`] and the HAA branch that keeps the foot below the HAA axis in the
    /// hip frame. `foot_in_base(leg, joints_for_foot(leg, p)?) == p` to rounding for every
    /// reachable target (property-tested to < 1 µm).
    ///
    /// # Errors
    /// - [`FootholdError::NonFinite`] for a NaN/infinite target;
    /// - [`FootholdError::HipUnreachable`] when the target is closer to the HAA axis than the
    ///   leg's lateral offset;
    /// - [`FootholdError::KneeUnreachable`] when it is farther from (or closer to) the HFE joint
    ///   than thigh + shank (|thigh − shank|);
    /// - [`FootholdError::InvalidParameter`] if the model fails [`LegModel::validate`].
    pub fn joints_for_foot(&self, leg: Leg, p_base: [f64; 3]) -> Result<[f64; 3]> {
        self.validate()?;
        if p_base.iter().any(|c| !c.is_finite()) {
            return Err(FootholdError::NonFinite {
                what: "foot target",
                index: 0,
            });
        }
        let hip = mirror(self.hip_in_base_m, leg);
        let h = mirror(self.haa_to_hfe_m, leg);
        let t = mirror(self.hfe_to_kfe_m, leg);
        let s = mirror(self.kfe_to_foot_m, leg);
        let d = sub(p_base, hip);

        // 1. HAA: Rx(-q1)·d must have y = lateral offset; take the branch with the foot below.
        let lateral = h[1] + t[1] + s[1];
        let r = d[1].hypot(d[2]);
        let cos_alpha = lateral / r;
        if cos_alpha.is_nan() || cos_alpha.abs() > 1.0 + BOUNDARY_TOLERANCE {
            return Err(FootholdError::HipUnreachable {
                leg,
                distance_m: r,
                min_m: lateral.abs(),
            });
        }
        let q1 = wrap(d[2].atan2(d[1]) + cos_alpha.clamp(-1.0, 1.0).acos());
        let (s1, c1) = q1.sin_cos();
        let v_z = -s1 * d[1] + c1 * d[2];

        // 2. Sagittal plane, as complex numbers u = z + i·x (Ry(θ) multiplies by e^{iθ}):
        //    W = e^{i q2} (T + e^{i q3} S).
        let w = (v_z - h[2], d[0] - h[0]);
        let tc = (t[2], t[0]);
        let sc = (s[2], s[0]);
        let a = tc.0.hypot(tc.1);
        let b = sc.0.hypot(sc.1);
        let w_norm2 = w.0 * w.0 + w.1 * w.1;
        let cos_knee = (w_norm2 - a * a - b * b) / (2.0 * a * b);
        if cos_knee.is_nan() || cos_knee.abs() > 1.0 + BOUNDARY_TOLERANCE {
            return Err(FootholdError::KneeUnreachable {
                leg,
                distance_m: w_norm2.sqrt(),
                min_m: (a - b).abs(),
                max_m: a + b,
            });
        }
        // 3. KFE: q3 = arg T − arg S ± acos(C); the minus branch puts the knee behind the
        //    HFE→foot line (sign of Im(conj(W)·K) with K = e^{i q2} T).
        let delta = cos_knee.clamp(-1.0, 1.0).acos();
        let delta = match self.knees.direction(leg) {
            KneeDirection::Backward => -delta,
            KneeDirection::Forward => delta,
        };
        let q3 = wrap(tc.1.atan2(tc.0) - sc.1.atan2(sc.0) + delta);
        // 4. HFE: rotate K_rel = T + e^{i q3} S onto W.
        let (s3, c3) = q3.sin_cos();
        let k_rel = (tc.0 + c3 * sc.0 - s3 * sc.1, tc.1 + s3 * sc.0 + c3 * sc.1);
        let q2 = wrap(w.1.atan2(w.0) - k_rel.1.atan2(k_rel.0));
        Ok([q1, q2, q3])
    }
}

/// Wraps an angle to [−π, π).
pub(crate) fn wrap(angle: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    (angle + PI).rem_euclid(TAU) - PI
}

fn mirror(v: [f64; 3], leg: Leg) -> [f64; 3] {
    [v[0] * leg.x_sign(), v[1] * leg.y_sign(), v[2]]
}

fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// Right-handed rotation about +x by `angle`.
fn rot_x(angle: f64, v: [f64; 3]) -> [f64; 3] {
    let (s, c) = angle.sin_cos();
    [v[0], c * v[1] - s * v[2], s * v[1] + c * v[2]]
}

/// Right-handed rotation about +y by `angle`.
fn rot_y(angle: f64, v: [f64; 3]) -> [f64; 3] {
    let (s, c) = angle.sin_cos();
    [c * v[0] + s * v[2], v[1], -s * v[0] + c * v[2]]
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
        let d = sub(a, b);
        (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
    }

    /// Angle difference modulo 2π, in [0, π].
    fn angle_diff(a: f64, b: f64) -> f64 {
        wrap(a - b).abs()
    }

    #[test]
    fn zero_angles_stack_the_offsets() {
        // At q = 0 all rotations are identity: foot = sum of the URDF offsets (module table).
        let m = LegModel::default();
        let p = m.foot_in_base(Leg::LF, [0.0; 3]);
        let expected = [
            0.2999 + 0.0599 + 0.0 + 0.08795,
            0.104 + 0.08381 + 0.1003 + 0.01305,
            0.0 + 0.0 - 0.285 - 0.31547,
        ];
        assert!(dist(p, expected) < 1e-12, "{p:?}");
        // Mirroring: RH negates x and y of every offset.
        let p = m.foot_in_base(Leg::RH, [0.0; 3]);
        assert!(
            dist(p, [-expected[0], -expected[1], expected[2]]) < 1e-12,
            "{p:?}"
        );
    }

    #[test]
    fn joint_axes_follow_the_right_hand_rule() {
        let m = LegModel::default();
        let p0 = m.foot_in_base(Leg::LF, [0.0; 3]);
        // Positive HAA about +x swings a left foot (below and left of the axis) outward (+y).
        let p = m.foot_in_base(Leg::LF, [0.1, 0.0, 0.0]);
        assert!(p[1] > p0[1]);
        // Positive HFE about +y swings a hanging foot backward (−x).
        let p = m.foot_in_base(Leg::LF, [0.0, 0.1, 0.0]);
        assert!(p[0] < p0[0]);
        // Same for the right-hind leg: HFE/KFE signs are shared by all legs.
        let p0 = m.foot_in_base(Leg::RH, [0.0; 3]);
        let p = m.foot_in_base(Leg::RH, [0.0, 0.0, 0.1]);
        assert!(p[0] < p0[0]);
    }

    #[test]
    fn nominal_stance_has_inward_knees() {
        // ANYmal C nominal angles (legged_gym's anymal_c config): front HFE 0.4, KFE -0.8;
        // hind HFE -0.4, KFE 0.8. The default IK branch must return them.
        let m = LegModel::default();
        for leg in Leg::ALL {
            let q = if leg.is_front() {
                [0.0, 0.4, -0.8]
            } else {
                [0.0, -0.4, 0.8]
            };
            let p = m.foot_in_base(leg, q);
            let q_ik = m.joints_for_foot(leg, p).unwrap();
            for j in 0..3 {
                assert!(
                    angle_diff(q_ik[j], q[j]) < 1e-9,
                    "{leg:?}: {q_ik:?} vs {q:?}"
                );
            }
            // Knee behind (front) / in front of (hind) the HFE→foot line.
            let knee = m.knee_in_base(leg, q);
            let hip = m.hip_in_base(leg);
            let line_x_at_knee = hip[0] + (p[0] - hip[0]) * (knee[2] - hip[2]) / (p[2] - hip[2]);
            if leg.is_front() {
                assert!(knee[0] < line_x_at_knee, "{leg:?}");
            } else {
                assert!(knee[0] > line_x_at_knee, "{leg:?}");
            }
        }
    }

    #[test]
    fn unreachable_targets_are_typed_errors() {
        let m = LegModel::default();
        let hip = m.hip_in_base(Leg::LF);
        // 2 m below the hip: beyond thigh + shank (0.285 + 0.3275 m).
        let err = m
            .joints_for_foot(Leg::LF, [hip[0], hip[1] + 0.197, hip[2] - 2.0])
            .unwrap_err();
        assert!(
            matches!(err, FootholdError::KneeUnreachable { leg: Leg::LF, .. }),
            "{err}"
        );
        // On the HAA axis: closer than the 0.197 m lateral offset.
        let err = m
            .joints_for_foot(Leg::LF, [hip[0] + 0.1, hip[1], hip[2]])
            .unwrap_err();
        assert!(matches!(err, FootholdError::HipUnreachable { .. }), "{err}");
        let err = m
            .joints_for_foot(Leg::RF, [f64::NAN, 0.0, 0.0])
            .unwrap_err();
        assert!(matches!(err, FootholdError::NonFinite { .. }));
    }

    #[test]
    fn invalid_model_is_rejected() {
        let m = LegModel {
            foot_radius_m: -0.01,
            ..LegModel::default()
        };
        assert!(matches!(
            m.validate(),
            Err(FootholdError::InvalidParameter {
                name: "foot_radius_m",
                ..
            })
        ));
        let m = LegModel {
            hfe_to_kfe_m: [0.0, 0.1, 0.0],
            ..LegModel::default()
        };
        assert!(m.joints_for_foot(Leg::LF, [0.3, 0.3, -0.5]).is_err());
    }

    #[test]
    fn toml_section_overrides_fields() {
        let m: LegModel =
            toml::from_str("foot_radius_m = 0.025\nknees = \"all_backward\"\n").unwrap();
        assert_eq!(m.foot_radius_m, 0.025);
        assert_eq!(m.knees, KneeConfiguration::AllBackward);
        assert_eq!(m.hip_in_base_m, LegModel::anymal_c().hip_in_base_m);
        assert!(toml::from_str::<LegModel>("thigh = 1.0").is_err());
    }

    fn leg_strategy() -> impl Strategy<Value = Leg> {
        prop::sample::select(Leg::ALL.to_vec())
    }

    fn knees_strategy() -> impl Strategy<Value = KneeConfiguration> {
        prop::sample::select(vec![
            KneeConfiguration::Inward,
            KneeConfiguration::Outward,
            KneeConfiguration::AllBackward,
            KneeConfiguration::AllForward,
        ])
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]

        /// FK(IK(FK(q))) = FK(q) to < 1 µm over the joint workspace, and IK recovers q when q is
        /// on the configured knee branch (|δ| ≥ 0.02 rad keeps it away from full extension).
        #[test]
        fn fk_of_ik_reproduces_the_foot(
            leg in leg_strategy(),
            knees in knees_strategy(),
            q1 in -0.7f64..0.7,
            q2 in -2.0f64..2.0,
            delta in 0.02f64..2.8,
        ) {
            let m = LegModel { knees, ..LegModel::default() };
            let t = mirror(m.hfe_to_kfe_m, leg);
            let s = mirror(m.kfe_to_foot_m, leg);
            let delta = match knees.direction(leg) {
                KneeDirection::Backward => -delta,
                KneeDirection::Forward => delta,
            };
            let q3 = wrap(t[0].atan2(t[2]) - s[0].atan2(s[2]) + delta);
            let q = [q1, q2, q3];
            let p = m.foot_in_base(leg, q);
            let q_ik = m.joints_for_foot(leg, p).unwrap();
            let p_back = m.foot_in_base(leg, q_ik);
            prop_assert!(dist(p, p_back) < 1e-6, "p {:?} back {:?}", p, p_back);
            // The angles themselves come back only on the documented HAA branch (foot below
            // the HAA axis in the hip frame); above it the other HAA solution is returned. The
            // other cases are checked above (FK) but not here: a `prop_assume!` rejected about
            // a third of them, and 2000 cases then hit proptest's 1024 global rejects now and
            // then (a flaky CI failure).
            let foot_z_in_hip = m.foot_in_base(leg, [0.0, q2, q3])[2] - m.hip_in_base(leg)[2];
            if foot_z_in_hip < -1e-3 {
                for j in 0..3 {
                    prop_assert!(angle_diff(q_ik[j], q[j]) < 1e-6, "{:?} vs {:?}", q_ik, q);
                }
            }
        }

        /// Any target in a box around the leg either solves (and FK reproduces it to < 1 µm) or
        /// is rejected with an error whose numbers show it is really out of reach.
        #[test]
        fn box_targets_solve_or_are_out_of_reach(
            leg in leg_strategy(),
            dx in -0.8f64..0.8,
            dy in -0.8f64..0.8,
            dz in -0.8f64..0.3,
        ) {
            let m = LegModel::default();
            let hip = m.hip_in_base(leg);
            let p = [hip[0] + dx, hip[1] + dy, hip[2] + dz];
            match m.joints_for_foot(leg, p) {
                Ok(q) => prop_assert!(dist(m.foot_in_base(leg, q), p) < 1e-6),
                Err(FootholdError::HipUnreachable { distance_m, min_m, .. }) => {
                    prop_assert!(distance_m < min_m)
                }
                Err(FootholdError::KneeUnreachable { distance_m, min_m, max_m, .. }) => {
                    prop_assert!(distance_m < min_m || distance_m > max_m)
                }
                Err(e) => prop_assert!(false, "unexpected error {}", e),
            }
        }
    }
}
