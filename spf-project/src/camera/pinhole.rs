use serde::{Deserialize, Serialize};

use super::{CameraModel, Intrinsics, ProjectionReject, inside_image};

/// Ideal pinhole camera: `u = fx·x/z + cx`, `v = fy·y/z + cy`, no distortion.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Pinhole {
    intrinsics: Intrinsics,
}

impl Pinhole {
    /// A pinhole camera with these (already checked) intrinsics.
    pub fn new(intrinsics: Intrinsics) -> Self {
        Pinhole { intrinsics }
    }
}

impl CameraModel for Pinhole {
    fn intrinsics(&self) -> &Intrinsics {
        &self.intrinsics
    }

    #[inline]
    fn project_local(&self, p: [f64; 3]) -> Result<[f64; 2], ProjectionReject> {
        if !p.iter().all(|v| v.is_finite()) {
            return Err(ProjectionReject::NonFinite);
        }
        if p[2] <= 0.0 {
            return Err(ProjectionReject::BehindCamera);
        }
        let uv = self.intrinsics.to_pixel([p[0] / p[2], p[1] / p[2]]);
        inside_image(&self.intrinsics, uv)
    }

    fn unproject(&self, uv: [f64; 2]) -> Result<[f64; 3], ProjectionReject> {
        if !(uv[0].is_finite() && uv[1].is_finite()) {
            return Err(ProjectionReject::NonFinite);
        }
        let [x, y] = self.intrinsics.to_normalised(uv);
        let n = (x * x + y * y + 1.0).sqrt();
        Ok([x / n, y / n, 1.0 / n])
    }
}
