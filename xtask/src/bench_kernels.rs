//! `cargo xtask bench kernels [--python PY] [--model FILTER] [--rounds N]`: spf-kernels against candle's
//! built-ins and PyTorch in one run. The Rust benches are `cargo bench -p spf-kernels --bench
//! kernels` (per op and the U-Net probe: candle and spf times, JSON lines) and `cargo bench -p
//! spf-net --bench model` (the `cpu` and `paper` SPF models: inference forward and training
//! step; the paper ones take minutes on 2 cores); their PyTorch peers are
//! `spf-kernels/scripts/bench_torch.py` (2 threads) and `spf-net/scripts/bench_model_torch.py`
//! (`$SPF_BENCH_THREADS` threads, default 2, as the model bench; needs
//! `spf-net/scripts/requirements-bench.txt`), run with `--python`, `$SPF_PYTHON` or `python3`.
//! Prints one table with the ratios spf/torch and candle/spf. `--model FILTER` runs only the
//! model timings whose name contains FILTER, on both sides (`--model cpu` skips the paper
//! model).
//!
//! A listing pass runs the Rust benches once, with candle's built-ins (their only timing). Then
//! the four benches start once each in their serving mode (`--serve`, `spf_kernels::bench` and
//! `bench_common.run`: one filter per line of standard input), and `--rounds N` (default 7)
//! rounds time each op on both sides back to back, about a second apart (the Rust bench, then
//! its peer; the other way round in odd rounds): this machine's speed drifts by tens of percent
//! between minutes, and a pair timed minutes apart is not a ratio. Without a process start per
//! timing a round takes about as long as its timings. The table shows the median and range of
//! the per-round ratios and in how many rounds spf was at least as fast.

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Write};
use std::path::Path;
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};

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

/// The Rust benches and their PyTorch peers: (crate, bench, peer script).
const BENCHES: [(&str, &str, &str); 2] = [
    (
        "spf-kernels",
        "kernels",
        "spf-kernels/scripts/bench_torch.py",
    ),
    ("spf-net", "model", "spf-net/scripts/bench_model_torch.py"),
];

/// One line of a Rust bench: (name, candle ms, spf ms).
type Row = (String, Option<f64>, Option<f64>);

/// The rows of a Rust bench's output.
fn rust_rows(out: &[u8]) -> Vec<Row> {
    json_lines(out)
        .iter()
        .filter_map(|r| {
            let name = r["name"].as_str()?.to_owned();
            Some((name, r["candle_ms"].as_f64(), r["spf_ms"].as_f64()))
        })
        .collect()
}

/// Rust bench `b` of [`BENCHES`] on the timings whose name contains `filter` (all when empty),
/// candle's built-ins included (the listing pass).
fn rust_bench(root: &Path, b: usize, filter: &[String]) -> anyhow::Result<Vec<Row>> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let (krate, bench, _) = BENCHES[b];
    let mut cmd = Command::new(&cargo);
    cmd.current_dir(root)
        .args(["bench", "-p", krate, "--bench", bench]);
    if !filter.is_empty() {
        cmd.arg("--").args(filter);
    }
    Ok(rust_rows(&capture(&mut cmd)?))
}

/// A bench in its serving mode: one filter per request on its standard input, JSON lines back
/// until `{"end": true}`.
struct Server {
    child: Child,
    stdin: Option<ChildStdin>,
    stdout: BufReader<ChildStdout>,
}

impl Server {
    fn start(mut cmd: Command) -> anyhow::Result<Server> {
        cmd.arg("--serve")
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit());
        eprintln!("$ {cmd:?} (serving)");
        let mut child = cmd.spawn().with_context(|| format!("starting {cmd:?}"))?;
        let stdin = child.stdin.take().context("the server's standard input")?;
        let stdout = BufReader::new(child.stdout.take().context("its standard output")?);
        Ok(Server {
            child,
            stdin: Some(stdin),
            stdout,
        })
    }

    /// The timing `name` as the bench reports it under `key` (ms).
    fn time(&mut self, name: &str, key: &str) -> anyhow::Result<Option<f64>> {
        Ok(self
            .query(name)?
            .iter()
            .find(|v| v["name"].as_str() == Some(name))
            .and_then(|v| v[key].as_f64()))
    }

    /// The JSON objects the bench prints for the timings `filter` selects.
    fn query(&mut self, filter: &str) -> anyhow::Result<Vec<Value>> {
        let stdin = self.stdin.as_mut().context("server closed")?;
        writeln!(stdin, "{filter}")?;
        stdin.flush()?;
        let mut rows = Vec::new();
        let mut line = String::new();
        loop {
            line.clear();
            if self.stdout.read_line(&mut line)? == 0 {
                bail!("a bench server ended while timing {filter:?}");
            }
            let Ok(v) = serde_json::from_str::<Value>(line.trim()) else {
                continue;
            };
            if v.get("end").is_some() {
                return Ok(rows);
            }
            if v.is_object() {
                rows.push(v);
            }
        }
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        // End of input ends the serving loop.
        drop(self.stdin.take());
        let _ = self.child.wait();
    }
}

