//! Parser for ROS message definitions (`.msg` text) as MCAP embeds them (`ros2msg`, `ros1msg`):
//! the root definition first, then each dependency after a line of `=` and a `MSG: pkg/Type` line.
//!
//! Why a hand-written parser: the crates that parse `.msg` at run time either need a newer rustc
//! (`re_ros_msg` 0.41 needs 1.98) or panic on real schemas (`ros2_message` 0.0.5 on PointCloud2's
//! constants); `cdr-encoding` is serde-based and cannot be driven by schema text. The grammar is
//! small: fields `type name [default]`, constants `type NAME=value`, comments `#`.

use std::collections::HashMap;

/// Which ROS generation a schema (and its wire format) belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum RosVersion {
    /// ROS 1: `ros1msg` schemas, `ros1` message encoding (little endian, no alignment).
    Ros1,
    /// ROS 2: `ros2msg` schemas, `cdr` message encoding (OMG CDR with alignment).
    Ros2,
}

/// A primitive field type.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Primitive {
    /// `bool` (1 byte).
    Bool,
    /// `int8` (and ROS 1 `byte`).
    I8,
    /// `uint8` (and `char`, ROS 2 `byte`).
    U8,
    /// `int16`.
    I16,
    /// `uint16`.
    U16,
    /// `int32`.
    I32,
    /// `uint32`.
    U32,
    /// `int64`.
    I64,
    /// `uint64`.
    U64,
    /// `float32`.
    F32,
    /// `float64`.
    F64,
    /// `string` (optionally bounded).
    String,
    /// `wstring` (decoded as UTF-16 code units in CDR).
    WString,
    /// ROS 1 `time` (uint32 sec, uint32 nsec).
    Time,
    /// ROS 1 `duration` (int32 sec, int32 nsec).
    Duration,
}

impl Primitive {
    /// Size in bytes on the wire of a fixed-size primitive (None for strings).
    pub fn size(self) -> Option<usize> {
        Some(match self {
            Primitive::Bool | Primitive::I8 | Primitive::U8 => 1,
            Primitive::I16 | Primitive::U16 => 2,
            Primitive::I32 | Primitive::U32 | Primitive::F32 => 4,
            Primitive::I64 | Primitive::U64 | Primitive::F64 => 8,
            Primitive::Time | Primitive::Duration => 8,
            Primitive::String | Primitive::WString => return None,
        })
    }

    fn parse(name: &str, version: RosVersion) -> Option<Primitive> {
        Some(match name {
            "bool" => Primitive::Bool,
            "int8" => Primitive::I8,
            "byte" if version == RosVersion::Ros1 => Primitive::I8,
            "uint8" | "char" | "byte" | "octet" => Primitive::U8,
            "int16" => Primitive::I16,
            "uint16" => Primitive::U16,
            "int32" => Primitive::I32,
            "uint32" => Primitive::U32,
            "int64" => Primitive::I64,
            "uint64" => Primitive::U64,
            "float32" => Primitive::F32,
            "float64" => Primitive::F64,
            "string" => Primitive::String,
            "wstring" => Primitive::WString,
            "time" if version == RosVersion::Ros1 => Primitive::Time,
            "duration" if version == RosVersion::Ros1 => Primitive::Duration,
            _ => return None,
        })
    }
}

/// The element type of a field.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BaseType {
    /// A primitive.
    Primitive(Primitive),
    /// A nested message, by index into [`Schema::defs`].
    Message(usize),
}

/// Array-ness of a field.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ArrayKind {
    /// A single value.
    Scalar,
    /// `T[N]`: exactly N elements, no length prefix.
    Fixed(usize),
    /// `T[]` or `T[<=N]`: a length-prefixed sequence (bound kept for validation, if any).
    Sequence(Option<usize>),
}

/// One field of a message definition.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Field {
    /// Field name.
    pub name: String,
    /// Element type.
    pub base: BaseType,
    /// Array kind.
    pub array: ArrayKind,
}

/// One message definition.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MsgDef {
    /// Normalised name `pkg/Type` (ROS 2's `pkg/msg/Type` loses the `msg/`).
    pub name: String,
    /// Fields in wire order (constants are not on the wire and are kept apart).
    pub fields: Vec<Field>,
    /// Constants: (type, name, value text).
    pub constants: Vec<(String, String, String)>,
}

/// A parsed, resolved schema: the root message and all its dependencies.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Schema {
    /// ROS generation.
    pub version: RosVersion,
    /// All definitions; `defs[root]` is the message itself.
    pub defs: Vec<MsgDef>,
    /// Index of the root definition.
    pub root: usize,
}

/// Normalise a type name: `sensor_msgs/msg/Image` → `sensor_msgs/Image`.
pub fn normalize_type_name(name: &str) -> String {
    let name = name.trim();
    match name.split('/').collect::<Vec<_>>().as_slice() {
        [pkg, "msg", ty] => format!("{pkg}/{ty}"),
        _ => name.to_owned(),
    }
}

