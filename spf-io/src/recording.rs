//! A recording opened for spf's pipeline: one pass loads the small streams (TF, joint states,
//! camera info, odometry) and indexes the large ones (clouds, images) by header stamp, so that
//! selected frames can be decoded later without holding every image in memory.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use spf_types::{CameraInfo, JointState, Odometry, Stamp};

use crate::error::{IoError, Result};
use crate::msg::{RosMessage, TfMessage};
use std::sync::Arc;

use crate::reader::{ChannelInfo, McapFile, RawMessage};
use crate::tf_buffer::TfBuffer;
use crate::topics::{StreamRole, TopicConfig, resolve};
use crate::value::Value;

/// Options of [`Recording::open`].
#[derive(Debug, Clone, PartialEq)]
pub struct RecordingOptions {
    /// Topic names (detected by type when absent).
    pub topics: TopicConfig,
    /// Allowed TF extrapolation beyond the buffered span.
    pub tf_tolerance: Stamp,
}

impl Default for RecordingOptions {
    fn default() -> Self {
        RecordingOptions {
            topics: TopicConfig::default(),
            tf_tolerance: Stamp(50_000_000),
        }
    }
}

/// A recording: the small streams in memory, the large ones indexed.
#[derive(Debug)]
pub struct Recording {
    file: McapFile,
    /// Every topic: name → (type, message count).
    pub topics: BTreeMap<String, (String, u64)>,
    /// All of `/tf` and `/tf_static`.
    pub tf: TfBuffer,
    /// Joint states in file order (empty when there is no joint-state topic).
    pub joint_states: Vec<JointState>,
    /// The last camera info of the camera-info topic.
    pub camera_info: Option<CameraInfo>,
    /// Odometry messages in file order.
    pub odometry: Vec<Odometry>,
    /// Resolved topic of each role (None where the recording has none).
    pub roles: BTreeMap<&'static str, String>,
    /// Header stamps of the point-cloud topic, one per message.
    pub cloud_stamps: Vec<Stamp>,
    /// Header stamps of the image topic, one per message.
    pub image_stamps: Vec<Stamp>,
    /// Whether the file was complete (false: truncated; see the log warning).
    pub complete: bool,
}

const ROLES: [(&str, StreamRole); 7] = [
    ("points", StreamRole::Points),
    ("image", StreamRole::Image),
    ("camera_info", StreamRole::CameraInfo),
    ("joint_states", StreamRole::JointStates),
    ("tf", StreamRole::Tf),
    ("tf_static", StreamRole::TfStatic),
    ("odometry", StreamRole::Odometry),
];

impl Recording {
    /// Open `path`: detect topics, load TF, joint states, camera info and odometry, index the
    /// stamps of clouds and images.
    pub fn open(path: impl AsRef<Path>, options: &RecordingOptions) -> Result<Self> {
        let file = McapFile::open(path)?;
        // Pass 1: topics and types (cheap: no decoding).
        let mut topics: BTreeMap<String, (String, u64)> = BTreeMap::new();
        file.for_each_message(|m| {
            topics
                .entry(m.channel.topic.clone())
                .or_insert_with(|| (m.channel.type_name.clone(), 0))
                .1 += 1;
            Ok(())
        })?;
        let list: Vec<(String, String, u64)> = topics
            .iter()
            .map(|(t, (ty, n))| (t.clone(), ty.clone(), *n))
            .collect();
        let mut roles = BTreeMap::new();
        for (name, role) in ROLES {
            if let Some(t) = resolve(role, &list, &options.topics)? {
                roles.insert(name, t);
            }
        }
        let role = |n: &str| roles.get(n).cloned().unwrap_or_default();
        let (points, image, info, joints, tf, tf_static, odom) = (
            role("points"),
            role("image"),
            role("camera_info"),
            role("joint_states"),
            role("tf"),
            role("tf_static"),
            role("odometry"),
        );
        let mut rec = Recording {
            topics,
            tf: TfBuffer::new(options.tf_tolerance),
            joint_states: Vec::new(),
            camera_info: None,
            odometry: Vec::new(),
            roles: roles.clone(),
            cloud_stamps: Vec::new(),
            image_stamps: Vec::new(),
            complete: true,
            file,
        };
        let path = rec.file.path().to_owned();
        // Pass 2: decode what is needed.
        let report = rec.file.for_each_message(|m| {
            let t = &m.channel.topic;
            if t.is_empty() {
                return Ok(());
            }
            if *t == tf || *t == tf_static {
                for x in m.decode::<TfMessage>(&path)?.0 {
                    rec.tf.insert(&x, *t == tf_static);
                }
            } else if *t == joints {
                rec.joint_states.push(m.decode(&path)?);
            } else if *t == info {
                rec.camera_info = Some(m.decode(&path)?);
            } else if *t == odom {
                rec.odometry.push(m.decode(&path)?);
            } else if *t == points || *t == image {
                let v = m.decode_value(&path)?;
                let stamp =
                    header_stamp(&v).map_err(|e| e.in_message(&path, t, m.index_on_topic))?;
                if *t == points {
                    rec.cloud_stamps.push(stamp)
                } else {
                    rec.image_stamps.push(stamp)
                }
            }
            Ok(())
        })?;
        rec.complete = report.complete;
        Ok(rec)
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        self.file.path()
    }

