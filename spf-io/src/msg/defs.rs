//! Built-in ROS message definitions (the standard interface files, comments left out), used to
//! embed schemas when writing and to name the types spf reads.

use std::collections::VecDeque;

use crate::schema::RosVersion;

/// (normalised type, ROS 2 body, ROS 1 body). Bodies reference other types by full name.
const DEFS: &[(&str, &str, &str)] = &[
    (
        "std_msgs/Header",
        "builtin_interfaces/Time stamp\nstring frame_id\n",
        "uint32 seq\ntime stamp\nstring frame_id\n",
    ),
    ("builtin_interfaces/Time", "int32 sec\nuint32 nanosec\n", ""),
    (
        "sensor_msgs/PointField",
        "uint8 INT8    = 1\nuint8 UINT8   = 2\nuint8 INT16   = 3\nuint8 UINT16  = 4\nuint8 INT32   = 5\nuint8 UINT32  = 6\nuint8 FLOAT32 = 7\nuint8 FLOAT64 = 8\nstring name\nuint32 offset\nuint8  datatype\nuint32 count\n",
        "uint8 INT8    = 1\nuint8 UINT8   = 2\nuint8 INT16   = 3\nuint8 UINT16  = 4\nuint8 INT32   = 5\nuint8 UINT32  = 6\nuint8 FLOAT32 = 7\nuint8 FLOAT64 = 8\nstring name\nuint32 offset\nuint8  datatype\nuint32 count\n",
    ),
    (
        "sensor_msgs/PointCloud2",
        "std_msgs/Header header\nuint32 height\nuint32 width\nsensor_msgs/PointField[] fields\nbool is_bigendian\nuint32 point_step\nuint32 row_step\nuint8[] data\nbool is_dense\n",
        "Header header\nuint32 height\nuint32 width\nsensor_msgs/PointField[] fields\nbool is_bigendian\nuint32 point_step\nuint32 row_step\nuint8[] data\nbool is_dense\n",
    ),
    (
        "sensor_msgs/Image",
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data\n",
        "Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data\n",
    ),
    (
        "sensor_msgs/CompressedImage",
        "std_msgs/Header header\nstring format\nuint8[] data\n",
        "Header header\nstring format\nuint8[] data\n",
    ),
    (
        "sensor_msgs/RegionOfInterest",
        "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n",
        "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n",
    ),
    (
        "sensor_msgs/CameraInfo",
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\nsensor_msgs/RegionOfInterest roi\n",
        "Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] D\nfloat64[9] K\nfloat64[9] R\nfloat64[12] P\nuint32 binning_x\nuint32 binning_y\nsensor_msgs/RegionOfInterest roi\n",
    ),
    (
        "sensor_msgs/JointState",
        "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n",
        "Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n",
    ),
    (
        "geometry_msgs/Vector3",
        "float64 x\nfloat64 y\nfloat64 z\n",
        "float64 x\nfloat64 y\nfloat64 z\n",
    ),
    (
        "geometry_msgs/Point",
        "float64 x\nfloat64 y\nfloat64 z\n",
        "float64 x\nfloat64 y\nfloat64 z\n",
    ),
    (
        "geometry_msgs/Quaternion",
        "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
        "float64 x\nfloat64 y\nfloat64 z\nfloat64 w\n",
    ),
    (
        "geometry_msgs/Transform",
        "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n",
        "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n",
    ),
    (
        "geometry_msgs/TransformStamped",
        "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform\n",
        "Header header\nstring child_frame_id\ngeometry_msgs/Transform transform\n",
    ),
    (
        "tf2_msgs/TFMessage",
        "geometry_msgs/TransformStamped[] transforms\n",
        "geometry_msgs/TransformStamped[] transforms\n",
    ),
    (
        "geometry_msgs/Pose",
        "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n",
        "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n",
    ),
    (
        "geometry_msgs/PoseStamped",
        "std_msgs/Header header\ngeometry_msgs/Pose pose\n",
        "Header header\ngeometry_msgs/Pose pose\n",
    ),
    (
        "geometry_msgs/PoseWithCovariance",
        "geometry_msgs/Pose pose\nfloat64[36] covariance\n",
        "geometry_msgs/Pose pose\nfloat64[36] covariance\n",
    ),
    (
        "geometry_msgs/PoseWithCovarianceStamped",
        "std_msgs/Header header\ngeometry_msgs/PoseWithCovariance pose\n",
        "Header header\ngeometry_msgs/PoseWithCovariance pose\n",
    ),
    (
        "geometry_msgs/Twist",
        "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n",
        "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n",
    ),
    (
        "geometry_msgs/TwistWithCovariance",
        "geometry_msgs/Twist twist\nfloat64[36] covariance\n",
        "geometry_msgs/Twist twist\nfloat64[36] covariance\n",
    ),
    (
        "nav_msgs/Odometry",
        "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n",
        "Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n",
    ),
    (
        "std_msgs/MultiArrayDimension",
        "string label\nuint32 size\nuint32 stride\n",
        "string label\nuint32 size\nuint32 stride\n",
    ),
    (
        "std_msgs/MultiArrayLayout",
        "std_msgs/MultiArrayDimension[] dim\nuint32 data_offset\n",
        "std_msgs/MultiArrayDimension[] dim\nuint32 data_offset\n",
    ),
    (
        "std_msgs/Float32MultiArray",
        "std_msgs/MultiArrayLayout layout\nfloat32[] data\n",
        "std_msgs/MultiArrayLayout layout\nfloat32[] data\n",
    ),
    (
        "grid_map_msgs/GridMapInfo",
        "float64 resolution\nfloat64 length_x\nfloat64 length_y\ngeometry_msgs/Pose pose\n",
        "Header header\nfloat64 resolution\nfloat64 length_x\nfloat64 length_y\ngeometry_msgs/Pose pose\n",
    ),
    (
        "grid_map_msgs/GridMap",
        "std_msgs/Header header\ngrid_map_msgs/GridMapInfo info\nstring[] layers\nstring[] basic_layers\nstd_msgs/Float32MultiArray[] data\nuint16 outer_start_index\nuint16 inner_start_index\n",
        "grid_map_msgs/GridMapInfo info\nstring[] layers\nstring[] basic_layers\nstd_msgs/Float32MultiArray[] data\nuint16 outer_start_index\nuint16 inner_start_index\n",
    ),
];

