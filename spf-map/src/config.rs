//! Mapper configuration (reference notes E9) and its validation.

use serde::{Deserialize, Serialize};

use crate::error::{Result, check};

/// How a point's height-measurement variance is computed (reference notes E2.2, issue #93).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum NoiseModel {
    /// `k · (p_z − o_z)²`: the square of the point's height above the sensor origin `o`, in the
    /// map frame. This is what the reference mapper computes in the paper's offline evaluation
    /// (notes D1: map-frame points shifted by the base position with identity rotation, so the
    /// reference's "sensor-frame z" is `z_point − z_base`). Default.
    #[default]
    HeightAboveSensor,
    /// `k · q_z²` with `q` the point in the *cloud's own frame* — the reference ROS node, which
    /// receives clouds in the sensor frame (notes E2.2).
    CloudFrameZ,
    /// `k · |p − o|²`: the squared range from the sensor origin (the corrected model).
    Range,
}

/// The outlier test of the fusion pass (reference notes E2.5, E10).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum OutlierTest {
    /// Outlier iff `|h − z| > v · mahalanobis_thresh` with `v` the stored *variance* — what the
    /// reference code does. Default.
    #[default]
    VarianceTimesThreshold,
    /// Outlier iff `|h − z| > √v · mahalanobis_thresh`: a true Mahalanobis test (corrected mode).
    StdTimesThreshold,
}

/// Configuration of [`ElevationMap`](crate::ElevationMap).
///
/// `Default` is the configuration behind the paper's numbers: the SPF offline evaluation
/// (reference notes D2 and column "SPF offline" of E9), an 8 m × 8 m map at 0.04 m (paper IV-D).
/// [`ElevationMapConfig::ros_node`] is the SPF ROS node's configuration. Deserialise from TOML
/// with any subset of fields; the rest keep their defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ElevationMapConfig {
    /// Frame of the map and of its output [`GridMap`](spf_types::GridMap) (usually `odom`).
    pub frame_id: String,
    /// Cell edge, m (0.04).
    pub resolution_m: f64,
    /// Edge of the square map, m (8); the map has `round(map_length_m / resolution_m)` cells
    /// per side (200).
    pub map_length_m: f64,
    /// Factor `k` of the sensor-noise model, m⁻² · m² (0.05).
    pub sensor_noise_factor: f64,
    /// Which quantity the noise model squares.
    pub noise_model: NoiseModel,
    /// Threshold of the outlier test (2.0).
    pub mahalanobis_thresh: f64,
    /// Which outlier test.
    pub outlier_test: OutlierTest,
    /// Variance added to a cell per rejected point or per clean-up hit, m² (0.01).
    pub outlier_variance: f64,
    /// Variance of an empty or reset cell, m² (1000).
    pub initial_variance: f64,
    /// A cell whose averaged variance after a scan exceeds this is reset, m² (100).
    pub max_variance: f64,
    /// Variance growth of valid cells, m²/s, applied from the stamps of consecutive updates.
    /// 0 in the offline evaluation (the timer is never called, notes D2);
    /// [`ros_node`](Self::ros_node) uses 1e-4 per call at 5 Hz = 5e-4 m²/s.
    pub time_variance_per_s: f64,
    /// Points closer than this to the sensor origin are dropped, m (0.15: the offline evaluation
    /// measured from the base).
    pub min_valid_distance_m: f64,
    /// Points higher than this above the sensor origin are dropped, m (10: gating off).
    pub max_height_range_m: f64,
    /// Slope `a` of the ramped height gate `z − o_z ≤ max(d − b, 0)·a + c` (0.6).
    pub ramped_height_range_a: f64,
    /// Offset `b` of the ramped height gate, m (1.35).
    pub ramped_height_range_b_m: f64,
    /// Intercept `c` of the ramped height gate, m (10: gating off).
    pub ramped_height_range_c_m: f64,
    /// Measure the ramp's horizontal distance `d` from the sensor (corrected) instead of from
    /// the map centre (reference, false).
    pub ramp_from_sensor: bool,
    /// Skip points far below a cell that many points hit in this scan (edge sharpening, true).
    pub enable_edge_sharpen: bool,
    /// Point count above which a cell counts as a wall (edge sharpening and clean-up, 20).
    pub wall_num_thresh: usize,
    /// Shift all heights by the mean inlier error when the pose is noisy (true; inert unless the
    /// caller passes pose noise above the thresholds).
    pub enable_drift_compensation: bool,
    /// Only cells with variance below half of this count as drift inliers, m² (0.1).
    pub drift_compensation_variance_inlier: f64,
    /// Only cells with traversability above this count as drift inliers (0.9).
    pub traversability_inlier: f64,
    /// Minimum inlier count for a drift step (100).
    pub min_height_drift_cnt: usize,
    /// Gain of the drift step (0.1).
    pub drift_compensation_alpha: f64,
    /// Larger mean errors are not compensated, m (0.1).
    pub max_drift_m: f64,
    /// Position noise above which drift is compensated, m (0.01).
    pub position_noise_thresh_m: f64,
    /// Orientation noise above which drift is compensated, rad (0.01).
    pub orientation_noise_thresh_rad: f64,
    /// Lower the validity of cells that rays pass below (notes E4). Off by default: the offline
    /// evaluation enables it but it is inert there because the time layer never advances.
    pub enable_visibility_cleanup: bool,
    /// Longest ray marched by the clean-up, m (10).
    pub max_ray_length_m: f64,
    /// Validity removed per clean-up hit at full ray length (0.1).
    pub cleanup_step: f64,
    /// Rays more grazing than this `|cos|` to the surface normal do not clean (0.1).
    pub cleanup_cos_thresh: f64,
    /// Reset cells near the robot whose height is far from the sensor height (false).
    pub enable_overlap_clearance: bool,
    /// Side of the central square of the overlap clearance, m (4).
    pub overlap_clear_range_xy_m: f64,
    /// Allowed height band ± around the sensor height, m (2).
    pub overlap_clear_range_z_m: f64,
    /// Output the upper bound of invalid cells only where it lies above the map-centre height
    /// (true).
    pub use_only_above_for_upper_bound: bool,
    /// Reach of the dilation fill before the learned traversability and the normals, cells (3).
    pub dilation_size: usize,
}

