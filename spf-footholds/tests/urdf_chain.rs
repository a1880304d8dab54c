//! Checks `LegModel::foot_in_base` against the joint chain of ANYbotics' public ANYmal C URDF
//! (`anymal_c_simple_description/urdf/anymal.urdf`, BSD-3-Clause), composed joint by joint with
//! nalgebra exactly as the URDF writes it: fixed-joint `origin xyz/rpy` (rpy = Rz·Ry·Rx) and
//! revolute joints about their `axis` (some are `-1 0 0`). Every number below is copied from that
//! file; the foot point is the `*_FOOT` frame plus the foot collision sphere origin (0, 0, 0.0225).

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use spf_footholds::{Leg, LegModel};

/// One URDF joint: `origin xyz`, `origin rpy`, and for revolute joints the `axis`.
struct Joint {
    xyz: [f64; 3],
    rpy: [f64; 3],
    axis: Option<[f64; 3]>,
}

const A: f64 = 2.61799387799;
#[allow(clippy::approx_constant)] // the URDF's own 11-digit rounding, kept verbatim
const H: f64 = 1.57079632679;
#[allow(clippy::approx_constant)] // the URDF's own 11-digit rounding, kept verbatim
const P: f64 = 3.14159265359;

fn fixed(xyz: [f64; 3], rpy: [f64; 3]) -> Joint {
    Joint {
        xyz,
        rpy,
        axis: None,
    }
}

fn revolute(axis: [f64; 3]) -> Joint {
    Joint {
        xyz: [0.0; 3],
        rpy: [0.0; 3],
        axis: Some(axis),
    }
}

/// The chain base → foot-sphere centre of `leg`, joints in URDF order.
fn chain(leg: Leg) -> Vec<Joint> {
    let sphere = fixed([0.0, 0.0, 0.0225], [0.0; 3]);
    match leg {
        Leg::LF => vec![
            fixed([0.2999, 0.104, 0.0], [A, 0.0, 0.0]), // base_LF_HAA
            revolute([1.0, 0.0, 0.0]),                  // LF_HAA
            fixed([0.0; 3], [-A, 0.0, 0.0]),            // LF_HIP_LF_hip_fixed
            fixed([0.0599, 0.08381, 0.0], [0.0, 0.0, H]), // LF_hip_fixed_LF_HFE
            revolute([1.0, 0.0, 0.0]),                  // LF_HFE
            fixed([0.0; 3], [0.0, 0.0, -H]),            // LF_THIGH_LF_thigh_fixed
            fixed([0.0, 0.1003, -0.285], [0.0, 0.0, H]), // LF_thigh_fixed_LF_KFE
            revolute([1.0, 0.0, 0.0]),                  // LF_KFE
            fixed([0.0; 3], [0.0, 0.0, -H]),            // LF_shank_LF_shank_fixed
            fixed([0.08795, 0.01305, -0.33797], [0.0; 3]), // LF_shank_fixed_LF_FOOT
            sphere,
        ],
        Leg::RF => vec![
            fixed([0.2999, -0.104, 0.0], [-A, 0.0, 0.0]),
            revolute([1.0, 0.0, 0.0]),
            fixed([0.0; 3], [A, 0.0, 0.0]),
            fixed([0.0599, -0.08381, 0.0], [0.0, 0.0, -H]),
            revolute([-1.0, 0.0, 0.0]),
            fixed([0.0; 3], [0.0, 0.0, H]),
            fixed([0.0, -0.1003, -0.285], [0.0, 0.0, -H]),
            revolute([-1.0, 0.0, 0.0]),
            fixed([0.0; 3], [0.0, 0.0, H]),
            fixed([0.08795, -0.01305, -0.33797], [0.0; 3]),
            sphere,
        ],
        Leg::LH => vec![
            fixed([-0.2999, 0.104, 0.0], [-A, 0.0, -P]),
            revolute([-1.0, 0.0, 0.0]),
            fixed([0.0; 3], [-A, 0.0, -P]),
            fixed([-0.0599, 0.08381, 0.0], [0.0, 0.0, H]),
            revolute([1.0, 0.0, 0.0]),
            fixed([0.0; 3], [0.0, 0.0, -H]),
            fixed([0.0, 0.1003, -0.285], [0.0, 0.0, H]),
            revolute([1.0, 0.0, 0.0]),
            fixed([0.0; 3], [0.0, 0.0, -H]),
            fixed([-0.08795, 0.01305, -0.33797], [0.0; 3]),
            sphere,
        ],
        Leg::RH => vec![
            fixed([-0.2999, -0.104, 0.0], [A, 0.0, -P]),
            revolute([-1.0, 0.0, 0.0]),
            fixed([0.0; 3], [A, 0.0, -P]),
            fixed([-0.0599, -0.08381, 0.0], [0.0, 0.0, -H]),
            revolute([-1.0, 0.0, 0.0]),
            fixed([0.0; 3], [0.0, 0.0, H]),
            fixed([0.0, -0.1003, -0.285], [0.0, 0.0, -H]),
            revolute([-1.0, 0.0, 0.0]),
            fixed([0.0; 3], [0.0, 0.0, H]),
            fixed([-0.08795, -0.01305, -0.33797], [0.0; 3]),
            sphere,
        ],
    }
}

fn urdf_foot(leg: Leg, q: [f64; 3]) -> Vector3<f64> {
    let mut pose = Isometry3::identity();
    let mut next_q = q.iter();
    for joint in chain(leg) {
        let step = match joint.axis {
            None => Isometry3::from_parts(
                Translation3::new(joint.xyz[0], joint.xyz[1], joint.xyz[2]),
                UnitQuaternion::from_euler_angles(joint.rpy[0], joint.rpy[1], joint.rpy[2]),
            ),
            Some(axis) => {
                let angle = *next_q.next().expect("three revolute joints");
                let axis = nalgebra::Unit::new_normalize(Vector3::from(axis));
                Isometry3::from_parts(
                    Translation3::identity(),
                    UnitQuaternion::from_axis_angle(&axis, angle),
                )
            }
        };
        pose *= step;
    }
    pose.translation.vector
}

#[test]
fn model_matches_the_published_urdf_chain() {
    let model = LegModel::anymal_c();
    // A deterministic sweep of joint angles (no RNG needed): a 7×7×7 grid per leg.
    let values = [-1.2, -0.8, -0.3, 0.0, 0.25, 0.7, 1.1];
    for leg in Leg::ALL {
        for &a in &values {
            for &b in &values {
                for &c in &values {
                    let q = [a * 0.5, b, c * 1.5];
                    let ours = model.foot_in_base(leg, q);
                    let urdf = urdf_foot(leg, q);
                    let err = (Vector3::from(ours) - urdf).norm();
                    // The URDF's rounded π/2 and 150° (11 digits) limit agreement to ~1e-11 m.
                    assert!(err < 1e-9, "{leg:?} q={q:?}: ours {ours:?} urdf {urdf:?}");
                }
            }
        }
    }
}
