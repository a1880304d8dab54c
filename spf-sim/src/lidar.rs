//! The dome LiDAR (Robosense RS-Bpearl-like): 32 beams over a 90° hemisphere, 360° azimuth,
//! organised cloud, range noise, and returns inside vegetation drawn from the exponential free
//! path of [`crate::world::Vegetation::free_path_hit`].
//!
//! Lidar frame: z along the dome axis; beam elevation `e` is measured from the x–y plane
//! towards +z, azimuth `a` from +x towards +y; the direction is
//! `(cos e cos a, cos e sin a, sin e)`. Row `b` of the cloud is beam `b` (elevation ascending),
//! column `c` is azimuth `2π c / columns`.

use nalgebra::{Translation3, UnitQuaternion, Vector3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use spf_types::{Isometry, PointCloud, Stamp};

use crate::error::{Result, check_positive, check_range};
use crate::hit::HitClass;
use crate::rng::{Rng, hash2};
use crate::world::World;

/// LiDAR settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LidarConfig {
    /// Number of beams (rows).
    pub beams: u32,
    /// Lowest and highest beam elevation above the lidar x–y plane, degrees.
    pub elevation_deg: [f64; 2],
    /// Firings per revolution (columns).
    pub columns: u32,
    /// Scan rate, Hz.
    pub rate_hz: f64,
    /// Range noise, standard deviation, metres (approximately normal: the Irwin–Hall sum of
    /// four uniforms, which ends at ±3.46 σ; a Box–Muller draw's logarithm and cosine were 6 %
    /// of a scan's instructions).
    pub range_noise_m: f64,
    /// Shortest range reported, metres.
    pub min_range_m: f64,
    /// Longest range reported, metres.
    pub max_range_m: f64,
    /// Lidar origin in the base frame, metres.
    pub position_base_m: [f64; 3],
    /// Pitch of the dome axis below the base's forward axis, degrees.
    pub axis_pitch_down_deg: f64,
    /// Frame id.
    pub frame_id: String,
    /// Longest integration step of the vegetation free path, metres.
    pub free_path_step_m: f64,
    /// Vegetation closer than this is ignored (pushed aside by the robot's body), metres.
    pub vegetation_near_clip_m: f64,
    /// Full divergence angle of a beam, milliradians: in vegetation the first blade within the
    /// beam's widening footprint returns it ([`crate::world::Vegetation::free_path_hit`]'s
    /// beam radius, half this angle), so returns come from higher in the canopy the farther
    /// it is. 0 is an ideal ray.
    ///
    /// The default, 3 mrad (a typical spinning-LiDAR beam), calibrated against the paper's raw
    /// LiDAR errors (targets.md; Table I, Raw Pointcloud): on the standard preset's first test
    /// worlds (seed 200, 30 s) `spf labels`' raw LiDAR RMSE goes from 0.443 to 0.515 m on
    /// meadow (paper, Grassland: 0.503), 0.618 to 0.702 on hillside (paper 0.710), 0.337 to
    /// 0.369 on forest (paper 0.656: this forest's undergrowth stays sparser) and 0.121 to
    /// 0.146 on the urban lawn (2026-12-24).
    pub beam_divergence_mrad: f64,
}

impl Default for LidarConfig {
    fn default() -> Self {
        LidarConfig {
            // RS-Bpearl data sheet: 32 beams, 90° × 360° field of view, 0.2° azimuth step at
            // 10 Hz (1800 columns), ±3 cm accuracy (σ ≈ 2 cm), 0.1 m blind zone, 100 m range.
            beams: 32,
            elevation_deg: [0.0, 89.5],
            columns: 1800,
            rate_hz: 10.0,
            range_noise_m: 0.02,
            min_range_m: 0.1,
            max_range_m: 100.0,
            // Front face of an ANYmal C-sized base, dome looking forward and down.
            position_base_m: [0.47, 0.0, 0.03],
            axis_pitch_down_deg: 30.0,
            frame_id: "lidar".into(),
            free_path_step_m: 0.1,
            vegetation_near_clip_m: 0.3,
            beam_divergence_mrad: 3.0,
        }
    }
}

