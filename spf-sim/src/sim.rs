//! The top-level simulation a recorder drives: robot state, camera frames, LiDAR scans, ground
//! truth height maps, static transforms.

use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};
use spf_types::{
    CameraInfo, GridMap, Isometry, JointState, Odometry, PointCloud, Stamp, StampedTransform,
};

use crate::camera::{CameraConfig, FisheyeCamera, base_from_camera_optical};
use crate::error::{Result, SimError, check_positive};
use crate::gait::{Gait, GaitConfig, RobotState};
use crate::lidar::{LidarConfig, LidarScan};
use crate::render::{CameraFrame, RenderJob};
use crate::rng::{hash2, mix64};
use crate::world::World;

/// Settings of a simulation (TOML-deserialisable; `Default`: the paper's sensor set-up as far
/// as it is published, see the field types).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimConfig {
    /// Seed of the sensor noise and per-step randomness (the world has its own seed).
    pub seed: u64,
    /// Stamp of simulation time 0 (any valid ROS time; sensors stamp `start + t`).
    pub start_stamp_ns: i64,
    /// Camera.
    pub camera: CameraConfig,
    /// LiDAR.
    pub lidar: LidarConfig,
    /// Trot.
    pub gait: GaitConfig,
    /// Frame id of the world.
    pub odom_frame: String,
    /// Frame id of the base.
    pub base_frame: String,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            seed: 0,
            // 2023-11-14T22:13:20Z: a plausible recording date (ROS time 0 means "unset").
            start_stamp_ns: 1_700_000_000_000_000_000,
            camera: CameraConfig::default(),
            lidar: LidarConfig::default(),
            gait: GaitConfig::default(),
            odom_frame: "odom".into(),
            base_frame: "base".into(),
        }
    }
}

/// A world with a robot and its sensors. Every query is a pure function of `t_s` (seconds since
/// the start) and the seeds, so frames can be produced in any order or in parallel.
#[derive(Debug, Clone)]
pub struct Simulation {
    world: World,
    cfg: SimConfig,
    camera: FisheyeCamera,
    rays: Vec<[f32; 3]>,
    gait: Gait,
    base_from_camera: Isometry,
    base_from_lidar: Isometry,
}

impl Simulation {
    /// Set up the robot and sensors in `world`.
    ///
    /// # Errors
    /// [`SimError::InvalidParameter`] for an invalid camera, LiDAR or gait setting.
    pub fn new(world: World, cfg: SimConfig) -> Result<Self> {
        cfg.camera.validate()?;
        cfg.lidar.validate()?;
        cfg.gait.validate()?;
        let camera = FisheyeCamera::from_config(&cfg.camera);
        let rays = camera.pixel_rays();
        let gait = Gait::new(cfg.gait.clone(), mix64(cfg.seed ^ 0x9a17));
        let base_from_camera =
            base_from_camera_optical(cfg.camera.position_base_m, cfg.camera.tilt_down_deg);
        let base_from_lidar = cfg.lidar.base_from_lidar();
        Ok(Simulation {
            world,
            cfg,
            camera,
            rays,
            gait,
            base_from_camera,
            base_from_lidar,
        })
    }

    /// The world.
    pub fn world(&self) -> &World {
        &self.world
    }

    /// The settings.
    pub fn config(&self) -> &SimConfig {
        &self.cfg
    }

    /// The camera model.
    pub fn camera(&self) -> &FisheyeCamera {
        &self.camera
    }

    /// Stamp of simulation time `t_s`.
    pub fn stamp(&self, t_s: f64) -> Stamp {
        Stamp(self.cfg.start_stamp_ns + (t_s * 1e9).round() as i64)
    }

    /// Robot state at `t_s` (base pose and twist, feet, contacts, joint angles).
    pub fn robot_state(&self, t_s: f64) -> RobotState {
        self.gait.state(&self.world, t_s)
    }

    /// `sensor_msgs/JointState` at `t_s`: the 12 leg joints (`spf_footholds::JOINT_NAMES`
    /// order) from the analytic IK, velocities by central differences over ±1 ms; `None` when a
    /// foot is out of reach at `t_s` or `t_s ± 1 ms`.
    pub fn joint_state(&self, t_s: f64) -> Option<JointState> {
        let h = 1e-3;
        let q = self.robot_state(t_s).joint_positions?;
        let (qa, qb) = (
            self.robot_state(t_s - h).joint_positions?,
            self.robot_state(t_s + h).joint_positions?,
        );
        Some(JointState {
            stamp: self.stamp(t_s),
            names: spf_footholds::JOINT_NAMES
                .iter()
                .map(|n| (*n).to_owned())
                .collect(),
            position: q.to_vec(),
            velocity: (0..12).map(|k| (qb[k] - qa[k]) / (2.0 * h)).collect(),
            effort: Vec::new(),
        })
    }

