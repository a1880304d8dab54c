//! Turning a [`WorldDesc`] into a [`World`]: terrain nodes, obstacle placement, vegetation.

use std::f64::consts::TAU;

use nalgebra::Vector3;

use super::World;
use super::desc::WorldDesc;
use super::heightfield::HeightField;
use super::obstacle_grid::ObstacleGrid;
use super::obstacles::{Obstacle, Shape};
use super::path::RobotPath;
use super::vegetation::{Vegetation, VegetationParams};
use crate::Result;
use crate::hit::Material;
use crate::noise::{Fractal, smoothstep, value_fbm2};
use crate::rng::{Rng, mix64};

/// Cell edge of the obstacle grid, metres: large enough that a ray crosses few (mostly empty)
/// cells, small enough that a cell holds a handful of obstacles even in the forest.
const OBSTACLE_CELL_M: f64 = 1.0;

/// Empirical `q`-quantile of `f` over 4096 seeded random points of the world (for covers).
fn quantile(f: impl Fn(f64, f64) -> f64, half: [f64; 2], q: f64, seed: u64) -> f64 {
    if q <= 0.0 {
        return f64::NEG_INFINITY;
    }
    if q >= 1.0 {
        return f64::INFINITY;
    }
    let mut rng = Rng::new(seed);
    let mut v: Vec<f64> = (0..4096)
        .map(|_| f(rng.range(-half[0], half[0]), rng.range(-half[1], half[1])))
        .collect();
    v.sort_by(f64::total_cmp);
    v[((q * v.len() as f64) as usize).min(v.len() - 1)]
}

/// Soft indicator of `x` above the threshold `q` (ramp over `[q + lo, q + hi]`); `q = ±∞`
/// (a cover of 0 or 1) gives exactly 1 or 0.
fn above_quantile(q: f64, lo: f64, hi: f64, x: f64) -> f64 {
    if q == f64::NEG_INFINITY {
        1.0
    } else if q == f64::INFINITY {
        0.0
    } else {
        smoothstep(q + lo, q + hi, x)
    }
}