/// The serving Rust bench `b` (spf kernels only) and its serving PyTorch peer.
fn servers(root: &Path, python: &str, b: usize) -> anyhow::Result<(Server, Server)> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let (krate, bench, peer) = BENCHES[b];
    let mut rust = Command::new(&cargo);
    rust.current_dir(root)
        .args(["bench", "-p", krate, "--bench", bench, "--"])
        .env("SPF_BENCH_SPF_ONLY", "1");
    let mut torch = Command::new(python);
    torch.arg(root.join(peer));
    Ok((Server::start(rust)?, Server::start(torch)?))
}

pub fn run(root: &Path, args: &[String]) -> anyhow::Result<()> {
    let mut python = std::env::var("SPF_PYTHON").unwrap_or_else(|_| "python3".into());
    let mut model_filter: Vec<String> = Vec::new();
    let mut rounds = 7usize;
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
    // The names, in bench order, with their bench, and candle's built-in times: one pass of
    // the Rust benches with candle (not counted in the ratios).
    eprintln!("listing pass (candle's built-ins timed here)");
    let mut order: Vec<(String, usize)> = Vec::new();
    let mut candle_ms: BTreeMap<String, f64> = BTreeMap::new();
    for b in 0..BENCHES.len() {
        let filter = if b == 1 { &model_filter[..] } else { &[][..] };
        for (name, c, _) in rust_bench(root, b, filter)? {
            if let Some(c) = c {
                candle_ms.insert(name.clone(), c);
            }
            order.push((name, b));
        }
    }
    // Per name: spf ms and torch ms per round, spf/torch per round. Each op's pair is timed
    // seconds apart (the Rust bench filtered to it, then its peer; the other order in odd
    // rounds), so the machine's drift between minutes does not enter the ratio.
    let mut spf_ms: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    let mut torch_ms: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    let mut ratios: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    let mut serving: Vec<(Server, Server)> = (0..BENCHES.len())
        .map(|b| servers(root, &python, b))
        .collect::<anyhow::Result<_>>()?;
    for r in 0..rounds {
        eprintln!("round {} of {rounds}", r + 1);
        for (name, b) in &order {
            let (rust, torch) = &mut serving[*b];
            let (s, t) = if r % 2 == 0 {
                let s = rust.time(name, "spf_ms")?;
                (s, torch.time(name, "torch_ms")?)
            } else {
                let t = torch.time(name, "torch_ms")?;
                (rust.time(name, "spf_ms")?, t)
            };
            if let Some(s) = s {
                spf_ms.entry(name.clone()).or_default().push(s);
                if let Some(t) = t.filter(|&t| t > 0.0) {
                    ratios.entry(name.clone()).or_default().push(s / t);
                }
            }
            if let Some(t) = t {
                torch_ms.entry(name.clone()).or_default().push(t);
            }
        }
    }
    println!(
        "{rounds} rounds, each op's spf and PyTorch timings back to back (alternating which goes \
         first); medians over the rounds, spf/torch the median of the per-round ratios (min-max \
         in brackets, then the rounds in which spf was as fast or faster)"
    );
    println!(
        "{:<44} {:>10} {:>9} {:>9} {:>27} {:>10}",
        "op", "candle ms", "spf ms", "torch ms", "spf/torch", "candle/spf"
    );
    let f = |v: Option<f64>| v.map_or("-".into(), |v| format!("{v:.2}"));
    for (name, _) in &order {
        let s = spf_ms.get(name).and_then(|v| median(v.clone()));
        let t = torch_ms.get(name).and_then(|v| median(v.clone()));
        let c = candle_ms.get(name).copied();
        let ratio = ratios.get(name).map_or("-".into(), |v| {
            let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = v.iter().copied().fold(0.0, f64::max);
            let wins = v.iter().filter(|&&r| r <= 1.0).count();
            format!(
                "{:.2}x [{lo:.2}-{hi:.2}] {wins}/{}",
                median(v.clone()).unwrap_or(f64::NAN),
                v.len()
            )
        });
        let cs = match (c, s) {
            (Some(c), Some(s)) if s > 0.0 => format!("{:.2}x", c / s),
            _ => "-".into(),
        };
        println!(
            "{name:<44} {:>10} {:>9} {:>9} {:>27} {:>10}",
            f(c),
            f(s),
            f(t),
            ratio,
            cs
        );
    }
    Ok(())
}
