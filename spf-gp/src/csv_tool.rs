//! CSV entry points behind `spf gp`: one exact, untiled GP on points read from files.
//!
//! Train file: columns `x,y,z` (metres); query file: columns `x,y`. A header row naming the
//! columns (any order, extra columns ignored, case-insensitive) is optional: when the first
//! non-empty line is all numbers, columns are taken positionally. Output: `x,y,mean,std`, with
//! `std = sqrt(v*)` including the noise term — the same numbers as scikit-learn's
//! `GaussianProcessRegressor(kernel=ConstantKernel(S) * RBF(L) + WhiteKernel(N),
//! optimizer=None, normalize_y=False)` fitted to `z − mean(z)` with `predict(return_std=True)`
//! and the mean added back (its default `alpha = 1e-10` is [`GpConfig::jitter_m2`]).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::config::GpConfig;
use crate::error::{GpError, Result};
use crate::exact::{ExactGp, Prediction};

/// What [`gp_csv`] did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CsvGpReport {
    /// Training rows read.
    pub train_points: usize,
    /// Query rows read and written.
    pub query_points: usize,
    /// Mean of the training heights (subtracted before fitting), metres.
    pub mean_z_m: f64,
}

/// Read `train` (x, y, z), fit one exact GP with `length_scale_m`, `signal_variance_m2` and
/// `noise_variance_m2`, predict at `query` (x, y) and write `out` (`x,y,mean,std`).
///
/// No jitter escalation happens (as in scikit-learn): a covariance that is not positive definite
/// with `noise + 1e-10` is an error.
///
/// # Errors
/// [`GpError::Io`], [`GpError::CsvMissingColumn`], [`GpError::CsvBadField`] naming file and
/// line, [`GpError::InvalidParameter`], [`GpError::TooFewPoints`] for an empty training file,
/// [`GpError::NotPositiveDefinite`].
pub fn gp_csv(
    train: &Path,
    query: &Path,
    length_scale_m: f64,
    signal_variance_m2: f64,
    noise_variance_m2: f64,
    out: &Path,
) -> Result<CsvGpReport> {
    let cfg = GpConfig {
        length_scale_m,
        signal_variance_m2,
        noise_variance_m2,
        jitter_m2: 1e-10,
        max_jitter_m2: 1e-10,
    };
    cfg.validate()?;
    let xyz = read_xyz_csv(train)?;
    let xy_q = read_xy_csv(query)?;
    let xy: Vec<[f64; 2]> = xyz.iter().map(|p| [p[0], p[1]]).collect();
    let z: Vec<f64> = xyz.iter().map(|p| p[2]).collect();
    let gp = ExactGp::fit(&xy, &z, &cfg)?;
    let pred = gp.predict(&xy_q)?;
    write_prediction_csv(out, &xy_q, &pred)?;
    Ok(CsvGpReport {
        train_points: xyz.len(),
        query_points: xy_q.len(),
        mean_z_m: gp.mean_m(),
    })
}

/// Read points with columns `x,y,z`.
///
/// # Errors
/// As [`gp_csv`] for one file.
pub fn read_xyz_csv(path: &Path) -> Result<Vec<[f64; 3]>> {
    let rows = read_columns(path, &["x", "y", "z"])?;
    Ok(rows.into_iter().map(|r| [r[0], r[1], r[2]]).collect())
}

/// Read points with columns `x,y`.
///
/// # Errors
/// As [`gp_csv`] for one file.
pub fn read_xy_csv(path: &Path) -> Result<Vec<[f64; 2]>> {
    let rows = read_columns(path, &["x", "y"])?;
    Ok(rows.into_iter().map(|r| [r[0], r[1]]).collect())
}

