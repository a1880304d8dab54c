use std::path::PathBuf;

use anyhow::Context;
use spf_cli::map::{MapRunConfig, run_map};

/// `spf map REC.mcap [--points-topic /spf/points] --out DIR|OUT.mcap`: elevation maps (Raw or SPF, plus
/// the Smooth and Foothold baselines), their errors against `/gt/support` accumulated in the
/// robot frame, PNGs, and `maps.mcap` with `grid_map_msgs/GridMap` layers.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The recording.
    recording: PathBuf,
    /// Output folder, or an `.mcap` file for the maps (the PNGs and the report then go into
    /// the folder of its name without the extension).
    #[arg(long)]
    out: PathBuf,
    /// Point-cloud topic to map (default: the recording's LiDAR).
    #[arg(long)]
    points_topic: Option<String>,
    /// `spf.toml` with a `[map]` section.
    #[arg(long)]
    config: Option<PathBuf>,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let (mut cfg, topics) = match &a.config {
        Some(p) => spf_cli::config::section_from_toml::<MapRunConfig>(p, "map")?,
        None => (MapRunConfig::default(), Default::default()),
    };
    if a.points_topic.is_some() {
        cfg.points_topic = a.points_topic.clone();
    }
    let report = run_map(&a.recording, &a.out, &cfg, &topics)
        .with_context(|| format!("spf map {}", a.recording.display()))?;
    println!("{}", serde_json::to_string_pretty(&report)?);
    Ok(())
}