pub(super) fn build(desc: &WorldDesc) -> Result<World> {
    desc.validate()?;
    let seed = desc.seed;
    let half = [0.5 * desc.size_m[0], 0.5 * desc.size_m[1]];
    let t = &desc.terrain;

    // 1. Support surface nodes.
    let rolling = Fractal {
        seed: mix64(seed ^ 1),
        octaves: t.octaves,
        wavelength_m: t.wavelength_m,
        persistence: t.persistence,
        lacunarity: t.lacunarity,
    };
    let ridges = Fractal {
        seed: mix64(seed ^ 2),
        octaves: 3,
        wavelength_m: t.ridge_wavelength_m,
        persistence: 0.5,
        lacunarity: 2.0,
    };
    let bumps = Fractal {
        seed: mix64(seed ^ 3),
        octaves: 2,
        wavelength_m: t.bump_wavelength_m,
        persistence: 0.5,
        lacunarity: 2.3,
    };
    let height = |x: f64, y: f64| {
        let mut h = t.tilt[0] * x + t.tilt[1] * y + t.amplitude_m * rolling.fbm(x, y).0;
        if t.ridge_amplitude_m > 0.0 {
            h += t.ridge_amplitude_m * ridges.ridged(x, y).0;
        }
        if t.bump_amplitude_m > 0.0 {
            h += t.bump_amplitude_m * bumps.fbm(x, y).0;
        }
        h
    };
    let cell = t.grid_m;
    let nx = (desc.size_m[0] / cell).round() as usize + 1;
    let ny = (desc.size_m[1] / cell).round() as usize + 1;
    let terrain = HeightField::from_fn([-half[0], -half[1]], cell, nx, ny, height);

    // 2. Path.
    let path = RobotPath::build(&desc.path, seed, half, 2.0)?;

    // 3. Rigid obstacles.
    let obstacles = place_obstacles(desc, &terrain, &path);
    let grid = ObstacleGrid::new(&obstacles, terrain.bounds(), OBSTACLE_CELL_M);
    let obstacle_top_m = obstacles
        .iter()
        .map(|o| o.shape.aabb()[1][2])
        .fold(f64::NEG_INFINITY, f64::max);

    // 4. Ground materials and vegetation on the terrain nodes.
    let g = &desc.ground;
    let v = &desc.vegetation;
    let pw = g.patch_wavelength_m;
    let litter_n = |x: f64, y: f64| value_fbm2(seed ^ 0x11, x / pw, y / pw);
    let gravel_n = |x: f64, y: f64| value_fbm2(seed ^ 0x12, x / pw, y / pw);
    let gap_n =
        |x: f64, y: f64| value_fbm2(seed ^ 0x13, x / v.gap_wavelength_m, y / v.gap_wavelength_m);
    let dry_n = |x: f64, y: f64| {
        value_fbm2(
            seed ^ 0x14,
            x / v.height_wavelength_m,
            y / v.height_wavelength_m,
        )
    };
    let hgt_n = |x: f64, y: f64| {
        value_fbm2(
            seed ^ 0x15,
            x / v.height_wavelength_m,
            y / v.height_wavelength_m,
        )
    };
    let den_n = |x: f64, y: f64| {
        value_fbm2(
            seed ^ 0x16,
            x / v.density_wavelength_m,
            y / v.density_wavelength_m,
        )
    };
    let q_litter = quantile(litter_n, half, g.litter_cover, seed ^ 0x21);
    let q_gravel = quantile(gravel_n, half, g.gravel_cover, seed ^ 0x22);
    let q_gap = quantile(gap_n, half, v.gap_cover, seed ^ 0x23);
    let q_dry = quantile(dry_n, half, v.dry_cover, seed ^ 0x24);
    let (h_lo, h_hi) = (
        quantile(hgt_n, half, 0.05, seed ^ 0x25),
        quantile(hgt_n, half, 0.95, seed ^ 0x26),
    );
    let (d_lo, d_hi) = (
        quantile(den_n, half, 0.05, seed ^ 0x27),
        quantile(den_n, half, 0.95, seed ^ 0x28),
    );
    // Pavement needs the distance to the path: on a coarse grid, bilinear.
    let pave = g.pavement_half_width_m;
    let dist_grid = (pave > 0.0).then(|| DistanceGrid::new(&path, half, 0.5));
    let bushes = place_bushes(desc, &path);
    let material_code = |x: f64, y: f64| -> u8 {
        if dist_grid.as_ref().is_some_and(|dg| dg.at(x, y) < pave) {
            return 3;
        }
        if gravel_n(x, y) < q_gravel {
            2
        } else if litter_n(x, y) < q_litter {
            1
        } else {
            0
        }
    };
    let ground_material: Vec<u8> = {
        use rayon::prelude::*;
        (0..ny)
            .into_par_iter()
            .flat_map_iter(|j| (0..nx).map(move |i| (i, j)))
            .map(|(i, j)| material_code(-half[0] + i as f64 * cell, -half[1] + j as f64 * cell))
            .collect()
    };
    let inside_obstacle = |x: f64, y: f64| {
        grid.ids_at(x, y)
            .iter()
            .any(|&id| obstacles[id as usize].shape.footprint_distance(x, y) < 0.02)
    };
    let node_fn = |x: f64, y: f64| -> [f32; 4] {
        let i = (((x + half[0]) / cell).round() as usize).min(nx - 1);
        let j = (((y + half[1]) / cell).round() as usize).min(ny - 1);
        let m = ground_material[j * nx + i];
        let mut hgt = v.height_m[0]
            + (v.height_m[1] - v.height_m[0])
                * ((hgt_n(x, y) - h_lo) / (h_hi - h_lo)).clamp(0.0, 1.0);
        hgt *= above_quantile(q_gap, 0.0, 0.03, gap_n(x, y));
        if m == 3 {
            hgt = 0.0;
        } else if m == 2 {
            hgt *= 0.3;
        }
        let mut den = v.density[0]
            + (v.density[1] - v.density[0])
                * ((den_n(x, y) - d_lo) / (d_hi - d_lo)).clamp(0.0, 1.0);
        let mut bush = 0.0f64;
        for b in &bushes {
            // Outside the bush's bounding square d2 ≥ 1 (exactly so in floating point too:
            // |dx| ≥ r gives dx² ≥ r² after rounding): skip the division.
            if (x - b.0).abs() >= b.2 || (y - b.1).abs() >= b.2 {
                continue;
            }
            let d2 = ((x - b.0) * (x - b.0) + (y - b.1) * (y - b.1)) / (b.2 * b.2);
            if d2 < 1.0 {
                let q = 1.0 - d2;
                let hb = b.3 * q.sqrt();
                if hb > hgt {
                    hgt = hgt.max(hb);
                    den = den.max(v.bush_density * smoothstep(0.0, 0.3, q));
                }
                bush = bush.max(smoothstep(0.0, 0.4, q));
            }
        }
        if inside_obstacle(x, y) {
            hgt = 0.0;
        }
        let dry = 1.0 - above_quantile(q_dry, -0.03, 0.03, dry_n(x, y));
        [hgt as f32, den as f32, bush as f32, dry as f32]
    };
    let mut lrng = Rng::new(seed ^ 0x1ea0);
    let lean_dir = lrng.range(0.0, TAU);
    let vegetation = Vegetation::build(
        &terrain,
        node_fn,
        VegetationParams {
            blade_radius_m: v.blade_radius_m,
            n_max: v.blade_density_per_m2,
            lean: [v.blade_lean * lean_dir.cos(), v.blade_lean * lean_dir.sin()],
            seed: mix64(seed ^ 0xb1ade),
        },
    );

    // 5. Sun and crowns.
    let l = &desc.lighting;
    let (az, el) = (
        l.sun_azimuth_deg.to_radians(),
        l.sun_elevation_deg.to_radians(),
    );
    let sun_dir = Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
    let tr = &desc.obstacles.trees;
    let crown_threshold = if tr.crown_cover > 0.0 {
        let f = |x: f64, y: f64| super::crown_noise(seed, tr.crown_wavelength_m, x, y);
        quantile(f, half, 1.0 - tr.crown_cover, seed ^ 0x29)
    } else {
        f64::INFINITY
    };

    let shadow_mask = grid.shadow_mask(&obstacles, &sun_dir, terrain.min_height());
    Ok(World {
        desc: desc.clone(),
        terrain,
        vegetation,
        ground_material,
        obstacles,
        grid,
        path,
        sun_dir,
        crown_threshold,
        shadow_mask,
        obstacle_top_m: if obstacle_top_m.is_finite() {
            obstacle_top_m
        } else {
            f64::NEG_INFINITY
        },
    })
}

