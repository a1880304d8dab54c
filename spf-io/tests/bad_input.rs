//! Bad input never panics: random bytes, mutated valid messages, random schema text and mutated
//! MCAP files all give `Ok` or a typed error. (A million mutated messages run in the
//! `mutations` benchmark; here a bounded number keeps the suite fast.)

mod common;

use proptest::prelude::*;
use spf_io::msg::decode_builtin;
use spf_io::schema::{RosVersion, Schema};
use spf_io::{IoError, McapFile, McapWriter, WriterOptions};

fn all_samples() -> Vec<(String, Schema, Vec<u8>)> {
    let mut s = common::samples(RosVersion::Ros2);
    s.extend(common::samples(RosVersion::Ros1));
    s
}

#[test]
fn valid_samples_decode() {
    for (ty, schema, bytes) in all_samples() {
        decode_builtin(&schema, &ty, &bytes).unwrap_or_else(|e| panic!("{ty}: {e}"));
    }
}

#[test]
fn every_truncation_of_a_sample_is_an_error() {
    for (ty, schema, bytes) in all_samples() {
        for cut in 0..bytes.len() {
            assert!(
                decode_builtin(&schema, &ty, &bytes[..cut]).is_err(),
                "{ty} cut at {cut} of {}",
                bytes.len()
            );
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn random_bytes_never_panic(data in proptest::collection::vec(any::<u8>(), 0..600), which in 0usize..20) {
        let samples = all_samples();
        let (ty, schema, _) = &samples[which % samples.len()];
        let _ = decode_builtin(schema, ty, &data);
    }

    #[test]
    fn mutated_messages_never_panic(
        which in 0usize..20,
        flips in proptest::collection::vec((any::<usize>(), any::<u8>()), 1..8),
        cut in any::<usize>(),
    ) {
        let samples = all_samples();
        let (ty, schema, bytes) = &samples[which % samples.len()];
        let mut b = bytes.clone();
        for (at, v) in flips {
            let i = at % b.len();
            b[i] = v;
        }
        let keep = if cut % 3 == 0 { b.len() } else { cut % (b.len() + 1) };
        let _ = decode_builtin(schema, ty, &b[..keep]);
    }

    #[test]
    fn random_schema_text_never_panics(text in "[a-zA-Z0-9_/\\[\\]<>=# \n]{0,200}") {
        for v in [RosVersion::Ros1, RosVersion::Ros2] {
            if let Ok(s) = Schema::parse("p/M", &text, v) {
                let _ = spf_io::codec::decode(&s, &[0, 1, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8]);
            }
        }
    }

    #[test]
    fn mutated_mcap_files_never_panic(flips in proptest::collection::vec((any::<usize>(), any::<u8>()), 1..6), cut in any::<usize>()) {
        let mut bytes = sample_file();
        for (at, v) in flips {
            let i = 8 + at % (bytes.len() - 8);
            bytes[i] = v;
        }
        let keep = if cut % 2 == 0 { bytes.len() } else { 8 + cut % (bytes.len() - 7) };
        bytes.truncate(keep);
        if let Ok(file) = McapFile::from_bytes("mutated.mcap", bytes) {
            let _ = file.for_each_message(|m| {
                let _ = m.decode_value(file.path());
                Ok(())
            });
        }
    }
}

fn sample_file() -> Vec<u8> {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("s.mcap");
    let mut w = McapWriter::create(
        &path,
        &WriterOptions {
            chunk_size: 512,
            ..Default::default()
        },
    )
    .unwrap();
    let tf = spf_io::msg::TfMessage(vec![spf_types::StampedTransform {
        stamp: spf_types::Stamp(1),
        parent_frame: "odom".into(),
        child_frame: "base".into(),
        parent_from_child: common::pose(1.0, 0.2),
    }]);
    for k in 0..20 {
        w.write("/tf", spf_types::Stamp(k), &tf).unwrap();
    }
    w.write("/camera_info", spf_types::Stamp(30), &common::camera_info())
        .unwrap();
    w.finish().unwrap();
    std::fs::read(&path).unwrap()
}

#[test]
fn wrong_magic_and_garbage_files_are_typed_errors() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("garbage.mcap");
    std::fs::write(&p, b"this is not an mcap file at all").unwrap();
    assert!(matches!(McapFile::open(&p), Err(IoError::BadMagic { .. })));
    assert!(matches!(
        McapFile::open(dir.path().join("missing.mcap")),
        Err(IoError::File { .. })
    ));
    // Valid magic, then a record claiming an absurd chunk size: a corrupt-record error, not an
    // allocation of exabytes.
    let mut bytes = sample_file();
    let chunk_at = bytes
        .windows(1)
        .enumerate()
        .skip(8)
        .find(|(_, w)| w[0] == 0x06)
        .map(|(i, _)| i)
        .unwrap();
    // uncompressed_size lives after opcode (1) + length (8) + start (8) + end (8).
    bytes[chunk_at + 25..chunk_at + 33].copy_from_slice(&u64::MAX.to_le_bytes());
    let file = McapFile::from_bytes("corrupt.mcap", bytes).unwrap();
    let err = file.for_each_message(|_| Ok(())).unwrap_err();
    assert!(matches!(err, IoError::Corrupt { .. }), "{err}");
}

#[test]
fn decode_errors_name_file_topic_index_and_field() {
    let (ty, schema, mut bytes) = common::samples(RosVersion::Ros2)
        .into_iter()
        .find(|s| s.0 == "sensor_msgs/PointCloud2")
        .unwrap();
    // Cut the point data short: data length no longer equals row_step × height.
    let v = spf_io::codec::decode(&schema, &bytes).unwrap();
    let n = v.field("data").unwrap().as_bytes().unwrap().len();
    assert!(n > 0);
    let _ = ty;
    bytes.truncate(bytes.len() - 1); // is_dense gone → decode error at field is_dense
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.mcap");
    let mut w = McapWriter::create(&path, &WriterOptions::default()).unwrap();
    w.write_serialized(
        "/points",
        "sensor_msgs/PointCloud2",
        spf_types::Stamp(0),
        spf_types::Stamp(0),
        &bytes,
    )
    .unwrap();
    w.finish().unwrap();
    let file = McapFile::open(&path).unwrap();
    let mut errors = Vec::new();
    file.for_each_message(|m| {
        errors.push(
            m.decode::<spf_io::msg::PointCloud2Msg>(file.path())
                .unwrap_err(),
        );
        Ok(())
    })
    .unwrap();
    match &errors[0] {
        IoError::Decode {
            path: p,
            topic,
            message_index,
            field,
            ..
        } => {
            assert_eq!(p, &path);
            assert_eq!(topic, "/points");
            assert_eq!(*message_index, 0);
            assert_eq!(field, "is_dense");
        }
        other => panic!("{other}"),
    }
}
