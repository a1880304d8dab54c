use std::path::PathBuf;

use anyhow::Context;
use spf_cli::labels::{LabelsConfig, SegSource, run_labels};

/// `spf labels REC.mcap --out DATASET [--config spf.toml]`: self-supervised support-surface labels
/// for every sampled camera frame, written as a dataset (+ `report.json` when the recording has
/// ground truth).
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The recording.
    recording: PathBuf,
    /// Output dataset folder.
    #[arg(long)]
    out: PathBuf,
    /// `spf.toml` with `[labels]` and `[io.topics]` sections.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Environment name stored in the dataset (default: the recording's file stem).
    #[arg(long)]
    environment: Option<String>,
    /// Folder of hand-labelled PNG masks named `<stamp_ns>.png` (0 rigid, 1 support, 255
    /// unknown); default: the recording's `/gt/class` on the configured subsample.
    #[arg(long)]
    masks: Option<PathBuf>,
    /// Write no segmentation labels at all.
    #[arg(long, conflicts_with = "masks")]
    no_seg: bool,
    /// Write PNGs of one sample's label, variance, LiDAR image and GP map here.
    #[arg(long)]
    preview: Option<PathBuf>,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let (cfg, topics) = match &a.config {
        Some(p) => LabelsConfig::from_toml_file(p)?,
        None => (LabelsConfig::default(), Default::default()),
    };
    let env = a.environment.clone().unwrap_or_else(|| {
        a.recording
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default()
    });
    let seg = match (&a.masks, a.no_seg) {
        (Some(d), _) => SegSource::Folder(d.clone()),
        (None, true) => SegSource::None,
        (None, false) => SegSource::GroundTruth,
    };
    let report = run_labels(
        &a.recording,
        &a.out,
        &cfg,
        &topics,
        &env,
        &seg,
        a.preview.as_deref(),
    )
    .with_context(|| format!("spf labels {}", a.recording.display()))?;
    println!("{}", serde_json::to_string_pretty(&report)?);
    Ok(())
}
