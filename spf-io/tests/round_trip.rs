//! Every type spf writes goes through `McapWriter` and back through `McapFile` unchanged, in
//! ROS 2 (CDR, zstd) and ROS 1 encodings.

mod common;

use common::{camera_info, cloud, grid_map, pose};
use spf_io::msg::{
    CompressedImageMsg, DecodedImage, ImageMsg, PointCloud2Msg, PoseWithCovarianceStamped,
    TfMessage,
};
use spf_io::{McapFile, McapWriter, RosVersion, WriterOptions};
use spf_types::{
    CameraInfo, GridMap, Image, JointState, Odometry, PoseStamped, Stamp, StampedTransform,
};

fn round_trip(version: RosVersion) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("rt.mcap");
    let tf = TfMessage(vec![
        StampedTransform {
            stamp: Stamp(10),
            parent_frame: "odom".into(),
            child_frame: "base".into(),
            parent_from_child: pose(1.0, 0.3),
        },
        StampedTransform {
            stamp: Stamp(10),
            parent_frame: "base".into(),
            child_frame: "lidar".into(),
            parent_from_child: pose(0.2, -1.0),
        },
    ]);
    let joints = JointState {
        stamp: Stamp(2_500_000_000),
        names: vec!["LF_HAA".into(), "LF_HFE".into(), "LF_KFE".into()],
        position: vec![0.1, 0.6, -1.2],
        velocity: vec![0.0, 1.0, -1.0],
        effort: vec![],
    };
    let odom = Odometry {
        stamp: Stamp(5),
        frame_id: "odom".into(),
        child_frame_id: "base".into(),
        pose: pose(3.0, 1.0),
        pose_covariance: std::array::from_fn(|i| i as f64),
        linear_velocity: [0.5, 0.0, 0.01],
        angular_velocity: [0.0, 0.0, 0.2],
        twist_covariance: std::array::from_fn(|i| -(i as f64)),
    };
    let ps = PoseStamped {
        stamp: Stamp(6),
        frame_id: "map".into(),
        pose: pose(-2.0, 0.5),
        covariance: [0.0; 36],
    };
    let pwc = PoseWithCovarianceStamped(PoseStamped {
        covariance: std::array::from_fn(|i| i as f64 * 0.5),
        ..ps.clone()
    });
    let rgb = Image {
        stamp: Stamp(8),
        frame_id: "camera_optical".into(),
        width: 4,
        height: 3,
        channels: 3,
        data: (0..36).map(|v| (v * 7) as u8).collect(),
    };
    let mask = Image {
        channels: 1,
        data: (0..12).map(|v| (v % 2) as u8).collect(),
        ..rgb.clone()
    };
    let range = Image {
        stamp: Stamp(8),
        frame_id: "camera_optical".into(),
        width: 4,
        height: 3,
        channels: 1,
        data: (0..12).map(|v| v as f32 * 0.5).collect::<Vec<f32>>(),
    };
    let cloud_msg = PointCloud2Msg::from_point_cloud(&cloud(), &["class"]).unwrap();
    {
        let mut w = McapWriter::create(
            &path,
            &WriterOptions {
                version,
                ..Default::default()
            },
        )
        .unwrap();
        w.write("/tf", Stamp(10), &tf).unwrap();
        w.write("/joint_states", Stamp(11), &joints).unwrap();
        w.write("/odom", Stamp(12), &odom).unwrap();
        w.write("/pose", Stamp(13), &ps).unwrap();
        w.write("/pose_cov", Stamp(14), &pwc).unwrap();
        w.write("/camera_info", Stamp(15), &camera_info()).unwrap();
        w.write("/image", Stamp(16), &ImageMsg::from_u8(&rgb).unwrap())
            .unwrap();
        w.write("/mask", Stamp(17), &ImageMsg::from_u8(&mask).unwrap())
            .unwrap();
        w.write("/range", Stamp(18), &ImageMsg::from_f32(&range).unwrap())
            .unwrap();
        w.write(
            "/image/compressed",
            Stamp(19),
            &CompressedImageMsg::encode(&rgb, None).unwrap(),
        )
        .unwrap();
        w.write("/points", Stamp(20), &cloud_msg).unwrap();
        w.write("/gt/support", Stamp(21), &grid_map()).unwrap();
        // A second message on a topic, and a type mismatch on an existing topic is an error.
        w.write("/tf", Stamp(22), &tf).unwrap();
        assert!(w.write("/tf", Stamp(23), &joints).is_err());
        w.finish().unwrap();
    }
    let file = McapFile::open(&path).unwrap();
    let mut n = 0;
    let report = file
        .for_each_message(|m| {
            let p = file.path();
            n += 1;
            match m.channel.topic.as_str() {
                "/tf" => assert_eq!(m.decode::<TfMessage>(p)?, tf),
                "/joint_states" => assert_eq!(m.decode::<JointState>(p)?, joints),
                "/odom" => assert_eq!(m.decode::<Odometry>(p)?, odom),
                "/pose" => assert_eq!(m.decode::<PoseStamped>(p)?, ps),
                "/pose_cov" => assert_eq!(m.decode::<PoseWithCovarianceStamped>(p)?, pwc),
                "/camera_info" => assert_eq!(m.decode::<CameraInfo>(p)?, camera_info()),
                "/image" => assert_eq!(
                    m.decode::<ImageMsg>(p)?.decode().unwrap(),
                    DecodedImage::Rgb8(rgb.clone())
                ),
                "/mask" => assert_eq!(
                    m.decode::<ImageMsg>(p)?.decode().unwrap(),
                    DecodedImage::Mono8(mask.clone())
                ),
                "/range" => assert_eq!(
                    m.decode::<ImageMsg>(p)?.decode().unwrap(),
                    DecodedImage::F32(range.clone())
                ),
                "/image/compressed" => assert_eq!(
                    m.decode::<CompressedImageMsg>(p)?.decode().unwrap(),
                    DecodedImage::Rgb8(rgb.clone())
                ),
                "/points" => {
                    let back = m.decode::<PointCloud2Msg>(p)?;
                    assert_eq!(back, cloud_msg);
                    let c = back.to_point_cloud().unwrap();
                    assert_eq!(c.channel("std"), cloud().channel("std"));
                }
                "/gt/support" => {
                    let g: GridMap = m.decode(p)?;
                    let want = grid_map();
                    assert_eq!(
                        (g.rows, g.cols, g.resolution_m, g.frame_id.as_str(), g.stamp),
                        (want.rows, want.cols, want.resolution_m, "odom", want.stamp)
                    );
                    assert!(
                        (g.origin_xy_m[0] - want.origin_xy_m[0]).abs() < 1e-12
                            && (g.origin_xy_m[1] - want.origin_xy_m[1]).abs() < 1e-12
                    );
                    for (name, layer) in &want.layers {
                        let got = g.layer(name).unwrap();
                        assert!(
                            got.iter()
                                .zip(layer)
                                .all(|(a, b)| a == b || (a.is_nan() && b.is_nan())),
                            "{name}"
                        );
                    }
                }
                other => panic!("unexpected topic {other}"),
            }
            Ok(())
        })
        .unwrap();
    assert_eq!(n, 13);
    assert!(report.complete);
}

