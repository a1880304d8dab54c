//! The sparse grid of footholds (paper Fig. 2b; reference notes A3).

use spf_types::GridMap;

use crate::error::{GpError, Result, check_positive};

/// One occupied cell of a [`FootholdGrid`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridCell {
    /// Global column index `floor(x / resolution)` (along +x of the foothold frame).
    pub ix: i64,
    /// Global row index `floor(y / resolution)` (along +y).
    pub iy: i64,
    /// Mean height of the footholds in the cell, metres.
    pub height_m: f64,
    /// Number of footholds in the cell.
    pub count: u32,
}

/// Inclusive range of occupied global cell indices.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CellBounds {
    /// Smallest occupied `ix`.
    pub min_ix: i64,
    /// Largest occupied `ix`.
    pub max_ix: i64,
    /// Smallest occupied `iy`.
    pub min_iy: i64,
    /// Largest occupied `iy`.
    pub max_iy: i64,
}

/// Footholds binned into square cells aligned with the frame's origin: cell `(ix, iy)` covers
/// `[ix·res, (ix+1)·res) × [iy·res, (iy+1)·res)` metres (the reference's
/// `floor(x / res)` indexing, notes A3). Only occupied cells are stored; an empty cell has no
/// value at all (the reference's 0-as-empty sentinel is not reproduced, so a true height of 0 m
/// is kept).
#[derive(Debug, Clone, PartialEq)]
pub struct FootholdGrid {
    resolution_m: f64,
    /// Sorted by `(iy, ix)`.
    cells: Vec<GridCell>,
}

impl FootholdGrid {
    /// Bin footholds `[x, y, z]` (metres, one frame, usually `odom`) into cells of
    /// `resolution_m`; each cell's value is the mean `z` of its footholds.
    ///
    /// # Errors
    /// [`GpError::InvalidParameter`] for a bad resolution, [`GpError::NonFinite`] for a NaN or
    /// infinite coordinate.
    pub fn from_footholds(footholds: &[[f64; 3]], resolution_m: f64) -> Result<Self> {
        check_positive("resolution_m", resolution_m, "finite and > 0 m")?;
        let mut keyed: Vec<(i64, i64, f64)> = Vec::with_capacity(footholds.len());
        for (index, p) in footholds.iter().enumerate() {
            if let Some(&value) = p.iter().find(|v| !v.is_finite()) {
                return Err(GpError::NonFinite {
                    what: "foothold",
                    index,
                    value,
                });
            }
            let ix = (p[0] / resolution_m).floor();
            let iy = (p[1] / resolution_m).floor();
            // Keep indices far from i64 overflow so later arithmetic on them is exact.
            const LIMIT: f64 = 1e15;
            if ix.abs() > LIMIT || iy.abs() > LIMIT {
                let value = if ix.abs() > LIMIT { p[0] } else { p[1] };
                return Err(GpError::InvalidParameter {
                    name: "foothold coordinate",
                    value,
                    expected: "|x|, |y| below 1e15 cells",
                });
            }
            keyed.push((iy as i64, ix as i64, p[2]));
        }
        // Stable sort: footholds of one cell are summed in input order (deterministic).
        keyed.sort_by_key(|&(iy, ix, _)| (iy, ix));
        let mut cells: Vec<GridCell> = Vec::new();
        let mut sum = 0.0;
        for (k, &(iy, ix, z)) in keyed.iter().enumerate() {
            match cells.last_mut() {
                Some(c) if c.ix == ix && c.iy == iy => {
                    c.count += 1;
                    sum += z;
                }
                _ => {
                    if let Some(c) = cells.last_mut() {
                        c.height_m = sum / f64::from(c.count);
                    }
                    cells.push(GridCell {
                        ix,
                        iy,
                        height_m: z,
                        count: 1,
                    });
                    sum = z;
                }
            }
            if k + 1 == keyed.len()
                && let Some(c) = cells.last_mut()
            {
                c.height_m = sum / f64::from(c.count);
            }
        }
        Ok(FootholdGrid {
            resolution_m,
            cells,
        })
    }

    /// Cell edge, metres.
    pub fn resolution_m(&self) -> f64 {
        self.resolution_m
    }

    /// Occupied cells, sorted by `(iy, ix)`.
    pub fn cells(&self) -> &[GridCell] {
        &self.cells
    }

    /// Number of occupied cells.
    pub fn len(&self) -> usize {
        self.cells.len()
    }

    /// `true` when no foothold was given.
    pub fn is_empty(&self) -> bool {
        self.cells.is_empty()
    }

    /// Mean height of cell `(ix, iy)`, or `None` if it holds no foothold.
    pub fn height_at(&self, ix: i64, iy: i64) -> Option<f64> {
        self.cells
            .binary_search_by_key(&(iy, ix), |c| (c.iy, c.ix))
            .ok()
            .map(|k| self.cells[k].height_m)
    }

    /// Global `(ix, iy)` of the cell containing `(x, y)` (metres).
    pub fn cell_of(&self, x_m: f64, y_m: f64) -> (i64, i64) {
        (
            (x_m / self.resolution_m).floor() as i64,
            (y_m / self.resolution_m).floor() as i64,
        )
    }

    /// Centre of cell `(ix, iy)`, metres.
    pub fn cell_center(&self, ix: i64, iy: i64) -> [f64; 2] {
        [
            (ix as f64 + 0.5) * self.resolution_m,
            (iy as f64 + 0.5) * self.resolution_m,
        ]
    }

