//! A seeded synthetic trot: foot contact-point trajectories with known stance phases and ground
//! heights, for tests, benchmarks and simulator smoke checks.
//!
//! The base walks along +x at constant speed over a gently sloped, undulating ground
//! `z = slope·x + a·sin(2π x / λ)`. Each foot cycles through stance (fixed on the ground at the
//! point under its nominal offset at mid-stance) and swing (smoothstep in xy, a half-sine arc of
//! `step_height_m` on top of the linear height change). Diagonal pairs LF+RH and RF+LH are half a
//! period apart (trot). Gaussian noise is added to every coordinate of every sample.

use spf_types::Stamp;

use crate::{FootTrajectories, FootTrajectory, FootholdError, Leg, Result};

/// Parameters of [`synthetic_trot`]. `Default`: 10 s at 400 Hz, ANYmal-like trot
/// (0.8 s period, duty factor 0.6, 0.5 m/s, 10 cm steps), 1 mm noise, 2 % slope plus a 1.5 cm,
/// 6 m undulation — terrain gentle enough for the paper's rule (whose big-window mean must stay
/// above the stance heights).
#[derive(Debug, Clone, PartialEq)]
pub struct SyntheticTrotConfig {
    /// Length of the recording, s.
    pub duration_s: f64,
    /// Sample rate, Hz.
    pub rate_hz: f64,
    /// Uniform stamp jitter ±, s (must be < half the sample period so stamps stay sorted).
    pub stamp_jitter_s: f64,
    /// Gait period, s.
    pub gait_period_s: f64,
    /// Fraction of the period each foot is in stance.
    pub duty_factor: f64,
    /// Base speed along +x, m/s.
    pub speed_mps: f64,
    /// Swing apex above the straight line between footholds, m.
    pub step_height_m: f64,
    /// Standard deviation of the per-coordinate Gaussian noise, m.
    pub noise_m: f64,
    /// Ground slope along x (rise over run).
    pub slope: f64,
    /// Amplitude of the ground undulation, m.
    pub undulation_amplitude_m: f64,
    /// Wavelength of the ground undulation along x, m.
    pub undulation_wavelength_m: f64,
    /// Seed of the noise and jitter generator.
    pub seed: u64,
}

impl Default for SyntheticTrotConfig {
    fn default() -> Self {
        Self {
            duration_s: 10.0,
            rate_hz: 400.0,
            stamp_jitter_s: 0.0,
            gait_period_s: 0.8,
            duty_factor: 0.6,
            speed_mps: 0.5,
            step_height_m: 0.10,
            noise_m: 0.001,
            slope: 0.02,
            undulation_amplitude_m: 0.015,
            undulation_wavelength_m: 6.0,
            seed: 7,
        }
    }
}

impl SyntheticTrotConfig {
    /// Ground height at `(x, y)` in the odom frame, m.
    pub fn ground_height_m(&self, x: f64, _y: f64) -> f64 {
        self.slope * x
            + self.undulation_amplitude_m
                * (std::f64::consts::TAU * x / self.undulation_wavelength_m).sin()
    }

    /// Nominal foot position under the base (x forward, y left), m.
    pub fn foot_offset_m(leg: Leg) -> [f64; 2] {
        [0.45 * leg.x_sign(), 0.3 * leg.y_sign()]
    }

    /// Trot phase offset of `leg` as a fraction of the period (LF, RH: 0; RF, LH: 0.5).
    pub fn phase_offset(leg: Leg) -> f64 {
        match leg {
            Leg::LF | Leg::RH => 0.0,
            Leg::RF | Leg::LH => 0.5,
        }
    }

    /// Noise-free contact point of `leg` at time `t_s` (s from the start) and whether the foot is
    /// in stance.
    pub fn foot_at(&self, leg: Leg, t_s: f64) -> ([f64; 3], bool) {
        let period = self.gait_period_s;
        let phi = Self::phase_offset(leg);
        let c = t_s / period + phi;
        let k = c.floor();
        let p = c - k;
        let foothold = |cycle: f64| {
            let t_mid = (cycle + self.duty_factor / 2.0 - phi) * period;
            let [ox, oy] = Self::foot_offset_m(leg);
            let x = self.speed_mps * t_mid + ox;
            [x, oy, self.ground_height_m(x, oy)]
        };
        let a = foothold(k);
        if p < self.duty_factor {
            return (a, true);
        }
        let b = foothold(k + 1.0);
        let s = (p - self.duty_factor) / (1.0 - self.duty_factor);
        let smooth = s * s * (3.0 - 2.0 * s);
        let lerp = |i: usize| a[i] + smooth * (b[i] - a[i]);
        let lift = self.step_height_m * (std::f64::consts::PI * s).sin();
        ([lerp(0), lerp(1), lerp(2) + lift], false)
    }
}

