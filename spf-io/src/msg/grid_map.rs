//! `grid_map_msgs/GridMap` ↔ [`GridMap`].
//!
//! grid_map stores each layer as a column-major Eigen matrix whose index (0, 0) is the cell with
//! the LARGEST x and y (matrix rows run along −x, columns along −y), and the map pose is its
//! centre. spf's [`GridMap`] has cell (0, 0) at the smallest x and y, rows along +y, columns along
//! +x. So spf cell (row r, col c) is grid_map index (i, j) = (cols−1−c, rows−1−r), stored at
//! `j * size_x + i` with size_x = spf cols.

use spf_types::GridMap;

use super::*;

impl RosMessage for GridMap {
    const TYPE: &'static str = "grid_map_msgs/GridMap";

    fn from_value(v: &Value<'_>) -> Result<Self, FieldError> {
        let info = v.field("info")?;
        let (stamp, frame_id) = if v.has_field("header") {
            header_from(v)?
        } else {
            header_from(info).map_err(|e| e.within("info"))?
        };
        let within_info = |e: FieldError| e.within("info");
        let resolution = f64_field(info, "resolution").map_err(within_info)?;
        let length_x = f64_field(info, "length_x").map_err(within_info)?;
        let length_y = f64_field(info, "length_y").map_err(within_info)?;
        if !(resolution > 0.0 && resolution.is_finite()) {
            return Err(FieldError::new(
                "info.resolution",
                format!("{resolution} is not a positive length"),
            ));
        }
        let pose = get(info, "pose", |p| {
            isometry_from(p, "position", "orientation")
        })
        .map_err(within_info)?;
        for (name, len) in [("info.length_x", length_x), ("info.length_y", length_y)] {
            if !(len >= 0.0 && len.is_finite()) {
                return Err(FieldError::new(name, format!("{len} is not a length")));
            }
        }
        let size_x = (length_x / resolution).round() as usize;
        let size_y = (length_y / resolution).round() as usize;
        let layers: Vec<String> = get(v, "layers", |f| {
            f.as_array()?
                .iter()
                .map(|n| n.as_str().map(str::to_owned))
                .collect()
        })?;
        let data = get(v, "data", |f| f.as_array().map(<[_]>::to_vec))?;
        if data.len() != layers.len() {
            return Err(FieldError::new(
                "data",
                format!("{} arrays for {} layers", data.len(), layers.len()),
            ));
        }
        // Validate every layer's size before allocating the map (sizes come from the message).
        let mut layer_values = Vec::with_capacity(data.len());
        for (k, arr) in data.iter().enumerate() {
            let values = get(arr, "data", |f| f.as_f64_vec())
                .map_err(|e| e.within(&format!("data[{k}]")))?;
            if Some(values.len()) != size_x.checked_mul(size_y) {
                return Err(FieldError::new(
                    format!("data[{k}].data"),
                    format!("{} values for a {size_x} × {size_y} map", values.len()),
                ));
            }
            layer_values.push(values);
        }
        let outer = get(v, "outer_start_index", |f| f.as_u64())? as usize;
        let inner = get(v, "inner_start_index", |f| f.as_u64())? as usize;
        let t = pose.translation.vector;
        let mut map = GridMap::new(
            frame_id,
            resolution,
            [
                t.x - size_x as f64 * resolution / 2.0,
                t.y - size_y as f64 * resolution / 2.0,
            ],
            size_y,
            size_x,
        );
        map.stamp = stamp;
        for (name, values) in layers.iter().zip(&layer_values) {
            let layer = map.add_layer(name);
            for j in 0..size_y {
                for i in 0..size_x {
                    // Circular buffer start indices (grid_map's outer = rows of the matrix).
                    let ii = (i + outer) % size_x;
                    let jj = (j + inner) % size_y;
                    let (r, c) = (size_y - 1 - j, size_x - 1 - i);
                    layer[r * size_x + c] = values[jj * size_x + ii] as f32;
                }
            }
        }
        Ok(map)
    }

    fn to_value(&self, version: RosVersion) -> Value<'_> {
        let (size_x, size_y) = (self.cols, self.rows);
        let [lx, ly] = self.size_m();
        let center = Isometry::translation(
            self.origin_xy_m[0] + lx / 2.0,
            self.origin_xy_m[1] + ly / 2.0,
            0.0,
        );
        let mut info = vec![
            ("resolution", Value::F64(self.resolution_m)),
            ("length_x", Value::F64(lx)),
            ("length_y", Value::F64(ly)),
            ("pose", isometry_value(&center, "position", "orientation")),
        ];
        if version == RosVersion::Ros1 {
            info.insert(
                0,
                ("header", header_value(self.stamp, &self.frame_id, version)),
            );
        }
        let arrays = self
            .layers
            .iter()
            .map(|(_, values)| {
                let mut data = vec![Value::F32(f32::NAN); size_x * size_y];
                for r in 0..size_y {
                    for c in 0..size_x {
                        let (i, j) = (size_x - 1 - c, size_y - 1 - r);
                        data[j * size_x + i] = Value::F32(values[r * size_x + c]);
                    }
                }
                let dim = |label: &str, size: usize, stride: usize| {
                    strukt(vec![
                        ("label", Value::String(label.to_owned().into())),
                        ("size", Value::U32(size as u32)),
                        ("stride", Value::U32(stride as u32)),
                    ])
                };
                strukt(vec![
                    (
                        "layout",
                        strukt(vec![
                            (
                                "dim",
                                Value::Array(vec![
                                    dim("column_index", size_y, size_x * size_y),
                                    dim("row_index", size_x, size_x),
                                ]),
                            ),
                            ("data_offset", Value::U32(0)),
                        ]),
                    ),
                    ("data", Value::Array(data)),
                ])
            })
            .collect();
        let mut fields = vec![
            ("info", strukt(info)),
            (
                "layers",
                Value::Array(
                    self.layers
                        .iter()
                        .map(|(n, _)| Value::String(n.as_str().into()))
                        .collect(),
                ),
            ),
            ("basic_layers", Value::Array(Vec::new())),
            ("data", Value::Array(arrays)),
            ("outer_start_index", Value::U16(0)),
            ("inner_start_index", Value::U16(0)),
        ];
        if version == RosVersion::Ros2 {
            fields.insert(
                0,
                ("header", header_value(self.stamp, &self.frame_id, version)),
            );
        }
        strukt(fields)
    }
}
