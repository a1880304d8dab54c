//! Finite-difference gradient checks in f64 of every op's backward: the analytic gradient (the
//! kernels' backward passes through candle's autograd) against central differences
//! (L(x+ε) − L(x−ε)) / 2ε of the loss L = Σ y·r with a fixed random r. L is a polynomial of
//! degree ≤ 2 in each perturbed value for the linear ops, so central differences are exact up to
//! rounding; max pooling is piecewise linear and the random data keeps ties away.

mod common;

use candle_core::{Tensor, Var};
use common::{flat, rand_t, rel_err};
use spf_kernels::{Conv2dSpec, avg_pool2d, conv2d, max_pool2d, resize_bilinear, resize_nearest};

const EPS: f64 = 1e-6;

/// Check the gradients of `f(inputs)` with respect to every input.
fn check(name: &str, inputs: &[Tensor], f: impl Fn(&[Tensor]) -> Tensor) {
    let vars: Vec<Var> = inputs
        .iter()
        .map(|t| Var::from_tensor(t).unwrap())
        .collect();
    let ts: Vec<Tensor> = vars.iter().map(|v| v.as_tensor().clone()).collect();
    let y = f(&ts);
    let r = rand_t(y.dims(), 999);
    let loss = |ts: &[Tensor]| -> f64 {
        (f(ts) * &r)
            .unwrap()
            .sum_all()
            .unwrap()
            .to_scalar::<f64>()
            .unwrap()
    };
    let grads = (y * &r).unwrap().sum_all().unwrap().backward().unwrap();
    for (i, v) in vars.iter().enumerate() {
        let analytic = flat(grads.get(v.as_tensor()).expect("gradient present"));
        let base = flat(&ts[i]);
        let mut numeric = vec![0.0; base.len()];
        for j in 0..base.len() {
            let mut moved = ts.to_vec();
            let mut p = base.clone();
            p[j] += EPS;
            moved[i] = Tensor::from_vec(p.clone(), ts[i].dims(), ts[i].device()).unwrap();
            let lp = loss(&moved);
            p[j] -= 2.0 * EPS;
            moved[i] = Tensor::from_vec(p, ts[i].dims(), ts[i].device()).unwrap();
            let lm = loss(&moved);
            numeric[j] = (lp - lm) / (2.0 * EPS);
        }
        let e = rel_err(&analytic, &numeric);
        // Rounding of the differences: ~1e-16·|L|/ε ≈ 1e-9 relative for |L| ~ 10.
        assert!(e < 1e-6, "{name}: input {i}: relative error {e}");
    }
}

fn conv_case(name: &str, x: &[usize], w: &[usize], spec: Conv2dSpec) {
    check(name, &[rand_t(x, 1), rand_t(w, 2)], |t| {
        conv2d(&t[0], &t[1], &spec).unwrap()
    });
}

#[test]
fn conv_dense_asymmetric_padding() {
    let spec = Conv2dSpec {
        padding: [1, 2, 0, 1],
        ..Default::default()
    };
    conv_case("dense asym", &[2, 3, 5, 6], &[4, 3, 3, 3], spec);
}

#[test]
fn conv_stride2_with_uncovered_rows() {
    // H = 8, k = 3, pad 0, stride 2: rows 7 is never read → zero gradient there.
    let spec = Conv2dSpec {
        stride: [2, 2],
        ..Default::default()
    };
    conv_case("stride 2", &[1, 2, 8, 9], &[5, 2, 3, 3], spec);
}

#[test]
fn conv_dilation_and_rect_stride() {
    let spec = Conv2dSpec {
        stride: [1, 2],
        dilation: [2, 1],
        padding: [2, 1, 1, 1],
        ..Default::default()
    };
    conv_case("dilation", &[1, 3, 7, 8], &[2, 3, 3, 2], spec);
}

#[test]
fn conv_groups() {
    let spec = Conv2dSpec {
        padding: [1; 4],
        groups: 3,
        ..Default::default()
    };
    conv_case("groups", &[1, 6, 5, 5], &[9, 2, 3, 3], spec);
}

#[test]
fn depthwise_3x3_and_5x5_stride2_same() {
    let spec = Conv2dSpec {
        padding: [1; 4],
        groups: 5,
        ..Default::default()
    };
    conv_case("dw3", &[2, 5, 6, 7], &[5, 1, 3, 3], spec);
    // TF SAME for 5×5 stride 2 on 8×9: out 4×5, padding rows (1, 2), cols (2, 2).
    let spec = Conv2dSpec {
        stride: [2, 2],
        padding: [1, 2, 2, 2],
        groups: 4,
        ..Default::default()
    };
    conv_case("dw5 s2", &[1, 4, 8, 9], &[4, 1, 5, 5], spec);
}

