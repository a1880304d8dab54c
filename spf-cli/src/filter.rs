//! `spf filter REC.mcap --model … --out OUT.mcap`: the online filter (spf-fuse's
//! [`OnlineFilter`]) run over a recording, frame by frame, as the robot would run it.
//!
//! One streaming pass over the recording (after `Recording::open`'s index passes, which keep
//! only TF, camera info and the stamps in memory): every message is copied to the output as it
//! is read (same topic, log and publish time), and each camera image is processed as soon as
//! its parts have been read — the image, the LiDAR cloud nearest in stamp within
//! `sync_tolerance_s` (as `spf labels` pairs them) and, when the recording has them, the true
//! range and class images of the same stamp. Only the parts of frames still waiting are held.
//! Per frame: project → network → fuse → back-project, and `/spf/points` (PointCloud2, fields
//! x y z class range_std raw_range in_fov), `/spf/mask` (mono8) and `/spf/range` (32FC1) are
//! written with the image's stamp.
//!
//! Frames that cannot be placed (a transform outside the TF buffer's span, no cloud within the
//! tolerance, no truth for the oracle) are counted as rejects; a frame that does not exist in
//! TF at all, a missing topic or a corrupt message is an error naming the file, topic and field.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::Context;
use serde::{Deserialize, Serialize};
use spf_fuse::{
    FilteredFrame, OnlineConfig, OnlineFilter, Oracle, OracleFeed, OracleTruth, StageLatency,
    SupportNet, SyncedFrame,
};
use spf_io::msg::{CompressedImageMsg, DecodedImage, ImageMsg, PointCloud2Msg};
use spf_io::recording::{OwnedMessage, RecordingOptions};
use spf_io::topics::TopicConfig;
use spf_io::{IoError, McapWriter, Recording, RosVersion, WriterOptions, sync};
use spf_types::{CameraInfo, ImageU8, Isometry, Stamp};

/// Output topics.
pub const POINTS_TOPIC: &str = "/spf/points";
/// Output mask topic.
pub const MASK_TOPIC: &str = "/spf/mask";
/// Output fused range topic.
pub const RANGE_TOPIC: &str = "/spf/range";

/// The frame `/spf/points` is written in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OutputFrame {
    /// The camera optical frame at the image stamp (default: the sensor origin `spf map`
    /// uses for the range-dependent noise is then the camera's).
    #[default]
    Camera,
    /// The robot base frame at the image stamp.
    Base,
    /// The world (odometry) frame.
    Odom,
}

impl std::str::FromStr for OutputFrame {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "camera" => Ok(OutputFrame::Camera),
            "base" => Ok(OutputFrame::Base),
            "odom" => Ok(OutputFrame::Odom),
            o => Err(format!("frame `{o}`: expected camera, base or odom")),
        }
    }
}

/// The `[filter]` section of `spf.toml`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FilterConfig {
    /// Largest image–cloud stamp difference for a frame, s (as `spf labels`).
    pub sync_tolerance_s: f64,
    /// Allowed TF extrapolation, s.
    pub tf_tolerance_s: f64,
    /// World frame.
    pub odom_frame: String,
    /// Robot base frame.
    pub base_frame: String,
    /// Frame of `/spf/points`.
    pub frame: OutputFrame,
    /// True range topic (spf-sim): the oracle's input, and the range errors of the report.
    pub gt_range_topic: String,
    /// True class topic (spf-sim).
    pub gt_class_topic: String,
    /// Pixels whose true range is at most this enter the range errors of the report, m
    /// (paper: 5 m).
    pub eval_max_range_m: f64,
    /// Frames processed at once, each by its own network instance on its own thread pool of
    /// (cores / jobs) threads; outputs are written in stamp order all the same. 1 (default)
    /// gives the lowest latency per frame; 2 on a 2-core robot keeps both cores busy with one
    /// frame each, which raises the frame rate where a single frame's kernels do not scale to
    /// both cores (the `cpu` model: ≈ 105 ms per forward on 2 threads, ≈ 133 ms on one).
    pub jobs: usize,
    /// Projection and fusion.
    pub online: OnlineConfig,
}

impl Default for FilterConfig {
    fn default() -> Self {
        FilterConfig {
            sync_tolerance_s: 0.06,
            tf_tolerance_s: 0.05,
            odom_frame: "odom".into(),
            base_frame: "base".into(),
            frame: OutputFrame::Camera,
            gt_range_topic: "/gt/range".into(),
            gt_class_topic: "/gt/class".into(),
            eval_max_range_m: 5.0,
            jobs: 1,
            online: OnlineConfig::default(),
        }
    }
}

