//! `cargo xtask pipeline`: the chain on the built-in synthetic worlds, as far as it is built.
//!
//! Stages (each cached by a hash of its inputs: the `spf` binary, the command line and the
//! input files; a re-run redoes only what changed):
//! 1. `spf sim`: a training and a test recording for `meadow`, `hillside`, `forest`, and an
//!    `urban` test recording (domain shift), seeded;
//! 2. `spf labels` on each, measured against the simulator's ground truth;
//! 3. `spf map` on the test recordings: elevation maps Raw, Smooth and Foothold at the 10 Hz
//!    cloud rate, errors against the true support surface accumulated in the robot frame;
//! 4. `report.md` + `report.json`: label quality and the raw LiDAR error per environment (the
//!    error SPF must beat), foothold precision/recall, elevation-map errors, run times,
//!    parameters, machine.
//!
//! Training, evaluation, filtering and mapping (issues 5, 7 and 8) join the chain when they are
//! built; the report lists them as not run.

use std::collections::hash_map::DefaultHasher;
use std::hash::{Hash, Hasher};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use anyhow::{Context, bail};
use serde_json::{Value, json};

/// Sizes of one preset.
struct Preset {
    name: &'static str,
    seconds: f64,
    image_size: &'static str,
    lidar_columns: u32,
}

const PRESETS: [Preset; 3] = [
    Preset {
        name: "quick",
        seconds: 4.0,
        image_size: "128x96",
        lidar_columns: 450,
    },
    Preset {
        name: "standard",
        seconds: 40.0,
        image_size: "360x270",
        lidar_columns: 1800,
    },
    Preset {
        name: "paper",
        seconds: 120.0,
        image_size: "720x540",
        lidar_columns: 1800,
    },
];

const TRAIN_ENVS: [&str; 3] = ["meadow", "hillside", "forest"];

struct Args {
    preset: &'static Preset,
    out: PathBuf,
    seeds: u32,
}

fn parse(args: &[String]) -> anyhow::Result<Args> {
    let mut preset = &PRESETS[1];
    let mut out = PathBuf::from("out/pipeline");
    let mut seeds = 1;
    let mut it = args.iter();
    while let Some(a) = it.next() {
        let mut val = || it.next().with_context(|| format!("{a} needs a value"));
        match a.as_str() {
            "--preset" => {
                let v = val()?;
                preset = PRESETS
                    .iter()
                    .find(|p| p.name == v)
                    .with_context(|| format!("unknown preset `{v}` (quick, standard, paper)"))?;
            }
            "--out" => out = PathBuf::from(val()?),
            "--seeds" => seeds = val()?.parse().context("--seeds")?,
            other => bail!("unknown pipeline option `{other}`"),
        }
    }
    if seeds == 0 {
        bail!("--seeds must be at least 1");
    }
    Ok(Args { preset, out, seeds })
}

fn file_hash(h: &mut DefaultHasher, p: &Path) -> anyhow::Result<()> {
    let bytes = std::fs::read(p).with_context(|| format!("hashing {}", p.display()))?;
    bytes.hash(h);
    Ok(())
}

/// Run `spf args…` unless `marker` holds the same input hash; returns (seconds, cached).
fn stage(
    spf: &Path,
    args: &[String],
    inputs: &[&Path],
    marker: &Path,
    label: &str,
) -> anyhow::Result<(f64, bool)> {
    let mut h = DefaultHasher::new();
    file_hash(&mut h, spf)?;
    args.hash(&mut h);
    for i in inputs {
        file_hash(&mut h, i)?;
    }
    let key = format!("{:016x}", h.finish());
    if std::fs::read_to_string(marker).is_ok_and(|k| k.trim() == key) {
        eprintln!("[cached] {label}");
        return Ok((0.0, true));
    }
    eprintln!("[run]    {label}");
    let start = Instant::now();
    let status = Command::new(spf)
        .args(args)
        .status()
        .with_context(|| format!("running {}", spf.display()))?;
    if !status.success() {
        bail!(
            "{label} failed ({status}): {} {}",
            spf.display(),
            args.join(" ")
        );
    }
    std::fs::write(marker, key).with_context(|| format!("writing {}", marker.display()))?;
    Ok((start.elapsed().as_secs_f64(), false))
}

