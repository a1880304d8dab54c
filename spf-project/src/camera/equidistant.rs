use std::f64::consts::PI;

use serde::{Deserialize, Serialize};

use super::{CameraModel, Intrinsics, ProjectionReject, inside_image};

/// Step of the field-of-view scan in θ, rad.
const THETA_SCAN_STEP: f64 = 1e-4;
/// Newton iterations allowed when inverting θ_d(θ).
const MAX_NEWTON_ITERATIONS: usize = 50;

/// Kannala–Brandt equidistant fisheye model, as `cv2.fisheye.projectPoints` (skew 0):
///
/// ```text
/// θ   = atan2(√(X² + Y²), Z)                     angle from the optical axis, rad
/// θ_d = θ (1 + k1 θ² + k2 θ⁴ + k3 θ⁶ + k4 θ⁸)
/// x'  = θ_d X / √(X² + Y²),  y' = θ_d Y / √(X² + Y²)
/// u   = fx x' + cx,  v = fy y' + cy
/// ```
///
/// OpenCV computes `θ = atan(r)` from `r = √(X² + Y²)/Z`, which is the same for `Z > 0`;
/// `atan2` keeps the model valid beyond 90° off-axis (fields of view over 180°). The field of
/// view ends at `θ_max`: π, or earlier where `θ_d(θ)` stops increasing; points beyond are
/// [`ProjectionReject::BehindCamera`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Equidistant {
    intrinsics: Intrinsics,
    /// k1 … k4.
    k: [f64; 4],
    /// Largest angle from the optical axis the model accepts, rad.
    theta_max: f64,
}

impl Equidistant {
    /// From the ROS / OpenCV coefficients `[k1, k2, k3, k4]` (finite).
    pub fn new(intrinsics: Intrinsics, k: [f64; 4]) -> Self {
        let mut model = Equidistant {
            intrinsics,
            k,
            theta_max: PI,
        };
        model.theta_max = model.scan_field_of_view();
        model
    }

    /// Largest angle from the optical axis the model accepts, rad (half the field of view).
    pub fn max_angle_rad(&self) -> f64 {
        self.theta_max
    }

    /// `θ_d(θ)` and its derivative.
    #[inline]
    fn theta_d(&self, theta: f64) -> (f64, f64) {
        let [k1, k2, k3, k4] = self.k;
        let t2 = theta * theta;
        let poly = 1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)));
        let dpoly = 1.0 + t2 * (3.0 * k1 + t2 * (5.0 * k2 + t2 * (7.0 * k3 + t2 * 9.0 * k4)));
        (theta * poly, dpoly)
    }

    /// First θ in (0, π] where `dθ_d/dθ ≤ 0`, else π.
    fn scan_field_of_view(&self) -> f64 {
        let steps = (PI / THETA_SCAN_STEP) as usize;
        let mut last_good = 0.0;
        for i in 0..=steps {
            let theta = i as f64 * THETA_SCAN_STEP;
            if self.theta_d(theta).1 <= 0.0 {
                return last_good;
            }
            last_good = theta;
        }
        PI
    }
}

impl CameraModel for Equidistant {
    fn intrinsics(&self) -> &Intrinsics {
        &self.intrinsics
    }

    #[inline]
    fn project_local(&self, p: [f64; 3]) -> Result<[f64; 2], ProjectionReject> {
        if !p.iter().all(|v| v.is_finite()) {
            return Err(ProjectionReject::NonFinite);
        }
        let r_xy = p[0].hypot(p[1]);
        if r_xy == 0.0 {
            // On the optical axis: in front projects to the principal point; at or behind the
            // centre there is no direction.
            return if p[2] > 0.0 {
                inside_image(&self.intrinsics, [self.intrinsics.cx, self.intrinsics.cy])
            } else {
                Err(ProjectionReject::BehindCamera)
            };
        }
        let theta = r_xy.atan2(p[2]);
        if theta > self.theta_max {
            return Err(ProjectionReject::BehindCamera);
        }
        let scale = self.theta_d(theta).0 / r_xy;
        inside_image(
            &self.intrinsics,
            self.intrinsics.to_pixel([p[0] * scale, p[1] * scale]),
        )
    }

    /// Newton on `θ_d(θ) = ρ` (ρ the distorted radius), safeguarded by bisection on
    /// `[0, θ_max]` where `θ_d` is increasing.
    fn unproject(&self, uv: [f64; 2]) -> Result<[f64; 3], ProjectionReject> {
        if !(uv[0].is_finite() && uv[1].is_finite()) {
            return Err(ProjectionReject::NonFinite);
        }
        let [xd, yd] = self.intrinsics.to_normalised(uv);
        let rho = xd.hypot(yd);
        if rho == 0.0 {
            return Ok([0.0, 0.0, 1.0]);
        }
        if rho > self.theta_d(self.theta_max).0 {
            return Err(ProjectionReject::BeyondDistortionDomain);
        }
        let (mut lo, mut hi) = (0.0, self.theta_max);
        let mut theta = rho.min(self.theta_max);
        let tolerance = 1e-14 * (1.0 + rho);
        let mut converged = false;
        for _ in 0..MAX_NEWTON_ITERATIONS {
            let (f, df) = self.theta_d(theta);
            let residual = f - rho;
            if residual.abs() <= tolerance {
                converged = true;
                break;
            }
            if residual > 0.0 {
                hi = theta;
            } else {
                lo = theta;
            }
            let next = theta - residual / df;
            theta = if df > 0.0 && next > lo && next < hi {
                next
            } else {
                0.5 * (lo + hi)
            };
        }
        if !converged {
            return Err(ProjectionReject::NotConverged);
        }
        let (s, c) = theta.sin_cos();
        Ok([s * xd / rho, s * yd / rho, c])
    }
}