impl FilterConfig {
    /// `[filter]` and `[io.topics]` of a TOML file.
    pub fn from_toml_file(path: &Path) -> anyhow::Result<(FilterConfig, TopicConfig)> {
        crate::config::section_from_toml(path, "filter")
    }
}

/// Makes one network instance; `spf filter` calls it once per parallel frame
/// ([`FilterConfig::jobs`]).
pub type NetFactory = Box<dyn FnMut() -> anyhow::Result<Box<dyn SupportNet>>>;

/// The network to run.
pub enum Model {
    /// The recording's ground truth (`/gt/range`, `/gt/class`) as the prediction: spf-fuse's
    /// [`Oracle`].
    OracleGroundTruth,
    /// Any network, one instance per job.
    Net(NetFactory),
}

impl Model {
    /// A network from its factory.
    pub fn net(f: impl FnMut() -> anyhow::Result<Box<dyn SupportNet>> + 'static) -> Model {
        Model::Net(Box::new(f))
    }
}

impl std::fmt::Debug for Model {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Model::OracleGroundTruth => f.write_str("OracleGroundTruth"),
            Model::Net(_) => f.write_str("Net(..)"),
        }
    }
}

/// Median and 95th percentile of one stage, ms.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LatencyStats {
    /// Median, ms.
    pub median_ms: f64,
    /// 95th percentile (nearest rank), ms.
    pub p95_ms: f64,
}

impl LatencyStats {
    fn of(mut ms: Vec<f64>) -> LatencyStats {
        if ms.is_empty() {
            return LatencyStats {
                median_ms: f64::NAN,
                p95_ms: f64::NAN,
            };
        }
        ms.sort_by(f64::total_cmp);
        let rank = |q: f64| ms[((q * ms.len() as f64).ceil() as usize).clamp(1, ms.len()) - 1];
        LatencyStats {
            median_ms: rank(0.5),
            p95_ms: rank(0.95),
        }
    }
}

/// Per-stage latency over all frames.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Latencies {
    /// Decoding the image, the cloud (and the truth).
    pub decode: LatencyStats,
    /// LiDAR → range image.
    pub project: LatencyStats,
    /// The network.
    pub net: LatencyStats,
    /// Fusion (eq. 3) and the mask.
    pub fuse: LatencyStats,
    /// Back-projection and pass-through.
    pub back_project: LatencyStats,
    /// project + net + fuse + back-project (what [`OnlineFilter::process`] costs).
    pub process: LatencyStats,
    /// Encoding and writing the three output messages.
    pub write: LatencyStats,
}

/// Range errors against the true range (`/gt/range`) on LiDAR pixels whose true range is at
/// most `eval_max_range_m`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RangeErrors {
    /// Pixels.
    pub pixels: u64,
    /// Raw LiDAR range x_d vs truth, RMSE, m.
    pub raw_rmse_m: f64,
    /// Fused range ŷ vs truth, RMSE, m.
    pub filtered_rmse_m: f64,
    /// Of which support pixels (true class 1).
    pub support_pixels: u64,
    /// Raw vs truth on the support pixels, RMSE, m.
    pub raw_support_rmse_m: f64,
    /// Fused vs truth on the support pixels, RMSE, m.
    pub filtered_support_rmse_m: f64,
}

/// What `spf filter` did.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FilterReport {
    /// Image topic read.
    pub image_topic: String,
    /// Cloud topic read.
    pub points_topic: String,
    /// Images on the image topic.
    pub images: usize,
    /// Frames filtered (one `/spf/points`, `/spf/mask`, `/spf/range` each).
    pub frames: usize,
    /// Images without a cloud within the sync tolerance.
    pub rejected_no_cloud: usize,
    /// Frames whose transforms are outside the TF buffer's span.
    pub rejected_no_transform: usize,
    /// Frames without truth of the same stamp (oracle only).
    pub rejected_no_truth: usize,
    /// Input messages copied to the output.
    pub copied_messages: u64,
    /// Input topics not copied (a type spf cannot write, or another ROS generation than the
    /// file's first channel), with the reason.
    pub not_copied: Vec<String>,
    /// Fused points written (moved pixels).
    pub points_moved: u64,
    /// Raw points kept unchanged on rigid pixels.
    pub points_kept: u64,
    /// Raw points passed through (outside the image or without a fused value).
    pub points_passed_through: u64,
    /// Raw points replaced by the fused point of their pixel.
    pub points_replaced: u64,
    /// Raw points without a finite coordinate (dropped).
    pub points_non_finite: u64,
    /// Per-stage latency.
    pub latency: Latencies,
    /// 1 / the median time of one frame from decoding to writing, Hz: the rate of one job.
    pub loop_hz_median: f64,
    /// Frames filtered per second of the whole streaming pass (reading and copying every
    /// message included), with `jobs` frames at once: the rate the filter keeps up with.
    pub frames_per_s: f64,
    /// Frames processed at once.
    pub jobs: usize,
    /// Against the truth, when the recording has it.
    pub range_errors: Option<RangeErrors>,
}

