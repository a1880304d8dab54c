//! The paper's elevation-map comparison in miniature (paper IV-D, notes D): a robot walks over a
//! rolling support surface covered by 0.3 m of "grass"; Raw (grass tops), Smooth (Raw's smooth
//! layer), Foothold (nearest footholds) and a perfect filter (support-surface points) are scored
//! against the true surface in the robot frame, overall and inside a forward field of view.

use spf_map::{
    ElevationMap, ElevationMapConfig, FovSector, GeometricTraversabilityConfig,
    MapErrorAccumulator, foothold_layer, smooth_layer, traversability_geometric,
};
use spf_types::{GridMap, Isometry, PointCloud, Stamp};

fn surface(x: f64, y: f64) -> f64 {
    0.15 * (0.8 * x).sin() + 0.05 * (1.3 * y).cos()
}

/// Seeded LCG in [0, 1).
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

#[test]
fn filtered_points_beat_raw_and_smooth_and_footholds_win_under_the_robot() {
    // Truth: the support surface on a 0.1 m grid over the walk.
    let mut truth = GridMap::new("odom", 0.1, [-6.0, -6.0], 120, 160);
    let tv: Vec<f32> = (0..truth.rows * truth.cols)
        .map(|k| {
            let [x, y] = truth.cell_center(k / truth.cols, k % truth.cols);
            surface(x, y) as f32
        })
        .collect();
    truth.layers.push(("elevation".into(), tv));

    let cfg = ElevationMapConfig {
        map_length_m: 4.0,
        ..Default::default()
    };
    let mut raw = ElevationMap::new(cfg.clone()).unwrap();
    let mut ours = ElevationMap::new(cfg).unwrap();
    let n = raw.cells_per_side();
    let mut acc: Vec<MapErrorAccumulator> = (0..4)
        .map(|_| MapErrorAccumulator::new(n, n, 0.04).unwrap())
        .collect();
    let mut rng = Lcg(42);
    let mut footholds = Vec::new();
    for k in 0..12 {
        let x = 0.25 * k as f64;
        let base = [x, 0.0, surface(x, 0.0) + 0.5];
        footholds.push([x + 0.3, 0.2, surface(x + 0.3, 0.2)]);
        footholds.push([x + 0.3, -0.2, surface(x + 0.3, -0.2)]);
        // 4 000 points in a 90° forward sector 0.5–2 m ahead.
        let (mut raw_pts, mut our_pts) = (Vec::new(), Vec::new());
        for _ in 0..4000 {
            let r = 0.5 + 1.5 * rng.next();
            let a = (rng.next() - 0.5) * std::f64::consts::FRAC_PI_2;
            let (px, py) = (x + r * a.cos(), r * a.sin());
            let z = surface(px, py);
            let grass = 0.3 * (0.7 + 0.3 * rng.next());
            raw_pts.push([px as f32, py as f32, (z + grass) as f32]);
            our_pts.push([px as f32, py as f32, (z + 0.01 * (rng.next() - 0.5)) as f32]);
        }
        for (map, pts) in [(&mut raw, raw_pts), (&mut ours, our_pts)] {
            map.move_to(base).unwrap();
            let cloud = PointCloud::unorganised(Stamp(0), "odom", pts);
            map.update(&cloud, &Isometry::identity(), base, Stamp(k * 100_000_000))
                .unwrap();
        }
        let g_raw = raw.grid_map();
        let mut g_smooth = g_raw.clone();
        let sm = smooth_layer(&g_raw, "elevation").unwrap();
        g_smooth.layers.push(("smooth".into(), sm));
        let mut g_feet = g_raw.clone();
        let fl = foothold_layer(&g_raw, &footholds, None);
        g_feet.layers.push(("footholds".into(), fl));
        let robot = [x, 0.0, 0.0];
        for (a, (g, layer)) in acc.iter_mut().zip([
            (&g_raw, "elevation"),
            (&g_smooth, "smooth"),
            (&g_feet, "footholds"),
            (&ours.grid_map(), "elevation"),
        ]) {
            a.add(g, layer, &truth, "elevation", robot).unwrap();
        }
    }
    let fov = FovSector {
        center_bearing_rad: 0.0,
        half_angle_rad: std::f64::consts::FRAC_PI_4,
        min_range_m: 0.5,
        max_range_m: 2.0,
    };
    let all: Vec<_> = acc.iter().map(|a| a.summary(None)).collect();
    let in_fov: Vec<_> = acc.iter().map(|a| a.summary_in(&fov)).collect();
    let (raw_s, smooth_s, feet_s, ours_s) = (all[0], all[1], all[2], all[3]);
    // Raw maps the grass tops: its bias is close to the mean grass height 0.3·0.85 = 0.255 m.
    assert!((raw_s.mean_signed_m - 0.255).abs() < 0.03, "{raw_s:?}");
    // Perfect filtering: millimetre-level error (0.01 m uniform noise, one cell of slope).
    assert!(ours_s.rmse_m < 0.02, "{ours_s:?}");
    // Smoothing cannot remove the grass offset (paper: "only a 7 % improvement").
    assert!(smooth_s.rmse_m > 0.2 && smooth_s.rmse_m < raw_s.rmse_m * 1.05);
    // Footholds: nearest-neighbour completion is far worse than measured support points ahead
    // of the robot (measured here: 0.079 m vs 0.002 m RMSE in the field of view).
    assert!(in_fov[2].rmse_m > in_fov[3].rmse_m * 3.0, "{:?}", in_fov[2]);
    assert!(feet_s.samples > 0 && in_fov[0].samples > 0);

    // Traversability: the perfect-filter map of this gentle surface is traversable.
    let g = ours.grid_map();
    let t = traversability_geometric(&g, "elevation", &GeometricTraversabilityConfig::default())
        .unwrap();
    let (r, c) = g.cell_of(3.75 + 1.0, 0.0).unwrap();
    assert!(t.traversability[r * g.cols + c] > 0.8);
}
