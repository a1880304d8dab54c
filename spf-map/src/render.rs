//! PNG renderings of grid-map layers with a colour bar (unknown cells grey).
//!
//! Image layout: north up — image row 0 is the map's largest y, image column 0 its smallest x;
//! each cell is `pixels_per_cell` pixels square. To the right, a vertical colour bar from the
//! range minimum (bottom) to maximum (top), labelled with the maximum, middle and minimum values
//! in a built-in 3×5 pixel font.

use std::path::Path;

use image::{Rgb, RgbImage};
use serde::{Deserialize, Serialize};
use spf_types::GridMap;

use crate::error::{MapError, Result};
use crate::plugins::layer;

/// Colour of unknown (NaN) cells.
pub const UNKNOWN_GREY: [u8; 3] = [128, 128, 128];

/// Colour maps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Colormap {
    /// Perceptually uniform dark blue → green → yellow (heights, variances, errors).
    #[default]
    Viridis,
    /// Red (0, untraversable) → yellow → blue (1, traversable), as the paper's Fig. 9.
    Traversability,
}

impl Colormap {
    /// Colour of `t ∈ [0, 1]` (clamped).
    pub fn color(self, t: f64) -> [u8; 3] {
        const VIRIDIS: [[f64; 3]; 5] = [
            [68.0, 1.0, 84.0],
            [59.0, 82.0, 139.0],
            [33.0, 145.0, 140.0],
            [94.0, 201.0, 98.0],
            [253.0, 231.0, 37.0],
        ];
        const RDYLBU: [[f64; 3]; 5] = [
            [215.0, 48.0, 39.0],
            [252.0, 141.0, 89.0],
            [254.0, 224.0, 144.0],
            [145.0, 191.0, 219.0],
            [69.0, 117.0, 180.0],
        ];
        let stops = match self {
            Colormap::Viridis => &VIRIDIS,
            Colormap::Traversability => &RDYLBU,
        };
        let t = if t.is_finite() {
            t.clamp(0.0, 1.0)
        } else {
            0.0
        };
        let x = t * (stops.len() - 1) as f64;
        let i = (x.floor() as usize).min(stops.len() - 2);
        let f = x - i as f64;
        let mut c = [0u8; 3];
        for k in 0..3 {
            c[k] = (stops[i][k] * (1.0 - f) + stops[i + 1][k] * f).round() as u8;
        }
        c
    }
}

/// Options of [`render_layer`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RenderOptions {
    /// Colour map.
    pub colormap: Colormap,
    /// Value range `[min, max]` of the colour bar; `None`: the finite values' range (or [0, 1]
    /// for [`Colormap::Traversability`]).
    pub range: Option<[f64; 2]>,
    /// Pixels per cell edge (2).
    pub pixels_per_cell: u32,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions {
            colormap: Colormap::Viridis,
            range: None,
            pixels_per_cell: 2,
        }
    }
}

impl RenderOptions {
    /// Traversability rendering: red → blue over [0, 1].
    pub fn traversability() -> Self {
        RenderOptions {
            colormap: Colormap::Traversability,
            range: Some([0.0, 1.0]),
            ..Default::default()
        }
    }
}

/// Glyphs of the label font: 3 columns × 5 rows, bit 2 = left column.
fn glyph(c: char) -> [u8; 5] {
    match c {
        '0' => [7, 5, 5, 5, 7],
        '1' => [2, 6, 2, 2, 7],
        '2' => [7, 1, 7, 4, 7],
        '3' => [7, 1, 7, 1, 7],
        '4' => [5, 5, 7, 1, 1],
        '5' => [7, 4, 7, 1, 7],
        '6' => [7, 4, 7, 5, 7],
        '7' => [7, 1, 1, 1, 1],
        '8' => [7, 5, 7, 5, 7],
        '9' => [7, 5, 7, 1, 7],
        '.' => [0, 0, 0, 0, 2],
        '-' => [0, 0, 7, 0, 0],
        '+' => [0, 2, 7, 2, 0],
        'e' => [0, 7, 7, 4, 7],
        _ => [0; 5],
    }
}

const FONT_SCALE: u32 = 2;
const MARGIN: u32 = 8;
const BAR_WIDTH: u32 = 14;
const LABEL_CHARS: u32 = 8;

/// Draw `text` (digits, `.`, `-`, `+`, `e`) in the built-in 3×5 font at scale 2, black, with
/// its top-left corner at (`x0`, `y0`); other characters are blank.
pub fn draw_text(img: &mut RgbImage, x0: u32, y0: u32, text: &str) {
    for (i, ch) in text.chars().enumerate() {
        let g = glyph(ch);
        for (gy, bits) in g.iter().enumerate() {
            for gx in 0..3u32 {
                if bits & (4 >> gx) == 0 {
                    continue;
                }
                for sy in 0..FONT_SCALE {
                    for sx in 0..FONT_SCALE {
                        let x = x0 + (i as u32 * 4 + gx) * FONT_SCALE + sx;
                        let y = y0 + gy as u32 * FONT_SCALE + sy;
                        if x < img.width() && y < img.height() {
                            img.put_pixel(x, y, Rgb([0, 0, 0]));
                        }
                    }
                }
            }
        }
    }
}

/// A short label for a colour-bar value (at most 8 characters).
fn label(v: f64) -> String {
    let a = v.abs();
    let s = if a != 0.0 && !(0.01..1000.0).contains(&a) {
        format!("{v:.1e}")
    } else if a >= 100.0 {
        format!("{v:.0}")
    } else {
        format!("{v:.3}")
    };
    s.chars().take(LABEL_CHARS as usize).collect()
}