/// Where each part of one frame is on its topic.
#[derive(Debug, Clone)]
struct FramePlan {
    stamp: Stamp,
    cloud: usize,
    gt_range: Option<usize>,
    gt_class: Option<usize>,
}

#[derive(Default)]
struct Acc {
    decode: Vec<f64>,
    stages: Vec<StageLatency>,
    write: Vec<f64>,
    total: Vec<f64>,
    sq: [f64; 4],
    n: [u64; 2],
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

fn decode_image(path: &Path, m: &OwnedMessage) -> anyhow::Result<DecodedImage> {
    let topic = &m.channel.topic;
    let decoded = if m.channel.type_name == "sensor_msgs/CompressedImage" {
        m.decode::<CompressedImageMsg>(path)?.decode()
    } else {
        m.decode::<ImageMsg>(path)?.decode()
    };
    Ok(decoded.map_err(|e| e.in_message(path, topic, m.index_on_topic))?)
}

fn owned(m: &spf_io::RawMessage<'_>) -> OwnedMessage {
    OwnedMessage {
        channel: m.channel.clone(),
        index_on_topic: m.index_on_topic,
        log_time: m.log_time,
        data: m.data.to_vec(),
    }
}

/// A transform at a stamp, `None` when it lies outside the buffered span; unknown or
/// disconnected frames are errors naming the file and what needed the transform.
fn lookup(
    rec: &Recording,
    target: &str,
    source: &str,
    t: Stamp,
    what: &str,
) -> anyhow::Result<Option<Isometry>> {
    match rec.tf.lookup(target, source, t) {
        Ok(iso) => Ok(Some(iso)),
        Err(IoError::Extrapolation { .. }) => Ok(None),
        Err(e) => Err(anyhow::Error::new(e).context(format!(
            "{}: {what}: transform {target} ← {source} at {} ns",
            rec.path().display(),
            t.0
        ))),
    }
}

/// Run `spf filter`: read `recording`, write `out`, return the report.
pub fn run_filter(
    recording: &Path,
    out: &Path,
    model: Model,
    cfg: &FilterConfig,
    topics: &TopicConfig,
) -> anyhow::Result<FilterReport> {
    let opts = RecordingOptions {
        topics: topics.clone(),
        tf_tolerance: Stamp((cfg.tf_tolerance_s * 1e9) as i64),
    };
    let rec = Recording::open(recording, &opts)?;
    let path: PathBuf = rec.path().to_owned();
    let image_topic = rec.topic("image")?.to_owned();
    let points_topic = rec.topic("points")?.to_owned();
    let info_topic = rec.topic("camera_info")?.to_owned();
    let info0: CameraInfo = rec
        .camera_info
        .clone()
        .ok_or_else(|| IoError::MissingTopic {
            path: path.clone(),
            what: format!("{info_topic} message"),
            present: "0 messages".into(),
        })?;
    let oracle = matches!(model, Model::OracleGroundTruth);
    let has_gt = rec.topics.contains_key(&cfg.gt_range_topic)
        && rec.topics.contains_key(&cfg.gt_class_topic);
    if oracle && !has_gt {
        let missing = [&cfg.gt_range_topic, &cfg.gt_class_topic]
            .into_iter()
            .find(|t| !rec.topics.contains_key(*t))
            .expect("one is missing");
        return Err(IoError::MissingTopic {
            path: path.clone(),
            what: format!("{missing} (the oracle's ground truth)"),
            present: rec.topics.keys().cloned().collect::<Vec<_>>().join(", "),
        }
        .into());
    }

    // Pair every image with its cloud (nearest stamp) and truth (same stamp).
    let mut cloud_order: Vec<usize> = (0..rec.cloud_stamps.len()).collect();
    cloud_order.sort_by_key(|&i| rec.cloud_stamps[i]);
    let sorted_cloud: Vec<Stamp> = cloud_order.iter().map(|&i| rec.cloud_stamps[i]).collect();
    let gt_index = |topic: &str| -> anyhow::Result<HashMap<i64, usize>> {
        Ok(crate::labels::stamps_of(&rec, topic)?
            .into_iter()
            .enumerate()
            .map(|(i, s)| (s.0, i))
            .collect())
    };
    let (gt_r, gt_c) = if has_gt {
        (
            gt_index(&cfg.gt_range_topic)?,
            gt_index(&cfg.gt_class_topic)?,
        )
    } else {
        Default::default()
    };
    let tol = Stamp((cfg.sync_tolerance_s * 1e9) as i64);
    let mut report = FilterReport {
        image_topic: image_topic.clone(),
        points_topic: points_topic.clone(),
        images: rec.image_stamps.len(),
        frames: 0,
        rejected_no_cloud: 0,
        rejected_no_transform: 0,
        rejected_no_truth: 0,
        copied_messages: 0,
        not_copied: Vec::new(),
        points_moved: 0,
        points_kept: 0,
        points_passed_through: 0,
        points_replaced: 0,
        points_non_finite: 0,
        latency: Latencies {
            decode: LatencyStats::of(vec![]),
            project: LatencyStats::of(vec![]),
            net: LatencyStats::of(vec![]),
            fuse: LatencyStats::of(vec![]),
            back_project: LatencyStats::of(vec![]),
            process: LatencyStats::of(vec![]),
            write: LatencyStats::of(vec![]),
        },
        loop_hz_median: f64::NAN,
        frames_per_s: f64::NAN,
        jobs: 1,
        range_errors: None,
    };
    // image index on its topic → plan
    let mut plans: HashMap<usize, FramePlan> = HashMap::new();
    let mut cloud_users: HashMap<usize, Vec<usize>> = HashMap::new();
    let mut gt_r_user: HashMap<usize, usize> = HashMap::new();
    let mut gt_c_user: HashMap<usize, usize> = HashMap::new();
    for (i, &stamp) in rec.image_stamps.iter().enumerate() {
        let Some(c) = sync::nearest(&sorted_cloud, stamp, tol) else {
            report.rejected_no_cloud += 1;
            continue;
        };
        let (r, k) = (gt_r.get(&stamp.0).copied(), gt_c.get(&stamp.0).copied());
        if oracle && (r.is_none() || k.is_none()) {
            report.rejected_no_truth += 1;
            continue;
        }
        let cloud = cloud_order[c];
        cloud_users.entry(cloud).or_default().push(i);
        if let (Some(r), Some(k)) = (r, k) {
            gt_r_user.insert(r, i);
            gt_c_user.insert(k, i);
        }
        plans.insert(
            i,
            FramePlan {
                stamp,
                cloud,
                gt_range: r,
                gt_class: k,
            },
        );
    }

    if cfg.jobs == 0 {
        anyhow::bail!("[filter] jobs = 0: at least one frame must be processed at a time");
    }
    let mut model = model;
    let mut workers = Vec::with_capacity(cfg.jobs);
    for _ in 0..cfg.jobs {
        let (net, feed): (Box<dyn SupportNet>, Option<OracleFeed>) = match &mut model {
            Model::OracleGroundTruth => {
                let (o, f) = Oracle::new();
                (Box::new(o), Some(f))
            }
            Model::Net(make) => (make()?, None),
        };
        let filter = OnlineFilter::new(&info0, cfg.online.clone(), net)
            .with_context(|| format!("{}: camera on {info_topic}", path.display()))?;
        workers.push(Worker { filter, feed });
    }
    report.jobs = cfg.jobs;

    // The streaming pass.
    let mut writer: Option<McapWriter> = None;
    let mut version = RosVersion::Ros2;
    let mut not_copied: HashMap<String, String> = HashMap::new();
    let mut info = info0;
    let mut images: HashMap<usize, OwnedMessage> = HashMap::new();
    let mut clouds: HashMap<usize, (OwnedMessage, usize)> = HashMap::new();
    let mut gt_ranges: HashMap<usize, OwnedMessage> = HashMap::new();
    let mut gt_classes: HashMap<usize, OwnedMessage> = HashMap::new();
    let mut acc = Acc::default();
    let mut failure: Option<anyhow::Error> = None;
    let t_scan = Instant::now();
    std::thread::scope(|sc| -> anyhow::Result<()> {
        let mut runner = Runner::start(sc, workers);
        let mut seq = 0usize;
        let scan = rec.file().for_each_message(|m| {
            let mut step = || -> anyhow::Result<()> {
                let topic = m.channel.topic.as_str();
                // 1. Copy.
                if writer.is_none() {
                    version = if m.channel.message_encoding == "ros1" {
                        RosVersion::Ros1
                    } else {
                        RosVersion::Ros2
                    };
                    writer = Some(McapWriter::create(
                        out,
                        &WriterOptions {
                            version,
                            ..Default::default()
                        },
                    )?);
                }
                let w = writer.as_mut().expect("created above");
                let encoding_ok = match version {
                    RosVersion::Ros1 => m.channel.message_encoding == "ros1",
                    RosVersion::Ros2 => m.channel.message_encoding == "cdr",
                };
                if !not_copied.contains_key(topic) {
                    if !encoding_ok {
                        not_copied.insert(
                            topic.to_owned(),
                            format!(
                                "{topic}: encoding `{}` differs from the output's",
                                m.channel.message_encoding
                            ),
                        );
                    } else {
                        match w.write_serialized(
                            topic,
                            &m.channel.type_name,
                            m.log_time,
                            m.publish_time,
                            m.data,
                        ) {
                            Ok(()) => report.copied_messages += 1,
                            Err(IoError::Encode { reason, .. }) => {
                                log::warn!("{}: {topic} not copied: {reason}", path.display());
                                not_copied.insert(
                                    topic.to_owned(),
                                    format!("{topic}: {} ({reason})", m.channel.type_name),
                                );
                            }
                            Err(e) => return Err(e.into()),
                        }
                    }
                }
                // 2. Collect the parts of frames.
                let idx = m.index_on_topic as usize;
                let mut ready: Vec<usize> = Vec::new();
                if topic == info_topic {
                    info = m.decode(&path)?;
                }
                if topic == image_topic && plans.contains_key(&idx) {
                    images.insert(idx, owned(m));
                    ready.push(idx);
                }
                if topic == points_topic
                    && let Some(users) = cloud_users.get(&idx)
                {
                    clouds.insert(idx, (owned(m), users.len()));
                    ready.extend(users.iter().copied());
                }
                if topic == cfg.gt_range_topic
                    && let Some(&i) = gt_r_user.get(&idx)
                {
                    gt_ranges.insert(i, owned(m));
                    ready.push(i);
                }
                if topic == cfg.gt_class_topic
                    && let Some(&i) = gt_c_user.get(&idx)
                {
                    gt_classes.insert(i, owned(m));
                    ready.push(i);
                }
                // 3. Process the frames that are complete.
                for i in ready {
                    let plan = &plans[&i];
                    let complete = images.contains_key(&i)
                        && clouds.contains_key(&plan.cloud)
                        && plan.gt_range.is_none_or(|_| gt_ranges.contains_key(&i))
                        && plan.gt_class.is_none_or(|_| gt_classes.contains_key(&i));
                    if !complete {
                        continue;
                    }
                    let image = images.remove(&i).expect("checked");
                    let cloud = {
                        let entry = clouds.get_mut(&plan.cloud).expect("checked");
                        entry.1 -= 1;
                        if entry.1 == 0 {
                            clouds.remove(&plan.cloud).expect("present").0
                        } else {
                            entry.0.clone()
                        }
                    };
                    let truth = match (gt_ranges.remove(&i), gt_classes.remove(&i)) {
                        (Some(r), Some(c)) => Some((r, c)),
                        _ => None,
                    };
                    let Some(mut job) =
                        prepare_frame(&rec, cfg, &info, plan, &image, &cloud, truth.as_ref())?
                    else {
                        report.rejected_no_transform += 1;
                        continue;
                    };
                    job.seq = seq;
                    seq += 1;
                    let w = writer.as_mut().expect("created above");
                    for done in runner.submit(job)? {
                        write_frame(cfg, w, done, &mut acc, &mut report)?;
                    }
                }
                Ok(())
            };
            match step() {
                Ok(()) => Ok(()),
                Err(e) => {
                    failure = Some(e);
                    // Stop the scan; the real error is `failure`.
                    Err(IoError::Config("spf filter: frame failed".into()))
                }
            }
        });
        if let Some(e) = failure {
            return Err(e);
        }
        scan?;
        let done = runner.drain()?;
        if let Some(w) = writer.as_mut() {
            for d in done {
                write_frame(cfg, w, d, &mut acc, &mut report)?;
            }
        }
        Ok(())
    })?;
    let scan_s = t_scan.elapsed().as_secs_f64();
    // Frames whose parts never all arrived (a truncated file).
    report.rejected_no_cloud += images.len();
    match writer {
        Some(w) => w.finish()?,
        None => anyhow::bail!("{}: the recording has no messages", path.display()),
    }
    let mut nc: Vec<String> = not_copied.into_values().collect();
    nc.sort();
    report.not_copied = nc;
    let st = |f: fn(&StageLatency) -> Duration| {
        LatencyStats::of(acc.stages.iter().map(|s| ms(f(s))).collect())
    };
    report.latency = Latencies {
        decode: LatencyStats::of(acc.decode.clone()),
        project: st(|s| s.project),
        net: st(|s| s.net),
        fuse: st(|s| s.fuse),
        back_project: st(|s| s.back_project),
        process: st(|s| s.total()),
        write: LatencyStats::of(acc.write.clone()),
    };
    report.loop_hz_median = 1e3 / LatencyStats::of(acc.total.clone()).median_ms;
    report.frames_per_s = report.frames as f64 / scan_s;
    if acc.n[0] > 0 {
        let rmse = |s: f64, n: u64| {
            if n > 0 {
                (s / n as f64).sqrt()
            } else {
                f64::NAN
            }
        };
        report.range_errors = Some(RangeErrors {
            pixels: acc.n[0],
            raw_rmse_m: rmse(acc.sq[0], acc.n[0]),
            filtered_rmse_m: rmse(acc.sq[1], acc.n[0]),
            support_pixels: acc.n[1],
            raw_support_rmse_m: rmse(acc.sq[2], acc.n[1]),
            filtered_support_rmse_m: rmse(acc.sq[3], acc.n[1]),
        });
    }
    if report.frames == 0 {
        anyhow::bail!(
            "{}: no frame could be filtered ({} images: {} without a cloud within {} s on {points_topic}, {} without transforms, {} without truth)",
            path.display(),
            report.images,
            report.rejected_no_cloud,
            cfg.sync_tolerance_s,
            report.rejected_no_transform,
            report.rejected_no_truth
        );
    }
    Ok(report)
}

/// One frame ready for the network.
struct Job {
    /// Position in the output order.
    seq: usize,
    frame: SyncedFrame,
    truth: Option<OracleTruth>,
    /// The frame's file, stamp and messages, for errors.
    context: String,
    t_decode: Duration,
}

/// A frame through the network.
struct Done {
    seq: usize,
    stamp: Stamp,
    truth: Option<OracleTruth>,
    t_decode: Duration,
    out: anyhow::Result<FilteredFrame>,
}

/// One online filter and, for the oracle, its truth feed.
struct Worker {
    filter: OnlineFilter,
    feed: Option<OracleFeed>,
}

impl Worker {
    fn run(&mut self, job: Job) -> Done {
        let Job {
            seq,
            frame,
            truth,
            context,
            t_decode,
        } = job;
        let out = (|| -> anyhow::Result<FilteredFrame> {
            if let (Some(feed), Some(t)) = (&self.feed, &truth) {
                feed.push(frame.stamp, t.clone())?;
            }
            Ok(self.filter.process(&frame)?)
        })()
        .with_context(|| context);
        Done {
            seq,
            stamp: frame.stamp,
            truth,
            t_decode,
            out,
        }
    }
}

/// Runs frames for the caller (one job: it waits while its pool runs the frame) or on one
/// thread per job, each with its own rayon pool, handing back finished frames in submission
/// order.
enum Runner {
    /// One worker on the caller's thread, its network on a pool of all cores entered from a
    /// worker of that pool (`None`: the pool could not start, the global one serves): from the
    /// caller's own thread, candle's serial steps between kernels ran beside the pool's idle,
    /// spinning workers, one runnable thread more than the cores (cpu model forward on 2
    /// cores, 6 alternated runs: median ~33 → ~26.5 ms).
    Inline(Box<Worker>, Option<rayon::ThreadPool>),
    Pool {
        to: Vec<std::sync::mpsc::Sender<Job>>,
        from: std::sync::mpsc::Receiver<Done>,
        in_flight: usize,
        pending: std::collections::BTreeMap<usize, Done>,
        next: usize,
    },
}

impl Runner {
    fn start<'scope>(
        sc: &'scope std::thread::Scope<'scope, '_>,
        mut workers: Vec<Worker>,
    ) -> Runner {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        if workers.len() == 1 {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(cores)
                .build()
                .ok();
            return Runner::Inline(Box::new(workers.pop().expect("one")), pool);
        }
        let threads = (cores / workers.len()).max(1);
        let (done_tx, from) = std::sync::mpsc::channel();
        let to = workers
            .into_iter()
            .map(|mut w| {
                let (tx, rx) = std::sync::mpsc::channel::<Job>();
                let done_tx = done_tx.clone();
                sc.spawn(move || {
                    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build();
                    for job in rx {
                        let done = match &pool {
                            Ok(p) => p.install(|| w.run(job)),
                            Err(e) => Done {
                                seq: job.seq,
                                stamp: job.frame.stamp,
                                truth: None,
                                t_decode: job.t_decode,
                                out: Err(anyhow::anyhow!("spf filter: a thread pool: {e}")),
                            },
                        };
                        if done_tx.send(done).is_err() {
                            break;
                        }
                    }
                });
                tx
            })
            .collect();
        Runner::Pool {
            to,
            from,
            in_flight: 0,
            pending: Default::default(),
            next: 0,
        }
    }