/// Distance to the path on a coarse grid (bilinear).
struct DistanceGrid {
    origin: [f64; 2],
    cell: f64,
    nx: usize,
    d: Vec<f64>,
}

impl DistanceGrid {
    fn new(path: &RobotPath, half: [f64; 2], cell: f64) -> Self {
        use rayon::prelude::*;
        let nx = (2.0 * half[0] / cell).ceil() as usize + 1;
        let ny = (2.0 * half[1] / cell).ceil() as usize + 1;
        // Subsample the polyline to 0.25 m: the error is below 1 mm for the curvatures used.
        let pts: Vec<[f64; 2]> = path.points().iter().step_by(5).copied().collect();
        let d = (0..nx * ny)
            .into_par_iter()
            .map(|k| {
                let (x, y) = (
                    -half[0] + (k % nx) as f64 * cell,
                    -half[1] + (k / nx) as f64 * cell,
                );
                seg_distance(&pts, x, y)
            })
            .collect();
        DistanceGrid {
            origin: [-half[0], -half[1]],
            cell,
            nx,
            d,
        }
    }

    fn at(&self, x: f64, y: f64) -> f64 {
        let ny = self.d.len() / self.nx;
        let gx = ((x - self.origin[0]) / self.cell).clamp(0.0, (self.nx - 1) as f64);
        let gy = ((y - self.origin[1]) / self.cell).clamp(0.0, (ny - 1) as f64);
        let (i, j) = ((gx as usize).min(self.nx - 2), (gy as usize).min(ny - 2));
        let (u, v) = (gx - i as f64, gy - j as f64);
        let f = |i: usize, j: usize| self.d[j * self.nx + i];
        let a = f(i, j) + u * (f(i + 1, j) - f(i, j));
        let b = f(i, j + 1) + u * (f(i + 1, j + 1) - f(i, j + 1));
        a + v * (b - a)
    }
}

fn seg_distance(pts: &[[f64; 2]], x: f64, y: f64) -> f64 {
    let m = pts.len();
    let mut best = f64::INFINITY;
    for k in 0..m {
        let (a, b) = (pts[k], pts[(k + 1) % m]);
        let (ex, ey) = (b[0] - a[0], b[1] - a[1]);
        let f =
            (((x - a[0]) * ex + (y - a[1]) * ey) / (ex * ex + ey * ey).max(1e-18)).clamp(0.0, 1.0);
        best = best.min((x - a[0] - f * ex).hypot(y - a[1] - f * ey));
    }
    best
}

