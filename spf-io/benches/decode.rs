//! Decode throughput: PointCloud2 (points/s) and a whole generated ~100 MB recording (MB/s).
//!
//! The recording is what a legged robot writes: 10 Hz dome-LiDAR clouds (32 × 1800 points,
//! x y z intensity as float32, ~0.9 MB each), 10 Hz 720×540 JPEG images, 400 Hz joint states and
//! 200 Hz TF, ROS 2 CDR with zstd chunks — written once per run with spf's writer.

use std::hint::black_box;
use std::path::PathBuf;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use spf_io::msg::{CompressedImageMsg, PointCloud2Msg, TfMessage};
use spf_io::{McapFile, McapWriter, WriterOptions};
use spf_types::{Image, Isometry, JointState, PointCloud, Stamp, StampedTransform};

const BEAMS: u32 = 32;
const COLUMNS: u32 = 1800;

fn lidar_cloud(k: u64) -> PointCloud {
    let n = (BEAMS * COLUMNS) as usize;
    let mut xyz = Vec::with_capacity(n);
    let mut intensity = Vec::with_capacity(n);
    for b in 0..BEAMS {
        let elev = (b as f32 / BEAMS as f32) * std::f32::consts::FRAC_PI_2;
        for c in 0..COLUMNS {
            let az = c as f32 / COLUMNS as f32 * std::f32::consts::TAU;
            let r = 2.0 + ((c as u64 * 31 + b as u64 * 17 + k) % 97) as f32 * 0.05;
            if (c + b) % 23 == 0 {
                xyz.push([f32::NAN; 3]);
            } else {
                xyz.push([
                    r * elev.cos() * az.cos(),
                    r * elev.cos() * az.sin(),
                    -r * elev.sin(),
                ]);
            }
            intensity.push(((c * 7 + b) % 255) as f32);
        }
    }
    PointCloud {
        stamp: Stamp(k as i64 * 100_000_000),
        frame_id: "lidar".into(),
        width: COLUMNS,
        height: BEAMS,
        xyz,
        channels: vec![("intensity".into(), intensity)],
    }
}

fn recording() -> PathBuf {
    let path = std::env::temp_dir().join("spf-io-bench-100mb-v2.mcap");
    if path.exists() {
        return path;
    }
    let mut w = McapWriter::create(&path, &WriterOptions::default()).unwrap();
    let img = Image {
        stamp: Stamp(0),
        frame_id: "camera_optical".into(),
        width: 720,
        height: 540,
        channels: 3,
        data: (0..720 * 540 * 3)
            .map(|i: u32| ((i * 2654435761) >> 24) as u8 / 2 + (i % 720 / 6) as u8)
            .collect(),
    };
    let jpeg = CompressedImageMsg::encode(&img, Some(85)).unwrap();
    for k in 0..180u64 {
        let t0 = Stamp(k as i64 * 100_000_000);
        w.write(
            "/rslidar/points",
            t0,
            &PointCloud2Msg::from_point_cloud(&lidar_cloud(k), &[]).unwrap(),
        )
        .unwrap();
        w.write(
            "/camera/image/compressed",
            t0,
            &CompressedImageMsg {
                stamp: t0,
                ..jpeg.clone()
            },
        )
        .unwrap();
        for j in 0..40 {
            let t = Stamp(t0.0 + j * 2_500_000);
            let js = JointState {
                stamp: t,
                names: (0..12).map(|i| format!("J{i}")).collect(),
                position: vec![0.1; 12],
                velocity: vec![0.0; 12],
                effort: vec![0.0; 12],
            };
            w.write("/joint_states", t, &js).unwrap();
            if j % 2 == 0 {
                let tf = TfMessage(vec![StampedTransform {
                    stamp: t,
                    parent_frame: "odom".into(),
                    child_frame: "base".into(),
                    parent_from_child: Isometry::translation(j as f64, 0.0, 0.5),
                }]);
                w.write("/tf", t, &tf).unwrap();
            }
        }
    }
    w.finish().unwrap();
    path
}

fn benches(c: &mut Criterion) {
    let path = recording();
    let file = McapFile::open(&path).unwrap();
    let bytes = file.bytes().len() as u64;
    eprintln!(
        "recording: {} ({:.1} MB)",
        path.display(),
        bytes as f64 / 1e6
    );

    // One cloud message, decoded from CDR and converted to xyz + channels.
    let mut raw = None;
    file.for_each_message(|m| {
        if raw.is_none() && m.channel.topic == "/rslidar/points" {
            raw = Some((m.channel.schema.clone().unwrap(), m.data.to_vec()));
        }
        Ok(())
    })
    .unwrap();
    let (schema, data) = raw.unwrap();
    let mut g = c.benchmark_group("pointcloud2");
    g.throughput(Throughput::Elements((BEAMS * COLUMNS) as u64));
    g.bench_function("decode_and_convert_57600_points", |b| {
        b.iter(|| {
            let v = spf_io::codec::decode(&schema, black_box(&data)).unwrap();
            let m = <PointCloud2Msg as spf_io::msg::RosMessage>::from_value(&v).unwrap();
            black_box(m.to_point_cloud().unwrap())
        })
    });
    g.finish();

    let mut g = c.benchmark_group("file");
    g.sample_size(10);
    g.throughput(Throughput::Bytes(bytes));
    g.bench_function("scan_all_messages", |b| {
        b.iter(|| {
            file.for_each_message(|m| {
                black_box(m.data.len());
                Ok(())
            })
            .unwrap()
        })
    });
    g.bench_function("scan_and_decode_clouds_tf_joints", |b| {
        b.iter(|| {
            file.for_each_message(|m| {
                match m.channel.topic.as_str() {
                    "/rslidar/points" => {
                        black_box(
                            m.decode::<PointCloud2Msg>(file.path())?
                                .to_point_cloud()
                                .unwrap(),
                        );
                    }
                    "/tf" => {
                        black_box(m.decode::<TfMessage>(file.path())?);
                    }
                    "/joint_states" => {
                        black_box(m.decode::<JointState>(file.path())?);
                    }
                    _ => {}
                }
                Ok(())
            })
            .unwrap()
        })
    });
    g.finish();
}

criterion_group!(decode, benches);
criterion_main!(decode);