    /// Hand `job` over; the frames now due, in order. With n jobs, one more frame than n may
    /// wait in a queue, so that the caller reads the next frame while n are being processed.
    fn submit(&mut self, job: Job) -> anyhow::Result<Vec<Done>> {
        match self {
            Runner::Inline(w, pool) => Ok(vec![match pool {
                Some(p) => p.install(|| w.run(job)),
                None => w.run(job),
            }]),
            Runner::Pool { to, in_flight, .. } => {
                let n = to.len();
                to[job.seq % n]
                    .send(job)
                    .map_err(|_| anyhow::anyhow!("spf filter: a worker thread stopped"))?;
                *in_flight += 1;
                let mut due = Vec::new();
                while self.in_flight() > n {
                    self.wait_one(&mut due)?;
                }
                Ok(due)
            }
        }
    }

    /// Every frame still out, in order.
    fn drain(&mut self) -> anyhow::Result<Vec<Done>> {
        let mut due = Vec::new();
        while self.in_flight() > 0 {
            self.wait_one(&mut due)?;
        }
        Ok(due)
    }

    fn in_flight(&self) -> usize {
        match self {
            Runner::Inline(..) => 0,
            Runner::Pool { in_flight, .. } => *in_flight,
        }
    }

    fn wait_one(&mut self, due: &mut Vec<Done>) -> anyhow::Result<()> {
        let Runner::Pool {
            from,
            in_flight,
            pending,
            next,
            ..
        } = self
        else {
            return Ok(());
        };
        let d = from
            .recv()
            .map_err(|_| anyhow::anyhow!("spf filter: a worker thread stopped"))?;
        *in_flight -= 1;
        pending.insert(d.seq, d);
        while let Some(d) = pending.remove(next) {
            due.push(d);
            *next += 1;
        }
        Ok(())
    }
}

