//! Dynamic message values, decoded by walking a [`Schema`](crate::schema::Schema).
//! Byte arrays (`uint8[]`, the payload of clouds and images) are borrowed from the message buffer.

use std::borrow::Cow;
use std::sync::Arc;

use crate::error::FieldError;

/// A decoded value.
#[derive(Debug, Clone, PartialEq)]
pub enum Value<'a> {
    /// `bool`.
    Bool(bool),
    /// `int8`.
    I8(i8),
    /// `uint8`, `char`, `byte`.
    U8(u8),
    /// `int16`.
    I16(i16),
    /// `uint16`.
    U16(u16),
    /// `int32`.
    I32(i32),
    /// `uint32`.
    U32(u32),
    /// `int64`.
    I64(i64),
    /// `uint64`.
    U64(u64),
    /// `float32`.
    F32(f32),
    /// `float64`.
    F64(f64),
    /// `string`.
    String(Cow<'a, str>),
    /// ROS 1 `time`/`duration` (seconds, nanoseconds).
    Time(i64, i64),
    /// Array of `uint8`/`int8`/`char`/`byte` (borrowed from the message where possible).
    Bytes(Cow<'a, [u8]>),
    /// Any other array.
    Array(Vec<Value<'a>>),
    /// A nested message: field names (shared by all values of the type) and values.
    Struct(Arc<[Arc<str>]>, Vec<Value<'a>>),
}

/// Build a struct value from `(name, value)` pairs (used by the typed encoders).
pub fn strukt<'a>(pairs: Vec<(&str, Value<'a>)>) -> Value<'a> {
    let names: Arc<[Arc<str>]> = pairs.iter().map(|(n, _)| Arc::from(*n)).collect();
    Value::Struct(names, pairs.into_iter().map(|(_, v)| v).collect())
}

