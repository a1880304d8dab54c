//! The robot's path: a smooth closed loop with wiggles and a speed profile, parametrised by arc
//! length and by time.

use std::f64::consts::TAU;

use super::desc::PathDesc;
use crate::error::{Result, SimError};
use crate::rng::Rng;

/// Arc-length spacing of the stored polyline, metres.
const STEP_M: f64 = 0.05;

/// A closed planar path in the world frame with a time parametrisation.
#[derive(Debug, Clone)]
pub struct RobotPath {
    /// Points (x, y) every `STEP_M` of arc length; the last joins the first.
    xy: Vec<[f64; 2]>,
    /// Time at each point since the loop start, seconds.
    time_s: Vec<f64>,
    length_m: f64,
    period_s: f64,
    speed: [f64; 2],
    speed_wavelength_m: f64,
    speed_phase: f64,
}

/// Planar pose on the path.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathPose {
    /// Position (x, y), metres.
    pub xy: [f64; 2],
    /// Heading (yaw of the tangent), rad.
    pub yaw: f64,
    /// Arc length from the start, metres.
    pub s_m: f64,
    /// Speed, m/s.
    pub speed_m_s: f64,
}

impl RobotPath {
    /// Lay out the loop of `desc` with the world's seed; `half_extent_m` is the half size of the
    /// world (the loop must stay `margin_m` inside it).
    ///
    /// # Errors
    /// [`SimError::PathDoesNotFit`] when the loop leaves the world.
    pub fn build(
        desc: &PathDesc,
        seed: u64,
        half_extent_m: [f64; 2],
        margin_m: f64,
    ) -> Result<Self> {
        let mut rng = Rng::new(seed ^ 0x7061_7468);
        let (p2, p3, pw, ps) = (
            rng.range(0.0, TAU),
            rng.range(0.0, TAU),
            rng.range(0.0, TAU),
            rng.range(0.0, TAU),
        );
        // Base loop, densely sampled in angle.
        let n = 8192;
        let base: Vec<[f64; 2]> = (0..n)
            .map(|k| {
                let th = TAU * k as f64 / n as f64;
                let r = desc.radius_m
                    * (1.0
                        + desc.radius_variation * (2.0 * th + p2).sin()
                        + 0.5 * desc.radius_variation * (3.0 * th + p3).sin());
                [r * th.cos(), r * th.sin()]
            })
            .collect();
        let (s_base, len_base) = cumulative(&base);
        // Lateral wiggle with a whole number of periods along the loop.
        let waves = (len_base / desc.wiggle_wavelength_m).round().max(1.0);
        let wiggled: Vec<[f64; 2]> = (0..n)
            .map(|k| {
                let a = base[(k + n - 1) % n];
                let b = base[(k + 1) % n];
                let (tx, ty) = (b[0] - a[0], b[1] - a[1]);
                let tl = tx.hypot(ty);
                let (nx, ny) = (-ty / tl, tx / tl);
                let w = desc.wiggle_m * (TAU * waves * s_base[k] / len_base + pw).sin();
                [base[k][0] + w * nx, base[k][1] + w * ny]
            })
            .collect();
        let (s_w, length_m) = cumulative(&wiggled);
        // Resample uniformly in arc length.
        let m = (length_m / STEP_M).round() as usize;
        let step = length_m / m as f64;
        let mut xy = Vec::with_capacity(m);
        let mut k = 0;
        for q in 0..m {
            let s = q as f64 * step;
            while k + 1 < n && s_w[k + 1] < s {
                k += 1;
            }
            let (a, b) = (wiggled[k], wiggled[(k + 1) % n]);
            let seg = if k + 1 < n {
                s_w[k + 1] - s_w[k]
            } else {
                length_m - s_w[k]
            };
            let f = ((s - s_w[k]) / seg.max(1e-12)).clamp(0.0, 1.0);
            xy.push([a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])]);
        }
        for p in &xy {
            if p[0].abs() > half_extent_m[0] - margin_m || p[1].abs() > half_extent_m[1] - margin_m
            {
                return Err(SimError::PathDoesNotFit {
                    reason: format!(
                        "point ({:.1}, {:.1}) m is within {margin_m:.1} m of the border (half size {:.1} × {:.1} m); reduce path.radius_m",
                        p[0], p[1], half_extent_m[0], half_extent_m[1]
                    ),
                });
            }
        }
        let speed_waves = (length_m / desc.speed_wavelength_m).round().max(1.0);
        let speed_wavelength_m = length_m / speed_waves;
        let mut path = RobotPath {
            xy,
            time_s: Vec::new(),
            length_m,
            period_s: 0.0,
            speed: desc.speed_m_s,
            speed_wavelength_m,
            speed_phase: ps,
        };
        // Time table by the trapezoid rule on 1/v.
        let mut time_s = Vec::with_capacity(m + 1);
        let mut t = 0.0;
        time_s.push(0.0);
        for q in 1..=m {
            let (s0, s1) = ((q - 1) as f64 * step, q as f64 * step);
            t += 0.5 * step * (1.0 / path.speed_at(s0) + 1.0 / path.speed_at(s1));
            time_s.push(t);
        }
        path.period_s = t;
        path.time_s = time_s;
        Ok(path)
    }

    /// Speed at arc length `s`, m/s.
    pub fn speed_at(&self, s_m: f64) -> f64 {
        let [lo, hi] = self.speed;
        let w = 0.5 + 0.5 * (TAU * s_m / self.speed_wavelength_m + self.speed_phase).sin();
        lo + (hi - lo) * w
    }

    /// Loop length, metres.
    pub fn length_m(&self) -> f64 {
        self.length_m
    }

    /// Time for one loop, seconds.
    pub fn period_s(&self) -> f64 {
        self.period_s
    }

    fn point_at_s(&self, s_m: f64) -> [f64; 2] {
        let m = self.xy.len();
        let s = s_m.rem_euclid(self.length_m);
        let g = s / self.length_m * m as f64;
        let k = (g.floor() as usize).min(m - 1);
        let f = g - k as f64;
        let (a, b) = (self.xy[k], self.xy[(k + 1) % m]);
        [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])]
    }

    /// Pose at arc length `s` (wraps around the loop).
    pub fn pose_at_s(&self, s_m: f64) -> PathPose {
        // Heading from a centred difference over ±0.3 m: smooth across polyline kinks.
        let a = self.point_at_s(s_m - 0.3);
        let b = self.point_at_s(s_m + 0.3);
        PathPose {
            xy: self.point_at_s(s_m),
            yaw: (b[1] - a[1]).atan2(b[0] - a[0]),
            s_m,
            speed_m_s: self.speed_at(s_m.rem_euclid(self.length_m)),
        }
    }

    /// Arc length reached at time `t_s` (loops repeat; negative times run backwards).
    pub fn s_at_time(&self, t_s: f64) -> f64 {
        let loops = (t_s / self.period_s).floor();
        let tr = t_s - loops * self.period_s;
        let m = self.xy.len();
        let k = self.time_s.partition_point(|&t| t <= tr).clamp(1, m) - 1;
        let step = self.length_m / m as f64;
        let dt = self.time_s[k + 1] - self.time_s[k];
        let f = ((tr - self.time_s[k]) / dt).clamp(0.0, 1.0);
        loops * self.length_m + (k as f64 + f) * step
    }

    /// Pose at time `t_s`.
    pub fn pose_at_time(&self, t_s: f64) -> PathPose {
        self.pose_at_s(self.s_at_time(t_s))
    }

    /// Smallest distance from (x, y) to the path, metres (exact to the polyline).
    pub fn distance_to(&self, x: f64, y: f64) -> f64 {
        let m = self.xy.len();
        let mut best = f64::INFINITY;
        for k in 0..m {
            let a = self.xy[k];
            let b = self.xy[(k + 1) % m];
            let (ex, ey) = (b[0] - a[0], b[1] - a[1]);
            let l2 = ex * ex + ey * ey;
            let f = (((x - a[0]) * ex + (y - a[1]) * ey) / l2.max(1e-18)).clamp(0.0, 1.0);
            let d = (x - a[0] - f * ex).hypot(y - a[1] - f * ey);
            best = best.min(d);
        }
        best
    }

    /// The stored polyline (x, y), metres, `0.05 m` apart.
    pub fn points(&self) -> &[[f64; 2]] {
        &self.xy
    }
}

