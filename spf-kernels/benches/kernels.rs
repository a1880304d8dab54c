//! `cargo bench -p spf-kernels --bench kernels` (run by `cargo xtask bench kernels`): candle's
//! built-in ops vs the spf kernels at the shapes of issue 6 and on the "U-Net probe" (a 487 k
//! parameter plain U-Net, the same definition as in scripts/bench_torch.py). Prints one JSON
//! object per line: {"name", "candle_ms", "spf_ms"}, each a median of several runs.

use std::time::Instant;

use candle_core::{Device, Tensor, Var};
use spf_kernels::bench::wanted;
use spf_kernels::{
    Activation, Conv2dSpec, cat_channels, conv2d, conv2d_bias_act, conv2d_bias_act_train,
    max_pool2d, resize_nearest, upsample_nearest_cat,
};

type R<T> = candle_core::Result<T>;

fn median_ms(runs: usize, mut f: impl FnMut() -> R<()>) -> R<f64> {
    // Warm-up: at least one run and 0.3 s (a fresh process's first runs also fault in its
    // buffers and start the thread pool), as the PyTorch peers' bench_common.median_ms.
    let start = Instant::now();
    f()?;
    while start.elapsed().as_secs_f64() < 0.3 {
        f()?;
    }
    let mut t: Vec<f64> = (0..runs)
        .map(|_| {
            let s = Instant::now();
            f().map(|_| s.elapsed().as_secs_f64() * 1e3)
        })
        .collect::<R<_>>()?;
    t.sort_by(f64::total_cmp);
    Ok(t[t.len() / 2])
}

/// With `SPF_BENCH_SPF_ONLY=1` candle's built-ins are skipped (profiling the kernels).
fn spf_only() -> bool {
    std::env::var_os("SPF_BENCH_SPF_ONLY").is_some()
}

fn report(name: &str, candle_ms: Option<f64>, spf_ms: Option<f64>) {
    let f = |v: Option<f64>| v.map_or("null".to_string(), |v| format!("{v:.3}"));
    println!(
        r#"{{"name": "{name}", "candle_ms": {}, "spf_ms": {}}}"#,
        f(candle_ms),
        f(spf_ms)
    );
}

fn randn(shape: &[usize]) -> R<Tensor> {
    Tensor::randn(0f32, 1.0, shape, &Device::Cpu)
}

