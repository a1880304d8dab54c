//! A million mutated messages through every decoder (the fuzz-style target the robustness
//! tests sample from): random byte flips, truncations and insertions of valid messages of every
//! written type, ROS 1 and ROS 2. Counts outcomes; any panic is reported and fails the run.
//!
//! `cargo bench -p spf-io --bench mutations` (set SPF_MUTATIONS to change the count).

#[path = "../tests/common/mod.rs"]
mod common;

use std::panic::{AssertUnwindSafe, catch_unwind};

use spf_io::msg::decode_builtin;
use spf_io::schema::RosVersion;

/// SplitMix64: seeded, so the same seed gives the same million cases.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
}

fn main() {
    // `cargo bench` passes `--bench`; ignore arguments.
    let cases: u64 = std::env::var("SPF_MUTATIONS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1_000_000);
    let mut samples = common::samples(RosVersion::Ros2);
    samples.extend(common::samples(RosVersion::Ros1));
    std::panic::set_hook(Box::new(|_| {}));
    let mut rng = Rng(0x5EED);
    let (mut ok, mut err, mut panics) = (0u64, 0u64, 0u64);
    let start = std::time::Instant::now();
    for _ in 0..cases {
        let (ty, schema, base) = &samples[(rng.next() % samples.len() as u64) as usize];
        let mut b = base.clone();
        match rng.next() % 4 {
            0 => {
                for _ in 0..1 + rng.next() % 8 {
                    let i = (rng.next() % b.len() as u64) as usize;
                    b[i] = rng.next() as u8;
                }
            }
            1 => b.truncate((rng.next() % (b.len() as u64 + 1)) as usize),
            2 => {
                let i = (rng.next() % (b.len() as u64 + 1)) as usize;
                let extra: Vec<u8> = (0..1 + rng.next() % 16).map(|_| rng.next() as u8).collect();
                b.splice(i..i, extra);
            }
            _ => {
                // Overwrite a 4-byte window with an extreme length/count.
                let i = (rng.next() % b.len().saturating_sub(4).max(1) as u64) as usize;
                let v = [u32::MAX, 0x7FFF_FFFF, 0, 1 << 20][(rng.next() % 4) as usize];
                let end = (i + 4).min(b.len());
                b[i..end].copy_from_slice(&v.to_le_bytes()[..end - i]);
            }
        }
        match catch_unwind(AssertUnwindSafe(|| decode_builtin(schema, ty, &b))) {
            Ok(Ok(())) => ok += 1,
            Ok(Err(_)) => err += 1,
            Err(_) => panics += 1,
        }
    }
    let secs = start.elapsed().as_secs_f64();
    println!(
        "mutations: {cases} cases in {secs:.1} s ({:.0} cases/s): {ok} decoded, {err} typed errors, {panics} panics",
        cases as f64 / secs
    );
    if panics > 0 {
        std::process::exit(1);
    }
}