    /// Range of occupied indices, `None` when empty.
    pub fn bounds(&self) -> Option<CellBounds> {
        let first = self.cells.first()?;
        let mut b = CellBounds {
            min_ix: first.ix,
            max_ix: first.ix,
            min_iy: first.iy,
            max_iy: first.iy,
        };
        for c in &self.cells {
            b.min_ix = b.min_ix.min(c.ix);
            b.max_ix = b.max_ix.max(c.ix);
            b.min_iy = b.min_iy.min(c.iy);
            b.max_iy = b.max_iy.max(c.iy);
        }
        Some(b)
    }

    /// A [`GridMap`] in `frame_id` covering the occupied cells plus `pad_cells` on every side,
    /// with layers `elevation` (mean height, NaN where empty) and `count` (footholds per cell,
    /// NaN where empty).
    ///
    /// # Errors
    /// [`GpError::NoFootholds`] for an empty grid, [`GpError::MapTooLarge`] past `max_cells`.
    pub fn to_grid_map(
        &self,
        frame_id: &str,
        pad_cells: usize,
        max_cells: usize,
    ) -> Result<GridMap> {
        let b = self.bounds().ok_or(GpError::NoFootholds {
            what: "foothold grid map",
        })?;
        let frame = MapFrame::around(&b, pad_cells, max_cells)?;
        let mut map = frame.empty_map(frame_id, self.resolution_m);
        let mut elevation = vec![f32::NAN; frame.rows * frame.cols];
        let mut count = vec![f32::NAN; frame.rows * frame.cols];
        for c in &self.cells {
            let k = frame.index(c.ix, c.iy);
            elevation[k] = c.height_m as f32;
            count[k] = c.count as f32;
        }
        map.add_layer("elevation").copy_from_slice(&elevation);
        map.add_layer("count").copy_from_slice(&count);
        Ok(map)
    }
}

/// Placement of a dense map over global cell indices: map cell `(row, col)` is global cell
/// `(origin_ix + col, origin_iy + row)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct MapFrame {
    pub origin_ix: i64,
    pub origin_iy: i64,
    pub rows: usize,
    pub cols: usize,
}

impl MapFrame {
    pub fn around(b: &CellBounds, pad_cells: usize, max_cells: usize) -> Result<Self> {
        let pad = pad_cells as i64;
        let cols = (b.max_ix - b.min_ix + 1 + 2 * pad) as u64;
        let rows = (b.max_iy - b.min_iy + 1 + 2 * pad) as u64;
        if rows.saturating_mul(cols) > max_cells as u64 {
            return Err(GpError::MapTooLarge {
                rows: rows as usize,
                cols: cols as usize,
                max_cells,
            });
        }
        Ok(MapFrame {
            origin_ix: b.min_ix - pad,
            origin_iy: b.min_iy - pad,
            rows: rows as usize,
            cols: cols as usize,
        })
    }

    /// Row-major index of global cell `(ix, iy)`; the caller guarantees it is inside.
    #[inline]
    pub fn index(&self, ix: i64, iy: i64) -> usize {
        (iy - self.origin_iy) as usize * self.cols + (ix - self.origin_ix) as usize
    }

    pub fn empty_map(&self, frame_id: &str, resolution_m: f64) -> GridMap {
        GridMap::new(
            frame_id,
            resolution_m,
            [
                self.origin_ix as f64 * resolution_m,
                self.origin_iy as f64 * resolution_m,
            ],
            self.rows,
            self.cols,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cell_value_is_the_mean_and_empty_cells_are_absent() -> Result<()> {
        // Two footholds in cell (0, 0), one in (-1, 2), one at height exactly 0 m in (5, 5).
        let pts = [
            [0.01, 0.02, 0.3],
            [0.09, 0.05, 0.5],
            [-0.05, 0.21, 1.0],
            [0.55, 0.55, 0.0],
        ];
        let g = FootholdGrid::from_footholds(&pts, 0.1)?;
        assert_eq!(g.len(), 3);
        assert!((g.height_at(0, 0).expect("occupied") - 0.4).abs() < 1e-15); // (0.3 + 0.5) / 2
        assert_eq!(g.height_at(-1, 2), Some(1.0));
        assert_eq!(g.height_at(5, 5), Some(0.0)); // 0 m is a height, not "empty"
        assert_eq!(g.height_at(1, 0), None);
        let map = g.to_grid_map("odom", 1, 1 << 20)?;
        // Occupied ix −1..=5, iy 0..=5, pad 1 → 9 columns, 8 rows; origin at (−2, −1) cells.
        assert_eq!((map.rows, map.cols), (8, 9));
        assert_eq!(map.origin_xy_m, [-0.2, -0.1]);
        let e = map.layer("elevation").expect("layer");
        let (r, c) = map.cell_of(0.05, 0.05).expect("inside");
        assert!((e[r * map.cols + c] - 0.4).abs() < 1e-7);
        let empty = e.iter().filter(|v| v.is_nan()).count();
        assert_eq!(empty, 8 * 9 - 3);
        Ok(())
    }

    #[test]
    fn bad_input_is_a_typed_error() {
        assert!(matches!(
            FootholdGrid::from_footholds(&[[0.0, 0.0, 0.0]], 0.0),
            Err(GpError::InvalidParameter { .. })
        ));
        assert!(matches!(
            FootholdGrid::from_footholds(&[[0.0, 0.0, 0.0], [f64::NAN, 0.0, 0.0]], 0.1),
            Err(GpError::NonFinite { index: 1, .. })
        ));
        let empty = FootholdGrid::from_footholds(&[], 0.1).expect("empty is fine");
        assert!(empty.is_empty() && empty.bounds().is_none());
        assert!(matches!(
            empty.to_grid_map("odom", 0, 100),
            Err(GpError::NoFootholds { .. })
        ));
    }
}
