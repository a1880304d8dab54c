//! Writing MCAP recordings (ROS 2 CDR by default, ROS 1 on request), zstd-compressed chunks, with
//! schemas embedded so Foxglove Studio and `ros2 bag play` open the file.

use std::collections::{BTreeMap, HashMap};
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use spf_types::Stamp;

use crate::codec;
use crate::error::{IoError, Result};
use crate::msg::RosMessage;
use crate::msg::defs::{schema_name, schema_text};
use crate::schema::{RosVersion, Schema};

/// Options of [`McapWriter`].
#[derive(Debug, Clone, PartialEq)]
pub struct WriterOptions {
    /// ROS generation to write.
    pub version: RosVersion,
    /// zstd level (0 = default); `None` writes uncompressed chunks.
    pub zstd_level: Option<i32>,
    /// Target chunk size, bytes.
    pub chunk_size: u64,
}

impl Default for WriterOptions {
    fn default() -> Self {
        WriterOptions {
            version: RosVersion::Ros2,
            zstd_level: Some(3),
            chunk_size: 4 << 20,
        }
    }
}

struct Channel {
    id: u16,
    type_name: String,
    schema: Arc<Schema>,
}

/// Writes typed ROS messages to an MCAP file.
pub struct McapWriter {
    path: PathBuf,
    inner: Option<mcap::Writer<BufWriter<std::fs::File>>>,
    version: RosVersion,
    channels: HashMap<String, Channel>,
    schemas: HashMap<String, (u16, Arc<Schema>)>,
    sequence: HashMap<u16, u32>,
}

impl std::fmt::Debug for McapWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("McapWriter")
            .field("path", &self.path)
            .field("version", &self.version)
            .finish()
    }
}

impl McapWriter {
    /// Create (truncate) `path`.
    pub fn create(path: impl AsRef<Path>, options: &WriterOptions) -> Result<Self> {
        let path = path.as_ref().to_owned();
        let file = std::fs::File::create(&path).map_err(|source| IoError::File {
            path: path.clone(),
            source,
        })?;
        let profile = match options.version {
            RosVersion::Ros2 => "ros2",
            RosVersion::Ros1 => "ros1",
        };
        let mut opts = mcap::WriteOptions::new()
            .profile(profile)
            .library(concat!("spf-io ", env!("CARGO_PKG_VERSION")))
            .chunk_size(Some(options.chunk_size))
            .compression(options.zstd_level.map(|_| mcap::Compression::Zstd));
        if let Some(level) = options.zstd_level {
            opts = opts.compression_level(level.max(0) as u32);
        }
        let inner = opts
            .create(BufWriter::with_capacity(1 << 20, file))
            .map_err(|e| IoError::Write {
                path: path.clone(),
                reason: e.to_string(),
            })?;
        Ok(McapWriter {
            path,
            inner: Some(inner),
            version: options.version,
            channels: HashMap::new(),
            schemas: HashMap::new(),
            sequence: HashMap::new(),
        })
    }

    /// The ROS generation being written.
    pub fn version(&self) -> RosVersion {
        self.version
    }

    fn err(&self, e: impl ToString) -> IoError {
        IoError::Write {
            path: self.path.clone(),
            reason: e.to_string(),
        }
    }

    fn writer(&mut self) -> Result<&mut mcap::Writer<BufWriter<std::fs::File>>> {
        let path = self.path.clone();
        self.inner.as_mut().ok_or(IoError::Write {
            path,
            reason: "writer already finished".into(),
        })
    }