/// Render `layer` of `map` into an RGB image (see the module docs for the layout).
pub fn render_layer(map: &GridMap, layer_name: &str, opts: &RenderOptions) -> Result<RgbImage> {
    let values = layer(map, layer_name)?;
    if opts.pixels_per_cell == 0 {
        return Err(MapError::InvalidConfig {
            name: "pixels_per_cell",
            value: 0.0,
            reason: "must be ≥ 1",
        });
    }
    let [lo, hi] = match opts.range {
        Some(r) => r,
        None if opts.colormap == Colormap::Traversability => [0.0, 1.0],
        None => {
            let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
            for &v in values.iter().filter(|v| v.is_finite()) {
                lo = lo.min(f64::from(v));
                hi = hi.max(f64::from(v));
            }
            if lo.is_finite() { [lo, hi] } else { [0.0, 1.0] }
        }
    };
    if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
        return Err(MapError::InvalidConfig {
            name: "range",
            value: hi - lo,
            reason: "range must be finite with min ≤ max",
        });
    }
    let span = if hi > lo { hi - lo } else { 1.0 };
    let ppc = opts.pixels_per_cell;
    let (mw, mh) = (map.cols as u32 * ppc, map.rows as u32 * ppc);
    let label_w = LABEL_CHARS * 4 * FONT_SCALE;
    let width = mw + MARGIN + BAR_WIDTH + MARGIN / 2 + label_w + MARGIN;
    let height = mh.max(5 * FONT_SCALE * 3 + 2 * MARGIN);
    let mut img = RgbImage::from_pixel(width, height, Rgb([255, 255, 255]));
    for row in 0..map.rows {
        for col in 0..map.cols {
            let v = values[row * map.cols + col];
            let c = if v.is_finite() {
                opts.colormap.color((f64::from(v) - lo) / span)
            } else {
                UNKNOWN_GREY
            };
            let y0 = (map.rows - 1 - row) as u32 * ppc;
            for dy in 0..ppc {
                for dx in 0..ppc {
                    img.put_pixel(col as u32 * ppc + dx, y0 + dy, Rgb(c));
                }
            }
        }
    }
    let bar_x = mw + MARGIN;
    let bar_h = height - 2;
    for y in 0..bar_h {
        let t = 1.0 - f64::from(y) / f64::from((bar_h - 1).max(1));
        let c = opts.colormap.color(t);
        for x in 0..BAR_WIDTH {
            img.put_pixel(bar_x + x, 1 + y, Rgb(c));
        }
    }
    let text_x = bar_x + BAR_WIDTH + MARGIN / 2;
    let glyph_h = 5 * FONT_SCALE;
    draw_text(&mut img, text_x, 1, &label(hi));
    draw_text(
        &mut img,
        text_x,
        (height - glyph_h) / 2,
        &label(0.5 * (lo + hi)),
    );
    draw_text(&mut img, text_x, height - glyph_h - 1, &label(lo));
    Ok(img)
}

/// Render `layer` of `map` and write it as a PNG file.
pub fn render_png(
    map: &GridMap,
    layer_name: &str,
    path: impl AsRef<Path>,
    opts: &RenderOptions,
) -> Result<()> {
    let path = path.as_ref();
    let img = render_layer(map, layer_name, opts)?;
    img.save_with_format(path, image::ImageFormat::Png)
        .map_err(|source| MapError::Image {
            path: path.to_owned(),
            source,
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_colours_and_png_round_trip() {
        // 3 rows × 4 cols; values 0..11, one NaN at (row 0, col 0).
        let mut g = GridMap::new("odom", 0.1, [0.0, 0.0], 3, 4);
        let mut v: Vec<f32> = (0..12).map(|k| k as f32).collect();
        v[0] = f32::NAN;
        g.layers.push(("elevation".into(), v));
        let opts = RenderOptions {
            pixels_per_cell: 3,
            ..Default::default()
        };
        let img = render_layer(&g, "elevation", &opts).unwrap();
        // Row 0 (smallest y) is drawn at the bottom: pixel (0, 2·3 + 1) is the NaN cell.
        assert_eq!(img.get_pixel(1, 7).0, UNKNOWN_GREY);
        // The maximum (11, row 2 col 3) is at the top right of the map: viridis end colour.
        assert_eq!(img.get_pixel(3 * 3 + 1, 1).0, Colormap::Viridis.color(1.0));
        // The minimum finite value (1, row 0 col 1) at the bottom: the start colour.
        assert_eq!(img.get_pixel(3 + 1, 7).0, Colormap::Viridis.color(0.0));
        // Colour bar: top = max colour, bottom = min colour.
        let bar_x = 4 * 3 + MARGIN + 2;
        assert_eq!(img.get_pixel(bar_x, 1).0, Colormap::Viridis.color(1.0));
        assert_eq!(
            img.get_pixel(bar_x, img.height() - 2).0,
            Colormap::Viridis.color(0.0)
        );
        // Labels drew black pixels right of the bar.
        let text_x0 = bar_x - 2 + BAR_WIDTH;
        let black = (text_x0..img.width())
            .flat_map(|x| (0..img.height()).map(move |y| (x, y)))
            .filter(|&(x, y)| img.get_pixel(x, y).0 == [0, 0, 0])
            .count();
        assert!(black > 20);
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("e.png");
        render_png(&g, "elevation", &p, &opts).unwrap();
        let back = image::open(&p).unwrap().to_rgb8();
        assert_eq!(back, img);
        assert_eq!(Colormap::Traversability.color(0.0), [215, 48, 39]);
        assert_eq!(Colormap::Traversability.color(1.0), [69, 117, 180]);
        assert_eq!(label(0.125), "0.125");
        assert_eq!(label(1000.0), "1.0e3");
        assert!(render_layer(&g, "nope", &opts).is_err());
    }
}
