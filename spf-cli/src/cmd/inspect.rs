use std::path::PathBuf;

use anyhow::Context;

/// `spf inspect REC.mcap [--json]`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The recording.
    recording: PathBuf,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
}

fn stamp(ns: Option<i64>) -> String {
    ns.map_or("-".into(), |ns| format!("{:.3}", ns as f64 * 1e-9))
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let report = spf_io::inspect::inspect(&a.recording)
        .with_context(|| format!("inspecting {}", a.recording.display()))?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(());
    }
    println!("{}", report.file);
    if let Some((at, lost)) = report.scan.truncated_at {
        println!("TRUNCATED at byte {at}: {lost} bytes lost after the last complete record");
    }
    println!(
        "{:<32} {:<36} {:<5} {:>8} {:>8} {:>16} {:>16} {:>12} {:>12}",
        "topic",
        "type",
        "enc",
        "messages",
        "decoded",
        "first_stamp_s",
        "last_stamp_s",
        "points",
        "finite"
    );
    for t in &report.topics {
        println!(
            "{:<32} {:<36} {:<5} {:>8} {:>8} {:>16} {:>16} {:>12} {:>12}",
            t.topic,
            t.type_name,
            t.encoding,
            t.messages,
            t.decoded,
            stamp(t.first_stamp_ns),
            stamp(t.last_stamp_ns),
            t.points_total.map_or(String::new(), |n| n.to_string()),
            t.points_finite.map_or(String::new(), |n| n.to_string()),
        );
        for e in &t.errors {
            println!("    error: {e}");
        }
        let hidden = t.messages - t.decoded - t.errors.len() as u64;
        if hidden > 0 {
            println!("    … and {hidden} more errors");
        }
    }
    Ok(())
}
