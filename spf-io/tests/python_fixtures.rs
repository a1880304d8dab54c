//! Reading MCAP files written by the official Python writers (`mcap` + `mcap-ros2-support`,
//! `mcap-ros1-support`; see `fixtures/make_fixtures.py`) gives exactly the values that were
//! written. Every expected value comes from `fixtures/expected.json`, which that script wrote
//! from the same values it serialised (and checked by reading back with the Python readers).

use std::path::{Path, PathBuf};

use serde_json::Value as Json;
use spf_io::McapFile;
use spf_io::msg::{CompressedImageMsg, DecodedImage, ImageMsg, PointCloud2Msg, TfMessage};
use spf_io::value::Value;
use spf_types::CameraInfo;

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures")
}

fn expected() -> Json {
    serde_json::from_str(&std::fs::read_to_string(fixtures().join("expected.json")).unwrap())
        .unwrap()
}

fn hex(s: &str) -> Vec<u8> {
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}

fn num(j: &Json) -> f64 {
    match j {
        Json::String(s) if s == "NaN" => f64::NAN,
        Json::String(s) if s == "Infinity" => f64::INFINITY,
        Json::String(s) if s == "-Infinity" => f64::NEG_INFINITY,
        _ => j.as_f64().unwrap_or_else(|| panic!("not a number: {j}")),
    }
}

/// Equal, both NaN, or within 2 ULP. The ULP slack is for `expected.json`, not for the reader:
/// a few doubles in the JSON print 1 ULP away from the bytes in the file (checked with Python's
/// `struct.unpack('<d')` on ros1_sample.mcap /tf_static: the file holds 0.9987502603949663, the
/// JSON says …664; the 32FC1 pixel 1.980169f32 is …0691 in one JSON list and …0693 in the other).
/// The `pixels` list of an image's derived values, as f64.
fn pixels(derived: &Json) -> Vec<f64> {
    derived["pixels"]
        .as_array()
        .unwrap()
        .iter()
        .map(num)
        .collect()
}

fn same_f64(a: f64, b: f64) -> bool {
    if (a.is_nan() && b.is_nan()) || a == b {
        return true;
    }
    a.is_finite()
        && b.is_finite()
        && a.signum() == b.signum()
        && (a.to_bits() as i64 - b.to_bits() as i64).abs() <= 2
}

/// Compare a decoded value with the JSON the Python script wrote, recursively and exactly.
fn assert_matches(v: &Value<'_>, j: &Json, path: &str) {
    match (v, j) {
        (Value::Struct(names, values), Json::Object(map)) => {
            assert_eq!(
                names.len(),
                map.len(),
                "{path}: field count {:?} vs {:?}",
                names,
                map.keys().collect::<Vec<_>>()
            );
            for (name, value) in names.iter().zip(values) {
                let jv = map
                    .get(&**name)
                    .unwrap_or_else(|| panic!("{path}.{name} missing in JSON"));
                assert_matches(value, jv, &format!("{path}.{name}"));
            }
        }
        (Value::Time(s, n), Json::Object(map)) => {
            assert_eq!(*s, map["secs"].as_i64().unwrap(), "{path}.secs");
            assert_eq!(*n, map["nsecs"].as_i64().unwrap(), "{path}.nsecs");
        }
        (Value::Bytes(b), Json::String(h)) => assert_eq!(&b[..], &hex(h)[..], "{path}"),
        (Value::Bytes(b), Json::Array(a)) => {
            assert_eq!(b.len(), a.len(), "{path}");
            for (x, y) in b.iter().zip(a) {
                assert_eq!(*x as f64, num(y), "{path}");
            }
        }
        (Value::Array(items), Json::Array(a)) => {
            assert_eq!(items.len(), a.len(), "{path}: length");
            for (i, (x, y)) in items.iter().zip(a).enumerate() {
                assert_matches(x, y, &format!("{path}[{i}]"));
            }
        }
        (Value::String(s), Json::String(t)) => assert_eq!(s, t, "{path}"),
        (Value::Bool(b), Json::Bool(c)) => assert_eq!(b, c, "{path}"),
        (Value::Bool(b), Json::Number(_)) => assert_eq!(*b as u8 as f64, num(j), "{path}"),
        (other, _) => {
            let a = other
                .as_f64()
                .unwrap_or_else(|_| panic!("{path}: {other:?} vs {j}"));
            assert!(same_f64(a, num(j)), "{path}: {a} vs {j}");
        }
    }
}

