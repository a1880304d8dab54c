use serde::{Deserialize, Serialize};

use super::{CameraModel, Intrinsics, ProjectionReject, inside_image};

/// Largest normalised radius `r = √(x² + y²)` (x = X/Z, y = Y/Z) the domain scan looks at:
/// 50 ≈ 88.9° off-axis. A model still one-to-one there is taken as one-to-one everywhere.
const R_SCAN_MAX: f64 = 50.0;
/// Step of the domain scan in `r`.
const R_SCAN_STEP: f64 = 1e-3;
/// Newton iterations allowed for undistortion.
const MAX_UNDISTORT_ITERATIONS: usize = 50;

/// OpenCV's radial-tangential (Brown–Conrady) model, plain (`plumb_bob`) or rational
/// (`rational_polynomial`), as `cv2.projectPoints`:
///
/// ```text
/// x = X/Z, y = Y/Z, r² = x² + y²
/// g  = (1 + k1 r² + k2 r⁴ + k3 r⁶) / (1 + k4 r² + k5 r⁴ + k6 r⁶)
/// x' = x g + 2 p1 x y + p2 (r² + 2x²)
/// y' = y g + p1 (r² + 2y²) + 2 p2 x y
/// u  = fx x' + cx,  v = fy y' + cy
/// ```
///
/// `plumb_bob` is the case `k4 = k5 = k6 = 0`. Points must have `Z > 0`. Strong radial
/// coefficients make `r · g(r²)` fold back beyond some radius, where points far outside the field
/// of view would land inside the image; the model is cut there
/// ([`ProjectionReject::BeyondDistortionDomain`]), the radius being found once at construction.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RadialTangential {
    intrinsics: Intrinsics,
    /// k1 … k6.
    k: [f64; 6],
    /// p1, p2.
    p: [f64; 2],
    /// Square of the largest normalised radius where the model is one-to-one (may be ∞).
    r2_max: f64,
}

impl RadialTangential {
    /// `plumb_bob` from the ROS coefficient order `[k1, k2, p1, p2, k3]`.
    pub fn plumb_bob(intrinsics: Intrinsics, d: [f64; 5]) -> Self {
        Self::with_coefficients(intrinsics, [d[0], d[1], d[4], 0.0, 0.0, 0.0], [d[2], d[3]])
    }

    /// `rational_polynomial` from the ROS / OpenCV order `[k1, k2, p1, p2, k3, k4, k5, k6]`.
    pub fn rational(intrinsics: Intrinsics, d: [f64; 8]) -> Self {
        Self::with_coefficients(
            intrinsics,
            [d[0], d[1], d[4], d[5], d[6], d[7]],
            [d[2], d[3]],
        )
    }

    /// From radial `k1 … k6` and tangential `p1, p2` (coefficients must be finite).
    pub fn with_coefficients(intrinsics: Intrinsics, k: [f64; 6], p: [f64; 2]) -> Self {
        let mut model = RadialTangential {
            intrinsics,
            k,
            p,
            r2_max: f64::INFINITY,
        };
        model.r2_max = model.scan_domain();
        model
    }

    /// Square of the largest normalised radius the model accepts.
    pub fn max_radius_squared(&self) -> f64 {
        self.r2_max
    }

    /// Radial factor `g(r²)` and its derivative `dg/d(r²)`; `None` where the denominator ≤ 0.
    #[inline]
    fn radial(&self, r2: f64) -> Option<(f64, f64)> {
        let [k1, k2, k3, k4, k5, k6] = self.k;
        let num = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        let den = 1.0 + r2 * (k4 + r2 * (k5 + r2 * k6));
        if den <= 0.0 {
            return None;
        }
        let dnum = k1 + r2 * (2.0 * k2 + 3.0 * r2 * k3);
        let dden = k4 + r2 * (2.0 * k5 + 3.0 * r2 * k6);
        Some((num / den, (dnum * den - num * dden) / (den * den)))
    }

