//! Checks against fixtures computed by numpy/scipy (`tests/fixtures/make_fixtures.py`).

use serde_json::Value;
use spf_map::LearnedTraversability;
use spf_map::plugins::{MinFilterConfig, min_filter, smooth};

fn json(name: &str) -> Value {
    let p = format!("{}/tests/fixtures/{name}", env!("CARGO_MANIFEST_DIR"));
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

fn floats(v: &Value) -> Vec<f32> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().map_or(f32::NAN, |f| f as f32))
        .collect()
}

#[test]
fn learned_traversability_matches_scipy_correlation_on_an_x_major_map() {
    // Weights in the reference layout; expected output from scipy.signal.correlate2d on the
    // reference's x-major array [ix][iy]. Our grids are row-major with row = y, col = x.
    let model = LearnedTraversability::from_file(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/trav_weights.safetensors"
    ))
    .unwrap();
    let f = json("learned_traversability.json");
    let (nx, ny) = (
        f["nx"].as_u64().unwrap() as usize,
        f["ny"].as_u64().unwrap() as usize,
    );
    let hx = floats(&f["heights_x_major"]);
    let expected = floats(&f["expected_interior_x_major"]);
    let (rows, cols) = (ny, nx);
    let mut h = vec![0.0f32; rows * cols];
    for ix in 0..nx {
        for iy in 0..ny {
            h[iy * cols + ix] = hx[ix * ny + iy];
        }
    }
    let out = model.evaluate(&h, rows, cols, 3).unwrap();
    let (ex, ey) = (nx - 6, ny - 6);
    let mut worst = 0.0f32;
    for ix in 0..ex {
        for iy in 0..ey {
            let got = out[(iy + 3) * cols + ix + 3];
            let want = expected[ix * ey + iy];
            worst = worst.max((got - want).abs() / want.max(1e-6));
        }
    }
    assert!(worst < 1e-4, "worst relative error {worst}");
}

#[test]
fn smooth_matches_scipy_uniform_filter_twice() {
    let f = json("smooth.json");
    let (rows, cols) = (
        f["rows"].as_u64().unwrap() as usize,
        f["cols"].as_u64().unwrap() as usize,
    );
    let h = floats(&f["heights"]);
    assert!(h.iter().any(|v| v.is_nan()));
    let mf = min_filter(&h, rows, cols, &MinFilterConfig::default()).unwrap();
    assert_eq!(mf, floats(&f["min_filter"]));
    let sm = smooth(&h, rows, cols).unwrap();
    for (a, b) in sm.iter().zip(floats(&f["smooth"])) {
        assert!((a - b).abs() < 1e-5, "{a} vs {b}");
    }
}
