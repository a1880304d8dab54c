//! The four legs, their joint names and the knee configuration.

use serde::{Deserialize, Serialize};

/// One of ANYmal's four legs: left/right × front/hind.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum Leg {
    /// Left front.
    LF,
    /// Right front.
    RF,
    /// Left hind.
    LH,
    /// Right hind.
    RH,
}

impl Leg {
    /// All legs in ANYmal's order (LF, RF, LH, RH); [`Leg::index`] is the position in this array.
    pub const ALL: [Leg; 4] = [Leg::LF, Leg::RF, Leg::LH, Leg::RH];

    /// Position of the leg in [`Leg::ALL`].
    pub fn index(self) -> usize {
        match self {
            Leg::LF => 0,
            Leg::RF => 1,
            Leg::LH => 2,
            Leg::RH => 3,
        }
    }

    /// `+1` for front legs, `-1` for hind legs: the factor applied to x offsets of the LF model.
    pub fn x_sign(self) -> f64 {
        match self {
            Leg::LF | Leg::RF => 1.0,
            Leg::LH | Leg::RH => -1.0,
        }
    }

    /// `+1` for left legs, `-1` for right legs: the factor applied to y offsets of the LF model.
    pub fn y_sign(self) -> f64 {
        match self {
            Leg::LF | Leg::LH => 1.0,
            Leg::RF | Leg::RH => -1.0,
        }
    }

    /// True for LF and RF.
    pub fn is_front(self) -> bool {
        self.x_sign() > 0.0
    }

    /// Joint names `[HAA, HFE, KFE]` as ANYmal publishes them in `sensor_msgs/JointState`,
    /// e.g. `["LF_HAA", "LF_HFE", "LF_KFE"]`.
    pub fn joint_names(self) -> [&'static str; 3] {
        match self {
            Leg::LF => ["LF_HAA", "LF_HFE", "LF_KFE"],
            Leg::RF => ["RF_HAA", "RF_HFE", "RF_KFE"],
            Leg::LH => ["LH_HAA", "LH_HFE", "LH_KFE"],
            Leg::RH => ["RH_HAA", "RH_HFE", "RH_KFE"],
        }
    }

    /// Name of the foot frame in ANYmal's URDF, e.g. `LF_FOOT`.
    pub fn foot_frame(self) -> &'static str {
        match self {
            Leg::LF => "LF_FOOT",
            Leg::RF => "RF_FOOT",
            Leg::LH => "LH_FOOT",
            Leg::RH => "RH_FOOT",
        }
    }
}

/// The twelve leg joint names in ANYmal's order (leg-major, then HAA, HFE, KFE).
pub const JOINT_NAMES: [&str; 12] = [
    "LF_HAA", "LF_HFE", "LF_KFE", "RF_HAA", "RF_HFE", "RF_KFE", "LH_HAA", "LH_HFE", "LH_KFE",
    "RH_HAA", "RH_HFE", "RH_KFE",
];

/// Which way one knee points, seen from the side.
///
/// "Backward" means the knee (KFE joint) lies behind the line from the HFE joint to the foot,
/// i.e. the leg looks like `>` when the robot faces right.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum KneeDirection {
    /// Knee behind the hip–foot line.
    Backward,
    /// Knee in front of the hip–foot line.
    Forward,
}

/// Knee configuration of the whole robot; selects the inverse-kinematics branch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum KneeConfiguration {
    /// ANYmal's default "X" stance: front knees point backward, hind knees forward
    /// (ANYmal C nominal joint angles LF_HFE = 0.4, LF_KFE = −0.8, LH_HFE = −0.4,
    /// LH_KFE = 0.8 rad).
    #[default]
    Inward,
    /// "O" stance: front knees forward, hind knees backward.
    Outward,
    /// All four knees point backward (animal-like).
    AllBackward,
    /// All four knees point forward.
    AllForward,
}

impl KneeConfiguration {
    /// Knee direction of `leg` under this configuration.
    pub fn direction(self, leg: Leg) -> KneeDirection {
        use KneeDirection::{Backward, Forward};
        match (self, leg.is_front()) {
            (KneeConfiguration::Inward, true) | (KneeConfiguration::Outward, false) => Backward,
            (KneeConfiguration::Inward, false) | (KneeConfiguration::Outward, true) => Forward,
            (KneeConfiguration::AllBackward, _) => Backward,
            (KneeConfiguration::AllForward, _) => Forward,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn joint_names_follow_leg_order() {
        for leg in Leg::ALL {
            assert_eq!(
                &JOINT_NAMES[3 * leg.index()..3 * leg.index() + 3],
                &leg.joint_names()
            );
        }
    }

    #[test]
    fn inward_knees_are_anymal_x_stance() {
        let c = KneeConfiguration::default();
        assert_eq!(c.direction(Leg::LF), KneeDirection::Backward);
        assert_eq!(c.direction(Leg::RF), KneeDirection::Backward);
        assert_eq!(c.direction(Leg::LH), KneeDirection::Forward);
        assert_eq!(c.direction(Leg::RH), KneeDirection::Forward);
    }
}
