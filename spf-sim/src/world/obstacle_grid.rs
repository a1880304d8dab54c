//! Uniform 2-D grid of obstacle ids for fast ray casts.

use nalgebra::Vector3;
use spf_types::float::{f64_to_index, index_to_f64};

use super::heightfield::dda;
use super::obstacles::Obstacle;

/// Obstacle ids bucketed by the cells their bounding boxes overlap.
#[derive(Debug, Clone)]
pub struct ObstacleGrid {
    origin: [f64; 2],
    cell: f64,
    nx: usize,
    ny: usize,
    /// Start of each cell's id list in `ids` (`nx * ny + 1` entries).
    start: Vec<u32>,
    ids: Vec<u32>,
    /// Highest obstacle top per cell (−∞ when empty).
    z_top: Vec<f64>,
    /// Highest obstacle top overall.
    z_top_max: f64,
    /// Highest obstacle top per coarse block of `COARSE × COARSE` cells (−∞ when empty).
    block_top: Vec<f64>,
    bnx: usize,
    bny: usize,
}

/// Cells per coarse block along each axis.
const COARSE: usize = 8;

impl ObstacleGrid {
    /// Bucket `obstacles` on a grid of edge `cell_m` covering `bounds`.
    pub fn new(obstacles: &[Obstacle], bounds: [[f64; 2]; 2], cell_m: f64) -> Self {
        let nx = ((bounds[1][0] - bounds[0][0]) / cell_m).ceil().max(1.0) as usize;
        let ny = ((bounds[1][1] - bounds[0][1]) / cell_m).ceil().max(1.0) as usize;
        let mut lists: Vec<Vec<u32>> = vec![Vec::new(); nx * ny];
        let mut z_top = vec![f64::NEG_INFINITY; nx * ny];
        for (k, ob) in obstacles.iter().enumerate() {
            let [lo, hi] = ob.shape.aabb();
            let c = |v: f64, o: f64, n: usize| clamped_index(v, o, cell_m, n);
            for j in c(lo[1], bounds[0][1], ny)..=c(hi[1], bounds[0][1], ny) {
                for i in c(lo[0], bounds[0][0], nx)..=c(hi[0], bounds[0][0], nx) {
                    lists[j * nx + i].push(k as u32);
                    z_top[j * nx + i] = z_top[j * nx + i].max(hi[2]);
                }
            }
        }
        let mut start = Vec::with_capacity(nx * ny + 1);
        let mut ids = Vec::new();
        for l in &lists {
            start.push(ids.len() as u32);
            ids.extend_from_slice(l);
        }
        start.push(ids.len() as u32);
        let z_top_max = z_top.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let (bnx, bny) = (nx.div_ceil(COARSE), ny.div_ceil(COARSE));
        let mut block_top = vec![f64::NEG_INFINITY; bnx * bny];
        for j in 0..ny {
            for i in 0..nx {
                let b = &mut block_top[(j / COARSE) * bnx + i / COARSE];
                *b = b.max(z_top[j * nx + i]);
            }
        }
        ObstacleGrid {
            z_top_max,
            block_top,
            bnx,
            bny,
            origin: bounds[0],
            cell: cell_m,
            nx,
            ny,
            start,
            ids,
            z_top,
        }
    }

    /// Index of the cell containing (x, y), if inside the grid.
    pub fn cell_index(&self, x: f64, y: f64) -> Option<usize> {
        let i = (x - self.origin[0]) / self.cell;
        let j = (y - self.origin[1]) / self.cell;
        (i >= 0.0 && j >= 0.0 && i < index_to_f64(self.nx) && j < index_to_f64(self.ny))
            .then(|| f64_to_index(j) * self.nx + f64_to_index(i))
    }

