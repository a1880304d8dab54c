use std::path::PathBuf;

/// Errors of `spf-io`. Every variant that concerns a file names it; decoding errors also name the
/// topic, the message index on that topic and the field.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum IoError {
    /// The file could not be opened, mapped, read or written.
    #[error("{path}: {source}")]
    File {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The file does not start with the MCAP magic bytes.
    #[error("{path}: not an MCAP file (bad magic: {found:02x?})")]
    BadMagic {
        /// The file.
        path: PathBuf,
        /// The first bytes found.
        found: Vec<u8>,
    },
    /// A record of the file could not be parsed (corrupt bytes, bad chunk, unknown compression).
    #[error("{path}: corrupt record at byte {offset}: {reason}")]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// Byte offset of the record.
        offset: u64,
        /// What was wrong.
        reason: String,
    },
    /// A message schema could not be parsed or resolved.
    #[error("{path}: schema `{schema}` ({encoding}): {reason}")]
    Schema {
        /// The file (empty for built-in schemas).
        path: PathBuf,
        /// Schema name.
        schema: String,
        /// Schema encoding (`ros2msg`, `ros1msg`).
        encoding: String,
        /// What was wrong.
        reason: String,
    },
    /// A topic uses a message or schema encoding spf does not decode.
    #[error(
        "{path}: topic {topic}: unsupported encoding `{encoding}` (schema encoding `{schema_encoding}`)"
    )]
    UnsupportedEncoding {
        /// The file.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// Message encoding.
        encoding: String,
        /// Schema encoding.
        schema_encoding: String,
    },
    /// A message could not be decoded, or its values are inconsistent.
    #[error("{path}: topic {topic}, message {message_index}: field `{field}`: {reason}")]
    Decode {
        /// The file.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// Index of the message on its topic (0-based, in file order).
        message_index: u64,
        /// Field path, e.g. `fields[2].offset` or `data`.
        field: String,
        /// What was wrong, with the numbers.
        reason: String,
    },
    /// The message type is not the one asked for.
    #[error("{path}: topic {topic}: message type `{found}` is not `{expected}`")]
    WrongType {
        /// The file.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// The type asked for.
        expected: String,
        /// The type in the file.
        found: String,
    },
    /// A topic that was asked for is not in the recording.
    #[error("{path}: no topic {what}; topics present: {present}")]
    MissingTopic {
        /// The file.
        path: PathBuf,
        /// The topic or the message type that was looked for.
        what: String,
        /// The topics of the file, comma-separated.
        present: String,
    },
    /// A value could not be encoded into a message.
    #[error("encoding {type_name}: field `{field}`: {reason}")]
    Encode {
        /// Message type.
        type_name: String,
        /// Field path.
        field: String,
        /// What was wrong.
        reason: String,
    },
    /// An MCAP writer error.
    #[error("{path}: writing MCAP: {reason}")]
    Write {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// A frame asked of the TF buffer is unknown.
    #[error("tf: unknown frame `{frame}`; known frames: {known}")]
    UnknownFrame {
        /// The frame.
        frame: String,
        /// Known frames, comma-separated.
        known: String,
    },
    /// Two frames are in different trees of the TF buffer.
    #[error(
        "tf: frames `{target}` and `{source_frame}` are not connected (roots `{target_root}` and `{source_root}`)"
    )]
    Disconnected {
        /// Target frame.
        target: String,
        /// Source frame.
        source_frame: String,
        /// Root of the target's tree.
        target_root: String,
        /// Root of the source's tree.
        source_root: String,
    },
    /// A lookup time lies outside the buffered time span of a transform by more than the tolerance.
    #[error(
        "tf: `{parent}`→`{child}` at {stamp_ns} ns is outside the buffered span [{first_ns}, {last_ns}] ns by more than {tolerance_ns} ns"
    )]
    Extrapolation {
        /// Parent frame of the edge.
        parent: String,
        /// Child frame of the edge.
        child: String,
        /// Requested stamp, ns.
        stamp_ns: i64,
        /// First buffered stamp, ns.
        first_ns: i64,
        /// Last buffered stamp, ns.
        last_ns: i64,
        /// Allowed extrapolation, ns.
        tolerance_ns: i64,
    },
    /// The configuration is invalid.
    #[error("config: {0}")]
    Config(String),
}

/// Result with [`IoError`].
pub type Result<T, E = IoError> = std::result::Result<T, E>;

/// A decoding error inside one message, before the file/topic context is attached.
#[derive(Debug, Clone, PartialEq)]
pub struct FieldError {
    /// Field path.
    pub field: String,
    /// What was wrong.
    pub reason: String,
}

impl FieldError {
    /// A new error at `field`.
    pub fn new(field: impl Into<String>, reason: impl Into<String>) -> Self {
        FieldError {
            field: field.into(),
            reason: reason.into(),
        }
    }

    /// Prefix the field path with `outer` (`outer.field`).
    pub fn within(mut self, outer: &str) -> Self {
        self.field = if self.field.is_empty() {
            outer.to_owned()
        } else if self.field.starts_with('[') {
            format!("{outer}{}", self.field)
        } else {
            format!("{outer}.{}", self.field)
        };
        self
    }

    /// Attach the file/topic/message context.
    pub fn in_message(self, path: &std::path::Path, topic: &str, message_index: u64) -> IoError {
        IoError::Decode {
            path: path.to_owned(),
            topic: topic.to_owned(),
            message_index,
            field: self.field,
            reason: self.reason,
        }
    }
}

impl std::fmt::Display for FieldError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "field `{}`: {}", self.field, self.reason)
    }
}
