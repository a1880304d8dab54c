//! `spf eval MODEL_DIR DATASET... [--json] [--out DIR]`: Tables I and II of the paper.

use std::path::PathBuf;

use anyhow::Context;
use spf_cli::eval::{EvalConfig, box_plot, evaluate_model, json, markdown, model_dirs, scores};
use spf_net::checkpoint::Weights;
use spf_net::train::select_device;

/// Arguments of `spf eval`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Model folder (`spf train --out`; with several seeds, its `seed_*` folders are averaged).
    pub model: PathBuf,
    /// Dataset folders (`spf labels` output), one or more per environment.
    #[arg(required = true)]
    pub datasets: Vec<PathBuf>,
    /// Print the JSON report instead of the tables.
    #[arg(long)]
    pub json: bool,
    /// Write `eval.md`, `eval.json` and the box plots `error_vs_distance_ENV.png` here.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Largest range counted, m (paper: 5).
    #[arg(long, default_value_t = 5.0)]
    pub max_range: f32,
    /// Largest label variance counted, m² (paper: 0.03).
    #[arg(long, default_value_t = 0.03)]
    pub max_variance: f32,
    /// Use the weights after the last step instead of the best validation step.
    #[arg(long)]
    pub last: bool,
    /// An environment to score on its own but leave out of `All` (repeatable; the paper's All
    /// pools its training environments, e.g. `--domain-shift urban`).
    #[arg(long = "domain-shift", value_name = "ENV")]
    pub domain_shift: Vec<String>,
    /// Score as if the camera had failed: black RGB input, the LiDAR kept (as the training's
    /// RGB modality dropout; not in the paper).
    #[arg(long)]
    pub camera_failure: bool,
    /// cpu | cuda | cuda:N.
    #[arg(long, default_value = "cpu")]
    pub device: String,
}

/// Run `spf eval`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let device = select_device(&args.device)?;
    let cfg = EvalConfig {
        max_range_m: args.max_range,
        max_variance_m2: args.max_variance,
        weights: if args.last {
            Weights::Last
        } else {
            Weights::Best
        },
        domain_shift: args.domain_shift.clone(),
        camera_failure: args.camera_failure,
        ..EvalConfig::default()
    };
    let models = model_dirs(&args.model)?;
    let per_seed = models
        .iter()
        .map(|m| evaluate_model(m, &args.datasets, &cfg, &device))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let sc = scores(&per_seed);
    let mut md = markdown(&sc, models.len());
    let mut js = json(&sc, &models);
    if args.camera_failure {
        md = format!("Camera failure: every frame scored with a black RGB input.\n{md}");
    }
    js["camera_failure"] = serde_json::json!(args.camera_failure);
    if !args.domain_shift.is_empty() {
        md = format!(
            "`All` leaves out the domain-shift environment(s) {}.\n{md}",
            args.domain_shift.join(", ")
        );
    }
    js["domain_shift"] = serde_json::json!(args.domain_shift);
    if let Some(dir) = &args.out {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        std::fs::write(dir.join("eval.md"), &md)?;
        std::fs::write(dir.join("eval.json"), serde_json::to_string_pretty(&js)?)?;
        for (env, e) in &per_seed[0] {
            box_plot(&dir.join(format!("error_vs_distance_{env}.png")), &e.label)?;
        }
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&js)?);
    } else {
        print!("{md}");
    }
    Ok(())
}
