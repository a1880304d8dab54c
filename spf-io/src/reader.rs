//! Reading MCAP files: memory-mapped, linear record scan, chunks decompressed (zstd, lz4) in
//! parallel batches, works with and without a summary section, and reads a truncated file up to
//! its last complete record with a warning that says how many bytes were lost.

use std::borrow::Cow;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use rayon::prelude::*;
use spf_types::Stamp;

use crate::codec;
use crate::error::{IoError, Result};
use crate::msg::RosMessage;
use crate::schema::{RosVersion, Schema, normalize_type_name};
use crate::value::Value;

const MAGIC: &[u8] = mcap::MAGIC;
const OP_HEADER: u8 = 0x01;
const OP_FOOTER: u8 = 0x02;
const OP_SCHEMA: u8 = 0x03;
const OP_CHANNEL: u8 = 0x04;
const OP_MESSAGE: u8 = 0x05;
const OP_CHUNK: u8 = 0x06;
const OP_DATA_END: u8 = 0x0F;
/// Largest chunk spf decompresses (protects against garbage sizes).
const MAX_CHUNK_BYTES: u64 = 1 << 31;
/// Chunks decompressed together in one parallel batch.
const CHUNK_BATCH: usize = 16;

/// A channel of the file with its schema, parsed once.
#[derive(Debug)]
pub struct ChannelInfo {
    /// Channel id.
    pub id: u16,
    /// Topic name.
    pub topic: String,
    /// Message encoding (`cdr`, `ros1`, …).
    pub message_encoding: String,
    /// Schema name as written (`sensor_msgs/msg/PointCloud2`).
    pub schema_name: String,
    /// Normalised type name (`sensor_msgs/PointCloud2`).
    pub type_name: String,
    /// Schema encoding (`ros2msg`, `ros1msg`, …).
    pub schema_encoding: String,
    /// The parsed schema, or why it could not be parsed / is not supported.
    pub schema: std::result::Result<Arc<Schema>, String>,
}

/// One message, borrowed from the file or from a decompressed chunk.
#[derive(Debug)]
pub struct RawMessage<'a> {
    /// Its channel.
    pub channel: &'a Arc<ChannelInfo>,
    /// Index of this message on its topic (0-based, file order).
    pub index_on_topic: u64,
    /// Sequence number of the record.
    pub sequence: u32,
    /// Log time (when recorded).
    pub log_time: Stamp,
    /// Publish time.
    pub publish_time: Stamp,
    /// Serialised message.
    pub data: &'a [u8],
}

/// What a scan of the file found about its integrity.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct ScanReport {
    /// File size, bytes.
    pub file_bytes: u64,
    /// Messages read.
    pub messages: u64,
    /// Chunks read.
    pub chunks: u64,
    /// Whether the file has a footer (a complete file).
    pub complete: bool,
    /// For a truncated file: (offset of the first incomplete record, bytes lost after it).
    pub truncated_at: Option<(u64, u64)>,
}

/// An opened (memory-mapped) MCAP file.
#[derive(Debug)]
pub struct McapFile {
    path: PathBuf,
    map: Bytes,
}

#[derive(Debug)]
enum Bytes {
    Mapped(memmap2::Mmap),
    Owned(Vec<u8>),
}

impl std::ops::Deref for Bytes {
    type Target = [u8];
    fn deref(&self) -> &[u8] {
        match self {
            Bytes::Mapped(m) => m,
            Bytes::Owned(v) => v,
        }
    }
}

struct State {
    schemas: HashMap<u16, (String, String, Vec<u8>)>,
    channels: HashMap<u16, Arc<ChannelInfo>>,
    counts: HashMap<u16, u64>,
}

fn read_u64(b: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(b[at..at + 8].try_into().expect("bounds checked by caller"))
}

