use std::path::PathBuf;

use anyhow::{Context, bail};
use spf_cli::record::{DriftConfig, RecordConfig, record};
use spf_sim::{SimConfig, Simulation, World, WorldDesc};

/// `spf sim --world meadow|hillside|forest|urban|PATH.toml --seconds S --seed N --out REC.mcap`:
/// a synthetic recording (ROS 2 CDR MCAP, or ROS 1 with `--ros1`) with ground truth under `/gt/…`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// A preset (`meadow`, `hillside`, `forest`, `urban`) or a world TOML file.
    #[arg(long)]
    world: String,
    /// Simulated duration, s.
    #[arg(long, default_value_t = 60.0)]
    seconds: f64,
    /// Seed of the world and the sensors.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output MCAP file.
    #[arg(long)]
    out: PathBuf,
    /// Write ROS 1 (`ros1msg`) messages instead of ROS 2 CDR.
    #[arg(long)]
    ros1: bool,
    /// Camera image size, `WxH` (intrinsics scale with it).
    #[arg(long)]
    image_size: Option<String>,
    /// Camera rate, Hz.
    #[arg(long)]
    camera_hz: Option<f64>,
    /// LiDAR azimuth columns per scan.
    #[arg(long)]
    lidar_columns: Option<u32>,
    /// LiDAR beam divergence (full angle), mrad: returns in vegetation from the first blade in
    /// the widening footprint (default 3; 0: an ideal ray).
    #[arg(long)]
    lidar_divergence_mrad: Option<f64>,
    /// Odometry drift speed, m/s (0 = none).
    #[arg(long, default_value_t = 0.0)]
    drift: f64,
    /// Write preview PNGs (rendered frames, LiDAR over image, ground truth) into this folder.
    #[arg(long)]
    preview: Option<PathBuf>,
}

fn parse_size(s: &str) -> anyhow::Result<(u32, u32)> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .with_context(|| format!("--image-size `{s}`: expected WxH"))?;
    let (w, h): (u32, u32) = (
        w.parse().context("--image-size width")?,
        h.parse().context("--image-size height")?,
    );
    if w < 8 || h < 8 {
        bail!("--image-size {w}x{h}: at least 8x8");
    }
    Ok((w, h))
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let mut desc = WorldDesc::load(&a.world).with_context(|| format!("world `{}`", a.world))?;
    desc.seed = desc.seed.wrapping_add(a.seed);
    let world = World::build(&desc)?;
    let mut cfg = SimConfig {
        seed: a.seed,
        ..SimConfig::default()
    };
    if let Some(s) = &a.image_size {
        let (w, h) = parse_size(s)?;
        cfg.camera.width = w;
        cfg.camera.height = h;
    }
    if let Some(hz) = a.camera_hz {
        cfg.camera.rate_hz = hz;
    }
    if let Some(c) = a.lidar_columns {
        cfg.lidar.columns = c;
    }
    if let Some(m) = a.lidar_divergence_mrad {
        cfg.lidar.beam_divergence_mrad = m;
    }
    let sim = Simulation::new(world, cfg)?;
    if let Some(dir) = &a.preview {
        for (k, t) in [0.0, a.seconds * 0.5, a.seconds].into_iter().enumerate() {
            let frame = sim.render_camera(t);
            let cloud = sim.lidar_scan(t);
            spf_sim::preview::write_preview(&sim, &frame, &cloud, t, dir, &format!("frame{k}"))?;
        }
    }
    let rc = RecordConfig {
        seconds: a.seconds,
        ros1: a.ros1,
        drift: DriftConfig {
            speed_m_per_s: a.drift,
            ..Default::default()
        },
        ..Default::default()
    };
    let bar = indicatif::ProgressBar::new(1000).with_message(format!("sim {}", a.world));
    bar.set_style(
        indicatif::ProgressStyle::with_template("{msg} [{bar:30}] {percent}% eta {eta}")
            .expect("valid template"),
    );
    let start = std::time::Instant::now();
    let report = record(&sim, &rc, &a.out, |f| bar.set_position((f * 1000.0) as u64))?;
    bar.finish_and_clear();
    if report.joint_states_dropped > 0 {
        log::warn!(
            "{}: {} of {} joint-state samples dropped: the gait put a foot out of the leg's reach there (IK failed)",
            a.out.display(),
            report.joint_states_dropped,
            report.joint_states + report.joint_states_dropped
        );
    }
    eprintln!(
        "{}: {:.0} s simulated in {:.1} s, {} camera frames, {} scans, {:.2} MB ({:.2} MB per recorded s)",
        a.out.display(),
        report.seconds,
        start.elapsed().as_secs_f64(),
        report.camera_frames,
        report.lidar_scans,
        report.bytes as f64 / 1e6,
        report.bytes as f64 / 1e6 / report.seconds
    );
    Ok(())
}
