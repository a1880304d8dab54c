//! `spf labels REC.mcap --out DATASET`: self-supervised support-surface labels (paper III-B) and
//! the LiDAR input (III-C) for every sampled camera frame, written as an `spf-dataset`.
//!
//! Chain: joint states + TF `odom → base` → foot trajectories (spf-footholds FK) → footholds
//! (the paper's window rule) → local GP support maps per time window (spf-gp) → per sample: the
//! sparse LiDAR range image x_d (cloud moved with TF at its stamp into the camera at the image
//! stamp, z-buffer) and the label y_de with its variance by ray casting the window's map
//! (spf-project). When the recording carries ground truth (`/gt/…`, as spf-sim writes), the
//! labels are measured against it and `report.json` is written next to the manifest.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use spf_dataset::{MANIFEST_FORMAT, Manifest, Sample, SampleEntry, write_sample};
use spf_footholds::{
    FootTrajectories, FootTrajectory, Foothold, FootholdConfig, Leg, LegModel,
    detect_footholds_all, evaluate_against_truth, foot_trajectories_with,
};
use spf_gp::{LocalMaps, TiledGpConfig, WindowConfig};
use spf_io::msg::{CompressedImageMsg, ImageMsg, PointCloud2Msg, header_stamp_of};
use spf_io::recording::{OwnedMessage, RecordingOptions};
use spf_io::topics::TopicConfig;
use spf_io::{Recording, sync};
use spf_project::{
    Camera, PixelRays, RangeImageConfig, RaycastConfig, SupportSurface, camera_from_info,
    range_image_from_cloud, raycast_support_with,
};
use spf_types::{GridMap, ImageF32, ImageU8, JointState, Stamp};

/// The `[labels]` section of `spf.toml`. `Default` = the paper's values.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LabelsConfig {
    /// Sample rate of camera frames, Hz (paper: 2 Hz of the 10 Hz streams).
    pub sample_rate_hz: f64,
    /// Largest image–cloud stamp difference for a sample, s.
    pub sync_tolerance_s: f64,
    /// Hand-label density: the true class mask (or a PNG mask) is used on the first sample of
    /// every slot of this length, s (paper: 100 labelled images per trajectory, one every
    /// 3.5 s); 0 = on every sample.
    pub seg_label_every_s: f64,
    /// World frame.
    pub odom_frame: String,
    /// Robot base frame.
    pub base_frame: String,
    /// Evaluation: pixels whose label range is at most this, m (paper: 5 m).
    pub eval_max_range_m: f64,
    /// Allowed TF extrapolation, s.
    pub tf_tolerance_s: f64,
    /// Samples processed together (memory ∝ batch).
    pub batch: usize,
    /// Ground-truth topics (spf-sim's names).
    pub gt_range_topic: String,
    /// True class mask topic.
    pub gt_class_topic: String,
    /// Segmentation label, from the true class mask, of the pixels whose ray meets no surface
    /// (the sky, `255` in `/gt/class`).
    pub no_surface_seg: NoSurfaceSeg,
    /// True foot contacts topic.
    pub gt_contact_topic: String,
    /// True support surface topic.
    pub gt_support_topic: String,
    /// Where foot trajectories come from.
    pub foot_source: FootSource,
    /// With [`FootSource::TfFrames`]: height of the contact point relative to the foot frame's
    /// origin along world z, m (foot frames at the foot-sphere centre: minus the radius, −0.03).
    pub tf_foot_contact_offset_m: f64,
    /// Leg model.
    pub legs: LegModel,
    /// Foothold rule.
    pub footholds: FootholdConfig,
    /// Tiled GP. Default: spf-gp's tiling with a signal variance of 0.3 m² instead of the unit
    /// amplitude of paper eq. 3. With unit amplitude the posterior variance exceeds
    /// τ_max = 0.03 m² beyond ≈ 0.09 m of a foothold (0.17 length scales), so only footprints
    /// are labelled (2–4 % of the pixels on spf-sim's meadow). With 0.3 m² the variance test
    /// keeps the cells where the GP has removed 90 % of its prior variance (τ_max/σ² = 0.1),
    /// which labels the walked strip as in the paper's Fig. 3. Measured on the `standard`
    /// pipeline's 40 s recordings: coverage 8.5–9 %, label RMSE meadow 1.1 cm, hillside 3.6–3.8
    /// cm, forest 1.5–1.8 cm. Larger-coverage settings err more on slopes, where the GP
    /// extrapolates along the hill: 0.1 m² labels 14–15 % at 4.6–6.1 cm on hillside, 0.01 m²
    /// 35 % at 9 cm. Nor do the wider labels train a better network: on the standard pipeline's
    /// data (600 steps, 2 seeds, against the truth on the test recordings) SPF's range on All
    /// was 0.365 ± 0.008 m with 0.3 m², 0.361 ± 0.007 with 0.1 m² and 0.388 ± 0.045 with 0.01 m²
    /// (2026-12-23).
    pub gp: TiledGpConfig,
    /// Local-map windows.
    pub windows: WindowConfig,
    /// Label ray casting (τ_max = `max_variance`).
    pub raycast: RaycastConfig,
    /// LiDAR range image.
    pub range_image: RangeImageConfig,
}

