//! `sensor_msgs/Image` (raw encodings) and `sensor_msgs/CompressedImage` (JPEG, PNG).

use spf_types::{Image, ImageF32, ImageU8, ImageU16};

use super::*;

/// `sensor_msgs/Image` as it is on the wire.
#[derive(Debug, Clone, PartialEq)]
pub struct ImageMsg {
    /// Header stamp.
    pub stamp: Stamp,
    /// Header frame (camera optical frame).
    pub frame_id: String,
    /// Rows, px.
    pub height: u32,
    /// Columns, px.
    pub width: u32,
    /// Encoding (`rgb8`, `bgr8`, `rgba8`, `bgra8`, `mono8`, `mono16`, `16UC1`, `32FC1`,
    /// `bayer_rggb8`, …).
    pub encoding: String,
    /// Byte order of multi-byte samples.
    pub is_bigendian: bool,
    /// Bytes per row (≥ width × bytes per pixel).
    pub step: u32,
    /// `step * height` bytes.
    pub data: Vec<u8>,
}

/// An image decoded into one of spf's pixel formats.
#[derive(Debug, Clone, PartialEq)]
pub enum DecodedImage {
    /// 8-bit RGB (from rgb8, bgr8, rgba8, bgra8, 8UC3, bayer_*8, JPEG, PNG colour).
    Rgb8(ImageU8),
    /// 8-bit single channel (mono8, 8UC1).
    Mono8(ImageU8),
    /// 16-bit single channel (mono16, 16UC1 — depth in mm by ROS convention).
    Mono16(ImageU16),
    /// f32 single channel (32FC1 — range or depth in metres).
    F32(ImageF32),
}

impl DecodedImage {
    /// (width, height).
    pub fn size(&self) -> (u32, u32) {
        match self {
            DecodedImage::Rgb8(i) | DecodedImage::Mono8(i) => (i.width, i.height),
            DecodedImage::Mono16(i) => (i.width, i.height),
            DecodedImage::F32(i) => (i.width, i.height),
        }
    }

    /// As 8-bit RGB; mono images are replicated into three channels.
    pub fn into_rgb8(self) -> Result<ImageU8, FieldError> {
        match self {
            DecodedImage::Rgb8(i) => Ok(i),
            DecodedImage::Mono8(i) => Ok(Image {
                data: i.data.iter().flat_map(|&v| [v, v, v]).collect(),
                channels: 3,
                ..i
            }),
            other => Err(FieldError::new(
                "encoding",
                format!(
                    "cannot show a {:?}-sized float/16-bit image as RGB",
                    other.size()
                ),
            )),
        }
    }
}

#[derive(Clone, Copy)]
enum Layout {
    /// Channel count and the source index of R, G, B (None for mono).
    Rgb {
        channels: usize,
        rgb: [usize; 3],
    },
    Mono8,
    Mono16,
    F32,
    /// Bayer: colour (0 R, 1 G, 2 B) of the 2×2 cell positions (0,0), (0,1), (1,0), (1,1).
    Bayer([u8; 4]),
}

fn layout(encoding: &str) -> Option<(Layout, usize)> {
    Some(match encoding {
        "rgb8" => (
            Layout::Rgb {
                channels: 3,
                rgb: [0, 1, 2],
            },
            3,
        ),
        "bgr8" | "8UC3" => (
            Layout::Rgb {
                channels: 3,
                rgb: [2, 1, 0],
            },
            3,
        ),
        "rgba8" => (
            Layout::Rgb {
                channels: 4,
                rgb: [0, 1, 2],
            },
            4,
        ),
        "bgra8" | "8UC4" => (
            Layout::Rgb {
                channels: 4,
                rgb: [2, 1, 0],
            },
            4,
        ),
        "mono8" | "8UC1" => (Layout::Mono8, 1),
        "mono16" | "16UC1" => (Layout::Mono16, 2),
        "32FC1" => (Layout::F32, 4),
        "bayer_rggb8" => (Layout::Bayer([0, 1, 1, 2]), 1),
        "bayer_bggr8" => (Layout::Bayer([2, 1, 1, 0]), 1),
        "bayer_gbrg8" => (Layout::Bayer([1, 2, 0, 1]), 1),
        "bayer_grbg8" => (Layout::Bayer([1, 0, 2, 1]), 1),
        _ => return None,
    })
}

impl RosMessage for ImageMsg {
    const TYPE: &'static str = "sensor_msgs/Image";