/// Feet trajectories of a synthetic trot and the true stance flag of every sample.
#[derive(Debug, Clone)]
pub struct SyntheticTrot {
    /// Noisy contact-point trajectories (odom frame).
    pub feet: FootTrajectories,
    /// `in_contact[leg.index()][i]`: sample `i` of that foot is in stance.
    pub in_contact: [Vec<bool>; 4],
}

/// Generates the trot described by `config` (see the [module docs](self)); stamps start at
/// 1000 s. Same config (seed included) → identical output.
///
/// # Errors
/// [`FootholdError::InvalidParameter`] for a non-positive duration, rate, period, a duty factor
/// outside (0, 1), a negative noise or jitter ≥ half the sample period.
pub fn synthetic_trot(config: &SyntheticTrotConfig) -> Result<SyntheticTrot> {
    let positive = [
        ("duration_s", config.duration_s),
        ("rate_hz", config.rate_hz),
        ("gait_period_s", config.gait_period_s),
        ("undulation_wavelength_m", config.undulation_wavelength_m),
    ];
    for (name, value) in positive {
        if !(value.is_finite() && value > 0.0) {
            return Err(FootholdError::InvalidParameter {
                name,
                value,
                expected: "> 0 and finite",
            });
        }
    }
    if !(config.duty_factor > 0.0 && config.duty_factor < 1.0) {
        return Err(FootholdError::InvalidParameter {
            name: "duty_factor",
            value: config.duty_factor,
            expected: "in (0, 1)",
        });
    }
    if !(config.noise_m.is_finite() && config.noise_m >= 0.0) {
        return Err(FootholdError::InvalidParameter {
            name: "noise_m",
            value: config.noise_m,
            expected: ">= 0 m",
        });
    }
    if !(config.stamp_jitter_s >= 0.0 && config.stamp_jitter_s < 0.5 / config.rate_hz) {
        return Err(FootholdError::InvalidParameter {
            name: "stamp_jitter_s",
            value: config.stamp_jitter_s,
            expected: ">= 0 and < half the sample period",
        });
    }
    let n = (config.duration_s * config.rate_hz).floor() as usize;
    let mut rng = spf_types::rng::Rng::from_state(config.seed);
    let epoch_ns = 1_000_000_000_000_i64;
    let mut stamps = Vec::with_capacity(n);
    let mut times = Vec::with_capacity(n);
    for i in 0..n {
        let jitter = config.stamp_jitter_s * (2.0 * rng.uniform() - 1.0);
        let t = i as f64 / config.rate_hz + jitter;
        let stamp = Stamp(epoch_ns + (t * 1e9).round() as i64);
        times.push((stamp.ns() - epoch_ns) as f64 * 1e-9);
        stamps.push(stamp);
    }
    let mut feet = Vec::with_capacity(4);
    let mut in_contact: [Vec<bool>; 4] = Default::default();
    for leg in Leg::ALL {
        let mut points = Vec::with_capacity(n);
        for &t in &times {
            let (p, stance) = config.foot_at(leg, t);
            let noisy = [
                p[0] + config.noise_m * rng.normal(),
                p[1] + config.noise_m * rng.normal(),
                p[2] + config.noise_m * rng.normal(),
            ];
            points.push(noisy);
            in_contact[leg.index()].push(stance);
        }
        feet.push(FootTrajectory::new(leg, stamps.clone(), points)?);
    }
    let feet: [FootTrajectory; 4] = feet.try_into().expect("four legs");
    Ok(SyntheticTrot {
        feet: FootTrajectories {
            feet,
            skipped_without_pose: 0,
        },
        in_contact,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_output_and_stance_on_ground() {
        let cfg = SyntheticTrotConfig {
            duration_s: 4.0, // exactly 5 gait periods of 0.8 s: stance share = duty factor
            ..Default::default()
        };
        let a = synthetic_trot(&cfg).unwrap();
        let b = synthetic_trot(&cfg).unwrap();
        assert_eq!(a.feet, b.feet);
        let c = synthetic_trot(&SyntheticTrotConfig {
            seed: 8,
            ..cfg.clone()
        })
        .unwrap();
        assert_ne!(a.feet, c.feet);
        // Noise-free stance points lie on the ground; the duty factor sets the stance share.
        let (p, stance) = cfg.foot_at(Leg::LF, 0.1);
        assert!(stance);
        assert_eq!(p[2], cfg.ground_height_m(p[0], p[1]));
        let share = a.in_contact[0].iter().filter(|&&s| s).count() as f64 / 1600.0;
        assert!((share - 0.6).abs() < 0.01, "{share}");
        assert!(
            synthetic_trot(&SyntheticTrotConfig {
                duty_factor: 1.0,
                ..cfg
            })
            .is_err()
        );
    }
}