    /// `nav_msgs/Odometry` at `t_s`: the true base pose in `odom` and its twist in `base`
    /// (zero covariances: ground truth).
    pub fn odometry(&self, t_s: f64) -> Odometry {
        let st = self.robot_state(t_s);
        Odometry {
            stamp: self.stamp(t_s),
            frame_id: self.cfg.odom_frame.clone(),
            child_frame_id: self.cfg.base_frame.clone(),
            pose: st.odom_from_base,
            pose_covariance: [0.0; 36],
            linear_velocity: st.linear_velocity_base,
            angular_velocity: st.angular_velocity_base,
            twist_covariance: [0.0; 36],
        }
    }

    /// `odom_from_base` at `t_s`.
    pub fn odom_from_base(&self, t_s: f64) -> Isometry {
        self.gait.odom_from_base(&self.world, t_s)
    }

    /// Static `base_from_camera_optical`.
    pub fn base_from_camera_optical(&self) -> Isometry {
        self.base_from_camera
    }

    /// Static `base_from_lidar`.
    pub fn base_from_lidar(&self) -> Isometry {
        self.base_from_lidar
    }

    /// The static transforms (`base → camera_optical`, `base → lidar`) stamped at `t_s`.
    pub fn static_transforms(&self, t_s: f64) -> Vec<StampedTransform> {
        let stamp = self.stamp(t_s);
        vec![
            StampedTransform {
                stamp,
                parent_frame: self.cfg.base_frame.clone(),
                child_frame: self.cfg.camera.frame_id.clone(),
                parent_from_child: self.base_from_camera,
            },
            StampedTransform {
                stamp,
                parent_frame: self.cfg.base_frame.clone(),
                child_frame: self.cfg.lidar.frame_id.clone(),
                parent_from_child: self.base_from_lidar,
            },
        ]
    }

    /// `CameraInfo` of the camera (stamp of `t_s`).
    pub fn camera_info(&self, t_s: f64) -> CameraInfo {
        self.camera
            .camera_info(&self.cfg.camera.frame_id, self.stamp(t_s))
    }

    /// Render the camera at `t_s`: image, true range and true class (see [`CameraFrame`]).
    pub fn render_camera(&self, t_s: f64) -> CameraFrame {
        let odom_from_camera = self.odom_from_base(t_s) * self.base_from_camera;
        RenderJob {
            world: &self.world,
            cfg: &self.cfg.camera,
            camera: &self.camera,
            rays: &self.rays,
            odom_from_camera,
            seed: hash2(self.cfg.seed, (t_s * 1e9).round() as i64, 0xca3e),
            t_s,
            stamp: self.stamp(t_s),
        }
        .render()
    }

    /// The LiDAR scan at `t_s` (organised, lidar frame, `intensity`; NaN for no return).
    pub fn lidar_scan(&self, t_s: f64) -> PointCloud {
        self.lidar_scan_with_truth(t_s).cloud
    }

    /// The LiDAR scan at `t_s` with what each point hit and its noise-free range.
    pub fn lidar_scan_with_truth(&self, t_s: f64) -> LidarScan {
        let odom_from_lidar = self.odom_from_base(t_s) * self.base_from_lidar;
        let seed = hash2(self.cfg.seed, (t_s * 1e9).round() as i64, 0x11de);
        crate::lidar::scan(
            &self.world,
            &self.cfg.lidar,
            &odom_from_lidar,
            seed,
            self.stamp(t_s),
        )
    }