    /// Cells where some obstacle may shadow a point from the sun (unit `sun_dir`, pointing to the
    /// sun) for receivers above `z_min_m`: each bounding box swept away from the sun over the
    /// height it can fall (conservative; points outside the mask need no shadow ray).
    pub fn shadow_mask(
        &self,
        obstacles: &[Obstacle],
        sun_dir: &Vector3<f64>,
        z_min_m: f64,
    ) -> Vec<bool> {
        let mut mask = vec![false; self.nx * self.ny];
        let k = [
            -sun_dir.x / sun_dir.z.max(1e-3),
            -sun_dir.y / sun_dir.z.max(1e-3),
        ];
        for ob in obstacles {
            let [lo, hi] = ob.shape.aabb();
            let drop = (hi[2] - z_min_m).max(0.0);
            let len = drop * k[0].hypot(k[1]);
            let steps = (len / (0.5 * self.cell)).ceil() as usize + 1;
            for q in 0..=steps {
                let f = drop * q as f64 / steps as f64;
                let (ox, oy) = (k[0] * f, k[1] * f);
                let c = |v: f64, o: f64, n: usize| clamped_index(v, o, self.cell, n);
                let (i0, i1) = (
                    c(lo[0] + ox - 0.1, self.origin[0], self.nx),
                    c(hi[0] + ox + 0.1, self.origin[0], self.nx),
                );
                let (j0, j1) = (
                    c(lo[1] + oy - 0.1, self.origin[1], self.ny),
                    c(hi[1] + oy + 0.1, self.origin[1], self.ny),
                );
                for j in j0..=j1 {
                    for i in i0..=i1 {
                        mask[j * self.nx + i] = true;
                    }
                }
            }
        }
        mask
    }

    /// Ids of the obstacles whose bounding boxes overlap a cell that overlaps the square of
    /// half-edge `r_m` around (x, y), sorted and without repeats.
    pub fn ids_near(&self, x: f64, y: f64, r_m: f64) -> Vec<u32> {
        let c = |v: f64, o: f64, n: usize| clamped_index(v, o, self.cell, n);
        let (i0, i1) = (
            c(x - r_m, self.origin[0], self.nx),
            c(x + r_m, self.origin[0], self.nx),
        );
        let (j0, j1) = (
            c(y - r_m, self.origin[1], self.ny),
            c(y + r_m, self.origin[1], self.ny),
        );
        let mut ids: Vec<u32> = (j0..=j1)
            .flat_map(|j| (i0..=i1).map(move |i| j * self.nx + i))
            .flat_map(|k| &self.ids[self.start[k] as usize..self.start[k + 1] as usize])
            .copied()
            .collect();
        ids.sort_unstable();
        ids.dedup();
        ids
    }

    /// Ids of the obstacles whose bounding boxes overlap the cell containing (x, y).
    pub fn ids_at(&self, x: f64, y: f64) -> &[u32] {
        let i = (x - self.origin[0]) / self.cell;
        let j = (y - self.origin[1]) / self.cell;
        if i < 0.0 || j < 0.0 || i >= index_to_f64(self.nx) || j >= index_to_f64(self.ny) {
            return &[];
        }
        let c = f64_to_index(j) * self.nx + f64_to_index(i);
        &self.ids[self.start[c] as usize..self.start[c + 1] as usize]
    }

