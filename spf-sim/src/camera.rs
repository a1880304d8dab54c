//! The fisheye camera: ROS `equidistant` (Kannala–Brandt, OpenCV `cv2.fisheye`) model, its
//! mount on the base and its `CameraInfo`.
//!
//! Model (OpenCV fisheye): for a point (x, y, z) in `camera_optical` (x right, y down, z
//! forward), `θ = atan2(√(x²+y²), z)`, `θ_d = θ (1 + k1 θ² + k2 θ⁴ + k3 θ⁶ + k4 θ⁸)`,
//! `u = fx · θ_d · x/r + cx`, `v = fy · θ_d · y/r + cy`. Pixel (col, row) is the image point
//! (u, v) = (col, row): integer coordinates are pixel centres (ROS/OpenCV convention).

use nalgebra::{Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use spf_types::{CameraInfo, DistortionModel, Isometry, Stamp};

use crate::error::{Result, check_positive, check_range};

/// Camera intrinsics, mount and image formation settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraConfig {
    /// Image width, px.
    pub width: u32,
    /// Image height, px.
    pub height: u32,
    /// Focal lengths and principal point (fx, fy, cx, cy), px at full size (scaled with the size).
    pub fx_fy_cx_cy: [f64; 4],
    /// Size the intrinsics refer to (width, height), px; `fx_fy_cx_cy` is scaled to `width × height`.
    pub calibrated_size: [u32; 2],
    /// Kannala–Brandt coefficients k1..k4.
    pub k: [f64; 4],
    /// Frame rate, Hz.
    pub rate_hz: f64,
    /// Camera centre in the base frame, metres.
    pub position_base_m: [f64; 3],
    /// Downward tilt of the optical axis from the base's forward axis, degrees.
    pub tilt_down_deg: f64,
    /// Optical frame id.
    pub frame_id: String,
    /// Exposure (scales the radiance before tone mapping).
    pub exposure: f64,
    /// Relative frame-to-frame exposure variation (auto-exposure hunting), 0..1.
    pub exposure_variation: f64,
    /// Read noise, standard deviation in 8-bit digital numbers.
    pub read_noise_dn: f64,
    /// Shot noise: standard deviation at full scale, in 8-bit digital numbers.
    pub shot_noise_dn: f64,
    /// Vignetting: relative brightness loss at the image corners, 0..1.
    pub vignetting: f64,
    /// Longest range rendered; farther rays see the sky, metres.
    pub max_range_m: f64,
    /// Vegetation closer than this is ignored (pushed aside by the robot's body and legs), metres.
    pub vegetation_near_clip_m: f64,
    /// Up to this range grass blades are intersected one by one; beyond, their exponential free
    /// path is drawn (same mean extinction), metres.
    pub blade_range_m: f64,
    /// Longest integration step of the grass free path beyond `blade_range_m`, metres (the
    /// canopy fields, whose features are metres wide, are frozen over a step; the camera sees
    /// them at ≥ 1.5 m through pixels ≥ 4 mm wide at 720×540 (1.5 m / fx, fx ≈ 350 px), so a
    /// coarser step than the LiDAR's 0.1 m suffices). 0.5 m against the former fixed 0.25 m:
    /// camera frames 3 % faster (`examples/frame_cost`, meadow).
    pub free_path_step_m: f64,
}

impl Default for CameraConfig {
    fn default() -> Self {
        CameraConfig {
            width: 720,
            height: 540,
            // Alphasense cam4 of the paper's ANYmal (docs/reference-notes.md §0).
            fx_fy_cx_cy: [349.9205, 349.8220, 344.3032, 258.4498],
            calibrated_size: [720, 540],
            // A mild barrel term typical of ~120° fisheye lenses; spf's own choice (the paper's
            // calibration declares the equidistant model without publishing its coefficients).
            k: [-0.013, 0.0021, -0.0009, 0.0001],
            rate_hz: 10.0,
            // Front of an ANYmal C-sized base, above the front hips.
            position_base_m: [0.42, 0.0, 0.2],
            tilt_down_deg: 20.0,
            frame_id: "camera_optical".into(),
            exposure: 1.0,
            exposure_variation: 0.12,
            read_noise_dn: 1.5,
            shot_noise_dn: 3.0,
            vignetting: 0.35,
            max_range_m: 150.0,
            vegetation_near_clip_m: 0.4,
            blade_range_m: 1.5,
            free_path_step_m: 0.5,
        }
    }
}

