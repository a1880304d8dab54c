use std::path::PathBuf;

use anyhow::Context;

/// `spf gp --train XYZ.csv --query XY.csv --length-scale L --signal-var S --noise N --out PRED.csv`:
/// one exact (untiled) GP; output columns `x,y,mean,std` (std includes the noise term, as
/// scikit-learn's `predict(return_std=True)` with a `WhiteKernel`).
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Training points, CSV with columns x,y,z (metres).
    #[arg(long)]
    train: PathBuf,
    /// Query points, CSV with columns x,y (metres).
    #[arg(long)]
    query: PathBuf,
    /// RBF length scale, metres.
    #[arg(long)]
    length_scale: f64,
    /// Signal variance, m².
    #[arg(long)]
    signal_var: f64,
    /// Noise variance, m².
    #[arg(long)]
    noise: f64,
    /// Output CSV.
    #[arg(long)]
    out: PathBuf,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let report = spf_gp::csv_tool::gp_csv(
        &a.train,
        &a.query,
        a.length_scale,
        a.signal_var,
        a.noise,
        &a.out,
    )
    .with_context(|| format!("spf gp on {}", a.train.display()))?;
    eprintln!(
        "fit {} points (mean z {:.4} m), predicted {} points → {}",
        report.train_points,
        report.mean_z_m,
        report.query_points,
        a.out.display()
    );
    Ok(())
}
