//! `spf inspect` end to end on the committed fixtures (spf-io/tests/fixtures, written by the
//! official Python MCAP writers; counts from its expected.json).

use std::path::Path;
use std::process::Command;

fn fixture(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../spf-io/tests/fixtures")
        .join(name)
}

fn inspect_json(file: &Path) -> serde_json::Value {
    let out = Command::new(env!("CARGO_BIN_EXE_spf"))
        .arg("inspect")
        .arg(file)
        .arg("--json")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn json_has_one_entry_per_topic_with_point_counts_for_clouds() {
    let v = inspect_json(&fixture("ros2_sample.mcap"));
    let topics = v["topics"].as_array().unwrap();
    assert_eq!(topics.len(), 22); // expected.json: 22 channels
    let total: u64 = topics.iter().map(|t| t["messages"].as_u64().unwrap()).sum();
    assert_eq!(total, 33);
    for t in topics {
        assert_eq!(t["messages"], t["decoded"], "{}", t["topic"]);
        for key in [
            "topic",
            "type",
            "encoding",
            "messages",
            "decoded",
            "errors",
            "first_stamp_ns",
            "last_stamp_ns",
        ] {
            assert!(t.get(key).is_some(), "{key}");
        }
        let is_cloud = t["type"] == "sensor_msgs/PointCloud2";
        assert_eq!(t.get("points_total").is_some(), is_cloud);
    }
    let points = topics.iter().find(|t| t["topic"] == "/points").unwrap();
    // An organised 4×8 cloud with 3 NaN points and an unorganised 1×10 cloud.
    assert_eq!(points["points_total"], 42);
    assert_eq!(points["points_finite"], 39);
}

#[test]
fn truncated_file_is_inspected_and_garbage_is_an_error() {
    let v = inspect_json(&fixture("ros2_truncated.mcap"));
    let total: u64 = v["topics"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["messages"].as_u64().unwrap())
        .sum();
    assert_eq!(total, 33);
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.mcap");
    std::fs::write(&bad, b"garbage").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_spf"))
        .arg("inspect")
        .arg(&bad)
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("not an MCAP file"));
}
