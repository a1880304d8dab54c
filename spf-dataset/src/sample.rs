use std::collections::HashMap;
use std::path::Path;

use nalgebra::{Quaternion, Translation3, UnitQuaternion};
use safetensors::tensor::{Dtype, TensorView};
use spf_types::{CameraInfo, DistortionModel, Image, ImageF32, ImageU8, Isometry, Stamp};

use crate::error::{DatasetError, Result};

/// One training sample: a camera frame with its inputs, labels and (optionally) ground truth.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// Image stamp.
    pub stamp: Stamp,
    /// Camera image, RGB, H×W×3.
    pub rgb: ImageU8,
    /// Sparse LiDAR range image x_d, m (0 = no return).
    pub lidar_range_m: ImageF32,
    /// Support-surface range label y_de, m (0 = no label).
    pub label_range_m: ImageF32,
    /// GP variance of the label, m² (NaN = no hit).
    pub label_variance_m2: ImageF32,
    /// Segmentation label: 0 not support (rigid obstacles; `spf labels` also gives the sky 0 by
    /// default, as the paper's binary hand labels do), 1 support, 255 unknown.
    pub seg_label: Option<ImageU8>,
    /// True range, m (NaN = none).
    pub gt_range_m: Option<ImageF32>,
    /// True class: 0 rigid, 1 support, 255 none.
    pub gt_class: Option<ImageU8>,
    /// The camera.
    pub camera_info: CameraInfo,
    /// Camera pose in the odom frame at the image stamp.
    pub odom_from_camera: Isometry,
    /// Recording the sample came from.
    pub recording: String,
    /// Environment name (`meadow`, `forest`, … or the user's).
    pub environment: String,
}

fn bytes_f32(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

impl Sample {
    /// A small sample with deterministic contents (docs and tests).
    pub fn example(width: u32, height: u32) -> Sample {
        let n = (width * height) as usize;
        let img = |data: Vec<f32>| Image {
            stamp: Stamp(1),
            frame_id: "camera_optical".into(),
            width,
            height,
            channels: 1,
            data,
        };
        let u8img = |channels: u32, data: Vec<u8>| Image {
            stamp: Stamp(1),
            frame_id: "camera_optical".into(),
            width,
            height,
            channels,
            data,
        };
        Sample {
            stamp: Stamp(1),
            rgb: u8img(3, (0..n * 3).map(|i| (i * 7 % 256) as u8).collect()),
            lidar_range_m: img((0..n)
                .map(|i| if i % 3 == 0 { 0.0 } else { i as f32 * 0.5 })
                .collect()),
            label_range_m: img((0..n).map(|i| i as f32 * 0.25).collect()),
            label_variance_m2: img((0..n)
                .map(|i| if i == 0 { f32::NAN } else { 0.01 })
                .collect()),
            seg_label: Some(u8img(1, (0..n).map(|i| [0u8, 1, 255][i % 3]).collect())),
            gt_range_m: Some(img(vec![2.0; n])),
            gt_class: None,
            camera_info: CameraInfo {
                stamp: Stamp(1),
                ..CameraInfo::new(
                    "camera_optical",
                    width,
                    height,
                    DistortionModel::Equidistant,
                    [100.0, 100.0, 2.0, 1.5],
                    vec![0.1, 0.01, 0.0, 0.0],
                )
            },
            odom_from_camera: Isometry::translation(1.0, 2.0, 0.5),
            recording: "example.mcap".into(),
            environment: "meadow".into(),
        }
    }

    /// Check that every image has the size of `rgb` (and the right channel count).
    pub fn validate(&self) -> Result<()> {
        let (w, h) = (self.rgb.width, self.rgb.height);
        let check = |name: &'static str, got: (u32, u32, u32, usize), channels: u32| {
            if (got.0, got.1, got.2) != (w, h, channels) || got.3 != (w * h * channels) as usize {
                return Err(DatasetError::Inconsistent {
                    stamp_ns: self.stamp.0,
                    name,
                    got: (got.0, got.1, got.2),
                    expected: (w, h, channels),
                });
            }
            Ok(())
        };
        let f = |i: &ImageF32| (i.width, i.height, i.channels, i.data.len());
        let u = |i: &ImageU8| (i.width, i.height, i.channels, i.data.len());
        check("rgb", u(&self.rgb), 3)?;
        check("lidar_range_m", f(&self.lidar_range_m), 1)?;
        check("label_range_m", f(&self.label_range_m), 1)?;
        check("label_variance_m2", f(&self.label_variance_m2), 1)?;
        if let Some(s) = &self.seg_label {
            check("seg_label", u(s), 1)?;
        }
        if let Some(g) = &self.gt_range_m {
            check("gt_range_m", f(g), 1)?;
        }
        if let Some(g) = &self.gt_class {
            check("gt_class", u(g), 1)?;
        }
        Ok(())
    }
}

