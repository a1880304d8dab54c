//! The robot: a trot along the world's path with terrain-following base, footholds on the
//! support surface and swing arcs above it; joint angles from `spf-footholds`' analytic IK.

use nalgebra::{Point3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use spf_footholds::{Leg, LegModel};
use spf_types::Isometry;

use crate::World;
use crate::error::{Result, check_positive, check_range};
use crate::rng::{hash3, unit_f64};

/// Trot parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GaitConfig {
    /// Gait cycle period, seconds.
    pub period_s: f64,
    /// Fraction of the cycle each foot is in stance (> 0.5: both diagonal pairs overlap).
    pub duty_factor: f64,
    /// Range of the swing apex above the support surface, metres (drawn per step).
    pub swing_apex_m: [f64; 2],
    /// Base height above the mean support height under the feet, metres.
    pub base_height_m: f64,
    /// Vertical bob of the base at twice the gait frequency, metres.
    pub bob_m: f64,
    /// Roll sway at the gait frequency, degrees.
    pub sway_deg: f64,
    /// Leg geometry (must match the recorder's kinematics).
    pub legs: LegModel,
}

impl Default for GaitConfig {
    fn default() -> Self {
        GaitConfig {
            // ANYmal's trot: about 0.8 s cycles with a duty factor near 0.6.
            period_s: 0.8,
            duty_factor: 0.6,
            swing_apex_m: [0.08, 0.12],
            base_height_m: 0.5,
            bob_m: 0.008,
            sway_deg: 0.8,
            legs: LegModel::anymal_c(),
        }
    }
}

impl GaitConfig {
    /// Check the settings.
    ///
    /// # Errors
    /// [`crate::SimError::InvalidParameter`] naming the first bad field.
    pub fn validate(&self) -> Result<()> {
        check_positive("gait.period_s", self.period_s)?;
        check_range("gait.duty_factor", self.duty_factor, 0.3, 0.95, "0.3..0.95")?;
        check_range(
            "gait.swing_apex_m",
            self.swing_apex_m[0],
            0.0,
            0.5,
            "0..0.5 m",
        )?;
        check_range(
            "gait.swing_apex_m",
            self.swing_apex_m[1],
            self.swing_apex_m[0],
            0.5,
            "ordered, ..0.5 m",
        )?;
        check_range(
            "gait.base_height_m",
            self.base_height_m,
            0.1,
            1.5,
            "0.1..1.5 m",
        )?;
        check_range("gait.bob_m", self.bob_m, 0.0, 0.1, "0..0.1 m")?;
        check_range("gait.sway_deg", self.sway_deg, 0.0, 10.0, "0..10°")?;
        self.legs
            .validate()
            .map_err(|_| crate::SimError::InvalidParameter {
                name: "gait.legs",
                value: f64::NAN,
                expected: "a valid spf_footholds::LegModel",
            })
    }
}

/// The robot's true state at one instant.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotState {
    /// Time since the simulation start, seconds.
    pub t_s: f64,
    /// Base pose in the world (`odom_from_base`).
    pub odom_from_base: Isometry,
    /// Linear velocity of the base in the base frame, m/s.
    pub linear_velocity_base: [f64; 3],
    /// Angular velocity of the base in the base frame, rad/s.
    pub angular_velocity_base: [f64; 3],
    /// Foot-sphere centres in the world (the point `spf_footholds::LegModel::foot_in_odom`
    /// returns), legs in the order LF, RF, LH, RH, metres.
    pub feet_world: [[f64; 3]; 4],
    /// Lowest points of the foot spheres (soles) in the world; in stance exactly on the support
    /// surface, metres.
    pub soles_world: [[f64; 3]; 4],
    /// Foot-sphere centres in the base frame, metres.
    pub feet_base: [[f64; 3]; 4],
    /// True contact state per leg.
    pub contact: [bool; 4],
    /// Joint angles (rad) in `spf_footholds::JOINT_NAMES` order from the analytic IK, or `None`
    /// if some foot was out of reach.
    pub joint_positions: Option<[f64; 12]>,
}

/// Trot generator over a world's path.
#[derive(Debug, Clone)]
pub struct Gait {
    cfg: GaitConfig,
    seed: u64,
    /// Nominal foot (x, y) in the base frame per leg.
    nominal: [[f64; 2]; 4],
}

/// Phase offsets of the legs LF, RF, LH, RH in a trot (diagonal pairs together).
const PHASE: [f64; 4] = [0.0, 0.5, 0.5, 0.0];

fn min_jerk(s: f64) -> f64 {
    s * s * s * (10.0 + s * (-15.0 + 6.0 * s))
}

impl Gait {
    /// A trot with `cfg`, per-step randomness from `seed`.
    pub fn new(cfg: GaitConfig, seed: u64) -> Self {
        let m = &cfg.legs;
        let nominal = Leg::ALL.map(|leg| {
            let hip = m.hip_in_base(leg);
            [
                hip[0] + leg.x_sign() * m.haa_to_hfe_m[0],
                hip[1] + m.lateral_offset_m(leg),
            ]
        });
        Gait { cfg, seed, nominal }
    }

