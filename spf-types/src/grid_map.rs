use serde::{Deserialize, Serialize};

use crate::Stamp;

/// A 2.5-D grid map with named f32 layers (NaN = unknown).
///
/// Indexing, fixed once for all of spf: cell `(row, col)` is stored at `row * cols + col`, and its
/// centre lies at `x = origin_xy_m[0] + (col + 0.5) * resolution_m`,
/// `y = origin_xy_m[1] + (row + 0.5) * resolution_m` in `frame_id`. So columns run along +x and
/// rows along +y, and `origin_xy_m` is the corner of cell (0, 0) with the smallest x and y.
/// (`grid_map_msgs/GridMap` uses another layout; the I/O crate converts.)
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GridMap {
    /// Frame of the map (usually `odom`).
    pub frame_id: String,
    /// Stamp of the map.
    pub stamp: Stamp,
    /// Cell edge, metres.
    pub resolution_m: f64,
    /// Corner of cell (0, 0) with the smallest x and y, metres.
    pub origin_xy_m: [f64; 2],
    /// Cells along y.
    pub rows: usize,
    /// Cells along x.
    pub cols: usize,
    /// Layers, each `rows * cols` long, row-major.
    pub layers: Vec<(String, Vec<f32>)>,
}

impl GridMap {
    /// An empty map with no layers.
    pub fn new(
        frame_id: impl Into<String>,
        resolution_m: f64,
        origin_xy_m: [f64; 2],
        rows: usize,
        cols: usize,
    ) -> Self {
        GridMap {
            frame_id: frame_id.into(),
            stamp: Stamp::default(),
            resolution_m,
            origin_xy_m,
            rows,
            cols,
            layers: Vec::new(),
        }
    }

    /// Add (or reset) a layer filled with NaN and return it.
    pub fn add_layer(&mut self, name: &str) -> &mut [f32] {
        let n = self.rows * self.cols;
        if let Some(i) = self.layers.iter().position(|(l, _)| l == name) {
            self.layers[i].1 = vec![f32::NAN; n];
            return &mut self.layers[i].1;
        }
        self.layers.push((name.to_owned(), vec![f32::NAN; n]));
        &mut self.layers.last_mut().expect("just pushed").1
    }

    /// The layer called `name`.
    pub fn layer(&self, name: &str) -> Option<&[f32]> {
        self.layers
            .iter()
            .find(|(l, _)| l == name)
            .map(|(_, v)| v.as_slice())
    }

    /// The layer called `name`, mutable.
    pub fn layer_mut(&mut self, name: &str) -> Option<&mut [f32]> {
        self.layers
            .iter_mut()
            .find(|(l, _)| l == name)
            .map(|(_, v)| v.as_mut_slice())
    }

    /// Cell `(row, col)` containing the point (x, y), or `None` outside the map.
    pub fn cell_of(&self, x_m: f64, y_m: f64) -> Option<(usize, usize)> {
        let c = ((x_m - self.origin_xy_m[0]) / self.resolution_m).floor();
        let r = ((y_m - self.origin_xy_m[1]) / self.resolution_m).floor();
        if c < 0.0 || r < 0.0 || !c.is_finite() || !r.is_finite() {
            return None;
        }
        let (r, c) = (r as usize, c as usize);
        (r < self.rows && c < self.cols).then_some((r, c))
    }

    /// Centre (x, y) of cell `(row, col)`, metres.
    pub fn cell_center(&self, row: usize, col: usize) -> [f64; 2] {
        [
            self.origin_xy_m[0] + (col as f64 + 0.5) * self.resolution_m,
            self.origin_xy_m[1] + (row as f64 + 0.5) * self.resolution_m,
        ]
    }

    /// Extent along x and y, metres.
    pub fn size_m(&self) -> [f64; 2] {
        [
            self.cols as f64 * self.resolution_m,
            self.rows as f64 * self.resolution_m,
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cell_of_inverts_cell_center() {
        let map = GridMap::new("odom", 0.25, [-1.0, 2.0], 8, 12);
        for r in 0..map.rows {
            for c in 0..map.cols {
                let [x, y] = map.cell_center(r, c);
                assert_eq!(map.cell_of(x, y), Some((r, c)));
            }
        }
        assert_eq!(map.cell_of(-1.01, 2.1), None);
        assert_eq!(map.cell_of(-1.0 + 12.0 * 0.25, 2.1), None);
        assert_eq!(map.cell_of(f64::NAN, 2.1), None);
    }
}
