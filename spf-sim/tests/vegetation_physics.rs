//! The grass model's physics: the LiDAR's free paths and the camera's blade intersections follow
//! the same Beer–Lambert extinction σ = 2·r·n·P(z)·|d_h'| (see `spf_sim::world::vegetation`).

use nalgebra::Vector3;
use spf_sim::rng::Rng;
use spf_sim::world::desc::{ObstaclesDesc, PathDesc, RocksDesc, TreesDesc};
use spf_sim::{World, WorldDesc};

/// Flat ground, uniform 0.6 m grass, no gaps, no bushes, no obstacles.
fn uniform_world() -> World {
    let mut d = WorldDesc::preset("meadow").unwrap();
    d.size_m = [30.0, 30.0];
    d.path = PathDesc {
        radius_m: 8.0,
        ..d.path
    };
    d.terrain.tilt = [0.0, 0.0];
    d.terrain.amplitude_m = 0.0;
    d.terrain.bump_amplitude_m = 0.0;
    d.vegetation.height_m = [0.6, 0.6];
    d.vegetation.gap_cover = 0.0;
    d.vegetation.density = [1.0, 1.0];
    d.vegetation.bushes_per_100m2 = 0.0;
    d.vegetation.blade_lean = 0.0;
    d.obstacles = ObstaclesDesc {
        trees: TreesDesc {
            per_100m2: 0.0,
            ..Default::default()
        },
        rocks: RocksDesc {
            per_100m2: 0.0,
            ..Default::default()
        },
        ..Default::default()
    };
    World::build(&d).unwrap()
}

#[test]
fn lidar_free_paths_are_exponential_with_the_model_extinction() {
    let w = uniform_world();
    let v = &w.desc().vegetation;
    // Horizontal rays at 0.2 m (z_rel = 1/3 < 0.5, so P = 1) with no lean: σ = 2 r n.
    let sigma = 2.0 * v.blade_radius_m * v.blade_density_per_m2;
    let mut rng = Rng::new(9);
    let n = 4000;
    let mut sum = 0.0;
    for k in 0..n {
        let a = k as f64 * 0.7;
        let o = Vector3::new(rng.range(-5.0, 5.0), rng.range(-5.0, 5.0), 0.2);
        let d = Vector3::new(a.cos(), a.sin(), 0.0);
        let tau = -(1.0 - rng.uniform()).ln();
        let hit = w
            .vegetation()
            .free_path_hit(w.terrain(), &o, &d, 0.0, 50.0, tau, 0.1, 0.0)
            .expect("dense grass stops the ray");
        sum += hit.t;
    }
    // Mean free path 1/σ; the sample mean of 4000 exponentials has a 1.6 % standard error.
    let mean = sum / n as f64;
    assert!(
        (mean * sigma - 1.0).abs() < 0.07,
        "mean {mean} vs 1/σ = {}",
        1.0 / sigma
    );
}

/// A diverging beam (footprint radius β·t) stops where the optical depth of the widened
/// blades, ∫ 2n(r + β t) dt = 2n(r t + β t²/2), reaches the drawn τ: returns come sooner than
/// the ideal ray's, the more so the farther they are.
#[test]
fn diverging_beams_return_where_the_widened_optical_depth_reaches_tau() {
    let w = uniform_world();
    let v = &w.desc().vegetation;
    let (r, n) = (v.blade_radius_m, v.blade_density_per_m2);
    let beta = 0.5 * 3e-3;
    let o = Vector3::new(0.3, -1.2, 0.2);
    let d = Vector3::new(0.6f64.cos(), 0.6f64.sin(), 0.0);
    for tau in [0.1, 0.5, 1.0, 2.0, 4.0] {
        let hit = |b: f64| {
            w.vegetation()
                .free_path_hit(w.terrain(), &o, &d, 0.0, 50.0, tau, 0.1, b)
                .expect("dense grass stops the ray")
                .t
        };
        let (ideal, beam) = (hit(0.0), hit(beta));
        // The ideal ray: σ t = τ exactly (uniform canopy, P = 1 at z_rel 1/3).
        assert!(
            (2.0 * r * n * ideal / tau - 1.0).abs() < 1e-6,
            "τ {tau}: {ideal}"
        );
        // The beam: the step-midpoint extinction integrates the linear growth exactly over
        // whole steps; the last, partial step is inverted with its whole step's midpoint
        // extinction, off by at most β·(dt/2)/r = 3 % of the local extinction here.
        let depth = 2.0 * n * (r * beam + 0.5 * beta * beam * beam);
        assert!(
            (depth / tau - 1.0).abs() < 0.03,
            "τ {tau}: {beam} (depth {depth})"
        );
        assert!(beam < ideal);
    }
}

#[test]
fn camera_blades_transmit_like_beer_lambert() {
    let w = uniform_world();
    let v = &w.desc().vegetation;
    let sigma = 2.0 * v.blade_radius_m * v.blade_density_per_m2;
    let path = 0.5;
    let n = 4000;
    let mut passed = 0;
    for k in 0..n {
        let a = k as f64 * 0.613;
        let o = Vector3::new(
            -5.0 + 0.013 * k as f64 % 10.0,
            -5.0 + (k as f64 * 0.0071) % 10.0,
            0.2,
        );
        let d = Vector3::new(a.cos(), a.sin(), 0.0);
        // Zero pixel footprint: exact blade intersections.
        if w.vegetation()
            .blade_hit(w.terrain(), &o, &d, 0.0, path, 0.0, k as u64)
            .is_none()
        {
            passed += 1;
        }
    }
    // Transmission over 0.5 m is exp(−σ·0.5) for a Poisson field of blades (one blade per cell
    // with probability 1 is a jittered lattice, slightly more regular than Poisson, so allow 0.05).
    let expected = (-sigma * path).exp();
    let got = passed as f64 / n as f64;
    assert!(
        (got - expected).abs() < 0.05,
        "transmission {got} vs {expected}"
    );
}
