//! Forward values of the fused normalisation ops against the formulas written out here in f64
//! (PyTorch's `batch_norm(training=True)`: biased variance in the normalisation).

mod common;

use candle_core::{DType, Tensor};
use common::{flat, rand_t, rel_err};
use spf_kernels::{Activation, batch_norm_act, bias_act, channel_affine_act};

fn relu6(v: f64) -> f64 {
    v.clamp(0.0, 6.0)
}

#[test]
fn batch_norm_act_matches_the_formula_and_reports_statistics() {
    let (n, c, hw) = (3, 4, 10);
    let x = (rand_t(&[n, c, 2, 5], 11) * 3.0).unwrap();
    let gamma = rand_t(&[c], 12);
    let beta = rand_t(&[c], 13);
    let eps = 1e-3;
    for dtype in [DType::F64, DType::F32] {
        let cast = |t: &Tensor| t.to_dtype(dtype).unwrap();
        let (y, stats) = batch_norm_act(
            &cast(&x),
            &cast(&gamma),
            &cast(&beta),
            eps,
            Activation::Relu6,
        )
        .unwrap();
        assert_eq!(y.dtype(), dtype);
        let (xv, g, b) = (flat(&x), flat(&gamma), flat(&beta));
        let mut expected = vec![0.0; xv.len()];
        for ch in 0..c {
            let vals: Vec<f64> = (0..n)
                .flat_map(|i| xv[(i * c + ch) * hw..(i * c + ch + 1) * hw].to_vec())
                .collect();
            let mean = vals.iter().sum::<f64>() / vals.len() as f64;
            let var = vals.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / vals.len() as f64;
            assert!((stats.mean[ch] - mean).abs() < 1e-5, "mean {ch}");
            assert!((stats.var[ch] - var).abs() < 1e-4, "var {ch}");
            for i in 0..n {
                for k in 0..hw {
                    let j = (i * c + ch) * hw + k;
                    expected[j] = relu6(g[ch] * (xv[j] - mean) / (var + eps).sqrt() + b[ch]);
                }
            }
        }
        assert_eq!(stats.count, n * hw);
        let tol = if dtype == DType::F64 { 1e-12 } else { 1e-5 };
        assert!(rel_err(&flat(&y), &expected) < tol, "{dtype:?}");
    }
}

#[test]
fn affine_and_bias_act_match_the_formula() {
    let x = rand_t(&[2, 3, 2, 2], 21);
    let scale = rand_t(&[3], 22);
    let shift = rand_t(&[3], 23);
    let y = flat(&channel_affine_act(&x, &scale, &shift, Activation::LeakyRelu(0.1)).unwrap());
    let yb = flat(&bias_act(&x, &shift, Activation::Silu).unwrap());
    let (xv, s, b) = (flat(&x), flat(&scale), flat(&shift));
    for (j, v) in xv.iter().enumerate() {
        let ch = (j / 4) % 3;
        let z = s[ch] * v + b[ch];
        let want = if z >= 0.0 { z } else { f64::from(0.1f32) * z }; // the slope is an f32
        assert!((y[j] - want).abs() < 1e-12);
        let z = v + b[ch];
        assert!((yb[j] - z / (1.0 + (-z).exp())).abs() < 1e-12);
    }
}

#[test]
fn bad_shapes_are_typed_errors() {
    let x = rand_t(&[2, 3, 2, 2], 1);
    let wrong = rand_t(&[4], 2);
    let ok = rand_t(&[3], 3);
    let e = batch_norm_act(&x, &wrong, &ok, 1e-3, Activation::None).unwrap_err();
    assert!(e.to_string().contains("gamma"), "{e}");
    let e = channel_affine_act(&x, &ok, &wrong, Activation::None).unwrap_err();
    assert!(e.to_string().contains("shift"), "{e}");
    // One value per channel cannot be normalised.
    let one = rand_t(&[1, 3, 1, 1], 4);
    assert!(batch_norm_act(&one, &ok, &ok, 1e-3, Activation::None).is_err());
    let f32x = x.to_dtype(DType::F32).unwrap();
    assert!(channel_affine_act(&f32x, &ok, &ok, Activation::None).is_err());
}