#[test]
fn resize_nearest_and_bilinear() {
    let x = rand_t(&[1, 2, 4, 5], 3);
    check("nearest up", std::slice::from_ref(&x), |t| {
        resize_nearest(&t[0], 7, 11).unwrap()
    });
    // Exactly ×2: the gather path of the backward.
    check("nearest x2", std::slice::from_ref(&x), |t| {
        resize_nearest(&t[0], 8, 10).unwrap()
    });
    check("nearest down", std::slice::from_ref(&x), |t| {
        resize_nearest(&t[0], 3, 2).unwrap()
    });
    for ac in [false, true] {
        check("bilinear up", std::slice::from_ref(&x), |t| {
            resize_bilinear(&t[0], 7, 9, ac).unwrap()
        });
        check("bilinear down", std::slice::from_ref(&x), |t| {
            resize_bilinear(&t[0], 3, 2, ac).unwrap()
        });
    }
}

#[test]
fn pooling() {
    let x = rand_t(&[2, 2, 7, 8], 4);
    check("max 2", std::slice::from_ref(&x), |t| {
        max_pool2d(&t[0], [2, 2], [2, 2], [0, 0]).unwrap()
    });
    check("max 3 s2 p1", std::slice::from_ref(&x), |t| {
        max_pool2d(&t[0], [3, 3], [2, 2], [1, 1]).unwrap()
    });
    check("avg 2", std::slice::from_ref(&x), |t| {
        avg_pool2d(&t[0], [2, 2], [2, 2], [0, 0]).unwrap()
    });
    check("avg 3 s1 p1", &[x], |t| {
        avg_pool2d(&t[0], [3, 3], [1, 1], [1, 1]).unwrap()
    });
}

const ACTIVATIONS: [spf_kernels::Activation; 5] = [
    spf_kernels::Activation::None,
    spf_kernels::Activation::Relu,
    spf_kernels::Activation::Relu6,
    spf_kernels::Activation::LeakyRelu(0.01),
    spf_kernels::Activation::Silu,
];

#[test]
fn batch_norm_act_gradients() {
    // γ around 2 and β around 1 put some pre-activations above 6 (ReLU6's upper kink) and
    // many below 0.
    for act in ACTIVATIONS {
        let gamma = (rand_t(&[3], 5) + 2.0).unwrap();
        let beta = rand_t(&[3], 6);
        check(
            &format!("batch_norm_act {act:?}"),
            &[rand_t(&[2, 3, 4, 5], 4), gamma, beta],
            |t| {
                spf_kernels::batch_norm_act(&t[0], &t[1], &t[2], 1e-3, act)
                    .unwrap()
                    .0
            },
        );
    }
}

#[test]
fn channel_affine_act_gradients() {
    for act in ACTIVATIONS {
        check(
            &format!("channel_affine_act {act:?}"),
            &[rand_t(&[2, 3, 3, 4], 7), rand_t(&[3], 8), rand_t(&[3], 9)],
            |t| spf_kernels::channel_affine_act(&t[0], &t[1], &t[2], act).unwrap(),
        );
    }
}

#[test]
fn conv2d_bias_act_train_gradients() {
    // The bias around 5.5 for ReLU6 puts some pre-activations above its upper kink at 6.
    for act in ACTIVATIONS {
        let shift = if act == spf_kernels::Activation::Relu6 {
            5.5
        } else {
            0.0
        };
        let spec = Conv2dSpec {
            stride: [2, 1],
            padding: [1, 0, 1, 1],
            ..Default::default()
        };
        check(
            &format!("conv2d_bias_act_train {act:?}"),
            &[
                rand_t(&[2, 3, 5, 6], 11),
                rand_t(&[4, 3, 3, 3], 12),
                (rand_t(&[4], 13) + shift).unwrap(),
            ],
            |t| spf_kernels::conv2d_bias_act_train(&t[0], &t[1], &t[2], act, &spec).unwrap(),
        );
    }
}

#[test]
fn upsample_nearest_cat_gradients() {
    for (sa, sb) in [([1, 2, 3, 4], [1, 3, 6, 8]), ([2, 2, 3, 3], [2, 1, 5, 7])] {
        check(
            &format!("upsample_nearest_cat {sa:?} {sb:?}"),
            &[rand_t(&sa, 21), rand_t(&sb, 22)],
            |t| spf_kernels::upsample_nearest_cat(&t[0], &t[1]).unwrap(),
        );
    }
}
