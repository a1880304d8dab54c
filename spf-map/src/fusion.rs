//! Per-scan point fusion (reference notes E2, E3, E10), deterministic for any thread count.
//!
//! Steps of [`ElevationMap::update`]:
//! 1. variance growth `v += time_variance_per_s · Δt · valid` from the previous update's stamp;
//! 2. transform and gate every point in parallel (NaN, distance and height gates, map bounds);
//! 3. a stable counting sort of the in-map points by cell (points of a cell keep cloud order);
//! 4. only when needed, the error-counting pass (drift inliers, wall counts) and the drift step;
//! 5. per cell, in parallel: the fusion pass against the stored `(h, v)` and the averaging;
//! 6. overlap clearance and visibility clean-up (see [`crate::cleanup`]);
//! 7. the learned traversability, if a model is set.
//!
//! **Deviations from the GPU mapper**, all to remove its race-dependent results:
//! - outlier variance increments are applied after the pass, so every point of a scan sees the
//!   pre-scan `(h, v)` (the GPU lets later points see earlier increments, in launch order). As in
//!   the reference, a cell that also fused inliers takes the averaged variance, so its outlier
//!   increments are discarded; a cell with outliers only keeps `v + n_out · outlier_variance`;
//! - a cell's upper bound after fusion is the Kalman estimate of its *last point in cloud order*
//!   (the GPU keeps whichever thread wrote last);
//! - clean-up rays run after the averaging, against the fused map (see [`crate::cleanup`]).
//!
//! All floating-point sums run over a fixed order (cells in index order, points in cloud order),
//! so the result is bit-identical for any number of rayon threads.

use nalgebra::Vector3;
use rayon::prelude::*;
use spf_types::{Isometry, PointCloud, Stamp};

use crate::cleanup::{CleanupReport, overlap_clearance, visibility_cleanup};
use crate::config::{ElevationMapConfig, NoiseModel, OutlierTest};
use crate::error::{MapError, Result};
use crate::map::ElevationMap;

const NON_FINITE: u32 = u32::MAX;
const GATED_OUT: u32 = u32::MAX - 1;
const OUTSIDE: u32 = u32::MAX - 2;

/// A point after transform and gating: its cell, its height relative to the map centre, its
/// measurement variance and its index in the cloud (16 bytes, so that the per-cell sort moves
/// little memory; the clean-up re-transforms the few fields it needs).
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Gated {
    /// Cell index `row * n + col`, or one of the reject codes.
    pub cell: u32,
    /// Height relative to `c_z`, m.
    pub z: f32,
    /// Measurement variance, m².
    pub var: f32,
    /// Index of the point in the cloud.
    pub idx: u32,
}

/// Pose uncertainty of an update, which triggers drift compensation (notes E2.4). The ROS node
/// passes the norm of the pose minus its low-pass; zero (the default) never triggers it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PoseNoise {
    /// Position noise, m.
    pub position_m: f64,
    /// Orientation noise, rad.
    pub orientation_rad: f64,
}

/// What one update did (counts of points and cells).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct UpdateReport {
    /// Points in the cloud.
    pub points_total: usize,
    /// Points with a non-finite coordinate (dropped).
    pub points_non_finite: usize,
    /// Points dropped by the distance or height gates.
    pub points_gated: usize,
    /// Points outside the map.
    pub points_outside_map: usize,
    /// Points fused by the Kalman update.
    pub points_fused: usize,
    /// Points rejected by the outlier test.
    pub points_outliers: usize,
    /// Points skipped by edge sharpening.
    pub points_edge_skipped: usize,
    /// Cells that fused at least one point.
    pub cells_updated: usize,
    /// Updated cells reset because their averaged variance exceeded `max_variance`.
    pub cells_reset_max_variance: usize,
    /// Height step applied to all cells by drift compensation, m, if it fired.
    pub drift_step_m: Option<f64>,
    /// Valid cells reset by the overlap clearance.
    pub cells_overlap_cleared: usize,
    /// Visibility clean-up counts.
    pub cleanup: CleanupReport,
}

impl ElevationMap {
    /// Fuse one cloud (notes E2) without pose noise. `map_from_cloud` takes the cloud's points
    /// into the map frame; `sensor_origin_map_m` is the sensor (ray origin, noise and gating
    /// reference) in the map frame; `stamp` drives variance growth and the time layer.
    pub fn update(
        &mut self,
        cloud: &PointCloud,
        map_from_cloud: &Isometry,
        sensor_origin_map_m: [f64; 3],
        stamp: Stamp,
    ) -> Result<UpdateReport> {
        self.update_with_pose_noise(
            cloud,
            map_from_cloud,
            sensor_origin_map_m,
            stamp,
            PoseNoise::default(),
        )
    }

