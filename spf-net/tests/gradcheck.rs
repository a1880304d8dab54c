//! Finite-difference checks of the training gradient: ∂L/∂θ of the full training loss
//! L = L_seg + w·L_de as `spf train` computes it ([`spf_net::data::make_batch`] →
//! [`SpfNet::forward_geo`] in training mode → [`spf_net::loss::loss`]) against central differences
//! (L(θ + h) − L(θ − h)) / 2h, for a handful of parameters of two small models: the plain test
//! encoder (the `quick` model) and EfficientNet-B0 (squeeze-excite, swish) under the `quick`
//! decoder. spf-kernels' gradient checks cover its ops one at a time; these cover what training
//! adds around them: candle's log-softmax and the weighted cross-entropy, the σ⁻²-weighted squared
//! range error, sigmoid, silu, `mean_keepdim` and `broadcast_mul` in squeeze-excite, `cat` of the
//! skips, `narrow` of the head, the input normalisation, batch norm with batch statistics.
//!
//! The models run in f64 (`ParamStore::with_dtype`) so that the differences resolve the gradient.
//! Tolerance: |FD − ∂L/∂θ| ≤ 1e-5·|∂L/∂θ| + 100·ε·|L|/h, ε the f64 machine epsilon. The first
//! term covers truncation (h²·L‴/6: ≈ 1e-10 relative at these steps); the second the rounding of
//! L, measured at about 10 ulps (≈ 2e-14 for L ≈ 8.5). The step h makes the two terms equal,
//! h = 100·ε·|L| / (1e-5·|∂L/∂θ|), within [1e-7, 1e-5] (parameters are ~0.1, batch-norm weights
//! 1). Each element checked is the one with the largest |∂L/∂θ| in its tensor (or slice), and
//! must be ≥ 100× the rounding term, so that a 1 % error in it fails the test.
//!
//! L has kinks (ReLU, LeakyReLU, where an input crosses 0), and a step across one gives a
//! difference quotient off by up to a few 1e-3. A mismatch is therefore re-measured at h/2: a
//! smooth L gives the same quotient within the tolerance, and then the analytic gradient is wrong
//! and the test fails; a kink gives a different one, and the next largest element is checked
//! instead (at most 4 times per tensor).
//!
//! Then the f32 model that training runs, with the same weights, must give the same analytic
//! gradient tensor by tensor, in relative L2 norm: within 1e-5 for the plain model (measured
//! ≤ 1.5e-6 for parameter seeds 5–8; f32 ε = 1.2e-7) and 2e-3 for B0 (measured ≤ 6e-4: its batch
//! norms at stride 32 see 2×2 values of one frame and amplify the rounding; with two frames the
//! error falls to 3e-5).
//!
//! Result (2026-12, candle 0.11.1): every candle built-in on the way gives the right gradient.

use std::collections::HashMap;
use std::path::Path;

use candle_core::{DType, Device, Tensor, Var};
use spf_net::config::{Ablation, EncoderConfig, Preset, RangeOutput, SpfConfig};
use spf_net::data::{self, Batch, Frame, View};
use spf_net::loss::loss;
use spf_net::model::SpfNet;
use spf_net::params::ParamStore;
use spf_types::rng::Rng;

/// Central-difference steps: the largest (parameters are ~0.1, batch-norm weights 1) and the
/// smallest.
const H_MAX: f64 = 1e-5;
const H_MIN: f64 = 1e-7;
/// Relative tolerance of the difference quotient (see the module doc).
const REL_TOL: f64 = 1e-5;
/// Rounding of L allowed, in units of ε·|L| (measured ≈ 10).
const ROUNDING_ULPS: f64 = 100.0;
/// Elements skipped for a kink within ±h before a tensor's check fails.
const MAX_KINKS: usize = 4;