/// How a label taken from the true class mask treats pixels without a surface (the sky).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NoSurfaceSeg {
    /// Class 0, "not support surface": the paper's hand labels mark every pixel support (1) or
    /// obstacle (0), and its mask loss and IoU have no ignored class (reference notes A8, C2,
    /// C5), so the sky counts as obstacle.
    #[default]
    NotSupport,
    /// 255, ignored by the loss and the mIoU: the mask then only learns rigid vs support.
    Ignore,
}

impl NoSurfaceSeg {
    /// The segmentation label of a pixel of true class `c` (0 rigid, 1 support, 255 none).
    pub fn label(self, c: u8) -> u8 {
        match (self, c) {
            (NoSurfaceSeg::NotSupport, 255) => 0,
            _ => c,
        }
    }
}

impl Default for LabelsConfig {
    fn default() -> Self {
        LabelsConfig {
            sample_rate_hz: 2.0,
            sync_tolerance_s: 0.06,
            seg_label_every_s: 3.5,
            odom_frame: "odom".into(),
            base_frame: "base".into(),
            eval_max_range_m: 5.0,
            tf_tolerance_s: 0.05,
            batch: 48,
            gt_range_topic: "/gt/range".into(),
            gt_class_topic: "/gt/class".into(),
            no_surface_seg: NoSurfaceSeg::NotSupport,
            gt_contact_topic: "/gt/contact".into(),
            gt_support_topic: "/gt/support".into(),
            foot_source: FootSource::Kinematics,
            tf_foot_contact_offset_m: -0.03,
            legs: LegModel::default(),
            footholds: FootholdConfig::default(),
            gp: TiledGpConfig {
                gp: spf_gp::GpConfig {
                    signal_variance_m2: 0.3,
                    ..Default::default()
                },
                ..Default::default()
            },
            windows: WindowConfig::default(),
            raycast: RaycastConfig::default(),
            range_image: RangeImageConfig::default(),
        }
    }
}

/// Source of the foot trajectories.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FootSource {
    /// Leg forward kinematics of the joint states with the base pose from TF (default).
    #[default]
    Kinematics,
    /// The recording's foot TF frames (`LF_FOOT`, `RF_FOOT`, `LH_FOOT`, `RH_FOOT`), looked up in
    /// the odom frame at the joint-state stamps.
    TfFrames,
}

/// Foot trajectories from the recording's foot TF frames, sampled at the joint-state stamps.
fn trajectories_from_tf(rec: &Recording, cfg: &LabelsConfig) -> anyhow::Result<FootTrajectories> {
    let stamps: Vec<Stamp> = rec.joint_states.iter().map(|j| j.stamp).collect();
    let mut skipped = 0;
    let mut feet = Vec::with_capacity(4);
    for leg in Leg::ALL {
        let (mut ts, mut ps) = (
            Vec::with_capacity(stamps.len()),
            Vec::with_capacity(stamps.len()),
        );
        for &t in &stamps {
            match rec.tf.lookup(&cfg.odom_frame, leg.foot_frame(), t) {
                Ok(iso) => {
                    let p = iso.translation.vector;
                    ts.push(t);
                    ps.push([p.x, p.y, p.z + cfg.tf_foot_contact_offset_m]);
                }
                Err(spf_io::IoError::UnknownFrame { frame, known }) => {
                    bail!(
                        "{}: foot frame `{frame}` is not on /tf (frames: {known}); use foot_source = \"kinematics\"",
                        rec.path().display()
                    )
                }
                Err(_) => skipped += 1,
            }
        }
        feet.push(FootTrajectory::new(leg, ts, ps)?);
    }
    let feet: [FootTrajectory; 4] = feet.try_into().map_err(|_| anyhow::anyhow!("four legs"))?;
    Ok(FootTrajectories {
        feet,
        skipped_without_pose: skipped,
    })
}