    fn channel(&mut self, topic: &str, type_name: &str) -> Result<(u16, Arc<Schema>)> {
        if let Some(c) = self.channels.get(topic) {
            if c.type_name != type_name {
                return Err(self.err(format!(
                    "topic {topic} already carries {}, cannot write {type_name}",
                    c.type_name
                )));
            }
            return Ok((c.id, c.schema.clone()));
        }
        let version = self.version;
        let (schema_id, schema) = match self.schemas.get(type_name) {
            Some((id, s)) => (*id, s.clone()),
            None => {
                let text = schema_text(type_name, version).ok_or_else(|| IoError::Encode {
                    type_name: type_name.into(),
                    field: String::new(),
                    reason: "no built-in definition".into(),
                })?;
                let name = schema_name(type_name, version);
                let schema = Arc::new(Schema::parse(&name, &text, version).map_err(|reason| {
                    IoError::Schema {
                        path: PathBuf::new(),
                        schema: name.clone(),
                        encoding: "built-in".into(),
                        reason,
                    }
                })?);
                let encoding = match version {
                    RosVersion::Ros2 => "ros2msg",
                    RosVersion::Ros1 => "ros1msg",
                };
                let id = self
                    .writer()?
                    .add_schema(&name, encoding, text.as_bytes())
                    .map_err(|e| IoError::Write {
                        path: PathBuf::new(),
                        reason: e.to_string(),
                    })?;
                self.schemas
                    .insert(type_name.to_owned(), (id, schema.clone()));
                (id, schema)
            }
        };
        let encoding = match version {
            RosVersion::Ros2 => "cdr",
            RosVersion::Ros1 => "ros1",
        };
        // No channel metadata: rosbag2's MCAP plugin treats a missing `offered_qos_profiles`
        // as "default QoS", which is what a recording replayed offline wants.
        let metadata = BTreeMap::new();
        let path = self.path.clone();
        let id = self
            .writer()?
            .add_channel(schema_id, topic, encoding, &metadata)
            .map_err(|e| IoError::Write {
                path,
                reason: e.to_string(),
            })?;
        self.channels.insert(
            topic.to_owned(),
            Channel {
                id,
                type_name: type_name.to_owned(),
                schema: schema.clone(),
            },
        );
        Ok((id, schema))
    }

    /// Write `msg` on `topic` at `log_time` (publish time = log time).
    pub fn write<M: RosMessage>(&mut self, topic: &str, log_time: Stamp, msg: &M) -> Result<()> {
        let (id, schema) = self.channel(topic, M::TYPE)?;
        let mut value = msg.to_value(self.version);
        if self.version == RosVersion::Ros1 {
            // ROS 1 headers count their messages: `seq` = this message's number on the topic.
            let seq = self.sequence.get(&id).copied().unwrap_or(0);
            set_header_seq(&mut value, seq);
        }
        let data = codec::encode(&schema, &value).map_err(|e| IoError::Encode {
            type_name: M::TYPE.into(),
            field: e.field,
            reason: e.reason,
        })?;
        self.write_raw(id, log_time, log_time, &data)
    }

    /// Write pre-serialised bytes on a channel of type `type_name` (for copying topics whose
    /// encoding matches this writer's).
    pub fn write_serialized(
        &mut self,
        topic: &str,
        type_name: &str,
        log_time: Stamp,
        publish_time: Stamp,
        data: &[u8],
    ) -> Result<()> {
        let (id, _) = self.channel(topic, type_name)?;
        self.write_raw(id, log_time, publish_time, data)
    }

    fn write_raw(
        &mut self,
        channel_id: u16,
        log_time: Stamp,
        publish_time: Stamp,
        data: &[u8],
    ) -> Result<()> {
        let seq = self.sequence.entry(channel_id).or_insert(0);
        *seq += 1;
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: *seq,
            log_time: log_time.0.max(0) as u64,
            publish_time: publish_time.0.max(0) as u64,
        };
        let path = self.path.clone();
        self.writer()?
            .write_to_known_channel(&header, data)
            .map_err(|e| IoError::Write {
                path,
                reason: e.to_string(),
            })
    }

    /// Write the summary and close the file.
    pub fn finish(mut self) -> Result<()> {
        self.finish_inner()
    }

    fn finish_inner(&mut self) -> Result<()> {
        if let Some(mut w) = self.inner.take() {
            w.finish().map_err(|e| self.err(e))?;
            let buf = w.into_inner();
            buf.into_inner()
                .map_err(|e| self.err(e.error()))?
                .sync_all()
                .map_err(|e| self.err(e))?;
        }
        Ok(())
    }
}

/// Set `header.seq` of a ROS 1 message value (no-op for messages without a top-level header).
fn set_header_seq(value: &mut crate::value::Value<'_>, seq: u32) {
    use crate::value::Value;
    let Value::Struct(names, values) = value else {
        return;
    };
    let Some(h) = names.iter().position(|n| &**n == "header") else {
        return;
    };
    if let Value::Struct(hn, hv) = &mut values[h]
        && let Some(k) = hn.iter().position(|n| &**n == "seq")
    {
        hv[k] = Value::U32(seq);
    }
}

impl Drop for McapWriter {
    fn drop(&mut self) {
        if self.inner.is_some()
            && let Err(e) = self.finish_inner()
        {
            log::error!("{}: closing MCAP writer: {e}", self.path.display());
        }
    }
}
