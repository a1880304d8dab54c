//! `spf`: the command line of the Semantic Pointcloud Filter.
//!
//! One file per subcommand under `cmd/`; each parses its own arguments (clap derive) and calls
//! the library crates. Errors are reported with their whole chain (`anyhow`).

use clap::{Parser, Subcommand};

mod cmd;

/// Semantic Pointcloud Filter: support-surface learning for legged robots in vegetation.
#[derive(Debug, Parser)]
#[command(name = "spf", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Topics, types, counts, time range and a decode check of a recording.
    Inspect(cmd::inspect::Args),
    /// One exact Gaussian process on CSV points (tooling and parity checks).
    Gp(cmd::gp::Args),
    /// Self-supervised support-surface labels → a training dataset.
    Labels(cmd::labels::Args),
    /// A synthetic recording with ground truth.
    Sim(cmd::sim::Args),
    /// Elevation maps with the paper's baselines and their errors against ground truth.
    Map(cmd::map::Args),
    /// The online filter over a recording: filtered cloud, mask and range per camera frame.
    Filter(cmd::filter::Args),
    /// Train the SPF U-Net on datasets from `spf labels`.
    Train(Box<cmd::train::Args>),
    /// Tables I and II of the paper for a trained model on datasets.
    Eval(cmd::eval::Args),
}

fn main() -> anyhow::Result<()> {
    // First, before any thread exists: candle's element-wise pool parks instead of spinning
    // on the cores the kernels run on (see spf_kernels::threads).
    spf_kernels::threads::candle_pool_parks_early();
    // Tensor buffers are freed and re-allocated every step: keep them in the process (see
    // spf_kernels::memory) rather than page-faulting fresh zeroed memory in each time.
    spf_kernels::memory::keep_freed_memory();
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("warn")).init();
    match Cli::parse().command {
        Command::Inspect(a) => cmd::inspect::run(a),
        Command::Gp(a) => cmd::gp::run(a),
        Command::Labels(a) => cmd::labels::run(a),
        Command::Sim(a) => cmd::sim::run(a),
        Command::Map(a) => cmd::map::run(a),
        Command::Filter(a) => cmd::filter::run(a),
        Command::Train(a) => cmd::train::run(*a),
        Command::Eval(a) => cmd::eval::run(a),
    }
}
