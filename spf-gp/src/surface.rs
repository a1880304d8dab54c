//! The tiled GP support surface (paper III-B.2; reference notes A4): many small GPs on
//! overlapping tiles of the foothold grid, merged into one [`GridMap`].

use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use spf_types::GridMap;

use crate::config::GpConfig;
use crate::error::{GpError, Result, check_non_negative, check_positive};
use crate::exact::ExactGp;
use crate::grid::{FootholdGrid, MapFrame};
use crate::kernel::GridRbf;
use crate::likelihood::{HyperFitConfig, fit_hyperparameters};

/// Where the GP hyper-parameters come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HyperParameters {
    /// [`TiledGpConfig::gp`] as given (default).
    #[default]
    Fixed,
    /// One set for the whole map, maximising the summed log marginal likelihood of a
    /// non-overlapping tiling (tile = `tile_size_m`, stride = `tile_size_m`), so every occupied
    /// cell counts once.
    FitGlobal,
    /// Fitted for every tile on its own data (the 2022 reference did this), starting from
    /// [`TiledGpConfig::gp`]; tiles with fewer than `fit.min_cells_per_tile_fit` cells keep the
    /// start values.
    FitPerTile,
}

/// How overlapping tile predictions are merged into a cell.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MergeRule {
    /// Paper III-B.2: elevation = mean of the tiles' predicted means, variance = maximum of their
    /// variances (default).
    #[default]
    MeanMax,
    /// Reference code (notes A4 step 6): the cell's own foothold height counts as one more vote in
    /// the elevation average, and the variance of the last tile in (y-origin, x-origin) order wins.
    Reference,
}

/// Which variance goes into the `variance` layer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VarianceKind {
    /// Paper eq. 2: `v* = k* + σₙ² − kᵀ(K + σₙ²I)⁻¹k` (default).
    #[default]
    Predictive,
    /// The latent surface only (no `σₙ²`), as the reference's sklearn `predict(return_std)`.
    Latent,
}

/// Where the tile lattice is anchored.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TileAnchor {
    /// Tile origins at global cell indices that are multiples of the stride, so a tile's result
    /// does not depend on how far the footholds extend (default).
    #[default]
    Global,
    /// Tile origins counted from the map's corner cell (the reference's array index 0).
    MapCorner,
}

/// What the `variance` layer holds where nothing was predicted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum UnknownVariance {
    /// NaN, like the elevation (default).
    #[default]
    Nan,
    /// The reference's fill (notes A4 step 7): std = max + (max − min) of the std layer with min
    /// = 0, i.e. twice the largest std, stored squared (4 × the largest variance).
    ReferenceTwiceMaxStd,
}

/// Layout and model of the tiled support surface.
///
/// Defaults: tile 1 m, stride 0.2 m, prediction radius 0.5 m and 0.1 m cells are the reference's
/// current layout (notes A3–A4: 10-cell tiles, stride 2 cells, disc of 5 cells); the GP is
/// [`GpConfig::default`] (0.5 m length scale, unit signal variance, 1.5 cm noise std); merge,
/// variance and anchor follow the paper.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TiledGpConfig {
    /// Frame of the footholds and of the output map.
    pub frame_id: String,
    /// Grid cell edge, metres.
    pub resolution_m: f64,
    /// Tile edge, metres (rounded to whole cells).
    pub tile_size_m: f64,
    /// Distance between neighbouring tile origins, metres (rounded to whole cells).
    pub tile_stride_m: f64,
    /// Only cells whose centre lies within this distance of an occupied cell's centre are
    /// predicted; all others stay NaN (unknown), metres.
    pub predict_radius_m: f64,
    /// Margin of the output map around the occupied cells, metres (≥ `predict_radius_m` keeps
    /// every predicted cell inside).
    pub pad_m: f64,
    /// Tiles with fewer occupied cells are not fitted.
    pub min_cells_per_tile: usize,
    /// GP hyper-parameters (fixed, or the start of a fit).
    pub gp: GpConfig,
    /// Fixed or fitted hyper-parameters.
    pub hyper_parameters: HyperParameters,
    /// Settings of the hyper-parameter fit.
    pub fit: HyperFitConfig,
    /// How overlapping predictions merge.
    pub merge: MergeRule,
    /// Predictive or latent variance.
    pub variance: VarianceKind,
    /// Tile lattice anchor.
    pub tile_anchor: TileAnchor,
    /// Variance fill for unpredicted cells.
    pub unknown_variance: UnknownVariance,
    /// Largest map accepted, cells.
    pub max_cells: usize,
}