/// Definitions that ROS 2 tools sometimes leave out of embedded schemas because they are
/// "built in"; used only when the schema text does not define them.
const BUILTIN_FALLBACKS_ROS2: &[(&str, &str)] = &[
    ("builtin_interfaces/Time", "int32 sec\nuint32 nanosec\n"),
    ("builtin_interfaces/Duration", "int32 sec\nuint32 nanosec\n"),
];

struct RawDef {
    name: String,
    fields: Vec<(String, String)>, // (type text, name)
    constants: Vec<(String, String, String)>,
}

fn is_separator(line: &str) -> bool {
    let t = line.trim();
    t.len() >= 3 && t.chars().all(|c| c == '=')
}

fn is_identifier(s: &str) -> bool {
    !s.is_empty()
        && s.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
        && !s.starts_with(|c: char| c.is_ascii_digit())
}

fn parse_block(name: String, text: &str) -> Result<RawDef, String> {
    let mut def = RawDef {
        name,
        fields: Vec::new(),
        constants: Vec::new(),
    };
    for (lineno, raw_line) in text.lines().enumerate() {
        let trimmed = raw_line.trim();
        if trimmed.is_empty() || trimmed.starts_with('#') {
            continue;
        }
        let (ty, rest) = match trimmed.split_once(char::is_whitespace) {
            Some((t, r)) => (t, r.trim_start()),
            None => {
                return Err(format!(
                    "line {}: `{trimmed}` has a type but no field name",
                    lineno + 1
                ));
            }
        };
        // Constant: `type NAME=value` (string constants keep `#` in their value).
        if let Some((cname, value)) = rest.split_once('=') {
            let cname = cname.trim();
            if is_identifier(cname) {
                let value = if ty == "string" {
                    value.trim()
                } else {
                    value.split('#').next().unwrap_or("").trim()
                };
                def.constants
                    .push((ty.to_owned(), cname.to_owned(), value.to_owned()));
                continue;
            }
        }
        let rest = rest.split('#').next().unwrap_or("").trim();
        let fname = rest.split_whitespace().next().unwrap_or("");
        if !is_identifier(fname) {
            return Err(format!(
                "line {}: `{trimmed}`: `{fname}` is not a field name",
                lineno + 1
            ));
        }
        def.fields.push((ty.to_owned(), fname.to_owned()));
    }
    Ok(def)
}

fn split_blocks(root_name: &str, text: &str) -> Result<Vec<RawDef>, String> {
    let mut blocks = Vec::new();
    let mut name = normalize_type_name(root_name);
    let mut body = String::new();
    let mut lines = text.lines().peekable();
    while let Some(line) = lines.next() {
        if is_separator(line) {
            blocks.push(parse_block(std::mem::take(&mut name), &body)?);
            body.clear();
            // The next non-empty line must be `MSG: pkg/Type`.
            loop {
                match lines.next() {
                    Some(l) if l.trim().is_empty() => continue,
                    Some(l) => {
                        let l = l.trim();
                        let Some(n) = l.strip_prefix("MSG:") else {
                            return Err(format!(
                                "expected `MSG: pkg/Type` after a separator, found `{l}`"
                            ));
                        };
                        name = normalize_type_name(n);
                        break;
                    }
                    None => {
                        return Err("separator at the end of the schema without a MSG: line".into());
                    }
                }
            }
            continue;
        }
        body.push_str(line);
        body.push('\n');
    }
    blocks.push(parse_block(name, &body)?);
    Ok(blocks)
}

/// Parse one field type text (`float64[9]`, `PointField[]`, `string<=10`, `int32[<=5]`).
fn split_array(ty: &str) -> Result<(&str, ArrayKind), String> {
    let Some(open) = ty.find('[') else {
        return Ok((ty, ArrayKind::Scalar));
    };
    if !ty.ends_with(']') {
        return Err(format!("bad array type `{ty}`"));
    }
    let inner = &ty[open + 1..ty.len() - 1];
    let kind = if inner.is_empty() {
        ArrayKind::Sequence(None)
    } else if let Some(bound) = inner.strip_prefix("<=") {
        ArrayKind::Sequence(Some(
            bound
                .parse()
                .map_err(|_| format!("bad array bound in `{ty}`"))?,
        ))
    } else {
        ArrayKind::Fixed(
            inner
                .parse()
                .map_err(|_| format!("bad array size in `{ty}`"))?,
        )
    };
    Ok((&ty[..open], kind))
}