impl McapFile {
    /// Open and map `path`; checks the magic bytes.
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref().to_owned();
        let file = std::fs::File::open(&path).map_err(|source| IoError::File {
            path: path.clone(),
            source,
        })?;
        // SAFETY: the map is read-only; spf never writes a recording while reading it. A file
        // truncated by another process while mapped would fault, as with any mmap reader.
        let map = unsafe { memmap2::Mmap::map(&file) }.map_err(|source| IoError::File {
            path: path.clone(),
            source,
        })?;
        Self::checked(path, Bytes::Mapped(map))
    }

    /// An in-memory file (tests, network buffers); `name` is used in messages.
    pub fn from_bytes(name: impl Into<PathBuf>, bytes: Vec<u8>) -> Result<Self> {
        Self::checked(name.into(), Bytes::Owned(bytes))
    }

    fn checked(path: PathBuf, map: Bytes) -> Result<Self> {
        if map.len() < MAGIC.len() || &map[..MAGIC.len()] != MAGIC {
            return Err(IoError::BadMagic {
                path,
                found: map[..map.len().min(8)].to_vec(),
            });
        }
        Ok(McapFile { path, map })
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The mapped bytes.
    pub fn bytes(&self) -> &[u8] {
        &self.map
    }

    fn corrupt(&self, offset: usize, reason: impl Into<String>) -> IoError {
        IoError::Corrupt {
            path: self.path.clone(),
            offset: offset as u64,
            reason: reason.into(),
        }
    }

    /// Call `f` for every message in file order. A truncated file is read up to its last
    /// complete record and reported in the [`ScanReport`] (and logged as a warning); corrupt
    /// records are errors.
    pub fn for_each_message<F>(&self, mut f: F) -> Result<ScanReport>
    where
        F: FnMut(&RawMessage<'_>) -> Result<()>,
    {
        let buf: &[u8] = &self.map;
        let mut report = ScanReport {
            file_bytes: buf.len() as u64,
            ..Default::default()
        };
        let mut st = State {
            schemas: HashMap::new(),
            channels: HashMap::new(),
            counts: HashMap::new(),
        };
        let mut pos = MAGIC.len();
        let mut pending_chunks: Vec<(usize, mcap::records::ChunkHeader, &[u8])> = Vec::new();
        loop {
            if pos == buf.len() {
                report.truncated_at = Some((pos as u64, 0));
                break;
            }
            if buf.len() - pos < 9 {
                report.truncated_at = Some((pos as u64, (buf.len() - pos) as u64));
                break;
            }
            let op = buf[pos];
            let len = read_u64(buf, pos + 1);
            let body_start = pos + 9;
            if len > (buf.len() - body_start) as u64 {
                report.truncated_at = Some((pos as u64, (buf.len() - pos) as u64));
                break;
            }
            let body = &buf[body_start..body_start + len as usize];
            let record_at = pos;
            pos = body_start + len as usize;
            match op {
                OP_CHUNK => {
                    let rec = mcap::read::parse_record(op, body)
                        .map_err(|e| self.corrupt(record_at, e.to_string()))?;
                    let mcap::records::Record::Chunk { header, data } = rec else {
                        return Err(
                            self.corrupt(record_at, "chunk record did not parse as a chunk")
                        );
                    };
                    let Cow::Borrowed(data) = data else {
                        return Err(self.corrupt(record_at, "chunk data was copied"));
                    };
                    pending_chunks.push((record_at, header, data));
                    if pending_chunks.len() >= CHUNK_BATCH {
                        self.flush_chunks(&mut pending_chunks, &mut st, &mut report, &mut f)?;
                    }
                }
                OP_FOOTER => {
                    self.flush_chunks(&mut pending_chunks, &mut st, &mut report, &mut f)?;
                    report.complete = true;
                    break;
                }
                OP_DATA_END => {}
                _ => {
                    self.flush_chunks(&mut pending_chunks, &mut st, &mut report, &mut f)?;
                    self.record(op, body, record_at, &mut st, &mut report, &mut f)?;
                }
            }
        }
        self.flush_chunks(&mut pending_chunks, &mut st, &mut report, &mut f)?;
        if let Some((at, lost)) = report.truncated_at {
            log::warn!(
                "{}: truncated: read {} messages up to byte {at}; the last {lost} bytes ({:.1} % of the file) are an incomplete record and were dropped",
                self.path.display(),
                report.messages,
                100.0 * lost as f64 / report.file_bytes.max(1) as f64
            );
        }
        Ok(report)
    }

    fn flush_chunks<F>(
        &self,
        pending: &mut Vec<(usize, mcap::records::ChunkHeader, &[u8])>,
        st: &mut State,
        report: &mut ScanReport,
        f: &mut F,
    ) -> Result<()>
    where
        F: FnMut(&RawMessage<'_>) -> Result<()>,
    {
        if pending.is_empty() {
            return Ok(());
        }
        let decompressed: Vec<Result<Cow<'_, [u8]>>> = pending
            .par_iter()
            .map(|(at, header, data)| self.decompress(*at, header, data))
            .collect();
        for ((at, _, _), records) in pending.iter().zip(decompressed) {
            let records = records?;
            report.chunks += 1;
            let mut p = 0usize;
            while p < records.len() {
                if records.len() - p < 9 {
                    return Err(self.corrupt(
                        *at,
                        format!("chunk ends inside a record header at inner byte {p}"),
                    ));
                }
                let op = records[p];
                let len = read_u64(&records, p + 1);
                let start = p + 9;
                if len > (records.len() - start) as u64 {
                    return Err(self.corrupt(
                        *at,
                        format!(
                            "chunk record at inner byte {p} claims {len} bytes, {} left",
                            records.len() - start
                        ),
                    ));
                }
                let body = &records[start..start + len as usize];
                self.record(op, body, *at, st, report, f)?;
                p = start + len as usize;
            }
        }
        pending.clear();
        Ok(())
    }

    fn decompress<'b>(
        &self,
        at: usize,
        header: &mcap::records::ChunkHeader,
        data: &'b [u8],
    ) -> Result<Cow<'b, [u8]>> {
        let size = header.uncompressed_size;
        if size > MAX_CHUNK_BYTES {
            return Err(self.corrupt(
                at,
                format!("chunk claims {size} uncompressed bytes (limit {MAX_CHUNK_BYTES})"),
            ));
        }
        let out: Cow<'b, [u8]> = match header.compression.as_str() {
            "" => Cow::Borrowed(data),
            "zstd" => Cow::Owned(
                zstd::bulk::decompress(data, size as usize)
                    .map_err(|e| self.corrupt(at, format!("zstd: {e}")))?,
            ),
            "lz4" => {
                use std::io::Read;
                let mut out = Vec::with_capacity(size as usize);
                lz4::Decoder::new(data)
                    .and_then(|d| d.take(size + 1).read_to_end(&mut out))
                    .map_err(|e| self.corrupt(at, format!("lz4: {e}")))?;
                Cow::Owned(out)
            }
            other => {
                return Err(self.corrupt(at, format!("unsupported chunk compression `{other}`")));
            }
        };
        if out.len() as u64 != size {
            return Err(self.corrupt(
                at,
                format!(
                    "chunk decompressed to {} bytes, header says {size}",
                    out.len()
                ),
            ));
        }
        Ok(out)
    }

    fn record<F>(
        &self,
        op: u8,
        body: &[u8],
        at: usize,
        st: &mut State,
        report: &mut ScanReport,
        f: &mut F,
    ) -> Result<()>
    where
        F: FnMut(&RawMessage<'_>) -> Result<()>,
    {
        match op {
            OP_MESSAGE => {
                if body.len() < 22 {
                    return Err(
                        self.corrupt(at, format!("message record of {} bytes (< 22)", body.len()))
                    );
                }
                let channel_id = u16::from_le_bytes([body[0], body[1]]);
                let sequence = u32::from_le_bytes(body[2..6].try_into().expect("len checked"));
                let log_time = read_u64(body, 6);
                let publish_time = read_u64(body, 14);
                let Some(channel) = st.channels.get(&channel_id) else {
                    return Err(self.corrupt(
                        at,
                        format!("message references unknown channel {channel_id}"),
                    ));
                };
                let count = st.counts.entry(channel_id).or_insert(0);
                let msg = RawMessage {
                    channel,
                    index_on_topic: *count,
                    sequence,
                    log_time: Stamp(log_time as i64),
                    publish_time: Stamp(publish_time as i64),
                    data: &body[22..],
                };
                *count += 1;
                report.messages += 1;
                f(&msg)
            }
            OP_SCHEMA => {
                let rec = mcap::read::parse_record(op, body)
                    .map_err(|e| self.corrupt(at, e.to_string()))?;
                if let mcap::records::Record::Schema { header, data } = rec {
                    st.schemas
                        .insert(header.id, (header.name, header.encoding, data.into_owned()));
                }
                Ok(())
            }
            OP_CHANNEL => {
                let rec = mcap::read::parse_record(op, body)
                    .map_err(|e| self.corrupt(at, e.to_string()))?;
                if let mcap::records::Record::Channel(c) = rec {
                    if st.channels.contains_key(&c.id) {
                        return Ok(());
                    }
                    let (schema_name, schema_encoding, schema) = match st.schemas.get(&c.schema_id)
                    {
                        Some((name, enc, data)) => (
                            name.clone(),
                            enc.clone(),
                            parse_schema(name, enc, &c.message_encoding, data),
                        ),
                        None if c.schema_id == 0 => (
                            String::new(),
                            String::new(),
                            Err("channel has no schema".to_owned()),
                        ),
                        None => {
                            return Err(self.corrupt(
                                at,
                                format!(
                                    "channel {} (`{}`) references unknown schema {}",
                                    c.id, c.topic, c.schema_id
                                ),
                            ));
                        }
                    };
                    st.channels.insert(
                        c.id,
                        Arc::new(ChannelInfo {
                            id: c.id,
                            topic: c.topic,
                            message_encoding: c.message_encoding,
                            type_name: normalize_type_name(&schema_name),
                            schema_name,
                            schema_encoding,
                            schema: schema.map(Arc::new),
                        }),
                    );
                }
                Ok(())
            }
            OP_HEADER => Ok(()),
            _ => Ok(()), // indexes, statistics, attachments, metadata: not needed for a linear read
        }
    }
}