    /// The underlying file.
    pub fn file(&self) -> &McapFile {
        &self.file
    }

    /// The topic of a role (`points`, `image`, `camera_info`, `joint_states`, `tf`, `tf_static`,
    /// `odometry`), or a typed error listing the topics present.
    pub fn topic(&self, role: &str) -> Result<&str> {
        self.roles
            .get(role)
            .map(String::as_str)
            .ok_or_else(|| IoError::MissingTopic {
                path: PathBuf::from(self.path()),
                what: format!("for {role}"),
                present: self.topics.keys().cloned().collect::<Vec<_>>().join(", "),
            })
    }

    /// Decode the messages of `topic` whose indices (on that topic) are in `indices` (sorted or
    /// not), returned in the order of `indices`.
    pub fn load<M: RosMessage>(&self, topic: &str, indices: &[usize]) -> Result<Vec<M>> {
        let path = self.path().to_owned();
        let mut lists = self.load_raw(&[(topic, indices)])?;
        lists
            .pop()
            .unwrap_or_default()
            .iter()
            .map(|m| m.decode(&path))
            .collect()
    }

    /// The serialised messages of several topics in ONE pass over the file: for each request
    /// `(topic, indices on that topic)`, the messages in the order of `indices`. Decode them with
    /// [`OwnedMessage::decode`]. Use this rather than several [`Recording::load`] calls when a
    /// step needs messages of several topics (each pass decompresses the whole file).
    pub fn load_raw(&self, requests: &[(&str, &[usize])]) -> Result<Vec<Vec<OwnedMessage>>> {
        // topic → [(index on topic, request, position in its list)], sorted by index.
        let mut want: BTreeMap<&str, Vec<(usize, usize, usize)>> = BTreeMap::new();
        for (r, (topic, indices)) in requests.iter().enumerate() {
            let list = want.entry(topic).or_default();
            list.extend(indices.iter().enumerate().map(|(k, &i)| (i, r, k)));
        }
        for list in want.values_mut() {
            list.sort_unstable();
        }
        let mut next: BTreeMap<&str, usize> = want.keys().map(|t| (*t, 0)).collect();
        let mut out: Vec<Vec<Option<OwnedMessage>>> = requests
            .iter()
            .map(|(_, idx)| (0..idx.len()).map(|_| None).collect())
            .collect();
        self.file.for_each_message(|m| {
            let Some(list) = want.get(m.channel.topic.as_str()) else {
                return Ok(());
            };
            let n = next
                .get_mut(m.channel.topic.as_str())
                .expect("same keys as want");
            while *n < list.len() && list[*n].0 == m.index_on_topic as usize {
                let (_, r, k) = list[*n];
                out[r][k] = Some(OwnedMessage {
                    channel: m.channel.clone(),
                    index_on_topic: m.index_on_topic,
                    log_time: m.log_time,
                    data: m.data.to_vec(),
                });
                *n += 1;
            }
            Ok(())
        })?;
        let path = self.path().to_owned();
        out.into_iter()
            .zip(requests)
            .map(|(list, (topic, indices))| {
                list.into_iter()
                    .zip(indices.iter())
                    .map(|(m, &i)| {
                        m.ok_or_else(|| IoError::MissingTopic {
                            path: path.clone(),
                            what: format!("{topic} message {i}"),
                            present: format!(
                                "{} messages",
                                self.topics.get(*topic).map_or(0, |t| t.1)
                            ),
                        })
                    })
                    .collect()
            })
            .collect()
    }
}

/// A message copied out of the file, to be decoded later.
#[derive(Debug, Clone)]
pub struct OwnedMessage {
    /// Its channel.
    pub channel: Arc<ChannelInfo>,
    /// Index of the message on its topic.
    pub index_on_topic: u64,
    /// Log time.
    pub log_time: Stamp,
    /// Serialised message.
    pub data: Vec<u8>,
}

impl OwnedMessage {
    /// Decode into a typed message (as [`RawMessage::decode`]).
    pub fn decode<M: RosMessage>(&self, path: &Path) -> Result<M> {
        self.as_raw().decode(path)
    }

    fn as_raw(&self) -> RawMessage<'_> {
        RawMessage {
            channel: &self.channel,
            index_on_topic: self.index_on_topic,
            sequence: 0,
            log_time: self.log_time,
            publish_time: self.log_time,
            data: &self.data,
        }
    }
}

fn header_stamp(v: &Value<'_>) -> std::result::Result<Stamp, crate::error::FieldError> {
    crate::msg::header_from(v).map(|(s, _)| s)
}
