//! `sensor_msgs/PointCloud2` with any field layout.

use spf_types::PointCloud;

use super::*;

/// `sensor_msgs/PointField` datatypes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PointDatatype {
    /// 1 = INT8.
    I8,
    /// 2 = UINT8.
    U8,
    /// 3 = INT16.
    I16,
    /// 4 = UINT16.
    U16,
    /// 5 = INT32.
    I32,
    /// 6 = UINT32.
    U32,
    /// 7 = FLOAT32.
    F32,
    /// 8 = FLOAT64.
    F64,
}

impl PointDatatype {
    /// From the ROS code (1..=8).
    pub fn from_code(code: u8) -> Option<Self> {
        Some(match code {
            1 => Self::I8,
            2 => Self::U8,
            3 => Self::I16,
            4 => Self::U16,
            5 => Self::I32,
            6 => Self::U32,
            7 => Self::F32,
            8 => Self::F64,
            _ => return None,
        })
    }

    /// The ROS code.
    pub fn code(self) -> u8 {
        self as u8 + 1
    }

    /// Size in bytes.
    pub fn size(self) -> usize {
        match self {
            Self::I8 | Self::U8 => 1,
            Self::I16 | Self::U16 => 2,
            Self::I32 | Self::U32 | Self::F32 => 4,
            Self::F64 => 8,
        }
    }

    /// Read one value at the start of `b` (at least `size()` bytes) as f64.
    #[inline]
    fn read(self, b: &[u8], big_endian: bool) -> f64 {
        macro_rules! rd {
            ($t:ty, $n:expr) => {{
                let a: [u8; $n] = b[..$n].try_into().expect("size checked");
                (if big_endian {
                    <$t>::from_be_bytes(a)
                } else {
                    <$t>::from_le_bytes(a)
                }) as f64
            }};
        }
        match self {
            Self::I8 => b[0] as i8 as f64,
            Self::U8 => b[0] as f64,
            Self::I16 => rd!(i16, 2),
            Self::U16 => rd!(u16, 2),
            Self::I32 => rd!(i32, 4),
            Self::U32 => rd!(u32, 4),
            Self::F32 => rd!(f32, 4),
            Self::F64 => rd!(f64, 8),
        }
    }
}

/// One `sensor_msgs/PointField`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PointFieldDesc {
    /// Field name (`x`, `intensity`, …).
    pub name: String,
    /// Byte offset within a point.
    pub offset: u32,
    /// Datatype code as in the message (1..=8 are valid).
    pub datatype: u8,
    /// Number of elements.
    pub count: u32,
}

/// `sensor_msgs/PointCloud2` as it is on the wire.
#[derive(Debug, Clone, PartialEq)]
pub struct PointCloud2Msg {
    /// Header stamp.
    pub stamp: Stamp,
    /// Header frame.
    pub frame_id: String,
    /// Rows.
    pub height: u32,
    /// Points per row.
    pub width: u32,
    /// Field layout.
    pub fields: Vec<PointFieldDesc>,
    /// Byte order of `data`.
    pub is_bigendian: bool,
    /// Bytes per point.
    pub point_step: u32,
    /// Bytes per row.
    pub row_step: u32,
    /// Point data, `row_step * height` bytes.
    pub data: Vec<u8>,
    /// True when no point is invalid (NaN).
    pub is_dense: bool,
}

impl RosMessage for PointCloud2Msg {
    const TYPE: &'static str = "sensor_msgs/PointCloud2";

    fn from_value(v: &Value<'_>) -> Result<Self, FieldError> {
        let (stamp, frame_id) = header_from(v)?;
        let fields = get(v, "fields", |f| {
            f.as_array()?
                .iter()
                .enumerate()
                .map(|(i, pf)| {
                    let r = (|| {
                        Ok(PointFieldDesc {
                            name: get(pf, "name", |n| n.as_str().map(str::to_owned))?,
                            offset: u32_field(pf, "offset")?,
                            datatype: u32_field(pf, "datatype")? as u8,
                            count: u32_field(pf, "count")?,
                        })
                    })();
                    r.map_err(|e: FieldError| e.within(&format!("[{i}]")))
                })
                .collect::<Result<Vec<_>, _>>()
        })?;
        Ok(PointCloud2Msg {
            stamp,
            frame_id,
            height: u32_field(v, "height")?,
            width: u32_field(v, "width")?,
            fields,
            is_bigendian: get(v, "is_bigendian", |f| f.as_bool())?,
            point_step: u32_field(v, "point_step")?,
            row_step: u32_field(v, "row_step")?,
            data: get(v, "data", |f| f.as_bytes().map(<[u8]>::to_vec))?,
            is_dense: get(v, "is_dense", |f| f.as_bool())?,
        })
    }

