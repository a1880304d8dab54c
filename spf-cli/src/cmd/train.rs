//! `spf train DATASET... --out MODEL_DIR`: train the SPF U-Net (paper IV-B).

use std::path::PathBuf;

use anyhow::{Context, bail};
use indicatif::{ProgressBar, ProgressStyle};
use spf_net::config::{Ablation, ClassWeights, Preset, SpfConfig};
use spf_net::train::{TrainRun, select_device, train};

/// Arguments of `spf train`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Dataset folders written by `spf labels`.
    #[arg(required = true)]
    pub datasets: Vec<PathBuf>,
    /// Model folder (with several seeds: one `seed_N` folder per seed inside it).
    #[arg(long)]
    pub out: PathBuf,
    /// Configuration preset: quick | cpu | paper.
    #[arg(long, default_value = "cpu")]
    pub preset: String,
    /// A JSON configuration file (an `SpfConfig`; overrides the preset).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// none | only-rgb | only-lidar | no-hand-label.
    #[arg(long, default_value = "none")]
    pub ablation: String,
    /// Seed of the (first) run.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Number of seeds (the paper: 10); seeds seed, seed+1, ….
    #[arg(long, default_value_t = 1)]
    pub seeds: u64,
    /// Override the preset's number of steps.
    #[arg(long)]
    pub steps: Option<usize>,
    /// Override the preset's batch size.
    #[arg(long)]
    pub batch_size: Option<usize>,
    /// Override the preset's peak learning rate (OneCycle `max_lr`).
    #[arg(long)]
    pub max_lr: Option<f64>,
    /// Override the preset's training crop, ROWSxCOLS px (within the model's frame size).
    #[arg(long)]
    pub crop: Option<String>,
    /// Override the preset's L_seg class weights: uniform (the paper) | balanced.
    #[arg(long)]
    pub class_weights: Option<String>,
    /// Override the preset's minimum number of hand-labelled frames per batch (0 = plain
    /// shuffle, the paper).
    #[arg(long)]
    pub seg_per_batch: Option<usize>,
    /// Override the preset's modality dropout `P_RGB,P_LIDAR`: the probabilities that a
    /// training sample's camera or LiDAR image is blanked (not in the paper; 0,0 = off).
    #[arg(long)]
    pub modality_dropout: Option<String>,
    /// Continue the run(s) in `--out` from their last checkpoint.
    #[arg(long)]
    pub resume: bool,
    /// cpu | cuda | cuda:N.
    #[arg(long, default_value = "cpu")]
    pub device: String,
    /// Pretrained encoder weights (default: `cargo xtask weights`' file).
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// The configuration `args` ask for.
pub fn config(args: &Args, seed: u64) -> anyhow::Result<SpfConfig> {
    let mut cfg = match &args.config {
        Some(p) => serde_json::from_str(
            &std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?,
        )
        .with_context(|| format!("parsing {}", p.display()))?,
        None => Preset::parse(&args.preset)?.config(),
    };
    cfg.train.ablation = Ablation::parse(&args.ablation)?;
    cfg.train.seed = seed;
    if let Some(s) = args.steps {
        cfg.train.steps = s;
    }
    if let Some(b) = args.batch_size {
        cfg.train.batch_size = b;
    }
    if let Some(lr) = args.max_lr {
        cfg.train.max_lr = lr;
    }
    if let Some(c) = &args.crop {
        cfg.train.crop = parse_crop(c)?;
    }
    if let Some(w) = &args.class_weights {
        cfg.train.seg_class_weights = ClassWeights::parse(w)?;
    }
    if let Some(m) = args.seg_per_batch {
        cfg.train.seg_frames_per_batch = m;
    }
    if let Some(d) = &args.modality_dropout {
        let p: Vec<f64> = d
            .split(',')
            .map(|v| v.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .with_context(|| format!("--modality-dropout `{d}`: expected P_RGB,P_LIDAR"))?;
        let [p_rgb, p_lidar] = p[..] else {
            anyhow::bail!("--modality-dropout `{d}`: expected two numbers, P_RGB,P_LIDAR");
        };
        cfg.train.modality_dropout = [p_rgb, p_lidar];
    }
    cfg.validate()?;
    Ok(cfg)
}

/// `ROWSxCOLS` → [rows, cols].
fn parse_crop(s: &str) -> anyhow::Result<[usize; 2]> {
    let (r, c) = s
        .split_once('x')
        .with_context(|| format!("--crop `{s}` is not ROWSxCOLS"))?;
    Ok([
        r.parse().with_context(|| format!("--crop rows `{r}`"))?,
        c.parse().with_context(|| format!("--crop cols `{c}`"))?,
    ])
}

/// Run `spf train`.
pub fn run(args: Args) -> anyhow::Result<()> {
    if args.seeds == 0 {
        bail!("--seeds must be at least 1");
    }
    let device = select_device(&args.device)?;
    for k in 0..args.seeds {
        let seed = args.seed + k;
        let out = if args.seeds == 1 {
            args.out.clone()
        } else {
            args.out.join(format!("seed_{seed}"))
        };
        let cfg = config(&args, seed)?;
        let bar = if args.quiet {
            ProgressBar::hidden()
        } else {
            ProgressBar::new(cfg.train.steps as u64)
        };
        bar.set_style(
            ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} {msg} ETA {eta}")
                .expect("template")
                .progress_chars("=> "),
        );
        bar.set_prefix(format!("train seed {seed}"));
        let run = TrainRun {
            config: cfg,
            datasets: args.datasets.clone(),
            out_dir: out.clone(),
            resume: args.resume,
            weights: args.weights.clone(),
            stop_after: None,
        };
        let summary = train(&run, &device, &mut |l| {
            bar.set_position(l.step as u64);
            let val = l
                .validation
                .as_ref()
                .and_then(|v| v.rmse_m)
                .map_or(String::new(), |r| format!(" val {r:.3} m"));
            bar.set_message(format!("loss {:.4} lr {:.2e}{val}", l.loss, l.lr));
        })
        .with_context(|| format!("training into {}", out.display()))?;
        bar.finish_and_clear();
        println!(
            "{}: {} steps, {} parameters, {:.2} s/step, final loss {:.4}{}",
            out.display(),
            summary.steps,
            summary.parameters,
            summary.seconds_per_step,
            summary.final_loss,
            summary.best.map_or(String::new(), |(r, s)| format!(
                ", best val RMSE {r:.3} m at step {s}"
            ))
        );
    }
    Ok(())
}