fn body(name: &str, version: RosVersion) -> Option<&'static str> {
    DEFS.iter()
        .find(|(n, ..)| *n == name)
        .map(|(_, r2, r1)| match version {
            RosVersion::Ros2 => *r2,
            RosVersion::Ros1 => *r1,
        })
}

fn dependencies(text: &str) -> impl Iterator<Item = String> + '_ {
    text.lines().filter_map(|l| {
        let ty = l.split_whitespace().next()?;
        let ty = ty.split('[').next()?;
        if ty == "Header" {
            Some("std_msgs/Header".to_owned())
        } else if ty.contains('/') {
            Some(ty.to_owned())
        } else {
            None
        }
    })
}

/// The schema name MCAP uses: `sensor_msgs/msg/Image` (ROS 2) or `sensor_msgs/Image` (ROS 1).
pub fn schema_name(type_name: &str, version: RosVersion) -> String {
    match (version, type_name.split_once('/')) {
        (RosVersion::Ros2, Some((pkg, ty))) => format!("{pkg}/msg/{ty}"),
        _ => type_name.to_owned(),
    }
}

/// The full schema text for `type_name` (normalised `pkg/Type`) with every dependency appended
/// after a separator line and `MSG: pkg/Type`, as rosbag2 and the MCAP ROS tools embed it.
pub fn schema_text(type_name: &str, version: RosVersion) -> Option<String> {
    let root = body(type_name, version)?;
    let mut text = root.to_owned();
    let mut seen = vec![type_name.to_owned()];
    let mut queue: VecDeque<String> = dependencies(root).collect();
    while let Some(dep) = queue.pop_front() {
        if seen.contains(&dep) {
            continue;
        }
        let b = body(&dep, version)?;
        text.push_str(
            "================================================================================\n",
        );
        text.push_str(&format!("MSG: {dep}\n"));
        text.push_str(b);
        queue.extend(dependencies(b));
        seen.push(dep);
    }
    Some(text)
}

/// Every built-in type name.
pub fn builtin_types() -> impl Iterator<Item = &'static str> {
    DEFS.iter().map(|(n, ..)| *n)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::schema::Schema;

    #[test]
    fn every_builtin_schema_parses_in_both_versions() {
        for ty in builtin_types() {
            for v in [RosVersion::Ros1, RosVersion::Ros2] {
                if ty == "builtin_interfaces/Time" && v == RosVersion::Ros1 {
                    continue;
                }
                let text = schema_text(ty, v).unwrap();
                Schema::parse(&schema_name(ty, v), &text, v)
                    .unwrap_or_else(|e| panic!("{ty} {v:?}: {e}\n{text}"));
            }
        }
    }
}