impl CameraConfig {
    /// Check the settings.
    ///
    /// # Errors
    /// [`crate::SimError::InvalidParameter`] naming the first bad field.
    pub fn validate(&self) -> Result<()> {
        check_range(
            "camera.width",
            f64::from(self.width),
            2.0,
            8192.0,
            "2..8192 px",
        )?;
        check_range(
            "camera.height",
            f64::from(self.height),
            2.0,
            8192.0,
            "2..8192 px",
        )?;
        check_positive("camera.fx", self.fx_fy_cx_cy[0])?;
        check_positive("camera.fy", self.fx_fy_cx_cy[1])?;
        check_positive(
            "camera.calibrated_size",
            f64::from(self.calibrated_size[0].min(self.calibrated_size[1])),
        )?;
        check_positive("camera.rate_hz", self.rate_hz)?;
        check_range(
            "camera.tilt_down_deg",
            self.tilt_down_deg,
            -90.0,
            90.0,
            "-90..90°",
        )?;
        check_positive("camera.exposure", self.exposure)?;
        check_range(
            "camera.exposure_variation",
            self.exposure_variation,
            0.0,
            1.0,
            "0..1",
        )?;
        check_range(
            "camera.read_noise_dn",
            self.read_noise_dn,
            0.0,
            100.0,
            "0..100",
        )?;
        check_range(
            "camera.shot_noise_dn",
            self.shot_noise_dn,
            0.0,
            100.0,
            "0..100",
        )?;
        check_range("camera.vignetting", self.vignetting, 0.0, 1.0, "0..1")?;
        check_positive("camera.max_range_m", self.max_range_m)?;
        check_range(
            "camera.vegetation_near_clip_m",
            self.vegetation_near_clip_m,
            0.0,
            5.0,
            "0..5 m",
        )?;
        check_range(
            "camera.blade_range_m",
            self.blade_range_m,
            0.0,
            1000.0,
            "0..1000 m",
        )?;
        check_range(
            "camera.free_path_step_m",
            self.free_path_step_m,
            1e-3,
            10.0,
            "0.001..10 m",
        )?;
        // θ_d must grow with θ over the field of view for the model to be invertible.
        let cam = FisheyeCamera::from_config(self);
        let r_max = (f64::from(self.width).hypot(f64::from(self.height))) / cam.fx.min(cam.fy);
        let mut prev = 0.0;
        for k in 1..=400 {
            let th = k as f64 / 400.0 * std::f64::consts::PI;
            let td = cam.distort(th);
            if td <= prev {
                if prev < r_max {
                    return Err(crate::SimError::InvalidParameter {
                        name: "camera.k",
                        value: self.k[0],
                        expected: "coefficients with θ_d(θ) increasing over the image",
                    });
                }
                break;
            }
            prev = td;
        }
        Ok(())
    }
}

/// A Kannala–Brandt fisheye camera.
#[derive(Debug, Clone, PartialEq)]
pub struct FisheyeCamera {
    /// Image width, px.
    pub width: u32,
    /// Image height, px.
    pub height: u32,
    /// Focal length x, px.
    pub fx: f64,
    /// Focal length y, px.
    pub fy: f64,
    /// Principal point x, px.
    pub cx: f64,
    /// Principal point y, px.
    pub cy: f64,
    /// k1..k4.
    pub k: [f64; 4],
}

impl FisheyeCamera {
    /// The camera of a config (intrinsics scaled to the configured size).
    pub fn from_config(c: &CameraConfig) -> Self {
        let sx = f64::from(c.width) / f64::from(c.calibrated_size[0]);
        let sy = f64::from(c.height) / f64::from(c.calibrated_size[1]);
        let [fx, fy, cx, cy] = c.fx_fy_cx_cy;
        // Pixel centres at integer coordinates: a centre maps as (u + ½)·s − ½.
        FisheyeCamera {
            width: c.width,
            height: c.height,
            fx: fx * sx,
            fy: fy * sy,
            cx: (cx + 0.5) * sx - 0.5,
            cy: (cy + 0.5) * sy - 0.5,
            k: c.k,
        }
    }

    /// `θ_d(θ)`.
    #[inline]
    pub fn distort(&self, theta: f64) -> f64 {
        let t2 = theta * theta;
        theta * (1.0 + t2 * (self.k[0] + t2 * (self.k[1] + t2 * (self.k[2] + t2 * self.k[3]))))
    }

    /// Project a point in `camera_optical` to the image point (u, v), px (it may lie outside
    /// the image); `None` for points more than 90° + 0.3 rad off the optical axis, where the
    /// polynomial is no longer a valid lens model.
    pub fn project(&self, p: &Vector3<f64>) -> Option<[f64; 2]> {
        let r = p.x.hypot(p.y);
        let theta = r.atan2(p.z);
        if theta > 0.5 * std::f64::consts::PI + 0.3 {
            return None;
        }
        let td = self.distort(theta);
        let s = if r > 1e-12 {
            td / r
        } else {
            1.0 / p.z.max(1e-12)
        };
        Some([self.fx * p.x * s + self.cx, self.fy * p.y * s + self.cy])
    }

    /// Unit ray in `camera_optical` through the image point (u, v), px (Newton on θ_d).
    pub fn unproject(&self, u: f64, v: f64) -> Vector3<f64> {
        let mx = (u - self.cx) / self.fx;
        let my = (v - self.cy) / self.fy;
        let td = mx.hypot(my);
        if td < 1e-12 {
            return Vector3::new(0.0, 0.0, 1.0);
        }
        let mut th = td;
        for _ in 0..20 {
            let t2 = th * th;
            let f = self.distort(th) - td;
            let df = 1.0
                + t2 * (3.0 * self.k[0]
                    + t2 * (5.0 * self.k[1] + t2 * (7.0 * self.k[2] + t2 * 9.0 * self.k[3])));
            let step = f / df;
            th -= step;
            if step.abs() < 1e-14 {
                break;
            }
        }
        let (s, c) = th.sin_cos();
        Vector3::new(s * mx / td, s * my / td, c)
    }