/// Every message of every file: topic, times, sequence and the full decoded value tree.
#[test]
fn every_message_decodes_to_exactly_what_was_written() {
    let exp = expected();
    for (name, file_exp) in exp["files"].as_object().unwrap() {
        let file = McapFile::open(fixtures().join(name)).unwrap();
        let msgs = file_exp["messages"].as_array().unwrap();
        let mut i = 0;
        let report = file
            .for_each_message(|m| {
                let e = &msgs[i];
                assert_eq!(
                    m.channel.topic,
                    e["topic"].as_str().unwrap(),
                    "{name} message {i}"
                );
                assert_eq!(m.channel.schema_name, e["schema_name"].as_str().unwrap());
                assert_eq!(m.log_time.0 as u64, e["log_time"].as_u64().unwrap());
                assert_eq!(m.publish_time.0 as u64, e["publish_time"].as_u64().unwrap());
                assert_eq!(m.sequence as u64, e["sequence"].as_u64().unwrap());
                let v = m.decode_value(file.path()).unwrap();
                assert_matches(&v, &e["value"], &format!("{name}#{i}({})", m.channel.topic));
                i += 1;
                Ok(())
            })
            .unwrap();
        assert_eq!(i, msgs.len(), "{name}: message count");
        assert_eq!(report.messages as usize, msgs.len());
        assert_eq!(
            file_exp["message_count"].as_u64().unwrap() as usize,
            msgs.len()
        );
    }
}

