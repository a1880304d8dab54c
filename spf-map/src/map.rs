//! The robot-centric grid: storage, re-centring and the [`GridMap`](spf_types::GridMap) output (reference notes E1,
//! E5).

use spf_types::{GridMap, Stamp};

use crate::config::ElevationMapConfig;
use crate::error::{MapError, Result};
use crate::traversability::LearnedTraversability;

/// One cell of the map. Heights are relative to the map-centre height `c_z`, as in the
/// reference, so they stay small wherever the robot is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Cell {
    /// Height relative to `c_z`, m.
    pub h: f64,
    /// Height variance, m².
    pub v: f64,
    /// Validity in [0, 1]; the cell is known where ≥ 0.5.
    pub valid: f64,
    /// Upper bound of the height relative to `c_z`, m (meaningful where `is_ub` or valid).
    pub ub: f64,
    /// The upper bound comes from clean-up rays (the cell was never measured directly).
    pub is_ub: bool,
    /// Stamp of the last fusion into this cell, ns; [`Cell::NEVER`] if none (a sentinel instead
    /// of an `Option` keeps the cell at 40 bytes, which the per-scan pass over all cells feels).
    pub last_update_ns: i64,
}

impl Cell {
    /// `last_update_ns` of a cell never fused.
    pub(crate) const NEVER: i64 = i64::MIN;

    /// Stamp of the last fusion, if any.
    pub(crate) fn last_update(&self) -> Option<i64> {
        (self.last_update_ns != Cell::NEVER).then_some(self.last_update_ns)
    }

    pub(crate) fn empty(initial_variance: f64) -> Self {
        Cell {
            h: 0.0,
            v: initial_variance,
            valid: 0.0,
            ub: 0.0,
            is_ub: false,
            last_update_ns: Cell::NEVER,
        }
    }

    /// Reset height, variance and validity (the reference's reset; upper bound and time stay).
    pub(crate) fn reset(&mut self, initial_variance: f64) {
        self.h = 0.0;
        self.v = initial_variance;
        self.valid = 0.0;
    }

    pub(crate) fn is_valid(&self) -> bool {
        self.valid >= 0.5
    }
}

/// Reusable per-update buffers (no allocation per scan once warm).
#[derive(Debug, Default, Clone)]
pub(crate) struct Scratch {
    pub gated: Vec<crate::fusion::Gated>,
    pub starts: Vec<u32>,
    pub sorted: Vec<crate::fusion::Gated>,
}

/// A robot-centric 2.5-D elevation map (reference notes E1–E5), deterministic on the CPU.
///
/// The map is a square of `n = cells_per_side()` cells centred on `c = (c_x, c_y)`, which always
/// lies on the world grid (`c = k · resolution` for integer `k`), so [`move_to`](Self::move_to)
/// shifts by whole cells and never resamples. Cell `(row, col)` (row along +y, col along +x, the
/// [`GridMap`] convention) covers `x ∈ c_x + [col − n/2, col − n/2 + 1) · res`, and likewise
/// for y with `row`.
#[derive(Debug, Clone)]
pub struct ElevationMap {
    pub(crate) cfg: ElevationMapConfig,
    pub(crate) n: usize,
    pub(crate) center_cell: [i64; 2],
    pub(crate) center_z_m: f64,
    pub(crate) cells: Vec<Cell>,
    pub(crate) learned: Option<(LearnedTraversability, Vec<f32>)>,
    pub(crate) last_stamp: Option<Stamp>,
    pub(crate) scratch: Scratch,
}

