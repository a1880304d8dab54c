//! Schema-driven decoding and encoding of ROS 1 and ROS 2 (CDR) messages into [`Value`]s.
//!
//! CDR (ROS 2): a 4-byte encapsulation header (`00 01` little endian, `00 00` big endian; XCDR2
//! `00 07`/`00 06` with 4-byte maximum alignment), then fields with each primitive aligned to its
//! size relative to the end of the header; strings are a u32 length that counts the trailing NUL;
//! sequences a u32 count. ROS 1: little endian, no alignment, strings without NUL, `time` and
//! `duration` as two 32-bit integers. Every read is bounds-checked; array lengths are checked
//! against the bytes left before anything is allocated, so garbage cannot make it allocate
//! gigabytes or panic.

use std::borrow::Cow;
use std::sync::Arc;

use crate::error::FieldError;
use crate::schema::{ArrayKind, BaseType, Field, Primitive, RosVersion, Schema};
use crate::value::Value;

/// Decode one message.
pub fn decode<'a>(schema: &Schema, data: &'a [u8]) -> Result<Value<'a>, FieldError> {
    let mut d = match schema.version {
        RosVersion::Ros1 => Decoder {
            buf: data,
            pos: 0,
            origin: 0,
            big_endian: false,
            max_align: 1,
            ros1: true,
        },
        RosVersion::Ros2 => {
            if data.len() < 4 {
                return Err(FieldError::new(
                    "",
                    format!(
                        "{} bytes is too short for a CDR encapsulation header",
                        data.len()
                    ),
                ));
            }
            let (big_endian, max_align) = match (data[0], data[1]) {
                (0, 0) => (true, 8),
                (0, 1) => (false, 8),
                (0, 6) => (true, 4),
                (0, 7) => (false, 4),
                (a, b) => {
                    return Err(FieldError::new(
                        "",
                        format!(
                            "unsupported CDR encapsulation {a:02x} {b:02x} (plain CDR/XCDR2 only)"
                        ),
                    ));
                }
            };
            Decoder {
                buf: data,
                pos: 4,
                origin: 4,
                big_endian,
                max_align,
                ros1: false,
            }
        }
    };
    let names = field_names(schema);
    d.message(schema, &names, schema.root)
}

/// Encode one message (CDR little endian for ROS 2, ROS 1 serialisation for ROS 1).
pub fn encode(schema: &Schema, value: &Value<'_>) -> Result<Vec<u8>, FieldError> {
    let mut e = Encoder {
        out: Vec::with_capacity(256),
        origin: 0,
        ros1: schema.version == RosVersion::Ros1,
    };
    if !e.ros1 {
        e.out.extend_from_slice(&[0, 1, 0, 0]);
        e.origin = 4;
    }
    e.message(schema, schema.root, value)?;
    Ok(e.out)
}

/// Field names of every definition, shared by all decoded values of the type.
fn field_names(schema: &Schema) -> Vec<Arc<[Arc<str>]>> {
    schema
        .defs
        .iter()
        .map(|d| {
            d.fields
                .iter()
                .map(|f| Arc::from(f.name.as_str()))
                .collect()
        })
        .collect()
}

struct Decoder<'a> {
    buf: &'a [u8],
    pos: usize,
    origin: usize,
    big_endian: bool,
    max_align: usize,
    ros1: bool,
}

macro_rules! read_num {
    ($self:ident, $t:ty) => {{
        let b = $self.take_aligned(std::mem::size_of::<$t>())?;
        let arr: [u8; std::mem::size_of::<$t>()] = b.try_into().expect("length checked");
        if $self.big_endian {
            <$t>::from_be_bytes(arr)
        } else {
            <$t>::from_le_bytes(arr)
        }
    }};
}

impl<'a> Decoder<'a> {
    fn remaining(&self) -> usize {
        self.buf.len() - self.pos
    }

    fn align(&mut self, size: usize) -> Result<(), FieldError> {
        if self.ros1 {
            return Ok(());
        }
        let a = size.min(self.max_align);
        if a > 1 {
            let rel = self.pos - self.origin;
            let pad = (a - rel % a) % a;
            if pad > self.remaining() {
                return Err(self.eof(pad));
            }
            self.pos += pad;
        }
        Ok(())
    }