impl Default for TiledGpConfig {
    fn default() -> Self {
        TiledGpConfig {
            frame_id: "odom".into(),
            resolution_m: 0.1,
            tile_size_m: 1.0,
            tile_stride_m: 0.2,
            predict_radius_m: 0.5,
            pad_m: 0.5,
            min_cells_per_tile: 1,
            gp: GpConfig::default(),
            hyper_parameters: HyperParameters::Fixed,
            fit: HyperFitConfig::default(),
            merge: MergeRule::MeanMax,
            variance: VarianceKind::Predictive,
            tile_anchor: TileAnchor::Global,
            unknown_variance: UnknownVariance::Nan,
            max_cells: 64 << 20,
        }
    }
}

impl TiledGpConfig {
    /// The reference code's current behaviour (notes A3–A4, quirks G1–G2), for comparison only:
    /// RBF length scale 1e-5 *cells* (1e-6 m at 0.1 m cells) with unit amplitude and only
    /// sklearn's `alpha = 1e-10` as noise, which makes `K = I`, so each tile predicts its own
    /// foothold heights at occupied cells (std 1e-5) and the tile's mean height elsewhere
    /// (std 1); latent variance; the reference merge; 2 m padding with tiles counted from the
    /// padded corner; unpredicted variance = (2 · max std)². The elevation matches the
    /// reference's `GPMap`, the square root of the variance its `Confidence` (except that the
    /// reference also treats a true height of exactly 0 m as empty).
    pub fn reference_compat() -> Self {
        TiledGpConfig {
            resolution_m: 0.1,
            tile_size_m: 1.0,
            tile_stride_m: 0.2,
            predict_radius_m: 0.5,
            pad_m: 2.0,
            min_cells_per_tile: 1,
            gp: GpConfig {
                length_scale_m: 1e-5 * 0.1,
                signal_variance_m2: 1.0,
                noise_variance_m2: 0.0,
                jitter_m2: 1e-10,
                max_jitter_m2: 1e-10,
            },
            hyper_parameters: HyperParameters::Fixed,
            merge: MergeRule::Reference,
            variance: VarianceKind::Latent,
            tile_anchor: TileAnchor::MapCorner,
            unknown_variance: UnknownVariance::ReferenceTwiceMaxStd,
            ..TiledGpConfig::default()
        }
    }

    /// Check every field once.
    ///
    /// # Errors
    /// [`GpError::InvalidParameter`] naming the first bad field.
    pub fn validate(&self) -> Result<()> {
        check_positive("resolution_m", self.resolution_m, "finite and > 0 m")?;
        check_positive("tile_size_m", self.tile_size_m, "finite and > 0 m")?;
        check_positive("tile_stride_m", self.tile_stride_m, "finite and > 0 m")?;
        check_non_negative(
            "predict_radius_m",
            self.predict_radius_m,
            "finite and >= 0 m",
        )?;
        check_non_negative("pad_m", self.pad_m, "finite and >= 0 m")?;
        let cells = |m: f64| (m / self.resolution_m).round();
        if cells(self.tile_size_m) < 1.0 {
            return Err(GpError::InvalidParameter {
                name: "tile_size_m",
                value: self.tile_size_m,
                expected: ">= one cell",
            });
        }
        if cells(self.tile_stride_m) < 1.0 {
            return Err(GpError::InvalidParameter {
                name: "tile_stride_m",
                value: self.tile_stride_m,
                expected: ">= one cell",
            });
        }
        if self.tile_stride_m > self.tile_size_m {
            return Err(GpError::InvalidParameter {
                name: "tile_stride_m",
                value: self.tile_stride_m,
                expected: "<= tile_size_m (tiles must overlap or touch)",
            });
        }
        if self.min_cells_per_tile == 0 {
            return Err(GpError::InvalidParameter {
                name: "min_cells_per_tile",
                value: 0.0,
                expected: ">= 1",
            });
        }
        self.gp.validate()?;
        if self.hyper_parameters != HyperParameters::Fixed {
            self.fit.validate()?;
        }
        Ok(())
    }

    fn tile_cells(&self) -> i64 {
        (self.tile_size_m / self.resolution_m).round() as i64
    }

    fn stride_cells(&self) -> i64 {
        (self.tile_stride_m / self.resolution_m).round() as i64
    }