    /// Rays of all pixels, row-major, in `camera_optical` (f32 to halve the table).
    pub fn pixel_rays(&self) -> Vec<[f32; 3]> {
        let mut out = Vec::with_capacity(self.width as usize * self.height as usize);
        for row in 0..self.height {
            for col in 0..self.width {
                let d = self.unproject(f64::from(col), f64::from(row));
                out.push([d.x as f32, d.y as f32, d.z as f32]);
            }
        }
        out
    }

    /// The ROS `CameraInfo` (distortion `equidistant`, D = k1..k4, P = K with zero translation).
    pub fn camera_info(&self, frame_id: &str, stamp: Stamp) -> CameraInfo {
        CameraInfo {
            stamp,
            frame_id: frame_id.to_owned(),
            width: self.width,
            height: self.height,
            distortion_model: DistortionModel::Equidistant,
            d: self.k.to_vec(),
            k: [self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0],
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: [
                self.fx, 0.0, self.cx, 0.0, 0.0, self.fy, self.cy, 0.0, 0.0, 0.0, 1.0, 0.0,
            ],
            binning_x: 0,
            binning_y: 0,
            roi: [0, 0, 0, 0],
            roi_do_rectify: false,
        }
    }
}

/// `base_from_camera_optical` for a camera at `position_base_m`, looking forward (+x of base)
/// and tilted down by `tilt_down_deg`: optical z forward-down, x right (−y of base), y down.
pub fn base_from_camera_optical(position_base_m: [f64; 3], tilt_down_deg: f64) -> Isometry {
    // Level optical frame in base: columns are the optical axes (x = −y_b, y = −z_b, z = x_b).
    let level = Rotation3::from_matrix_unchecked(nalgebra::Matrix3::new(
        0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0,
    ));
    // Tilt down = rotation about the base's y axis by +tilt (x forward turns towards −z).
    let tilt = Rotation3::from_axis_angle(&Vector3::y_axis(), tilt_down_deg.to_radians());
    let r = tilt * level;
    Isometry::from_parts(
        Translation3::new(position_base_m[0], position_base_m[1], position_base_m[2]),
        UnitQuaternion::from_rotation_matrix(&r),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn project_inverts_unproject_over_the_image() {
        let cam = FisheyeCamera::from_config(&CameraConfig::default());
        for (u, v) in [
            (0.0, 0.0),
            (719.0, 539.0),
            (344.3, 258.4),
            (100.0, 400.0),
            (700.0, 10.0),
        ] {
            let d = cam.unproject(u, v);
            assert!((d.norm() - 1.0).abs() < 1e-12);
            let [pu, pv] = cam.project(&(d * 3.7)).unwrap();
            assert!(
                (pu - u).abs() < 1e-9 && (pv - v).abs() < 1e-9,
                "({u}, {v}) → ({pu}, {pv})"
            );
        }
    }

    #[test]
    fn projection_matches_opencv_fisheye_formula() {
        // cv2.fisheye.projectPoints reference, computed by hand from its documented model for
        // the point (0.3, −0.2, 1.0) with fx = fy = 300, cx = 320, cy = 240, k = (0.1, 0.01, 0, 0):
        // r = 0.3605551, θ = atan(r) = 0.3460469, θ_d = θ(1 + 0.1θ² + 0.01θ⁴) = 0.3502404,
        // u = 300·θ_d·0.3/r + 320 = 407.42529, v = 300·θ_d·(−0.2)/r + 240 = 181.71647.
        let cam = FisheyeCamera {
            width: 640,
            height: 480,
            fx: 300.0,
            fy: 300.0,
            cx: 320.0,
            cy: 240.0,
            k: [0.1, 0.01, 0.0, 0.0],
        };
        let [u, v] = cam.project(&Vector3::new(0.3, -0.2, 1.0)).unwrap();
        assert!(
            (u - 407.42529).abs() < 1e-4 && (v - 181.71647).abs() < 1e-4,
            "{u} {v}"
        );
    }

    #[test]
    fn mount_looks_forward_and_down() {
        let t = base_from_camera_optical([0.4, 0.0, 0.2], 20.0);
        let z_opt = t.rotation * Vector3::z();
        assert!(
            z_opt.x > 0.9 && z_opt.z < -0.3 && z_opt.z > -0.35,
            "{z_opt}"
        );
        let x_opt = t.rotation * Vector3::x();
        assert!((x_opt - Vector3::new(0.0, -1.0, 0.0)).norm() < 1e-12);
        let info = FisheyeCamera::from_config(&CameraConfig::default())
            .camera_info("camera_optical", Stamp(0));
        assert_eq!(info.distortion_model.ros_name(), "equidistant");
        assert_eq!(info.d.len(), 4);
    }
}