    /// First obstacle hit in `[t_min, t_max]`: (id, t, normal).
    pub fn cast(
        &self,
        obstacles: &[Obstacle],
        o: &Vector3<f64>,
        d: &Vector3<f64>,
        t_min: f64,
        t_max: f64,
    ) -> Option<(usize, f64, Vector3<f64>)> {
        if self.ids.is_empty() {
            return None;
        }
        // Clip to the grid's box.
        let (mut ta, mut tb) = (t_min, t_max);
        let hi = [
            self.origin[0] + self.nx as f64 * self.cell,
            self.origin[1] + self.ny as f64 * self.cell,
        ];
        for k in 0..2 {
            if d[k].abs() < 1e-300 {
                if o[k] < self.origin[k] || o[k] > hi[k] {
                    return None;
                }
            } else {
                let (a, b) = ((self.origin[k] - o[k]) / d[k], (hi[k] - o[k]) / d[k]);
                ta = ta.max(a.min(b));
                tb = tb.min(a.max(b));
            }
        }
        // Rising rays leave every obstacle behind above the highest top.
        if d.z > 0.0 {
            tb = tb.min((self.z_top_max - o.z) / d.z);
        }
        if ta > tb {
            return None;
        }
        let mut best: Option<(usize, f64, Vector3<f64>)> = None;
        // Two levels: coarse blocks of COARSE × COARSE cells (skipped when empty or below the
        // ray), then the cells inside.
        let bsize = self.cell * COARSE as f64;
        let inv_d = super::heightfield::inv_xy(d);
        let inv_cell = 1.0 / self.cell;
        dda(
            self.origin,
            bsize,
            inv_cell * (1.0 / COARSE as f64),
            self.bnx,
            self.bny,
            o,
            d,
            inv_d,
            ta,
            tb,
            |bi, bj, b0, b1| {
                let zmin = (o.z + d.z * b0).min(o.z + d.z * b1);
                if zmin > self.block_top[bj * self.bnx + bi] {
                    return false;
                }
                dda(
                    self.origin,
                    self.cell,
                    inv_cell,
                    self.nx,
                    self.ny,
                    o,
                    d,
                    inv_d,
                    b0,
                    b1,
                    |i, j, t0, t1| {
                        let c = j * self.nx + i;
                        let zmin = (o.z + d.z * t0).min(o.z + d.z * t1);
                        if zmin <= self.z_top[c] {
                            for &id in &self.ids[self.start[c] as usize..self.start[c + 1] as usize]
                            {
                                let lim = best.map_or(t_max, |b| b.1);
                                if let Some((t, n)) =
                                    obstacles[id as usize].shape.intersect(o, d, t_min, lim)
                                    && best.is_none_or(|b| t < b.1)
                                {
                                    best = Some((id as usize, t, n));
                                }
                            }
                        }
                        best.is_some_and(|b| b.1 <= t1)
                    },
                )
            },
        );
        best
    }
}

/// Index of the cell of edge `cell` containing coordinate `v` on an axis starting at `o` with
/// `n` cells, clamped to the axis.
fn clamped_index(v: f64, o: f64, cell: f64, n: usize) -> usize {
    (((v - o) / cell).floor().max(0.0) as usize).min(n - 1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Material;
    use crate::rng::Rng;
    use crate::world::obstacles::Shape;

    #[test]
    fn grid_cast_equals_brute_force_over_all_obstacles() {
        let mut rng = Rng::new(4);
        let obstacles: Vec<Obstacle> = (0..300)
            .map(|k| {
                let (x, y) = (rng.range(-40.0, 40.0), rng.range(-40.0, 40.0));
                let shape = match k % 3 {
                    0 => Shape::Cone {
                        xy: [x, y],
                        z0: -0.5,
                        z1: rng.range(0.5, 12.0),
                        r0: 0.3,
                        r1: 0.15,
                    },
                    1 => Shape::Ellipsoid {
                        center: [x, y, 0.0],
                        radii: [0.5, 0.3, 0.4],
                        yaw: 0.3,
                    },
                    _ => Shape::Box {
                        center: [x, y, 0.5],
                        half: [2.0, 0.1, 0.5],
                        yaw: rng.range(0.0, 3.0),
                    },
                };
                Obstacle {
                    shape,
                    material: Material::Rock,
                }
            })
            .collect();
        let grid = ObstacleGrid::new(&obstacles, [[-45.0, -45.0], [45.0, 45.0]], 1.0);
        let mut hits = 0;
        for _ in 0..3000 {
            let o = Vector3::new(
                rng.range(-40.0, 40.0),
                rng.range(-40.0, 40.0),
                rng.range(0.2, 3.0),
            );
            let d = Vector3::new(rng.normal(), rng.normal(), 0.3 * rng.normal()).normalize();
            let brute = obstacles
                .iter()
                .enumerate()
                .filter_map(|(k, ob)| ob.shape.intersect(&o, &d, 0.0, 60.0).map(|(t, _)| (k, t)))
                .min_by(|a, b| a.1.total_cmp(&b.1));
            let fast = grid
                .cast(&obstacles, &o, &d, 0.0, 60.0)
                .map(|(k, t, _)| (k, t));
            assert_eq!(brute.map(|b| b.0), fast.map(|f| f.0));
            if let (Some(b), Some(f)) = (brute, fast) {
                assert!((b.1 - f.1).abs() < 1e-12);
                hits += 1;
            }
        }
        assert!(hits > 300, "{hits}");
    }
}