    fn from_value(v: &Value<'_>) -> Result<Self, FieldError> {
        let (stamp, frame_id) = header_from(v)?;
        Ok(ImageMsg {
            stamp,
            frame_id,
            height: u32_field(v, "height")?,
            width: u32_field(v, "width")?,
            encoding: get(v, "encoding", |f| f.as_str().map(str::to_owned))?,
            is_bigendian: get(v, "is_bigendian", |f| f.as_bool())?,
            step: u32_field(v, "step")?,
            data: get(v, "data", |f| f.as_bytes().map(<[u8]>::to_vec))?,
        })
    }

    fn to_value(&self, version: RosVersion) -> Value<'_> {
        strukt(vec![
            ("header", header_value(self.stamp, &self.frame_id, version)),
            ("height", Value::U32(self.height)),
            ("width", Value::U32(self.width)),
            ("encoding", Value::String(self.encoding.as_str().into())),
            ("is_bigendian", Value::U8(self.is_bigendian as u8)),
            ("step", Value::U32(self.step)),
            ("data", Value::Bytes(self.data.as_slice().into())),
        ])
    }
}

impl ImageMsg {
    /// Decode the pixels. Errors: unknown encoding, `step` smaller than a row, data length not
    /// `step * height`.
    pub fn decode(&self) -> Result<DecodedImage, FieldError> {
        let (layout, bpp) = layout(&self.encoding).ok_or_else(|| {
            FieldError::new(
                "encoding",
                format!("unsupported encoding `{}`", self.encoding),
            )
        })?;
        let (w, h, step) = (
            self.width as usize,
            self.height as usize,
            self.step as usize,
        );
        if step < w * bpp {
            return Err(FieldError::new(
                "step",
                format!("step {step} < width {w} × {bpp} bytes per pixel"),
            ));
        }
        if self.data.len() != step * h {
            return Err(FieldError::new(
                "data",
                format!(
                    "{} bytes, but step {step} × height {h} = {}",
                    self.data.len(),
                    step * h
                ),
            ));
        }
        // A zero-width image has no pixels, whatever its height says.
        let h = if w == 0 { 0 } else { h };
        let row = |r: usize| &self.data[r * step..r * step + w * bpp];
        let be = self.is_bigendian;
        let make = |channels, data| Image {
            stamp: self.stamp,
            frame_id: self.frame_id.clone(),
            width: self.width,
            height: self.height,
            channels,
            data,
        };
        Ok(match layout {
            Layout::Rgb { channels, rgb } => {
                let mut out = Vec::with_capacity(w * h * 3);
                for r in 0..h {
                    for px in row(r).chunks_exact(channels) {
                        out.extend_from_slice(&[px[rgb[0]], px[rgb[1]], px[rgb[2]]]);
                    }
                }
                DecodedImage::Rgb8(make(3, out))
            }
            Layout::Mono8 => DecodedImage::Mono8(make(
                1,
                (0..h).flat_map(|r| row(r).iter().copied()).collect(),
            )),
            Layout::Mono16 => {
                let data = (0..h)
                    .flat_map(|r| {
                        row(r).chunks_exact(2).map(|b| {
                            if be {
                                u16::from_be_bytes([b[0], b[1]])
                            } else {
                                u16::from_le_bytes([b[0], b[1]])
                            }
                        })
                    })
                    .collect();
                DecodedImage::Mono16(Image {
                    stamp: self.stamp,
                    frame_id: self.frame_id.clone(),
                    width: self.width,
                    height: self.height,
                    channels: 1,
                    data,
                })
            }
            Layout::F32 => {
                let data = (0..h)
                    .flat_map(|r| {
                        row(r).chunks_exact(4).map(|b| {
                            let a = [b[0], b[1], b[2], b[3]];
                            if be {
                                f32::from_be_bytes(a)
                            } else {
                                f32::from_le_bytes(a)
                            }
                        })
                    })
                    .collect();
                DecodedImage::F32(Image {
                    stamp: self.stamp,
                    frame_id: self.frame_id.clone(),
                    width: self.width,
                    height: self.height,
                    channels: 1,
                    data,
                })
            }
            Layout::Bayer(pattern) => {
                DecodedImage::Rgb8(make(3, demosaic_bilinear(&self.data, w, h, step, pattern)))
            }
        })
    }