fn cumulative(p: &[[f64; 2]]) -> (Vec<f64>, f64) {
    let n = p.len();
    let mut s = Vec::with_capacity(n);
    let mut acc = 0.0;
    for k in 0..n {
        s.push(acc);
        let b = p[(k + 1) % n];
        acc += (b[0] - p[k][0]).hypot(b[1] - p[k][1]);
    }
    (s, acc)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn time_parametrisation_integrates_the_speed_profile() {
        let desc = PathDesc::default();
        let path = RobotPath::build(&desc, 3, [40.0, 40.0], 3.0).unwrap();
        // Distance covered over 10 s equals ∫ v dt; with v in [0.3, 0.8] m/s it lies in [3, 8] m.
        let d = path.s_at_time(10.0) - path.s_at_time(0.0);
        assert!((3.0..=8.0).contains(&d), "{d}");
        // Central-difference speed matches the profile to O(dt²).
        let (t, dt) = (17.3, 0.01);
        let v = (path.s_at_time(t + dt) - path.s_at_time(t - dt)) / (2.0 * dt);
        let s = path.s_at_time(t);
        assert!(
            (v - path.speed_at(s)).abs() < 1e-3,
            "{v} vs {}",
            path.speed_at(s)
        );
        // One loop later the pose repeats.
        let (a, b) = (
            path.pose_at_time(5.0),
            path.pose_at_time(5.0 + path.period_s()),
        );
        assert!((a.xy[0] - b.xy[0]).abs() < 1e-6 && (a.xy[1] - b.xy[1]).abs() < 1e-6);
        assert!(path.distance_to(a.xy[0], a.xy[1]) < 1e-6);
    }
}
