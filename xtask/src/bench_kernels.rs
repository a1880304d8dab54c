//! `cargo xtask bench kernels [--python PY] [--model FILTER]`: spf-kernels against candle's
//! built-ins and PyTorch in one run. Runs `cargo bench -p spf-kernels --bench kernels` (per op
//! and the U-Net probe: candle and spf times, JSON lines) and `cargo bench -p spf-net --bench
//! model` (the `cpu` and `paper` SPF models: inference forward and training step; the paper
//! ones take minutes on 2 cores), then their PyTorch peers `spf-kernels/scripts/bench_torch.py`
//! (2 threads) and `spf-net/scripts/bench_model_torch.py` (`$SPF_BENCH_THREADS` threads,
//! default 2, as the model bench; needs `spf-net/scripts/requirements-bench.txt`) with
//! `--python`, `$SPF_PYTHON` or `python3`, and prints one table with the ratios spf/torch and
//! candle/spf. `--model FILTER` runs only the model timings whose name contains FILTER, on both
//! sides (`--model cpu` skips the paper model).

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

use anyhow::{Context, bail};
use serde_json::Value;

/// JSON objects of the lines of `out` that parse as objects.
fn json_lines(out: &[u8]) -> Vec<Value> {
    String::from_utf8_lossy(out)
        .lines()
        .filter_map(|l| serde_json::from_str::<Value>(l.trim()).ok())
        .filter(Value::is_object)
        .collect()
}

fn capture(cmd: &mut Command) -> anyhow::Result<Vec<u8>> {
    eprintln!("$ {cmd:?}");
    let out = cmd
        .stderr(std::process::Stdio::inherit())
        .output()
        .with_context(|| format!("running {cmd:?}"))?;
    if !out.status.success() {
        bail!("{cmd:?} failed with {}", out.status);
    }
    Ok(out.stdout)
}

pub fn run(root: &Path, args: &[String]) -> anyhow::Result<()> {
    let mut python = std::env::var("SPF_PYTHON").unwrap_or_else(|_| "python3".into());
    let mut model_filter: Vec<String> = Vec::new();
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--python" => python = it.next().context("--python needs a path")?.clone(),
            "--model" => model_filter = vec![it.next().context("--model needs a filter")?.clone()],
            other => bail!("unknown argument {other:?} (expected --python PY, --model FILTER)"),
        }
    }
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let mut rust = Vec::new();
    for (krate, bench, filter) in [
        ("spf-kernels", "kernels", &[][..]),
        ("spf-net", "model", &model_filter[..]),
    ] {
        let mut cmd = Command::new(&cargo);
        cmd.current_dir(root)
            .args(["bench", "-p", krate, "--bench", bench]);
        if !filter.is_empty() {
            cmd.arg("--").args(filter);
        }
        rust.extend(json_lines(&capture(&mut cmd)?));
    }
    let mut torch = Vec::new();
    for (script, filter) in [
        ("spf-kernels/scripts/bench_torch.py", &[][..]),
        ("spf-net/scripts/bench_model_torch.py", &model_filter[..]),
    ] {
        torch.extend(json_lines(&capture(
            Command::new(&python).arg(root.join(script)).args(filter),
        )?));
    }
    let torch: BTreeMap<String, f64> = torch
        .iter()
        .filter_map(|v| Some((v["name"].as_str()?.to_owned(), v["torch_ms"].as_f64()?)))
        .collect();
    println!(
        "{:<38} {:>11} {:>11} {:>11} {:>10} {:>10}",
        "op", "candle ms", "spf ms", "torch ms", "spf/torch", "candle/spf"
    );
    for r in &rust {
        let name = r["name"].as_str().unwrap_or("?");
        let c = r["candle_ms"].as_f64();
        let s = r["spf_ms"].as_f64();
        let t = torch.get(name).copied();
        let f = |v: Option<f64>| v.map_or("-".into(), |v| format!("{v:.2}"));
        let ratio = |a: Option<f64>, b: Option<f64>| match (a, b) {
            (Some(a), Some(b)) if b > 0.0 => format!("{:.2}x", a / b),
            _ => "-".into(),
        };
        println!(
            "{name:<38} {:>11} {:>11} {:>11} {:>10} {:>10}",
            f(c),
            f(s),
            f(t),
            ratio(s, t),
            ratio(c, s)
        );
    }
    Ok(())
}
