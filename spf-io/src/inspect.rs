//! `spf inspect`: one row per topic with counts, time range and a decode check of every message.

use std::collections::BTreeMap;
use std::path::Path;

use serde::Serialize;

use crate::error::Result;
use crate::msg::{CompressedImageMsg, ImageMsg, PointCloud2Msg, RosMessage, TfMessage};
use crate::reader::{McapFile, RawMessage, ScanReport};

/// Per-topic summary.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TopicSummary {
    /// Topic name.
    pub topic: String,
    /// Normalised message type.
    #[serde(rename = "type")]
    pub type_name: String,
    /// Message encoding (`cdr`, `ros1`).
    pub encoding: String,
    /// Messages on the topic.
    pub messages: u64,
    /// Messages that decoded (and, for known types, converted) without error.
    pub decoded: u64,
    /// The first few decoding errors, each naming message index and field.
    pub errors: Vec<String>,
    /// First header stamp (log time where the type has no header), ns.
    pub first_stamp_ns: Option<i64>,
    /// Last header stamp, ns.
    pub last_stamp_ns: Option<i64>,
    /// PointCloud2 topics: points in all messages.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub points_total: Option<u64>,
    /// PointCloud2 topics: points with finite x, y, z.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub points_finite: Option<u64>,
}

/// The whole report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct InspectReport {
    /// The file.
    pub file: String,
    /// Topics sorted by name.
    pub topics: Vec<TopicSummary>,
    /// Integrity of the file.
    #[serde(skip)]
    pub scan: ScanReport,
}

/// At most this many error texts are kept per topic (all are counted).
const MAX_ERRORS: usize = 5;

fn check(msg: &RawMessage<'_>, path: &Path, s: &mut TopicSummary) -> Result<Option<i64>> {
    let stamp = match msg.channel.type_name.as_str() {
        PointCloud2Msg::TYPE => {
            let m: PointCloud2Msg = msg.decode(path)?;
            let c = m
                .to_point_cloud()
                .map_err(|e| e.in_message(path, &msg.channel.topic, msg.index_on_topic))?;
            *s.points_total.get_or_insert(0) += c.len() as u64;
            *s.points_finite.get_or_insert(0) += c.finite_count() as u64;
            Some(m.stamp.0)
        }
        ImageMsg::TYPE => {
            let m: ImageMsg = msg.decode(path)?;
            m.decode()
                .map_err(|e| e.in_message(path, &msg.channel.topic, msg.index_on_topic))?;
            Some(m.stamp.0)
        }
        CompressedImageMsg::TYPE => {
            let m: CompressedImageMsg = msg.decode(path)?;
            m.decode()
                .map_err(|e| e.in_message(path, &msg.channel.topic, msg.index_on_topic))?;
            Some(m.stamp.0)
        }
        TfMessage::TYPE => msg
            .decode::<TfMessage>(path)?
            .0
            .iter()
            .map(|t| t.stamp.0)
            .min(),
        spf_types::CameraInfo::TYPE => Some(msg.decode::<spf_types::CameraInfo>(path)?.stamp.0),
        spf_types::JointState::TYPE => Some(msg.decode::<spf_types::JointState>(path)?.stamp.0),
        spf_types::Odometry::TYPE => Some(msg.decode::<spf_types::Odometry>(path)?.stamp.0),
        "geometry_msgs/PoseStamped" | "geometry_msgs/PoseWithCovarianceStamped" => {
            Some(msg.decode::<spf_types::PoseStamped>(path)?.stamp.0)
        }
        spf_types::GridMap::TYPE => Some(msg.decode::<spf_types::GridMap>(path)?.stamp.0),
        _ => {
            // Unknown type: the schema-driven decode is the check; stamps from the header if any.
            let v = msg.decode_value(path)?;
            crate::msg::header_stamp_of(&v)
        }
    };
    Ok(stamp)
}

/// Read the whole file, decoding every message; errors are collected per topic, not fatal. Only
/// a file that cannot be opened or has a corrupt record structure fails.
pub fn inspect(path: &Path) -> Result<InspectReport> {
    let file = McapFile::open(path)?;
    let mut topics: BTreeMap<String, TopicSummary> = BTreeMap::new();
    let scan = file.for_each_message(|msg| {
        let c = msg.channel;
        let s = topics
            .entry(c.topic.clone())
            .or_insert_with(|| TopicSummary {
                topic: c.topic.clone(),
                type_name: c.type_name.clone(),
                encoding: c.message_encoding.clone(),
                messages: 0,
                decoded: 0,
                errors: Vec::new(),
                first_stamp_ns: None,
                last_stamp_ns: None,
                points_total: None,
                points_finite: None,
            });
        s.messages += 1;
        match check(msg, path, s) {
            Ok(stamp) => {
                s.decoded += 1;
                let t = stamp.unwrap_or(msg.log_time.0);
                s.first_stamp_ns = Some(s.first_stamp_ns.map_or(t, |f| f.min(t)));
                s.last_stamp_ns = Some(s.last_stamp_ns.map_or(t, |l| l.max(t)));
            }
            Err(e) => {
                if s.errors.len() < MAX_ERRORS {
                    s.errors.push(e.to_string());
                }
            }
        }
        Ok(())
    })?;
    Ok(InspectReport {
        file: path.display().to_string(),
        topics: topics.into_values().collect(),
        scan,
    })
}
