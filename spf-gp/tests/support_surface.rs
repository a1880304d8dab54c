//! The tiled support surface: merge rules, unknown cells, determinism, reference mode.

use spf_gp::surface::{TileAnchor, UnknownVariance, VarianceKind};
use spf_gp::{
    ExactGp, FootholdGrid, GpConfig, HyperParameters, MergeRule, Result, SupportSurface,
    TiledGpConfig,
};
use spf_types::GridMap;

fn value(map: &GridMap, layer: &str, x: f64, y: f64) -> f32 {
    let (r, c) = map.cell_of(x, y).expect("inside the map");
    map.layer(layer).expect("layer")[r * map.cols + c]
}

/// A seeded LCG (Numerical Recipes constants) so the tests need no RNG crate.
struct Lcg(u64);
impl Lcg {
    fn next_f64(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Footholds of a walk along a gentle curve, heights from a smooth function.
fn walk(n: usize, seed: u64) -> Vec<[f64; 3]> {
    let mut rng = Lcg(seed);
    (0..n)
        .map(|i| {
            let s = 0.06 * i as f64;
            let side = if i % 2 == 0 { 0.18 } else { -0.18 };
            let x = s + 0.02 * rng.next_f64();
            let y = 0.3 * (0.4 * s).sin() + side + 0.02 * rng.next_f64();
            [x, y, truth(x, y)]
        })
        .collect()
}

fn truth(x: f64, y: f64) -> f64 {
    0.3 * (0.5 * x).sin() + 0.1 * (0.8 * y).cos()
}

/// Hand-made example: 1 m cells, 2-cell tiles at stride 1, radius 0 (only occupied cells are
/// predicted). Cells (0,0), (1,0), (2,0) hold heights 1, 2, 4. Tiles (edge 2, origins on the
/// integer lattice) containing cell (1, 0) have x-origin 0 (data {(0,0), (1,0)}) or 1 (data
/// {(1,0), (2,0)}), each twice (y-origins −1 and 0). Expected values come from fitting
/// `ExactGp` on exactly those data sets and applying the paper's mean/max rule by hand.
#[test]
fn merge_is_mean_of_means_and_max_of_variances() -> Result<()> {
    let gp = GpConfig {
        length_scale_m: 1.0,
        signal_variance_m2: 1.0,
        // Large noise: each tile smooths its two heights differently, so the merge is visible.
        noise_variance_m2: 0.3,
        ..GpConfig::default()
    };
    let cfg = TiledGpConfig {
        resolution_m: 1.0,
        tile_size_m: 2.0,
        tile_stride_m: 1.0,
        predict_radius_m: 0.0,
        pad_m: 1.0,
        gp,
        ..TiledGpConfig::default()
    };
    let footholds = [[0.5, 0.5, 1.0], [1.5, 0.5, 2.0], [2.5, 0.5, 4.0]];
    let s = SupportSurface::build(&footholds, &cfg)?;
    // Tile x-origins −1, 0, 1, 2 × y-origins −1, 0.
    assert_eq!(s.stats.tiles, 8);
    assert_eq!(s.stats.cells_predicted, 3);

    // Tile-local coordinates: cell centres relative to the tile corner (the kernel is stationary,
    // so the frame does not matter).
    let a = ExactGp::fit(&[[0.5, 0.5], [1.5, 0.5]], &[1.0, 2.0], &gp)?; // x-origin 0
    let b = ExactGp::fit(&[[0.5, 0.5], [1.5, 0.5]], &[2.0, 4.0], &gp)?; // x-origin 1
    let lone = ExactGp::fit(&[[1.5, 0.5]], &[1.0], &gp)?; // x-origin −1: only cell (0, 0)
    let pa = a.predict(&[[0.5, 0.5], [1.5, 0.5]])?;
    let pb = b.predict(&[[0.5, 0.5], [1.5, 0.5]])?;
    let pl = lone.predict(&[[1.5, 0.5]])?;

    // Cell (1, 0): in A at local x 1.5, in B at local x 0.5.
    let mean = 0.5 * (pa.mean_m[1] + pb.mean_m[0]);
    let var = pa.variance_m2[1].max(pb.variance_m2[0]);
    assert!((f64::from(value(&s.map, "elevation", 1.5, 0.5)) - mean).abs() < 1e-6);
    assert!((f64::from(value(&s.map, "variance", 1.5, 0.5)) - var).abs() < 1e-7);
    // Cell (0, 0): lone tile and A (local x 0.5).
    let mean0 = 0.5 * (pl.mean_m[0] + pa.mean_m[0]);
    let var0 = pl.variance_m2[0].max(pa.variance_m2[0]);
    assert!((f64::from(value(&s.map, "elevation", 0.5, 0.5)) - mean0).abs() < 1e-6);
    assert!((f64::from(value(&s.map, "variance", 0.5, 0.5)) - var0).abs() < 1e-7);
    // The mean rule differs from either tile alone (the example is not degenerate).
    assert!((pa.mean_m[1] - pb.mean_m[0]).abs() > 0.1);

    // Reference merge: the cell's own height is one more vote; the variance of the last tile in
    // (y-origin, x-origin) order wins: for cell (1, 0) that is tile (0, 1) = B.
    let r = SupportSurface::build(
        &footholds,
        &TiledGpConfig {
            merge: MergeRule::Reference,
            ..cfg.clone()
        },
    )?;
    let mean_ref = (2.0 * pa.mean_m[1] + 2.0 * pb.mean_m[0] + 2.0) / 5.0;
    assert!((f64::from(value(&r.map, "elevation", 1.5, 0.5)) - mean_ref).abs() < 1e-6);
    assert!((f64::from(value(&r.map, "variance", 1.5, 0.5)) - pb.variance_m2[0]).abs() < 1e-7);
    Ok(())
}

#[test]
fn cells_beyond_the_radius_stay_nan() -> Result<()> {
    let footholds = walk(200, 7);
    let cfg = TiledGpConfig {
        pad_m: 1.0,
        ..TiledGpConfig::default()
    };
    let s = SupportSurface::build(&footholds, &cfg)?;
    let grid = FootholdGrid::from_footholds(&footholds, cfg.resolution_m)?;
    let map = &s.map;
    let elev = map.layer("elevation").expect("elevation");
    let var = map.layer("variance").expect("variance");
    let mut predicted = 0;
    for r in 0..map.rows {
        for c in 0..map.cols {
            let [x, y] = map.cell_center(r, c);
            // Distance to the nearest occupied cell centre, brute force.
            let d = grid
                .cells()
                .iter()
                .map(|g| {
                    let [gx, gy] = grid.cell_center(g.ix, g.iy);
                    ((gx - x).powi(2) + (gy - y).powi(2)).sqrt()
                })
                .fold(f64::INFINITY, f64::min);
            let k = r * map.cols + c;
            if d <= cfg.predict_radius_m + 1e-9 {
                assert!(
                    elev[k].is_finite() && var[k].is_finite(),
                    "cell ({r}, {c}) at {d} m"
                );
                predicted += 1;
            } else {
                assert!(
                    elev[k].is_nan() && var[k].is_nan(),
                    "cell ({r}, {c}) at {d} m"
                );
            }
        }
    }
    assert_eq!(predicted, s.stats.cells_predicted);
    assert!(predicted > grid.len());
    Ok(())
}

#[test]
fn surface_follows_a_smooth_ground() -> Result<()> {
    let footholds = walk(300, 11);
    let s = SupportSurface::build(&footholds, &TiledGpConfig::default())?;
    let map = &s.map;
    let elev = map.layer("elevation").expect("elevation");
    let var = map.layer("variance").expect("variance");
    let (mut se, mut n) = (0.0, 0usize);
    for r in 0..map.rows {
        for c in 0..map.cols {
            let k = r * map.cols + c;
            if elev[k].is_nan() {
                continue;
            }
            let [x, y] = map.cell_center(r, c);
            se += (f64::from(elev[k]) - truth(x, y)).powi(2);
            n += 1;
            // Paper eq. 2: v* ≥ σₙ² everywhere and ≤ σ_f² + σₙ².
            assert!(f64::from(var[k]) >= 0.015f64.powi(2) * 0.999);
            assert!(f64::from(var[k]) <= 1.0 + 0.015f64.powi(2) + 1e-6);
        }
    }
    let rmse = (se / n as f64).sqrt();
    // The ground changes by ≤ 0.15 m/m and footholds lie within 0.25 m of every predicted cell
    // on the track; a 5 cm RMSE bound leaves room for extrapolation at the radius edge.
    assert!(rmse < 0.05, "RMSE {rmse} m over {n} cells");
    assert_eq!(s.stats.tiles_failed, 0);
    Ok(())
}

#[test]
fn output_is_identical_for_any_thread_count() -> Result<()> {
    let footholds = walk(250, 3);
    let cfg = TiledGpConfig::default();
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("pool")
            .install(|| SupportSurface::build(&footholds, &cfg))
    };
    let one = run(1)?;
    let three = run(3)?;
    assert_eq!(one.map.layers.len(), 2);
    for ((n1, a), (n3, b)) in one.map.layers.iter().zip(&three.map.layers) {
        assert_eq!(n1, n3);
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(a), bits(b), "layer {n1}");
    }
    Ok(())
}