    /// An `rgb8` message from an RGB image (or `mono8` from a 1-channel one).
    pub fn from_u8(img: &ImageU8) -> Result<Self, FieldError> {
        let encoding = match img.channels {
            3 => "rgb8",
            1 => "mono8",
            c => {
                return Err(FieldError::new(
                    "channels",
                    format!("{c} channels: only 1 (mono8) or 3 (rgb8)"),
                ));
            }
        };
        check_len(img.data.len(), img.pixel_count() * img.channels as usize)?;
        Ok(ImageMsg {
            stamp: img.stamp,
            frame_id: img.frame_id.clone(),
            height: img.height,
            width: img.width,
            encoding: encoding.into(),
            is_bigendian: false,
            step: img.width * img.channels,
            data: img.data.clone(),
        })
    }

    /// A `32FC1` message (range images in metres).
    pub fn from_f32(img: &ImageF32) -> Result<Self, FieldError> {
        if img.channels != 1 {
            return Err(FieldError::new(
                "channels",
                format!("{} channels: 32FC1 needs 1", img.channels),
            ));
        }
        check_len(img.data.len(), img.pixel_count())?;
        Ok(ImageMsg {
            stamp: img.stamp,
            frame_id: img.frame_id.clone(),
            height: img.height,
            width: img.width,
            encoding: "32FC1".into(),
            is_bigendian: false,
            step: img.width * 4,
            data: img.data.iter().flat_map(|v| v.to_le_bytes()).collect(),
        })
    }
}

fn check_len(have: usize, want: usize) -> Result<(), FieldError> {
    if have != want {
        return Err(FieldError::new(
            "data",
            format!("{have} samples, but width × height × channels = {want}"),
        ));
    }
    Ok(())
}

/// Bilinear demosaicing: each missing colour is the mean of the nearest samples of that colour
/// in the 3×3 neighbourhood (borders clamp).
fn demosaic_bilinear(data: &[u8], w: usize, h: usize, step: usize, pattern: [u8; 4]) -> Vec<u8> {
    let colour = |r: usize, c: usize| pattern[(r % 2) * 2 + (c % 2)];
    let mut out = vec![0u8; w * h * 3];
    for r in 0..h {
        for c in 0..w {
            let mut sum = [0u32; 3];
            let mut cnt = [0u32; 3];
            let own = colour(r, c) as usize;
            sum[own] = data[r * step + c] as u32;
            cnt[own] = 1;
            for dr in -1i64..=1 {
                for dc in -1i64..=1 {
                    let (rr, cc) = (r as i64 + dr, c as i64 + dc);
                    if (dr == 0 && dc == 0) || rr < 0 || cc < 0 || rr >= h as i64 || cc >= w as i64
                    {
                        continue;
                    }
                    let (rr, cc) = (rr as usize, cc as usize);
                    let k = colour(rr, cc) as usize;
                    if k != own {
                        sum[k] += data[rr * step + cc] as u32;
                        cnt[k] += 1;
                    }
                }
            }
            for k in 0..3 {
                out[(r * w + c) * 3 + k] =
                    (sum[k] + cnt[k] / 2).checked_div(cnt[k]).unwrap_or(0) as u8;
            }
        }
    }
    out
}

/// `sensor_msgs/CompressedImage`.
#[derive(Debug, Clone, PartialEq)]
pub struct CompressedImageMsg {
    /// Header stamp.
    pub stamp: Stamp,
    /// Header frame.
    pub frame_id: String,
    /// `jpeg`, `png`, or `rgb8; jpeg compressed bgr8` as image_transport writes.
    pub format: String,
    /// The compressed bytes.
    pub data: Vec<u8>,
}

impl RosMessage for CompressedImageMsg {
    const TYPE: &'static str = "sensor_msgs/CompressedImage";

    fn from_value(v: &Value<'_>) -> Result<Self, FieldError> {
        let (stamp, frame_id) = header_from(v)?;
        Ok(CompressedImageMsg {
            stamp,
            frame_id,
            format: get(v, "format", |f| f.as_str().map(str::to_owned))?,
            data: get(v, "data", |f| f.as_bytes().map(<[u8]>::to_vec))?,
        })
    }

    fn to_value(&self, version: RosVersion) -> Value<'_> {
        strukt(vec![
            ("header", header_value(self.stamp, &self.frame_id, version)),
            ("format", Value::String(self.format.as_str().into())),
            ("data", Value::Bytes(self.data.as_slice().into())),
        ])
    }
}