    fn pad_cells(&self) -> usize {
        (self.pad_m / self.resolution_m - 1e-9).ceil().max(0.0) as usize
    }

    /// Cell offsets `(dx, dy)` within the prediction radius (centre distance ≤ radius).
    fn disc_offsets(&self) -> Vec<(i64, i64)> {
        let r = self.predict_radius_m / self.resolution_m;
        let reach = (r + 1e-9).floor() as i64;
        let r2 = r * r * (1.0 + 1e-9);
        let mut out = Vec::new();
        for dy in -reach..=reach {
            for dx in -reach..=reach {
                if (dx * dx + dy * dy) as f64 <= r2 {
                    out.push((dx, dy));
                }
            }
        }
        out
    }
}

/// Counts from one surface build.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TileStats {
    /// Tiles with at least `min_cells_per_tile` occupied cells.
    pub tiles: usize,
    /// Tiles skipped because their covariance could not be factorised.
    pub tiles_failed: usize,
    /// Tiles whose own hyper-parameter fit succeeded ([`HyperParameters::FitPerTile`]).
    pub tiles_fitted: usize,
    /// Cells with a predicted elevation.
    pub cells_predicted: usize,
    /// Occupied (foothold) cells.
    pub cells_occupied: usize,
    /// Hyper-parameters used by every tile (fixed or globally fitted); per-tile fits start here.
    pub gp: GpConfig,
}

/// A support-surface map: layers `elevation` (m) and `variance` (m²), NaN = unknown.
#[derive(Debug, Clone, PartialEq)]
pub struct SupportSurface {
    /// The merged map (frame `TiledGpConfig::frame_id`, cell (0, 0) at `origin_xy_m`).
    pub map: GridMap,
    /// Counts from the build.
    pub stats: TileStats,
}

/// Prediction of one tile at its test cells: (map index, mean m, variance m²).
type TileOutput = Vec<(u32, f64, f64)>;

#[derive(Debug, Clone, Copy)]
struct Tile {
    /// Global index of the tile's lower-left cell.
    ox: i64,
    oy: i64,
}

impl SupportSurface {
    /// Bin `footholds` (`[x, y, z]` metres in `cfg.frame_id`) and build the surface.
    ///
    /// # Errors
    /// [`GpError::InvalidParameter`], [`GpError::NonFinite`], [`GpError::NoFootholds`],
    /// [`GpError::MapTooLarge`], and the hyper-parameter fit's errors.
    pub fn build(footholds: &[[f64; 3]], cfg: &TiledGpConfig) -> Result<Self> {
        cfg.validate()?;
        let grid = FootholdGrid::from_footholds(footholds, cfg.resolution_m)?;
        Self::from_grid(&grid, cfg)
    }