/// One convolution: candle's built-in (explicit zero padding for asymmetric cases) vs spf.
fn bench_conv(name: &str, x: &[usize], w: &[usize], spec: Conv2dSpec, runs: usize) -> R<()> {
    if !wanted(name) {
        return Ok(());
    }
    let (x, w) = (randn(x)?, randn(w)?);
    let [t, b, l, r] = spec.padding;
    let candle = (!spf_only())
        .then(|| {
            median_ms(runs, || {
                let xp = if t == b && l == r && t == l {
                    x.clone()
                } else {
                    x.pad_with_zeros(2, t, b)?.pad_with_zeros(3, l, r)?
                };
                let pad = if t == b && l == r && t == l { t } else { 0 };
                xp.conv2d(&w, pad, spec.stride[0], spec.dilation[0], spec.groups)?;
                Ok(())
            })
        })
        .transpose()?;
    let spf = median_ms(runs, || {
        conv2d(&x, &w, &spec)?;
        Ok(())
    })?;
    report(name, candle, Some(spf));
    Ok(())
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum Backend {
    Candle,
    Spf,
}

/// The probe: encoder 4→16→32→64→128 (two 3×3 conv + ReLU per level, 2×2 max pooling),
/// decoder with nearest ×2 upsampling, skip concatenation and two 3×3 conv + ReLU, 1×1 head.
struct Probe {
    /// (weight, bias) per convolution, in forward order.
    convs: Vec<(Var, Var)>,
}

const LEVELS: [usize; 4] = [16, 32, 64, 128];

impl Probe {
    fn new(in_ch: usize) -> R<Probe> {
        let mut shapes = Vec::new();
        let mut c = in_ch;
        for &o in &LEVELS {
            shapes.push((o, c, 3));
            shapes.push((o, o, 3));
            c = o;
        }
        for i in (0..LEVELS.len() - 1).rev() {
            let o = LEVELS[i];
            shapes.push((o, c + o, 3));
            shapes.push((o, o, 3));
            c = o;
        }
        shapes.push((1, c, 1));
        let convs = shapes
            .into_iter()
            .map(|(o, i, k)| {
                let bound = 1.0 / ((i * k * k) as f64).sqrt();
                let w = Tensor::rand(-bound as f32, bound as f32, (o, i, k, k), &Device::Cpu)?;
                let b = Tensor::rand(-bound as f32, bound as f32, o, &Device::Cpu)?;
                Ok((Var::from_tensor(&w)?, Var::from_tensor(&b)?))
            })
            .collect::<R<_>>()?;
        Ok(Probe { convs })
    }

    fn parameters(&self) -> usize {
        self.convs
            .iter()
            .map(|(w, b)| w.elem_count() + b.elem_count())
            .sum()
    }

    fn conv(&self, be: Backend, train: bool, i: usize, x: &Tensor, relu: bool) -> R<Tensor> {
        let (w, b) = &self.convs[i];
        let pad = w.dim(2)? / 2;
        if be == Backend::Spf && !train {
            let act = if relu {
                Activation::Relu
            } else {
                Activation::None
            };
            return Ok(conv2d_bias_act(
                x,
                w,
                Some(b),
                act,
                &Conv2dSpec::padded(pad),
            )?);
        }
        if be == Backend::Spf {
            // Training: convolution, bias and activation as one differentiable kernel, as
            // spf-net's layers train.
            let act = if relu {
                Activation::Relu
            } else {
                Activation::None
            };
            return Ok(conv2d_bias_act_train(
                x,
                w,
                b,
                act,
                &Conv2dSpec::padded(pad),
            )?);
        }
        let y = x.conv2d(w, pad, 1, 1, 1)?;
        let y = y.broadcast_add(&b.reshape((1, (), 1, 1))?)?;
        if relu { y.relu() } else { Ok(y) }
    }

    fn forward(&self, be: Backend, train: bool, x: &Tensor) -> R<Tensor> {
        let mut skips = Vec::new();
        let mut h = x.clone();
        let mut i = 0;
        for l in 0..LEVELS.len() {
            if l > 0 {
                h = match be {
                    Backend::Candle => h.max_pool2d(2)?,
                    Backend::Spf => max_pool2d(&h, [2, 2], [2, 2], [0, 0])?,
                };
            }
            h = self.conv(be, train, i, &h, true)?;
            h = self.conv(be, train, i + 1, &h, true)?;
            i += 2;
            skips.push(h.clone());
        }
        for l in (0..LEVELS.len() - 1).rev() {
            let (_, _, sh, sw) = skips[l].dims4()?;
            // spf: upsampling and concatenation in one kernel, as spf-net's decoder.
            h = match be {
                Backend::Candle => Tensor::cat(&[&h.upsample_nearest2d(sh, sw)?, &skips[l]], 1)?,
                Backend::Spf => upsample_nearest_cat(&h, &skips[l])?,
            };
            h = self.conv(be, train, i, &h, true)?;
            h = self.conv(be, train, i + 1, &h, true)?;
            i += 2;
        }
        self.conv(be, train, i, &h, false)
    }

    /// One SGD step on the mean squared error against `target`.
    fn train_step(&self, be: Backend, x: &Tensor, target: &Tensor) -> R<()> {
        let y = self.forward(be, true, x)?;
        let loss = (y - target)?.sqr()?.mean_all()?;
        let grads = loss.backward()?;
        for (w, b) in &self.convs {
            for v in [w, b] {
                let g = grads
                    .get(v.as_tensor())
                    .expect("every parameter has a gradient");
                v.set(&(v.as_tensor() - (g * 1e-3)?)?)?;
            }
        }
        Ok(())
    }
}

fn main() -> R<()> {
    let parks = spf_kernels::threads::candle_pool_parks_early();
    let kept = spf_kernels::memory::keep_freed_memory();
    let level = spf_kernels::Level::detected();
    eprintln!(
        "spf kernels SIMD level: {level:?}, rayon threads: {}, freed memory kept: {kept}, \
         candle pool spin limit set: {parks}",
        rayon::current_num_threads()
    );
    spf_kernels::bench::run(timings)
}

/// Every timing [`wanted`] selects.
fn timings() -> R<()> {
    let same = |k: usize, s: usize, n: [usize; 2]| {
        let pad = |n: usize| {
            let out = n.div_ceil(s);
            let total = ((out - 1) * s + k).saturating_sub(n);
            (total / 2, total - total / 2)
        };
        let ((t, b), (l, r)) = (pad(n[0]), pad(n[1]));
        [t, b, l, r]
    };
    bench_conv(
        "conv3x3 16->16 @352x704",
        &[1, 16, 352, 704],
        &[16, 16, 3, 3],
        Conv2dSpec::padded(1),
        5,
    )?;
    bench_conv(
        "conv3x3 48->16 @352x704",
        &[1, 48, 352, 704],
        &[16, 48, 3, 3],
        Conv2dSpec::padded(1),
        5,
    )?;
    bench_conv(
        "depthwise3x3 C=32 @176x352",
        &[1, 32, 176, 352],
        &[32, 1, 3, 3],
        Conv2dSpec {
            padding: [1; 4],
            groups: 32,
            ..Default::default()
        },
        7,
    )?;
    bench_conv(
        "depthwise5x5 s2 C=144 @88x176",
        &[1, 144, 88, 176],
        &[144, 1, 5, 5],
        Conv2dSpec {
            stride: [2, 2],
            padding: same(5, 2, [88, 176]),
            groups: 144,
            ..Default::default()
        },
        7,
    )?;
    bench_conv(
        "depthwise5x5 C=1152 @11x22",
        &[1, 1152, 11, 22],
        &[1152, 1, 5, 5],
        Conv2dSpec {
            padding: [2; 4],
            groups: 1152,
            ..Default::default()
        },
        11,
    )?;

    let candle_ms = |runs, f: &mut dyn FnMut() -> R<()>| -> R<Option<f64>> {
        if spf_only() {
            Ok(None)
        } else {
            median_ms(runs, f).map(Some)
        }
    };
    let name = "nearest x2 C=32 176x352->352x704";
    if wanted(name) {
        let x = randn(&[1, 32, 176, 352])?;
        let candle = candle_ms(7, &mut || x.upsample_nearest2d(352, 704).map(|_| ()))?;
        let spf = median_ms(7, || Ok(resize_nearest(&x, 352, 704).map(|_| ())?))?;
        report(name, candle, Some(spf));
    }
    let name = "max_pool2x2 C=16 @352x704";
    if wanted(name) {
        let x = randn(&[1, 16, 352, 704])?;
        let candle = candle_ms(7, &mut || x.max_pool2d(2).map(|_| ()))?;
        let spf = median_ms(
            7,
            || Ok(max_pool2d(&x, [2, 2], [2, 2], [0, 0]).map(|_| ())?),
        )?;
        report(name, candle, Some(spf));
    }
    let name = "cat 32+16 @352x704";
    if wanted(name) {
        let (a, b) = (randn(&[1, 32, 352, 704])?, randn(&[1, 16, 352, 704])?);
        let candle = candle_ms(7, &mut || Tensor::cat(&[&a, &b], 1).map(|_| ()))?;
        let spf = median_ms(7, || Ok(cat_channels(&a, &b).map(|_| ())?))?;
        report(name, candle, Some(spf));
    }

    let probe = Probe::new(4)?;
    let name = "U-Net probe forward 1x4x352x704";
    if wanted(name) {
        let x = randn(&[1, 4, 352, 704])?;
        if !spf_only() {
            // Same output from both back ends (sanity check of the probe itself).
            eprintln!("U-Net probe: {} parameters", probe.parameters());
            let (yc, ys) = (
                probe.forward(Backend::Candle, false, &x)?,
                probe.forward(Backend::Spf, false, &x)?,
            );
            let diff = (yc - ys)?.abs()?.max_all()?.to_scalar::<f32>()?;
            eprintln!("probe forward candle vs spf: max |Δ| = {diff:e}");
        }
        let candle = candle_ms(3, &mut || {
            probe.forward(Backend::Candle, false, &x).map(|_| ())
        })?;
        let spf = median_ms(5, || probe.forward(Backend::Spf, false, &x).map(|_| ()))?;
        report(name, candle, Some(spf));
    }
    let name = "U-Net probe train step 2x4x176x352";
    if wanted(name) {
        let x = randn(&[2, 4, 176, 352])?;
        let target = randn(&[2, 1, 176, 352])?;
        let candle = candle_ms(3, &mut || probe.train_step(Backend::Candle, &x, &target))?;
        // On a worker of a pool as large as the global one, as `spf train` runs its steps
        // (spf_net::train::train: the caller's thread would be one runnable thread more than
        // the cores while candle's serial bookkeeping runs).
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(rayon::current_num_threads())
            .build()
            .map_err(candle_core::Error::wrap)?;
        let spf = pool.install(|| median_ms(5, || probe.train_step(Backend::Spf, &x, &target)))?;
        report(name, candle, Some(spf));
    }
    Ok(())
}