fn machine() -> Value {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_owned())
        })
        .unwrap_or_default();
    let rustc = Command::new("rustc")
        .arg("--version")
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_owned())
        .unwrap_or_default();
    json!({ "cpu": cpu, "threads": std::thread::available_parallelism().map_or(1, |n| n.get()), "rustc": rustc })
}

fn f(v: &Value) -> String {
    v.as_f64().map_or("–".into(), |x| format!("{x:.3}"))
}

/// Run the pipeline; `root` is the workspace root, `spf` the built binary.
pub fn run(root: &Path, spf: &Path, args: &[String]) -> anyhow::Result<()> {
    let a = parse(args)?;
    let out = if a.out.is_absolute() {
        a.out.clone()
    } else {
        root.join(&a.out)
    };
    std::fs::create_dir_all(out.join("recordings"))
        .with_context(|| format!("creating {}", out.display()))?;
    std::fs::create_dir_all(out.join("datasets")).context("creating datasets")?;
    let p = a.preset;
    let mut runs: Vec<(String, String, u64)> = Vec::new(); // (environment, split, seed)
    for s in 0..a.seeds as u64 {
        for env in TRAIN_ENVS {
            runs.push((env.into(), "train".into(), 100 + s));
            runs.push((env.into(), "test".into(), 200 + s));
        }
        runs.push(("urban".into(), "test".into(), 200 + s));
    }
    let mut rows = Vec::new();
    for (env, split, seed) in &runs {
        let name = format!("{env}_{split}_{seed}");
        let rec = out.join("recordings").join(format!("{name}.mcap"));
        let ds = out.join("datasets").join(&name);
        let sim_args: Vec<String> = [
            "sim",
            "--world",
            env,
            "--seconds",
            &p.seconds.to_string(),
            "--seed",
            &seed.to_string(),
            "--image-size",
            p.image_size,
            "--lidar-columns",
            &p.lidar_columns.to_string(),
            "--out",
            &rec.to_string_lossy(),
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        let (t_sim, _) = stage(
            spf,
            &sim_args,
            &[],
            &rec.with_extension("mcap.key"),
            &format!("sim {name}"),
        )?;
        let label_args: Vec<String> = [
            "labels",
            &rec.to_string_lossy(),
            "--out",
            &ds.to_string_lossy(),
            "--environment",
            env,
            "--preview",
            &ds.join("preview").to_string_lossy(),
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        let (t_labels, _) = stage(
            spf,
            &label_args,
            &[&rec],
            &ds.with_extension("key"),
            &format!("labels {name}"),
        )?;
        let report: Value = serde_json::from_str(
            &std::fs::read_to_string(ds.join("report.json"))
                .with_context(|| format!("{}/report.json", ds.display()))?,
        )?;
        let (maps, t_map) = if split == "test" {
            let dir = out.join("maps").join(&name);
            let map_args: Vec<String> = [
                "map",
                &rec.to_string_lossy(),
                "--out",
                &dir.to_string_lossy(),
            ]
            .iter()
            .map(|s| s.to_string())
            .collect();
            std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
            let (t, _) = stage(
                spf,
                &map_args,
                &[&rec],
                &dir.join("stage.key"),
                &format!("map {name}"),
            )?;
            let r: Value = serde_json::from_str(
                &std::fs::read_to_string(dir.join("report.json"))
                    .with_context(|| format!("{}/report.json", dir.display()))?,
            )?;
            (r, t)
        } else {
            (Value::Null, 0.0)
        };
        rows.push(json!({ "environment": env, "split": split, "seed": seed, "recording": rec, "dataset": ds, "labels": report, "maps": maps, "seconds": { "sim": t_sim, "labels": t_labels, "map": t_map } }));
    }
    let report = json!({
        "preset": { "name": p.name, "seconds": p.seconds, "image_size": p.image_size, "lidar_columns": p.lidar_columns },
        "seeds": a.seeds,
        "machine": machine(),
        "runs": rows,
        "not_run": ["train (issue 5)", "eval: Tables I and II (issues 5, 8)", "filter and the SPF elevation map (issues 5, 7)", "traversability maps (issues 7, 8)"],
    });
    std::fs::write(
        out.join("report.json"),
        serde_json::to_string_pretty(&report)?,
    )
    .context("writing report.json")?;
    let machine_line = format!(
        "{}, {} threads, {}",
        report["machine"]["cpu"].as_str().unwrap_or("?"),
        report["machine"]["threads"],
        report["machine"]["rustc"].as_str().unwrap_or("?")
    );
    let mut md = format!(
        "# spf pipeline report\n\nPreset `{}`: {} s per recording, camera {}, LiDAR {} columns, {} seed(s). Machine: {}.\n\n\
         ## Self-supervised labels vs ground truth (pixels with a valid label within 5 m)\n\n\
         | environment | split | seed | samples | footholds | precision | recall | foothold height RMSE (m) | label coverage | label RMSE (m) | label median (m) | raw LiDAR RMSE (m) | label RMSE, same pixels (m) | sim (s) | labels (s) |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
        p.name, p.seconds, p.image_size, p.lidar_columns, a.seeds, machine_line
    );
    for r in report["runs"].as_array().expect("built above") {
        let l = &r["labels"];
        md.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {:.1} | {:.1} |\n",
            r["environment"].as_str().unwrap_or(""),
            r["split"].as_str().unwrap_or(""),
            r["seed"],
            l["samples"],
            l["footholds"],
            f(&l["foothold_precision"]),
            f(&l["foothold_recall"]),
            f(&l["foothold_height_rmse_m"]),
            f(&l["label_coverage"]),
            f(&l["label_rmse_m"]),
            f(&l["label_median_abs_m"]),
            f(&l["raw_lidar_rmse_m"]),
            f(&l["label_rmse_on_lidar_pixels_m"]),
            r["seconds"]["sim"].as_f64().unwrap_or(0.0),
            r["seconds"]["labels"].as_f64().unwrap_or(0.0),
        ));
    }
    md.push_str(
        "\n## Elevation-map RMSE against the true support surface (m; robot frame, all cells / camera FoV; updates at the 10 Hz cloud rate)\n\n\
         | environment | seed | Raw | Smooth | Foothold | updates | map (s) |\n|---|---|---|---|---|---|---|\n",
    );
    for r in report["runs"]
        .as_array()
        .expect("built above")
        .iter()
        .filter(|r| !r["maps"].is_null())
    {
        let e = &r["maps"]["errors"];
        let cell = |l: &str| {
            format!(
                "{} / {}",
                f(&e[l]["all"]["rmse_m"]),
                f(&e[l]["fov"]["rmse_m"])
            )
        };
        md.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {:.1} |\n",
            r["environment"].as_str().unwrap_or(""),
            r["seed"],
            cell("raw"),
            cell("smooth"),
            cell("foothold"),
            r["maps"]["updates"],
            r["seconds"]["map"].as_f64().unwrap_or(0.0)
        ));
    }
    md.push_str("\nTimes are 0 for stages reused from the cache. Preview PNGs (label range, variance, LiDAR image, GP map) are in each dataset's `preview/` folder.\n\n## Not run yet\n\n");
    for s in report["not_run"].as_array().expect("built above") {
        md.push_str(&format!("- {}\n", s.as_str().unwrap_or("")));
    }
    std::fs::write(out.join("report.md"), md).context("writing report.md")?;
    eprintln!("report: {}", out.join("report.md").display());
    Ok(())
}