impl LabelsConfig {
    /// `[labels]` and `[io.topics]` of a TOML file.
    pub fn from_toml_file(path: &Path) -> anyhow::Result<(LabelsConfig, TopicConfig)> {
        crate::config::section_from_toml(path, "labels")
    }
}

/// Foot trajectories by leg kinematics: joint states with `odom_from_base` from TF.
pub fn kinematic_trajectories(
    rec: &Recording,
    odom_frame: &str,
    base_frame: &str,
    legs: &LegModel,
) -> anyhow::Result<FootTrajectories> {
    Ok(foot_trajectories_with(
        &rec.joint_states,
        |t| rec.tf.lookup(odom_frame, base_frame, t).ok(),
        legs,
    )?)
}

/// Label quality against ground truth (`report.json`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LabelsReport {
    /// Samples written.
    pub samples: usize,
    /// Footholds detected (all feet).
    pub footholds: usize,
    /// Local maps built.
    pub local_maps: usize,
    /// Fraction of pixels (all samples) with a valid label.
    pub label_coverage: f64,
    /// Label range vs true range, RMSE on valid label pixels within `eval_max_range_m`, m.
    pub label_rmse_m: Option<f64>,
    /// Median absolute error on the same pixels, m (0.5 mm histogram bins).
    pub label_median_abs_m: Option<f64>,
    /// Pixels of `label_rmse_m`.
    pub label_pixels: u64,
    /// Raw LiDAR range vs true range on the valid-label pixels within range that have a return, m.
    pub raw_lidar_rmse_m: Option<f64>,
    /// Label RMSE on exactly the pixels of `raw_lidar_rmse_m`, m.
    pub label_rmse_on_lidar_pixels_m: Option<f64>,
    /// Pixels of `raw_lidar_rmse_m`.
    pub lidar_pixels: u64,
    /// Detected foothold samples truly in contact (all feet).
    pub foothold_precision: Option<f64>,
    /// True stance phases with ≥ 1 detected foothold (all feet).
    pub foothold_recall: Option<f64>,
    /// Foothold height vs the true support surface, RMSE, m.
    pub foothold_height_rmse_m: Option<f64>,
}

#[derive(Default)]
struct ErrAcc {
    sum_sq: f64,
    n: u64,
    hist: Vec<u64>,
}

impl ErrAcc {
    const BIN_M: f64 = 5e-4;

    fn add(&mut self, e: f64) {
        self.sum_sq += e * e;
        self.n += 1;
        if self.hist.is_empty() {
            self.hist = vec![0; 20_001];
        }
        let b = ((e.abs() / Self::BIN_M) as usize).min(self.hist.len() - 1);
        self.hist[b] += 1;
    }

    fn merge(&mut self, o: &ErrAcc) {
        self.sum_sq += o.sum_sq;
        self.n += o.n;
        if self.hist.is_empty() {
            self.hist = vec![0; 20_001];
        }
        for (a, b) in self.hist.iter_mut().zip(&o.hist) {
            *a += b;
        }
    }

    fn rmse(&self) -> Option<f64> {
        (self.n > 0).then(|| (self.sum_sq / self.n as f64).sqrt())
    }

    fn median(&self) -> Option<f64> {
        if self.n == 0 {
            return None;
        }
        let half = self.n.div_ceil(2);
        let mut c = 0;
        for (i, h) in self.hist.iter().enumerate() {
            c += h;
            if c >= half {
                return Some((i as f64 + 0.5) * Self::BIN_M);
            }
        }
        None
    }
}

