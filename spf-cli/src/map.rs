//! `spf map REC.mcap --out DIR|OUT.mcap`: elevation maps of a recording's point clouds (spf-map, the
//! CPU elevation mapper) with the paper's baselines, and their errors against the simulator's
//! true support surface (paper IV-D, Fig. 7).
//!
//! Per cloud (the map update rate is the cloud rate, 10 Hz for spf-sim and the paper): the map
//! moves to the robot, fuses the cloud (`Raw`, or `SPF` when `--points-topic /spf/points`), and
//! the layers are measured against `/gt/support`, errors accumulated in the robot frame:
//! - `raw`: the mapper's elevation;
//! - `smooth`: min-filter fill then 3×3 box smoothing twice of `raw` (notes E6);
//! - `foothold`: each cell takes the nearest foothold detected so far (one point per stance
//!   phase: the mean contact point of its foothold samples, counted once the stance has ended).
//!
//! With joint states, every layer is also scored against the SSDE label map, as the paper
//! scores its maps (IV-D, Fig. 7: it has no other reference): the support surface that
//! `spf labels` reconstructs from all the recording's footholds (the tiled GP of the local-map
//! window of each update, cells with a posterior variance above τ_max left out, so only the
//! strip the robot walks is scored), accumulated in the robot frame the same way.

use std::path::Path;

use anyhow::{Context, bail};
use serde::{Deserialize, Serialize};
use spf_footholds::{
    Foothold, FootholdConfig, LegModel, StancePhase, detect_footholds_all, stance_phases,
};
use spf_gp::{LocalMaps, TiledGpConfig, WindowConfig};
use spf_io::msg::PointCloud2Msg;
use spf_io::recording::RecordingOptions;
use spf_io::topics::TopicConfig;
use spf_io::{McapWriter, Recording, WriterOptions};
use spf_map::{
    ElevationMap, ElevationMapConfig, ErrorSummary, FovSector, GeometricTraversabilityConfig,
    MapErrorAccumulator, RenderOptions, TrackRegion, TrackRegions, foothold_layer, render_png,
    smooth_layer, traversability_geometric,
};
use spf_types::{GridMap, Stamp};

/// The `[map]` section of `spf.toml`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MapRunConfig {
    /// Point-cloud topic (default: detected by type, spf's own `/spf/…` topics excluded).
    pub points_topic: Option<String>,
    /// World frame.
    pub odom_frame: String,
    /// Robot base frame.
    pub base_frame: String,
    /// True support surface topic.
    pub gt_support_topic: String,
    /// Mapper.
    pub elevation: ElevationMapConfig,
    /// The camera's field of view in the robot frame, for the FoV error (paper Fig. 7).
    pub fov: FovSector,
    /// The robot's track behind, under and ahead of it, for the errors where the paper reads
    /// the Foothold baseline (Fig. 7: near zero under and behind the robot, worse ahead).
    pub track: TrackRegions,
    /// Leg model (Foothold baseline).
    pub legs: LegModel,
    /// Foothold rule (Foothold baseline and SSDE reference).
    pub footholds: FootholdConfig,
    /// The SSDE label map the layers are also scored against.
    pub ssde: SsdeReference,
    /// Write the layers to `maps.mcap` every this many updates (0: never).
    pub mcap_every: usize,
}

impl Default for MapRunConfig {
    fn default() -> Self {
        MapRunConfig {
            points_topic: None,
            odom_frame: "odom".into(),
            base_frame: "base".into(),
            gt_support_topic: "/gt/support".into(),
            elevation: ElevationMapConfig::default(),
            // spf-sim's front camera: ±60° about +x, 0.5–4 m (the map's half-size).
            fov: FovSector {
                center_bearing_rad: 0.0,
                half_angle_rad: 60f64.to_radians(),
                min_range_m: 0.5,
                max_range_m: 4.0,
            },
            track: TrackRegions::anymal_c(),
            legs: LegModel::default(),
            footholds: FootholdConfig::default(),
            ssde: SsdeReference::default(),
            mcap_every: 10,
        }
    }
}

