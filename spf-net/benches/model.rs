//! Timings of the `cpu` SPF model (EfficientNet-Lite0 encoder, decoder 128/64/32/16; random
//! weights: timing does not depend on them) on the spf kernels: inference forward at the
//! filter's 1×4×180×240, on 2 threads and on one, and one training step (forward, loss of paper
//! eq. 4–5, backward) at the preset's batch 4 × 180×160 crops and at the standard pipeline's
//! batch 2.
//! Prints one JSON object per line, as the spf-kernels bench (`{"name", "candle_ms", "spf_ms"}`,
//! medians), for `cargo xtask bench kernels`; candle's built-in convolutions are not run here
//! (the U-Net probe of spf-kernels' bench compares them).
//!
//! `cargo bench -p spf-net --bench model [-- FILTER]`

use std::time::Instant;

use candle_core::{DType, Device, Tensor};
use spf_net::config::{Ablation, Preset};
use spf_net::data::Batch;
use spf_net::model::SpfNet;
use spf_net::params::ParamStore;

type R<T> = Result<T, Box<dyn std::error::Error>>;

fn median_ms(runs: usize, mut f: impl FnMut() -> R<()>) -> R<f64> {
    f()?; // warm-up
    let mut t = Vec::with_capacity(runs);
    for _ in 0..runs {
        let s = Instant::now();
        f()?;
        t.push(s.elapsed().as_secs_f64() * 1e3);
    }
    t.sort_by(f64::total_cmp);
    Ok(t[runs / 2])
}

fn wanted(name: &str) -> bool {
    std::env::args()
        .skip(1)
        .find(|a| !a.starts_with("--"))
        .is_none_or(|f| name.contains(&f))
}

fn report(name: &str, spf_ms: f64) {
    println!(r#"{{"name": "{name}", "candle_ms": null, "spf_ms": {spf_ms:.3}}}"#);
}

fn randu(shape: &[usize], lo: f32, hi: f32) -> R<Tensor> {
    Ok(Tensor::rand(lo, hi, shape, &Device::Cpu)?)
}

fn main() -> R<()> {
    let dev = Device::Cpu;
    let cfg = Preset::Cpu.config();
    let params = ParamStore::new(7);
    let net = SpfNet::new(&cfg.model, Ablation::None, &params, &dev)?;
    let [h, w] = cfg.model.image_size;
    let name = format!("SPF cpu model forward 1x4x{h}x{w}");
    if wanted(&name) {
        let x = randu(&[1, 4, h, w], 0.0, 1.0)?;
        report(
            &name,
            median_ms(7, || {
                let out = net.forward_t(&x, false)?;
                out.range_m.sum_all()?.to_scalar::<f32>()?;
                Ok(())
            })?,
        );
    }
    // One frame per core: the filter's `--jobs 2` runs each frame on a one-thread pool.
    let name = format!("SPF cpu model forward 1x4x{h}x{w} one thread");
    if wanted(&name) {
        let x = randu(&[1, 4, h, w], 0.0, 1.0)?;
        let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build()?;
        report(
            &name,
            pool.install(|| {
                median_ms(7, || {
                    let out = net.forward_t(&x, false)?;
                    out.range_m.sum_all()?.to_scalar::<f32>()?;
                    Ok(())
                })
                .map_err(|e| e.to_string())
            })?,
        );
    }
    let [ch, cw] = cfg.train.crop;
    // The preset's own crops, and the standard pipeline's full-row crops (xtask pipeline.rs).
    for (n, ch, cw) in [(cfg.train.batch_size, ch, cw), (2, ch, cw)] {
        let name = format!("SPF cpu model train step {n}x4x{ch}x{cw}");
        if wanted(&name) {
            report(&name, train_step_ms(&net, &params, &cfg, n, ch, cw)?);
        }
    }
    Ok(())
}

/// Median time of one training step (forward, loss, backward) on random `n`×4×`ch`×`cw` inputs.
fn train_step_ms(
    net: &SpfNet,
    params: &ParamStore,
    cfg: &spf_net::config::SpfConfig,
    n: usize,
    ch: usize,
    cw: usize,
) -> R<f64> {
    let dev = Device::Cpu;
    let input = randu(&[n, 4, ch, cw], 0.0, 1.0)?;
    let support = randu(&[n, 1, ch, cw], 0.0, 1.0)?
        .ge(0.5)?
        .to_dtype(DType::F32)?;
    let seg_onehot = Tensor::cat(&[&(1.0 - &support)?, &support], 1)?;
    let batch = Batch {
        input,
        seg_onehot,
        seg_pixels: n * ch * cw,
        seg_weight_sum: (n * ch * cw) as f64,
        range_label_m: randu(&[n, 1, ch, cw], 1.0, 10.0)?,
        range_weight: Tensor::ones((n, 1, ch, cw), DType::F32, &dev)?,
        range_pixels: n * ch * cw,
    };
    let vars: Vec<_> = params.trainable().into_iter().map(|(_, v)| v).collect();
    median_ms(3, || {
        let out = net.forward_t(&batch.input, true)?;
        let loss = spf_net::loss::loss(&out, &batch, cfg.train.range_loss_weight)?;
        let grads = loss.total.backward()?;
        for v in &vars {
            grads.get(v.as_tensor()).ok_or("a gradient is missing")?;
        }
        Ok(())
    })
}