/// Write one sample (atomically: a temporary file renamed into place).
pub fn write_sample(path: &Path, s: &Sample) -> Result<()> {
    s.validate()?;
    let (w, h) = (s.rgb.width as usize, s.rgb.height as usize);
    let mut owned: Vec<(&str, Dtype, Vec<usize>, Vec<u8>)> = vec![
        ("rgb", Dtype::U8, vec![h, w, 3], s.rgb.data.clone()),
        (
            "lidar_range_m",
            Dtype::F32,
            vec![h, w],
            bytes_f32(&s.lidar_range_m.data),
        ),
        (
            "label_range_m",
            Dtype::F32,
            vec![h, w],
            bytes_f32(&s.label_range_m.data),
        ),
        (
            "label_variance_m2",
            Dtype::F32,
            vec![h, w],
            bytes_f32(&s.label_variance_m2.data),
        ),
    ];
    if let Some(x) = &s.seg_label {
        owned.push(("seg_label", Dtype::U8, vec![h, w], x.data.clone()));
    }
    if let Some(x) = &s.gt_range_m {
        owned.push(("gt_range_m", Dtype::F32, vec![h, w], bytes_f32(&x.data)));
    }
    if let Some(x) = &s.gt_class {
        owned.push(("gt_class", Dtype::U8, vec![h, w], x.data.clone()));
    }
    let bad = |reason: String| DatasetError::BadSample {
        path: path.to_owned(),
        reason,
    };
    let views: Vec<(&str, TensorView<'_>)> = owned
        .iter()
        .map(|(n, d, shape, bytes)| {
            TensorView::new(*d, shape.clone(), bytes)
                .map(|v| (*n, v))
                .map_err(|e| bad(format!("tensor `{n}`: {e}")))
        })
        .collect::<Result<_>>()?;
    let t = s.odom_from_camera.translation.vector;
    let q = s.odom_from_camera.rotation;
    let mut meta = HashMap::new();
    meta.insert("stamp_ns".to_owned(), s.stamp.0.to_string());
    meta.insert(
        "camera_info".to_owned(),
        serde_json::to_string(&s.camera_info).map_err(|e| bad(e.to_string()))?,
    );
    meta.insert(
        "odom_from_camera".to_owned(),
        serde_json::to_string(&[t.x, t.y, t.z, q.i, q.j, q.k, q.w])
            .map_err(|e| bad(e.to_string()))?,
    );
    meta.insert("recording".to_owned(), s.recording.clone());
    meta.insert("environment".to_owned(), s.environment.clone());
    let bytes = safetensors::serialize(views, Some(meta)).map_err(|e| bad(e.to_string()))?;
    let bytes = canonical_header(bytes).map_err(bad)?;
    let tmp = path.with_extension("safetensors.tmp");
    std::fs::write(&tmp, bytes).map_err(|source| DatasetError::File {
        path: tmp.clone(),
        source,
    })?;
    std::fs::rename(&tmp, path).map_err(|source| DatasetError::File {
        path: path.to_owned(),
        source,
    })
}

/// The safetensors file `bytes` with its JSON header's keys sorted (the tensors' and the
/// metadata's), padded to the same length. `safetensors::serialize` writes the metadata from a
/// `HashMap`, in an order that changes from process to process; sorted, the same tensors and
/// metadata give the same bytes. The error says what is wrong with the header.
pub fn canonical_header(mut bytes: Vec<u8>) -> std::result::Result<Vec<u8>, String> {
    use std::collections::BTreeMap;
    let n = bytes
        .get(..8)
        .map(|b| u64::from_le_bytes(b.try_into().expect("8 bytes")) as usize)
        .filter(|&n| bytes.len() >= 8 + n)
        .ok_or("safetensors header out of bounds")?;
    let header: BTreeMap<String, serde_json::Value> =
        serde_json::from_slice(&bytes[8..8 + n]).map_err(|e| format!("header: {e}"))?;
    // `Value` objects keep their keys in whatever order the serde_json features say; rebuild
    // every object as a `BTreeMap`, which serialises sorted.
    fn sorted(v: serde_json::Value) -> serde_json::Value {
        match v {
            serde_json::Value::Object(m) => {
                let b: BTreeMap<String, serde_json::Value> =
                    m.into_iter().map(|(k, v)| (k, sorted(v))).collect();
                serde_json::to_value(b).expect("a map of JSON values serialises")
            }
            other => other,
        }
    }
    let header: BTreeMap<String, serde_json::Value> =
        header.into_iter().map(|(k, v)| (k, sorted(v))).collect();
    let mut text = serde_json::to_vec(&header).map_err(|e| format!("header: {e}"))?;
    if text.len() > n {
        return Err(format!(
            "sorted header is {} bytes, the original {n}",
            text.len()
        ));
    }
    text.resize(n, b' ');
    bytes[8..8 + n].copy_from_slice(&text);
    Ok(bytes)
}

/// Read one sample.
pub fn read_sample(path: &Path) -> Result<Sample> {
    let bytes = std::fs::read(path).map_err(|source| DatasetError::File {
        path: path.to_owned(),
        source,
    })?;
    let bad = |reason: String| DatasetError::BadSample {
        path: path.to_owned(),
        reason,
    };
    let st = safetensors::SafeTensors::deserialize(&bytes)
        .map_err(|e| bad(format!("not safetensors: {e}")))?;
    let (_, header) =
        safetensors::SafeTensors::read_metadata(&bytes).map_err(|e| bad(e.to_string()))?;
    let meta = header.metadata().clone().unwrap_or_default();
    let key = |k: &str| {
        meta.get(k)
            .cloned()
            .ok_or_else(|| bad(format!("metadata `{k}` missing")))
    };
    let stamp = Stamp(
        key("stamp_ns")?
            .parse()
            .map_err(|e| bad(format!("metadata `stamp_ns`: {e}")))?,
    );
    let camera_info: CameraInfo = serde_json::from_str(&key("camera_info")?)
        .map_err(|e| bad(format!("metadata `camera_info`: {e}")))?;
    let pose: [f64; 7] = serde_json::from_str(&key("odom_from_camera")?)
        .map_err(|e| bad(format!("metadata `odom_from_camera`: {e}")))?;
    let q = Quaternion::new(pose[6], pose[3], pose[4], pose[5]);
    if !(q.norm() - 1.0).abs().lt(&1e-6) {
        return Err(bad(format!(
            "metadata `odom_from_camera`: quaternion norm {}",
            q.norm()
        )));
    }
    let odom_from_camera = Isometry::from_parts(
        Translation3::new(pose[0], pose[1], pose[2]),
        UnitQuaternion::new_unchecked(q),
    );
    let rgb_view = st
        .tensor("rgb")
        .map_err(|e| bad(format!("tensor `rgb`: {e}")))?;
    let shape = rgb_view.shape();
    if rgb_view.dtype() != Dtype::U8 || shape.len() != 3 || shape[2] != 3 {
        return Err(bad(format!(
            "tensor `rgb`: {:?} {shape:?}, expected U8 H×W×3",
            rgb_view.dtype()
        )));
    }
    let (h, w) = (shape[0], shape[1]);
    let frame = camera_info.frame_id.clone();
    let tensor = |name: &str, dtype: Dtype, channels: usize| -> Result<Option<Vec<u8>>> {
        let v = match st.tensor(name) {
            Ok(v) => v,
            Err(safetensors::SafeTensorError::TensorNotFound(_)) => return Ok(None),
            Err(e) => return Err(bad(format!("tensor `{name}`: {e}"))),
        };
        let want: Vec<usize> = if channels == 1 {
            vec![h, w]
        } else {
            vec![h, w, channels]
        };
        if v.dtype() != dtype || v.shape() != want.as_slice() {
            return Err(bad(format!(
                "tensor `{name}`: {:?} {:?}, expected {dtype:?} {want:?}",
                v.dtype(),
                v.shape()
            )));
        }
        Ok(Some(v.data().to_vec()))
    };
    let f32img = |data: Vec<u8>| Image {
        stamp,
        frame_id: frame.clone(),
        width: w as u32,
        height: h as u32,
        channels: 1,
        data: data
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect(),
    };
    let u8img = |channels: u32, data: Vec<u8>| Image {
        stamp,
        frame_id: frame.clone(),
        width: w as u32,
        height: h as u32,
        channels,
        data,
    };
    let required = |name: &str| -> Result<Vec<u8>> {
        tensor(name, Dtype::F32, 1)?.ok_or_else(|| bad(format!("tensor `{name}` missing")))
    };
    let sample = Sample {
        stamp,
        rgb: u8img(3, tensor("rgb", Dtype::U8, 3)?.expect("checked above")),
        lidar_range_m: f32img(required("lidar_range_m")?),
        label_range_m: f32img(required("label_range_m")?),
        label_variance_m2: f32img(required("label_variance_m2")?),
        seg_label: tensor("seg_label", Dtype::U8, 1)?.map(|d| u8img(1, d)),
        gt_range_m: tensor("gt_range_m", Dtype::F32, 1)?.map(f32img),
        gt_class: tensor("gt_class", Dtype::U8, 1)?.map(|d| u8img(1, d)),
        camera_info,
        odom_from_camera,
        recording: meta.get("recording").cloned().unwrap_or_default(),
        environment: meta.get("environment").cloned().unwrap_or_default(),
    };
    Ok(sample)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn same(a: &Sample, b: &Sample) -> bool {
        // NaN-aware equality of the float images.
        let feq = |x: &ImageF32, y: &ImageF32| {
            x.data.len() == y.data.len()
                && x.data
                    .iter()
                    .zip(&y.data)
                    .all(|(p, q)| p == q || (p.is_nan() && q.is_nan()))
        };
        let blank = |s: &Sample| Sample {
            label_variance_m2: Image {
                data: Vec::new(),
                ..s.label_variance_m2.clone()
            },
            ..s.clone()
        };
        feq(&a.label_variance_m2, &b.label_variance_m2) && blank(a) == blank(b)
    }

    /// The metadata comes from a `HashMap` whose order changes between maps (and processes);
    /// the written header is sorted, so the same sample always gives the same bytes.
    #[test]
    fn the_same_sample_gives_the_same_bytes() {
        let dir = tempfile::tempdir().unwrap();
        let s = Sample::example(5, 4);
        let files: Vec<Vec<u8>> = (0..6)
            .map(|i| {
                let p = dir.path().join(format!("s{i}.safetensors"));
                write_sample(&p, &s).unwrap();
                assert!(same(&s, &read_sample(&p).unwrap()));
                std::fs::read(&p).unwrap()
            })
            .collect();
        assert!(files.iter().all(|f| f == &files[0]));
    }

    #[test]
    fn round_trip_keeps_every_tensor_and_the_metadata() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("s.safetensors");
        let s = Sample::example(5, 4);
        write_sample(&p, &s).unwrap();
        assert!(same(&s, &read_sample(&p).unwrap()));
        let mut bare = s.clone();
        bare.seg_label = None;
        bare.gt_range_m = None;
        write_sample(&p, &bare).unwrap();
        assert!(same(&bare, &read_sample(&p).unwrap()));
    }

    #[test]
    fn inconsistent_sizes_and_garbage_are_typed_errors() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("s.safetensors");
        let mut s = Sample::example(5, 4);
        s.label_range_m.data.pop();
        assert!(matches!(
            write_sample(&p, &s),
            Err(DatasetError::Inconsistent {
                name: "label_range_m",
                ..
            })
        ));
        std::fs::write(&p, b"\x10\x00\x00\x00\x00\x00\x00\x00{not json}").unwrap();
        assert!(matches!(
            read_sample(&p),
            Err(DatasetError::BadSample { .. })
        ));
        assert!(matches!(
            read_sample(&dir.path().join("none.safetensors")),
            Err(DatasetError::File { .. })
        ));
    }
}
