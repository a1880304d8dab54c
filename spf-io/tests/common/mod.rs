//! Sample messages of every type spf writes, shared by the round-trip, robustness tests and the
//! mutation benchmark.
#![allow(dead_code)]

use nalgebra::{Translation3, UnitQuaternion};
use spf_io::codec;
use spf_io::msg::defs::{schema_name, schema_text};
use spf_io::msg::{CompressedImageMsg, ImageMsg, PointCloud2Msg, RosMessage, TfMessage};
use spf_io::schema::{RosVersion, Schema};
use spf_types::{
    CameraInfo, DistortionModel, GridMap, Image, Isometry, JointState, Odometry, PointCloud,
    PoseStamped, Stamp, StampedTransform,
};

pub fn pose(x: f64, yaw: f64) -> Isometry {
    Isometry::from_parts(
        Translation3::new(x, -0.5, 0.25),
        UnitQuaternion::from_euler_angles(0.1, -0.2, yaw),
    )
}

pub fn cloud() -> PointCloud {
    let mut c = PointCloud {
        stamp: Stamp(1_000_000_123),
        frame_id: "camera_optical".into(),
        width: 4,
        height: 2,
        xyz: (0..8)
            .map(|i| {
                if i == 3 {
                    [f32::NAN; 3]
                } else {
                    [i as f32, -(i as f32) * 0.5, 1.25]
                }
            })
            .collect(),
        channels: Vec::new(),
    };
    c.channels
        .push(("class".into(), vec![0.0, 1.0, 1.0, 0.0, 1.0, 1.0, 0.0, 1.0]));
    c.channels
        .push(("std".into(), (0..8).map(|i| i as f32 * 0.01).collect()));
    c
}

pub fn camera_info() -> CameraInfo {
    CameraInfo {
        stamp: Stamp(77),
        frame_id: "camera_optical".into(),
        width: 720,
        height: 540,
        distortion_model: DistortionModel::Equidistant,
        d: vec![-0.01, 0.02, -0.003, 0.0004],
        k: [350.0, 0.0, 360.0, 0.0, 351.0, 270.0, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [
            350.0, 0.0, 360.0, 0.0, 0.0, 351.0, 270.0, 0.0, 0.0, 0.0, 1.0, 0.0,
        ],
        binning_x: 1,
        binning_y: 2,
        roi: [1, 2, 3, 4],
        roi_do_rectify: true,
    }
}

pub fn grid_map() -> GridMap {
    let mut m = GridMap::new("odom", 0.1, [-1.0, 2.0], 3, 5);
    m.stamp = Stamp(42);
    let e = m.add_layer("elevation");
    for (i, v) in e.iter_mut().enumerate() {
        *v = i as f32 * 0.5;
    }
    e[7] = f32::NAN;
    m.add_layer("variance")[0] = 0.25;
    m
}

pub fn rgb() -> spf_types::ImageU8 {
    Image {
        stamp: Stamp(8),
        frame_id: "camera_optical".into(),
        width: 4,
        height: 3,
        channels: 3,
        data: (0..36).map(|v| (v * 7) as u8).collect(),
    }
}

fn encoded<M: RosMessage>(m: &M, version: RosVersion) -> (String, Schema, Vec<u8>) {
    let text = schema_text(M::TYPE, version).unwrap();
    let schema = Schema::parse(&schema_name(M::TYPE, version), &text, version).unwrap();
    let bytes = codec::encode(&schema, &m.to_value(version)).unwrap();
    (M::TYPE.to_owned(), schema, bytes)
}

/// (type name, schema, one valid serialised message) for every written type.
pub fn samples(version: RosVersion) -> Vec<(String, Schema, Vec<u8>)> {
    let tf = TfMessage(vec![StampedTransform {
        stamp: Stamp(10),
        parent_frame: "odom".into(),
        child_frame: "base".into(),
        parent_from_child: pose(1.0, 0.3),
    }]);
    let joints = JointState {
        stamp: Stamp(2),
        names: vec!["LF_HAA".into(), "LF_HFE".into()],
        position: vec![0.1, 0.6],
        velocity: vec![],
        effort: vec![],
    };
    let odom = Odometry {
        stamp: Stamp(5),
        frame_id: "odom".into(),
        child_frame_id: "base".into(),
        pose: pose(3.0, 1.0),
        pose_covariance: [0.0; 36],
        linear_velocity: [0.5, 0.0, 0.01],
        angular_velocity: [0.0, 0.0, 0.2],
        twist_covariance: [0.0; 36],
    };
    let ps = PoseStamped {
        stamp: Stamp(6),
        frame_id: "map".into(),
        pose: pose(-2.0, 0.5),
        covariance: [0.0; 36],
    };
    let range = Image {
        stamp: Stamp(8),
        frame_id: "c".into(),
        width: 4,
        height: 3,
        channels: 1,
        data: (0..12).map(|v| v as f32 * 0.5).collect::<Vec<f32>>(),
    };
    vec![
        encoded(&tf, version),
        encoded(&joints, version),
        encoded(&odom, version),
        encoded(&ps, version),
        encoded(&camera_info(), version),
        encoded(&ImageMsg::from_u8(&rgb()).unwrap(), version),
        encoded(&ImageMsg::from_f32(&range).unwrap(), version),
        encoded(&CompressedImageMsg::encode(&rgb(), None).unwrap(), version),
        encoded(
            &PointCloud2Msg::from_point_cloud(&cloud(), &["class"]).unwrap(),
            version,
        ),
        encoded(&grid_map(), version),
    ]
}