/// Reference mode against the closed form of notes A4 ("Degenerate behaviour"), computed here
/// independently by brute force over the reference's tiles: occupied cell → its own height (std
/// 1e-5); other cells within 5 cells → average of the mean heights of the tiles (10 × 10 cells,
/// origins every 2 cells from the padded corner) that contain it and hold a foothold (std 1);
/// everything else NaN with std 2 (= 2 · max std).
#[test]
fn reference_mode_reproduces_the_closed_form() -> Result<()> {
    let footholds = walk(120, 5);
    let cfg = TiledGpConfig::reference_compat();
    let s = SupportSurface::build(&footholds, &cfg)?;
    let grid = FootholdGrid::from_footholds(&footholds, 0.1)?;
    let b = grid.bounds().expect("non-empty");
    let (x0, y0) = (b.min_ix - 20, b.min_iy - 20); // padded corner, notes A3
    let map = &s.map;
    assert_eq!(map.origin_xy_m, [x0 as f64 * 0.1, y0 as f64 * 0.1]);
    let elev = map.layer("elevation").expect("elevation");
    let var = map.layer("variance").expect("variance");
    let tile_mean = |ox: i64, oy: i64| -> Option<f64> {
        let hs: Vec<f64> = grid
            .cells()
            .iter()
            .filter(|c| c.ix >= ox && c.ix < ox + 10 && c.iy >= oy && c.iy < oy + 10)
            .map(|c| c.height_m)
            .collect();
        (!hs.is_empty()).then(|| hs.iter().sum::<f64>() / hs.len() as f64)
    };
    let mut checked = [0usize; 3];
    for r in 0..map.rows {
        for c in 0..map.cols {
            let (ix, iy) = (x0 + c as i64, y0 + r as i64);
            let k = r * map.cols + c;
            let near = grid
                .cells()
                .iter()
                .any(|g| (g.ix - ix).pow(2) + (g.iy - iy).pow(2) <= 25);
            if let Some(h) = grid.height_at(ix, iy) {
                assert!((f64::from(elev[k]) - h).abs() < 1e-6);
                assert!((f64::from(var[k]).sqrt() - 1e-5).abs() < 1e-8);
                checked[0] += 1;
            } else if near {
                let mut means = Vec::new();
                for oy in (iy - 9..=iy).filter(|o| (o - y0) % 2 == 0) {
                    for ox in (ix - 9..=ix).filter(|o| (o - x0) % 2 == 0) {
                        means.extend(tile_mean(ox, oy));
                    }
                }
                let want = means.iter().sum::<f64>() / means.len() as f64;
                assert!((f64::from(elev[k]) - want).abs() < 1e-6, "({ix}, {iy})");
                assert!((var[k] - 1.0).abs() < 1e-6);
                checked[1] += 1;
            } else {
                assert!(elev[k].is_nan());
                assert!((var[k] - 4.0).abs() < 1e-6); // (2 · max std 1.0)²
                checked[2] += 1;
            }
        }
    }
    assert!(checked.iter().all(|&n| n > 0), "{checked:?}");
    assert_eq!(cfg.variance, VarianceKind::Latent);
    assert_eq!(cfg.tile_anchor, TileAnchor::MapCorner);
    assert_eq!(cfg.unknown_variance, UnknownVariance::ReferenceTwiceMaxStd);
    Ok(())
}