    /// [`update`](Self::update) with pose noise for drift compensation.
    pub fn update_with_pose_noise(
        &mut self,
        cloud: &PointCloud,
        map_from_cloud: &Isometry,
        sensor_origin_map_m: [f64; 3],
        stamp: Stamp,
        noise: PoseNoise,
    ) -> Result<UpdateReport> {
        let iso_parts = map_from_cloud
            .translation
            .vector
            .iter()
            .chain(map_from_cloud.rotation.coords.iter())
            .copied()
            .collect::<Vec<f64>>();
        if iso_parts.iter().any(|v| !v.is_finite()) {
            return Err(MapError::NonFinite {
                name: "map_from_cloud",
                value: iso_parts,
            });
        }
        if sensor_origin_map_m.iter().any(|v| !v.is_finite()) {
            return Err(MapError::NonFinite {
                name: "sensor_origin_map_m",
                value: sensor_origin_map_m.to_vec(),
            });
        }
        for (name, v) in [
            ("position_noise_m", noise.position_m),
            ("orientation_noise_rad", noise.orientation_rad),
        ] {
            if !v.is_finite() {
                return Err(MapError::NonFinite {
                    name,
                    value: vec![v],
                });
            }
        }
        if cloud.len() >= OUTSIDE as usize {
            return Err(MapError::TooManyPoints {
                points: cloud.len(),
                max: OUTSIDE as usize - 1,
            });
        }
        if let Some(prev) = self.last_stamp
            && stamp < prev
        {
            return Err(MapError::StampNotMonotonic {
                stamp_ns: stamp.ns(),
                previous_ns: prev.ns(),
            });
        }

        // 1. Variance growth (notes E3), from the stamps instead of a timer.
        if let Some(prev) = self.last_stamp {
            let dv = self.cfg.time_variance_per_s * stamp.secs_since(prev);
            if dv > 0.0 {
                self.cells.par_iter_mut().for_each(|c| c.v += dv * c.valid);
            }
        }
        self.last_stamp = Some(stamp);

        let mut report = UpdateReport {
            points_total: cloud.len(),
            ..Default::default()
        };
        let center = self.center_m();
        let t_rel = [
            sensor_origin_map_m[0] - center[0],
            sensor_origin_map_m[1] - center[1],
            sensor_origin_map_m[2] - center[2],
        ];

        // 2. Transform and gate.
        let mut scratch = std::mem::take(&mut self.scratch);
        let gate = Gate::new(self, map_from_cloud, t_rel);
        cloud
            .xyz
            .par_iter()
            .enumerate()
            .map(|(i, q)| gate.apply(i as u32, q))
            .collect_into_vec(&mut scratch.gated);

        // 3. Stable counting sort by cell.
        let ncells = self.n * self.n;
        scratch.starts.clear();
        scratch.starts.resize(ncells + 1, 0);
        for g in &scratch.gated {
            match g.cell {
                NON_FINITE => report.points_non_finite += 1,
                GATED_OUT => report.points_gated += 1,
                OUTSIDE => report.points_outside_map += 1,
                c => scratch.starts[c as usize + 1] += 1,
            }
        }
        for k in 0..ncells {
            scratch.starts[k + 1] += scratch.starts[k];
        }
        let n_in_map = scratch.starts[ncells] as usize;
        scratch.sorted.clear();
        scratch.sorted.resize(n_in_map, Gated::default());
        {
            let mut cursor: Vec<u32> = scratch.starts[..ncells].to_vec();
            for g in &scratch.gated {
                if g.cell < OUTSIDE {
                    let slot = &mut cursor[g.cell as usize];
                    scratch.sorted[*slot as usize] = *g;
                    *slot += 1;
                }
            }
        }
        let starts = &scratch.starts;
        let sorted = &scratch.sorted;
        let points_of = |k: usize| &sorted[starts[k] as usize..starts[k + 1] as usize];

        // 4. Error-counting pass (notes E2.3) and drift step (E2.4), only when something uses
        //    them: drift compensation with noisy poses, or the clean-up's wall test.
        let noisy = noise.position_m > self.cfg.position_noise_thresh_m
            || noise.orientation_rad > self.cfg.orientation_noise_thresh_rad;
        let need_drift = self.cfg.enable_drift_compensation && noisy;
        let mut n_inliers: Vec<u32> = Vec::new();
        if need_drift || self.cfg.enable_visibility_cleanup {
            let cfg = &self.cfg;
            let trav = self.learned.as_ref().map(|(_, t)| t.as_slice());
            let per_cell: Vec<(u32, f64)> = self
                .cells
                .par_iter()
                .enumerate()
                .map(|(k, c)| {
                    if !c.is_valid()
                        || c.v >= cfg.drift_compensation_variance_inlier / 2.0
                        || trav.is_some_and(|t| {
                            // NaN (no estimate) is not an inlier.
                            f64::from(t[k]).partial_cmp(&cfg.traversability_inlier)
                                != Some(std::cmp::Ordering::Greater)
                        })
                    {
                        return (0, 0.0);
                    }
                    let gate_dist = outlier_gate(cfg, c.v);
                    let mut n = 0u32;
                    let mut e = 0.0;
                    for p in points_of(k) {
                        let z = f64::from(p.z);
                        if (c.h - z).abs() < gate_dist {
                            n += 1;
                            e += z - c.h;
                        }
                    }
                    (n, e)
                })
                .collect();
            if need_drift {
                let (n_err, e_sum) = per_cell.iter().fold((0usize, 0.0f64), |(n, e), &(cn, ce)| {
                    (n + cn as usize, e + ce)
                });
                if n_err > self.cfg.min_height_drift_cnt {
                    let m = e_sum / n_err as f64;
                    if m.abs() < self.cfg.max_drift_m {
                        let step = self.cfg.drift_compensation_alpha * m;
                        self.cells.par_iter_mut().for_each(|c| c.h += step);
                        report.drift_step_m = Some(step);
                    }
                }
            }
            n_inliers = per_cell.into_iter().map(|(n, _)| n).collect();
        }

        // 5. Fusion pass and averaging, one cell per task.
        let cfg = &self.cfg;
        let stamp_ns = stamp.ns();
        let (fused, outliers, edge, updated, reset) = self
            .cells
            .par_iter_mut()
            .enumerate()
            .map(|(k, cell)| {
                let pts = points_of(k);
                let (h, v) = (cell.h, cell.v);
                let gate_dist = outlier_gate(cfg, v);
                let n_all = pts.len();
                let wall = cfg.enable_edge_sharpen && n_all > cfg.wall_num_thresh;
                let edge_floor = h - gate_dist / n_all.max(1) as f64;
                let (mut sum_h, mut sum_v, mut cnt, mut n_out, mut n_edge) = (0.0, 0.0, 0, 0, 0);
                let mut last_h = 0.0;
                for p in pts {
                    let z = f64::from(p.z);
                    let var = f64::from(p.var);
                    if (h - z).abs() > gate_dist {
                        n_out += 1;
                        continue;
                    }
                    if wall && z < edge_floor {
                        n_edge += 1;
                        continue;
                    }
                    let den = v + var;
                    // Both variances zero (a noiseless point into a zero-variance cell): the
                    // outlier gate only passed `z == h`, so the estimate stays.
                    let (h_new, v_new) = if den > 0.0 {
                        let inv = 1.0 / den;
                        ((h * var + z * v) * inv, v * var * inv)
                    } else {
                        (h, 0.0)
                    };
                    sum_h += h_new;
                    sum_v += v_new;
                    cnt += 1;
                    last_h = h_new;
                }
                let mut reset = 0;
                if cnt > 0 {
                    let (mh, mv) = (sum_h / cnt as f64, sum_v / cnt as f64);
                    if mv > cfg.max_variance {
                        cell.reset(cfg.initial_variance);
                        reset = 1;
                    } else {
                        cell.h = mh;
                        cell.v = mv;
                        cell.valid = 1.0;
                    }
                    cell.last_update_ns = stamp_ns;
                    cell.ub = last_h;
                    cell.is_ub = false;
                } else if cell.valid < 0.5 {
                    cell.reset(cfg.initial_variance);
                } else {
                    cell.v += n_out as f64 * cfg.outlier_variance;
                }
                (cnt, n_out, n_edge, usize::from(cnt > 0), reset)
            })
            .reduce(
                || (0, 0, 0, 0, 0),
                |a, b| (a.0 + b.0, a.1 + b.1, a.2 + b.2, a.3 + b.3, a.4 + b.4),
            );
        report.points_fused = fused;
        report.points_outliers = outliers;
        report.points_edge_skipped = edge;
        report.cells_updated = updated;
        report.cells_reset_max_variance = reset;

        // 6. Overlap clearance (E2.7) and visibility clean-up (E4).
        if self.cfg.enable_overlap_clearance {
            report.cells_overlap_cleared = overlap_clearance(self, t_rel[2]);
        }
        if self.cfg.enable_visibility_cleanup {
            let points_rel: Vec<[f64; 3]> = sorted
                .iter()
                .map(|g| gate.transform(&cloud.xyz[g.idx as usize]))
                .collect();
            report.cleanup = visibility_cleanup(self, &points_rel, &n_inliers, t_rel, stamp_ns);
        }
        self.scratch = scratch;

        // 7. Learned traversability (E2.8).
        if let Some((model, _)) = &self.learned {
            let t = model.evaluate_map(self);
            if let Some((_, slot)) = &mut self.learned {
                *slot = t;
            }
        }
        Ok(report)
    }
}

