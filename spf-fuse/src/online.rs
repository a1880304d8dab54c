//! Online use: one synchronised camera frame in, the filtered cloud out.
//!
//! [`OnlineFilter::process`] runs the four stages of the deploy node on a [`SyncedFrame`]:
//! project (LiDAR cloud → sparse range image x_d, spf-project), network ([`SupportNet`]),
//! fuse ([`crate::fuse`], paper eq. 3) and back-project ([`crate::filtered_cloud`]), and times
//! each. The network plugs in through the [`SupportNet`] trait so that this crate does not
//! depend on the network crate; [`PassThrough`] and [`Oracle`] are the two built-in ones.

use std::collections::BTreeMap;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};
use spf_project::{
    Camera, PixelRays, ProjectionReport, RangeImageConfig, camera_from_info, range_image_from_cloud,
};
use spf_types::{CameraInfo, Image, ImageF32, ImageU8, Isometry, PointCloud, Stamp};

use crate::cloud::{CloudFrame, FilteredCloudReport, filtered_cloud};
use crate::error::{FuseError, Result};
use crate::fuse::{FuseConfig, FusedImage, NetOutput, fuse};

/// What a support network sees of one frame (all on the camera's image grid, H × W).
#[derive(Debug, Clone, Copy)]
pub struct NetInput<'a> {
    /// Image stamp.
    pub stamp: Stamp,
    /// RGB image, H × W × 3, u8.
    pub rgb: &'a ImageU8,
    /// Sparse LiDAR range image x_d, H × W × 1, metres along the pixel ray, 0 = no return.
    pub lidar_range_m: &'a ImageF32,
    /// The camera (for networks that need the intrinsics, e.g. to build ray or depth inputs).
    pub camera_info: &'a CameraInfo,
    /// Gravity (unit, down) in the camera optical frame at the image stamp, when known (for
    /// networks whose output is relative to the ground plane).
    pub down_camera: Option<[f64; 3]>,
}

