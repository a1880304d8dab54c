//! Support surface of a synthetic 10-minute walk (criterion).
//!
//! The walk: 600 s at 0.5 m/s along a gently winding path, 4 feet each touching down twice per
//! second (trot phase offsets), ANYmal-like foot offsets (±0.35 m, ±0.2 m), 2 cm foothold
//! scatter and heights from a smooth function plus 5 mm noise; SplitMix64 seeded with 42.
//! The footholds are also written to `$CARGO_TARGET_DIR/spf-gp-bench/footholds_10min.csv` (or
//! `target/…`) so the Python peer (`spf-gp/bench/support_surface_sklearn.py`) solves the same
//! problem; our maps go next to them for the peer's cross-check.

use std::io::Write;
use std::path::PathBuf;

use criterion::{Criterion, criterion_group, criterion_main};
use spf_gp::surface::TileAnchor;
use spf_gp::{HyperParameters, SupportSurface, TiledGpConfig};

struct SplitMix64(u64);
impl SplitMix64 {
    fn next_f64(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    }
    /// Uniform in [-a, a].
    fn sym(&mut self, a: f64) -> f64 {
        a * (2.0 * self.next_f64() - 1.0)
    }
}

fn ground(x: f64, y: f64) -> f64 {
    0.5 * (0.05 * x).sin() + 0.3 * (0.07 * y).cos() + 0.1 * (0.5 * x).sin() * (0.4 * y).cos()
}

/// Footholds `[x, y, z]` of the 10-minute walk.
fn walk_10min(seed: u64) -> Vec<[f64; 3]> {
    let mut rng = SplitMix64(seed);
    let (duration_s, speed_mps, dt) = (600.0, 0.5, 0.01);
    let feet = [
        (0.35, 0.2, 0.0),
        (0.35, -0.2, 0.25),
        (-0.35, 0.2, 0.25),
        (-0.35, -0.2, 0.0),
    ];
    let step_period_s = 0.5; // 2 steps per second per foot
    let mut out = Vec::new();
    let (mut x, mut y, mut heading) = (0.0f64, 0.0f64, 0.0f64);
    let mut next_touchdown: Vec<f64> = feet.iter().map(|f| f.2).collect();
    let mut t = 0.0;
    while t < duration_s {
        for (k, &(fx, fy, _)) in feet.iter().enumerate() {
            if t >= next_touchdown[k] {
                let (s, c) = heading.sin_cos();
                let px = x + c * fx - s * fy + rng.sym(0.02);
                let py = y + s * fx + c * fy + rng.sym(0.02);
                out.push([px, py, ground(px, py) + rng.sym(0.005)]);
                next_touchdown[k] += step_period_s;
            }
        }
        // Heading rate: a slow sinusoid, so the path winds (turning radius ≥ 5 m).
        heading += dt * 0.1 * (2.0 * std::f64::consts::PI * t / 90.0).sin();
        x += dt * speed_mps * heading.cos();
        y += dt * speed_mps * heading.sin();
        t += dt;
    }
    out
}

fn out_dir() -> PathBuf {
    let target = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target"));
    target.join("spf-gp-bench")
}

fn write_csv(path: &PathBuf, header: &str, rows: impl Iterator<Item = String>) {
    let mut f = std::io::BufWriter::new(std::fs::File::create(path).expect("bench output file"));
    writeln!(f, "{header}").expect("write");
    for r in rows {
        writeln!(f, "{r}").expect("write");
    }
}

fn write_map(name: &str, s: &SupportSurface) {
    let map = &s.map;
    let elev = map.layer("elevation").expect("elevation");
    let var = map.layer("variance").expect("variance");
    let ix0 = (map.origin_xy_m[0] / map.resolution_m).round() as i64;
    let iy0 = (map.origin_xy_m[1] / map.resolution_m).round() as i64;
    let rows = (0..map.rows * map.cols)
        .filter(|&k| !elev[k].is_nan())
        .map(|k| {
            let (r, c) = (k / map.cols, k % map.cols);
            format!(
                "{},{},{},{}",
                ix0 + c as i64,
                iy0 + r as i64,
                elev[k],
                var[k]
            )
        });
    write_csv(&out_dir().join(name), "ix,iy,elevation,variance", rows);
}

fn bench(c: &mut Criterion) {
    let footholds = walk_10min(42);
    std::fs::create_dir_all(out_dir()).expect("bench dir");
    write_csv(
        &out_dir().join("footholds_10min.csv"),
        "x,y,z",
        footholds
            .iter()
            .map(|p| format!("{},{},{}", p[0], p[1], p[2])),
    );
    // The paper defaults, with the tile lattice counted from a 2 m padded corner as the reference
    // (and the Python peer) does, so both solve the identical problem; the default `Global`
    // anchor only shifts the lattice and costs the same.
    let paper = TiledGpConfig {
        tile_anchor: TileAnchor::MapCorner,
        pad_m: 2.0,
        ..TiledGpConfig::default()
    };
    let reference = TiledGpConfig::reference_compat();
    let fitted = TiledGpConfig {
        hyper_parameters: HyperParameters::FitGlobal,
        ..paper.clone()
    };
    for (name, cfg) in [
        ("paper", &paper),
        ("reference", &reference),
        ("fit_global", &fitted),
    ] {
        let s = SupportSurface::build(&footholds, cfg).expect("surface");
        eprintln!(
            "{name}: {} footholds, {} occupied cells, {} tiles ({} failed), {} predicted cells, map {}x{}",
            footholds.len(),
            s.stats.cells_occupied,
            s.stats.tiles,
            s.stats.tiles_failed,
            s.stats.cells_predicted,
            s.map.rows,
            s.map.cols
        );
        eprintln!("  hyper-parameters: {:?}", s.stats.gp);
        write_map(&format!("ours_{name}.csv"), &s);
    }
    let mut g = c.benchmark_group("support_surface_10min_walk");
    g.sample_size(10);
    g.bench_function("paper_default", |b| {
        b.iter(|| SupportSurface::build(&footholds, &paper).expect("surface"))
    });
    g.bench_function("reference_compat", |b| {
        b.iter(|| SupportSurface::build(&footholds, &reference).expect("surface"))
    });
    g.bench_function("fit_global", |b| {
        b.iter(|| SupportSurface::build(&footholds, &fitted).expect("surface"))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