    fn to_value(&self, version: RosVersion) -> Value<'_> {
        let fields = self
            .fields
            .iter()
            .map(|f| {
                strukt(vec![
                    ("name", Value::String(f.name.as_str().into())),
                    ("offset", Value::U32(f.offset)),
                    ("datatype", Value::U8(f.datatype)),
                    ("count", Value::U32(f.count)),
                ])
            })
            .collect();
        strukt(vec![
            ("header", header_value(self.stamp, &self.frame_id, version)),
            ("height", Value::U32(self.height)),
            ("width", Value::U32(self.width)),
            ("fields", Value::Array(fields)),
            ("is_bigendian", Value::Bool(self.is_bigendian)),
            ("point_step", Value::U32(self.point_step)),
            ("row_step", Value::U32(self.row_step)),
            ("data", Value::Bytes(self.data.as_slice().into())),
            ("is_dense", Value::Bool(self.is_dense)),
        ])
    }
}

impl PointCloud2Msg {
    /// Check the layout against the data: every field fits in `point_step`, rows fit in
    /// `row_step`, and `data` is exactly `row_step * height` bytes.
    pub fn validate(&self) -> Result<(), FieldError> {
        for (i, f) in self.fields.iter().enumerate() {
            let dt = PointDatatype::from_code(f.datatype).ok_or_else(|| {
                FieldError::new(
                    format!("fields[{i}].datatype"),
                    format!("unknown datatype {} (valid: 1..=8)", f.datatype),
                )
            })?;
            let end = f.offset as u64 + dt.size() as u64 * f.count as u64;
            if end > self.point_step as u64 {
                return Err(FieldError::new(
                    format!("fields[{i}]"),
                    format!(
                        "field `{}` (offset {}, {} × {} bytes) overruns point_step {}",
                        f.name,
                        f.offset,
                        f.count,
                        dt.size(),
                        self.point_step
                    ),
                ));
            }
        }
        let row_bytes = self.width as u64 * self.point_step as u64;
        if row_bytes > self.row_step as u64 {
            return Err(FieldError::new(
                "row_step",
                format!(
                    "row_step {} < width {} × point_step {}",
                    self.row_step, self.width, self.point_step
                ),
            ));
        }
        let want = self.row_step as u64 * self.height as u64;
        if want != self.data.len() as u64 {
            return Err(FieldError::new(
                "data",
                format!(
                    "{} bytes, but row_step {} × height {} = {want}",
                    self.data.len(),
                    self.row_step,
                    self.height
                ),
            ));
        }
        Ok(())
    }

    /// The field called `name`.
    pub fn field(&self, name: &str) -> Option<&PointFieldDesc> {
        self.fields.iter().find(|f| f.name == name)
    }

    /// Total number of points, `width * height`.
    pub fn point_count(&self) -> usize {
        self.width as usize * self.height as usize
    }

