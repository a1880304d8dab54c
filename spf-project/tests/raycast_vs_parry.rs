//! The dedicated grid ray caster against parry3d 0.31's `HeightField` (same triangulation: the
//! vertices are the cell centres, parry x = map x, parry z = map y, parry y = height).

use parry3d::math::Vector;
use parry3d::query::{Ray, RayCast};
use parry3d::shape::HeightField;
use parry3d::utils::Array2;
use spf_project::{RayHit, SupportSurface};
use spf_types::GridMap;

mod common;

use common::Rng;

/// Rolling terrain with cell-scale roughness: 60 × 80 cells at 0.1 m.
fn terrain(seed: u64) -> GridMap {
    let mut rng = Rng(seed);
    let mut map = GridMap::new("odom", 0.1, [-3.0, -4.0], 60, 80);
    let (rows, cols) = (map.rows, map.cols);
    let centres: Vec<[f64; 2]> = (0..rows * cols)
        .map(|i| map.cell_center(i / cols, i % cols))
        .collect();
    let e = map.add_layer("elevation");
    for (h, [x, y]) in e.iter_mut().zip(&centres) {
        *h = (0.3 * (0.9 * x).sin() + 0.2 * (1.3 * y + 0.4).cos() + 0.03 * rng.range(-1.0, 1.0))
            as f32;
    }
    let v = map.add_layer("variance");
    for v in v.iter_mut() {
        *v = rng.range(0.0, 0.06) as f32;
    }
    map
}

/// parry's height field for `map`, and its centre in map coordinates.
fn parry_field(map: &GridMap) -> (HeightField, [f64; 2]) {
    let e = map.layer("elevation").unwrap();
    let (rows, cols) = (map.rows, map.cols);
    // parry's Array2 is column-major: entry (i, j) at i + j·nrows; i runs along parry z (map y).
    let mut data = vec![0.0f32; rows * cols];
    for r in 0..rows {
        for c in 0..cols {
            data[r + c * rows] = e[r * cols + c];
        }
    }
    let res = map.resolution_m;
    let scale = Vector::new(
        ((cols - 1) as f64 * res) as f32,
        1.0,
        ((rows - 1) as f64 * res) as f32,
    );
    let first = map.cell_center(0, 0);
    let centre = [
        first[0] + 0.5 * (cols - 1) as f64 * res,
        first[1] + 0.5 * (rows - 1) as f64 * res,
    ];
    (
        HeightField::new(Array2::new(rows, cols, data), scale),
        centre,
    )
}

fn parry_cast(
    hf: &HeightField,
    centre: [f64; 2],
    o: [f64; 3],
    d: [f64; 3],
    max: f64,
) -> Option<f64> {
    let ray = Ray::new(
        Vector::new(
            (o[0] - centre[0]) as f32,
            o[2] as f32,
            (o[1] - centre[1]) as f32,
        ),
        Vector::new(d[0] as f32, d[2] as f32, d[1] as f32),
    );
    hf.cast_local_ray(&ray, max as f32, true).map(f64::from)
}

#[test]
fn random_rays_agree_with_parry_heightfield() {
    for seed in [1u64, 7, 42] {
        let map = terrain(seed);
        let surface = SupportSurface::from_grid_map(&map, "elevation", "variance").unwrap();
        let (hf, centre) = parry_field(&map);
        let mut rng = Rng(seed * 1000 + 3);
        let (mut both, mut neither, mut close_calls) = (0, 0, 0);
        for _ in 0..4000 {
            // Origins above the terrain (max 0.53 m) inside or near the map, any downward-ish ray.
            let o = [
                rng.range(-3.5, 5.5),
                rng.range(-4.5, 2.5),
                rng.range(0.7, 2.0),
            ];
            let (az, el) = (rng.range(-3.2, 3.2), rng.range(-1.5, 0.05));
            let d = [el.cos() * az.cos(), el.cos() * az.sin(), el.sin()];
            let ours = surface.cast_ray(o, d, 12.0);
            let theirs = parry_cast(&hf, centre, o, d, 12.0);
            match (ours, theirs) {
                (RayHit::Hit { range_m, row, col }, Some(t)) => {
                    both += 1;
                    // f32 in parry: ~1e-6 relative on coordinates of a few metres.
                    assert!((range_m - t).abs() < 2e-4, "{o:?} {d:?}: {range_m} vs {t}");
                    let p = [o[0] + range_m * d[0], o[1] + range_m * d[1]];
                    assert_eq!(map.cell_of(p[0], p[1]), Some((row, col)));
                }
                (RayHit::Miss, None) => neither += 1,
                (ours, theirs) => {
                    // Only grazing contacts at the edge of the range or map may differ in f32:
                    // check that the hit is within a hair of that edge.
                    let t = match (ours, theirs) {
                        (RayHit::Hit { range_m, .. }, None) => range_m,
                        (_, Some(t)) => t,
                        _ => unreachable!(),
                    };
                    let p = [o[0] + t * d[0], o[1] + t * d[1]];
                    let first = map.cell_center(0, 0);
                    let last = map.cell_center(map.rows - 1, map.cols - 1);
                    let edge = (p[0] - first[0])
                        .abs()
                        .min((p[0] - last[0]).abs())
                        .min((p[1] - first[1]).abs())
                        .min((p[1] - last[1]).abs())
                        .min((12.0 - t).abs());
                    assert!(edge < 1e-4, "{o:?} {d:?}: ours {ours:?}, parry {theirs:?}");
                    close_calls += 1;
                }
            }
        }
        eprintln!("seed {seed}: {both} both, {neither} neither, {close_calls} edge");
        assert!(
            both > 1500 && neither > 300,
            "seed {seed}: {both} hits, {neither} misses"
        );
        assert!(close_calls < 5, "seed {seed}: {close_calls} edge cases");
    }
}

#[test]
fn removed_cells_in_parry_are_unknown_quads_here() {
    // Punch a hole: quads with a NaN corner are unknown here; in parry the same quads' triangles
    // are removed. Rays that reach the surface before any hole agree; rays through the hole stop
    // here (no label) while parry's pass through.
    let mut map = terrain(5);
    let cols = map.cols;
    let (hole_r, hole_c) = (30usize, 40usize);
    map.layer_mut("elevation").unwrap()[hole_r * cols + hole_c] = f32::NAN;
    let surface = SupportSurface::from_grid_map(&map, "elevation", "variance").unwrap();
    let first = map.cell_center(hole_r, hole_c);
    // A ray from straight above the unknown cell's centre: it enters the unknown quads.
    let o = [first[0] + 0.01, first[1] + 0.01, 1.5];
    assert!(matches!(
        surface.cast_ray(o, [0.0, 0.0, -1.0], 10.0),
        RayHit::Unknown { .. }
    ));
    // A ray straight down one cell away from the hole's quads hits normally.
    let o = [first[0] + 0.25, first[1] + 0.25, 1.5];
    assert!(matches!(
        surface.cast_ray(o, [0.0, 0.0, -1.0], 10.0),
        RayHit::Hit { .. }
    ));
}
