use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use spf_cli::filter::{FilterConfig, FilterReport, Model, OutputFrame, run_filter};
use spf_cli::net_support::SpfNetSupport;
use spf_fuse::{PassThrough, SupportNet};
use spf_io::topics::TopicConfig;
use spf_net::Device;
use spf_net::checkpoint::Weights;

/// `spf filter REC.mcap --model oracle:gt|passthrough|MODEL_DIR --out OUT.mcap`: the online
/// filter over a recording — per camera frame project → network → fuse → back-project, written
/// as `/spf/points` (PointCloud2: x y z class range_std raw_range in_fov), `/spf/mask` (mono8)
/// and `/spf/range` (32FC1) next to a copy of every input message; prints per-stage latency.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The recording.
    recording: PathBuf,
    /// `oracle:gt` (the recording's /gt/range and /gt/class as the prediction), `passthrough`
    /// (every pixel rigid: the output equals the raw cloud) or a trained model's folder.
    #[arg(long)]
    model: String,
    /// Output MCAP file.
    #[arg(long)]
    out: PathBuf,
    /// Topic overrides, `role=/topic` comma-separated (roles: points, image, camera_info, tf,
    /// tf_static, joint_states, odometry); they win over `[io.topics]` of `--config`.
    #[arg(long, value_delimiter = ',')]
    topics: Vec<String>,
    /// Frame of `/spf/points`: camera (default), base or odom.
    #[arg(long)]
    frame: Option<OutputFrame>,
    /// `spf.toml` with `[filter]` and `[io.topics]` sections.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Frames processed at once, each by its own copy of the network on cores / jobs threads
    /// (wins over `[filter] jobs`; default 1).
    #[arg(long)]
    jobs: Option<usize>,
}

/// The network for a `--model` spec other than `oracle:gt` (which needs the recording's truth
/// and is built by `run_filter` itself).
fn load_model(spec: &str) -> anyhow::Result<Box<dyn SupportNet>> {
    match spec {
        "passthrough" => Ok(Box::new(PassThrough)),
        dir => {
            let p = Path::new(dir);
            if !p.is_dir() {
                bail!(
                    "--model `{dir}`: not `oracle:gt`, `passthrough` or an existing model folder"
                );
            }
            // The best validation weights of a `spf train` folder (with several seeds: the
            // first seed's folder, `seed_*`, sorted).
            let dirs = spf_cli::eval::model_dirs(p)?;
            let net = SpfNetSupport::load(&dirs[0], Weights::Best, Device::Cpu)?;
            Ok(Box::new(net))
        }
    }
}

fn apply_topics(topics: &mut TopicConfig, overrides: &[String]) -> anyhow::Result<()> {
    for o in overrides {
        let (role, topic) = o
            .split_once('=')
            .with_context(|| format!("--topics `{o}`: expected role=/topic"))?;
        let slot = match role {
            "points" => &mut topics.points,
            "image" => &mut topics.image,
            "camera_info" => &mut topics.camera_info,
            "tf" => &mut topics.tf,
            "tf_static" => &mut topics.tf_static,
            "joint_states" => &mut topics.joint_states,
            "odometry" => &mut topics.odometry,
            r => bail!(
                "--topics: unknown role `{r}` (points, image, camera_info, tf, tf_static, joint_states, odometry)"
            ),
        };
        *slot = Some(topic.to_owned());
    }
    Ok(())
}

fn print_summary(r: &FilterReport) {
    let l = &r.latency;
    eprintln!(
        "spf filter: {} frames of {} images ({} without a cloud, {} without transforms, {} without truth)",
        r.frames, r.images, r.rejected_no_cloud, r.rejected_no_transform, r.rejected_no_truth
    );
    eprintln!("  stage          median ms    p95 ms");
    for (name, s) in [
        ("decode", l.decode),
        ("project", l.project),
        ("net", l.net),
        ("fuse", l.fuse),
        ("back-project", l.back_project),
        ("process", l.process),
        ("write", l.write),
    ] {
        eprintln!("  {name:<14} {:>9.2} {:>9.2}", s.median_ms, s.p95_ms);
    }
    eprintln!(
        "  rate: {:.2} frames/s end to end with {} job(s); one frame takes {:.1} ms (median, decode to write)",
        r.frames_per_s,
        r.jobs,
        1e3 / r.loop_hz_median
    );
    eprintln!(
        "  points: {} moved (replacing {} raw), {} kept rigid, {} passed through, {} non-finite dropped",
        r.points_moved,
        r.points_replaced,
        r.points_kept,
        r.points_passed_through,
        r.points_non_finite
    );
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let (mut cfg, mut topics) = match &a.config {
        Some(p) => FilterConfig::from_toml_file(p)?,
        None => (FilterConfig::default(), TopicConfig::default()),
    };
    apply_topics(&mut topics, &a.topics)?;
    if let Some(f) = a.frame {
        cfg.frame = f;
    }
    if let Some(j) = a.jobs {
        cfg.jobs = j;
    }
    let model = match a.model.as_str() {
        "oracle:gt" => Model::OracleGroundTruth,
        spec => {
            // Check the spec (and load the first copy) before the recording is opened.
            let mut first = Some(load_model(spec)?);
            let spec = spec.to_owned();
            Model::net(move || match first.take() {
                Some(n) => Ok(n),
                None => load_model(&spec),
            })
        }
    };
    let report = run_filter(&a.recording, &a.out, model, &cfg, &topics)
        .with_context(|| format!("spf filter {}", a.recording.display()))?;
    print_summary(&report);
    println!("{}", serde_json::to_string_pretty(&report)?);
    Ok(())
}
