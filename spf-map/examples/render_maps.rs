//! Render the maps of a synthetic walk over grass-covered rolling ground into PNGs:
//! `cargo run -p spf-map --example render_maps -- OUT_DIR` writes `raw_elevation.png`,
//! `raw_smooth.png`, `raw_variance.png`, `filtered_elevation.png` and
//! `filtered_traversability.png` (geometric estimator), unknown cells grey.

use spf_map::render::{RenderOptions, render_png};
use spf_map::{
    ElevationMap, ElevationMapConfig, GeometricTraversabilityConfig, smooth_layer,
    traversability_geometric,
};
use spf_types::{Isometry, PointCloud, Stamp};

fn surface(x: f64, y: f64) -> f64 {
    0.15 * (0.8 * x).sin() + 0.05 * (1.3 * y).cos() + if x > 3.5 { 0.25 } else { 0.0 }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = std::path::PathBuf::from(std::env::args().nth(1).unwrap_or_else(|| ".".into()));
    std::fs::create_dir_all(&out)?;
    let mut raw = ElevationMap::new(ElevationMapConfig::default())?;
    let mut filtered = ElevationMap::new(ElevationMapConfig::default())?;
    let mut s: u64 = 7;
    let mut rnd = || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    for k in 0..20 {
        let x = 0.1 * k as f64;
        let base = [x, 0.0, surface(x, 0.0) + 0.5];
        let (mut rp, mut fp) = (Vec::new(), Vec::new());
        for _ in 0..20_000 {
            let r = 0.5 + 3.0 * rnd();
            let a = (rnd() - 0.5) * 1.6;
            let (px, py) = (x + r * a.cos(), r * a.sin());
            let z = surface(px, py);
            rp.push([px as f32, py as f32, (z + 0.3 * rnd()) as f32]);
            fp.push([px as f32, py as f32, (z + 0.01 * rnd()) as f32]);
        }
        for (map, pts) in [(&mut raw, rp), (&mut filtered, fp)] {
            map.move_to(base)?;
            let cloud = PointCloud::unorganised(Stamp(0), "odom", pts);
            map.update(&cloud, &Isometry::identity(), base, Stamp(k * 100_000_000))?;
        }
    }
    let mut g = raw.grid_map();
    let smooth = smooth_layer(&g, "elevation")?;
    g.layers.push(("smooth".into(), smooth));
    let range = RenderOptions {
        range: Some([-0.3, 0.6]),
        ..Default::default()
    };
    render_png(&g, "elevation", out.join("raw_elevation.png"), &range)?;
    render_png(&g, "smooth", out.join("raw_smooth.png"), &range)?;
    render_png(
        &g,
        "variance",
        out.join("raw_variance.png"),
        &RenderOptions::default(),
    )?;
    let mut f = filtered.grid_map();
    render_png(&f, "elevation", out.join("filtered_elevation.png"), &range)?;
    let t = traversability_geometric(&f, "elevation", &GeometricTraversabilityConfig::default())?;
    f.layers.push(("traversability".into(), t.traversability));
    render_png(
        &f,
        "traversability",
        out.join("filtered_traversability.png"),
        &RenderOptions::traversability(),
    )?;
    println!("wrote 5 PNGs to {}", out.display());
    Ok(())
}