/// Write `x,y,mean,std` (std = sqrt of the predictive variance, noise included), numbers in
/// shortest round-trip form.
///
/// # Errors
/// [`GpError::LengthMismatch`] if `xy` and `pred` differ in length, [`GpError::Io`].
pub fn write_prediction_csv(path: &Path, xy: &[[f64; 2]], pred: &Prediction) -> Result<()> {
    if xy.len() != pred.mean_m.len() {
        return Err(GpError::LengthMismatch {
            inputs: xy.len(),
            targets: pred.mean_m.len(),
        });
    }
    let mut s = String::with_capacity(64 * (xy.len() + 1));
    s.push_str("x,y,mean,std\n");
    for (p, (m, v)) in xy.iter().zip(pred.mean_m.iter().zip(&pred.variance_m2)) {
        let _ = writeln!(s, "{},{},{},{}", p[0], p[1], m, v.sqrt());
    }
    std::fs::write(path, s).map_err(|source| GpError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Rows of the named columns, each a finite number.
fn read_columns(path: &Path, names: &[&'static str]) -> Result<Vec<Vec<f64>>> {
    let text = std::fs::read_to_string(path).map_err(|source| GpError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(|(_, l)| !l.is_empty());
    let Some((first_no, first)) = lines.next() else {
        return Ok(Vec::new());
    };
    let fields: Vec<&str> = first.split(',').map(str::trim).collect();
    let header = fields.iter().any(|f| f.parse::<f64>().is_err());
    let columns: Vec<usize> = if header {
        names
            .iter()
            .map(|&name| {
                fields
                    .iter()
                    .position(|f| f.eq_ignore_ascii_case(name))
                    .ok_or_else(|| GpError::CsvMissingColumn {
                        path: path.to_path_buf(),
                        column: name,
                        header: first.to_owned(),
                    })
            })
            .collect::<Result<_>>()?
    } else {
        (0..names.len()).collect()
    };
    let mut rows = Vec::new();
    if !header {
        rows.push(parse_row(path, first_no, first, &columns, names)?);
    }
    for (no, line) in lines {
        rows.push(parse_row(path, no, line, &columns, names)?);
    }
    Ok(rows)
}

fn parse_row(
    path: &Path,
    line_no: usize,
    line: &str,
    columns: &[usize],
    names: &[&'static str],
) -> Result<Vec<f64>> {
    let bad = |reason: String| GpError::CsvBadField {
        path: PathBuf::from(path),
        line: line_no,
        reason,
    };
    let fields: Vec<&str> = line.split(',').map(str::trim).collect();
    let need = columns.iter().max().map_or(0, |m| m + 1);
    if fields.len() < need {
        return Err(bad(format!(
            "expected at least {need} fields, found {}",
            fields.len()
        )));
    }
    columns
        .iter()
        .zip(names)
        .map(|(&c, name)| {
            let f = fields[c];
            let v: f64 = f
                .parse()
                .map_err(|_| bad(format!("column `{name}`: `{f}` is not a number")))?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(bad(format!("column `{name}`: `{f}` is not finite")))
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, text).expect("temp file");
        p
    }

    #[test]
    fn header_in_any_order_or_no_header() -> Result<()> {
        let dir = tempfile::tempdir().map_err(|source| GpError::Io {
            path: "tempdir".into(),
            source,
        })?;
        let a = write(dir.path(), "a.csv", "z, X ,y,extra\n3,1,2,9\n\n6,4,5,9\n");
        assert_eq!(read_xyz_csv(&a)?, vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]);
        let b = write(dir.path(), "b.csv", "1,2\n3,4\n");
        assert_eq!(read_xy_csv(&b)?, vec![[1.0, 2.0], [3.0, 4.0]]);
        Ok(())
    }

    #[test]
    fn bad_files_name_file_and_line() {
        let dir = tempfile::tempdir().expect("tempdir");
        let missing = write(dir.path(), "m.csv", "x,y\n1,2\n");
        match read_xyz_csv(&missing) {
            Err(GpError::CsvMissingColumn { path, column, .. }) => {
                assert_eq!(path, missing);
                assert_eq!(column, "z");
            }
            other => panic!("{other:?}"),
        }
        let text = write(dir.path(), "t.csv", "x,y,z\n1,2,3\n1,abc,3\n");
        let e = read_xyz_csv(&text).expect_err("non-numeric");
        assert!(matches!(e, GpError::CsvBadField { line: 3, .. }), "{e}");
        assert!(
            e.to_string().contains("t.csv:3") && e.to_string().contains("abc"),
            "{e}"
        );
        let nan = write(dir.path(), "n.csv", "x,y,z\n1,2,NaN\n");
        assert!(matches!(
            read_xyz_csv(&nan),
            Err(GpError::CsvBadField { line: 2, .. })
        ));
        let short = write(dir.path(), "s.csv", "x,y,z\n1,2\n");
        assert!(matches!(
            read_xyz_csv(&short),
            Err(GpError::CsvBadField { line: 2, .. })
        ));
        assert!(matches!(
            read_xyz_csv(&dir.path().join("absent.csv")),
            Err(GpError::Io { .. })
        ));
    }
}