#[test]
fn fitted_hyper_parameters_run_and_differ_from_the_start() -> Result<()> {
    let footholds = walk(150, 9);
    let global = SupportSurface::build(
        &footholds,
        &TiledGpConfig {
            hyper_parameters: HyperParameters::FitGlobal,
            ..TiledGpConfig::default()
        },
    )?;
    assert_ne!(global.stats.gp, GpConfig::default());
    assert!(global.stats.cells_predicted > 0);
    let per_tile = SupportSurface::build(
        &footholds,
        &TiledGpConfig {
            hyper_parameters: HyperParameters::FitPerTile,
            tile_size_m: 1.0,
            tile_stride_m: 0.5,
            ..TiledGpConfig::default()
        },
    )?;
    assert!(per_tile.stats.tiles_fitted > 0);
    assert_eq!(per_tile.stats.cells_predicted, global.stats.cells_predicted);
    Ok(())
}

#[test]
fn config_reads_from_toml_with_defaults() {
    let cfg: TiledGpConfig =
        toml::from_str("tile_size_m = 2.0\nmerge = \"reference\"\n[gp]\nlength_scale_m = 0.8\n")
            .expect("valid toml");
    assert_eq!(cfg.tile_size_m, 2.0);
    assert_eq!(cfg.merge, MergeRule::Reference);
    assert_eq!(cfg.gp.length_scale_m, 0.8);
    assert_eq!(
        cfg.gp.noise_variance_m2,
        GpConfig::default().noise_variance_m2
    );
    assert!(toml::from_str::<TiledGpConfig>("tile_sise_m = 2.0").is_err());
}