/// The SSDE label map of `spf labels` as a reference for the maps (paper IV-D). Its settings
/// default to `[labels]`' (`gp`, `windows`, `raycast.max_variance`); set them alike when those
/// are changed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SsdeReference {
    /// Score against it (needs joint states).
    pub enabled: bool,
    /// Tiled GP of the support surface.
    pub gp: TiledGpConfig,
    /// Local-map windows.
    pub windows: WindowConfig,
    /// Cells of a larger posterior variance are not scored (τ_max), m².
    pub max_variance_m2: f64,
}

impl Default for SsdeReference {
    fn default() -> Self {
        let labels = crate::labels::LabelsConfig::default();
        SsdeReference {
            enabled: true,
            gp: labels.gp,
            windows: labels.windows,
            max_variance_m2: labels.raycast.max_variance,
        }
    }
}

/// The SSDE reference: `spf labels`' local maps, each surface's `elevation` left NaN where its
/// variance exceeds τ_max.
struct SsdeMaps {
    local: LocalMaps,
}

impl SsdeMaps {
    /// The support surfaces of `footholds` (odom frame) as `spf labels` builds them, masked.
    fn build(
        footholds: &[Foothold],
        odom_frame: &str,
        cfg: &SsdeReference,
    ) -> anyhow::Result<Self> {
        let mut local =
            crate::labels::local_support_maps(footholds, odom_frame, &cfg.gp, &cfg.windows)?;
        for m in &mut local.maps {
            let g = &mut m.surface.map;
            let var = g
                .layer("variance")
                .context("the SSDE support surface has no variance layer")?
                .to_vec();
            let z = g
                .layer_mut("elevation")
                .context("the SSDE support surface has no elevation layer")?;
            for (z, v) in z.iter_mut().zip(var) {
                // NaN variance (unpredicted) is not scored either.
                if f64::from(v).is_nan() || f64::from(v) > cfg.max_variance_m2 {
                    *z = f32::NAN;
                }
            }
        }
        Ok(SsdeMaps { local })
    }

    /// The reference at `t`: the map `spf labels` uses for a frame at `t`
    /// ([`LocalMaps::map_for`]).
    fn at(&self, t: Stamp) -> Option<&GridMap> {
        self.local.map_for(t).map(|m| &m.surface.map)
    }
}

/// Errors of one layer.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LayerErrors {
    /// All robot-frame cells.
    pub all: ErrorSummary,
    /// Cells in the camera's field of view.
    pub fov: ErrorSummary,
    /// Cells of the track the robot has walked over ([`MapRunConfig::track`]).
    pub behind: ErrorSummary,
    /// Cells under the robot's footprint.
    pub under: ErrorSummary,
    /// Cells of the track the robot has not reached.
    pub ahead: ErrorSummary,
}

/// `report.json` of `spf map`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MapReport {
    /// Cloud topic mapped.
    pub points_topic: String,
    /// Map updates.
    pub updates: usize,
    /// The track regions of [`LayerErrors`]' `behind`, `under`, `ahead`.
    pub track: TrackRegions,
    /// Per layer (`raw`, `smooth`, `foothold`), when ground truth exists.
    pub errors: Option<std::collections::BTreeMap<String, LayerErrors>>,
    /// Per layer against the SSDE label map, when the recording has joint states.
    pub errors_ssde: Option<std::collections::BTreeMap<String, LayerErrors>>,
    /// Median update time (fusion only), ms.
    pub update_ms_median: f64,
}

