//! Parity with scikit-learn's `GaussianProcessRegressor` (fixtures from
//! `tests/fixtures/make_sklearn_gp.py`, scikit-learn 1.9.1 / numpy 2.4.6).

use std::path::{Path, PathBuf};

use spf_gp::csv_tool::{gp_csv, read_xy_csv, read_xyz_csv};
use spf_gp::likelihood::log_marginal_likelihood;
use spf_gp::{GpConfig, GpError, Result};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/sklearn_gp")
        .join(name)
}

/// Rows of a numeric CSV with a header.
fn read_table(path: &Path) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(path).expect("fixture readable");
    text.lines()
        .skip(1)
        .filter(|l| !l.trim().is_empty())
        .map(|l| l.split(',').map(str::to_owned).collect())
        .collect()
}

/// (case, L, S, N) as in `make_sklearn_gp.py`'s `CASES`.
fn cases() -> Vec<(String, f64, f64, f64)> {
    read_table(&fixture("lml.csv"))
        .into_iter()
        .map(|r| {
            let f = |i: usize| r[i].parse::<f64>().expect("number");
            (r[0].clone(), f(1), f(2), f(3))
        })
        .collect()
}

#[test]
fn csv_tool_matches_sklearn_mean_and_std() -> Result<()> {
    let dir = tempfile::tempdir().map_err(|source| GpError::Io {
        path: "tempdir".into(),
        source,
    })?;
    let all = cases();
    assert_eq!(all.len(), 3);
    for (case, l, s, n) in all {
        let out = dir.path().join(format!("{case}_pred.csv"));
        let report = gp_csv(
            &fixture(&format!("{case}_train.csv")),
            &fixture(&format!("{case}_query.csv")),
            l,
            s,
            n,
            &out,
        )?;
        let ours = read_table(&out);
        let theirs = read_table(&fixture(&format!("{case}_sklearn.csv")));
        assert_eq!(ours.len(), theirs.len());
        assert_eq!(report.query_points, theirs.len());
        let mut worst = 0.0f64;
        for (a, b) in ours.iter().zip(&theirs) {
            for col in 0..4 {
                let x: f64 = a[col].parse().expect("ours numeric");
                let y: f64 = b[col].parse().expect("sklearn numeric");
                worst = worst.max((x - y).abs());
            }
        }
        eprintln!("{case}: max |ours − sklearn| = {worst:e}");
        assert!(worst <= 1e-6, "{case}: max |ours − sklearn| = {worst:e}");
    }
    Ok(())
}

#[test]
fn log_marginal_likelihood_matches_sklearn() -> Result<()> {
    for row in read_table(&fixture("lml.csv")) {
        let f = |i: usize| row[i].parse::<f64>().expect("number");
        let case = &row[0];
        let cfg = GpConfig {
            length_scale_m: f(1),
            signal_variance_m2: f(2),
            noise_variance_m2: f(3),
            ..GpConfig::default()
        };
        let xyz = read_xyz_csv(&fixture(&format!("{case}_train.csv")))?;
        let xy: Vec<[f64; 2]> = xyz.iter().map(|p| [p[0], p[1]]).collect();
        let z: Vec<f64> = xyz.iter().map(|p| p[2]).collect();
        let lml = log_marginal_likelihood(&xy, &z, &cfg)?;
        assert!(
            (lml.value - f(4)).abs() <= 1e-6 * f(4).abs().max(1.0),
            "{case}: {} vs {}",
            lml.value,
            f(4)
        );
        for k in 0..3 {
            let want = f(5 + k);
            assert!(
                (lml.gradient_log[k] - want).abs() <= 1e-6 * want.abs().max(1.0),
                "{case} gradient {k}: {} vs {want}",
                lml.gradient_log[k]
            );
        }
    }
    Ok(())
}

#[test]
fn query_file_reads_back() -> Result<()> {
    let q = read_xy_csv(&fixture("smooth_query.csv"))?;
    assert_eq!(q.len(), 30); // n_query of case "smooth"
    Ok(())
}
