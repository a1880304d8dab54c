//! PNG previews: the rendered frame, LiDAR points over the image, the true class mask and the
//! true range.

use std::path::{Path, PathBuf};

use spf_types::PointCloud;

use crate::error::{Result, SimError};
use crate::render::CameraFrame;
use crate::sim::Simulation;

fn save_rgb(path: &Path, w: u32, h: u32, data: Vec<u8>) -> Result<()> {
    let img = image::RgbImage::from_raw(w, h, data).ok_or_else(|| SimError::Image {
        path: path.to_owned(),
        message: format!("buffer does not match {w}×{h}×3"),
    })?;
    img.save(path).map_err(|e| SimError::Image {
        path: path.to_owned(),
        message: e.to_string(),
    })
}

/// A blue → cyan → yellow → red ramp for `v` in [0, 1].
fn ramp(v: f64) -> [u8; 3] {
    let v = v.clamp(0.0, 1.0);
    let (r, g, b) = if v < 0.33 {
        let t = v / 0.33;
        (0.0, t, 1.0)
    } else if v < 0.66 {
        let t = (v - 0.33) / 0.33;
        (t, 1.0, 1.0 - t)
    } else {
        let t = (v - 0.66) / 0.34;
        (1.0, 1.0 - t, 0.0)
    };
    [(255.0 * r) as u8, (255.0 * g) as u8, (255.0 * b) as u8]
}

/// Write `<prefix>_rgb.png`, `<prefix>_lidar.png` (points coloured by range, 0–10 m, over the
/// dimmed image), `<prefix>_class.png` (rigid red, support green, sky black) and
/// `<prefix>_range.png` (true range 0–10 m, sky black) into `dir`; returns the paths.
///
/// # Errors
/// [`SimError::Io`] when `dir` cannot be created, [`SimError::Image`] when encoding fails.
pub fn write_preview(
    sim: &Simulation,
    frame: &CameraFrame,
    cloud: &PointCloud,
    t_s: f64,
    dir: &Path,
    prefix: &str,
) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).map_err(|source| SimError::Io {
        path: dir.to_owned(),
        source,
    })?;
    let (w, h) = (frame.rgb.width, frame.rgb.height);
    let mut paths = Vec::new();
    let p = dir.join(format!("{prefix}_rgb.png"));
    save_rgb(&p, w, h, frame.rgb.data.clone())?;
    paths.push(p);

    let mut over: Vec<u8> = frame.rgb.data.iter().map(|&v| v / 2).collect();
    for (c, r, range) in sim.project_cloud(cloud, t_s, 0.05) {
        let col = ramp(range / 10.0);
        for (dc, dr) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
            let (cc, rr) = (c + dc, r + dr);
            if cc < w && rr < h {
                let i = ((rr * w + cc) * 3) as usize;
                over[i..i + 3].copy_from_slice(&col);
            }
        }
    }
    let p = dir.join(format!("{prefix}_lidar.png"));
    save_rgb(&p, w, h, over)?;
    paths.push(p);

    let class: Vec<u8> = frame
        .gt_class
        .data
        .iter()
        .flat_map(|&c| match c {
            0 => [220, 40, 40],
            1 => [40, 170, 60],
            _ => [0, 0, 0],
        })
        .collect();
    let p = dir.join(format!("{prefix}_class.png"));
    save_rgb(&p, w, h, class)?;
    paths.push(p);

    let range: Vec<u8> = frame
        .gt_range_m
        .data
        .iter()
        .flat_map(|&r| {
            if r.is_finite() {
                ramp(f64::from(r) / 10.0)
            } else {
                [0, 0, 0]
            }
        })
        .collect();
    let p = dir.join(format!("{prefix}_range.png"));
    save_rgb(&p, w, h, range)?;
    paths.push(p);
    Ok(paths)
}