    /// First radius where `d(r g(r²))/dr = g + 2 r² g' ≤ 0` or the denominator vanishes.
    fn scan_domain(&self) -> f64 {
        let steps = (R_SCAN_MAX / R_SCAN_STEP) as usize;
        let mut last_good = 0.0;
        for i in 0..=steps {
            let r = i as f64 * R_SCAN_STEP;
            let r2 = r * r;
            match self.radial(r2) {
                Some((g, dg)) if g + 2.0 * r2 * dg > 0.0 => last_good = r2,
                _ => return last_good,
            }
        }
        f64::INFINITY
    }

    /// Distorted normalised coordinates and the 2×2 Jacobian `∂(x', y')/∂(x, y)` (row-major).
    #[inline]
    fn distort(&self, x: f64, y: f64) -> Option<([f64; 2], [f64; 4])> {
        let [p1, p2] = self.p;
        let r2 = x * x + y * y;
        let (g, dg) = self.radial(r2)?;
        let xd = x * g + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
        let yd = y * g + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
        let gx = 2.0 * x * dg;
        let gy = 2.0 * y * dg;
        let j = [
            g + x * gx + 2.0 * p1 * y + 6.0 * p2 * x,
            x * gy + 2.0 * p1 * x + 2.0 * p2 * y,
            y * gx + 2.0 * p1 * x + 2.0 * p2 * y,
            g + y * gy + 6.0 * p1 * y + 2.0 * p2 * x,
        ];
        Some(([xd, yd], j))
    }
}

impl CameraModel for RadialTangential {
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
        let (x, y) = (p[0] / p[2], p[1] / p[2]);
        if x * x + y * y > self.r2_max {
            return Err(ProjectionReject::BeyondDistortionDomain);
        }
        let (xy_d, _) = self
            .distort(x, y)
            .ok_or(ProjectionReject::BeyondDistortionDomain)?;
        inside_image(&self.intrinsics, self.intrinsics.to_pixel(xy_d))
    }

    /// Newton iteration on the 2-D distortion map, started at the distorted coordinates, with
    /// step halving to stay inside the one-to-one domain.
    fn unproject(&self, uv: [f64; 2]) -> Result<[f64; 3], ProjectionReject> {
        if !(uv[0].is_finite() && uv[1].is_finite()) {
            return Err(ProjectionReject::NonFinite);
        }
        let target = self.intrinsics.to_normalised(uv);
        let tolerance = 1e-13 * (1.0 + target[0].abs() + target[1].abs());
        let (mut x, mut y) = (target[0], target[1]);
        if x * x + y * y > self.r2_max {
            let s = (self.r2_max / (x * x + y * y)).sqrt() * 0.99;
            x *= s;
            y *= s;
        }
        let mut converged = false;
        for _ in 0..MAX_UNDISTORT_ITERATIONS {
            let ([xd, yd], j) = self
                .distort(x, y)
                .ok_or(ProjectionReject::BeyondDistortionDomain)?;
            let (fx, fy) = (xd - target[0], yd - target[1]);
            if fx.abs() + fy.abs() <= tolerance {
                converged = true;
                break;
            }
            let det = j[0] * j[3] - j[1] * j[2];
            if det.abs() < 1e-300 || !det.is_finite() {
                return Err(ProjectionReject::NotConverged);
            }
            let mut dx = (j[3] * fx - j[1] * fy) / det;
            let mut dy = (j[0] * fy - j[2] * fx) / det;
            // Halve the step until the iterate stays inside the one-to-one domain.
            let mut halvings = 0;
            while (x - dx).powi(2) + (y - dy).powi(2) > self.r2_max {
                dx *= 0.5;
                dy *= 0.5;
                halvings += 1;
                if halvings > 60 {
                    return Err(ProjectionReject::NotConverged);
                }
            }
            x -= dx;
            y -= dy;
        }
        if !converged {
            return Err(ProjectionReject::NotConverged);
        }
        let n = (x * x + y * y + 1.0).sqrt();
        Ok([x / n, y / n, 1.0 / n])
    }
}
