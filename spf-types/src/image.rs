use serde::{Deserialize, Serialize};

use crate::Stamp;

/// A row-major H×W image with `channels` interleaved samples per pixel (channels last).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Image<T> {
    /// Stamp of the header.
    pub stamp: Stamp,
    /// Frame of the sensor (camera optical frame).
    pub frame_id: String,
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// Samples per pixel (3 for RGB, 1 for mono, range or mask).
    pub channels: u32,
    /// `height * width * channels` samples, row-major, channels last.
    pub data: Vec<T>,
}

/// 8-bit image (RGB when `channels == 3`, a mono image or mask when 1).
pub type ImageU8 = Image<u8>;
/// 16-bit image (mono16, 16UC1 depth in mm).
pub type ImageU16 = Image<u16>;
/// Float image (32FC1 range in metres, variances, …).
pub type ImageF32 = Image<f32>;

impl<T: Clone> Image<T> {
    /// An image filled with `value`.
    pub fn filled(width: u32, height: u32, channels: u32, value: T) -> Self {
        Image {
            stamp: Stamp::default(),
            frame_id: String::new(),
            width,
            height,
            channels,
            data: vec![value; width as usize * height as usize * channels as usize],
        }
    }
}

impl<T> Image<T> {
    /// Index of sample `(row, col, channel)` in `data`.
    pub fn index(&self, row: u32, col: u32, channel: u32) -> usize {
        (row as usize * self.width as usize + col as usize) * self.channels as usize
            + channel as usize
    }

    /// Number of pixels, `width * height`.
    pub fn pixel_count(&self) -> usize {
        self.width as usize * self.height as usize
    }

    /// The channel samples of pixel `(row, col)`.
    pub fn pixel(&self, row: u32, col: u32) -> &[T] {
        let i = self.index(row, col, 0);
        &self.data[i..i + self.channels as usize]
    }
}