    /// Build the surface from an existing grid (its resolution must equal `cfg.resolution_m`).
    ///
    /// # Errors
    /// As [`SupportSurface::build`].
    pub fn from_grid(grid: &FootholdGrid, cfg: &TiledGpConfig) -> Result<Self> {
        cfg.validate()?;
        if (grid.resolution_m() - cfg.resolution_m).abs() > 1e-12 * cfg.resolution_m {
            return Err(GpError::InvalidParameter {
                name: "resolution_m",
                value: grid.resolution_m(),
                expected: "the grid's resolution equal to TiledGpConfig::resolution_m",
            });
        }
        let bounds = grid.bounds().ok_or(GpError::NoFootholds {
            what: "support surface",
        })?;
        let frame = MapFrame::around(&bounds, cfg.pad_cells(), cfg.max_cells)?;
        let n_cells = frame.rows * frame.cols;

        // 1. Occupancy (index into the grid's cells) and the prediction mask (disc dilation).
        let mut occupied = vec![u32::MAX; n_cells];
        let mut mask = vec![false; n_cells];
        let disc = cfg.disc_offsets();
        for (k, c) in grid.cells().iter().enumerate() {
            occupied[frame.index(c.ix, c.iy)] = k as u32;
            for &(dx, dy) in &disc {
                let (ix, iy) = (c.ix + dx, c.iy + dy);
                if inside(&frame, ix, iy) {
                    mask[frame.index(ix, iy)] = true;
                }
            }
        }

        // 2. Tiles holding occupied cells, in (y-origin, x-origin) order.
        let (t, s) = (cfg.tile_cells(), cfg.stride_cells());
        let (ax, ay) = match cfg.tile_anchor {
            TileAnchor::Global => (0, 0),
            TileAnchor::MapCorner => (frame.origin_ix, frame.origin_iy),
        };
        let tiles = tiles_with_cells(grid, t, s, ax, ay, cfg.min_cells_per_tile);

        // 3. Hyper-parameters shared by all tiles.
        let gp = match cfg.hyper_parameters {
            HyperParameters::FitGlobal => {
                let blocks = tiles_with_cells(grid, t, t, ax, ay, 1);
                let sets: Vec<_> = blocks
                    .iter()
                    .map(|tile| {
                        let d = tile_data(grid, &frame, &occupied, &mask, *tile, t);
                        (d.train_xy, d.train_z)
                    })
                    .collect();
                fit_hyperparameters(&sets, &cfg.gp, &cfg.fit)?.config
            }
            HyperParameters::Fixed | HyperParameters::FitPerTile => cfg.gp,
        };

        // 4. One GP per tile, in parallel; results keep tile order. Tile inputs are cell centres,
        //    so the kernel is tabulated over cell offsets once (exact, see `GridRbf`).
        let shared = Shared {
            kernel: GridRbf::new(gp.kernel()?, cfg.resolution_m, t as usize),
            gp,
        };
        let outputs: Vec<(Option<TileOutput>, bool)> = tiles
            .par_iter()
            .map(|tile| {
                let d = tile_data(grid, &frame, &occupied, &mask, *tile, t);
                if cfg.hyper_parameters == HyperParameters::FitPerTile
                    && d.train_z.len() >= cfg.fit.min_cells_per_tile_fit
                {
                    let set = [(d.train_xy.clone(), d.train_z.clone())];
                    match fit_hyperparameters(&set, &gp, &cfg.fit).and_then(|f| {
                        let kernel = GridRbf::new(f.config.kernel()?, cfg.resolution_m, t as usize);
                        Ok(Shared {
                            kernel,
                            gp: f.config,
                        })
                    }) {
                        Ok(own) => return (predict_tile(&d, &own, cfg.variance), true),
                        Err(e) => log::debug!(
                            "tile ({}, {}): keeping start hyper-parameters: {e}",
                            tile.ox,
                            tile.oy
                        ),
                    }
                }
                (predict_tile(&d, &shared, cfg.variance), false)
            })
            .collect();

        // 5. Merge sequentially in tile order (deterministic for any thread count).
        let mut sum = vec![0.0f64; n_cells];
        let mut count = vec![0u32; n_cells];
        let mut var = vec![f64::NAN; n_cells];
        let mut stats = TileStats {
            tiles: tiles.len(),
            tiles_failed: 0,
            tiles_fitted: 0,
            cells_predicted: 0,
            cells_occupied: grid.len(),
            gp,
        };
        for (out, fitted) in &outputs {
            stats.tiles_fitted += usize::from(*fitted);
            let Some(out) = out else {
                stats.tiles_failed += 1;
                continue;
            };
            for &(k, m, v) in out {
                let k = k as usize;
                sum[k] += m;
                count[k] += 1;
                var[k] = match cfg.merge {
                    MergeRule::MeanMax if var[k].is_nan() => v,
                    MergeRule::MeanMax => var[k].max(v),
                    MergeRule::Reference => v,
                };
            }
        }

        let mut map = frame.empty_map(&cfg.frame_id, cfg.resolution_m);
        let mut elevation = vec![f32::NAN; n_cells];
        let mut variance = vec![f32::NAN; n_cells];
        for k in 0..n_cells {
            if count[k] == 0 {
                continue;
            }
            let (mut s, mut c) = (sum[k], f64::from(count[k]));
            if cfg.merge == MergeRule::Reference && occupied[k] != u32::MAX {
                s += grid.cells()[occupied[k] as usize].height_m;
                c += 1.0;
            }
            elevation[k] = (s / c) as f32;
            variance[k] = var[k] as f32;
            stats.cells_predicted += 1;
        }
        if cfg.unknown_variance == UnknownVariance::ReferenceTwiceMaxStd {
            let max = variance
                .iter()
                .filter(|v| !v.is_nan())
                .fold(0.0f32, |a, &b| a.max(b));
            let fill = 4.0 * max;
            for v in variance.iter_mut().filter(|v| v.is_nan()) {
                *v = fill;
            }
        }
        map.add_layer("elevation").copy_from_slice(&elevation);
        map.add_layer("variance").copy_from_slice(&variance);
        Ok(SupportSurface { map, stats })
    }