/// Where hand-labelled masks come from.
#[derive(Debug, Clone, PartialEq)]
pub enum SegSource {
    /// The recording's true class topic (simulator), on the configured subsample.
    GroundTruth,
    /// A folder of PNG masks named `<stamp_ns>.png` (0 rigid, 1 support, 255 unknown).
    Folder(PathBuf),
    /// No segmentation labels.
    None,
}

/// One processed sample with its error accumulators.
struct Processed {
    sample: Sample,
    label: ErrAcc,
    lidar: ErrAcc,
    label_on_lidar: ErrAcc,
    valid_px: u64,
}

struct Frame {
    image_index: usize,
    cloud_index: usize,
    stamp: Stamp,
    gt_index: Option<usize>,
    seg: bool,
}

/// Header stamps of every message of `topic`, in file order (log time where a message has no
/// header).
pub(crate) fn stamps_of(rec: &Recording, topic: &str) -> anyhow::Result<Vec<Stamp>> {
    let mut out = Vec::new();
    let path = rec.path().to_owned();
    rec.file().for_each_message(|m| {
        if m.channel.topic == topic {
            let v = m.decode_value(&path)?;
            out.push(header_stamp_of(&v).map_or(m.log_time, Stamp));
        }
        Ok(())
    })?;
    Ok(out)
}

/// Decode an image message (Image or CompressedImage) to RGB8.
fn rgb_of(rec: &Recording, m: &OwnedMessage) -> anyhow::Result<ImageU8> {
    let topic = &m.channel.topic;
    let decoded = if m.channel.type_name == "sensor_msgs/CompressedImage" {
        m.decode::<CompressedImageMsg>(rec.path())?.decode()
    } else {
        m.decode::<ImageMsg>(rec.path())?.decode()
    };
    let decoded =
        decoded.map_err(|e| anyhow::anyhow!("{}: topic {topic}: {e}", rec.path().display()))?;
    decoded
        .into_rgb8()
        .map_err(|e| anyhow::anyhow!("{topic}: {e}"))
}

/// Decode a raw `sensor_msgs/Image`.
fn image_of(rec: &Recording, m: &OwnedMessage) -> anyhow::Result<spf_io::msg::DecodedImage> {
    m.decode::<ImageMsg>(rec.path())?
        .decode()
        .map_err(|e| anyhow::anyhow!("{}: topic {}: {e}", rec.path().display(), m.channel.topic))
}

fn gt_contacts(rec: &Recording, topic: &str) -> anyhow::Result<BTreeMap<i64, [bool; 4]>> {
    let n = rec.topics.get(topic).map_or(0, |t| t.1 as usize);
    let all: Vec<usize> = (0..n).collect();
    let msgs: Vec<JointState> = rec.load(topic, &all)?;
    let mut out = BTreeMap::new();
    for m in msgs {
        let mut c = [false; 4];
        for (k, leg) in ["LF", "RF", "LH", "RH"].iter().enumerate() {
            c[k] = m.position_of(leg).is_some_and(|v| v > 0.5);
        }
        out.insert(m.stamp.0, c);
    }
    Ok(out)
}

/// The local support maps (tiled GP per time window) of `footholds` in `odom_frame`: the SSDE
/// label map, as `spf labels` builds it and `spf map` scores against it.
pub(crate) fn local_support_maps(
    footholds: &[Foothold],
    odom_frame: &str,
    gp: &TiledGpConfig,
    windows: &WindowConfig,
) -> anyhow::Result<LocalMaps> {
    let stamped: Vec<(Stamp, [f64; 3])> = footholds
        .iter()
        .map(|f| (f.stamp, f.position_odom))
        .collect();
    let gp = TiledGpConfig {
        frame_id: odom_frame.to_owned(),
        ..gp.clone()
    };
    Ok(LocalMaps::build(&stamped, windows, &gp)?)
}