    fn eof(&self, need: usize) -> FieldError {
        FieldError::new(
            "",
            format!(
                "message ends early: need {need} bytes at offset {}, {} left of {}",
                self.pos,
                self.remaining(),
                self.buf.len()
            ),
        )
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], FieldError> {
        if n > self.remaining() {
            return Err(self.eof(n));
        }
        let s = &self.buf[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    fn take_aligned(&mut self, n: usize) -> Result<&'a [u8], FieldError> {
        self.align(n)?;
        self.take(n)
    }

    fn length(&mut self, min_elem_size: usize) -> Result<usize, FieldError> {
        let n = read_num!(self, u32) as usize;
        let need = n.saturating_mul(min_elem_size.max(1));
        if min_elem_size > 0 && need > self.remaining() {
            return Err(FieldError::new(
                "",
                format!(
                    "length {n} needs at least {need} bytes but only {} are left",
                    self.remaining()
                ),
            ));
        }
        if min_elem_size == 0 && n > 1 << 20 {
            return Err(FieldError::new("", format!("implausible length {n}")));
        }
        Ok(n)
    }

    fn string(&mut self) -> Result<Cow<'a, str>, FieldError> {
        let n = self.length(1)?;
        let mut bytes = self.take(n)?;
        if !self.ros1 {
            // CDR counts the trailing NUL.
            if let [head @ .., 0] = bytes {
                bytes = head;
            }
        }
        std::str::from_utf8(bytes)
            .map(Cow::Borrowed)
            .map_err(|e| FieldError::new("", format!("string is not utf-8: {e}")))
    }

    fn primitive(&mut self, p: Primitive) -> Result<Value<'a>, FieldError> {
        Ok(match p {
            Primitive::Bool => Value::Bool(self.take(1)?[0] != 0),
            Primitive::I8 => Value::I8(self.take(1)?[0] as i8),
            Primitive::U8 => Value::U8(self.take(1)?[0]),
            Primitive::I16 => Value::I16(read_num!(self, i16)),
            Primitive::U16 => Value::U16(read_num!(self, u16)),
            Primitive::I32 => Value::I32(read_num!(self, i32)),
            Primitive::U32 => Value::U32(read_num!(self, u32)),
            Primitive::I64 => Value::I64(read_num!(self, i64)),
            Primitive::U64 => Value::U64(read_num!(self, u64)),
            Primitive::F32 => Value::F32(read_num!(self, f32)),
            Primitive::F64 => Value::F64(read_num!(self, f64)),
            Primitive::String => Value::String(self.string()?),
            Primitive::WString => {
                return Err(FieldError::new("", "wstring fields are not supported"));
            }
            Primitive::Time => {
                let s = read_num!(self, u32);
                let n = read_num!(self, u32);
                Value::Time(s as i64, n as i64)
            }
            Primitive::Duration => {
                let s = read_num!(self, i32);
                let n = read_num!(self, i32);
                Value::Time(s as i64, n as i64)
            }
        })
    }

    fn element(
        &mut self,
        schema: &Schema,
        names: &[Arc<[Arc<str>]>],
        base: &BaseType,
    ) -> Result<Value<'a>, FieldError> {
        match base {
            BaseType::Primitive(p) => self.primitive(*p),
            BaseType::Message(i) => self.message(schema, names, *i),
        }
    }

    fn field(
        &mut self,
        schema: &Schema,
        names: &[Arc<[Arc<str>]>],
        f: &Field,
    ) -> Result<Value<'a>, FieldError> {
        let byte_like = matches!(f.base, BaseType::Primitive(Primitive::U8 | Primitive::I8));
        let n = match f.array {
            ArrayKind::Scalar => return self.element(schema, names, &f.base),
            ArrayKind::Fixed(n) => n,
            ArrayKind::Sequence(bound) => {
                let n = self.length(min_size(schema, &f.base))?;
                if let Some(b) = bound
                    && n > b
                {
                    return Err(FieldError::new(
                        "",
                        format!("length {n} exceeds the bound {b}"),
                    ));
                }
                n
            }
        };
        if byte_like {
            return Ok(Value::Bytes(Cow::Borrowed(self.take(n)?)));
        }
        let min = min_size(schema, &f.base);
        if n.saturating_mul(min) > self.remaining() {
            return Err(self.eof(n * min));
        }
        let mut out = Vec::with_capacity(n.min(self.remaining().max(1)));
        for i in 0..n {
            out.push(
                self.element(schema, names, &f.base)
                    .map_err(|e| e.within(&format!("[{i}]")))?,
            );
        }
        Ok(Value::Array(out))
    }

    fn message(
        &mut self,
        schema: &Schema,
        names: &[Arc<[Arc<str>]>],
        index: usize,
    ) -> Result<Value<'a>, FieldError> {
        let def = &schema.defs[index];
        let mut values = Vec::with_capacity(def.fields.len());
        for f in &def.fields {
            values.push(
                self.field(schema, names, f)
                    .map_err(|e| e.within(&f.name))?,
            );
        }
        Ok(Value::Struct(names[index].clone(), values))
    }
}