impl LidarConfig {
    /// Check the settings.
    ///
    /// # Errors
    /// [`crate::SimError::InvalidParameter`] naming the first bad field.
    pub fn validate(&self) -> Result<()> {
        check_range("lidar.beams", f64::from(self.beams), 1.0, 512.0, "1..512")?;
        check_range(
            "lidar.columns",
            f64::from(self.columns),
            1.0,
            16384.0,
            "1..16384",
        )?;
        check_range(
            "lidar.elevation_deg",
            self.elevation_deg[0],
            -90.0,
            90.0,
            "-90..90°",
        )?;
        check_range(
            "lidar.elevation_deg",
            self.elevation_deg[1],
            self.elevation_deg[0],
            90.0,
            "ordered, ..90°",
        )?;
        check_positive("lidar.rate_hz", self.rate_hz)?;
        check_range(
            "lidar.beam_divergence_mrad",
            self.beam_divergence_mrad,
            0.0,
            100.0,
            "0..100 mrad",
        )?;
        check_range(
            "lidar.range_noise_m",
            self.range_noise_m,
            0.0,
            1.0,
            "0..1 m",
        )?;
        check_range("lidar.min_range_m", self.min_range_m, 0.0, 10.0, "0..10 m")?;
        check_range(
            "lidar.max_range_m",
            self.max_range_m,
            self.min_range_m,
            1000.0,
            "min_range_m..1000 m",
        )?;
        check_range(
            "lidar.axis_pitch_down_deg",
            self.axis_pitch_down_deg,
            -90.0,
            90.0,
            "-90..90°",
        )?;
        check_range(
            "lidar.free_path_step_m",
            self.free_path_step_m,
            0.001,
            0.5,
            "0.001..0.5 m",
        )?;
        check_range(
            "lidar.vegetation_near_clip_m",
            self.vegetation_near_clip_m,
            0.0,
            5.0,
            "0..5 m",
        )
    }

    /// `base_from_lidar`: dome axis (lidar z) along base forward pitched down by
    /// `axis_pitch_down_deg`, lidar y = base y, lidar x = y × z.
    pub fn base_from_lidar(&self) -> Isometry {
        let a = std::f64::consts::FRAC_PI_2 + self.axis_pitch_down_deg.to_radians();
        let p = self.position_base_m;
        Isometry::from_parts(
            Translation3::new(p[0], p[1], p[2]),
            UnitQuaternion::from_axis_angle(&Vector3::y_axis(), a),
        )
    }

    /// Unit direction of (beam, column) in the lidar frame.
    pub fn direction(&self, beam: u32, column: u32) -> Vector3<f64> {
        let (e, a) = (self.elevation_rad(beam), self.azimuth_rad(column));
        Vector3::new(e.cos() * a.cos(), e.cos() * a.sin(), e.sin())
    }

    /// Elevation of `beam` above the lidar x–y plane, radians.
    fn elevation_rad(&self, beam: u32) -> f64 {
        let [e0, e1] = self.elevation_deg;
        if self.beams > 1 {
            e0 + (e1 - e0) * f64::from(beam) / f64::from(self.beams - 1)
        } else {
            e0
        }
        .to_radians()
    }

    /// Azimuth of `column` from +x towards +y, radians.
    fn azimuth_rad(&self, column: u32) -> f64 {
        std::f64::consts::TAU * f64::from(column) / f64::from(self.columns)
    }
}

/// A scan with its per-point truth.
#[derive(Debug, Clone, PartialEq)]
pub struct LidarScan {
    /// The organised cloud (lidar frame; `intensity` channel 0..255; NaN: no return).
    pub cloud: PointCloud,
    /// What each point hit: [`HitClass::point_code`] (0 rigid, 1 support, 2 vegetation), 255 none.
    pub class: Vec<u8>,
    /// Noise-free range of each point (NaN: none), metres.
    pub true_range_m: Vec<f32>,
}

/// One beam's points, intensities, classes and true ranges.
type BeamRow = (Vec<[f32; 3]>, Vec<f32>, Vec<u8>, Vec<f32>);

