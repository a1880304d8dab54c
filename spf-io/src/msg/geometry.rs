//! TF, joint states, poses, odometry and camera info.

use spf_types::{CameraInfo, DistortionModel, JointState, Odometry, PoseStamped, StampedTransform};

use super::*;

/// `tf2_msgs/TFMessage`: the transforms of one message.
#[derive(Debug, Clone, PartialEq)]
pub struct TfMessage(pub Vec<StampedTransform>);

impl RosMessage for TfMessage {
    const TYPE: &'static str = "tf2_msgs/TFMessage";

    fn from_value(v: &Value<'_>) -> Result<Self, FieldError> {
        let list = get(v, "transforms", |f| f.as_array().map(<[_]>::to_vec))?;
        let mut out = Vec::with_capacity(list.len());
        for (i, t) in list.iter().enumerate() {
            let within = |e: FieldError| e.within(&format!("transforms[{i}]"));
            let (stamp, parent) = header_from(t).map_err(within)?;
            let child =
                get(t, "child_frame_id", |f| f.as_str().map(str::to_owned)).map_err(within)?;
            let iso = get(t, "transform", |f| {
                isometry_from(f, "translation", "rotation")
            })
            .map_err(within)?;
            out.push(StampedTransform {
                stamp,
                parent_frame: parent,
                child_frame: child,
                parent_from_child: iso,
            });
        }
        Ok(TfMessage(out))
    }

    fn to_value(&self, version: RosVersion) -> Value<'_> {
        let list = self
            .0
            .iter()
            .map(|t| {
                strukt(vec![
                    ("header", header_value(t.stamp, &t.parent_frame, version)),
                    (
                        "child_frame_id",
                        Value::String(t.child_frame.as_str().into()),
                    ),
                    (
                        "transform",
                        isometry_value(&t.parent_from_child, "translation", "rotation"),
                    ),
                ])
            })
            .collect();
        strukt(vec![("transforms", Value::Array(list))])
    }
}

impl RosMessage for JointState {
    const TYPE: &'static str = "sensor_msgs/JointState";

    fn from_value(v: &Value<'_>) -> Result<Self, FieldError> {
        let (stamp, _) = header_from(v)?;
        let names: Vec<String> = get(v, "name", |f| {
            f.as_array()?
                .iter()
                .map(|n| n.as_str().map(str::to_owned))
                .collect::<Result<_, _>>()
        })?;
        let position = get(v, "position", |f| f.as_f64_vec())?;
        let velocity = get(v, "velocity", |f| f.as_f64_vec())?;
        let effort = get(v, "effort", |f| f.as_f64_vec())?;
        for (field, len) in [
            ("position", position.len()),
            ("velocity", velocity.len()),
            ("effort", effort.len()),
        ] {
            if len != 0 && len != names.len() {
                return Err(FieldError::new(
                    field,
                    format!("{len} values for {} joint names", names.len()),
                ));
            }
        }
        Ok(JointState {
            stamp,
            names,
            position,
            velocity,
            effort,
        })
    }

    fn to_value(&self, version: RosVersion) -> Value<'_> {
        strukt(vec![
            ("header", header_value(self.stamp, "", version)),
            (
                "name",
                Value::Array(
                    self.names
                        .iter()
                        .map(|n| Value::String(n.as_str().into()))
                        .collect(),
                ),
            ),
            ("position", f64_array_value(&self.position)),
            ("velocity", f64_array_value(&self.velocity)),
            ("effort", f64_array_value(&self.effort)),
        ])
    }
}

impl RosMessage for PoseStamped {
    const TYPE: &'static str = "geometry_msgs/PoseStamped";

    /// Accepts both `PoseStamped` and `PoseWithCovarianceStamped` layouts.
    fn from_value(v: &Value<'_>) -> Result<Self, FieldError> {
        let (stamp, frame_id) = header_from(v)?;
        let pose_field = v.field("pose")?;
        let (pose, covariance) = if pose_field.has_field("covariance") {
            (
                get(pose_field, "pose", |p| {
                    isometry_from(p, "position", "orientation")
                })
                .map_err(|e| e.within("pose"))?,
                f64_array::<36>(pose_field, "covariance").map_err(|e| e.within("pose"))?,
            )
        } else {
            (
                isometry_from(pose_field, "position", "orientation")
                    .map_err(|e| e.within("pose"))?,
                [0.0; 36],
            )
        };
        Ok(PoseStamped {
            stamp,
            frame_id,
            pose,
            covariance,
        })
    }

