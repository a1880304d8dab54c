//! The kernels against PyTorch on the committed fixtures (tests/fixtures/*.safetensors, made by
//! scripts/make_fixtures.py and, for the fused training ops, scripts/make_train_fixtures.py:
//! PyTorch float64 outputs and gradients of Σ y·gy, stored as f32). The
//! geometry of each case is repeated here from the script. Every case runs in f32 (the SIMD
//! path) and f64 (the portable path).

mod common;

use candle_core::{DType, Tensor, Var};
use common::{fixture, flat, rel_err};
use spf_kernels::{
    Activation, Conv2dSpec, avg_pool2d, conv2d, conv2d_bias_act, conv2d_bias_act_train, max_pool2d,
    resize_bilinear, resize_nearest, upsample_nearest_cat,
};

/// f32 results: float32 accumulation of ≤ 300 products vs float64 PyTorch → 1e-5 relative.
/// f64 results vs the f32-rounded fixture: 1e-6.
fn tol(dt: DType) -> f64 {
    if dt == DType::F32 { 1e-5 } else { 1e-6 }
}

/// Output and input gradients of `f` against the fixture's `y` and `d<name>` tensors.
fn compare(
    case: &str,
    fx: &std::collections::HashMap<String, Tensor>,
    inputs: &[&str],
    f: impl Fn(&[Tensor]) -> Tensor,
) {
    for dt in [DType::F32, DType::F64] {
        let vars: Vec<Var> = inputs
            .iter()
            .map(|k| Var::from_tensor(&fx[&format!("{case}.{k}")].to_dtype(dt).unwrap()).unwrap())
            .collect();
        let ts: Vec<Tensor> = vars.iter().map(|v| v.as_tensor().clone()).collect();
        let y = f(&ts);
        let want = &fx[&format!("{case}.y")];
        assert_eq!(y.dims(), want.dims(), "{case}: output shape");
        let e = rel_err(&flat(&y), &flat(want));
        assert!(e < tol(dt), "{case} {dt:?}: output error {e}");
        let gy = fx[&format!("{case}.gy")].to_dtype(dt).unwrap();
        let grads = (y * gy).unwrap().sum_all().unwrap().backward().unwrap();
        for (k, v) in inputs.iter().zip(&vars) {
            let g = flat(grads.get(v.as_tensor()).unwrap());
            let e = rel_err(&g, &flat(&fx[&format!("{case}.d{k}")]));
            assert!(e < tol(dt), "{case} {dt:?}: d{k} error {e}");
        }
    }
}

#[test]
fn conv_matches_pytorch() {
    let fx = fixture("conv");
    // (case, stride, dilation, padding t b l r, groups) as in make_fixtures.py
    type Case = (&'static str, [usize; 2], [usize; 2], [usize; 4], usize);
    let cases: [Case; 10] = [
        ("asym_pad", [1, 1], [1, 1], [1, 2, 0, 1], 1),
        ("stride2", [2, 2], [1, 1], [1, 1, 1, 1], 1),
        ("dilation2", [1, 1], [2, 2], [2, 2, 2, 2], 1),
        ("groups2_stride21", [2, 1], [1, 1], [1, 1, 1, 1], 2),
        ("pointwise", [1, 1], [1, 1], [0, 0, 0, 0], 1),
        ("kernel5x3_odd", [1, 1], [1, 1], [2, 2, 1, 1], 1),
        ("wide_remainders", [1, 1], [1, 1], [1, 1, 1, 1], 1),
        ("dw3_same", [1, 1], [1, 1], [1, 1, 1, 1], 8),
        ("dw5_s2_same", [2, 2], [1, 1], [1, 2, 1, 2], 8),
        ("dw3_s2_same", [2, 2], [1, 1], [1, 1, 0, 1], 6),
    ];
    for (case, stride, dilation, padding, groups) in cases {
        let spec = Conv2dSpec {
            stride,
            dilation,
            padding,
            groups,
        };
        compare(case, &fx, &["x", "w"], |t| {
            conv2d(&t[0], &t[1], &spec).unwrap()
        });
    }
}

#[test]
fn fused_conv_bias_act_matches_pytorch() {
    let fx = fixture("fused");
    for (case, act) in [
        ("relu", Activation::Relu),
        ("relu6", Activation::Relu6),
        ("leaky0.1", Activation::LeakyRelu(0.1)),
        ("silu", Activation::Silu),
        ("none", Activation::None),
    ] {
        for dt in [DType::F32, DType::F64] {
            let g = |k: &str| fx[&format!("{case}.{k}")].to_dtype(dt).unwrap();
            let y = conv2d_bias_act(&g("x"), &g("w"), Some(&g("b")), act, &Conv2dSpec::padded(1))
                .unwrap();
            let e = rel_err(&flat(&y), &flat(&g("y")));
            assert!(e < tol(dt), "{case} {dt:?}: {e}");
        }
    }
}

#[test]
fn resize_matches_pytorch() {
    let fx = fixture("resize");
    // (case, bilinear?, align_corners, size) as in make_fixtures.py
    for (case, bilinear, ac, [h, w]) in [
        ("nearest_x2", false, false, [10, 14]),
        ("nearest_any", false, false, [8, 9]),
        ("nearest_down", false, false, [3, 4]),
        ("bilinear_up", true, false, [8, 11]),
        ("bilinear_up_ac", true, true, [8, 11]),
        ("bilinear_down", true, false, [3, 4]),
        ("bilinear_down_ac", true, true, [3, 4]),
    ] {
        compare(case, &fx, &["x"], |t| {
            if bilinear {
                resize_bilinear(&t[0], h, w, ac).unwrap()
            } else {
                resize_nearest(&t[0], h, w).unwrap()
            }
        });
    }
}

#[test]
fn pooling_matches_pytorch() {
    let fx = fixture("pool");
    for (case, max, k, s, p) in [
        ("max2", true, 2, 2, 0),
        ("max3_s2_p1", true, 3, 2, 1),
        ("avg2", false, 2, 2, 0),
        ("avg3_s1_p1", false, 3, 1, 1),
    ] {
        compare(case, &fx, &["x"], |t| {
            if max {
                max_pool2d(&t[0], [k, k], [s, s], [p, p]).unwrap()
            } else {
                avg_pool2d(&t[0], [k, k], [s, s], [p, p]).unwrap()
            }
        });
    }
}

#[test]
fn fused_training_ops_match_pytorch() {
    let fx = fixture("train");
    for (case, act) in [
        ("cba_relu", Activation::Relu),
        ("cba_relu6", Activation::Relu6),
        ("cba_leaky0.1", Activation::LeakyRelu(0.1)),
        ("cba_silu", Activation::Silu),
        ("cba_none", Activation::None),
    ] {
        compare(case, &fx, &["x", "w", "b"], |t| {
            conv2d_bias_act_train(&t[0], &t[1], &t[2], act, &Conv2dSpec::padded(1)).unwrap()
        });
    }
    for case in ["upcat_x2", "upcat_any"] {
        compare(case, &fx, &["a", "s"], |t| {
            upsample_nearest_cat(&t[0], &t[1]).unwrap()
        });
    }
}
