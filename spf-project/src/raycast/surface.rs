//! The support surface prepared for ray casting: heights at cell centres, a triangulated quad
//! between every 2×2 block of cell centres, and per-block height bounds for skipping.

use serde::{Deserialize, Serialize};
use spf_types::{GridMap, Stamp};

use crate::{ProjectError, Result};

/// Quads per block edge of the coarse level (8×8 quads = 0.8 m × 0.8 m at 0.1 m).
pub(crate) const BLOCK_QUADS: usize = 8;

/// Height bounds of one block of `BLOCK_QUADS × BLOCK_QUADS` quads.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub(crate) struct Block {
    /// Lowest corner height of the known quads, m (+∞ when none).
    pub z_min: f32,
    /// Highest corner height of the known quads, m (−∞ when none).
    pub z_max: f32,
    /// Whether any quad of the block has an unknown corner.
    pub has_unknown: bool,
}

/// A height map ready for [`crate::raycast_support`].
///
/// Geometry: the surface passes through the cell centres at their elevation; the quad between
/// centres `(r, c)`, `(r, c+1)`, `(r+1, c)`, `(r+1, c+1)` is split into two triangles along the
/// diagonal from `(r+1, c)` to `(r, c+1)` — in local coordinates `u` (along x, columns) and `v`
/// (along y, rows), triangle A is `u + v ≤ 1` and triangle B `u + v ≥ 1`. This is exactly
/// parry3d's `HeightField` triangulation (vertices = cell centres, parry's `x` = map x, parry's
/// `z` = map y, parry's `y` = height), which the tests verify against. A quad with an unknown
/// (NaN) corner is unknown. The surface therefore covers the map minus a half-cell rim, as the
/// reference's mesh does (notes A6).
#[derive(Debug, Clone, PartialEq)]
pub struct SupportSurface {
    /// Frame of the map (the world frame of the ray cast).
    pub frame_id: String,
    /// Stamp of the map.
    pub stamp: Stamp,
    /// Cell edge, m.
    pub resolution_m: f64,
    /// World x, y of the centre of cell (0, 0), m: the corner of quad (0, 0).
    pub(crate) first_centre_xy_m: [f64; 2],
    /// Cells along y.
    pub rows: usize,
    /// Cells along x.
    pub cols: usize,
    /// Elevation at cell centres, row-major, m (NaN unknown).
    pub(crate) elevation_m: Vec<f32>,
    /// Variance layer, row-major (NaN unknown).
    pub(crate) variance: Vec<f32>,
    /// Blocks along x.
    pub(crate) block_cols: usize,
    /// Blocks along y.
    pub(crate) block_rows: usize,
    /// Block bounds, row-major.
    pub(crate) blocks: Vec<Block>,
    /// Per quad (row-major, `(rows − 1) × (cols − 1)`): lowest and highest corner height, m;
    /// NaN for an unknown quad. One load decides whether the quad needs the triangle test.
    pub(crate) quad_bounds: Vec<[f32; 2]>,
    /// Lowest known height, m (+∞ when nothing is known).
    pub(crate) z_min: f64,
    /// Highest known height, m (−∞ when nothing is known).
    pub(crate) z_max: f64,
}

impl SupportSurface {
    /// Prepare the layers `elevation_layer` (m) and `variance_layer` of `map`.
    ///
    /// # Errors
    /// [`ProjectError::MissingLayer`] for an absent layer, [`ProjectError::InvalidGrid`] for a
    /// map with fewer than 2×2 cells, a non-positive or non-finite resolution, a non-finite origin
    /// or a layer of the wrong length.
    pub fn from_grid_map(
        map: &GridMap,
        elevation_layer: &str,
        variance_layer: &str,
    ) -> Result<Self> {
        if !(map.resolution_m.is_finite() && map.resolution_m > 0.0) {
            return Err(ProjectError::InvalidGrid {
                reason: format!("resolution {} m is not positive", map.resolution_m),
            });
        }
        if !(map.origin_xy_m[0].is_finite() && map.origin_xy_m[1].is_finite()) {
            return Err(ProjectError::InvalidGrid {
                reason: format!("origin {:?} m is not finite", map.origin_xy_m),
            });
        }
        if map.rows < 2 || map.cols < 2 {
            return Err(ProjectError::InvalidGrid {
                reason: format!(
                    "{}×{} cells: ray casting needs at least 2×2 (one quad)",
                    map.rows, map.cols
                ),
            });
        }
        let layer = |name: &str| -> Result<Vec<f32>> {
            let data = map.layer(name).ok_or_else(|| ProjectError::MissingLayer {
                name: name.to_owned(),
                available: map.layers.iter().map(|(n, _)| n.clone()).collect(),
            })?;
            if data.len() != map.rows * map.cols {
                return Err(ProjectError::InvalidGrid {
                    reason: format!(
                        "layer `{name}` has {} values, expected {}×{} = {}",
                        data.len(),
                        map.rows,
                        map.cols,
                        map.rows * map.cols
                    ),
                });
            }
            Ok(data.to_vec())
        };
        let elevation_m = layer(elevation_layer)?;
        let variance = layer(variance_layer)?;
        let (rows, cols) = (map.rows, map.cols);
        let block_cols = (cols - 1).div_ceil(BLOCK_QUADS);
        let block_rows = (rows - 1).div_ceil(BLOCK_QUADS);
        let empty = Block {
            z_min: f32::INFINITY,
            z_max: f32::NEG_INFINITY,
            has_unknown: false,
        };
        let mut blocks = vec![empty; block_cols * block_rows];
        let mut quad_bounds = vec![[f32::NAN; 2]; (rows - 1) * (cols - 1)];
        for qr in 0..rows - 1 {
            for qc in 0..cols - 1 {
                let b = &mut blocks[(qr / BLOCK_QUADS) * block_cols + qc / BLOCK_QUADS];
                let corners = [
                    elevation_m[qr * cols + qc],
                    elevation_m[qr * cols + qc + 1],
                    elevation_m[(qr + 1) * cols + qc],
                    elevation_m[(qr + 1) * cols + qc + 1],
                ];
                // `is_finite` also rules out ±∞ heights, which no plane can be built through.
                if corners.iter().all(|h| h.is_finite()) {
                    let lo = corners.iter().copied().fold(f32::INFINITY, f32::min);
                    let hi = corners.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                    quad_bounds[qr * (cols - 1) + qc] = [lo, hi];
                    b.z_min = b.z_min.min(lo);
                    b.z_max = b.z_max.max(hi);
                } else {
                    b.has_unknown = true;
                }
            }
        }
        let z_min = blocks.iter().map(|b| b.z_min).fold(f32::INFINITY, f32::min);
        let z_max = blocks
            .iter()
            .map(|b| b.z_max)
            .fold(f32::NEG_INFINITY, f32::max);
        Ok(SupportSurface {
            frame_id: map.frame_id.clone(),
            stamp: map.stamp,
            resolution_m: map.resolution_m,
            first_centre_xy_m: map.cell_center(0, 0),
            rows,
            cols,
            elevation_m,
            variance,
            block_cols,
            block_rows,
            blocks,
            quad_bounds,
            z_min: f64::from(z_min),
            z_max: f64::from(z_max),
        })
    }

    /// Height range of the known surface, m (`None` when no quad is known).
    pub fn height_range_m(&self) -> Option<[f64; 2]> {
        (self.z_min <= self.z_max).then_some([self.z_min, self.z_max])
    }
}