/// Bushes as (x, y, radius, height), clear of the path.
fn place_bushes(desc: &WorldDesc, path: &RobotPath) -> Vec<(f64, f64, f64, f64)> {
    let v = &desc.vegetation;
    let half = [0.5 * desc.size_m[0], 0.5 * desc.size_m[1]];
    let n = (v.bushes_per_100m2 * desc.size_m[0] * desc.size_m[1] / 100.0).round() as usize;
    let mut rng = Rng::new(desc.seed ^ 0xb05);
    let pts: Vec<[f64; 2]> = path.points().iter().step_by(5).copied().collect();
    let mut out = Vec::with_capacity(n);
    let mut tries = 0;
    while out.len() < n && tries < 20 * n + 20 {
        tries += 1;
        let (x, y) = (rng.range(-half[0], half[0]), rng.range(-half[1], half[1]));
        let r = rng.range(v.bush_radius_m[0], v.bush_radius_m[1]);
        let h = rng.range(v.bush_height_m[0], v.bush_height_m[1]);
        // Bushes are penetrable, but the robot walks around them: keep them off the path.
        if seg_distance(&pts, x, y) < r + 0.5 {
            continue;
        }
        out.push((x, y, r, h));
    }
    out
}

/// Lowest and highest support height over a disc (sampled on a ring and the centre).
fn ground_range(terrain: &HeightField, x: f64, y: f64, r: f64) -> (f64, f64) {
    let mut lo = terrain.height(x, y);
    let mut hi = lo;
    for k in 0..12 {
        let a = TAU * k as f64 / 12.0;
        for f in [0.5, 1.0] {
            let h = terrain.height(x + f * r * a.cos(), y + f * r * a.sin());
            lo = lo.min(h);
            hi = hi.max(h);
        }
    }
    (lo, hi)
}

