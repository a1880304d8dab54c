use serde::{Deserialize, Serialize};

use crate::Stamp;

/// A point cloud: xyz (metres, in `frame_id`) and named per-point f32 channels (intensity, class,
/// std, …). Organised clouds keep `height > 1` rows of `width` points; points without a return
/// are NaN and stay in place so that the organisation is kept.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct PointCloud {
    /// Stamp of the header.
    pub stamp: Stamp,
    /// Frame of the points.
    pub frame_id: String,
    /// Points per row.
    pub width: u32,
    /// Rows (1 for an unorganised cloud).
    pub height: u32,
    /// Point positions, metres; NaN for no return.
    pub xyz: Vec<[f32; 3]>,
    /// Extra channels, each `xyz.len()` long, by name.
    pub channels: Vec<(String, Vec<f32>)>,
}

impl PointCloud {
    /// An unorganised cloud (`height == 1`) from positions.
    pub fn unorganised(stamp: Stamp, frame_id: impl Into<String>, xyz: Vec<[f32; 3]>) -> Self {
        PointCloud {
            stamp,
            frame_id: frame_id.into(),
            width: xyz.len() as u32,
            height: 1,
            xyz,
            channels: Vec::new(),
        }
    }

    /// Number of points, finite or not.
    pub fn len(&self) -> usize {
        self.xyz.len()
    }

    /// True when there are no points.
    pub fn is_empty(&self) -> bool {
        self.xyz.is_empty()
    }

    /// Number of points whose three coordinates are finite.
    pub fn finite_count(&self) -> usize {
        self.xyz
            .iter()
            .filter(|p| p.iter().all(|v| v.is_finite()))
            .count()
    }

    /// The channel called `name`.
    pub fn channel(&self, name: &str) -> Option<&[f32]> {
        self.channels
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, v)| v.as_slice())
    }
}