/// Largest `|h − z|` that is not an outlier for a cell of variance `v` (also the scale of the
/// inlier count and of edge sharpening).
fn outlier_gate(cfg: &ElevationMapConfig, v: f64) -> f64 {
    match cfg.outlier_test {
        OutlierTest::VarianceTimesThreshold => v * cfg.mahalanobis_thresh,
        OutlierTest::StdTimesThreshold => v.sqrt() * cfg.mahalanobis_thresh,
    }
}

/// Transform and gating of single points (notes E2.1–E2.2).
struct Gate {
    rot: nalgebra::Matrix3<f64>,
    /// Translation of `map_from_cloud` relative to the map centre.
    trans_rel: Vector3<f64>,
    /// Sensor origin relative to the map centre.
    t: Vector3<f64>,
    min_d2: f64,
    max_h: f64,
    ramp: (f64, f64, f64),
    ramp_from_sensor: bool,
    noise: NoiseModel,
    k: f64,
    inv_res: f64,
    half: f64,
    n: usize,
}

impl Gate {
    fn new(map: &ElevationMap, map_from_cloud: &Isometry, t_rel: [f64; 3]) -> Self {
        let c = map.center_m();
        let tr = map_from_cloud.translation.vector;
        let cfg = &map.cfg;
        Gate {
            rot: *map_from_cloud.rotation.to_rotation_matrix().matrix(),
            trans_rel: Vector3::new(tr.x - c[0], tr.y - c[1], tr.z - c[2]),
            t: Vector3::from(t_rel),
            min_d2: cfg.min_valid_distance_m * cfg.min_valid_distance_m,
            max_h: cfg.max_height_range_m,
            ramp: (
                cfg.ramped_height_range_a,
                cfg.ramped_height_range_b_m,
                cfg.ramped_height_range_c_m,
            ),
            ramp_from_sensor: cfg.ramp_from_sensor,
            noise: cfg.noise_model,
            k: cfg.sensor_noise_factor,
            inv_res: 1.0 / cfg.resolution_m,
            half: map.n as f64 * 0.5,
            n: map.n,
        }
    }