/// Run `spf map`. `out` is a folder (PNGs, `report.json`, `maps.mcap`) or an `.mcap` file:
/// then the maps go there and the PNGs and the report into the folder of the same name without
/// the extension (`run.mcap` → `run/`).
pub fn run_map(
    recording: &Path,
    out: &Path,
    cfg: &MapRunConfig,
    topics: &TopicConfig,
) -> anyhow::Result<MapReport> {
    let (out, mcap_path) = if out.extension().is_some_and(|e| e == "mcap") {
        if cfg.mcap_every == 0 {
            anyhow::bail!(
                "--out {}: an MCAP file, but [map] mcap_every = 0 writes no maps",
                out.display()
            );
        }
        (out.with_extension(""), out.to_owned())
    } else {
        (out.to_owned(), out.join("maps.mcap"))
    };
    let out = out.as_path();
    let mut topics = topics.clone();
    if cfg.points_topic.is_some() {
        topics.points = cfg.points_topic.clone();
    }
    let rec = Recording::open(
        recording,
        &RecordingOptions {
            topics,
            ..Default::default()
        },
    )?;
    let points = rec.topic("points")?.to_owned();
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let truth: Option<GridMap> = if rec.topics.contains_key(&cfg.gt_support_topic) {
        rec.load(&cfg.gt_support_topic, &[0])?.pop()
    } else {
        None
    };

    // Footholds for the Foothold baseline (empty without joint states).
    let mut footholds: Vec<StancePhase> = Vec::new();
    let mut ssde: Option<SsdeMaps> = None;
    if !rec.joint_states.is_empty() {
        let traj = crate::labels::kinematic_trajectories(
            &rec,
            &cfg.odom_frame,
            &cfg.base_frame,
            &cfg.legs,
        )?;
        let samples = detect_footholds_all(&traj, &cfg.footholds)?;
        // One foothold per step; a 50 ms gap bridges samples lost to noise.
        footholds = stance_phases(&samples, 0.05);
        footholds.sort_by_key(|p| p.end);
        if cfg.ssde.enabled && !samples.is_empty() {
            ssde = Some(
                SsdeMaps::build(&samples, &cfg.odom_frame, &cfg.ssde)
                    .with_context(|| format!("{}: SSDE label map", recording.display()))?,
            );
        }
    }

    let mut map = ElevationMap::new(ElevationMapConfig {
        frame_id: cfg.odom_frame.clone(),
        ..cfg.elevation.clone()
    })?;
    let n = map.cells_per_side();
    let mut acc: Vec<(&str, MapErrorAccumulator)> = ["raw", "smooth", "foothold"]
        .into_iter()
        .map(|l| MapErrorAccumulator::new(n, n, cfg.elevation.resolution_m).map(|a| (l, a)))
        .collect::<Result<_, _>>()?;
    let mut acc_ssde = acc.clone();
    let mut writer = if cfg.mcap_every > 0 {
        Some(McapWriter::create(&mcap_path, &WriterOptions::default())?)
    } else {
        None
    };
    let mut times_ms = Vec::new();
    let mut last: Option<GridMap> = None;
    // One streaming pass in file (log-time) order: each cloud is decoded, fused and measured as
    // it is read, so memory stays at one cloud and the file is decompressed once.
    let path = recording.to_owned();
    let mut index = 0usize;
    let mut failure: Option<anyhow::Error> = None;
    rec.file().for_each_message(|m| {
        if failure.is_some() || m.channel.topic != points {
            return Ok(());
        }
        let msg: PointCloud2Msg = m.decode(&path)?;
        let mut step = || -> anyhow::Result<()> {
            let cloud = msg
                .to_point_cloud()
                .map_err(|e| anyhow::anyhow!("{}: {points}: {e}", recording.display()))?;
            let stamp = cloud.stamp;
            let Ok(odom_from_cloud) = rec.tf.lookup(&cfg.odom_frame, &cloud.frame_id, stamp) else {
                return Ok(());
            };
            let odom_from_base = rec.tf.lookup(&cfg.odom_frame, &cfg.base_frame, stamp)?;
            let b = odom_from_base.translation.vector;
            map.move_to([b.x, b.y, b.z])?;
            let t0 = std::time::Instant::now();
            let origin = odom_from_cloud.translation.vector;
            map.update(
                &cloud,
                &odom_from_cloud,
                [origin.x, origin.y, origin.z],
                stamp,
            )?;
            times_ms.push(t0.elapsed().as_secs_f64() * 1e3);
            let mut g = map.grid_map();
            let smooth = smooth_layer(&g, "elevation")?;
            g.add_layer("smooth").copy_from_slice(&smooth);
            let upto = footholds.partition_point(|p| p.end <= stamp);
            let pts: Vec<[f64; 3]> = footholds[..upto]
                .iter()
                .map(|p| p.mean_position_odom)
                .collect();
            let fh = foothold_layer(&g, &pts, None);
            g.add_layer("foothold").copy_from_slice(&fh);
            let yaw = odom_from_base.rotation.euler_angles().2;
            let references = [
                (&mut acc, truth.as_ref()),
                (&mut acc_ssde, ssde.as_ref().and_then(|s| s.at(stamp))),
            ];
            for (acc, reference) in references {
                let Some(reference) = reference else { continue };
                for (layer, a) in acc.iter_mut() {
                    let name = if *layer == "raw" { "elevation" } else { layer };
                    a.add(&g, name, reference, "elevation", [b.x, b.y, yaw])?;
                }
            }
            if let Some(w) = &mut writer
                && index.is_multiple_of(cfg.mcap_every)
            {
                w.write("/spf/elevation_map", stamp, &g)?;
            }
            index += 1;
            last = Some(g);
            Ok(())
        };
        if let Err(e) = step() {
            failure = Some(e);
        }
        Ok(())
    })?;
    if let Some(e) = failure {
        return Err(e);
    }
    if let Some(w) = writer {
        w.finish()?;
    }
    let Some(last) = last else {
        bail!(
            "{}: no cloud on {points} could be placed with TF",
            recording.display()
        )
    };
    for (layer, file, opts) in [
        ("elevation", "raw_height.png", RenderOptions::default()),
        ("smooth", "smooth_height.png", RenderOptions::default()),
        ("foothold", "foothold_height.png", RenderOptions::default()),
        ("variance", "raw_variance.png", RenderOptions::default()),
    ] {
        render_png(&last, layer, out.join(file), &opts)?;
    }
    // Traversability of the mapped and the smoothed height at the last update (paper Fig. 8):
    // the geometric estimator (slope, step, roughness over a robot-sized window).
    let mut trav = last.clone();
    for (layer, name) in [
        ("elevation", "traversability"),
        ("smooth", "smooth_traversability"),
    ] {
        if last.layer(layer).is_none() {
            continue;
        }
        let t = traversability_geometric(&last, layer, &GeometricTraversabilityConfig::default())?;
        trav.add_layer(name).copy_from_slice(&t.traversability);
        render_png(
            &trav,
            name,
            out.join(format!("{name}.png")),
            &RenderOptions::traversability(),
        )?;
    }
    let errors = truth
        .map(|_| layer_errors(&acc, cfg, out, ""))
        .transpose()?;
    let errors_ssde = ssde
        .map(|_| layer_errors(&acc_ssde, cfg, out, "_ssde"))
        .transpose()?;
    times_ms.sort_by(f64::total_cmp);
    let report = MapReport {
        points_topic: points,
        updates: times_ms.len(),
        track: cfg.track,
        errors,
        errors_ssde,
        update_ms_median: times_ms
            .get(times_ms.len() / 2)
            .copied()
            .unwrap_or(f64::NAN),
    };
    std::fs::write(
        out.join("report.json"),
        serde_json::to_string_pretty(&report)?,
    )
    .context("writing report.json")?;
    Ok(report)
}