/// A support-surface network: RGB + sparse LiDAR range → predicted support range and
/// P(support) per pixel (paper III-C). Implementations must return images of the input's size;
/// [`OnlineFilter::process`] checks it. Wrap their own errors with [`FuseError::net`].
pub trait SupportNet: Send {
    /// Predict one frame.
    fn infer(&mut self, input: &NetInput<'_>) -> Result<NetOutput>;
}

impl<N: SupportNet + ?Sized> SupportNet for Box<N> {
    fn infer(&mut self, input: &NetInput<'_>) -> Result<NetOutput> {
        (**self).infer(input)
    }
}

/// The identity network: every pixel rigid (P(support) = 0) with the raw range as prediction.
/// Through [`OnlineFilter`] the filtered cloud is then exactly the raw cloud (its finite points,
/// moved into the output frame): a check of the plumbing, and the `Raw` baseline.
#[derive(Debug, Clone, Copy, Default)]
pub struct PassThrough;

impl SupportNet for PassThrough {
    fn infer(&mut self, input: &NetInput<'_>) -> Result<NetOutput> {
        let x_d = input.lidar_range_m;
        Ok(NetOutput {
            range_m: x_d.clone(),
            support_probability: Image {
                data: vec![0.0; x_d.data.len()],
                ..x_d.clone()
            },
            range_std_m: None,
        })
    }
}

/// Ground truth of one frame for the [`Oracle`].
#[derive(Debug, Clone, PartialEq)]
pub struct OracleTruth {
    /// True range to the support surface or rigid obstacle along each pixel ray, m (NaN or 0 =
    /// none), H × W × 1 (spf-sim's `/gt/range`).
    pub range_m: ImageF32,
    /// True class per pixel: 0 rigid, 1 support, 255 none, H × W × 1 (spf-sim's `/gt/class`).
    pub class: ImageU8,
}

/// The sending side of an [`Oracle`]: give it each frame's truth before processing the frame.
#[derive(Debug, Clone)]
pub struct OracleFeed {
    tx: mpsc::Sender<(Stamp, OracleTruth)>,
}

impl OracleFeed {
    /// Queue the truth of the frame stamped `stamp`. Fails only when the oracle was dropped.
    ///
    /// # Errors
    /// [`FuseError::Net`] when the [`Oracle`] no longer exists.
    pub fn push(&self, stamp: Stamp, truth: OracleTruth) -> Result<()> {
        self.tx
            .send((stamp, truth))
            .map_err(|_| FuseError::net(stamp, "the oracle was dropped"))
    }
}

/// The perfect network: it predicts the true range and class of each frame, fed through its
/// [`OracleFeed`] (ground truth of a simulation). An upper bound on what a network can do, and
/// a test of the plumbing: with it, support pixels move onto the true support surface.
#[derive(Debug)]
pub struct Oracle {
    rx: mpsc::Receiver<(Stamp, OracleTruth)>,
    pending: BTreeMap<Stamp, OracleTruth>,
}

impl Oracle {
    /// An oracle and the feed to give it ground truth with.
    pub fn new() -> (Oracle, OracleFeed) {
        let (tx, rx) = mpsc::channel();
        (
            Oracle {
                rx,
                pending: BTreeMap::new(),
            },
            OracleFeed { tx },
        )
    }
}

impl SupportNet for Oracle {
    fn infer(&mut self, input: &NetInput<'_>) -> Result<NetOutput> {
        self.pending.extend(self.rx.try_iter());
        // Truth older than this frame will not be asked for again (frames come in order).
        let Some(truth) = self.pending.remove(&input.stamp) else {
            return Err(FuseError::net(
                input.stamp,
                format!(
                    "oracle: no ground truth for this stamp ({} frames queued)",
                    self.pending.len()
                ),
            ));
        };
        self.pending = self.pending.split_off(&input.stamp);
        let x_d = input.lidar_range_m;
        for (name, w, h, c) in [
            (
                "truth.range_m",
                truth.range_m.width,
                truth.range_m.height,
                truth.range_m.channels,
            ),
            (
                "truth.class",
                truth.class.width,
                truth.class.height,
                truth.class.channels,
            ),
        ] {
            if (w, h, c) != (x_d.width, x_d.height, 1) {
                return Err(FuseError::FrameMismatch {
                    name,
                    width: w,
                    height: h,
                    channels: c,
                    expected_width: x_d.width,
                    expected_height: x_d.height,
                    expected_channels: 1,
                });
            }
        }
        let like = |data| Image {
            data,
            ..x_d.clone()
        };
        Ok(NetOutput {
            // NaN (sky) → 0, no prediction.
            range_m: like(
                truth
                    .range_m
                    .data
                    .iter()
                    .map(|&r| if r.is_finite() { r } else { 0.0 })
                    .collect(),
            ),
            support_probability: like(
                truth
                    .class
                    .data
                    .iter()
                    .map(|&c| if c == 1 { 1.0 } else { 0.0 })
                    .collect(),
            ),
            range_std_m: None,
        })
    }
}

/// Settings of [`OnlineFilter`] (`[filter]` in `spf.toml` carries them).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OnlineConfig {
    /// LiDAR → range image projection (the network's input x_d).
    pub range_image: RangeImageConfig,
    /// Output fusion.
    pub fuse: FuseConfig,
}

/// One synchronised frame: an image with its camera, the LiDAR cloud nearest in time, and the
/// transforms that relate them.
#[derive(Debug, Clone, PartialEq)]
pub struct SyncedFrame {
    /// Image stamp (the outputs carry it).
    pub stamp: Stamp,
    /// RGB image, H × W × 3 (H × W of the camera model).
    pub rgb: ImageU8,
    /// The camera at the image stamp.
    pub camera_info: CameraInfo,
    /// The LiDAR cloud, in its own frame.
    pub cloud: PointCloud,
    /// Camera optical frame (at the image stamp) from the cloud's frame (at the cloud stamp):
    /// motion between the two stamps is compensated here.
    pub camera_from_cloud: Isometry,
    /// Output frame from the camera optical frame at the image stamp (identity: camera frame).
    pub output_from_camera: Isometry,
    /// Frame id of the output cloud (`camera_optical`, `base`, `odom`, …).
    pub output_frame_id: String,
    /// Gravity (unit, down) in the camera optical frame at the image stamp, when the
    /// odometry frame's attitude is known (passed to the network).
    pub down_camera: Option<[f64; 3]>,
}