fn place_obstacles(desc: &WorldDesc, terrain: &HeightField, path: &RobotPath) -> Vec<Obstacle> {
    let o = &desc.obstacles;
    let half = [0.5 * desc.size_m[0], 0.5 * desc.size_m[1]];
    let area = desc.size_m[0] * desc.size_m[1];
    let clear = o.path_clearance_m;
    let pts: Vec<[f64; 2]> = path.points().iter().step_by(5).copied().collect();
    let mut out: Vec<Obstacle> = Vec::new();
    // Discs (x, y, r) already taken by trunks and rocks.
    let mut discs: Vec<(f64, f64, f64)> = Vec::new();
    let free = |discs: &[(f64, f64, f64)], x: f64, y: f64, r: f64| {
        discs
            .iter()
            .all(|d| (x - d.0).hypot(y - d.1) > r + d.2 + 0.2)
    };

    // Trees.
    let mut rng = Rng::new(desc.seed ^ 0x7ee5);
    let n_trees = (o.trees.per_100m2 * area / 100.0).round() as usize;
    let mut tries = 0;
    let mut placed = 0;
    while placed < n_trees && tries < 30 * n_trees + 30 {
        tries += 1;
        let (x, y) = (
            rng.range(-half[0] + 0.5, half[0] - 0.5),
            rng.range(-half[1] + 0.5, half[1] - 0.5),
        );
        let r = rng.range(o.trees.radius_m[0], o.trees.radius_m[1]);
        let h = rng.range(o.trees.height_m[0], o.trees.height_m[1]);
        if seg_distance(&pts, x, y) < clear + r || !free(&discs, x, y, r) {
            continue;
        }
        let (lo, _) = ground_range(terrain, x, y, r);
        out.push(Obstacle {
            shape: Shape::Cone {
                xy: [x, y],
                z0: lo - 0.3,
                z1: terrain.height(x, y) + h,
                r0: r,
                r1: r * o.trees.taper,
            },
            material: Material::Bark,
        });
        discs.push((x, y, r));
        placed += 1;
    }

    // Rocks.
    let mut rng = Rng::new(desc.seed ^ 0x20c5);
    let n_rocks = (o.rocks.per_100m2 * area / 100.0).round() as usize;
    let (mut tries, mut placed) = (0, 0);
    while placed < n_rocks && tries < 30 * n_rocks + 30 {
        tries += 1;
        let (x, y) = (
            rng.range(-half[0] + 0.5, half[0] - 0.5),
            rng.range(-half[1] + 0.5, half[1] - 0.5),
        );
        let r = rng.range(o.rocks.radius_m[0], o.rocks.radius_m[1]);
        let ry = r * rng.range(0.6, 1.0);
        let rz = r * rng.range(o.rocks.flatness[0], o.rocks.flatness[1]);
        let yaw = rng.range(0.0, TAU);
        if seg_distance(&pts, x, y) < clear + r || !free(&discs, x, y, r) {
            continue;
        }
        let (lo, _) = ground_range(terrain, x, y, r);
        out.push(Obstacle {
            shape: Shape::Ellipsoid {
                center: [x, y, lo + rz * (1.0 - 2.0 * o.rocks.buried)],
                radii: [r, ry, rz],
                yaw,
            },
            material: Material::Rock,
        });
        discs.push((x, y, r));
        placed += 1;
    }

    // Linear structures along the path: a straight run starting beside path point s.
    let runs_clear = |shapes: &[Shape]| {
        shapes.iter().all(|s| {
            let [lo, hi] = s.aabb();
            let (cx, cy) = (0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]));
            // Check the footprint against path points near the box.
            let reach = (hi[0] - lo[0]).hypot(hi[1] - lo[1]) * 0.5 + clear + 0.1;
            pts.iter()
                .filter(|p| (p[0] - cx).hypot(p[1] - cy) < reach)
                .all(|p| s.footprint_distance(p[0], p[1]) >= clear)
                && lo[0] > -half[0]
                && lo[1] > -half[1]
                && hi[0] < half[0]
                && hi[1] < half[1]
        })
    };
    let line_start = |rng: &mut Rng, offset: [f64; 2]| {
        let s = rng.range(0.0, path.length_m());
        let p = path.pose_at_s(s);
        let side = if rng.uniform() < 0.5 { -1.0 } else { 1.0 };
        let off = side * rng.range(offset[0], offset[1]);
        let (sy, cy) = p.yaw.sin_cos();
        ([p.xy[0] - sy * off, p.xy[1] + cy * off], p.yaw, side)
    };

    // Fences.
    let f = &o.fences;
    let mut rng = Rng::new(desc.seed ^ 0xfe9c);
    for _ in 0..f.count {
        for _attempt in 0..60 {
            let (a, yaw, _) = line_start(&mut rng, f.offset_m);
            let len = rng.range(f.length_m[0], f.length_m[1]);
            let mesh = rng.uniform() < f.mesh_fraction;
            let (sy, cy) = yaw.sin_cos();
            let nseg = (len / f.post_spacing_m).ceil().max(1.0) as usize;
            let seg = len / nseg as f64;
            let mut shapes = Vec::new();
            let mut mats = Vec::new();
            let ground_at = |k: f64| terrain.height(a[0] + cy * k * seg, a[1] + sy * k * seg);
            for k in 0..=nseg {
                let (x, y) = (a[0] + cy * k as f64 * seg, a[1] + sy * k as f64 * seg);
                let (lo, _) = ground_range(terrain, x, y, f.post_width_m);
                let top = terrain.height(x, y) + f.height_m;
                shapes.push(Shape::Box {
                    center: [x, y, 0.5 * (top + lo - 0.3)],
                    half: [
                        0.5 * f.post_width_m,
                        0.5 * f.post_width_m,
                        0.5 * (top - lo + 0.3),
                    ],
                    yaw,
                });
                mats.push(Material::Wood);
            }
            for k in 0..nseg {
                let (x, y) = (
                    a[0] + cy * (k as f64 + 0.5) * seg,
                    a[1] + sy * (k as f64 + 0.5) * seg,
                );
                let gz = 0.5 * (ground_at(k as f64) + ground_at(k as f64 + 1.0));
                let inner = 0.5 * (seg - f.post_width_m);
                if mesh {
                    let bottom = gz + 0.05;
                    let top = gz + f.height_m - 0.05;
                    shapes.push(Shape::Mesh {
                        center: [x, y, 0.5 * (bottom + top)],
                        half: [inner, 0.5 * f.mesh_wire_m, 0.5 * (top - bottom)],
                        yaw,
                        cell_m: f.mesh_cell_m,
                        wire_m: f.mesh_wire_m,
                    });
                    mats.push(Material::Metal);
                } else {
                    for r in 0..f.rails {
                        let z = gz + f.height_m * (r as f64 + 1.0) / (f.rails as f64 + 0.6);
                        shapes.push(Shape::Box {
                            center: [x, y, z],
                            half: [inner, 0.5 * f.rail_thickness_m, 0.5 * f.rail_thickness_m],
                            yaw,
                        });
                        mats.push(Material::Wood);
                    }
                }
            }
            if runs_clear(&shapes) {
                out.extend(
                    shapes
                        .into_iter()
                        .zip(mats)
                        .map(|(shape, material)| Obstacle { shape, material }),
                );
                break;
            }
        }
    }

    // Walls.
    let w = &o.walls;
    let mut rng = Rng::new(desc.seed ^ 0x3a11);
    for _ in 0..w.count {
        for _attempt in 0..60 {
            let (a, yaw, side) = line_start(&mut rng, w.offset_m);
            let len = rng.range(w.length_m[0], w.length_m[1]);
            let h = rng.range(w.height_m[0], w.height_m[1]);
            let (sy, cy) = yaw.sin_cos();
            // Push the wall outwards by half its thickness so `offset` is its near face.
            let (ox, oy) = (
                -sy * side * 0.5 * w.thickness_m,
                cy * side * 0.5 * w.thickness_m,
            );
            let (cx, cyy) = (a[0] + cy * 0.5 * len + ox, a[1] + sy * 0.5 * len + oy);
            let (lo, hi) = ground_range(terrain, cx, cyy, 0.5 * len);
            let shape = Shape::Box {
                center: [cx, cyy, 0.5 * (lo - 0.2 + hi + h)],
                half: [0.5 * len, 0.5 * w.thickness_m, 0.5 * (hi + h - lo + 0.2)],
                yaw,
            };
            if runs_clear(std::slice::from_ref(&shape)) {
                out.push(Obstacle {
                    shape,
                    material: Material::Concrete,
                });
                break;
            }
        }
    }

    // Kerbs: 1 m pieces that follow the path at a constant offset.
    let k = &o.kerbs;
    let mut rng = Rng::new(desc.seed ^ 0x6e2b);
    for _ in 0..k.count {
        for _attempt in 0..60 {
            let s0 = rng.range(0.0, path.length_m());
            let side = if rng.uniform() < 0.5 { -1.0 } else { 1.0 };
            let off = side * (rng.range(k.offset_m[0], k.offset_m[1]) + 0.5 * k.width_m);
            let len = rng.range(k.length_m[0], k.length_m[1]);
            let n = len.ceil() as usize;
            let mut shapes = Vec::with_capacity(n);
            for q in 0..n {
                let p = path.pose_at_s(s0 + q as f64 + 0.5);
                let (sy, cy) = p.yaw.sin_cos();
                let (x, y) = (p.xy[0] - sy * off, p.xy[1] + cy * off);
                let (lo, _) = ground_range(terrain, x, y, 0.5);
                let top = terrain.height(x, y) + k.height_m;
                shapes.push(Shape::Box {
                    center: [x, y, 0.5 * (top + lo - 0.2)],
                    half: [0.5, 0.5 * k.width_m, 0.5 * (top - lo + 0.2)],
                    yaw: p.yaw,
                });
            }
            if runs_clear(&shapes) {
                out.extend(shapes.into_iter().map(|shape| Obstacle {
                    shape,
                    material: Material::Concrete,
                }));
                break;
            }
        }
    }

    // Stairs: steps rising away from the path.
    let st = &o.stairs;
    let mut rng = Rng::new(desc.seed ^ 0x57a1);
    for _ in 0..st.count {
        for _attempt in 0..60 {
            let (a, yaw, side) = line_start(&mut rng, st.offset_m);
            let (sy, cy) = yaw.sin_cos();
            let (nx, ny) = (-sy * side, cy * side);
            let (lo, _) = ground_range(
                terrain,
                a[0] + nx * 0.5 * st.steps as f64 * st.step_depth_m,
                a[1] + ny * 0.5 * st.steps as f64 * st.step_depth_m,
                0.5 * st.width_m.max(st.steps as f64 * st.step_depth_m),
            );
            let base = terrain.height(a[0], a[1]);
            let shapes: Vec<Shape> = (0..st.steps)
                .map(|q| {
                    let d = (q as f64 + 0.5) * st.step_depth_m;
                    let top = base + (q as f64 + 1.0) * st.step_height_m;
                    // Each step runs from the ground to its tread; the flight's far end is solid.
                    Shape::Box {
                        center: [a[0] + nx * d, a[1] + ny * d, 0.5 * (top + lo - 0.2)],
                        half: [
                            0.5 * st.width_m,
                            0.5 * st.step_depth_m,
                            0.5 * (top - lo + 0.2),
                        ],
                        yaw,
                    }
                })
                .collect();
            if runs_clear(&shapes) {
                out.extend(shapes.into_iter().map(|shape| Obstacle {
                    shape,
                    material: Material::Concrete,
                }));
                break;
            }
        }
    }
    out
}