/// Decode one frame and place it in TF. `Ok(None)`: a transform is outside the TF span.
fn prepare_frame(
    rec: &Recording,
    cfg: &FilterConfig,
    info: &CameraInfo,
    plan: &FramePlan,
    image: &OwnedMessage,
    cloud: &OwnedMessage,
    truth: Option<&(OwnedMessage, OwnedMessage)>,
) -> anyhow::Result<Option<Job>> {
    let path = rec.path();
    let t0 = Instant::now();
    let rgb: ImageU8 = {
        let d = decode_image(path, image)?;
        d.into_rgb8()
            .map_err(|e| e.in_message(path, &image.channel.topic, image.index_on_topic))?
    };
    let cloud_msg: PointCloud2Msg = cloud.decode(path)?;
    let cloud_pc = cloud_msg
        .to_point_cloud()
        .map_err(|e| e.in_message(path, &cloud.channel.topic, cloud.index_on_topic))?;
    let truth = match truth {
        Some((r, c)) => {
            let range = match decode_image(path, r)? {
                DecodedImage::F32(i) => i,
                other => {
                    return Err(spf_io::error::FieldError::new(
                        "encoding",
                        format!("expected 32FC1, found a {:?} image", other.size()),
                    )
                    .in_message(path, &r.channel.topic, r.index_on_topic)
                    .into());
                }
            };
            let class = match decode_image(path, c)? {
                DecodedImage::Mono8(i) => i,
                other => {
                    return Err(spf_io::error::FieldError::new(
                        "encoding",
                        format!("expected mono8, found a {:?} image", other.size()),
                    )
                    .in_message(path, &c.channel.topic, c.index_on_topic)
                    .into());
                }
            };
            Some(OracleTruth {
                range_m: range,
                class,
            })
        }
        None => None,
    };
    let t_decode = t0.elapsed();

    let cam_frame = if rgb.frame_id.is_empty() {
        info.frame_id.clone()
    } else {
        rgb.frame_id.clone()
    };
    let what_img = format!("camera frame on {}", image.channel.topic);
    let what_cloud = format!("cloud on {}", cloud.channel.topic);
    let Some(odom_from_cam) = lookup(rec, &cfg.odom_frame, &cam_frame, plan.stamp, &what_img)?
    else {
        return Ok(None);
    };
    let Some(odom_from_cloud) = lookup(
        rec,
        &cfg.odom_frame,
        &cloud_pc.frame_id,
        cloud_pc.stamp,
        &what_cloud,
    )?
    else {
        return Ok(None);
    };
    let (output_frame_id, output_from_camera) = match cfg.frame {
        OutputFrame::Camera => (cam_frame.clone(), Isometry::identity()),
        OutputFrame::Odom => (cfg.odom_frame.clone(), odom_from_cam),
        OutputFrame::Base => {
            let Some(b) = lookup(rec, &cfg.base_frame, &cam_frame, plan.stamp, &what_img)? else {
                return Ok(None);
            };
            (cfg.base_frame.clone(), b)
        }
    };
    let frame = SyncedFrame {
        stamp: plan.stamp,
        rgb,
        camera_info: info.clone(),
        cloud: cloud_pc,
        camera_from_cloud: odom_from_cam.inverse() * odom_from_cloud,
        output_from_camera,
        output_frame_id,
        // The odometry frame is z-up (REP 105): its −z seen from the camera.
        down_camera: {
            let g = odom_from_cam.rotation.inverse() * nalgebra::Vector3::new(0.0, 0.0, -1.0);
            Some([g.x, g.y, g.z])
        },
    };
    let context = format!(
        "{}: frame at {} ns ({} message {}, {} message {})",
        path.display(),
        plan.stamp.0,
        image.channel.topic,
        image.index_on_topic,
        cloud.channel.topic,
        cloud.index_on_topic
    );
    Ok(Some(Job {
        seq: 0,
        frame,
        truth,
        context,
        t_decode,
    }))
}

