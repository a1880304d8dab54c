//! `spf gp` end to end against scikit-learn: the fixture `smooth_*` in
//! spf-gp/tests/fixtures/sklearn_gp was made by `make_sklearn_gp.py` with
//! `ConstantKernel(0.8) * RBF(0.5) + WhiteKernel(0.001)`, `optimizer=None` (hyper-parameters from
//! that folder's lml.csv, row `smooth`).

use std::path::Path;
use std::process::Command;

fn read_csv(p: &Path) -> Vec<Vec<f64>> {
    std::fs::read_to_string(p)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect()
}

#[test]
fn matches_scikit_learn_to_1e6() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../spf-gp/tests/fixtures/sklearn_gp");
    let out_dir = tempfile::tempdir().unwrap();
    let out = out_dir.path().join("pred.csv");
    let status = Command::new(env!("CARGO_BIN_EXE_spf"))
        .args(["gp", "--train"])
        .arg(dir.join("smooth_train.csv"))
        .arg("--query")
        .arg(dir.join("smooth_query.csv"))
        .args([
            "--length-scale",
            "0.5",
            "--signal-var",
            "0.8",
            "--noise",
            "0.001",
            "--out",
        ])
        .arg(&out)
        .status()
        .unwrap();
    assert!(status.success());
    let got = read_csv(&out);
    let want = read_csv(&dir.join("smooth_sklearn.csv"));
    assert_eq!(got.len(), want.len());
    for (g, w) in got.iter().zip(&want) {
        for k in 0..4 {
            assert!((g[k] - w[k]).abs() <= 1e-6, "{g:?} vs {w:?}");
        }
    }
}

#[test]
fn bad_csv_is_an_error_naming_the_file() {
    let d = tempfile::tempdir().unwrap();
    let train = d.path().join("train.csv");
    std::fs::write(&train, "x,y,z\n0,0,1\n1,nope,2\n").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_spf"))
        .args(["gp", "--train"])
        .arg(&train)
        .arg("--query")
        .arg(&train)
        .args([
            "--length-scale",
            "0.5",
            "--signal-var",
            "0.8",
            "--noise",
            "0.001",
            "--out",
        ])
        .arg(d.path().join("o.csv"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("train.csv"));
}