impl<'a> Value<'a> {
    /// A short name of the variant, for error messages.
    pub fn kind(&self) -> &'static str {
        match self {
            Value::Bool(_) => "bool",
            Value::I8(_) => "int8",
            Value::U8(_) => "uint8",
            Value::I16(_) => "int16",
            Value::U16(_) => "uint16",
            Value::I32(_) => "int32",
            Value::U32(_) => "uint32",
            Value::I64(_) => "int64",
            Value::U64(_) => "uint64",
            Value::F32(_) => "float32",
            Value::F64(_) => "float64",
            Value::String(_) => "string",
            Value::Time(..) => "time",
            Value::Bytes(_) => "bytes",
            Value::Array(_) => "array",
            Value::Struct(..) => "message",
        }
    }

    /// The field `name` of a struct value (exact name first, then case-insensitive, so ROS 1's
    /// `D`/`K` and ROS 2's `d`/`k` both answer).
    pub fn field(&self, name: &str) -> Result<&Value<'a>, FieldError> {
        let Value::Struct(names, values) = self else {
            return Err(FieldError::new(
                name,
                format!("expected a message, found {}", self.kind()),
            ));
        };
        let i = names
            .iter()
            .position(|n| &**n == name)
            .or_else(|| names.iter().position(|n| n.eq_ignore_ascii_case(name)))
            .ok_or_else(|| {
                let have: Vec<&str> = names.iter().map(|n| &**n).collect();
                FieldError::new(name, format!("missing (message has {})", have.join(", ")))
            })?;
        Ok(&values[i])
    }

    /// True when the struct has a field `name` (case-insensitive).
    pub fn has_field(&self, name: &str) -> bool {
        matches!(self, Value::Struct(names, _) if names.iter().any(|n| n.eq_ignore_ascii_case(name)))
    }

    /// Any numeric value as f64.
    pub fn as_f64(&self) -> Result<f64, FieldError> {
        Ok(match *self {
            Value::I8(v) => v as f64,
            Value::U8(v) => v as f64,
            Value::I16(v) => v as f64,
            Value::U16(v) => v as f64,
            Value::I32(v) => v as f64,
            Value::U32(v) => v as f64,
            Value::I64(v) => v as f64,
            Value::U64(v) => v as f64,
            Value::F32(v) => v as f64,
            Value::F64(v) => v,
            _ => {
                return Err(FieldError::new(
                    "",
                    format!("expected a number, found {}", self.kind()),
                ));
            }
        })
    }

    /// An integer value as u64 (negative or fractional values are errors).
    pub fn as_u64(&self) -> Result<u64, FieldError> {
        let bad = || FieldError::new("", format!("expected an unsigned integer, found {self:?}"));
        Ok(match *self {
            Value::Bool(b) => b as u64,
            Value::U8(v) => v as u64,
            Value::U16(v) => v as u64,
            Value::U32(v) => v as u64,
            Value::U64(v) => v,
            Value::I8(v) => u64::try_from(v).map_err(|_| bad())?,
            Value::I16(v) => u64::try_from(v).map_err(|_| bad())?,
            Value::I32(v) => u64::try_from(v).map_err(|_| bad())?,
            Value::I64(v) => u64::try_from(v).map_err(|_| bad())?,
            _ => return Err(bad()),
        })
    }

    /// A bool (or an integer 0/1, as ROS 1 `uint8 is_bigendian` in Image).
    pub fn as_bool(&self) -> Result<bool, FieldError> {
        match self {
            Value::Bool(b) => Ok(*b),
            _ => Ok(self.as_u64()? != 0),
        }
    }

    /// A string.
    pub fn as_str(&self) -> Result<&str, FieldError> {
        match self {
            Value::String(s) => Ok(s),
            _ => Err(FieldError::new(
                "",
                format!("expected a string, found {}", self.kind()),
            )),
        }
    }

    /// A byte array.
    pub fn as_bytes(&self) -> Result<&[u8], FieldError> {
        match self {
            Value::Bytes(b) => Ok(b),
            _ => Err(FieldError::new(
                "",
                format!("expected a byte array, found {}", self.kind()),
            )),
        }
    }

    /// An array's elements.
    pub fn as_array(&self) -> Result<&[Value<'a>], FieldError> {
        match self {
            Value::Array(a) => Ok(a),
            _ => Err(FieldError::new(
                "",
                format!("expected an array, found {}", self.kind()),
            )),
        }
    }

    /// A numeric array as f64s.
    pub fn as_f64_vec(&self) -> Result<Vec<f64>, FieldError> {
        match self {
            Value::Bytes(b) => Ok(b.iter().map(|&v| v as f64).collect()),
            _ => self
                .as_array()?
                .iter()
                .enumerate()
                .map(|(i, v)| v.as_f64().map_err(|e| e.within(&format!("[{i}]"))))
                .collect(),
        }
    }

    /// Detach from the borrowed buffer.
    pub fn into_owned(self) -> Value<'static> {
        match self {
            Value::Bool(v) => Value::Bool(v),
            Value::I8(v) => Value::I8(v),
            Value::U8(v) => Value::U8(v),
            Value::I16(v) => Value::I16(v),
            Value::U16(v) => Value::U16(v),
            Value::I32(v) => Value::I32(v),
            Value::U32(v) => Value::U32(v),
            Value::I64(v) => Value::I64(v),
            Value::U64(v) => Value::U64(v),
            Value::F32(v) => Value::F32(v),
            Value::F64(v) => Value::F64(v),
            Value::Time(s, n) => Value::Time(s, n),
            Value::String(s) => Value::String(Cow::Owned(s.into_owned())),
            Value::Bytes(b) => Value::Bytes(Cow::Owned(b.into_owned())),
            Value::Array(a) => Value::Array(a.into_iter().map(Value::into_owned).collect()),
            Value::Struct(n, v) => Value::Struct(n, v.into_iter().map(Value::into_owned).collect()),
        }
    }
}

/// Read a field of a struct and convert it, prefixing errors with the field name.
pub fn get<'v, 'a, T>(
    v: &'v Value<'a>,
    name: &str,
    conv: impl FnOnce(&'v Value<'a>) -> Result<T, FieldError>,
) -> Result<T, FieldError> {
    let f = v.field(name)?;
    conv(f).map_err(|e| e.within(name))
}