/// The typed conversions agree with the script's derived values (per-point field values, RGB
/// conversions, pixel values) in both the ROS 2 and the ROS 1 file.
#[test]
fn typed_conversions_match_the_derived_values() {
    let exp = expected();
    for name in ["ros2_sample.mcap", "ros1_sample.mcap"] {
        let msgs = exp["files"][name]["messages"].as_array().unwrap();
        let file = McapFile::open(fixtures().join(name)).unwrap();
        let mut i = 0;
        let mut checked = [0usize; 5];
        file.for_each_message(|m| {
            let e = &msgs[i];
            i += 1;
            let derived = &e["derived"];
            match m.channel.type_name.as_str() {
                "sensor_msgs/PointCloud2" => {
                    let cloud = m
                        .decode::<PointCloud2Msg>(file.path())?
                        .to_point_cloud()
                        .unwrap();
                    for (field, values) in derived["points"].as_object().unwrap() {
                        let got: Vec<f32> = match field.as_str() {
                            "x" | "y" | "z" => {
                                let k = ["x", "y", "z"].iter().position(|a| a == field).unwrap();
                                cloud.xyz.iter().map(|p| p[k]).collect()
                            }
                            _ => cloud.channel(field).unwrap().to_vec(),
                        };
                        let want = values.as_array().unwrap();
                        assert_eq!(got.len(), want.len());
                        for (g, w) in got.iter().zip(want) {
                            // Channels are f32: compare with the f64 value rounded to f32.
                            assert!(
                                same_f64(*g as f64, num(w) as f32 as f64),
                                "{name} {field}: {g} vs {w}"
                            );
                        }
                    }
                    checked[0] += 1;
                }
                "sensor_msgs/Image" => {
                    let img = m.decode::<ImageMsg>(file.path())?.decode().unwrap();
                    match (img, derived) {
                        (DecodedImage::Rgb8(rgb), d) if d.get("rgb8_hex").is_some() => {
                            assert_eq!(
                                rgb.data,
                                hex(d["rgb8_hex"].as_str().unwrap()),
                                "{name} {}",
                                m.channel.topic
                            );
                        }
                        (DecodedImage::Rgb8(rgb), _) => assert_eq!(rgb.data.len(), 6 * 4 * 3), // bayer: raw only
                        (DecodedImage::Mono8(g), d) => {
                            assert_eq!(
                                g.data.iter().map(|&v| v as f64).collect::<Vec<_>>(),
                                pixels(d)
                            )
                        }
                        (DecodedImage::Mono16(g), d) => {
                            assert_eq!(
                                g.data.iter().map(|&v| v as f64).collect::<Vec<_>>(),
                                pixels(d)
                            )
                        }
                        (DecodedImage::F32(f), d) => {
                            for (a, b) in f.data.iter().zip(d["pixels"].as_array().unwrap()) {
                                assert!(
                                    same_f64(*a as f64, num(b)),
                                    "{name} {}: {a} vs {b}",
                                    m.channel.topic
                                );
                            }
                        }
                    }
                    checked[1] += 1;
                }
                "sensor_msgs/CompressedImage" => {
                    let img = m
                        .decode::<CompressedImageMsg>(file.path())?
                        .decode()
                        .unwrap()
                        .into_rgb8()
                        .unwrap();
                    assert_eq!((img.width, img.height), (16, 12));
                    if let Some(h) = derived.get("decoded_rgb8_hex") {
                        // PNG is lossless; JPEG: Pillow's decode, within a decoder tolerance.
                        let want = hex(h.as_str().unwrap());
                        let tol = if m.channel.topic.contains("jpeg") {
                            8
                        } else {
                            0
                        };
                        let worst = img
                            .data
                            .iter()
                            .zip(&want)
                            .map(|(a, b)| a.abs_diff(*b))
                            .max()
                            .unwrap();
                        assert!(
                            worst <= tol,
                            "{name} {}: max abs diff {worst}",
                            m.channel.topic
                        );
                    }
                    checked[2] += 1;
                }
                "sensor_msgs/CameraInfo" => {
                    let info: CameraInfo = m.decode(file.path())?;
                    let v = &e["value"];
                    let key = |k: &str| {
                        if name.starts_with("ros1") {
                            k.to_uppercase()
                        } else {
                            k.to_owned()
                        }
                    };
                    assert_eq!(
                        info.d,
                        v[key("d")]
                            .as_array()
                            .unwrap()
                            .iter()
                            .map(num)
                            .collect::<Vec<_>>()
                    );
                    assert_eq!(
                        info.k.to_vec(),
                        v[key("k")]
                            .as_array()
                            .unwrap()
                            .iter()
                            .map(num)
                            .collect::<Vec<_>>()
                    );
                    assert_eq!(
                        info.distortion_model.ros_name(),
                        v["distortion_model"].as_str().unwrap()
                    );
                    checked[3] += 1;
                }
                "tf2_msgs/TFMessage" => {
                    let tf: TfMessage = m.decode(file.path())?;
                    let want = e["value"]["transforms"].as_array().unwrap();
                    assert_eq!(tf.0.len(), want.len());
                    for (t, w) in tf.0.iter().zip(want) {
                        assert_eq!(t.child_frame, w["child_frame_id"].as_str().unwrap());
                        let tr = &w["transform"]["translation"];
                        assert_eq!(t.parent_from_child.translation.vector.x, num(&tr["x"]));
                        assert_eq!(t.parent_from_child.translation.vector.z, num(&tr["z"]));
                    }
                    checked[4] += 1;
                }
                _ => {}
            }
            Ok(())
        })
        .unwrap();
        assert!(
            checked.iter().all(|&c| c > 0),
            "{name}: every kind checked {checked:?}"
        );
    }
}

#[test]
fn truncated_file_reads_the_complete_chunks_and_reports_the_loss() {
    let exp = &expected()["files"]["ros2_truncated.mcap"]["truncation"];
    let file = McapFile::open(fixtures().join("ros2_truncated.mcap")).unwrap();
    let report = file.for_each_message(|_| Ok(())).unwrap();
    assert_eq!(
        report.messages,
        exp["messages_in_complete_chunks"].as_u64().unwrap()
    );
    assert_eq!(report.chunks, exp["complete_chunks"].as_u64().unwrap());
    assert!(!report.complete);
    let (at, lost) = report.truncated_at.unwrap();
    // The incomplete last chunk starts at byte 7153 and the file was cut at 7854.
    let last_chunk_at = exp["source_chunk_offsets_and_lengths"][4][0]
        .as_u64()
        .unwrap();
    assert_eq!(at, last_chunk_at);
    assert_eq!(at + lost, exp["cut_at_byte"].as_u64().unwrap());
}

#[test]
fn unchunked_file_without_summary_reads_completely() {
    let file = McapFile::open(fixtures().join("ros2_unchunked_nosummary.mcap")).unwrap();
    let report = file
        .for_each_message(|m| m.decode_value(file.path()).map(|_| ()))
        .unwrap();
    assert_eq!(report.messages, 8);
    assert_eq!(report.chunks, 0);
    assert!(report.complete && report.truncated_at.is_none());
}
