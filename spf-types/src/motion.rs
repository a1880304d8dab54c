use serde::{Deserialize, Serialize};

use crate::{Isometry, Stamp};

/// `sensor_msgs/JointState`: one sample of named joint positions (rad), velocities (rad/s) and
/// efforts (N·m). `velocity` and `effort` may be empty, as ROS allows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JointState {
    /// Stamp of the header.
    pub stamp: Stamp,
    /// Joint names, e.g. `LF_HAA`.
    pub names: Vec<String>,
    /// Positions, rad.
    pub position: Vec<f64>,
    /// Velocities, rad/s (may be empty).
    pub velocity: Vec<f64>,
    /// Efforts, N·m (may be empty).
    pub effort: Vec<f64>,
}

impl JointState {
    /// Position of the joint called `name`, rad.
    pub fn position_of(&self, name: &str) -> Option<f64> {
        let i = self.names.iter().position(|n| n == name)?;
        self.position.get(i).copied()
    }
}

/// One transform of a `tf2_msgs/TFMessage`: `parent_from_child` at `stamp`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StampedTransform {
    /// Stamp of the header.
    pub stamp: Stamp,
    /// Parent (target) frame, `header.frame_id`.
    pub parent_frame: String,
    /// Child (source) frame, `child_frame_id`.
    pub child_frame: String,
    /// Pose of the child frame in the parent frame (`parent_from_child`), metres.
    pub parent_from_child: Isometry,
}

/// `geometry_msgs/PoseStamped` and `PoseWithCovarianceStamped` (covariance zero for the former).
#[derive(Debug, Clone, PartialEq)]
pub struct PoseStamped {
    /// Stamp of the header.
    pub stamp: Stamp,
    /// Frame the pose is expressed in.
    pub frame_id: String,
    /// `frame_from_body`, metres.
    pub pose: Isometry,
    /// Row-major 6×6 covariance of (x, y, z, rot x, rot y, rot z); all zero when not given.
    pub covariance: [f64; 36],
}

/// `nav_msgs/Odometry`.
#[derive(Debug, Clone, PartialEq)]
pub struct Odometry {
    /// Stamp of the header.
    pub stamp: Stamp,
    /// Frame of the pose (`odom`).
    pub frame_id: String,
    /// Frame of the twist (`base`).
    pub child_frame_id: String,
    /// `frame_from_child`, metres.
    pub pose: Isometry,
    /// Row-major 6×6 pose covariance.
    pub pose_covariance: [f64; 36],
    /// Linear velocity in the child frame, m/s.
    pub linear_velocity: [f64; 3],
    /// Angular velocity in the child frame, rad/s.
    pub angular_velocity: [f64; 3],
    /// Row-major 6×6 twist covariance.
    pub twist_covariance: [f64; 36],
}