#[test]
fn ros1_headers_count_their_messages() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("seq.mcap");
    let mut w = McapWriter::create(
        &path,
        &WriterOptions {
            version: RosVersion::Ros1,
            ..Default::default()
        },
    )
    .unwrap();
    let js = |k: i64| JointState {
        stamp: Stamp(k),
        names: vec!["LF_HAA".into()],
        position: vec![0.0],
        velocity: vec![],
        effort: vec![],
    };
    for k in 0..3 {
        w.write("/joint_states", Stamp(k), &js(k)).unwrap();
    }
    w.finish().unwrap();
    let file = McapFile::open(&path).unwrap();
    let mut seqs = Vec::new();
    file.for_each_message(|m| {
        let v = m.decode_value(file.path())?;
        seqs.push(
            v.field("header")
                .unwrap()
                .field("seq")
                .unwrap()
                .as_u64()
                .unwrap(),
        );
        Ok(())
    })
    .unwrap();
    // ROS 1 convention: consecutive numbers per topic (spf starts at 0).
    assert_eq!(seqs, vec![0, 1, 2]);
}

#[test]
fn ros2_round_trip_of_every_written_type() {
    round_trip(RosVersion::Ros2);
}

#[test]
fn ros1_round_trip_of_every_written_type() {
    round_trip(RosVersion::Ros1);
}

#[test]
fn recording_loads_tf_joint_states_and_indexes_clouds() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("rec.mcap");
    let mut w = McapWriter::create(&path, &WriterOptions::default()).unwrap();
    let stat = TfMessage(vec![StampedTransform {
        stamp: Stamp(0),
        parent_frame: "base".into(),
        child_frame: "lidar".into(),
        parent_from_child: pose(0.3, 0.0),
    }]);
    w.write("/tf_static", Stamp(0), &stat).unwrap();
    for k in 0..5i64 {
        let t = Stamp(k * 100_000_000);
        let odom = TfMessage(vec![StampedTransform {
            stamp: t,
            parent_frame: "odom".into(),
            child_frame: "base".into(),
            parent_from_child: pose(k as f64, 0.0),
        }]);
        w.write("/tf", t, &odom).unwrap();
        let mut c = cloud();
        c.stamp = t;
        w.write(
            "/rslidar/points",
            t,
            &PointCloud2Msg::from_point_cloud(&c, &[]).unwrap(),
        )
        .unwrap();
    }
    w.finish().unwrap();
    let rec = spf_io::Recording::open(&path, &Default::default()).unwrap();
    assert_eq!(rec.topic("points").unwrap(), "/rslidar/points");
    assert_eq!(rec.cloud_stamps.len(), 5);
    assert!(rec.topic("image").is_err());
    // odom_from_lidar at 0.25 s: odom_from_base interpolated halfway between x = 2 and x = 3
    // (same rotation at both), composed with the static base_from_lidar.
    let odom_from_lidar = rec.tf.lookup("odom", "lidar", Stamp(250_000_000)).unwrap();
    let want = pose(2.5, 0.0) * pose(0.3, 0.0);
    assert!((odom_from_lidar.translation.vector - want.translation.vector).norm() < 1e-12);
    assert!(odom_from_lidar.rotation.angle_to(&want.rotation) < 1e-12);
    let clouds: Vec<PointCloud2Msg> = rec.load("/rslidar/points", &[3, 1]).unwrap();
    assert_eq!(clouds[0].stamp, Stamp(300_000_000));
    assert_eq!(clouds[1].stamp, Stamp(100_000_000));
    assert!(rec.load::<PointCloud2Msg>("/rslidar/points", &[9]).is_err());
}