/// A lower bound of the wire size of one element (for length sanity checks).
fn min_size(schema: &Schema, base: &BaseType) -> usize {
    match base {
        BaseType::Primitive(p) => p.size().unwrap_or(4),
        BaseType::Message(i) => schema.defs[*i]
            .fields
            .iter()
            .map(|f| match f.array {
                ArrayKind::Scalar => min_size(schema, &f.base),
                ArrayKind::Fixed(n) => n * min_size(schema, &f.base),
                ArrayKind::Sequence(_) => 4,
            })
            .sum(),
    }
}

struct Encoder {
    out: Vec<u8>,
    origin: usize,
    ros1: bool,
}

impl Encoder {
    fn align(&mut self, size: usize) {
        if self.ros1 || size <= 1 {
            return;
        }
        let rel = self.out.len() - self.origin;
        let pad = (size - rel % size) % size;
        self.out.resize(self.out.len() + pad, 0);
    }

    fn put(&mut self, bytes: &[u8]) {
        self.align(bytes.len());
        self.out.extend_from_slice(bytes);
    }

    fn put_len(&mut self, n: usize) -> Result<(), FieldError> {
        let n =
            u32::try_from(n).map_err(|_| FieldError::new("", format!("length {n} exceeds u32")))?;
        self.put(&n.to_le_bytes());
        Ok(())
    }

    fn primitive(&mut self, p: Primitive, v: &Value<'_>) -> Result<(), FieldError> {
        let mismatch = || FieldError::new("", format!("schema wants {p:?}, value is {}", v.kind()));
        match (p, v) {
            (Primitive::Bool, Value::Bool(b)) => self.out.push(*b as u8),
            (Primitive::I8, Value::I8(x)) => self.out.push(*x as u8),
            (Primitive::U8, Value::U8(x)) => self.out.push(*x),
            (Primitive::I16, Value::I16(x)) => self.put(&x.to_le_bytes()),
            (Primitive::U16, Value::U16(x)) => self.put(&x.to_le_bytes()),
            (Primitive::I32, Value::I32(x)) => self.put(&x.to_le_bytes()),
            (Primitive::U32, Value::U32(x)) => self.put(&x.to_le_bytes()),
            (Primitive::I64, Value::I64(x)) => self.put(&x.to_le_bytes()),
            (Primitive::U64, Value::U64(x)) => self.put(&x.to_le_bytes()),
            (Primitive::F32, Value::F32(x)) => self.put(&x.to_le_bytes()),
            (Primitive::F64, Value::F64(x)) => self.put(&x.to_le_bytes()),
            (Primitive::String, Value::String(s)) => {
                if self.ros1 {
                    self.put_len(s.len())?;
                    self.out.extend_from_slice(s.as_bytes());
                } else {
                    self.put_len(s.len() + 1)?;
                    self.out.extend_from_slice(s.as_bytes());
                    self.out.push(0);
                }
            }
            (Primitive::Time, Value::Time(s, n)) => {
                let s = u32::try_from(*s).map_err(|_| {
                    FieldError::new("", format!("time {s} s does not fit ROS 1 time"))
                })?;
                self.put(&s.to_le_bytes());
                self.put(&(*n as u32).to_le_bytes());
            }
            (Primitive::Duration, Value::Time(s, n)) => {
                self.put(&(*s as i32).to_le_bytes());
                self.put(&(*n as i32).to_le_bytes());
            }
            _ => return Err(mismatch()),
        }
        Ok(())
    }

    fn element(
        &mut self,
        schema: &Schema,
        base: &BaseType,
        v: &Value<'_>,
    ) -> Result<(), FieldError> {
        match base {
            BaseType::Primitive(p) => self.primitive(*p, v),
            BaseType::Message(i) => self.message(schema, *i, v),
        }
    }