impl ElevationMap {
    /// An empty map centred at the origin of `cfg.frame_id`.
    pub fn new(cfg: ElevationMapConfig) -> Result<Self> {
        cfg.validate()?;
        let n = cfg.cells_per_side();
        let cells = vec![Cell::empty(cfg.initial_variance); n * n];
        Ok(ElevationMap {
            cfg,
            n,
            center_cell: [0, 0],
            center_z_m: 0.0,
            cells,
            learned: None,
            last_stamp: None,
            scratch: Scratch::default(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &ElevationMapConfig {
        &self.cfg
    }

    /// Cells per side.
    pub fn cells_per_side(&self) -> usize {
        self.n
    }

    /// Map centre `(c_x, c_y, c_z)` in the map frame, m.
    pub fn center_m(&self) -> [f64; 3] {
        [
            self.center_cell[0] as f64 * self.cfg.resolution_m,
            self.center_cell[1] as f64 * self.cfg.resolution_m,
            self.center_z_m,
        ]
    }

    /// Corner of cell (0, 0) with the smallest x and y, m (the [`GridMap`] origin).
    pub fn origin_xy_m(&self) -> [f64; 2] {
        let [cx, cy, _] = self.center_m();
        let half = self.n as f64 * 0.5 * self.cfg.resolution_m;
        [cx - half, cy - half]
    }

    /// Stamp of the last update, if any.
    pub fn last_stamp(&self) -> Option<Stamp> {
        self.last_stamp
    }

    /// Cell `(row, col)` containing the map-frame point `(x, y)`, or `None` outside the map.
    pub fn cell_of(&self, x_m: f64, y_m: f64) -> Option<(usize, usize)> {
        let [cx, cy, _] = self.center_m();
        let half = self.n as f64 * 0.5;
        let col = ((x_m - cx) / self.cfg.resolution_m + half).floor();
        let row = ((y_m - cy) / self.cfg.resolution_m + half).floor();
        let n = self.n as f64;
        (col >= 0.0 && row >= 0.0 && col < n && row < n).then_some((row as usize, col as usize))
    }

    /// Height (map frame, m) and variance (m²) of the cell containing `(x, y)`, if known.
    pub fn height_at(&self, x_m: f64, y_m: f64) -> Option<(f64, f64)> {
        let (r, c) = self.cell_of(x_m, y_m)?;
        let cell = &self.cells[r * self.n + c];
        cell.is_valid()
            .then_some((cell.h + self.center_z_m, cell.v))
    }

    /// Use a learned traversability model (notes E7): it is re-evaluated after every update, feeds
    /// the drift-compensation inlier test and adds a `traversability` layer to
    /// [`grid_map`](Self::grid_map). `None` removes it (every cell then counts as traversable).
    pub fn set_traversability_model(&mut self, model: Option<LearnedTraversability>) {
        self.learned = model.map(|m| {
            let t = m.evaluate_map(self);
            (m, t)
        });
    }

    /// Re-centre on the robot (notes E1 `move_to`): the centre moves by
    /// `k = round((p_xy − c_xy) / res)` whole cells, cells keep their world position, newly
    /// exposed cells start empty; `c_z = p_z` and stored heights are re-referenced to it.
    pub fn move_to(&mut self, robot_xyz_m: [f64; 3]) -> Result<()> {
        if robot_xyz_m.iter().any(|v| !v.is_finite()) {
            return Err(MapError::NonFinite {
                name: "robot_xyz_m",
                value: robot_xyz_m.to_vec(),
            });
        }
        let res = self.cfg.resolution_m;
        let kx = (robot_xyz_m[0] / res - self.center_cell[0] as f64).round() as i64;
        let ky = (robot_xyz_m[1] / res - self.center_cell[1] as f64).round() as i64;
        let dz = robot_xyz_m[2] - self.center_z_m;
        let n = self.n as i64;
        let empty = Cell::empty(self.cfg.initial_variance);
        if kx != 0 || ky != 0 {
            let mut shifted = vec![empty; self.cells.len()];
            if kx.abs() < n && ky.abs() < n {
                for row in 0..n {
                    let src_row = row + ky;
                    if !(0..n).contains(&src_row) {
                        continue;
                    }
                    let c0 = (-kx).max(0);
                    let c1 = (n - kx).min(n);
                    let dst = (row * n) as usize;
                    let src = (src_row * n) as usize;
                    shifted[dst + c0 as usize..dst + c1 as usize].copy_from_slice(
                        &self.cells[src + (c0 + kx) as usize..src + (c1 + kx) as usize],
                    );
                }
            }
            self.cells = shifted;
            if let Some((_, t)) = &mut self.learned {
                // Exposed cells get traversability 0 (notes E1); it is recomputed on the next
                // update.
                let mut moved = vec![0.0f32; t.len()];
                for row in 0..n {
                    let src_row = row + ky;
                    for col in 0..n {
                        let src_col = col + kx;
                        if (0..n).contains(&src_row) && (0..n).contains(&src_col) {
                            moved[(row * n + col) as usize] = t[(src_row * n + src_col) as usize];
                        }
                    }
                }
                *t = moved;
            }
            self.center_cell[0] += kx;
            self.center_cell[1] += ky;
        }
        if dz != 0.0 {
            for c in &mut self.cells {
                c.h -= dz;
                c.ub -= dz;
            }
        }
        self.center_z_m = robot_xyz_m[2];
        Ok(())
    }

    /// The map as a [`GridMap`] (frame `cfg.frame_id`, stamp of the last update), layers:
    /// - `elevation`: height in the map frame, m; NaN where not valid;
    /// - `variance`: m²; NaN where not valid;
    /// - `is_valid`: the validity value in [0, 1] (known where ≥ 0.5);
    /// - `time`: seconds from the cell's last fusion to the map's last update; NaN if never;
    /// - `upper_bound`: m, map frame; where valid, or where clean-up rays bounded an unmeasured
    ///   cell (and, with `use_only_above_for_upper_bound`, the bound lies above `c_z`); else NaN;
    /// - `traversability`: only with a learned model; NaN where neither valid nor bounded.
    pub fn grid_map(&self) -> GridMap {
        let mut g = GridMap::new(
            self.cfg.frame_id.clone(),
            self.cfg.resolution_m,
            self.origin_xy_m(),
            self.n,
            self.n,
        );
        g.stamp = self.last_stamp.unwrap_or_default();
        let cz = self.center_z_m;
        let now = self.last_stamp.map(|s| s.ns());
        let nan = f32::NAN;
        let elevation: Vec<f32> = self
            .cells
            .iter()
            .map(|c| if c.is_valid() { (c.h + cz) as f32 } else { nan })
            .collect();
        let variance: Vec<f32> = self
            .cells
            .iter()
            .map(|c| if c.is_valid() { c.v as f32 } else { nan })
            .collect();
        let valid: Vec<f32> = self.cells.iter().map(|c| c.valid as f32).collect();
        let time: Vec<f32> = self
            .cells
            .iter()
            .map(|c| match (c.last_update(), now) {
                (Some(t), Some(now)) => ((now - t) as f64 * 1e-9) as f32,
                _ => nan,
            })
            .collect();
        let ub: Vec<f32> = self
            .cells
            .iter()
            .map(|c| match self.upper_bound_rel(c) {
                Some(u) => (u + cz) as f32,
                None => nan,
            })
            .collect();
        g.layers.push(("elevation".into(), elevation));
        g.layers.push(("variance".into(), variance));
        g.layers.push(("is_valid".into(), valid));
        g.layers.push(("time".into(), time));
        g.layers.push(("upper_bound".into(), ub));
        if let Some((_, t)) = &self.learned {
            g.layers.push(("traversability".into(), t.clone()));
        }
        g
    }

    /// The output upper bound relative to `c_z` (notes E4, last bullet).
    pub(crate) fn upper_bound_rel(&self, c: &Cell) -> Option<f64> {
        let bounded = c.is_ub && (!self.cfg.use_only_above_for_upper_bound || c.ub > 0.0);
        (c.is_valid() || bounded).then_some(c.ub)
    }
}