    /// The point relative to the map centre, map axes.
    fn transform(&self, q: &[f32; 3]) -> [f64; 3] {
        let p = self.rot * Vector3::new(f64::from(q[0]), f64::from(q[1]), f64::from(q[2]))
            + self.trans_rel;
        [p.x, p.y, p.z]
    }

    fn apply(&self, idx: u32, q: &[f32; 3]) -> Gated {
        let reject = |cell| Gated {
            cell,
            ..Default::default()
        };
        if !q.iter().all(|v| v.is_finite()) {
            return reject(NON_FINITE);
        }
        let qz = f64::from(q[2]);
        let [px, py, pz] = self.transform(q);
        let d = Vector3::new(px, py, pz) - self.t;
        if d.norm_squared() < self.min_d2 {
            return reject(GATED_OUT);
        }
        let dz = d.z;
        if dz > self.max_h {
            return reject(GATED_OUT);
        }
        let (a, b, c) = self.ramp;
        // With a ≥ 0 the ramp never lies below c: skip the square root for points below it.
        if dz > c || a < 0.0 {
            let horiz = if self.ramp_from_sensor {
                (d.x * d.x + d.y * d.y).sqrt()
            } else {
                (px * px + py * py).sqrt()
            };
            if dz > (horiz - b).max(0.0) * a + c {
                return reject(GATED_OUT);
            }
        }
        // Non-negative in-map coordinates truncate to their floor (like the reference's trunc).
        let col = px * self.inv_res + self.half;
        let row = py * self.inv_res + self.half;
        let n = self.n as f64;
        if !(col >= 0.0 && row >= 0.0 && col < n && row < n) {
            return reject(OUTSIDE);
        }
        let var = self.k
            * match self.noise {
                NoiseModel::HeightAboveSensor => dz * dz,
                NoiseModel::CloudFrameZ => qz * qz,
                NoiseModel::Range => d.norm_squared(),
            };
        Gated {
            cell: (row as usize * self.n + col as usize) as u32,
            z: pz as f32,
            var: var as f32,
            idx,
        }
    }
}
