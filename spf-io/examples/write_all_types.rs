//! Write one message of every type spf writes to an MCAP file, for checking the output with
//! other tools: `cargo run -p spf-io --example write_all_types -- OUT.mcap [ros1]`, then
//! `python spf-io/tests/fixtures/check_spf_written.py OUT.mcap` decodes it with the official
//! Python decoders (`mcap-ros2-support` / `mcap-ros1-support`).

#[path = "../tests/common/mod.rs"]
mod common;

use spf_io::{McapWriter, RosVersion, WriterOptions};
use spf_types::Stamp;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let out = args
        .next()
        .ok_or("usage: write_all_types OUT.mcap [ros1]")?;
    let version = if args.next().as_deref() == Some("ros1") {
        RosVersion::Ros1
    } else {
        RosVersion::Ros2
    };
    let mut w = McapWriter::create(
        &out,
        &WriterOptions {
            version,
            ..Default::default()
        },
    )?;
    for (k, (ty, _, bytes)) in common::samples(version).into_iter().enumerate() {
        let topic = format!("/{}", ty.replace('/', "_").to_lowercase());
        w.write_serialized(
            &topic,
            &ty,
            Stamp(k as i64 * 1000),
            Stamp(k as i64 * 1000),
            &bytes,
        )?;
    }
    w.finish()?;
    Ok(())
}
