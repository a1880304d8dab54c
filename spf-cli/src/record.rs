//! Recording a simulation (spf-sim) with spf-io's writer into an MCAP file exactly as a real legged robot records one, plus the
//! ground truth under `/gt/…`.
//!
//! Topics (ROS 2 CDR by default, ROS 1 with [`RecordConfig::ros1`]):
//!
//! | topic | type | rate | content |
//! |---|---|---|---|
//! | `/joint_states` | `sensor_msgs/JointState` | 400 Hz | 12 joints (`LF_HAA` … `RH_KFE`), IK angles + encoder noise |
//! | `/tf` | `tf2_msgs/TFMessage` | 200 Hz | `odom → base` (with odometry drift when configured), `base → LF_FOOT`, `RF_FOOT`, `LH_FOOT`, `RH_FOOT` (foot-sphere centres) |
//! | `/tf_static` | `tf2_msgs/TFMessage` | once | `base → camera_optical`, `base → lidar` |
//! | `/camera/image/compressed` | `sensor_msgs/CompressedImage` | camera rate | JPEG (4:2:0, quality 80 as ROS `compressed_image_transport`'s default) of the rendered fisheye image |
//! | `/camera/camera_info` | `sensor_msgs/CameraInfo` | camera rate | `equidistant` model |
//! | `/lidar/points` | `sensor_msgs/PointCloud2` | LiDAR rate | organised dome scan, x y z (quantised to 2⁻⁷ m) intensity (integer), NaN = no return |
//! | `/gt/support` | `grid_map_msgs/GridMap` | once | layers `elevation`, `rigid`, `vegetation_height` around the path |
//! | `/gt/range` | `sensor_msgs/Image` 32FC1 | camera rate | true range (m) to support surface / rigid obstacle per pixel, NaN = sky; quantised to 2⁻⁷ m |
//! | `/gt/class` | `sensor_msgs/Image` mono8 | camera rate | 0 rigid obstacle, 1 support surface, 255 none |
//! | `/gt/contact` | `sensor_msgs/JointState` | joint rate | names `LF RF LH RH`, position 1 = foot in contact, 0 = swing |
//! | `/gt/odom` | `tf2_msgs/TFMessage` | TF rate | the true (drift-free) `odom → base_gt` |
//!
//! Frames are rendered in parallel batches (every query of [`Simulation`] is a pure function of
//! time and seed) and written in time order, so the same seed gives a byte-identical file.

use std::path::Path;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use spf_io::msg::{CompressedImageMsg, ImageMsg, PointCloud2Msg, TfMessage};
use spf_io::{McapWriter, RosVersion, WriterOptions};
use spf_types::{Isometry, JointState, StampedTransform};

use anyhow::{Context, bail};
use spf_sim::Simulation;
use spf_sim::rng::{hash2, mix64};

fn check_positive(name: &str, v: f64) -> anyhow::Result<()> {
    if !(v > 0.0 && v.is_finite()) {
        bail!("record config: `{name}` = {v} must be positive and finite");
    }
    Ok(())
}

/// Odometry drift added to the published `odom → base` (the paper names localisation drift as
/// a limit of the method): a constant drift velocity plus a yaw rate, direction from the seed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DriftConfig {
    /// Horizontal drift speed, m/s (0 = none).
    pub speed_m_per_s: f64,
    /// Yaw drift rate, rad/s.
    pub yaw_rad_per_s: f64,
    /// Vertical drift speed, m/s.
    pub z_m_per_s: f64,
}

impl Default for DriftConfig {
    fn default() -> Self {
        DriftConfig {
            speed_m_per_s: 0.0,
            yaw_rad_per_s: 0.0,
            z_m_per_s: 0.0,
        }
    }
}