/// Wall time of each stage of one frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StageLatency {
    /// LiDAR cloud → range image x_d.
    pub project: Duration,
    /// [`SupportNet::infer`].
    pub net: Duration,
    /// [`fuse`] (eq. 3) and the mask image.
    pub fuse: Duration,
    /// [`filtered_cloud`]: back-projection and pass-through of the raw points.
    pub back_project: Duration,
}

impl StageLatency {
    /// Sum of the stages.
    pub fn total(&self) -> Duration {
        self.project + self.net + self.fuse + self.back_project
    }
}

/// The result of one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct FilteredFrame {
    /// Image stamp.
    pub stamp: Stamp,
    /// The filtered cloud P̂ in the output frame, with channels `class`, `range_std`,
    /// `raw_range`, `in_fov` ([`filtered_cloud`]).
    pub cloud: PointCloud,
    /// The network's mask, mono8: 0 rigid, 1 support (P(support) > 0.5), 255 where the network
    /// gave no finite probability.
    pub mask: ImageU8,
    /// The fused range image ŷ, 32FC1, m along the pixel ray, 0 = no value.
    pub range_m: ImageF32,
    /// The fused image with its per-pixel class and raw range.
    pub fused: FusedImage,
    /// What happened to the LiDAR points in the projection.
    pub projection: ProjectionReport,
    /// What happened to the points in the back-projection.
    pub cloud_report: FilteredCloudReport,
    /// Per-stage wall time.
    pub latency: StageLatency,
}

/// The online filter of one camera: camera model and ray table built once, a network, and the
/// settings.
pub struct OnlineFilter {
    info: CameraInfo,
    camera: Camera,
    rays: PixelRays,
    config: OnlineConfig,
    net: Box<dyn SupportNet>,
}

impl std::fmt::Debug for OnlineFilter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OnlineFilter")
            .field("camera", &self.camera)
            .field("config", &self.config)
            .finish_non_exhaustive()
    }
}

fn check_finite(name: &'static str, iso: &Isometry) -> Result<()> {
    let t = iso.translation.vector;
    if t.iter()
        .chain(iso.rotation.coords.iter())
        .all(|v| v.is_finite())
    {
        Ok(())
    } else {
        Err(FuseError::NonFiniteTransform {
            name,
            translation: [t.x, t.y, t.z],
        })
    }
}

impl OnlineFilter {
    /// A filter for the camera `info` describes.
    ///
    /// # Errors
    /// [`FuseError::Project`] for an unusable camera, [`FuseError::InvalidConfig`] or
    /// [`FuseError::Project`] for bad settings.
    pub fn new(info: &CameraInfo, config: OnlineConfig, net: Box<dyn SupportNet>) -> Result<Self> {
        config.fuse.validate()?;
        config.range_image.validate()?;
        let camera = camera_from_info(info)?;
        let rays = PixelRays::new(&camera);
        Ok(OnlineFilter {
            info: info.clone(),
            camera,
            rays,
            config,
            net,
        })
    }

    /// The camera model.
    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// The settings.
    pub fn config(&self) -> &OnlineConfig {
        &self.config
    }