impl Schema {
    /// Parse `text` (the schema data of an MCAP schema record) for message type `name`.
    pub fn parse(name: &str, text: &str, version: RosVersion) -> Result<Schema, String> {
        let mut raw = split_blocks(name, text)?;
        if version == RosVersion::Ros2 {
            for (fallback_name, fallback_text) in BUILTIN_FALLBACKS_ROS2 {
                if !raw.iter().any(|d| d.name == *fallback_name) {
                    raw.push(parse_block((*fallback_name).to_owned(), fallback_text)?);
                }
            }
        }
        let index: HashMap<String, usize> = raw
            .iter()
            .enumerate()
            .map(|(i, d)| (d.name.clone(), i))
            .collect();
        let mut defs = Vec::with_capacity(raw.len());
        for d in &raw {
            let package = d.name.split('/').next().unwrap_or("");
            let mut fields = Vec::with_capacity(d.fields.len());
            for (ty, fname) in &d.fields {
                let (base_text, array) = split_array(ty)?;
                // `string<=10` → string.
                let base_text = base_text.split("<=").next().unwrap_or(base_text);
                let base = if let Some(p) = Primitive::parse(base_text, version) {
                    BaseType::Primitive(p)
                } else {
                    let full = if base_text == "Header" {
                        "std_msgs/Header".to_owned()
                    } else if base_text.contains('/') {
                        normalize_type_name(base_text)
                    } else {
                        format!("{package}/{base_text}")
                    };
                    let idx = index.get(&full).copied().ok_or_else(|| {
                        format!("field `{fname}` of `{}` has type `{full}`, which the schema does not define", d.name)
                    })?;
                    BaseType::Message(idx)
                };
                fields.push(Field {
                    name: fname.clone(),
                    base,
                    array,
                });
            }
            defs.push(MsgDef {
                name: d.name.clone(),
                fields,
                constants: d.constants.clone(),
            });
        }
        let schema = Schema {
            version,
            defs,
            root: 0,
        };
        schema.check_acyclic()?;
        Ok(schema)
    }

    /// The root definition.
    pub fn root_def(&self) -> &MsgDef {
        &self.defs[self.root]
    }

    /// A recursive message type cannot be decoded; reject it up front.
    fn check_acyclic(&self) -> Result<(), String> {
        fn visit(s: &Schema, i: usize, state: &mut [u8]) -> Result<(), String> {
            match state[i] {
                1 => return Err(format!("message `{}` contains itself", s.defs[i].name)),
                2 => return Ok(()),
                _ => {}
            }
            state[i] = 1;
            for f in &s.defs[i].fields {
                if let BaseType::Message(j) = f.base {
                    visit(s, j, state)?;
                }
            }
            state[i] = 2;
            Ok(())
        }
        let mut state = vec![0u8; self.defs.len()];
        visit(self, self.root, &mut state)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    // Official ROS 2 definition of sensor_msgs/msg/PointCloud2 as rosbag2 embeds it (comments
    // shortened), with PointField's constants, which made `ros2_message` 0.0.5 panic.
    const POINTCLOUD2: &str = "std_msgs/Header header\nuint32 height\nuint32 width\nPointField[] fields\nbool    is_bigendian # Is this data bigendian?\nuint32  point_step\nuint32  row_step\nuint8[] data\nbool is_dense\n================================================================================\nMSG: sensor_msgs/PointField\nuint8 INT8    = 1\nuint8 UINT8   = 2\nuint8 FLOAT64 = 8\nstring name\nuint32 offset\nuint8  datatype\nuint32 count\n================================================================================\nMSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n";

    #[test]
    fn parses_pointcloud2_with_constants_and_implicit_time() {
        let s =
            Schema::parse("sensor_msgs/msg/PointCloud2", POINTCLOUD2, RosVersion::Ros2).unwrap();
        let root = s.root_def();
        assert_eq!(root.name, "sensor_msgs/PointCloud2");
        assert_eq!(root.fields.len(), 9);
        assert_eq!(root.fields[7].array, ArrayKind::Sequence(None));
        let BaseType::Message(pf) = root.fields[3].base else {
            panic!()
        };
        assert_eq!(s.defs[pf].constants.len(), 3);
        assert_eq!(s.defs[pf].fields.len(), 4);
        // builtin_interfaces/Time was not in the text: the fallback was added.
        assert!(s.defs.iter().any(|d| d.name == "builtin_interfaces/Time"));
    }

    #[test]
    fn rejects_undefined_types_and_garbage() {
        assert!(Schema::parse("a/B", "Foo x\n", RosVersion::Ros2).is_err());
        assert!(Schema::parse("a/B", "uint8\n", RosVersion::Ros2).is_err());
        assert!(Schema::parse("a/B", "uint8[x] a\n", RosVersion::Ros2).is_err());
        assert!(Schema::parse("a/B", "uint8 a\n===\nnot a msg line\n", RosVersion::Ros2).is_err());
        assert!(Schema::parse("a/B", "B b\n", RosVersion::Ros2).is_err()); // recursive
    }

    #[test]
    fn ros1_header_time_and_bounded_types() {
        let s = Schema::parse(
            "pkg/M",
            "Header header\nstring<=5 s\nint32[<=3] v\nfloat64[9] K\n===\nMSG: std_msgs/Header\nuint32 seq\ntime stamp\nstring frame_id\n",
            RosVersion::Ros1,
        )
        .unwrap();
        let root = s.root_def();
        assert_eq!(root.fields[1].base, BaseType::Primitive(Primitive::String));
        assert_eq!(root.fields[2].array, ArrayKind::Sequence(Some(3)));
        assert_eq!(root.fields[3].array, ArrayKind::Fixed(9));
        let BaseType::Message(h) = root.fields[0].base else {
            panic!()
        };
        assert_eq!(
            s.defs[h].fields[1].base,
            BaseType::Primitive(Primitive::Time)
        );
    }
}
