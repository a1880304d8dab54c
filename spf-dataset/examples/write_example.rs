//! Write `Sample::example` to a file, to check the format from other tools:
//! `cargo run -p spf-dataset --example write_example -- OUT.safetensors`, then in Python
//! `safetensors.numpy.load_file(OUT)` gives the tensors of the table in the crate docs.

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = std::env::args()
        .nth(1)
        .ok_or("usage: write_example OUT.safetensors")?;
    spf_dataset::write_sample(
        std::path::Path::new(&out),
        &spf_dataset::Sample::example(6, 4),
    )?;
    Ok(())
}