/// Each layer's errors, with its robot-frame RMSE and error-variance PNGs
/// (`{layer}{suffix}_rmse_robot_frame.png`, `{layer}{suffix}_error_variance_robot_frame.png`).
fn layer_errors(
    acc: &[(&str, MapErrorAccumulator)],
    cfg: &MapRunConfig,
    out: &Path,
    suffix: &str,
) -> anyhow::Result<std::collections::BTreeMap<String, LayerErrors>> {
    acc.iter()
        .map(|(layer, a)| {
            let cells = a.per_cell_maps();
            render_png(
                &cells,
                "rmse",
                out.join(format!("{layer}{suffix}_rmse_robot_frame.png")),
                &RenderOptions {
                    range: Some([0.0, 0.5]),
                    ..Default::default()
                },
            )?;
            render_png(
                &cells,
                "var_abs",
                out.join(format!("{layer}{suffix}_error_variance_robot_frame.png")),
                &RenderOptions::default(),
            )?;
            Ok((
                layer.to_string(),
                LayerErrors {
                    all: a.summary(None),
                    fov: a.summary_in(&cfg.fov),
                    behind: a.summary_on(&cfg.track, TrackRegion::Behind),
                    under: a.summary_on(&cfg.track, TrackRegion::Under),
                    ahead: a.summary_on(&cfg.track, TrackRegion::Ahead),
                },
            ))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ssde_reference_is_the_footholds_surface_on_the_walked_strip_only() {
        // Footholds every 0.05 s for 80 s along y = ±0.15 m at 0.3 m/s, on the plane
        // z = 0.1 x + 0.02 y + 0.3. With the default windows (50 s, a start every 25 s) the
        // windows start at 0 and 25 s, the last stretched to 80 s.
        let plane = |x: f64, y: f64| 0.1 * x + 0.02 * y + 0.3;
        let footholds: Vec<Foothold> = (0..1600)
            .map(|k| {
                let t = k as f64 * 0.05;
                let (x, y) = (0.3 * t, if k % 2 == 0 { 0.15 } else { -0.15 });
                Foothold {
                    leg: spf_footholds::Leg::LF,
                    index: k,
                    stamp: Stamp((t * 1e9) as i64),
                    position_odom: [x, y, plane(x, y)],
                }
            })
            .collect();
        let ssde = SsdeMaps::build(&footholds, "odom", &SsdeReference::default()).unwrap();
        let starts: Vec<Stamp> = ssde.local.maps.iter().map(|m| m.start).collect();
        assert_eq!(starts, vec![Stamp(0), Stamp(25_000_000_000)]);
        let maps: Vec<&GridMap> = ssde.local.maps.iter().map(|m| &m.surface.map).collect();
        let at = |t_s: f64| ssde.at(Stamp((t_s * 1e9) as i64)).unwrap();
        assert!(
            std::ptr::eq(at(-1.0), maps[0]),
            "before the first window: the first map"
        );
        assert!(std::ptr::eq(at(24.9), maps[0]));
        assert!(std::ptr::eq(at(25.0), maps[1]));
        assert!(std::ptr::eq(at(79.0), maps[1]));
        // NaN outside the map (it covers its window's footholds and a margin) as off the strip.
        let height = |g: &GridMap, x: f64, y: f64| {
            g.cell_of(x, y).map_or(f64::NAN, |(r, c)| {
                f64::from(g.layer("elevation").unwrap()[r * g.cols + c])
            })
        };
        // On the strip: the plane, to the GP's accuracy on a plane sampled every 1.5 cm (1 cm;
        // the cell's own offset from the sample points is at most half a cell of the 0.1 slope).
        for (t, x) in [(10.0, 4.0), (30.0, 12.0), (60.0, 20.0)] {
            let g = at(t);
            let (r, c) = g.cell_of(x, 0.0).unwrap();
            let [cx, cy] = g.cell_center(r, c);
            let z = height(g, x, 0.0);
            assert!(
                (z - plane(cx, cy)).abs() < 0.01,
                "t {t}, x {x}: {z} vs {}",
                plane(cx, cy)
            );
        }
        // 0.6 m to the side (inside the map's 0.5 m padding of the footholds' ±0.15 m) the
        // posterior variance is far above τ_max = 0.03 m²: not scored.
        let g = at(10.0);
        assert!(g.cell_of(4.0, 0.6).is_some(), "inside the map");
        assert!(height(g, 4.0, 0.6).is_nan());
        let lax = SsdeReference {
            max_variance_m2: 10.0,
            ..SsdeReference::default()
        };
        let all = SsdeMaps::build(&footholds, "odom", &lax).unwrap();
        assert!(
            height(&all.local.maps[0].surface.map, 4.0, 0.6).is_finite(),
            "predicted, only masked"
        );
        // A window's map holds only its own footholds: the first ends at 50 s (x = 15 m).
        assert!(height(at(10.0), 22.0, 0.0).is_nan());
    }
}