impl CompressedImageMsg {
    /// Decode JPEG or PNG (the format is sniffed from the bytes; `format` is informational).
    /// Grey images decode to [`DecodedImage::Mono8`], 16-bit grey to `Mono16`, the rest to RGB8.
    pub fn decode(&self) -> Result<DecodedImage, FieldError> {
        let img = ::image::load_from_memory(&self.data).map_err(|e| {
            FieldError::new(
                "data",
                format!("cannot decode `{}` image: {e}", self.format),
            )
        })?;
        let (w, h) = (img.width(), img.height());
        let base = |channels, data| Image {
            stamp: self.stamp,
            frame_id: self.frame_id.clone(),
            width: w,
            height: h,
            channels,
            data,
        };
        Ok(match img {
            ::image::DynamicImage::ImageLuma8(g) => DecodedImage::Mono8(base(1, g.into_raw())),
            ::image::DynamicImage::ImageLuma16(g) => DecodedImage::Mono16(Image {
                stamp: self.stamp,
                frame_id: self.frame_id.clone(),
                width: w,
                height: h,
                channels: 1,
                data: g.into_raw(),
            }),
            other => DecodedImage::Rgb8(base(3, other.into_rgb8().into_raw())),
        })
    }

    /// Compress an RGB (3-channel) or mono (1-channel) image: JPEG at `quality` (1..=100) when
    /// given, PNG (lossless) otherwise.
    pub fn encode(img: &ImageU8, jpeg_quality: Option<u8>) -> Result<Self, FieldError> {
        check_len(img.data.len(), img.pixel_count() * img.channels as usize)?;
        let color = match img.channels {
            3 => ::image::ExtendedColorType::Rgb8,
            1 => ::image::ExtendedColorType::L8,
            c => {
                return Err(FieldError::new(
                    "channels",
                    format!("{c} channels: only 1 or 3"),
                ));
            }
        };
        let mut data = Vec::new();
        let format = match jpeg_quality {
            Some(q) => {
                let side = |name: &'static str, v: u32| {
                    u16::try_from(v)
                        .map_err(|_| FieldError::new(name, format!("{v} px: JPEG holds ≤ 65 535")))
                };
                let (w, h) = (side("width", img.width)?, side("height", img.height)?);
                let mut enc = jpeg_encoder::Encoder::new(&mut data, q.clamp(1, 100));
                // 4:2:0 with box-averaged chroma (libjpeg's default, as ROS image_transport
                // writes). Standard Huffman tables: jpeg-encoder 0.7's optimised tables decode
                // correctly with libjpeg (Pillow) but not with zune-jpeg 0.5 (image 0.25's
                // decoder, which our reader uses): mean error 107 grey levels on the test below.
                enc.set_sampling_factor(jpeg_encoder::SamplingFactor::R_4_2_0);
                enc.set_chroma_subsampling_method(jpeg_encoder::ChromaSubsamplingMethod::Average);
                let color = match img.channels {
                    3 => jpeg_encoder::ColorType::Rgb,
                    _ => jpeg_encoder::ColorType::Luma,
                };
                enc.encode(&img.data, w, h, color)
                    .map_err(|e| FieldError::new("data", format!("cannot encode jpeg: {e}")))?;
                "jpeg"
            }
            None => {
                use ::image::ImageEncoder;
                ::image::codecs::png::PngEncoder::new(&mut data)
                    .write_image(&img.data, img.width, img.height, color)
                    .map_err(|e| FieldError::new("data", format!("cannot encode png: {e}")))?;
                "png"
            }
        };
        Ok(CompressedImageMsg {
            stamp: img.stamp,
            frame_id: img.frame_id.clone(),
            format: format.into(),
            data,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn msg(encoding: &str, w: u32, h: u32, step: u32, data: Vec<u8>) -> ImageMsg {
        ImageMsg {
            stamp: Stamp(1),
            frame_id: "cam".into(),
            height: h,
            width: w,
            encoding: encoding.into(),
            is_bigendian: false,
            step,
            data,
        }
    }

    #[test]
    fn colour_orders_and_row_padding() {
        // 2×1 bgra8 with 2 bytes of row padding.
        let m = msg("bgra8", 2, 1, 10, vec![1, 2, 3, 255, 4, 5, 6, 255, 99, 99]);
        let DecodedImage::Rgb8(img) = m.decode().unwrap() else {
            panic!()
        };
        assert_eq!(img.data, vec![3, 2, 1, 6, 5, 4]);
    }

    #[test]
    fn bad_step_and_length_are_errors() {
        assert_eq!(
            msg("rgb8", 2, 2, 5, vec![0; 10])
                .decode()
                .unwrap_err()
                .field,
            "step"
        );
        assert_eq!(
            msg("rgb8", 2, 2, 6, vec![0; 11])
                .decode()
                .unwrap_err()
                .field,
            "data"
        );
        assert_eq!(
            msg("yuv422", 2, 2, 6, vec![0; 12])
                .decode()
                .unwrap_err()
                .field,
            "encoding"
        );
    }

    #[test]
    fn bayer_rggb_of_a_flat_colour_is_that_colour() {
        // A uniform scene of colour (200, 100, 50) sampled through an RGGB mosaic.
        let (w, h) = (6usize, 4usize);
        let mut data = vec![0u8; w * h];
        for r in 0..h {
            for c in 0..w {
                data[r * w + c] = match (r % 2, c % 2) {
                    (0, 0) => 200,
                    (1, 1) => 50,
                    _ => 100,
                };
            }
        }
        let DecodedImage::Rgb8(img) = msg("bayer_rggb8", w as u32, h as u32, w as u32, data)
            .decode()
            .unwrap()
        else {
            panic!()
        };
        assert!(img.data.chunks(3).all(|p| p == [200, 100, 50]));
    }

    #[test]
    fn big_endian_16_and_float() {
        let m = ImageMsg {
            is_bigendian: true,
            ..msg("16UC1", 2, 1, 4, vec![0x01, 0x02, 0xff, 0x00])
        };
        let DecodedImage::Mono16(img) = m.decode().unwrap() else {
            panic!()
        };
        assert_eq!(img.data, vec![0x0102, 0xff00]);
        let f = ImageF32 {
            stamp: Stamp(0),
            frame_id: String::new(),
            width: 2,
            height: 1,
            channels: 1,
            data: vec![1.5, f32::NAN],
        };
        let DecodedImage::F32(back) = ImageMsg::from_f32(&f).unwrap().decode().unwrap() else {
            panic!()
        };
        assert_eq!(back.data[0], 1.5);
        assert!(back.data[1].is_nan());
    }

    #[test]
    fn png_round_trip_is_lossless() {
        let img = ImageU8 {
            stamp: Stamp(0),
            frame_id: String::new(),
            width: 3,
            height: 2,
            channels: 3,
            data: (0..18).map(|v| v * 13).collect(),
        };
        let c = CompressedImageMsg::encode(&img, None).unwrap();
        let DecodedImage::Rgb8(back) = c.decode().unwrap() else {
            panic!()
        };
        assert_eq!(back.data, img.data);
        let garbage = CompressedImageMsg {
            data: vec![1, 2, 3],
            ..c
        };
        assert_eq!(garbage.decode().unwrap_err().field, "data");
    }

    #[test]
    fn jpeg_is_4_2_0_and_round_trips_within_its_loss() {
        // A smooth 64×48 gradient (odd sizes exercise the partial chroma blocks).
        let (w, h) = (64u32, 48u32);
        let data: Vec<u8> = (0..w * h)
            .flat_map(|i| {
                let (x, y) = (i % w, i / w);
                [(4 * x) as u8, (5 * y) as u8, (2 * (x + y)) as u8]
            })
            .collect();
        let img = ImageU8 {
            stamp: Stamp(7),
            frame_id: "cam".into(),
            width: w,
            height: h,
            channels: 3,
            data,
        };
        let c = CompressedImageMsg::encode(&img, Some(85)).unwrap();
        assert_eq!(c.format, "jpeg");
        // SOF0 component table: Y sampled 2×2 (0x22), Cb and Cr 1×1 (0x11) = 4:2:0.
        let sof = c
            .data
            .windows(2)
            .position(|m| m == [0xFF, 0xC0])
            .expect("baseline SOF0");
        let comps = &c.data[sof + 10..sof + 19];
        assert_eq!([comps[1], comps[4], comps[7]], [0x22, 0x11, 0x11]);
        let DecodedImage::Rgb8(back) = c.decode().unwrap() else {
            panic!()
        };
        assert_eq!((back.width, back.height), (w, h));
        let mean_abs = back
            .data
            .iter()
            .zip(&img.data)
            .map(|(&a, &b)| (f64::from(a) - f64::from(b)).abs())
            .sum::<f64>()
            / img.data.len() as f64;
        // Quality 85 on a smooth gradient: a few grey levels of error at most.
        assert!(mean_abs < 3.0, "mean |error| {mean_abs}");
        let wide = ImageU8 {
            width: 70_000,
            height: 1,
            channels: 1,
            data: vec![0; 70_000],
            ..img
        };
        assert_eq!(
            CompressedImageMsg::encode(&wide, Some(85))
                .unwrap_err()
                .field,
            "width"
        );
    }
}