    /// The map, dropping the counts.
    pub fn into_map(self) -> GridMap {
        self.map
    }
}

#[inline]
fn inside(frame: &MapFrame, ix: i64, iy: i64) -> bool {
    ix >= frame.origin_ix
        && iy >= frame.origin_iy
        && ((ix - frame.origin_ix) as usize) < frame.cols
        && ((iy - frame.origin_iy) as usize) < frame.rows
}

/// Origins of the tiles (edge `t`, lattice `anchor + stride·ℤ`) containing at least `min_cells`
/// occupied cells, sorted by `(oy, ox)`.
fn tiles_with_cells(
    grid: &FootholdGrid,
    t: i64,
    stride: i64,
    ax: i64,
    ay: i64,
    min_cells: usize,
) -> Vec<Tile> {
    let mut keys: Vec<(i64, i64)> = Vec::new();
    for c in grid.cells() {
        let last_ox = ax + (c.ix - ax).div_euclid(stride) * stride;
        let last_oy = ay + (c.iy - ay).div_euclid(stride) * stride;
        let mut oy = last_oy;
        while oy > c.iy - t {
            let mut ox = last_ox;
            while ox > c.ix - t {
                keys.push((oy, ox));
                ox -= stride;
            }
            oy -= stride;
        }
    }
    keys.sort_unstable();
    let mut tiles = Vec::new();
    let mut k = 0;
    while k < keys.len() {
        let mut j = k;
        while j < keys.len() && keys[j] == keys[k] {
            j += 1;
        }
        if j - k >= min_cells {
            tiles.push(Tile {
                ox: keys[k].1,
                oy: keys[k].0,
            });
        }
        k = j;
    }
    tiles
}

/// Training and test data of one tile, positions in metres relative to the tile's corner.
struct TileData {
    train_xy: Vec<[f64; 2]>,
    train_z: Vec<f64>,
    test_xy: Vec<[f64; 2]>,
    test_index: Vec<u32>,
}

fn tile_data(
    grid: &FootholdGrid,
    frame: &MapFrame,
    occupied: &[u32],
    mask: &[bool],
    tile: Tile,
    t: i64,
) -> TileData {
    let res = grid.resolution_m();
    let cells = (t * t) as usize;
    let mut d = TileData {
        train_xy: Vec::with_capacity(cells.min(64)),
        train_z: Vec::with_capacity(cells.min(64)),
        test_xy: Vec::with_capacity(cells),
        test_index: Vec::with_capacity(cells),
    };
    for iy in tile.oy..tile.oy + t {
        for ix in tile.ox..tile.ox + t {
            if !inside(frame, ix, iy) {
                continue;
            }
            let k = frame.index(ix, iy);
            let xy = [
                ((ix - tile.ox) as f64 + 0.5) * res,
                ((iy - tile.oy) as f64 + 0.5) * res,
            ];
            if occupied[k] != u32::MAX {
                d.train_xy.push(xy);
                d.train_z.push(grid.cells()[occupied[k] as usize].height_m);
            }
            if mask[k] {
                d.test_xy.push(xy);
                d.test_index.push(k as u32);
            }
        }
    }
    d
}

/// Hyper-parameters of a tile and their tabulated kernel.
struct Shared {
    kernel: GridRbf,
    gp: GpConfig,
}

/// `None` when the tile's covariance cannot be factorised (counted, not an error).
fn predict_tile(d: &TileData, s: &Shared, kind: VarianceKind) -> Option<TileOutput> {
    let fitted = match ExactGp::fit_with_kernel(
        &d.train_xy,
        &d.train_z,
        &s.kernel,
        s.gp.noise_variance_m2,
        s.gp.jitter_m2,
        s.gp.max_jitter_m2,
    ) {
        Ok(g) => g,
        Err(e) => {
            log::debug!("tile skipped: {e}");
            return None;
        }
    };
    let p = fitted.predict(&d.test_xy).ok()?;
    let var = match kind {
        VarianceKind::Predictive => &p.variance_m2,
        VarianceKind::Latent => &p.latent_variance_m2,
    };
    Some(
        d.test_index
            .iter()
            .zip(p.mean_m.iter().zip(var))
            .map(|(&k, (&m, &v))| (k, m, v))
            .collect(),
    )
}
