//! Typed ROS messages: conversion between decoded [`Value`]s and spf's data types.
//!
//! Each type implements [`RosMessage`]: its normalised type name, `from_value` (accepting both
//! the ROS 1 and the ROS 2 layout of the message) and `to_value` (for the version being written).

/// Built-in message definitions for writing.
pub mod defs;
mod geometry;
mod grid_map;
mod image;
mod point_cloud2;

use nalgebra::{Quaternion, Translation3, UnitQuaternion};
use spf_types::{Isometry, Stamp};

pub use geometry::{PoseWithCovarianceStamped, TfMessage};
pub use image::{CompressedImageMsg, DecodedImage, ImageMsg};
pub use point_cloud2::{PointCloud2Msg, PointDatatype, PointFieldDesc};

use crate::error::FieldError;
use crate::schema::RosVersion;
use crate::value::{Value, get, strukt};

/// A message type spf reads and writes.
pub trait RosMessage: Sized {
    /// Normalised type name, `pkg/Type`.
    const TYPE: &'static str;
    /// Convert from a decoded value (ROS 1 or ROS 2 layout).
    fn from_value(v: &Value<'_>) -> Result<Self, FieldError>;
    /// Convert to a value in the layout of `version`.
    fn to_value(&self, version: RosVersion) -> Value<'_>;
}

/// `std_msgs/Header` → (stamp, frame_id). Accepts ROS 1 `time` and ROS 2
/// `builtin_interfaces/Time` (`sec`/`nanosec`, or `secs`/`nsecs` as some converters write).
pub(crate) fn header_from(v: &Value<'_>) -> Result<(Stamp, String), FieldError> {
    let h = v.field("header")?;
    let stamp = get(h, "stamp", stamp_from).map_err(|e| e.within("header"))?;
    let frame =
        get(h, "frame_id", |f| f.as_str().map(str::to_owned)).map_err(|e| e.within("header"))?;
    Ok((stamp, frame))
}

/// A time value → [`Stamp`].
pub(crate) fn stamp_from(t: &Value<'_>) -> Result<Stamp, FieldError> {
    let (sec, nsec) = match t {
        Value::Time(s, n) => (*s, *n),
        Value::Struct(..) => {
            let sec = t.field("sec").or_else(|_| t.field("secs"))?.as_f64()? as i64;
            let nsec = t.field("nanosec").or_else(|_| t.field("nsecs"))?.as_f64()? as i64;
            (sec, nsec)
        }
        _ => {
            return Err(FieldError::new(
                "",
                format!("expected a time, found {}", t.kind()),
            ));
        }
    };
    if !(0..1_000_000_000).contains(&nsec) {
        return Err(FieldError::new(
            "nanosec",
            format!("{nsec} is outside [0, 1e9)"),
        ));
    }
    Ok(Stamp(
        sec.saturating_mul(1_000_000_000).saturating_add(nsec),
    ))
}

pub(crate) fn time_value(stamp: Stamp, version: RosVersion) -> Value<'static> {
    let (sec, nsec) = stamp.to_sec_nsec();
    match version {
        RosVersion::Ros1 => Value::Time(sec, nsec as i64),
        RosVersion::Ros2 => strukt(vec![
            ("sec", Value::I32(sec as i32)),
            ("nanosec", Value::U32(nsec)),
        ]),
    }
}

pub(crate) fn header_value<'a>(stamp: Stamp, frame_id: &'a str, version: RosVersion) -> Value<'a> {
    match version {
        RosVersion::Ros1 => strukt(vec![
            ("seq", Value::U32(0)),
            ("stamp", time_value(stamp, version)),
            ("frame_id", Value::String(frame_id.into())),
        ]),
        RosVersion::Ros2 => strukt(vec![
            ("stamp", time_value(stamp, version)),
            ("frame_id", Value::String(frame_id.into())),
        ]),
    }
}

pub(crate) fn f64_field(v: &Value<'_>, name: &str) -> Result<f64, FieldError> {
    get(v, name, |f| f.as_f64())
}

pub(crate) fn u32_field(v: &Value<'_>, name: &str) -> Result<u32, FieldError> {
    get(v, name, |f| {
        let x = f.as_u64()?;
        u32::try_from(x).map_err(|_| FieldError::new("", format!("{x} exceeds u32")))
    })
}

pub(crate) fn vec3_from(v: &Value<'_>) -> Result<[f64; 3], FieldError> {
    Ok([f64_field(v, "x")?, f64_field(v, "y")?, f64_field(v, "z")?])
}

pub(crate) fn vec3_value(p: [f64; 3]) -> Value<'static> {
    strukt(vec![
        ("x", Value::F64(p[0])),
        ("y", Value::F64(p[1])),
        ("z", Value::F64(p[2])),
    ])
}