    /// The configuration.
    pub fn config(&self) -> &GaitConfig {
        &self.cfg
    }

    /// Base pose at time `t_s` (terrain-following; independent of the feet).
    pub fn odom_from_base(&self, world: &World, t_s: f64) -> Isometry {
        let pp = world.path().pose_at_time(t_s);
        let (sy, cy) = pp.yaw.sin_cos();
        // Least-squares plane through the support heights under the nominal feet.
        let (mut a, mut sxz, mut sxx, mut syz, mut syy) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for n in &self.nominal {
            let (x, y) = (
                pp.xy[0] + cy * n[0] - sy * n[1],
                pp.xy[1] + sy * n[0] + cy * n[1],
            );
            let z = world.support_height(x, y);
            a += 0.25 * z;
            sxz += n[0] * z;
            sxx += n[0] * n[0];
            syz += n[1] * z;
            syy += n[1] * n[1];
        }
        // Mean of the nominal feet's x, y is zero by symmetry, so the slopes decouple.
        let (b, c) = (sxz / sxx, syz / syy);
        let w = std::f64::consts::TAU / self.cfg.period_s;
        let pitch = -b.atan();
        let roll = c.atan() + self.cfg.sway_deg.to_radians() * (w * t_s).sin();
        let z = a + self.cfg.base_height_m + self.cfg.bob_m * (2.0 * w * t_s).cos();
        let rot = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), pp.yaw)
            * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), pitch)
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), roll);
        Isometry::from_parts(Translation3::new(pp.xy[0], pp.xy[1], z), rot)
    }

    /// Sole (contact point) of leg `l` during its stance number `k`: under the nominal foot at
    /// mid-stance, on the support surface.
    fn foothold(&self, world: &World, l: usize, k: i64) -> [f64; 3] {
        let t_mid = (k as f64 - PHASE[l] + 0.5 * self.cfg.duty_factor) * self.cfg.period_s;
        let pp = world.path().pose_at_time(t_mid);
        let (sy, cy) = pp.yaw.sin_cos();
        let n = self.nominal[l];
        let (x, y) = (
            pp.xy[0] + cy * n[0] - sy * n[1],
            pp.xy[1] + sy * n[0] + cy * n[1],
        );
        [x, y, world.support_height(x, y)]
    }

    /// The full robot state at `t_s`.
    pub fn state(&self, world: &World, t_s: f64) -> RobotState {
        let odom_from_base = self.odom_from_base(world, t_s);
        let base_from_odom = odom_from_base.inverse();
        let r = self.cfg.legs.foot_radius_m;
        let mut soles = [[0.0; 3]; 4];
        let mut contact = [false; 4];
        let duty = self.cfg.duty_factor;
        for l in 0..4 {
            let c = t_s / self.cfg.period_s + PHASE[l];
            let k = c.floor();
            let f = c - k;
            let k = k as i64;
            if f < duty {
                soles[l] = self.foothold(world, l, k);
                contact[l] = true;
            } else {
                let s = (f - duty) / (1.0 - duty);
                let (p0, p1) = (self.foothold(world, l, k), self.foothold(world, l, k + 1));
                let m = min_jerk(s);
                let (x, y) = (p0[0] + m * (p1[0] - p0[0]), p0[1] + m * (p1[1] - p0[1]));
                let [lo, hi] = self.cfg.swing_apex_m;
                let apex = lo + (hi - lo) * unit_f64(hash3(self.seed, l as i64, k, 0x5717));
                let bump = apex * 16.0 * s * s * (1.0 - s) * (1.0 - s);
                let z = (p0[2] + m * (p1[2] - p0[2]) + bump).max(world.support_height(x, y) + bump);
                soles[l] = [x, y, z];
            }
        }
        let feet_world = soles.map(|p| [p[0], p[1], p[2] + r]);
        let feet_base = feet_world.map(|p| {
            let q = base_from_odom * Point3::new(p[0], p[1], p[2]);
            [q.x, q.y, q.z]
        });
        let mut joints = [0.0; 12];
        let mut ok = true;
        for (l, leg) in Leg::ALL.into_iter().enumerate() {
            match self.cfg.legs.joints_for_foot(leg, feet_base[l]) {
                Ok(q) => joints[3 * l..3 * l + 3].copy_from_slice(&q),
                Err(_) => ok = false,
            }
        }
        // Base twist by central differences of the pose (h = 1 ms: O(h²) ≈ 1e-6 relative).
        let h = 1e-3;
        let (a, b) = (
            self.odom_from_base(world, t_s - h),
            self.odom_from_base(world, t_s + h),
        );
        let v_odom = (b.translation.vector - a.translation.vector) / (2.0 * h);
        let v_base = odom_from_base.rotation.inverse() * v_odom;
        let w_rot = (a.rotation.inverse() * b.rotation).scaled_axis() / (2.0 * h);
        RobotState {
            t_s,
            odom_from_base,
            linear_velocity_base: [v_base.x, v_base.y, v_base.z],
            angular_velocity_base: [w_rot.x, w_rot.y, w_rot.z],
            feet_world,
            soles_world: soles,
            feet_base,
            contact,
            joint_positions: ok.then_some(joints),
        }
    }
}
