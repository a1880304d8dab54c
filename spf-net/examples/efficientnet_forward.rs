//! Time the EfficientNet encoder's forward pass (eval mode) on the CPU, next to its PyTorch peer
//! `spf-net/scripts/bench_efficientnet_torch.py` (run both in the same session, same threads):
//!
//! ```text
//! cargo run --release -p spf-net --example efficientnet_forward -- [VARIANT] [N C H W] [REPS]
//! ```
//!
//! Defaults: `lite0 1 4 264 352 10`. Uses the pretrained Lite0 weights when the variant is
//! `lite0` and `cargo xtask weights` has run, seeded random weights otherwise (the time does not
//! depend on the values). Prints the median and minimum over `REPS` runs after one warm-up.

use std::time::Instant;

use candle_core::{DType, Device, Tensor};
use spf_net::efficientnet::{
    EfficientNetConfig, EfficientNetEncoder, EfficientNetVariant, default_weights_path,
};
use spf_net::encoder::Encoder;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let variant = EfficientNetVariant::from_name(args.first().map_or("lite0", String::as_str))?;
    let dims: Vec<usize> = if args.len() >= 5 {
        args[1..5]
            .iter()
            .map(|a| a.parse())
            .collect::<Result<_, _>>()?
    } else {
        vec![1, 4, 264, 352]
    };
    let reps: usize = args.get(5).map_or(Ok(10), |r| r.parse())?;
    let dev = Device::Cpu;
    let config = EfficientNetConfig::new(variant);
    let weights = default_weights_path()?;
    let (_vars, enc) = if variant == EfficientNetVariant::Lite0 && weights.exists() {
        EfficientNetEncoder::from_pretrained(
            &weights,
            &config,
            dims[1],
            Default::default(),
            0,
            &dev,
        )?
    } else {
        EfficientNetEncoder::seeded(&config, dims[1], 0, &dev)?
    };
    let n: usize = dims.iter().product();
    let x = Tensor::arange(0u32, n as u32, &dev)?
        .to_dtype(DType::F32)?
        .affine(0.37, 0.0)?
        .sin()?
        .reshape(dims.as_slice())?;
    enc.forward_t(&x, false)?;
    let mut times = Vec::with_capacity(reps);
    for _ in 0..reps {
        let t = Instant::now();
        let f = enc.forward_t(&x, false)?;
        // Force the last tap (candle's CPU ops are eager; this only touches the result).
        f.taps[4].sum_all()?.to_scalar::<f32>()?;
        times.push(t.elapsed().as_secs_f64() * 1e3);
    }
    times.sort_by(f64::total_cmp);
    println!(
        "candle {} {:?} threads {}: median {:.1} ms, min {:.1} ms over {reps} runs",
        variant.name(),
        dims,
        candle_core::utils::get_num_threads(),
        times[reps / 2],
        times[0]
    );
    Ok(())
}
