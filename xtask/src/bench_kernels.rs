//! `cargo xtask bench kernels [--python PY] [--model FILTER] [--rounds N]`: spf-kernels against candle's
//! built-ins and PyTorch in one run. Runs `cargo bench -p spf-kernels --bench kernels` (per op
//! and the U-Net probe: candle and spf times, JSON lines) and `cargo bench -p spf-net --bench
//! model` (the `cpu` and `paper` SPF models: inference forward and training step; the paper
//! ones take minutes on 2 cores), then their PyTorch peers `spf-kernels/scripts/bench_torch.py`
//! (2 threads) and `spf-net/scripts/bench_model_torch.py` (`$SPF_BENCH_THREADS` threads,
//! default 2, as the model bench; needs `spf-net/scripts/requirements-bench.txt`) with
//! `--python`, `$SPF_PYTHON` or `python3`, and prints one table with the ratios spf/torch and
//! candle/spf. `--model FILTER` runs only the model timings whose name contains FILTER, on both
//! sides (`--model cpu` skips the paper model). `--rounds N` (default 3) repeats the four benches
//! N times, back to back: this machine's speed drifts by tens of percent between minutes, so
//! each round's spf/torch ratio is taken within the round and the table shows their median and
//! range (candle's built-ins are timed in the first round only).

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

/// Median of `v` (the mean of the middle two for an even count); `None` when empty.
fn median(mut v: Vec<f64>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let m = v.len() / 2;
    Some(if v.len() % 2 == 1 {
        v[m]
    } else {
        (v[m - 1] + v[m]) / 2.0
    })
}

/// One round's results: (name, candle ms, spf ms) in bench order, and torch ms by name.
type Round = (
    Vec<(String, Option<f64>, Option<f64>)>,
    BTreeMap<String, f64>,
);

/// One round: the two Rust benches, then their PyTorch peers, back to back. Returns the
/// (name, candle ms, spf ms) rows in bench order and torch ms by name. Candle's built-ins are
/// timed only when `candle` (they take most of a round and their ratio is not the goal).
fn round(
    root: &Path,
    python: &str,
    model_filter: &[String],
    candle: bool,
) -> anyhow::Result<Round> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let mut rust = Vec::new();
    for (krate, bench, filter) in [
        ("spf-kernels", "kernels", &[][..]),
        ("spf-net", "model", model_filter),
    ] {
        let mut cmd = Command::new(&cargo);
        cmd.current_dir(root)
            .args(["bench", "-p", krate, "--bench", bench]);
        if !candle {
            cmd.env("SPF_BENCH_SPF_ONLY", "1");
        }
        if !filter.is_empty() {
            cmd.arg("--").args(filter);
        }
        rust.extend(json_lines(&capture(&mut cmd)?));
    }
    let mut torch = BTreeMap::new();
    for (script, filter) in [
        ("spf-kernels/scripts/bench_torch.py", &[][..]),
        ("spf-net/scripts/bench_model_torch.py", model_filter),
    ] {
        for v in json_lines(&capture(
            Command::new(python).arg(root.join(script)).args(filter),
        )?) {
            if let (Some(n), Some(t)) = (v["name"].as_str(), v["torch_ms"].as_f64()) {
                torch.insert(n.to_owned(), t);
            }
        }
    }
    let rust = rust
        .iter()
        .filter_map(|r| {
            let name = r["name"].as_str()?.to_owned();
            Some((name, r["candle_ms"].as_f64(), r["spf_ms"].as_f64()))
        })
        .collect();
    Ok((rust, torch))
}

pub fn run(root: &Path, args: &[String]) -> anyhow::Result<()> {
    let mut python = std::env::var("SPF_PYTHON").unwrap_or_else(|_| "python3".into());
    let mut model_filter: Vec<String> = Vec::new();
    let mut rounds = 3usize;
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--python" => python = it.next().context("--python needs a path")?.clone(),
            "--model" => model_filter = vec![it.next().context("--model needs a filter")?.clone()],
            "--rounds" => {
                rounds = it
                    .next()
                    .context("--rounds needs a count")?
                    .parse()
                    .context("--rounds needs a whole number")?;
                if rounds == 0 {
                    bail!("--rounds must be at least 1");
                }
            }
            other => bail!(
                "unknown argument {other:?} (expected --python PY, --model FILTER, --rounds N)"
            ),
        }
    }
    // Per name: candle ms (first round), spf ms and torch ms per round, spf/torch per round.
    let mut order: Vec<String> = Vec::new();
    let mut candle_ms: BTreeMap<String, f64> = BTreeMap::new();
    let mut spf_ms: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    let mut torch_ms: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    let mut ratios: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    for r in 0..rounds {
        eprintln!("round {} of {rounds}", r + 1);
        let (rust, torch) = round(root, &python, &model_filter, r == 0)?;
        for (name, c, s) in rust {
            if r == 0 {
                order.push(name.clone());
                if let Some(c) = c {
                    candle_ms.insert(name.clone(), c);
                }
            }
            let t = torch.get(&name).copied();
            if let Some(s) = s {
                spf_ms.entry(name.clone()).or_default().push(s);
                if let Some(t) = t.filter(|&t| t > 0.0) {
                    ratios.entry(name.clone()).or_default().push(s / t);
                }
            }
            if let Some(t) = t {
                torch_ms.entry(name).or_default().push(t);
            }
        }
    }
    println!(
        "{rounds} rounds (Rust benches then PyTorch, back to back); medians over the rounds, \
         spf/torch the median of the per-round ratios (min-max in brackets)"
    );
    println!(
        "{:<44} {:>10} {:>9} {:>9} {:>21} {:>10}",
        "op", "candle ms", "spf ms", "torch ms", "spf/torch", "candle/spf"
    );
    let f = |v: Option<f64>| v.map_or("-".into(), |v| format!("{v:.2}"));
    for name in &order {
        let s = spf_ms.get(name).and_then(|v| median(v.clone()));
        let t = torch_ms.get(name).and_then(|v| median(v.clone()));
        let c = candle_ms.get(name).copied();
        let ratio = ratios.get(name).map_or("-".into(), |v| {
            let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = v.iter().copied().fold(0.0, f64::max);
            format!(
                "{:.2}x [{lo:.2}-{hi:.2}]",
                median(v.clone()).unwrap_or(f64::NAN)
            )
        });
        let cs = match (c, s) {
            (Some(c), Some(s)) if s > 0.0 => format!("{:.2}x", c / s),
            _ => "-".into(),
        };
        println!(
            "{name:<44} {:>10} {:>9} {:>9} {:>21} {:>10}",
            f(c),
            f(s),
            f(t),
            ratio,
            cs
        );
    }
    Ok(())
}