/// Run `spf labels`. Returns the report (also written to `out/report.json` when ground truth
/// exists).
pub fn run_labels(
    recording: &Path,
    out: &Path,
    cfg: &LabelsConfig,
    topics: &TopicConfig,
    environment: &str,
    seg_source: &SegSource,
    preview: Option<&Path>,
) -> anyhow::Result<LabelsReport> {
    let opts = RecordingOptions {
        topics: topics.clone(),
        tf_tolerance: Stamp((cfg.tf_tolerance_s * 1e9) as i64),
    };
    let rec = Recording::open(recording, &opts)?;
    let image_topic = rec.topic("image")?.to_owned();
    let points_topic = rec.topic("points")?.to_owned();
    rec.topic("joint_states")?;
    let info = rec
        .camera_info
        .clone()
        .with_context(|| format!("{}: no CameraInfo topic", recording.display()))?;
    let camera: Camera = camera_from_info(&info)?;
    let rays = PixelRays::new(&camera);

    // 1. Footholds.
    let trajectories = match cfg.foot_source {
        FootSource::Kinematics => {
            kinematic_trajectories(&rec, &cfg.odom_frame, &cfg.base_frame, &cfg.legs)?
        }
        FootSource::TfFrames => trajectories_from_tf(&rec, cfg)?,
    };
    let footholds = detect_footholds_all(&trajectories, &cfg.footholds)?;
    if footholds.is_empty() {
        bail!(
            "{}: no footholds detected from {} joint states",
            recording.display(),
            rec.joint_states.len()
        );
    }
    // 2. Local support maps.
    let maps = local_support_maps(&footholds, &cfg.odom_frame, &cfg.gp, &cfg.windows)?;
    let surfaces: Vec<SupportSurface> = maps
        .maps
        .iter()
        .map(|m| {
            SupportSurface::from_grid_map(
                &m.surface.map,
                &cfg.raycast.elevation_layer,
                &cfg.raycast.variance_layer,
            )
        })
        .collect::<Result<_, _>>()?;

    // 3. Foothold quality against the truth.
    let mut report = LabelsReport {
        samples: 0,
        footholds: footholds.len(),
        local_maps: maps.len(),
        label_coverage: 0.0,
        label_rmse_m: None,
        label_median_abs_m: None,
        label_pixels: 0,
        raw_lidar_rmse_m: None,
        label_rmse_on_lidar_pixels_m: None,
        lidar_pixels: 0,
        foothold_precision: None,
        foothold_recall: None,
        foothold_height_rmse_m: None,
    };
    let has_gt = rec.topics.contains_key(&cfg.gt_range_topic);
    if rec.topics.contains_key(&cfg.gt_contact_topic) {
        let truth = gt_contacts(&rec, &cfg.gt_contact_topic)?;
        let (mut det, mut tp, mut phases, mut hit) = (0usize, 0usize, 0usize, 0usize);
        for leg in Leg::ALL {
            let traj = trajectories.foot(leg);
            let series: Vec<bool> = traj
                .stamps()
                .iter()
                .map(|s| truth.get(&s.0).is_some_and(|c| c[leg.index()]))
                .collect();
            let e = evaluate_against_truth(&footholds, leg, &series)?;
            det += e.detected_samples;
            tp += e.true_positive_samples;
            phases += e.true_stance_phases;
            hit += e.detected_stance_phases;
        }
        report.foothold_precision = (det > 0).then(|| tp as f64 / det as f64);
        report.foothold_recall = (phases > 0).then(|| hit as f64 / phases as f64);
    }
    if rec.topics.contains_key(&cfg.gt_support_topic) {
        let gt: Vec<GridMap> = rec.load(&cfg.gt_support_topic, &[0])?;
        let g = &gt[0];
        let layer = g
            .layer("elevation")
            .context("/gt/support has no elevation layer")?;
        let (mut s, mut n) = (0.0, 0usize);
        for f in &footholds {
            if let Some((r, c)) = g.cell_of(f.position_odom[0], f.position_odom[1]) {
                let z = layer[r * g.cols + c] as f64;
                if z.is_finite() {
                    s += (f.position_odom[2] - z).powi(2);
                    n += 1;
                }
            }
        }
        report.foothold_height_rmse_m = (n > 0).then(|| (s / n as f64).sqrt());
    }

    // 4. Frames: images sampled at the configured rate, each with its nearest cloud.
    let mut order: Vec<usize> = (0..rec.image_stamps.len()).collect();
    order.sort_by_key(|&i| rec.image_stamps[i]);
    let sorted_img: Vec<Stamp> = order.iter().map(|&i| rec.image_stamps[i]).collect();
    let mut cloud_order: Vec<usize> = (0..rec.cloud_stamps.len()).collect();
    cloud_order.sort_by_key(|&i| rec.cloud_stamps[i]);
    let sorted_cloud: Vec<Stamp> = cloud_order.iter().map(|&i| rec.cloud_stamps[i]).collect();
    let gt_stamps = if has_gt {
        stamps_of(&rec, &cfg.gt_range_topic)?
    } else {
        Vec::new()
    };
    let gt_lookup: BTreeMap<i64, usize> = gt_stamps
        .iter()
        .enumerate()
        .map(|(i, s)| (s.0, i))
        .collect();
    let tol = Stamp((cfg.sync_tolerance_s * 1e9) as i64);
    let t0 = sorted_img.first().copied().unwrap_or_default();
    let mut last_slot = i64::MIN;
    let mut frames = Vec::new();
    for k in sync::resample(&sorted_img, cfg.sample_rate_hz) {
        let stamp = sorted_img[k];
        let Some(c) = sync::nearest(&sorted_cloud, stamp, tol) else {
            continue;
        };
        let slot = if cfg.seg_label_every_s > 0.0 {
            (stamp.secs_since(t0) / cfg.seg_label_every_s).floor() as i64
        } else {
            k as i64
        };
        let seg = slot != last_slot;
        last_slot = slot;
        frames.push(Frame {
            image_index: order[k],
            cloud_index: cloud_order[c],
            stamp,
            gt_index: gt_lookup.get(&stamp.0).copied(),
            seg,
        });
    }
    if frames.is_empty() {
        bail!(
            "{}: no image with a point cloud within {} s",
            recording.display(),
            cfg.sync_tolerance_s
        );
    }

    // 5. Samples, in batches.
    std::fs::create_dir_all(out.join("samples"))
        .with_context(|| format!("creating {}", out.display()))?;
    let bar = indicatif::ProgressBar::new(frames.len() as u64).with_message("labels");
    bar.set_style(
        indicatif::ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} samples, eta {eta}")
            .expect("valid template"),
    );
    let (mut label_acc, mut lidar_acc, mut label_on_lidar_acc) =
        (ErrAcc::default(), ErrAcc::default(), ErrAcc::default());
    let (mut valid_px, mut total_px) = (0u64, 0u64);
    let mut entries = Vec::new();
    let rec_name = recording.display().to_string();
    let mut previewed = false;
    for batch in frames.chunks(cfg.batch.max(1)) {
        let img_idx: Vec<usize> = batch.iter().map(|f| f.image_index).collect();
        let cloud_idx: Vec<usize> = batch.iter().map(|f| f.cloud_index).collect();
        let gt_idx: Vec<usize> = batch.iter().filter_map(|f| f.gt_index).collect();
        let with_gt = has_gt && gt_idx.len() == batch.len();
        // One pass over the file for everything the batch needs.
        let mut requests: Vec<(&str, &[usize])> =
            vec![(&image_topic, &img_idx), (&points_topic, &cloud_idx)];
        if with_gt {
            requests.push((&cfg.gt_range_topic, &gt_idx));
            requests.push((&cfg.gt_class_topic, &gt_idx));
        }
        let raw = rec.load_raw(&requests)?;
        let rgbs: Vec<ImageU8> = raw[0]
            .iter()
            .map(|m| rgb_of(&rec, m))
            .collect::<anyhow::Result<_>>()?;
        let clouds: Vec<PointCloud2Msg> = raw[1]
            .iter()
            .map(|m| m.decode(rec.path()))
            .collect::<Result<_, _>>()?;
        let (gt_ranges, gt_classes) = if with_gt {
            (
                raw[2]
                    .iter()
                    .map(|m| image_of(&rec, m))
                    .collect::<anyhow::Result<Vec<_>>>()?,
                raw[3]
                    .iter()
                    .map(|m| image_of(&rec, m))
                    .collect::<anyhow::Result<Vec<_>>>()?,
            )
        } else {
            (Vec::new(), Vec::new())
        };
        let results: Vec<anyhow::Result<Processed>> = batch
            .par_iter()
            .enumerate()
            .map(|(j, f)| {
                let mut rgb = rgbs[j].clone();
                let cloud = clouds[j]
                    .to_point_cloud()
                    .map_err(|e| anyhow::anyhow!("{rec_name}: {points_topic}: {e}"))?;
                let cam_frame = if rgb.frame_id.is_empty() {
                    info.frame_id.clone()
                } else {
                    rgb.frame_id.clone()
                };
                let odom_from_cam = rec.tf.lookup(&cfg.odom_frame, &cam_frame, f.stamp)?;
                let odom_from_cloud =
                    rec.tf
                        .lookup(&cfg.odom_frame, &cloud.frame_id, cloud.stamp)?;
                let cam_from_cloud = odom_from_cam.inverse() * odom_from_cloud;
                let (mut x_d, _) =
                    range_image_from_cloud(&cloud, &cam_from_cloud, &camera, &cfg.range_image)?;
                let map_k = maps
                    .maps
                    .partition_point(|m| m.start <= f.stamp)
                    .saturating_sub(1);
                let label =
                    raycast_support_with(&surfaces[map_k], &odom_from_cam, &rays, &cfg.raycast)?;
                let label_range = label.masked_range_m();
                let n_valid = label.valid.data.iter().filter(|&&v| v != 0).count() as u64;
                let stamp_img = |mut i: ImageF32| {
                    i.stamp = f.stamp;
                    i.frame_id = cam_frame.clone();
                    i
                };
                x_d = stamp_img(x_d);
                rgb.stamp = f.stamp;
                let (gt_range, gt_class) = if gt_ranges.is_empty() {
                    (None, None)
                } else {
                    let r = match &gt_ranges[j] {
                        spf_io::msg::DecodedImage::F32(i) => i.clone(),
                        _ => bail!("{}: {} is not 32FC1", rec_name, cfg.gt_range_topic),
                    };
                    let c = match &gt_classes[j] {
                        spf_io::msg::DecodedImage::Mono8(i) => i.clone(),
                        _ => bail!("{}: {} is not mono8", rec_name, cfg.gt_class_topic),
                    };
                    (Some(r), Some(c))
                };
                let seg_label = match seg_source {
                    SegSource::GroundTruth if f.seg => gt_class.as_ref().map(|c| {
                        let mut seg = c.clone();
                        seg.data
                            .iter_mut()
                            .for_each(|v| *v = cfg.no_surface_seg.label(*v));
                        seg
                    }),
                    SegSource::Folder(dir) => {
                        let p = dir.join(format!("{}.png", f.stamp.0));
                        if p.exists() {
                            let m = image::open(&p)
                                .with_context(|| format!("reading mask {}", p.display()))?
                                .into_luma8();
                            if (m.width(), m.height()) != (rgb.width, rgb.height) {
                                bail!(
                                    "mask {} is {}×{}, image is {}×{}",
                                    p.display(),
                                    m.width(),
                                    m.height(),
                                    rgb.width,
                                    rgb.height
                                );
                            }
                            Some(ImageU8 {
                                stamp: f.stamp,
                                frame_id: cam_frame.clone(),
                                width: m.width(),
                                height: m.height(),
                                channels: 1,
                                data: m.into_raw(),
                            })
                        } else {
                            None
                        }
                    }
                    _ => None,
                };
                let (mut la, mut li, mut ll) =
                    (ErrAcc::default(), ErrAcc::default(), ErrAcc::default());
                if let Some(gt) = &gt_range {
                    for i in 0..gt.data.len() {
                        let (y, g, x) = (
                            label_range.data[i] as f64,
                            gt.data[i] as f64,
                            x_d.data[i] as f64,
                        );
                        if y > 0.0 && y <= cfg.eval_max_range_m && g.is_finite() {
                            la.add(y - g);
                            if x > 0.0 {
                                li.add(x - g);
                                ll.add(y - g);
                            }
                        }
                    }
                }
                let sample = Sample {
                    stamp: f.stamp,
                    rgb,
                    lidar_range_m: x_d,
                    label_range_m: stamp_img(label_range),
                    label_variance_m2: stamp_img(label.variance),
                    seg_label,
                    gt_range_m: gt_range,
                    gt_class,
                    camera_info: info.clone(),
                    odom_from_camera: odom_from_cam,
                    recording: rec_name.clone(),
                    environment: environment.to_owned(),
                };
                Ok(Processed {
                    sample,
                    label: la,
                    lidar: li,
                    label_on_lidar: ll,
                    valid_px: n_valid,
                })
            })
            .collect();
        for (f, r) in batch.iter().zip(results) {
            let Processed {
                sample,
                label: la,
                lidar: li,
                label_on_lidar: ll,
                valid_px: n_valid,
            } = r?;
            label_acc.merge(&la);
            lidar_acc.merge(&li);
            label_on_lidar_acc.merge(&ll);
            valid_px += n_valid;
            total_px += sample.rgb.pixel_count() as u64;
            let file = format!("samples/{}.safetensors", f.stamp.0);
            write_sample(&out.join(&file), &sample)?;
            if let Some(dir) = preview
                && !previewed
                && n_valid > 0
            {
                let map_k = maps
                    .maps
                    .partition_point(|m| m.start <= f.stamp)
                    .saturating_sub(1);
                write_preview(dir, &sample, &maps.maps[map_k].surface.map)?;
                previewed = true;
            }
            entries.push(SampleEntry {
                file,
                stamp_ns: f.stamp.0,
                has_seg_label: sample.seg_label.is_some(),
                has_ground_truth: sample.gt_range_m.is_some(),
                label_coverage: n_valid as f64 / sample.rgb.pixel_count().max(1) as f64,
            });
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    report.samples = entries.len();
    report.label_coverage = valid_px as f64 / total_px.max(1) as f64;
    report.label_rmse_m = label_acc.rmse();
    report.label_median_abs_m = label_acc.median();
    report.label_pixels = label_acc.n;
    report.raw_lidar_rmse_m = lidar_acc.rmse();
    report.label_rmse_on_lidar_pixels_m = label_on_lidar_acc.rmse();
    report.lidar_pixels = lidar_acc.n;
    let manifest = Manifest {
        format: MANIFEST_FORMAT.into(),
        recording: rec_name,
        environment: environment.to_owned(),
        image_size: [info.width, info.height],
        samples: entries,
        parameters: serde_json::to_value(cfg)?,
    };
    manifest.write(out)?;
    if has_gt {
        std::fs::write(
            out.join("report.json"),
            serde_json::to_string_pretty(&report)?,
        )
        .with_context(|| format!("writing {}/report.json", out.display()))?;
    }
    Ok(report)
}

/// Fig. 3 b–f-like PNGs of one sample and its GP map.
fn write_preview(dir: &Path, s: &Sample, map: &GridMap) -> anyhow::Result<()> {
    use crate::png::write_scalar_png;
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let (w, h) = (s.rgb.width, s.rgb.height);
    image::RgbImage::from_raw(w, h, s.rgb.data.clone())
        .context("rgb size")?
        .save(dir.join("rgb.png"))
        .context("writing rgb.png")?;
    write_scalar_png(
        &dir.join("label_range.png"),
        &s.label_range_m.data,
        w,
        h,
        Some((0.0, 10.0)),
        Some(0.0),
    )?;
    write_scalar_png(
        &dir.join("label_variance.png"),
        &s.label_variance_m2.data,
        w,
        h,
        None,
        None,
    )?;
    write_scalar_png(
        &dir.join("lidar_range.png"),
        &s.lidar_range_m.data,
        w,
        h,
        Some((0.0, 10.0)),
        Some(0.0),
    )?;
    if let Some(g) = &s.gt_range_m {
        write_scalar_png(
            &dir.join("gt_range.png"),
            &g.data,
            w,
            h,
            Some((0.0, 10.0)),
            None,
        )?;
    }
    for (layer, file) in [
        ("elevation", "gp_height.png"),
        ("variance", "gp_variance.png"),
    ] {
        if let Some(v) = map.layer(layer) {
            // Rows run along +y: flip so north is up.
            let flipped: Vec<f32> = (0..map.rows)
                .rev()
                .flat_map(|r| v[r * map.cols..(r + 1) * map.cols].iter().copied())
                .collect();
            write_scalar_png(
                &dir.join(file),
                &flipped,
                map.cols as u32,
                map.rows as u32,
                None,
                None,
            )?;
        }
    }
    Ok(())
}