/// A `geometry_msgs/Quaternion` → unit quaternion. Non-finite or (near-)zero quaternions are
/// errors; others are normalised.
pub(crate) fn quat_from(v: &Value<'_>) -> Result<UnitQuaternion<f64>, FieldError> {
    let q = Quaternion::new(
        f64_field(v, "w")?,
        f64_field(v, "x")?,
        f64_field(v, "y")?,
        f64_field(v, "z")?,
    );
    let n = q.norm();
    if !n.is_finite() || n < 1e-6 {
        return Err(FieldError::new(
            "",
            format!("quaternion {:?} has norm {n}", q.coords.as_slice()),
        ));
    }
    // Keep already-unit quaternions bit-exact (what was written is what is read); renormalise
    // only those that drifted.
    if (n - 1.0).abs() <= 1e-9 {
        Ok(UnitQuaternion::new_unchecked(q))
    } else {
        Ok(UnitQuaternion::from_quaternion(q))
    }
}

pub(crate) fn quat_value(q: &UnitQuaternion<f64>) -> Value<'static> {
    strukt(vec![
        ("x", Value::F64(q.i)),
        ("y", Value::F64(q.j)),
        ("z", Value::F64(q.k)),
        ("w", Value::F64(q.w)),
    ])
}

/// `geometry_msgs/Pose` (position/orientation) or `Transform` (translation/rotation).
pub(crate) fn isometry_from(v: &Value<'_>, pos: &str, rot: &str) -> Result<Isometry, FieldError> {
    let t = get(v, pos, vec3_from)?;
    if t.iter().any(|x| !x.is_finite()) {
        return Err(FieldError::new(
            pos,
            format!("non-finite translation {t:?}"),
        ));
    }
    let q = get(v, rot, quat_from)?;
    Ok(Isometry::from_parts(Translation3::new(t[0], t[1], t[2]), q))
}

pub(crate) fn isometry_value(iso: &Isometry, pos: &str, rot: &str) -> Value<'static> {
    let t = iso.translation.vector;
    strukt(vec![
        (pos, vec3_value([t.x, t.y, t.z])),
        (rot, quat_value(&iso.rotation)),
    ])
}

pub(crate) fn f64_array<const N: usize>(v: &Value<'_>, name: &str) -> Result<[f64; N], FieldError> {
    get(v, name, |f| {
        let xs = f.as_f64_vec()?;
        <[f64; N]>::try_from(xs.as_slice())
            .map_err(|_| FieldError::new("", format!("expected {N} values, found {}", xs.len())))
    })
}

pub(crate) fn f64_array_value(xs: &[f64]) -> Value<'static> {
    Value::Array(xs.iter().map(|&x| Value::F64(x)).collect())
}

/// The header stamp of any message that has a `header` field, ns.
pub fn header_stamp_of(v: &Value<'_>) -> Option<i64> {
    header_from(v).ok().map(|(s, _)| s.0)
}

/// Decode `data` as a message of the built-in type `type_name` (normalised `pkg/Type`) in
/// `version`, convert it to its typed form, and for clouds and images also to spf's pixel and
/// point formats — everything a reader does with a message. Used by the robustness tests and the
/// mutation benchmark: any input must give `Ok` or a [`FieldError`], never a panic.
pub fn decode_builtin(
    schema: &crate::schema::Schema,
    type_name: &str,
    data: &[u8],
) -> Result<(), FieldError> {
    let v = crate::codec::decode(schema, data)?;
    match type_name {
        PointCloud2Msg::TYPE => {
            PointCloud2Msg::from_value(&v)?.to_point_cloud()?;
        }
        ImageMsg::TYPE => {
            ImageMsg::from_value(&v)?.decode()?;
        }
        CompressedImageMsg::TYPE => {
            CompressedImageMsg::from_value(&v)?.decode()?;
        }
        TfMessage::TYPE => {
            TfMessage::from_value(&v)?;
        }
        spf_types::CameraInfo::TYPE => {
            spf_types::CameraInfo::from_value(&v)?;
        }
        spf_types::JointState::TYPE => {
            spf_types::JointState::from_value(&v)?;
        }
        spf_types::Odometry::TYPE => {
            spf_types::Odometry::from_value(&v)?;
        }
        "geometry_msgs/PoseStamped" | "geometry_msgs/PoseWithCovarianceStamped" => {
            spf_types::PoseStamped::from_value(&v)?;
        }
        spf_types::GridMap::TYPE => {
            spf_types::GridMap::from_value(&v)?;
        }
        _ => {}
    }
    Ok(())
}