/// What and how to record.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RecordConfig {
    /// Duration, seconds.
    pub seconds: f64,
    /// Joint-state rate, Hz (ANYmal: 400).
    pub joint_rate_hz: f64,
    /// `odom → base` TF rate, Hz.
    pub tf_rate_hz: f64,
    /// Encoder noise (standard deviation), rad.
    pub encoder_noise_rad: f64,
    /// JPEG quality of the camera images (1..=100). Default 80, `compressed_image_transport`'s
    /// default, so the images carry the compression a ROS recording has.
    pub jpeg_quality: u8,
    /// Resolution of the `/gt/support` map, metres (≤ 0.05 as the issue asks).
    pub gt_resolution_m: f64,
    /// Margin of the `/gt/support` map around the driven path, metres.
    pub gt_margin_m: f64,
    /// Odometry drift.
    pub drift: DriftConfig,
    /// Write ROS 1 (`ros1msg`) instead of ROS 2 CDR.
    pub ros1: bool,
    /// Also publish `base → LF_FOOT …` on `/tf` (origin at the foot-sphere centre), as a robot
    /// running robot_state_publisher does.
    pub foot_frames: bool,
}

impl Default for RecordConfig {
    fn default() -> Self {
        RecordConfig {
            seconds: 60.0,
            joint_rate_hz: 400.0,
            tf_rate_hz: 200.0,
            encoder_noise_rad: 2e-4,
            jpeg_quality: 80,
            gt_resolution_m: 0.05,
            gt_margin_m: 8.0,
            drift: DriftConfig::default(),
            ros1: false,
            foot_frames: true,
        }
    }
}

/// Summary of a recording.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RecordReport {
    /// Simulated seconds.
    pub seconds: f64,
    /// Camera frames written.
    pub camera_frames: usize,
    /// LiDAR scans written.
    pub lidar_scans: usize,
    /// Joint-state messages written.
    pub joint_states: usize,
    /// Joint-state samples dropped because a foot was out of the leg's reach (IK failed).
    pub joint_states_dropped: usize,
    /// File size, bytes.
    pub bytes: u64,
}

/// Standard normal from a hash (Box–Muller on two uniforms).
fn gauss(seed: u64) -> f64 {
    let a = (mix64(seed) >> 11) as f64 / (1u64 << 53) as f64;
    let b = (mix64(seed ^ 0xdead_beef) >> 11) as f64 / (1u64 << 53) as f64;
    (-2.0 * (a.max(1e-300)).ln()).sqrt() * (std::f64::consts::TAU * b).cos()
}

fn drift_at(cfg: &DriftConfig, seed: u64, t_s: f64) -> Isometry {
    let dir = (mix64(seed ^ 0xd21f7) >> 11) as f64 / (1u64 << 53) as f64 * std::f64::consts::TAU;
    let d = cfg.speed_m_per_s * t_s;
    Isometry::new(
        nalgebra::Vector3::new(d * dir.cos(), d * dir.sin(), cfg.z_m_per_s * t_s),
        nalgebra::Vector3::new(0.0, 0.0, cfg.yaw_rad_per_s * t_s),
    )
}

/// Round to a multiple of 2^-`bits` (exact in f32 for the ranges involved): the low mantissa
/// bits become zero, so zstd compresses the floats, at an error of at most 2^-(bits+1).
fn quantise(v: f32, bits: i32) -> f32 {
    let s = (bits as f32).exp2();
    if v.is_finite() {
        (v * s).round() / s
    } else {
        v
    }
}

/// Ground-truth range: 2⁻⁷ m steps (≤ 3.9 mm error, 2.3 mm RMS: two orders below the label and
/// network errors it scores, 0.1–0.3 m). At 2⁻⁸ the range images took 1.31 MB per recorded
/// second of meadow at zstd 6, at 2⁻⁷ 0.99 MB (2026-12-25): the margin that lets the recording
/// use the cheaper zstd 5 below and stay within 5 MB per recorded second.
const GT_RANGE_BITS: i32 = 7;
/// LiDAR coordinates: 2⁻⁷ m steps (≤ 3.9 mm error, 2.3 mm RMS: it adds 0.1 mm in quadrature to
/// the sensor's ≈ 2 cm noise; the RS-Bpearl itself reports ranges in 5 mm units). At 2⁻⁹ the
/// clouds were 25 % larger (2.86 against 2.28 MB per recorded second on meadow, zstd 6).
const LIDAR_BITS: i32 = 7;