    /// True height map of a region in `odom`: layers `elevation` (support surface at the cell
    /// centre), `rigid` (top of the rigid obstacles, NaN where none) and `vegetation_height`
    /// (canopy height above the support surface). Cells follow [`GridMap`]'s layout.
    ///
    /// # Errors
    /// [`SimError::BadRegion`] when the region is empty or leaves the world, and
    /// [`SimError::InvalidParameter`] for a non-positive resolution.
    pub fn support_gridmap(
        &self,
        origin_xy_m: [f64; 2],
        size_m: [f64; 2],
        resolution_m: f64,
        t_s: f64,
    ) -> Result<GridMap> {
        check_positive("resolution_m", resolution_m)?;
        let [[x0, y0], [x1, y1]] = self.world.bounds();
        let (ex, ey) = (origin_xy_m[0] + size_m[0], origin_xy_m[1] + size_m[1]);
        if !(size_m[0] > 0.0 && size_m[1] > 0.0)
            || origin_xy_m[0] < x0
            || origin_xy_m[1] < y0
            || ex > x1 + 1e-9
            || ey > y1 + 1e-9
        {
            return Err(SimError::BadRegion {
                x0: origin_xy_m[0],
                x1: ex,
                y0: origin_xy_m[1],
                y1: ey,
            });
        }
        let cols = (size_m[0] / resolution_m).round().max(1.0) as usize;
        let rows = (size_m[1] / resolution_m).round().max(1.0) as usize;
        let mut map = GridMap::new(
            self.cfg.odom_frame.clone(),
            resolution_m,
            origin_xy_m,
            rows,
            cols,
        );
        map.stamp = self.stamp(t_s);
        let centres: Vec<[f64; 2]> = (0..rows * cols)
            .map(|k| map.cell_center(k / cols, k % cols))
            .collect();
        let elev: Vec<f32> = centres
            .iter()
            .map(|c| self.world.support_height(c[0], c[1]) as f32)
            .collect();
        let rigid: Vec<f32> = centres
            .iter()
            .map(|c| {
                self.world
                    .rigid_top(c[0], c[1])
                    .map_or(f32::NAN, |z| z as f32)
            })
            .collect();
        let veg: Vec<f32> = centres
            .iter()
            .map(|c| self.world.vegetation_at(c[0], c[1]).height_m as f32)
            .collect();
        map.add_layer("elevation").copy_from_slice(&elev);
        map.add_layer("rigid").copy_from_slice(&rigid);
        map.add_layer("vegetation_height").copy_from_slice(&veg);
        Ok(map)
    }

    /// Project a cloud in the lidar frame taken at `t_s` into the camera at `t_s`: for each
    /// point in front of the camera (optical z > `min_z_m`) that lands in the image, the pixel
    /// (col, row) (truncated image coordinates + ½, i.e. the nearest pixel centre) and its range
    /// from the camera centre, metres.
    pub fn project_cloud(
        &self,
        cloud: &PointCloud,
        t_s: f64,
        min_z_m: f64,
    ) -> Vec<(u32, u32, f64)> {
        let cam_from_lidar = self.base_from_camera.inverse() * self.base_from_lidar;
        let _ = t_s; // camera and lidar are sampled at the same instant: the relative pose is static
        let mut out = Vec::new();
        for p in &cloud.xyz {
            if !p.iter().all(|v| v.is_finite()) {
                continue;
            }
            let q = cam_from_lidar * Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
            if q.z <= min_z_m {
                continue;
            }
            if let Some([u, v]) = self.camera.project(&Vector3::new(q.x, q.y, q.z)) {
                let (c, r) = ((u + 0.5).floor(), (v + 0.5).floor());
                if c >= 0.0
                    && r >= 0.0
                    && c < f64::from(self.camera.width)
                    && r < f64::from(self.camera.height)
                {
                    out.push((c as u32, r as u32, q.coords.norm()));
                }
            }
        }
        out
    }

    /// Raw-LiDAR error against the true support surface, measured like the paper's Table I:
    /// LiDAR points projected into the camera (optical z > 1 m), compared with the true range of
    /// their pixel where that pixel sees the support surface within `max_range_m` (5 m in the
    /// paper). Returns (RMSE m, mean relative error, number of points).
    pub fn raw_lidar_support_error(
        &self,
        frame: &CameraFrame,
        cloud: &PointCloud,
        t_s: f64,
        max_range_m: f64,
    ) -> (f64, f64, usize) {
        let w = frame.gt_range_m.width;
        let (mut se, mut rel, mut n) = (0.0, 0.0, 0usize);
        for (c, r, range) in self.project_cloud(cloud, t_s, 1.0) {
            let i = (r * w + c) as usize;
            let gt = f64::from(frame.gt_range_m.data[i]);
            if frame.gt_class.data[i] == 1 && gt.is_finite() && gt < max_range_m {
                se += (range - gt) * (range - gt);
                rel += (range - gt).abs() / gt;
                n += 1;
            }
        }
        if n == 0 {
            (f64::NAN, f64::NAN, 0)
        } else {
            ((se / n as f64).sqrt(), rel / n as f64, n)
        }
    }
}