    fn to_value(&self, version: RosVersion) -> Value<'_> {
        strukt(vec![
            ("header", header_value(self.stamp, &self.frame_id, version)),
            (
                "pose",
                isometry_value(&self.pose, "position", "orientation"),
            ),
        ])
    }
}

/// `geometry_msgs/PoseWithCovarianceStamped`, written with its covariance.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseWithCovarianceStamped(pub PoseStamped);

impl RosMessage for PoseWithCovarianceStamped {
    const TYPE: &'static str = "geometry_msgs/PoseWithCovarianceStamped";

    fn from_value(v: &Value<'_>) -> Result<Self, FieldError> {
        PoseStamped::from_value(v).map(PoseWithCovarianceStamped)
    }

    fn to_value(&self, version: RosVersion) -> Value<'_> {
        let p = &self.0;
        strukt(vec![
            ("header", header_value(p.stamp, &p.frame_id, version)),
            (
                "pose",
                strukt(vec![
                    ("pose", isometry_value(&p.pose, "position", "orientation")),
                    ("covariance", f64_array_value(&p.covariance)),
                ]),
            ),
        ])
    }
}

impl RosMessage for Odometry {
    const TYPE: &'static str = "nav_msgs/Odometry";

    fn from_value(v: &Value<'_>) -> Result<Self, FieldError> {
        let (stamp, frame_id) = header_from(v)?;
        let child_frame_id = get(v, "child_frame_id", |f| f.as_str().map(str::to_owned))?;
        let pose_cov = v.field("pose")?;
        let pose = get(pose_cov, "pose", |p| {
            isometry_from(p, "position", "orientation")
        })
        .map_err(|e| e.within("pose"))?;
        let pose_covariance =
            f64_array::<36>(pose_cov, "covariance").map_err(|e| e.within("pose"))?;
        let twist_cov = v.field("twist")?;
        let twist = twist_cov.field("twist").map_err(|e| e.within("twist"))?;
        let linear_velocity =
            get(twist, "linear", vec3_from).map_err(|e| e.within("twist.twist"))?;
        let angular_velocity =
            get(twist, "angular", vec3_from).map_err(|e| e.within("twist.twist"))?;
        let twist_covariance =
            f64_array::<36>(twist_cov, "covariance").map_err(|e| e.within("twist"))?;
        Ok(Odometry {
            stamp,
            frame_id,
            child_frame_id,
            pose,
            pose_covariance,
            linear_velocity,
            angular_velocity,
            twist_covariance,
        })
    }

    fn to_value(&self, version: RosVersion) -> Value<'_> {
        strukt(vec![
            ("header", header_value(self.stamp, &self.frame_id, version)),
            (
                "child_frame_id",
                Value::String(self.child_frame_id.as_str().into()),
            ),
            (
                "pose",
                strukt(vec![
                    (
                        "pose",
                        isometry_value(&self.pose, "position", "orientation"),
                    ),
                    ("covariance", f64_array_value(&self.pose_covariance)),
                ]),
            ),
            (
                "twist",
                strukt(vec![
                    (
                        "twist",
                        strukt(vec![
                            ("linear", vec3_value(self.linear_velocity)),
                            ("angular", vec3_value(self.angular_velocity)),
                        ]),
                    ),
                    ("covariance", f64_array_value(&self.twist_covariance)),
                ]),
            ),
        ])
    }
}

impl RosMessage for CameraInfo {
    const TYPE: &'static str = "sensor_msgs/CameraInfo";

