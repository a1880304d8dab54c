//! Timings of the SPF model on the spf kernels (random weights: timing does not depend on
//! them), for the `cpu` preset (EfficientNet-Lite0 encoder, decoder 128/64/32/16) and the
//! `paper` preset (EfficientNet-B5 encoder, bottleneck 2048, decoder 1024/512/256/128, head 64):
//! - `cpu`: inference forward at the filter's 1×4×180×240, on the bench's threads and on one, and
//!   one training step (forward, loss of paper eq. 4–5, backward) at the preset's batch 4 ×
//!   180×160 crops and at the standard pipeline's batch 2 (medians of 7 and 3 runs);
//! - `paper`: inference forward at the preset's 1×4×540×720 frame and one training step at
//!   batch 2 × 352×704 crops (the paper's crop; it trains at batch 6 on a GPU); tens of seconds
//!   and minutes each on 2 cores, so medians of 3 runs (with the warm-up, ≈ 10 min in all).
//!   The network is only built when one of them is selected. Training steps and the forward
//!   on the bench's threads run on a worker of a pool as large as the global one, as `spf
//!   train` and `spf filter` run them.
//!
//! Threads: `SPF_BENCH_THREADS` (default 2) sizes rayon's global pool, which the spf kernels
//! run on; the PyTorch peer `spf-net/scripts/bench_model_torch.py` reads the same variable for
//! `torch.set_num_threads`. The parameter count of each model built is printed on stderr, as
//! the peer does, to check that the two are the same architecture.
//!
//! Prints one JSON object per line, as the spf-kernels bench (`{"name", "candle_ms", "spf_ms"}`,
//! medians), for `cargo xtask bench kernels`; candle's built-in convolutions are not run here
//! (the U-Net probe of spf-kernels' bench compares them).
//!
//! `cargo bench -p spf-net --bench model [-- FILTER]`: only the timings whose name contains
//! FILTER (`cpu` skips the slow paper ones, `paper` runs only them).

use std::time::Instant;

use candle_core::{DType, Device, Tensor};
use spf_kernels::bench::wanted;
use spf_net::config::{Ablation, Preset, SpfConfig};
use spf_net::data::Batch;
use spf_net::model::SpfNet;
use spf_net::params::ParamStore;

type R<T> = Result<T, Box<dyn std::error::Error>>;

fn median_ms(runs: usize, mut f: impl FnMut() -> R<()>) -> R<f64> {
    // Warm-up: at least one run and 0.3 s (a fresh process's first runs also fault in its
    // buffers and start the thread pool), as the PyTorch peers' bench_common.median_ms.
    let start = Instant::now();
    f()?;
    while start.elapsed().as_secs_f64() < 0.3 {
        f()?;
    }
    let mut t = Vec::with_capacity(runs);
    for _ in 0..runs {
        let s = Instant::now();
        f()?;
        t.push(s.elapsed().as_secs_f64() * 1e3);
    }
    t.sort_by(f64::total_cmp);
    Ok(t[runs / 2])
}