impl Default for ElevationMapConfig {
    fn default() -> Self {
        ElevationMapConfig {
            frame_id: "odom".to_owned(),
            resolution_m: 0.04,
            map_length_m: 8.0,
            sensor_noise_factor: 0.05,
            noise_model: NoiseModel::HeightAboveSensor,
            mahalanobis_thresh: 2.0,
            outlier_test: OutlierTest::VarianceTimesThreshold,
            outlier_variance: 0.01,
            initial_variance: 1000.0,
            max_variance: 100.0,
            time_variance_per_s: 0.0,
            min_valid_distance_m: 0.15,
            max_height_range_m: 10.0,
            ramped_height_range_a: 0.6,
            ramped_height_range_b_m: 1.35,
            ramped_height_range_c_m: 10.0,
            ramp_from_sensor: false,
            enable_edge_sharpen: true,
            wall_num_thresh: 20,
            enable_drift_compensation: true,
            drift_compensation_variance_inlier: 0.1,
            traversability_inlier: 0.9,
            min_height_drift_cnt: 100,
            drift_compensation_alpha: 0.1,
            max_drift_m: 0.1,
            position_noise_thresh_m: 0.01,
            orientation_noise_thresh_rad: 0.01,
            enable_visibility_cleanup: false,
            max_ray_length_m: 10.0,
            cleanup_step: 0.1,
            cleanup_cos_thresh: 0.1,
            enable_overlap_clearance: false,
            overlap_clear_range_xy_m: 4.0,
            overlap_clear_range_z_m: 2.0,
            use_only_above_for_upper_bound: true,
            dilation_size: 3,
        }
    }
}

impl ElevationMapConfig {
    /// The SPF ROS nodes' configuration (notes E9, column "SPF ROS"): height gating on, visibility
    /// clean-up, overlap clearance and variance growth active, clouds in the sensor frame.
    pub fn ros_node() -> Self {
        ElevationMapConfig {
            noise_model: NoiseModel::CloudFrameZ,
            time_variance_per_s: 5e-4,
            min_valid_distance_m: 0.5,
            max_height_range_m: 1.0,
            ramped_height_range_a: 0.3,
            ramped_height_range_b_m: 1.0,
            ramped_height_range_c_m: 0.2,
            enable_visibility_cleanup: true,
            enable_overlap_clearance: true,
            use_only_above_for_upper_bound: false,
            ..Default::default()
        }
    }

