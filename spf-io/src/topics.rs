//! Topic auto-detection by message type, with explicit remapping from the `[io.topics]` section
//! of `spf.toml`.

use serde::Deserialize;

use crate::error::{IoError, Result};

/// The `[io.topics]` section: explicit topic names (each optional; missing ones are detected).
#[derive(Debug, Clone, Default, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TopicConfig {
    /// LiDAR point cloud (`sensor_msgs/PointCloud2`).
    pub points: Option<String>,
    /// Camera image (`sensor_msgs/Image` or `CompressedImage`).
    pub image: Option<String>,
    /// Camera info (`sensor_msgs/CameraInfo`).
    pub camera_info: Option<String>,
    /// Joint states (`sensor_msgs/JointState`).
    pub joint_states: Option<String>,
    /// Dynamic TF.
    pub tf: Option<String>,
    /// Static TF.
    pub tf_static: Option<String>,
    /// Odometry (`nav_msgs/Odometry`), optional.
    pub odometry: Option<String>,
}

impl TopicConfig {
    /// Parse the `[io.topics]` table of a TOML document (an absent table gives the default).
    pub fn from_toml(text: &str) -> Result<Self> {
        #[derive(Deserialize)]
        struct Root {
            io: Option<IoSection>,
        }
        #[derive(Deserialize)]
        struct IoSection {
            topics: Option<TopicConfig>,
        }
        let root: Root =
            toml::from_str(text).map_err(|e| IoError::Config(format!("[io.topics]: {e}")))?;
        Ok(root.io.and_then(|i| i.topics).unwrap_or_default())
    }
}

/// What a stream is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StreamRole {
    /// LiDAR cloud.
    Points,
    /// Camera image.
    Image,
    /// Camera info.
    CameraInfo,
    /// Joint states.
    JointStates,
    /// Dynamic TF.
    Tf,
    /// Static TF.
    TfStatic,
    /// Odometry.
    Odometry,
}

impl StreamRole {
    /// The message types that can serve this role.
    pub fn types(self) -> &'static [&'static str] {
        match self {
            StreamRole::Points => &["sensor_msgs/PointCloud2"],
            StreamRole::Image => &["sensor_msgs/Image", "sensor_msgs/CompressedImage"],
            StreamRole::CameraInfo => &["sensor_msgs/CameraInfo"],
            StreamRole::JointStates => &["sensor_msgs/JointState"],
            StreamRole::Tf | StreamRole::TfStatic => &["tf2_msgs/TFMessage"],
            StreamRole::Odometry => &["nav_msgs/Odometry"],
        }
    }

    fn configured(self, c: &TopicConfig) -> Option<&str> {
        match self {
            StreamRole::Points => c.points.as_deref(),
            StreamRole::Image => c.image.as_deref(),
            StreamRole::CameraInfo => c.camera_info.as_deref(),
            StreamRole::JointStates => c.joint_states.as_deref(),
            StreamRole::Tf => c.tf.as_deref(),
            StreamRole::TfStatic => c.tf_static.as_deref(),
            StreamRole::Odometry => c.odometry.as_deref(),
        }
    }
}

/// Pick the topic for `role` among `(topic, type_name)` pairs: the configured one (which must
/// exist with a fitting type), else `/tf` and `/tf_static` by name for TF, else the one topic of
/// a fitting type; spf's own `/gt/…` and `/spf/…` topics are not candidates for sensor roles.
/// Several candidates → the one with the most messages, ties by name — and a warning.
pub fn resolve(
    role: StreamRole,
    topics: &[(String, String, u64)],
    config: &TopicConfig,
) -> Result<Option<String>> {
    let fits = |ty: &str| role.types().contains(&ty);
    if let Some(t) = role.configured(config) {
        return match topics.iter().find(|(name, ..)| name == t) {
            Some((_, ty, _)) if fits(ty) => Ok(Some(t.to_owned())),
            Some((_, ty, _)) => Err(IoError::Config(format!(
                "topic {t} for {role:?} has type {ty}, expected one of {:?}",
                role.types()
            ))),
            None => Err(IoError::Config(format!(
                "topic {t} for {role:?} is not in the recording"
            ))),
        };
    }
    let by_name = match role {
        StreamRole::Tf => Some("/tf"),
        StreamRole::TfStatic => Some("/tf_static"),
        _ => None,
    };
    if let Some(n) = by_name {
        return Ok(topics
            .iter()
            .find(|(name, ty, _)| name == n && fits(ty))
            .map(|(n, ..)| n.clone()));
    }
    let mut cands: Vec<&(String, String, u64)> = topics
        .iter()
        .filter(|(name, ty, _)| fits(ty) && !name.starts_with("/gt/") && !name.starts_with("/spf/"))
        .collect();
    cands.sort_by(|a, b| b.2.cmp(&a.2).then(a.0.cmp(&b.0)));
    if cands.len() > 1 {
        log::warn!(
            "several topics could be {role:?}: {}; using {} (set [io.topics] to choose)",
            cands
                .iter()
                .map(|c| c.0.as_str())
                .collect::<Vec<_>>()
                .join(", "),
            cands[0].0
        );
    }
    Ok(cands.first().map(|c| c.0.clone()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn topics() -> Vec<(String, String, u64)> {
        [
            ("/lidar/points", "sensor_msgs/PointCloud2", 100),
            ("/depth/points", "sensor_msgs/PointCloud2", 10),
            ("/spf/points", "sensor_msgs/PointCloud2", 500),
            ("/cam/image", "sensor_msgs/CompressedImage", 100),
            ("/tf", "tf2_msgs/TFMessage", 1000),
        ]
        .iter()
        .map(|(a, b, c)| (a.to_string(), b.to_string(), *c))
        .collect()
    }

    #[test]
    fn detects_by_type_and_prefers_the_busiest() {
        let c = TopicConfig::default();
        assert_eq!(
            resolve(StreamRole::Points, &topics(), &c)
                .unwrap()
                .as_deref(),
            Some("/lidar/points")
        );
        assert_eq!(
            resolve(StreamRole::Image, &topics(), &c)
                .unwrap()
                .as_deref(),
            Some("/cam/image")
        );
        assert_eq!(
            resolve(StreamRole::Tf, &topics(), &c).unwrap().as_deref(),
            Some("/tf")
        );
        assert_eq!(resolve(StreamRole::TfStatic, &topics(), &c).unwrap(), None);
        assert_eq!(
            resolve(StreamRole::JointStates, &topics(), &c).unwrap(),
            None
        );
    }

    #[test]
    fn explicit_remapping_from_toml() {
        let c = TopicConfig::from_toml("[io.topics]\npoints = \"/depth/points\"\n").unwrap();
        assert_eq!(
            resolve(StreamRole::Points, &topics(), &c)
                .unwrap()
                .as_deref(),
            Some("/depth/points")
        );
        let bad = TopicConfig::from_toml("[io.topics]\npoints = \"/cam/image\"\n").unwrap();
        assert!(resolve(StreamRole::Points, &topics(), &bad).is_err());
        assert!(TopicConfig::from_toml("[io.topics]\npointz = \"/x\"\n").is_err());
        assert_eq!(TopicConfig::from_toml("").unwrap(), TopicConfig::default());
    }
}