/// Record `sim` for `cfg.seconds` into `out`. `progress` is called with the fraction done.
///
/// # Errors
/// Bad rates or durations, a gait whose feet leave the legs' reach, or failed writes.
pub fn record(
    sim: &Simulation,
    cfg: &RecordConfig,
    out: &Path,
    mut progress: impl FnMut(f64),
) -> anyhow::Result<RecordReport> {
    check_positive("seconds", cfg.seconds)?;
    check_positive("joint_rate_hz", cfg.joint_rate_hz)?;
    check_positive("tf_rate_hz", cfg.tf_rate_hz)?;
    check_positive("gt_resolution_m", cfg.gt_resolution_m)?;
    let scfg = sim.config();
    let seed = scfg.seed;
    let version = if cfg.ros1 {
        RosVersion::Ros1
    } else {
        RosVersion::Ros2
    };
    // zstd level 5 (greedy matching): 7 % smaller than the default 3 on meadow (4.97 against
    // 5.34 MB per recorded second). Level 6 (lazy) was 2 % smaller again at 2⁻⁸ m ground-truth
    // steps, but compression took 9.5 % of the recording's CPU time there against 6.5 % here
    // (perf samples), and a 20 s meadow recording 0.987× the wall time (2026-12-25, 4 pairs).
    let mut w = McapWriter::create(
        out,
        &WriterOptions {
            version,
            zstd_level: Some(5),
            ..Default::default()
        },
    )?;
    let odom = scfg.odom_frame.clone();
    let base = scfg.base_frame.clone();

    // Static transforms and the ground-truth support map, at t = 0.
    w.write(
        "/tf_static",
        sim.stamp(0.0),
        &TfMessage(sim.static_transforms(0.0)),
    )?;
    let mut lo = [f64::INFINITY; 2];
    let mut hi = [f64::NEG_INFINITY; 2];
    let mut t = 0.0;
    while t <= cfg.seconds + 1e-9 {
        let p = sim.odom_from_base(t).translation.vector;
        lo = [lo[0].min(p.x), lo[1].min(p.y)];
        hi = [hi[0].max(p.x), hi[1].max(p.y)];
        t += 0.25;
    }
    let [[wx0, wy0], [wx1, wy1]] = sim.world().bounds();
    let x0 = (lo[0] - cfg.gt_margin_m).max(wx0);
    let y0 = (lo[1] - cfg.gt_margin_m).max(wy0);
    let x1 = (hi[0] + cfg.gt_margin_m).min(wx1);
    let y1 = (hi[1] + cfg.gt_margin_m).min(wy1);
    let gt_map = sim
        .support_gridmap([x0, y0], [x1 - x0, y1 - y0], cfg.gt_resolution_m, 0.0)
        .context("ground-truth support map")?;
    w.write("/gt/support", sim.stamp(0.0), &gt_map)?;

    let cam_dt = 1.0 / scfg.camera.rate_hz;
    let lidar_dt = 1.0 / scfg.lidar.rate_hz;
    let joint_dt = 1.0 / cfg.joint_rate_hz;
    let tf_dt = 1.0 / cfg.tf_rate_hz;
    let n_cam = (cfg.seconds / cam_dt).floor() as usize + 1;
    let n_lidar = (cfg.seconds / lidar_dt).floor() as usize + 1;
    let n_joint = (cfg.seconds / joint_dt).floor() as usize + 1;
    let n_tf = (cfg.seconds / tf_dt).floor() as usize + 1;
    let mut report = RecordReport {
        seconds: cfg.seconds,
        camera_frames: 0,
        lidar_scans: 0,
        joint_states: 0,
        joint_states_dropped: 0,
        bytes: 0,
    };

    // Work in batches of camera periods: render frames and scans of a batch in parallel, then
    // write everything of the batch in time order, while the next batch renders.
    let batch_s = cam_dt * rayon::current_num_threads().max(1) as f64 * 2.0;
    let t_last = [
        (n_cam - 1) as f64 * cam_dt,
        (n_lidar - 1) as f64 * lidar_dt,
        (n_joint - 1) as f64 * joint_dt,
        (n_tf - 1) as f64 * tf_dt,
    ]
    .into_iter()
    .fold(0.0, f64::max);
    let (mut ij, mut it) = (0usize, 0usize);
    // Frames and scans of the batch ending at `batch_end` (those from `ic`, `il` on).
    let plan = |ic: usize, il: usize, batch_end: f64| -> (Vec<usize>, Vec<usize>) {
        (
            (ic..n_cam)
                .take_while(|&k| k as f64 * cam_dt < batch_end)
                .collect(),
            (il..n_lidar)
                .take_while(|&k| k as f64 * lidar_dt < batch_end)
                .collect(),
        )
    };
    let render = |cams: &[usize], scans: &[usize]| {
        let frames: Vec<_> = cams
            .par_iter()
            .map(|&k| {
                let t = k as f64 * cam_dt;
                let f = sim.render_camera(t);
                let jpeg = CompressedImageMsg::encode(&f.rgb, Some(cfg.jpeg_quality));
                (k, t, f, jpeg)
            })
            .collect();
        let clouds: Vec<_> = scans
            .par_iter()
            .map(|&k| (k, k as f64 * lidar_dt, sim.lidar_scan(k as f64 * lidar_dt)))
            .collect();
        (frames, clouds)
    };
    type Frame = (
        usize,
        f64,
        spf_sim::CameraFrame,
        std::result::Result<CompressedImageMsg, spf_io::error::FieldError>,
    );
    type Cloud = (usize, f64, spf_types::PointCloud);
    let mut write_batch =
        |frames: &[Frame], clouds: &[Cloud], batch_end: f64| -> anyhow::Result<()> {
            // Merge all events of the batch by time.
            enum Ev<'a> {
                Cam(&'a Frame),
                Lidar(&'a Cloud),
                Joint(usize),
                Tf,
            }
            let mut events: Vec<(f64, u8, Ev)> = Vec::new();
            events.extend(frames.iter().map(|f| (f.1, 2, Ev::Cam(f))));
            events.extend(clouds.iter().map(|c| (c.1, 3, Ev::Lidar(c))));
            while ij < n_joint && (ij as f64 * joint_dt) < batch_end {
                events.push((ij as f64 * joint_dt, 0, Ev::Joint(ij)));
                ij += 1;
            }
            while it < n_tf && (it as f64 * tf_dt) < batch_end {
                events.push((it as f64 * tf_dt, 1, Ev::Tf));
                it += 1;
            }
            events.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            for (t, _, ev) in events {
                let stamp = sim.stamp(t);
                match ev {
                    Ev::Joint(k) => {
                        let s = sim.robot_state(t);
                        let Some(q) = s.joint_positions else {
                            // The gait put a foot out of the leg's reach: no joint angles reproduce
                            // it, so this encoder sample is dropped (counted and reported) rather
                            // than written with angles whose FK disagrees with the truth.
                            report.joint_states_dropped += 1;
                            continue;
                        };
                        // Velocities as the robot's state estimator reports them: central differences
                        // of the true angles over ±1 ms (empty where a neighbour is out of reach).
                        let velocity = sim.joint_state(t).map(|j| j.velocity).unwrap_or_default();
                        let names: Vec<String> = spf_footholds::JOINT_NAMES
                            .iter()
                            .map(|n| n.to_string())
                            .collect();
                        let position = q
                            .iter()
                            .enumerate()
                            .map(|(j, v)| {
                                v + cfg.encoder_noise_rad
                                    * gauss(hash2(seed, k as i64, 0x10c0 + j as i64))
                            })
                            .collect();
                        w.write(
                            "/joint_states",
                            stamp,
                            &JointState {
                                stamp,
                                names,
                                position,
                                velocity,
                                effort: Vec::new(),
                            },
                        )?;
                        let contact = JointState {
                            stamp,
                            names: ["LF", "RF", "LH", "RH"]
                                .iter()
                                .map(|n| n.to_string())
                                .collect(),
                            position: s.contact.iter().map(|&c| c as u8 as f64).collect(),
                            velocity: Vec::new(),
                            effort: Vec::new(),
                        };
                        w.write("/gt/contact", stamp, &contact)?;
                        report.joint_states += 1;
                    }
                    Ev::Tf => {
                        let truth = sim.odom_from_base(t);
                        let published = drift_at(&cfg.drift, seed, t) * truth;
                        let tf = |child: &str, iso: Isometry| StampedTransform {
                            stamp,
                            parent_frame: odom.clone(),
                            child_frame: child.to_owned(),
                            parent_from_child: iso,
                        };
                        let mut transforms = vec![tf(&base, published)];
                        if cfg.foot_frames {
                            // robot_state_publisher-style foot frames: origin at the foot-sphere
                            // centre (what the leg FK gives), axes parallel to the base.
                            let feet = sim.robot_state(t).feet_base;
                            for (leg, p) in spf_footholds::Leg::ALL.iter().zip(feet) {
                                transforms.push(StampedTransform {
                                    stamp,
                                    parent_frame: base.clone(),
                                    child_frame: leg.foot_frame().to_owned(),
                                    parent_from_child: Isometry::translation(p[0], p[1], p[2]),
                                });
                            }
                        }
                        w.write("/tf", stamp, &TfMessage(transforms))?;
                        w.write(
                            "/gt/odom",
                            stamp,
                            &TfMessage(vec![tf(&format!("{base}_gt"), truth)]),
                        )?;
                    }
                    Ev::Cam((_, t, f, jpeg)) => {
                        let jpeg = jpeg
                            .clone()
                            .map_err(|e| anyhow::anyhow!("t = {t:.3} s: jpeg: {e}"))?;
                        w.write("/camera/image/compressed", stamp, &jpeg)?;
                        w.write("/camera/camera_info", stamp, &sim.camera_info(*t))?;
                        let mut range = f.gt_range_m.clone();
                        range
                            .data
                            .iter_mut()
                            .for_each(|r| *r = quantise(*r, GT_RANGE_BITS));
                        let to_io = |e: spf_io::error::FieldError| {
                            anyhow::anyhow!("t = {t:.3} s: gt image: {e}")
                        };
                        w.write(
                            "/gt/range",
                            stamp,
                            &ImageMsg::from_f32(&range).map_err(to_io)?,
                        )?;
                        w.write(
                            "/gt/class",
                            stamp,
                            &ImageMsg::from_u8(&f.gt_class).map_err(to_io)?,
                        )?;
                        report.camera_frames += 1;
                    }
                    Ev::Lidar((_, _, cloud)) => {
                        let mut cloud = cloud.clone();
                        cloud
                            .xyz
                            .iter_mut()
                            .flatten()
                            .for_each(|v| *v = quantise(*v, LIDAR_BITS));
                        for (_, ch) in &mut cloud.channels {
                            ch.iter_mut().for_each(|v| *v = quantise(*v, 0));
                        }
                        let msg = PointCloud2Msg::from_point_cloud(&cloud, &[])
                            .map_err(|e| anyhow::anyhow!("t = {t:.3} s: lidar: {e}"))?;
                        w.write("/lidar/points", stamp, &msg)?;
                        report.lidar_scans += 1;
                    }
                }
            }
            Ok(())
        };
    let mut batch_end = batch_s;
    let (cams, scans) = plan(0, 0, batch_end);
    let (mut ic, mut il) = (cams.len(), scans.len());
    let mut batch = render(&cams, &scans);
    loop {
        let next_end = batch_end + batch_s;
        let more = batch_end <= t_last;
        let (next_cams, next_scans) = plan(ic, il, next_end);
        let (written, next) = rayon::join(
            || write_batch(&batch.0, &batch.1, batch_end),
            || more.then(|| render(&next_cams, &next_scans)),
        );
        written?;
        progress((batch_end / cfg.seconds).min(1.0));
        let Some(next) = next else { break };
        ic += next_cams.len();
        il += next_scans.len();
        batch = next;
        batch_end = next_end;
    }
    w.finish()?;
    report.bytes = std::fs::metadata(out).map(|m| m.len()).unwrap_or(0);
    Ok(report)
}