#[test]
fn bad_configs_are_rejected() {
    let pts = walk(10, 1);
    for cfg in [
        TiledGpConfig {
            resolution_m: 0.0,
            ..TiledGpConfig::default()
        },
        TiledGpConfig {
            tile_stride_m: 2.0,
            ..TiledGpConfig::default()
        },
        TiledGpConfig {
            predict_radius_m: f64::NAN,
            ..TiledGpConfig::default()
        },
    ] {
        assert!(SupportSurface::build(&pts, &cfg).is_err(), "{cfg:?}");
    }
    assert!(SupportSurface::build(&[], &TiledGpConfig::default()).is_err());
}

/// Global fitting on a walk whose heights carry uniform noise of ±1 cm (std 0.01/√3 = 5.8 mm):
/// the fitted noise std lands near it.
#[test]
fn global_fit_recovers_the_foothold_noise() -> Result<()> {
    let mut rng = Lcg(99);
    let footholds: Vec<[f64; 3]> = walk(400, 13)
        .into_iter()
        .map(|[x, y, z]| [x, y, z + 0.01 * (2.0 * rng.next_f64() - 1.0)])
        .collect();
    let s = SupportSurface::build(
        &footholds,
        &TiledGpConfig {
            hyper_parameters: HyperParameters::FitGlobal,
            ..TiledGpConfig::default()
        },
    )?;
    let noise_std = s.stats.gp.noise_variance_m2.sqrt();
    assert!((0.004..0.008).contains(&noise_std), "{:?}", s.stats.gp);
    Ok(())
}