    /// Cells per side: `round(map_length_m / resolution_m)`.
    pub fn cells_per_side(&self) -> usize {
        (self.map_length_m / self.resolution_m).round() as usize
    }

    /// Check every range once.
    pub fn validate(&self) -> Result<()> {
        let pos = |v: f64| v.is_finite() && v > 0.0;
        let nonneg = |v: f64| v.is_finite() && v >= 0.0;
        check(
            pos(self.resolution_m),
            "resolution_m",
            self.resolution_m,
            "must be > 0",
        )?;
        check(
            pos(self.map_length_m),
            "map_length_m",
            self.map_length_m,
            "must be > 0",
        )?;
        let n = self.map_length_m / self.resolution_m;
        check(
            (3.0..=20_000.0).contains(&n.round()),
            "map_length_m",
            self.map_length_m,
            "must span 3 to 20000 cells",
        )?;
        check(
            nonneg(self.sensor_noise_factor),
            "sensor_noise_factor",
            self.sensor_noise_factor,
            "must be ≥ 0",
        )?;
        check(
            pos(self.mahalanobis_thresh),
            "mahalanobis_thresh",
            self.mahalanobis_thresh,
            "must be > 0",
        )?;
        check(
            nonneg(self.outlier_variance),
            "outlier_variance",
            self.outlier_variance,
            "must be ≥ 0",
        )?;
        check(
            pos(self.initial_variance),
            "initial_variance",
            self.initial_variance,
            "must be > 0",
        )?;
        check(
            pos(self.max_variance),
            "max_variance",
            self.max_variance,
            "must be > 0",
        )?;
        check(
            nonneg(self.time_variance_per_s),
            "time_variance_per_s",
            self.time_variance_per_s,
            "must be ≥ 0",
        )?;
        check(
            nonneg(self.min_valid_distance_m),
            "min_valid_distance_m",
            self.min_valid_distance_m,
            "must be ≥ 0",
        )?;
        for (name, v) in [
            ("max_height_range_m", self.max_height_range_m),
            ("ramped_height_range_a", self.ramped_height_range_a),
            ("ramped_height_range_b_m", self.ramped_height_range_b_m),
            ("ramped_height_range_c_m", self.ramped_height_range_c_m),
            ("drift_compensation_alpha", self.drift_compensation_alpha),
            ("max_drift_m", self.max_drift_m),
            ("position_noise_thresh_m", self.position_noise_thresh_m),
            (
                "orientation_noise_thresh_rad",
                self.orientation_noise_thresh_rad,
            ),
            (
                "drift_compensation_variance_inlier",
                self.drift_compensation_variance_inlier,
            ),
            ("traversability_inlier", self.traversability_inlier),
            ("cleanup_step", self.cleanup_step),
            ("cleanup_cos_thresh", self.cleanup_cos_thresh),
            ("overlap_clear_range_xy_m", self.overlap_clear_range_xy_m),
            ("overlap_clear_range_z_m", self.overlap_clear_range_z_m),
        ] {
            check(v.is_finite(), name, v, "must be finite")?;
        }
        check(
            pos(self.max_ray_length_m),
            "max_ray_length_m",
            self.max_ray_length_m,
            "must be > 0",
        )?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_the_papers_map_and_toml_overrides_single_fields() {
        let cfg = ElevationMapConfig::default();
        // Paper IV-D: 8 m × 8 m at 0.04 m → 200 cells per side (notes D2: 200 × 200 output).
        assert_eq!(cfg.cells_per_side(), 200);
        cfg.validate().unwrap();
        let c: ElevationMapConfig =
            toml::from_str("resolution_m = 0.1\nnoise_model = \"range\"").unwrap();
        assert_eq!(c.resolution_m, 0.1);
        assert_eq!(c.noise_model, NoiseModel::Range);
        assert_eq!(c.map_length_m, 8.0);
        ElevationMapConfig::ros_node().validate().unwrap();
        let bad = ElevationMapConfig {
            resolution_m: -1.0,
            ..Default::default()
        };
        assert!(bad.validate().is_err());
    }
}
