//! Writes the benchmark trajectory (10 min, 400 Hz synthetic trot, seed 7) for the Python
//! reference peer, plus our reference-mode contacts and timing:
//!
//! ```text
//! cargo run --release -p spf-footholds --example export_bench_trot -- OUT_DIR
//! python3 spf-footholds/bench/reference_footholds.py OUT_DIR
//! ```
//!
//! `OUT_DIR/trot.csv`: `stamp_ns, LF_x, LF_y, LF_z, RF_x, …, RH_z` (odom, m; shortest
//! round-trip decimal, so Python reads the exact f64 values).
//! `OUT_DIR/ours_reference.csv`: `leg, index` of every reference-mode contact, in output order.
//! `OUT_DIR/ours.json`: best-of-20 wall and process CPU time (all threads: long trajectories are
//! scanned in parallel runs) of both modes on all four feet, s, with the allocating API, the
//! buffer-reusing `*_into` API and the index-only API (Linux x86-64/aarch64). Wall time is the
//! speed a user sees; CPU time is the work, comparable with the single-threaded Python peer's.

use std::io::Write;
use std::time::Instant;

use spf_footholds::synthetic::{SyntheticTrotConfig, synthetic_trot};
use spf_footholds::{
    Foothold, FootholdConfig, Leg, ReferenceFootholdConfig, detect_footholds,
    detect_footholds_into, detect_footholds_reference, detect_footholds_reference_into,
    foothold_indices_into, reference_foothold_indices_into,
};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = std::path::PathBuf::from(
        std::env::args()
            .nth(1)
            .ok_or("usage: export_bench_trot OUT_DIR")?,
    );
    std::fs::create_dir_all(&out)?;
    let trot = synthetic_trot(&SyntheticTrotConfig {
        duration_s: 600.0,
        ..Default::default()
    })?;
    let feet = &trot.feet.feet;

    let mut csv = std::io::BufWriter::new(std::fs::File::create(out.join("trot.csv"))?);
    writeln!(
        csv,
        "stamp_ns,LF_x,LF_y,LF_z,RF_x,RF_y,RF_z,LH_x,LH_y,LH_z,RH_x,RH_y,RH_z"
    )?;
    for i in 0..feet[0].len() {
        write!(csv, "{}", feet[0].stamps()[i].ns())?;
        for foot in feet {
            let p = foot.points_odom()[i];
            write!(csv, ",{},{},{}", p[0], p[1], p[2])?;
        }
        writeln!(csv)?;
    }
    csv.flush()?;

    let reference = ReferenceFootholdConfig::default();
    let paper = FootholdConfig::default();
    // Best of 20 runs over all four feet: wall time and the process's CPU time (on a shared
    // machine the work is the steadier figure), allocating API and buffer-reusing `_into` API.
    let mut wall = [f64::INFINITY; 6]; // see `names` below
    let mut cpu = [f64::INFINITY; 6];
    let mut index_buffers: Vec<Vec<usize>> = vec![Vec::new(); 4];
    let mut contacts = Vec::new();
    let mut buffers: Vec<Vec<Foothold>> = vec![Vec::new(); 4];
    for _ in 0..20 {
        let mut record = |k: usize, start: (Instant, f64)| {
            wall[k] = wall[k].min(start.0.elapsed().as_secs_f64());
            cpu[k] = cpu[k].min(process_cpu_s() - start.1);
        };
        let t = (Instant::now(), process_cpu_s());
        contacts = feet
            .iter()
            .map(|f| detect_footholds_reference(f, &reference))
            .collect::<Result<Vec<_>, _>>()?;
        record(0, t);
        let t = (Instant::now(), process_cpu_s());
        let n: usize = feet
            .iter()
            .map(|f| detect_footholds(f, &paper).map(|v| v.len()))
            .sum::<Result<_, _>>()?;
        record(1, t);
        std::hint::black_box(n);
        let t = (Instant::now(), process_cpu_s());
        for (f, buf) in feet.iter().zip(&mut buffers) {
            detect_footholds_reference_into(f, &reference, buf)?;
        }
        record(2, t);
        let t = (Instant::now(), process_cpu_s());
        for (f, buf) in feet.iter().zip(&mut buffers) {
            detect_footholds_into(f, &paper, buf)?;
        }
        record(3, t);
        std::hint::black_box(&buffers);
        let t = (Instant::now(), process_cpu_s());
        for (f, buf) in feet.iter().zip(&mut index_buffers) {
            reference_foothold_indices_into(f, &reference, buf)?;
        }
        record(4, t);
        let t = (Instant::now(), process_cpu_s());
        for (f, buf) in feet.iter().zip(&mut index_buffers) {
            foothold_indices_into(f, &paper, buf)?;
        }
        record(5, t);
        std::hint::black_box(&index_buffers);
    }
    let mut list = std::io::BufWriter::new(std::fs::File::create(out.join("ours_reference.csv"))?);
    writeln!(list, "leg,index")?;
    for (leg, c) in Leg::ALL.iter().zip(&contacts) {
        for f in c {
            writeln!(list, "{leg:?},{}", f.index)?;
        }
    }
    list.flush()?;
    let total: usize = contacts.iter().map(Vec::len).sum();
    let names = [
        "reference_mode",
        "paper_rule",
        "reference_mode_into",
        "paper_rule_into",
        "reference_mode_indices",
        "paper_rule_indices",
    ];
    let mut json = format!(
        "{{\"samples_per_foot\": {}, \"reference_contacts\": {total}",
        feet[0].len()
    );
    for (k, name) in names.iter().enumerate() {
        json += &format!(
            ", \"{name}_wall_s\": {:.6}, \"{name}_cpu_s\": {:.6}",
            wall[k], cpu[k]
        );
        println!(
            "{name:>20}: wall {:.3} ms, cpu {:.3} ms",
            wall[k] * 1e3,
            cpu[k] * 1e3
        );
    }
    std::fs::write(out.join("ours.json"), json + "}\n")?;
    println!(
        "wrote {} ({} samples per foot, {total} reference contacts)",
        out.display(),
        feet[0].len()
    );
    Ok(())
}

/// CPU time consumed by all threads of this process, s (`clock_gettime(CLOCK_PROCESS_CPUTIME_ID)`).
fn process_cpu_s() -> f64 {
    #[repr(C)]
    struct Timespec {
        sec: i64,
        nsec: i64,
    }
    unsafe extern "C" {
        fn clock_gettime(clock: i32, ts: *mut Timespec) -> i32;
    }
    const CLOCK_PROCESS_CPUTIME_ID: i32 = 2;
    let mut ts = Timespec { sec: 0, nsec: 0 };
    // SAFETY: `ts` is a valid, writable timespec; the call only writes into it.
    let rc = unsafe { clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &mut ts) };
    if rc == 0 {
        ts.sec as f64 + ts.nsec as f64 * 1e-9
    } else {
        f64::NAN
    }
}
