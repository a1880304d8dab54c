//! PLY and PCD export of a point cloud (ASCII and binary little endian): x, y, z and every
//! channel as float32.

use std::io::Write;
use std::path::Path;

use spf_types::PointCloud;

use crate::error::{IoError, Result};

/// ASCII or binary.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Encoding {
    /// Human-readable text.
    Ascii,
    /// Binary little endian.
    Binary,
}

fn file_err(path: &Path) -> impl Fn(std::io::Error) -> IoError + '_ {
    move |source| IoError::File {
        path: path.to_owned(),
        source,
    }
}

fn check(cloud: &PointCloud) -> Result<()> {
    for (name, v) in &cloud.channels {
        if v.len() != cloud.len() {
            return Err(IoError::Config(format!(
                "channel {name} has {} values for {} points",
                v.len(),
                cloud.len()
            )));
        }
        if name.is_empty() || name.contains(char::is_whitespace) {
            return Err(IoError::Config(format!(
                "channel name `{name}` cannot be written to PLY/PCD"
            )));
        }
    }
    Ok(())
}

fn values(cloud: &PointCloud, i: usize) -> impl Iterator<Item = f32> + '_ {
    cloud.xyz[i]
        .iter()
        .copied()
        .chain(cloud.channels.iter().map(move |(_, v)| v[i]))
}

/// Write a PLY file (`vertex` elements with float properties x, y, z, channels…).
pub fn write_ply(path: &Path, cloud: &PointCloud, encoding: Encoding) -> Result<()> {
    check(cloud)?;
    let f = std::fs::File::create(path).map_err(file_err(path))?;
    let mut w = std::io::BufWriter::new(f);
    let fmt = match encoding {
        Encoding::Ascii => "ascii",
        Encoding::Binary => "binary_little_endian",
    };
    let mut header = format!(
        "ply\nformat {fmt} 1.0\ncomment frame {}\nelement vertex {}\n",
        cloud.frame_id,
        cloud.len()
    );
    for name in ["x", "y", "z"]
        .into_iter()
        .chain(cloud.channels.iter().map(|(n, _)| n.as_str()))
    {
        header.push_str(&format!("property float {name}\n"));
    }
    header.push_str("end_header\n");
    write_body(path, &mut w, header, cloud, encoding)
}

/// Write a PCD v0.7 file (fields x y z channels…, all `F 4`); organised clouds keep width/height.
pub fn write_pcd(path: &Path, cloud: &PointCloud, encoding: Encoding) -> Result<()> {
    check(cloud)?;
    let f = std::fs::File::create(path).map_err(file_err(path))?;
    let mut w = std::io::BufWriter::new(f);
    let names: Vec<&str> = ["x", "y", "z"]
        .into_iter()
        .chain(cloud.channels.iter().map(|(n, _)| n.as_str()))
        .collect();
    let k = names.len();
    let (width, height) = if cloud.width as usize * cloud.height as usize == cloud.len() {
        (cloud.width as usize, cloud.height as usize)
    } else {
        (cloud.len(), 1)
    };
    let header = format!(
        "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS {}\nSIZE {}\nTYPE {}\nCOUNT {}\nWIDTH {width}\nHEIGHT {height}\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {}\nDATA {}\n",
        names.join(" "),
        vec!["4"; k].join(" "),
        vec!["F"; k].join(" "),
        vec!["1"; k].join(" "),
        cloud.len(),
        match encoding {
            Encoding::Ascii => "ascii",
            Encoding::Binary => "binary",
        }
    );
    write_body(path, &mut w, header, cloud, encoding)
}

fn write_body(
    path: &Path,
    w: &mut impl Write,
    header: String,
    cloud: &PointCloud,
    encoding: Encoding,
) -> Result<()> {
    let err = file_err(path);
    w.write_all(header.as_bytes()).map_err(&err)?;
    for i in 0..cloud.len() {
        match encoding {
            Encoding::Ascii => {
                let line: Vec<String> = values(cloud, i)
                    .map(|v| {
                        if v.is_nan() {
                            "nan".into()
                        } else {
                            format!("{v}")
                        }
                    })
                    .collect();
                writeln!(w, "{}", line.join(" ")).map_err(&err)?;
            }
            Encoding::Binary => {
                for v in values(cloud, i) {
                    w.write_all(&v.to_le_bytes()).map_err(&err)?;
                }
            }
        }
    }
    w.flush().map_err(&err)
}

#[cfg(test)]
mod tests {
    use super::*;
    use spf_types::Stamp;

    fn cloud() -> PointCloud {
        let mut c = PointCloud::unorganised(
            Stamp(0),
            "odom",
            vec![[1.0, 2.0, 3.0], [0.5, f32::NAN, -1.0]],
        );
        c.channels.push(("class".into(), vec![1.0, 0.0]));
        c
    }

    #[test]
    fn ascii_files_hold_the_values() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.ply");
        write_ply(&p, &cloud(), Encoding::Ascii).unwrap();
        let text = std::fs::read_to_string(&p).unwrap();
        assert!(text.contains("element vertex 2\n"));
        assert!(text.contains("property float class\n"));
        assert!(text.ends_with("end_header\n1 2 3 1\n0.5 nan -1 0\n"));
        let p = dir.path().join("c.pcd");
        write_pcd(&p, &cloud(), Encoding::Ascii).unwrap();
        let text = std::fs::read_to_string(&p).unwrap();
        assert!(text.contains("FIELDS x y z class\n") && text.contains("POINTS 2\n"));
        assert!(text.ends_with("DATA ascii\n1 2 3 1\n0.5 nan -1 0\n"));
    }

    #[test]
    fn binary_files_have_the_exact_size() {
        let dir = tempfile::tempdir().unwrap();
        for (name, f) in [
            (
                "c.ply",
                write_ply as fn(&Path, &PointCloud, Encoding) -> Result<()>,
            ),
            ("c.pcd", write_pcd),
        ] {
            let p = dir.path().join(name);
            f(&p, &cloud(), Encoding::Binary).unwrap();
            let bytes = std::fs::read(&p).unwrap();
            let header_end = bytes
                .windows(11)
                .position(|w| w == b"end_header\n")
                .map(|i| i + 11)
                .or_else(|| {
                    bytes
                        .windows(12)
                        .position(|w| w == b"DATA binary\n")
                        .map(|i| i + 12)
                })
                .unwrap();
            assert_eq!(bytes.len() - header_end, 2 * 4 * 4);
            assert_eq!(&bytes[header_end..header_end + 4], &1.0f32.to_le_bytes());
        }
    }
}