/// A random frame: RGB U(0, 1); LiDAR returns on half the pixels, U(0.5, 4) m; range labels on
/// 70 %, U(1, 4) m with σ² U(0.005, 0.05) m²; segmentation labels 30 % rigid, 50 % support,
/// 20 % unknown.
fn frame(seed: u64, size: [usize; 2]) -> Frame {
    let n = size[0] * size[1];
    let mut rng = Rng::new(seed);
    let mut f = Frame {
        size,
        rgb: (0..3 * n).map(|_| rng.uniform() as f32).collect(),
        lidar_range_m: vec![0.0; n],
        label_range_m: vec![0.0; n],
        label_variance_m2: vec![f32::NAN; n],
        seg_label: Some(vec![255; n]),
        gt_range_m: None,
        gt_class: None,
        environment: "meadow".into(),
        source: "random".into(),
        // Unit rays below and above a reference plane's horizon (the reference-plane heads).
        rays_camera: Some(std::sync::Arc::new({
            let mut r = vec![0f32; 3 * n];
            for i in 0..n {
                let u = [rng.range(-0.5, 0.5), rng.range(-0.6, 0.9), 1.0];
                let norm = (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt();
                for k in 0..3 {
                    r[k * n + i] = (u[k] / norm) as f32;
                }
            }
            r
        })),
        // The camera level: gravity along the optical frame's y axis.
        down_camera: Some([0.0, 1.0, 0.0]),
    };
    let seg = f.seg_label.as_mut().expect("set above");
    for i in 0..n {
        if rng.uniform() < 0.5 {
            f.lidar_range_m[i] = rng.range(0.5, 4.0) as f32;
        }
        if rng.uniform() < 0.7 {
            f.label_range_m[i] = rng.range(1.0, 4.0) as f32;
            f.label_variance_m2[i] = rng.range(0.005, 0.05) as f32;
        }
        let u = rng.uniform();
        seg[i] = if u < 0.3 {
            0
        } else if u < 0.8 {
            1
        } else {
            255
        };
    }
    f
}

fn flat(t: &Tensor) -> Vec<f64> {
    t.to_dtype(DType::F64)
        .and_then(|t| t.flatten_all())
        .and_then(|t| t.to_vec1())
        .unwrap()
}

fn set(v: &Var, i: usize, x: f64) {
    let mut d = flat(v.as_tensor());
    d[i] = x;
    let t = Tensor::from_vec(d, v.dims(), v.device())
        .and_then(|t| t.to_dtype(v.dtype()))
        .unwrap();
    v.set(&t).unwrap();
}

/// An element to check: the largest |∂L/∂θ| of the tensor `name` ("input" = the network
/// input) among the flat indices that `keep` accepts.
struct Pick {
    name: &'static str,
    what: &'static str,
    keep: fn(&[usize], usize) -> bool,
}

fn all(_: &[usize], _: usize) -> bool {
    true
}

/// Channel (dim 1) of flat index `i` of a 4-D tensor of `dims`.
fn channel(dims: &[usize], i: usize) -> usize {
    i / (dims[2] * dims[3]) % dims[1]
}

/// Output channel (dim 0) of flat index `i`.
fn out_channel(dims: &[usize], i: usize) -> usize {
    i / (dims[1] * dims[2] * dims[3])
}

/// Run the checks on a model of `cfg` with `batch` random frames of the crop size.
fn check(cfg: &SpfConfig, batch: usize, picks: &[Pick], f32_tol: f64) {
    let dev = Device::Cpu;
    let w = cfg.train.range_loss_weight;
    let size = cfg.train.crop;
    let frames: Vec<Frame> = (0..batch).map(|k| frame(k as u64 + 1, size)).collect();
    let fr: Vec<&Frame> = frames.iter().collect();
    let views = vec![View::IDENTITY; batch];
    // Balanced-looking class weights, so that the weighting enters the check.
    let b32 = data::make_batch(&fr, &views, size, &cfg.train, [1.3, 0.7], &dev).unwrap();
    let f64_of = |t: &Tensor| t.to_dtype(DType::F64).unwrap();
    let x = Var::from_tensor(&f64_of(&b32.input)).unwrap();
    let b = Batch {
        input: x.as_tensor().clone(),
        seg_onehot: f64_of(&b32.seg_onehot),
        range_label_m: f64_of(&b32.range_label_m),
        range_weight: f64_of(&b32.range_weight),
        ..b32.clone()
    };
    assert!(b.seg_pixels > 0 && b.range_pixels > 0);

    let params = ParamStore::new(5).with_dtype(DType::F64);
    let net = SpfNet::new(&cfg.model, Ablation::None, &params, &dev).unwrap();
    let total = || -> f64 {
        let out = net
            .forward_geo(&b.input, b.ray_down_cos.as_ref(), true)
            .unwrap();
        let t = loss(&out, &b, w).unwrap().total;
        assert_eq!(t.dtype(), DType::F64);
        t.to_scalar::<f64>().unwrap()
    };
    let out = net
        .forward_geo(&b.input, b.ray_down_cos.as_ref(), true)
        .unwrap();
    let l = loss(&out, &b, w).unwrap();
    let l0 = l.total.to_scalar::<f64>().unwrap();
    // L_seg and L_de both enter (L_seg ≈ ln 2 for near-zero logits).
    assert!(l.seg > 0.1 && l.range > 0.1, "{} {}", l.seg, l.range);
    let grads = l.total.backward().unwrap();
    let vars: HashMap<String, Var> = params
        .trainable()
        .into_iter()
        .chain([("input".to_owned(), x.clone())])
        .collect();
    let fd = |v: &Var, i: usize, h: f64| -> f64 {
        let x0 = flat(v.as_tensor())[i];
        set(v, i, x0 + h);
        let lp = total();
        set(v, i, x0 - h);
        let lm = total();
        set(v, i, x0);
        (lp - lm) / (2.0 * h)
    };
    let tol = |g: f64, h: f64| REL_TOL * g.abs() + ROUNDING_ULPS * f64::EPSILON * l0.abs() / h;
    for p in picks {
        let v = vars
            .get(p.name)
            .unwrap_or_else(|| panic!("no `{}`", p.name));
        let g = flat(grads.get(v.as_tensor()).expect("gradient"));
        let mut order: Vec<usize> = (0..g.len()).filter(|&i| (p.keep)(v.dims(), i)).collect();
        order.sort_by(|&a, &b| g[b].abs().total_cmp(&g[a].abs()));
        let mut checked = false;
        for &i in order.iter().take(MAX_KINKS + 1) {
            let gi = g[i];
            // The step at which the rounding term equals the relative one, within [H_MIN, H_MAX].
            let h = (ROUNDING_ULPS * f64::EPSILON * l0.abs() / (REL_TOL * gi.abs()))
                .clamp(H_MIN, H_MAX);
            assert!(
                gi.abs() >= 100.0 * tol(0.0, h),
                "{} ({}): |∂L/∂θ| = {gi:e} is below 100× the rounding tolerance {:e}",
                p.name,
                p.what,
                tol(0.0, h)
            );
            let d = fd(v, i, h);
            eprintln!(
                "{} [{i}] ({}): ∂L/∂θ {gi:.6e}, FD {d:.6e} (h {h:.1e}), rel. error {:.1e}",
                p.name,
                p.what,
                (d - gi).abs() / gi.abs()
            );
            if (d - gi).abs() <= tol(gi, h) {
                checked = true;
                break;
            }
            // A mismatch where L is smooth is a wrong gradient; a kink (a ReLU or LeakyReLU
            // input crossing 0 within ±h) shows as differences that change with the step.
            let d2 = fd(v, i, h / 2.0);
            assert!(
                (d2 - d).abs() > tol(gi, h / 2.0),
                "{} [{i}] ({}): analytic {gi:e} vs finite differences {d:e} (h), {d2:e} (h/2)",
                p.name,
                p.what
            );
            eprintln!("  a kink within ±h (FD at h/2: {d2:.6e}): the next largest element");
        }
        assert!(
            checked,
            "{}: a kink at each of {} elements",
            p.name,
            MAX_KINKS + 1
        );
    }

    // The f32 model of training, with the same weights, gives the same gradient.
    let p32 = ParamStore::new(5);
    let net32 = SpfNet::new(&cfg.model, Ablation::None, &p32, &dev).unwrap();
    let weights: HashMap<String, Tensor> = params.tensors().into_iter().collect();
    p32.load_from(&weights, Path::new("f64 model")).unwrap();
    let out32 = net32
        .forward_geo(&b32.input, b32.ray_down_cos.as_ref(), true)
        .unwrap();
    let l32 = loss(&out32, &b32, w).unwrap();
    assert!((l32.total.to_scalar::<f32>().unwrap() as f64 - l0).abs() < 1e-5 * l0);
    let grads32 = l32.total.backward().unwrap();
    let trainable = p32.trainable();
    assert_eq!(trainable.len(), vars.len() - 1);
    let pairs: Vec<(String, Vec<f64>, Vec<f64>)> = trainable
        .into_iter()
        .map(|(name, v)| {
            let g32 = flat(grads32.get(v.as_tensor()).expect("f32 gradient"));
            let g64 = flat(grads.get(vars[&name].as_tensor()).expect("f64 gradient"));
            (name, g32, g64)
        })
        .collect();
    let sq = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>();
    let global = pairs.iter().map(|(_, _, g)| sq(g)).sum::<f64>().sqrt();
    assert!(global > 0.0);
    let mut worst = (0.0, String::new());
    for (name, g32, g64) in &pairs {
        let diff: f64 = g32.iter().zip(g64).map(|(a, b)| (a - b).powi(2)).sum();
        // The floor: tensors whose gradient is 0 in exact arithmetic (B0: a batch norm's β that
        // the next block's 1×1 convolution and batch norm remove).
        let rel = diff.sqrt() / sq(g64).sqrt().max(1e-6 * global);
        if rel > worst.0 {
            worst = (rel, name.clone());
        }
        assert!(
            rel <= f32_tol,
            "{name}: f32 gradient off by {rel:e} (relative L2)"
        );
    }
    eprintln!("f32 vs f64 gradients: worst {:.1e} ({})", worst.0, worst.1);
}

/// The `quick` model (plain encoder 8/16/24/32/48, decoder 32/24/16/16) on two 64×64 frames.
#[test]
fn training_loss_gradient_of_the_plain_model_matches_finite_differences() {
    let mut cfg = Preset::Quick.config();
    cfg.train.crop = [64, 64];
    // Decoder stage 0 concatenates the upsampled bottleneck (48 channels) and skip 3 (32).
    let up_part = |d: &[usize], i: usize| channel(d, i) < 48;
    let skip_part = |d: &[usize], i: usize| channel(d, i) >= 48;
    let picks = [
        Pick {
            name: "encoder.stages.0.0.conv.weight",
            what: "first conv, LiDAR input channel",
            keep: |d, i| channel(d, i) == 3,
        },
        Pick {
            name: "encoder.stages.0.0.bn.weight",
            what: "batch norm γ at stride 2",
            keep: all,
        },
        Pick {
            name: "encoder.stages.2.0.bn.bias",
            what: "batch norm β at stride 8",
            keep: all,
        },
        Pick {
            name: "encoder.stages.4.0.conv.weight",
            what: "last encoder conv (bottleneck tap)",
            keep: all,
        },
        Pick {
            name: "decoder.bottleneck.weight",
            what: "bottleneck 1×1",
            keep: all,
        },
        Pick {
            name: "decoder.up.0.conv_a.weight",
            what: "after cat: upsampled part",
            keep: up_part,
        },
        Pick {
            name: "decoder.up.0.conv_a.weight",
            what: "after cat: skip part",
            keep: skip_part,
        },
        Pick {
            name: "decoder.up.3.conv_b.bias",
            what: "last up stage, LeakyReLU",
            keep: all,
        },
        Pick {
            name: "decoder.head_out.weight",
            what: "logit rows: log-softmax cross-entropy only",
            keep: |d, i| out_channel(d, i) < 2,
        },
        Pick {
            name: "decoder.head_out.bias",
            what: "logit biases",
            keep: |_, i| i < 2,
        },
        Pick {
            name: "decoder.head_out.weight",
            what: "range row: weighted squared error only",
            keep: |d, i| out_channel(d, i) == 2,
        },
        Pick {
            name: "input",
            what: "a LiDAR pixel: normalisation",
            keep: |d, i| channel(d, i) == 3,
        },
    ];
    check(&cfg, 2, &picks, 1e-5);
}

/// EfficientNet-B0 (squeeze-excite, swish) under the `quick` decoder on one 64×64 frame.
#[test]
fn training_loss_gradient_of_efficientnet_b0_matches_finite_differences() {
    let mut cfg = Preset::Quick.config();
    cfg.train.crop = [64, 64];
    cfg.model.encoder = EncoderConfig::EfficientNet {
        variant: "b0".into(),
        pretrained: false,
    };
    let picks = [
        Pick {
            name: "encoder._conv_stem.weight",
            what: "stem, LiDAR input channel",
            keep: |d, i| channel(d, i) == 3,
        },
        Pick {
            name: "encoder._blocks.1._depthwise_conv.weight",
            what: "depthwise 3×3 before squeeze-excite",
            keep: all,
        },
        Pick {
            name: "encoder._blocks.1._se_reduce.weight",
            what: "squeeze-excite reduce (after the mean, before silu)",
            keep: all,
        },
        Pick {
            name: "encoder._blocks.1._se_reduce.bias",
            what: "squeeze-excite reduce bias",
            keep: all,
        },
        Pick {
            name: "encoder._blocks.1._se_expand.weight",
            what: "squeeze-excite expand (before sigmoid)",
            keep: all,
        },
        Pick {
            name: "encoder._blocks.1._se_expand.bias",
            what: "squeeze-excite expand bias",
            keep: all,
        },
    ];
    check(&cfg, 1, &picks, 2e-3);
}

/// The `quick` model with the gated LiDAR range head (`RangeOutput::LidarGate`): the gate
/// logit's row of the head, the range row, and the LiDAR input, which now also enters the
/// range directly.
#[test]
fn training_loss_gradient_of_the_lidar_gated_head_matches_finite_differences() {
    let mut cfg = Preset::Quick.config();
    cfg.train.crop = [64, 64];
    cfg.model.range_output = RangeOutput::LidarGate;
    let picks = [
        Pick {
            name: "decoder.head_out.weight",
            what: "gate row",
            keep: |d, i| out_channel(d, i) == 3,
        },
        Pick {
            name: "decoder.head_out.bias",
            what: "gate bias",
            keep: |_, i| i == 3,
        },
        Pick {
            name: "decoder.head_out.weight",
            what: "range row",
            keep: |d, i| out_channel(d, i) == 2,
        },
        Pick {
            name: "input",
            what: "a LiDAR pixel: normalisation and the gated return",
            keep: |d, i| channel(d, i) == 3,
        },
    ];
    check(&cfg, 2, &picks, 1e-5);
}

/// The `quick` model with the reference-plane heads (`RangeOutput::PlaneRatio`, ŷ = r_ref ·
/// exp(s), and `PlaneOffset`, ŷ = r_ref + s): the range row of the head and a LiDAR pixel.
#[test]
fn training_loss_gradient_of_the_reference_plane_heads_matches_finite_differences() {
    for head in [RangeOutput::PlaneRatio, RangeOutput::PlaneOffset] {
        let mut cfg = Preset::Quick.config();
        cfg.train.crop = [64, 64];
        cfg.model.range_output = head;
        cfg.model.reference_plane = Some(spf_net::reference::ReferencePlane {
            height_m: 0.6,
            max_range_m: 10.0,
        });
        let picks = [
            Pick {
                name: "decoder.head_out.weight",
                what: "range row",
                keep: |d, i| out_channel(d, i) == 2,
            },
            Pick {
                name: "decoder.head_out.bias",
                what: "range bias",
                keep: |_, i| i == 2,
            },
            Pick {
                name: "input",
                what: "a LiDAR pixel",
                keep: |d, i| channel(d, i) == 3,
            },
        ];
        check(&cfg, 2, &picks, 1e-5);
    }
}