    /// Convert to a [`PointCloud`]: x, y, z (any numeric datatype) as f32, and every other
    /// field as an f32 channel (fields with `count > 1` become `name_0`, `name_1`, …). Points
    /// keep their place; invalid points stay NaN. Fails when x, y or z is missing.
    pub fn to_point_cloud(&self) -> Result<PointCloud, FieldError> {
        self.validate()?;
        let mut xyz_fields = [None; 3];
        for (k, axis) in ["x", "y", "z"].into_iter().enumerate() {
            let f = self.field(axis).ok_or_else(|| {
                FieldError::new(
                    "fields",
                    format!("no `{axis}` field (have {:?})", self.names()),
                )
            })?;
            xyz_fields[k] = Some((
                f.offset as usize,
                PointDatatype::from_code(f.datatype).expect("validated"),
            ));
        }
        let xyz_fields = xyz_fields.map(|f| f.expect("set above"));
        let n = self.point_count();
        let be = self.is_bigendian;
        let ps = self.point_step as usize;
        let mut xyz = Vec::with_capacity(n);
        let mut extra: Vec<(String, usize, PointDatatype, Vec<f32>)> = Vec::new();
        for f in &self.fields {
            if matches!(f.name.as_str(), "x" | "y" | "z") {
                continue;
            }
            let dt = PointDatatype::from_code(f.datatype).expect("validated");
            for c in 0..f.count as usize {
                let name = if f.count == 1 {
                    f.name.clone()
                } else {
                    format!("{}_{c}", f.name)
                };
                extra.push((
                    name,
                    f.offset as usize + c * dt.size(),
                    dt,
                    Vec::with_capacity(n),
                ));
            }
        }
        let all_f32_le = !be && xyz_fields.iter().all(|(_, dt)| *dt == PointDatatype::F32);
        for row in 0..self.height as usize {
            let row_data = &self.data[row * self.row_step as usize..];
            for col in 0..self.width as usize {
                let p = &row_data[col * ps..col * ps + ps];
                if all_f32_le {
                    let rd =
                        |o: usize| f32::from_le_bytes(p[o..o + 4].try_into().expect("validated"));
                    xyz.push([
                        rd(xyz_fields[0].0),
                        rd(xyz_fields[1].0),
                        rd(xyz_fields[2].0),
                    ]);
                } else {
                    xyz.push(xyz_fields.map(|(o, dt)| dt.read(&p[o..], be) as f32));
                }
                for (_, o, dt, out) in &mut extra {
                    out.push(dt.read(&p[*o..], be) as f32);
                }
            }
        }
        Ok(PointCloud {
            stamp: self.stamp,
            frame_id: self.frame_id.clone(),
            width: self.width,
            height: self.height,
            xyz,
            channels: extra.into_iter().map(|(n, _, _, v)| (n, v)).collect(),
        })
    }

    fn names(&self) -> Vec<&str> {
        self.fields.iter().map(|f| f.name.as_str()).collect()
    }