    /// Filter one frame: project → network → fuse → back-project.
    ///
    /// A frame whose camera info differs from the current one (other intrinsics or size)
    /// rebuilds the camera model and its ray table first (not timed).
    ///
    /// # Errors
    /// [`FuseError::FrameMismatch`] when the image or the network's outputs do not have the
    /// camera's size, [`FuseError::NonFiniteTransform`], [`FuseError::Net`] from the network,
    /// [`FuseError::Project`] for an unusable new camera info.
    pub fn process(&mut self, frame: &SyncedFrame) -> Result<FilteredFrame> {
        if !self.info.same_camera(&frame.camera_info) {
            self.camera = camera_from_info(&frame.camera_info)?;
            self.rays = PixelRays::new(&self.camera);
        }
        self.info = frame.camera_info.clone();
        let (w, h) = (self.camera.width(), self.camera.height());
        let rgb = &frame.rgb;
        if (rgb.width, rgb.height, rgb.channels) != (w, h, 3)
            || rgb.data.len() != w as usize * h as usize * 3
        {
            return Err(FuseError::FrameMismatch {
                name: "rgb",
                width: rgb.width,
                height: rgb.height,
                channels: rgb.channels,
                expected_width: w,
                expected_height: h,
                expected_channels: 3,
            });
        }
        check_finite("camera_from_cloud", &frame.camera_from_cloud)?;
        check_finite("output_from_camera", &frame.output_from_camera)?;
        let cam_frame = if rgb.frame_id.is_empty() {
            frame.camera_info.frame_id.clone()
        } else {
            rgb.frame_id.clone()
        };

        let t0 = Instant::now();
        let (mut x_d, projection) = range_image_from_cloud(
            &frame.cloud,
            &frame.camera_from_cloud,
            &self.camera,
            &self.config.range_image,
        )?;
        x_d.stamp = frame.stamp;
        x_d.frame_id = cam_frame.clone();
        let t1 = Instant::now();

        let out = self.net.infer(&NetInput {
            stamp: frame.stamp,
            rgb,
            lidar_range_m: &x_d,
            camera_info: &frame.camera_info,
            down_camera: frame.down_camera,
        })?;
        let t2 = Instant::now();
        let outputs = [
            ("net.range_m", Some(&out.range_m)),
            ("net.support_probability", Some(&out.support_probability)),
            ("net.range_std_m", out.range_std_m.as_ref()),
        ];
        for (name, img) in outputs {
            if let Some(img) = img
                && ((img.width, img.height, img.channels) != (w, h, 1)
                    || img.data.len() != w as usize * h as usize)
            {
                return Err(FuseError::FrameMismatch {
                    name,
                    width: img.width,
                    height: img.height,
                    channels: img.channels,
                    expected_width: w,
                    expected_height: h,
                    expected_channels: 1,
                });
            }
        }

        let t3 = Instant::now();
        let fused = fuse(&x_d, &out, &self.config.fuse)?;
        let mask = ImageU8 {
            stamp: frame.stamp,
            frame_id: cam_frame.clone(),
            width: w,
            height: h,
            channels: 1,
            data: out
                .support_probability
                .data
                .iter()
                .map(|&p| match p {
                    p if !p.is_finite() => 255,
                    p if p > 0.5 => 1,
                    _ => 0,
                })
                .collect(),
        };
        let t4 = Instant::now();

        let (mut cloud, cloud_report) = filtered_cloud(
            &fused,
            &self.camera,
            &self.rays,
            &frame.cloud,
            &frame.camera_from_cloud,
            &CloudFrame {
                frame_id: frame.output_frame_id.clone(),
                target_from_cam: frame.output_from_camera,
            },
            self.config.range_image.min_range_m,
        )?;
        cloud.stamp = frame.stamp;
        let t5 = Instant::now();
        Ok(FilteredFrame {
            stamp: frame.stamp,
            cloud,
            mask,
            range_m: fused.range_m.clone(),
            fused,
            projection,
            cloud_report,
            latency: StageLatency {
                project: t1 - t0,
                net: t2 - t1,
                fuse: t4 - t3,
                back_project: t5 - t4,
            },
        })
    }
}