    /// Reads ROS 2 names (`d`, `k`, `r`, `p`) and ROS 1 names (`D`, `K`, `R`, `P`), which
    /// converted bags carry into ROS 2 files.
    fn from_value(v: &Value<'_>) -> Result<Self, FieldError> {
        let (stamp, frame_id) = header_from(v)?;
        let width = u32_field(v, "width")?;
        let height = u32_field(v, "height")?;
        let model = get(v, "distortion_model", |f| {
            f.as_str().map(DistortionModel::from_ros_name)
        })?;
        let d = get(v, "d", |f| f.as_f64_vec())?;
        let k = f64_array::<9>(v, "k")?;
        let r = f64_array::<9>(v, "r")?;
        let p = f64_array::<12>(v, "p")?;
        for (name, xs) in [("d", &d[..]), ("k", &k[..]), ("r", &r[..]), ("p", &p[..])] {
            if let Some(i) = xs.iter().position(|x| !x.is_finite()) {
                return Err(FieldError::new(
                    format!("{name}[{i}]"),
                    format!("non-finite value {}", xs[i]),
                ));
            }
        }
        let (binning_x, binning_y, roi, roi_do_rectify) = if v.has_field("roi") {
            let roi = v.field("roi")?;
            let f = |n| u32_field(roi, n).map_err(|e| e.within("roi"));
            (
                u32_field(v, "binning_x")?,
                u32_field(v, "binning_y")?,
                [f("x_offset")?, f("y_offset")?, f("width")?, f("height")?],
                get(roi, "do_rectify", |f| f.as_bool()).map_err(|e| e.within("roi"))?,
            )
        } else {
            (0, 0, [0; 4], false)
        };
        Ok(CameraInfo {
            stamp,
            frame_id,
            width,
            height,
            distortion_model: model,
            d,
            k,
            r,
            p,
            binning_x,
            binning_y,
            roi,
            roi_do_rectify,
        })
    }

    fn to_value(&self, version: RosVersion) -> Value<'_> {
        let (d, k, r, p) = match version {
            RosVersion::Ros1 => ("D", "K", "R", "P"),
            RosVersion::Ros2 => ("d", "k", "r", "p"),
        };
        strukt(vec![
            ("header", header_value(self.stamp, &self.frame_id, version)),
            ("height", Value::U32(self.height)),
            ("width", Value::U32(self.width)),
            (
                "distortion_model",
                Value::String(self.distortion_model.ros_name().into()),
            ),
            (d, f64_array_value(&self.d)),
            (k, f64_array_value(&self.k)),
            (r, f64_array_value(&self.r)),
            (p, f64_array_value(&self.p)),
            ("binning_x", Value::U32(self.binning_x)),
            ("binning_y", Value::U32(self.binning_y)),
            (
                "roi",
                strukt(vec![
                    ("x_offset", Value::U32(self.roi[0])),
                    ("y_offset", Value::U32(self.roi[1])),
                    ("width", Value::U32(self.roi[2])),
                    ("height", Value::U32(self.roi[3])),
                    ("do_rectify", Value::Bool(self.roi_do_rectify)),
                ]),
            ),
        ])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::codec::{decode, encode};
    use crate::schema::Schema;

    /// ROS 1 bags converted to ROS 2 keep CameraInfo's capital `D K R P` field names in a CDR
    /// file: the reader takes them like `d k r p`.
    #[test]
    fn camera_info_with_ros1_names_in_a_ros2_file() {
        let text = crate::msg::defs::schema_text("sensor_msgs/CameraInfo", RosVersion::Ros2)
            .unwrap()
            .replace("float64[] d\n", "float64[] D\n")
            .replace("float64[9] k\n", "float64[9] K\n")
            .replace("float64[9] r\n", "float64[9] R\n")
            .replace("float64[12] p\n", "float64[12] P\n");
        assert!(text.contains("float64[] D\n"));
        let schema = Schema::parse("sensor_msgs/msg/CameraInfo", &text, RosVersion::Ros2).unwrap();
        let info = CameraInfo {
            stamp: Stamp(3),
            frame_id: "cam".into(),
            width: 4,
            height: 3,
            distortion_model: DistortionModel::PlumbBob,
            d: vec![0.1, -0.2, 0.001, 0.002, 0.0],
            k: [100.0, 0.0, 2.0, 0.0, 101.0, 1.5, 0.0, 0.0, 1.0],
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: [
                100.0, 0.0, 2.0, 0.0, 0.0, 101.0, 1.5, 0.0, 0.0, 0.0, 1.0, 0.0,
            ],
            binning_x: 0,
            binning_y: 0,
            roi: [0; 4],
            roi_do_rectify: false,
        };
        // The encoder looks fields up by name, case-insensitively, too.
        let bytes = encode(&schema, &info.to_value(RosVersion::Ros2)).unwrap();
        let back = CameraInfo::from_value(&decode(&schema, &bytes).unwrap()).unwrap();
        assert_eq!(back, info);
    }
}
