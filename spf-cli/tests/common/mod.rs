//! Set-up shared by the CLI integration tests.

use std::path::Path;

use spf_cli::record::{RecordConfig, RecordReport, record};
use spf_sim::{SimConfig, Simulation, World, WorldDesc};

/// Records `seconds` of the built-in `meadow` world with `seed` at test size (96 × 72 px
/// camera, 360-column LiDAR, other sensors at their defaults) to `path`.
pub fn record_tiny_meadow(seed: u64, seconds: f64, path: &Path) -> RecordReport {
    let desc = WorldDesc::load("meadow").unwrap();
    let mut cfg = SimConfig {
        seed,
        ..SimConfig::default()
    };
    cfg.camera.width = 96;
    cfg.camera.height = 72;
    cfg.lidar.columns = 360;
    let sim = Simulation::new(World::build(&desc).unwrap(), cfg).unwrap();
    let rc = RecordConfig {
        seconds,
        ..Default::default()
    };
    record(&sim, &rc, path, |_| {}).unwrap()
}
