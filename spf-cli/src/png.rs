//! PNG renderings of scalar images with a colour map and a colour bar (unknown values grey).

use std::path::Path;

use anyhow::Context;

/// A perceptual blue→green→yellow map (viridis, 5 control points, linear between them).
fn viridis(t: f32) -> [u8; 3] {
    const C: [[f32; 3]; 5] = [
        [68.0, 1.0, 84.0],
        [59.0, 82.0, 139.0],
        [33.0, 145.0, 140.0],
        [94.0, 201.0, 98.0],
        [253.0, 231.0, 37.0],
    ];
    let t = t.clamp(0.0, 1.0) * 4.0;
    let i = (t.floor() as usize).min(3);
    let f = t - i as f32;
    std::array::from_fn(|k| (C[i][k] + (C[i + 1][k] - C[i][k]) * f).round() as u8)
}

/// Write `values` (row-major `width × height`; NaN, ±inf and values equal to `unknown` drawn
/// grey) scaled between `lo` and `hi` (auto from the finite values when `None`), with a 12 px
/// colour bar on the right (`lo` at the bottom).
pub fn write_scalar_png(
    path: &Path,
    values: &[f32],
    width: u32,
    height: u32,
    range: Option<(f32, f32)>,
    unknown: Option<f32>,
) -> anyhow::Result<(f32, f32)> {
    let known = |v: f32| v.is_finite() && Some(v) != unknown;
    let (lo, hi) = range.unwrap_or_else(|| {
        let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
        for &v in values.iter().filter(|v| known(**v)) {
            lo = lo.min(v);
            hi = hi.max(v);
        }
        if lo > hi {
            (0.0, 1.0)
        } else {
            (lo, hi.max(lo + 1e-6))
        }
    });
    let bar = 16u32;
    let mut img = image::RgbImage::from_pixel(width + bar, height, image::Rgb([255, 255, 255]));
    for r in 0..height {
        for c in 0..width {
            let v = values[(r * width + c) as usize];
            let px = if known(v) {
                viridis((v - lo) / (hi - lo))
            } else {
                [128, 128, 128]
            };
            img.put_pixel(c, r, image::Rgb(px));
        }
        let t = 1.0 - r as f32 / (height.max(2) - 1) as f32;
        for c in width + 4..width + bar {
            img.put_pixel(c, r, image::Rgb(viridis(t)));
        }
    }
    img.save(path)
        .with_context(|| format!("writing {}", path.display()))?;
    Ok((lo, hi))
}