/// Write one filtered frame and add it to the report.
fn write_frame(
    cfg: &FilterConfig,
    writer: &mut McapWriter,
    done: Done,
    acc: &mut Acc,
    report: &mut FilterReport,
) -> anyhow::Result<()> {
    let Done {
        stamp,
        truth,
        t_decode,
        out,
        ..
    } = done;
    let out = out?;

    let t1 = Instant::now();
    let to_io = |topic: &str, e: spf_io::error::FieldError| IoError::Encode {
        type_name: topic.to_owned(),
        field: e.field,
        reason: e.reason,
    };
    let points = PointCloud2Msg::from_point_cloud(&out.cloud, &["class", "in_fov"])
        .map_err(|e| to_io(POINTS_TOPIC, e))?;
    writer.write(POINTS_TOPIC, stamp, &points)?;
    let mask = ImageMsg::from_u8(&out.mask).map_err(|e| to_io(MASK_TOPIC, e))?;
    writer.write(MASK_TOPIC, stamp, &mask)?;
    let range = ImageMsg::from_f32(&out.range_m).map_err(|e| to_io(RANGE_TOPIC, e))?;
    writer.write(RANGE_TOPIC, stamp, &range)?;
    let t_write = t1.elapsed();

    if let Some(t) = &truth
        && t.range_m.data.len() == out.fused.raw_range_m.data.len()
    {
        for i in 0..t.range_m.data.len() {
            let (g, x, y) = (
                t.range_m.data[i] as f64,
                out.fused.raw_range_m.data[i] as f64,
                out.fused.range_m.data[i] as f64,
            );
            if x > 0.0 && y > 0.0 && g.is_finite() && g <= cfg.eval_max_range_m {
                acc.sq[0] += (x - g).powi(2);
                acc.sq[1] += (y - g).powi(2);
                acc.n[0] += 1;
                if t.class.data[i] == 1 {
                    acc.sq[2] += (x - g).powi(2);
                    acc.sq[3] += (y - g).powi(2);
                    acc.n[1] += 1;
                }
            }
        }
    }
    acc.decode.push(ms(t_decode));
    acc.stages.push(out.latency);
    acc.write.push(ms(t_write));
    acc.total
        .push(ms(t_decode) + ms(out.latency.total()) + ms(t_write));
    let r = out.cloud_report;
    report.frames += 1;
    report.points_moved += r.fused_points as u64;
    report.points_kept += r.raw_kept_rigid as u64;
    report.points_passed_through += r.raw_passed_through as u64;
    report.points_replaced += r.raw_replaced as u64;
    report.points_non_finite += r.raw_non_finite as u64;
    Ok(())
}