    fn field(&mut self, schema: &Schema, f: &Field, v: &Value<'_>) -> Result<(), FieldError> {
        let byte_like = matches!(f.base, BaseType::Primitive(Primitive::U8 | Primitive::I8));
        if f.array == ArrayKind::Scalar {
            return self.element(schema, &f.base, v);
        }
        let n = match v {
            Value::Bytes(b) if byte_like => b.len(),
            Value::Array(a) => a.len(),
            _ => {
                return Err(FieldError::new(
                    "",
                    format!("schema wants an array, value is {}", v.kind()),
                ));
            }
        };
        match f.array {
            ArrayKind::Fixed(want) if want != n => {
                return Err(FieldError::new(
                    "",
                    format!("fixed array of {want} given {n} elements"),
                ));
            }
            ArrayKind::Sequence(Some(b)) if n > b => {
                return Err(FieldError::new(
                    "",
                    format!("length {n} exceeds the bound {b}"),
                ));
            }
            ArrayKind::Sequence(_) => self.put_len(n)?,
            _ => {}
        }
        match v {
            Value::Bytes(b) => self.out.extend_from_slice(b),
            Value::Array(a) => {
                for (i, e) in a.iter().enumerate() {
                    self.element(schema, &f.base, e)
                        .map_err(|e| e.within(&format!("[{i}]")))?;
                }
            }
            _ => unreachable!("checked above"),
        }
        Ok(())
    }

    fn message(&mut self, schema: &Schema, index: usize, v: &Value<'_>) -> Result<(), FieldError> {
        let def = &schema.defs[index];
        for f in &def.fields {
            let fv = v.field(&f.name)?;
            self.field(schema, f, fv).map_err(|e| e.within(&f.name))?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::value::strukt;

    fn schema(text: &str, v: RosVersion) -> Schema {
        Schema::parse("t/M", text, v).unwrap()
    }

    #[test]
    fn cdr_alignment_matches_the_spec() {
        // uint8 then float64: the float is aligned to 8 relative to the end of the 4-byte header,
        // so 1 + 7 padding bytes precede it (OMG CDR, XCDR1).
        let s = schema(
            "uint8 a\nfloat64 b\nstring c\nuint16[] d\n",
            RosVersion::Ros2,
        );
        let v = strukt(vec![
            ("a", Value::U8(7)),
            ("b", Value::F64(1.5)),
            ("c", Value::String("hi".into())),
            ("d", Value::Array(vec![Value::U16(1), Value::U16(2)])),
        ]);
        let bytes = encode(&s, &v).unwrap();
        let mut want = vec![0u8, 1, 0, 0, 7, 0, 0, 0, 0, 0, 0, 0];
        want.extend_from_slice(&1.5f64.to_le_bytes());
        want.extend_from_slice(&3u32.to_le_bytes());
        want.extend_from_slice(b"hi\0");
        want.push(0); // pad to 4 for the sequence length
        want.extend_from_slice(&2u32.to_le_bytes());
        want.extend_from_slice(&[1, 0, 2, 0]);
        assert_eq!(bytes, want);
        assert_eq!(decode(&s, &bytes).unwrap(), v);
    }

    #[test]
    fn ros1_has_no_alignment_and_no_nul() {
        let s = schema("uint8 a\nfloat64 b\nstring c\ntime t\n", RosVersion::Ros1);
        let v = strukt(vec![
            ("a", Value::U8(7)),
            ("b", Value::F64(1.5)),
            ("c", Value::String("hi".into())),
            ("t", Value::Time(3, 4)),
        ]);
        let bytes = encode(&s, &v).unwrap();
        assert_eq!(bytes.len(), 1 + 8 + 4 + 2 + 8);
        assert_eq!(decode(&s, &bytes).unwrap(), v);
    }

    #[test]
    fn big_endian_cdr_decodes() {
        let s = schema("uint32 a\nfloat32 b\n", RosVersion::Ros2);
        let mut bytes = vec![0u8, 0, 0, 0];
        bytes.extend_from_slice(&0x01020304u32.to_be_bytes());
        bytes.extend_from_slice(&2.5f32.to_be_bytes());
        let v = decode(&s, &bytes).unwrap();
        assert_eq!(v.field("a").unwrap(), &Value::U32(0x01020304));
        assert_eq!(v.field("b").unwrap(), &Value::F32(2.5));
    }

    #[test]
    fn truncation_and_huge_lengths_are_errors_with_the_field() {
        let s = schema("uint8[] data\nstring name\n", RosVersion::Ros2);
        let mut bytes = vec![0u8, 1, 0, 0];
        bytes.extend_from_slice(&u32::MAX.to_le_bytes());
        let err = decode(&s, &bytes).unwrap_err();
        assert_eq!(err.field, "data");
        let v = strukt(vec![
            ("data", Value::Bytes(vec![1, 2, 3].into())),
            ("name", Value::String("abc".into())),
        ]);
        let full = encode(&s, &v).unwrap();
        for cut in 0..full.len() {
            assert!(decode(&s, &full[..cut]).is_err(), "cut at {cut}");
        }
    }
}
