//! Robot recordings for spf: read and write MCAP files with ROS 1 and ROS 2 messages.
//!
//! - [`reader::McapFile`] maps a file and streams its messages (chunked zstd/lz4 or unchunked,
//!   with or without a summary; truncated files are read to the last complete record).
//! - Decoding is driven by the schema text embedded in the file ([`schema`], [`codec`]): ROS 2
//!   CDR (`ros2msg`/`cdr`) and ROS 1 (`ros1msg`/`ros1`), into dynamic [`value::Value`]s, then
//!   into typed messages ([`msg`]) and spf's data types (`spf_types`).
//! - [`writer::McapWriter`] writes typed messages with embedded schemas (ROS 2 CDR + zstd by
//!   default) so Foxglove Studio and `ros2 bag play` open the result.
//! - [`tf_buffer::TfBuffer`] answers `target_from_source` at any time; [`sync`] matches and
//!   resamples streams; [`topics`] finds topics by type; [`export`] writes PLY/PCD.
//!
//! Frames and units follow spf's conventions: transforms are `target_from_source`, metres,
//! radians, integer-nanosecond [`spf_types::Stamp`]s.
//!
//! ```
//! use spf_io::{McapWriter, WriterOptions, McapFile, msg::TfMessage};
//! use spf_types::{Isometry, Stamp, StampedTransform};
//! let dir = tempfile::tempdir().unwrap();
//! let path = dir.path().join("rec.mcap");
//! let mut w = McapWriter::create(&path, &WriterOptions::default()).unwrap();
//! let t = StampedTransform { stamp: Stamp(5), parent_frame: "odom".into(), child_frame: "base".into(),
//!     parent_from_child: Isometry::translation(1.0, 2.0, 0.5) };
//! w.write("/tf", Stamp(5), &TfMessage(vec![t.clone()])).unwrap();
//! w.finish().unwrap();
//! let file = McapFile::open(&path).unwrap();
//! let mut seen = Vec::new();
//! file.for_each_message(|m| { seen.push(m.decode::<TfMessage>(file.path())?); Ok(()) }).unwrap();
//! assert_eq!(seen[0].0[0], t);
//! ```

/// Schema-driven CDR and ROS 1 (de)serialisation.
pub mod codec;
/// The crate's error type.
pub mod error;
/// PLY and PCD export.
pub mod export;
/// Per-topic inspection (`spf inspect`).
pub mod inspect;
/// Typed messages and their conversions.
pub mod msg;
/// Reading MCAP files.
pub mod reader;
/// High-level loading of a recording's small streams (TF, joint states, camera info).
pub mod recording;
/// ROS message definition parsing.
pub mod schema;
/// Time synchronisation helpers.
pub mod sync;
/// The TF buffer.
pub mod tf_buffer;
/// Topic auto-detection and remapping.
pub mod topics;
/// Dynamic message values.
pub mod value;
/// Writing MCAP files.
pub mod writer;

pub use error::{IoError, Result};
pub use reader::{McapFile, RawMessage, ScanReport};
pub use recording::Recording;
pub use schema::RosVersion;
pub use tf_buffer::TfBuffer;
pub use writer::{McapWriter, WriterOptions};
