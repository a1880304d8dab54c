//! `conv2d_bias_act_train` against the unfused training path it replaces (`conv2d`, then
//! `bias_act`): the same output and the same three gradients, in f32 on shapes with stride,
//! groups and channel counts off the SIMD widths; gradients only for tracked operands; typed
//! errors for a bad bias.

mod common;

use candle_core::{DType, Tensor, Var};
use common::{flat, rand_t, rel_err};
use spf_kernels::{Activation, Conv2dSpec, bias_act, conv2d, conv2d_bias_act_train};

const ACTIVATIONS: [Activation; 6] = [
    Activation::None,
    Activation::Relu,
    Activation::Relu6,
    Activation::LeakyRelu(0.1),
    // Neither gives act' from the output: the unfused path, the same values exactly.
    Activation::LeakyRelu(-0.2),
    Activation::Silu,
];

fn f32_t(shape: &[usize], seed: u64, scale: f64, shift: f64) -> Tensor {
    ((rand_t(shape, seed) * scale).unwrap() + shift)
        .unwrap()
        .to_dtype(DType::F32)
        .unwrap()
}

/// (y, dx, dw, db) of `f(x, w, b)` under the loss Σ y·r.
fn run(
    x: &Tensor,
    w: &Tensor,
    b: &Tensor,
    r: &Tensor,
    f: impl Fn(&Tensor, &Tensor, &Tensor) -> Tensor,
) -> [Vec<f64>; 4] {
    let (xv, wv, bv) = (
        Var::from_tensor(x).unwrap(),
        Var::from_tensor(w).unwrap(),
        Var::from_tensor(b).unwrap(),
    );
    let y = f(xv.as_tensor(), wv.as_tensor(), bv.as_tensor());
    let g = (&y * r).unwrap().sum_all().unwrap().backward().unwrap();
    let grad = |v: &Var| flat(g.get(v.as_tensor()).expect("gradient present"));
    [flat(&y), grad(&xv), grad(&wv), grad(&bv)]
}

#[test]
fn fused_training_conv_equals_conv_then_bias_act() {
    let cases = [
        // (x, w, spec)
        ([2, 5, 13, 19], [7, 5, 3, 3], Conv2dSpec::padded(1)),
        (
            [1, 6, 12, 17],
            [9, 2, 3, 3],
            Conv2dSpec {
                stride: [2, 2],
                padding: [0, 1, 1, 1],
                groups: 3,
                ..Default::default()
            },
        ),
        ([3, 16, 9, 33], [18, 16, 1, 1], Conv2dSpec::default()),
    ];
    for (k, (xs, ws, spec)) in cases.into_iter().enumerate() {
        for act in ACTIVATIONS {
            let seed = 10 * k as u64;
            // A bias around 3 spreads the pre-activations over both of ReLU6's kinks.
            let (x, w, b) = (
                f32_t(&xs, seed, 1.0, 0.0),
                f32_t(&ws, seed + 1, 1.0, 0.0),
                f32_t(&[ws[0]], seed + 2, 3.0, 1.0),
            );
            let y_dims = conv2d(&x, &w, &spec).unwrap().dims().to_vec();
            let r = f32_t(&y_dims, seed + 3, 1.0, 0.0);
            let fused = run(&x, &w, &b, &r, |x, w, b| {
                conv2d_bias_act_train(x, w, b, act, &spec).unwrap()
            });
            let unfused = run(&x, &w, &b, &r, |x, w, b| {
                bias_act(&conv2d(x, w, &spec).unwrap(), b, act).unwrap()
            });
            for (what, (a, e)) in ["y", "dx", "dw", "db"]
                .iter()
                .zip(fused.iter().zip(&unfused))
            {
                let err = rel_err(a, e);
                // f32: the fused epilogue adds the bias to the accumulator where the unfused
                // path adds it to the stored output (one rounding, ~6e-8 relative), and a
                // pre-activation within that rounding of a kink may take the other slope.
                assert!(err < 1e-5, "case {k} {act:?}: {what} differs by {err}");
            }
        }
    }
}

#[test]
fn only_tracked_operands_get_gradients() {
    let (x, w) = (
        rand_t(&[1, 2, 5, 5], 1),
        Var::from_tensor(&rand_t(&[3, 2, 3, 3], 2)).unwrap(),
    );
    let b = rand_t(&[3], 3);
    let y = conv2d_bias_act_train(
        &x,
        w.as_tensor(),
        &b,
        Activation::Relu,
        &Conv2dSpec::padded(1),
    )
    .unwrap();
    let g = y.sum_all().unwrap().backward().unwrap();
    assert!(g.get(w.as_tensor()).is_some());
    assert!(g.get(&x).is_none() && g.get(&b).is_none());
}

#[test]
fn a_bias_of_the_wrong_length_or_dtype_is_a_typed_error() {
    let (x, w) = (rand_t(&[1, 2, 5, 5], 1), rand_t(&[3, 2, 3, 3], 2));
    let spec = Conv2dSpec::padded(1);
    let e = conv2d_bias_act_train(&x, &w, &rand_t(&[4], 3), Activation::Relu, &spec).unwrap_err();
    assert!(e.to_string().contains("bias"), "{e}");
    let b32 = rand_t(&[3], 3).to_dtype(DType::F32).unwrap();
    assert!(conv2d_bias_act_train(&x, &w, &b32, Activation::Relu, &spec).is_err());
}