    /// Build a little-endian message from a cloud: x, y, z as FLOAT32 and every channel as
    /// FLOAT32, except those named in `u8_channels`, stored as UINT8 (values rounded and
    /// clamped to 0..=255; NaN → 0). `is_dense` is computed from the points.
    pub fn from_point_cloud(cloud: &PointCloud, u8_channels: &[&str]) -> Result<Self, FieldError> {
        let n = cloud.xyz.len();
        if cloud.width as usize * cloud.height as usize != n {
            return Err(FieldError::new(
                "width",
                format!(
                    "width {} × height {} != {n} points",
                    cloud.width, cloud.height
                ),
            ));
        }
        let mut fields = Vec::new();
        let mut offset = 0u32;
        for axis in ["x", "y", "z"] {
            fields.push(PointFieldDesc {
                name: axis.into(),
                offset,
                datatype: PointDatatype::F32.code(),
                count: 1,
            });
            offset += 4;
        }
        let mut layout = Vec::new();
        for (name, values) in &cloud.channels {
            if values.len() != n {
                return Err(FieldError::new(
                    name.as_str(),
                    format!("channel has {} values for {n} points", values.len()),
                ));
            }
            let dt = if u8_channels.contains(&name.as_str()) {
                PointDatatype::U8
            } else {
                PointDatatype::F32
            };
            fields.push(PointFieldDesc {
                name: name.clone(),
                offset,
                datatype: dt.code(),
                count: 1,
            });
            layout.push((dt, values));
            offset += dt.size() as u32;
        }
        let point_step = offset;
        let mut data = Vec::with_capacity(n * point_step as usize);
        for (i, p) in cloud.xyz.iter().enumerate() {
            for v in p {
                data.extend_from_slice(&v.to_le_bytes());
            }
            for (dt, values) in &layout {
                match dt {
                    PointDatatype::U8 => {
                        let v = values[i];
                        data.push(if v.is_nan() {
                            0
                        } else {
                            v.round().clamp(0.0, 255.0) as u8
                        });
                    }
                    _ => data.extend_from_slice(&values[i].to_le_bytes()),
                }
            }
        }
        Ok(PointCloud2Msg {
            stamp: cloud.stamp,
            frame_id: cloud.frame_id.clone(),
            height: cloud.height,
            width: cloud.width,
            fields,
            is_bigendian: false,
            point_step,
            row_step: point_step * cloud.width,
            data,
            is_dense: cloud.finite_count() == n,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cloud() -> PointCloud {
        PointCloud {
            stamp: Stamp(5),
            frame_id: "lidar".into(),
            width: 3,
            height: 2,
            xyz: vec![
                [1.0, 2.0, 3.0],
                [f32::NAN; 3],
                [-1.0, 0.5, 0.25],
                [4.0, 5.0, 6.0],
                [7.0, 8.0, 9.0],
                [0.0; 3],
            ],
            channels: vec![
                ("intensity".into(), vec![0.5, 1.0, 2.0, 3.0, 4.0, 5.0]),
                ("class".into(), vec![0.0, 1.0, 1.0, 0.0, 300.0, f32::NAN]),
            ],
        }
    }

    #[test]
    fn round_trip_through_message() {
        let c = cloud();
        let msg = PointCloud2Msg::from_point_cloud(&c, &["class"]).unwrap();
        assert_eq!(msg.point_step, 4 * 4 + 1);
        assert!(!msg.is_dense);
        let back = msg.to_point_cloud().unwrap();
        assert_eq!(back.xyz[0], c.xyz[0]);
        assert!(back.xyz[1][0].is_nan());
        assert_eq!(
            back.channel("intensity").unwrap(),
            c.channel("intensity").unwrap()
        );
        // uint8 channel: clamped and NaN → 0, as documented.
        assert_eq!(
            back.channel("class").unwrap(),
            &[0.0, 1.0, 1.0, 0.0, 255.0, 0.0]
        );
    }

    #[test]
    fn inconsistent_layouts_are_errors_naming_the_field() {
        let mut msg = PointCloud2Msg::from_point_cloud(&cloud(), &[]).unwrap();
        msg.row_step += 1;
        assert_eq!(msg.to_point_cloud().unwrap_err().field, "data");
        let mut msg = PointCloud2Msg::from_point_cloud(&cloud(), &[]).unwrap();
        msg.fields[4].offset = msg.point_step - 2;
        assert_eq!(msg.to_point_cloud().unwrap_err().field, "fields[4]");
        let mut msg = PointCloud2Msg::from_point_cloud(&cloud(), &[]).unwrap();
        msg.fields[0].datatype = 9;
        assert_eq!(
            msg.to_point_cloud().unwrap_err().field,
            "fields[0].datatype"
        );
        let mut msg = PointCloud2Msg::from_point_cloud(&cloud(), &[]).unwrap();
        msg.fields.remove(2);
        assert_eq!(msg.to_point_cloud().unwrap_err().field, "fields");
    }

    #[test]
    fn big_endian_mixed_datatypes_and_counts() {
        // One point: x,y,z as INT16 (BE) at offsets 0,2,4, a FLOAT64 `t` at 8, a UINT8 `rgb`
        // with count 3 at 16.
        let mut data = Vec::new();
        for v in [1i16, -2, 300] {
            data.extend_from_slice(&v.to_be_bytes());
        }
        data.extend_from_slice(&[0, 0]);
        data.extend_from_slice(&0.125f64.to_be_bytes());
        data.extend_from_slice(&[10, 20, 30, 0]);
        let f = |name: &str, offset, dt: PointDatatype, count| PointFieldDesc {
            name: name.into(),
            offset,
            datatype: dt.code(),
            count,
        };
        let msg = PointCloud2Msg {
            stamp: Stamp(0),
            frame_id: String::new(),
            height: 1,
            width: 1,
            fields: vec![
                f("x", 0, PointDatatype::I16, 1),
                f("y", 2, PointDatatype::I16, 1),
                f("z", 4, PointDatatype::I16, 1),
                f("t", 8, PointDatatype::F64, 1),
                f("rgb", 16, PointDatatype::U8, 3),
            ],
            is_bigendian: true,
            point_step: 20,
            row_step: 20,
            data,
            is_dense: true,
        };
        let c = msg.to_point_cloud().unwrap();
        assert_eq!(c.xyz[0], [1.0, -2.0, 300.0]);
        assert_eq!(c.channel("t").unwrap(), &[0.125]);
        assert_eq!(c.channel("rgb_2").unwrap(), &[30.0]);
    }
}