/// Cast one scan from `odom_from_lidar`, deterministic in `seed`.
pub(crate) fn scan(
    world: &World,
    cfg: &LidarConfig,
    odom_from_lidar: &Isometry,
    seed: u64,
    stamp: Stamp,
) -> LidarScan {
    let (nb, nc) = (cfg.beams as usize, cfg.columns as usize);
    let o = odom_from_lidar.translation.vector;
    // As a matrix: a matrix–vector product is half a quaternion rotation's instructions.
    let rot = odom_from_lidar.rotation.to_rotation_matrix().into_inner();
    // The columns' azimuth cosines and sines, once per scan (the same values as
    // `LidarConfig::direction`, without a sin/cos pair per ray).
    let cols: Vec<(f64, f64)> = (0..cfg.columns)
        .map(|c| {
            let a = cfg.azimuth_rad(c);
            (a.cos(), a.sin())
        })
        .collect();
    // The obstacles near the sensor, listed once for the scan's rays (most returns are near).
    let from = world.cast_origin(
        o,
        crate::world::NEAR_OBSTACLES_M,
        cfg.vegetation_near_clip_m,
    );
    let rows: Vec<BeamRow> = (0..nb)
        .into_par_iter()
        .map(|b| {
            let e = cfg.elevation_rad(b as u32);
            let (ce, se) = (e.cos(), e.sin());
            let mut rng = Rng::new(hash2(seed, b as i64, 0x11da));
            let mut xyz = Vec::with_capacity(nc);
            let mut inten = Vec::with_capacity(nc);
            let mut class = Vec::with_capacity(nc);
            let mut truth = Vec::with_capacity(nc);
            for c in 0..nc {
                let (ca, sa) = cols[c];
                let dl = Vector3::new(ce * ca, ce * sa, se);
                let d = rot * dl;
                let (u_path, u_noise, u_int) = (rng.uniform(), rng.normal_fast(), rng.uniform());
                let (hit, entry) = world.cast_with_canopy_from(&from, &d, cfg.max_range_m);
                let t_opaque = hit.map_or(cfg.max_range_m, |h| h.range_m);
                let veg = entry.and_then(|e| {
                    let start = e.max(cfg.vegetation_near_clip_m);
                    let tau = -(1.0 - u_path).ln();
                    world.vegetation().free_path_hit(
                        world.terrain(),
                        &o,
                        &d,
                        start,
                        t_opaque,
                        tau,
                        cfg.free_path_step_m,
                        0.5e-3 * cfg.beam_divergence_mrad,
                    )
                });
                let (t, cls, refl, cos_i) = match (veg, hit) {
                    (Some(v), _) => (
                        v.t,
                        HitClass::Vegetation,
                        crate::Material::Grass.nir_reflectivity(),
                        0.3 + 0.7 * u_int,
                    ),
                    (None, Some(h)) => (
                        h.range_m,
                        h.class,
                        h.material.nir_reflectivity(),
                        h.normal.dot(&d).abs(),
                    ),
                    (None, None) => (f64::NAN, HitClass::Support, 0.0, 0.0),
                };
                let meas = t + cfg.range_noise_m * u_noise;
                if t.is_finite() && meas >= cfg.min_range_m && meas <= cfg.max_range_m {
                    let p = dl * meas;
                    xyz.push([p.x as f32, p.y as f32, p.z as f32]);
                    // Calibrated reflectivity (0..255) times a Lambertian incidence factor.
                    inten.push(
                        (255.0 * refl * cos_i.sqrt() * (0.9 + 0.2 * u_int)).clamp(0.0, 255.0)
                            as f32,
                    );
                    class.push(cls.point_code());
                    truth.push(t as f32);
                } else {
                    xyz.push([f32::NAN; 3]);
                    inten.push(f32::NAN);
                    class.push(255);
                    truth.push(f32::NAN);
                }
            }
            (xyz, inten, class, truth)
        })
        .collect();
    let mut xyz = Vec::with_capacity(nb * nc);
    let mut inten = Vec::with_capacity(nb * nc);
    let mut class = Vec::with_capacity(nb * nc);
    let mut truth = Vec::with_capacity(nb * nc);
    for (a, b, c, d) in rows {
        xyz.extend(a);
        inten.extend(b);
        class.extend(c);
        truth.extend(d);
    }
    LidarScan {
        cloud: PointCloud {
            stamp,
            frame_id: cfg.frame_id.clone(),
            width: cfg.columns,
            height: cfg.beams,
            xyz,
            channels: vec![("intensity".into(), inten)],
        },
        class,
        true_range_m: truth,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dome_axis_points_forward_and_down() {
        let cfg = LidarConfig::default();
        let t = cfg.base_from_lidar();
        let axis = t.rotation * Vector3::z();
        // 30° below forward: (cos 30°, 0, −sin 30°).
        assert!(
            (axis - Vector3::new(0.866_025_4, 0.0, -0.5)).norm() < 1e-6,
            "{axis}"
        );
        let top = cfg.direction(31, 0);
        assert!((top.z - 89.5f64.to_radians().sin()).abs() < 1e-12);
    }
}