fn parse_schema(
    name: &str,
    encoding: &str,
    message_encoding: &str,
    data: &[u8],
) -> std::result::Result<Schema, String> {
    let version = match (encoding, message_encoding) {
        ("ros2msg", "cdr") => RosVersion::Ros2,
        ("ros1msg", "ros1") => RosVersion::Ros1,
        _ => {
            return Err(format!(
                "unsupported schema/message encoding `{encoding}`/`{message_encoding}` (spf reads ros2msg/cdr and ros1msg/ros1)"
            ));
        }
    };
    let text = std::str::from_utf8(data).map_err(|e| format!("schema text is not utf-8: {e}"))?;
    Schema::parse(name, text, version)
}

impl RawMessage<'_> {
    /// Decode into a dynamic [`Value`], with file/topic/index context on error.
    pub fn decode_value(&self, path: &Path) -> Result<Value<'_>> {
        let schema = self
            .channel
            .schema
            .as_ref()
            .map_err(|reason| IoError::Schema {
                path: path.to_owned(),
                schema: self.channel.schema_name.clone(),
                encoding: self.channel.schema_encoding.clone(),
                reason: reason.clone(),
            })?;
        codec::decode(schema, self.data)
            .map_err(|e| e.in_message(path, &self.channel.topic, self.index_on_topic))
    }

    /// Decode into a typed message. The channel's type must be `M::TYPE` (PoseStamped also
    /// accepts PoseWithCovarianceStamped).
    pub fn decode<M: RosMessage>(&self, path: &Path) -> Result<M> {
        let ty = &self.channel.type_name;
        let compatible = ty == M::TYPE
            || (M::TYPE == "geometry_msgs/PoseStamped"
                && ty == "geometry_msgs/PoseWithCovarianceStamped");
        if !compatible {
            return Err(IoError::WrongType {
                path: path.to_owned(),
                topic: self.channel.topic.clone(),
                expected: M::TYPE.to_owned(),
                found: ty.clone(),
            });
        }
        let v = self.decode_value(path)?;
        M::from_value(&v).map_err(|e| e.in_message(path, &self.channel.topic, self.index_on_topic))
    }
}