fn report(name: &str, spf_ms: f64) {
    println!(r#"{{"name": "{name}", "candle_ms": null, "spf_ms": {spf_ms:.3}}}"#);
}

fn randu(shape: &[usize], lo: f32, hi: f32) -> R<Tensor> {
    Ok(Tensor::rand(lo, hi, shape, &Device::Cpu)?)
}

/// `SPF_BENCH_THREADS`, else 2.
fn bench_threads() -> R<usize> {
    match std::env::var("SPF_BENCH_THREADS") {
        Ok(s) => Ok(s
            .parse::<usize>()
            .ok()
            .filter(|&n| n > 0)
            .ok_or(format!("SPF_BENCH_THREADS={s:?} is not a positive integer"))?),
        Err(_) => Ok(2),
    }
}

fn main() -> R<()> {
    let parks = spf_kernels::threads::candle_pool_parks_early();
    let kept = spf_kernels::memory::keep_freed_memory();
    eprintln!(
        "spf-net model bench: freed memory kept (spf_kernels::memory): {kept}, candle pool \
         spin limit set (spf_kernels::threads): {parks}"
    );
    let threads = bench_threads()?;
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build_global()?;
    eprintln!(
        "spf-net model bench: {} rayon threads (SPF_BENCH_THREADS)",
        rayon::current_num_threads()
    );
    spf_kernels::bench::run(|| {
        cpu_model()?;
        paper_model()
    })
}

/// Build the network of `cfg` with seeded random weights; prints its parameter count.
fn build(preset: &str, cfg: &SpfConfig) -> R<(SpfNet, ParamStore)> {
    let params = ParamStore::new(7);
    let net = SpfNet::new(&cfg.model, Ablation::None, &params, &Device::Cpu)?;
    eprintln!(
        "spf {preset} model: {} parameters",
        params.parameter_count()
    );
    Ok((net, params))
}

fn forward_ms(net: &SpfNet, runs: usize, h: usize, w: usize) -> R<f64> {
    let x = randu(&[1, 4, h, w], 0.0, 1.0)?;
    // Ray-gravity cosines of a camera looking down, for a model with the geometry input.
    let cos = randu(&[1, 1, h, w], 0.0, 0.6)?;
    let cos = net.config().needs_geometry().then_some(&cos);
    median_ms(runs, || {
        let out = net.forward_geo(&x, cos, false)?;
        out.range_m.sum_all()?.to_scalar::<f32>()?;
        Ok(())
    })
}

fn cpu_model() -> R<()> {
    let cfg = Preset::Cpu.config();
    let [h, w] = cfg.model.image_size;
    let [ch, cw] = cfg.train.crop;
    let fwd = format!("SPF cpu model forward 1x4x{h}x{w}");
    let fwd1 = format!("{fwd} one thread");
    // The preset's own crops, and the standard pipeline's full-row crops (xtask pipeline.rs).
    let steps: Vec<_> = [cfg.train.batch_size, 2]
        .into_iter()
        .map(|n| (n, format!("SPF cpu model train step {n}x4x{ch}x{cw}")))
        .collect();
    if !(wanted(&fwd) || wanted(&fwd1) || steps.iter().any(|(_, s)| wanted(s))) {
        return Ok(());
    }
    let (net, params) = build("cpu", &cfg)?;
    if wanted(&fwd) {
        // On a worker of a pool, as `spf filter --jobs 1` runs its frames.
        report(&fwd, on_a_worker(|| forward_ms(&net, 7, h, w))?);
    }
    // One frame per core: the filter's `--jobs 2` runs each frame on a one-thread pool.
    if wanted(&fwd1) {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build()?;
        report(
            &fwd1,
            pool.install(|| forward_ms(&net, 7, h, w).map_err(|e| e.to_string()))?,
        );
    }
    for (n, name) in &steps {
        if wanted(name) {
            report(
                name,
                on_a_worker(|| train_step_ms(&net, &params, &cfg, 3, *n, ch, cw))?,
            );
        }
    }
    Ok(())
}

fn paper_model() -> R<()> {
    let cfg = Preset::Paper.config();
    let [h, w] = cfg.model.image_size;
    let [ch, cw] = cfg.train.crop;
    let fwd = format!("SPF paper model forward 1x4x{h}x{w}");
    let step = format!("SPF paper model train step 2x4x{ch}x{cw}");
    if !(wanted(&fwd) || wanted(&step)) {
        return Ok(());
    }
    let (net, params) = build("paper", &cfg)?;
    if wanted(&fwd) {
        report(&fwd, forward_ms(&net, 3, h, w)?);
    }
    if wanted(&step) {
        report(
            &step,
            on_a_worker(|| train_step_ms(&net, &params, &cfg, 3, 2, ch, cw))?,
        );
    }
    Ok(())
}

/// `f` on a worker of a pool as large as the global one, as `spf_net::train::train` runs its
/// loop and `spf filter` its frames (see there: the caller's thread would be one runnable
/// thread more than the cores).
fn on_a_worker(f: impl FnOnce() -> R<f64> + Send) -> R<f64> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(rayon::current_num_threads())
        .build()?;
    Ok(pool.install(|| f().map_err(|e| e.to_string()))?)
}

/// Median of `runs` training steps (forward, loss, backward) on random `n`×4×`ch`×`cw` inputs.
fn train_step_ms(
    net: &SpfNet,
    params: &ParamStore,
    cfg: &SpfConfig,
    runs: usize,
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
        ray_down_cos: net
            .config()
            .needs_geometry()
            .then(|| randu(&[n, 1, ch, cw], 0.0, 0.6))
            .transpose()?,
    };
    let vars: Vec<_> = params.trainable().into_iter().map(|(_, v)| v).collect();
    median_ms(runs, || {
        let out = net.forward_geo(&batch.input, batch.ray_down_cos.as_ref(), true)?;
        let loss = spf_net::loss::loss(&out, &batch, cfg.train.range_loss_weight)?;
        let grads = loss.total.backward()?;
        for v in &vars {
            grads.get(v.as_tensor()).ok_or("a gradient is missing")?;
        }
        Ok(())
    })
}
