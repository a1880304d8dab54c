//! Local support-surface maps over overlapping time windows (reference notes A5–A6).

use serde::{Deserialize, Serialize};
use spf_types::Stamp;

use crate::error::{GpError, Result, check_positive};
use crate::surface::{SupportSurface, TiledGpConfig};

/// Time windows of footholds, one map each.
///
/// Defaults: 50 s windows every 25 s (50 % overlap) — the reference's 20 000 samples every
/// 10 000 at 400 Hz (notes A5).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WindowConfig {
    /// Window length, seconds.
    pub window_s: f64,
    /// Time between window starts, seconds (≤ `window_s`).
    pub step_s: f64,
}

impl Default for WindowConfig {
    fn default() -> Self {
        WindowConfig {
            window_s: 50.0,
            step_s: 25.0,
        }
    }
}

impl WindowConfig {
    /// Check the fields once.
    ///
    /// # Errors
    /// [`GpError::InvalidParameter`] for a non-positive length or step, or a step longer than
    /// the window (which would leave gaps).
    pub fn validate(&self) -> Result<()> {
        check_positive("window_s", self.window_s, "finite and > 0 s")?;
        check_positive("step_s", self.step_s, "finite and > 0 s")?;
        if self.step_s > self.window_s {
            return Err(GpError::InvalidParameter {
                name: "step_s",
                value: self.step_s,
                expected: "<= window_s (no gaps between windows)",
            });
        }
        if self.step_s < 1e-3 {
            return Err(GpError::InvalidParameter {
                name: "step_s",
                value: self.step_s,
                expected: ">= 1 ms",
            });
        }
        Ok(())
    }
}

/// The support surface of one time window.
#[derive(Debug, Clone, PartialEq)]
pub struct LocalMap {
    /// First instant of the window.
    pub start: Stamp,
    /// End of the window: exclusive, except for the last window, which runs to (and includes)
    /// the last foothold.
    pub end: Stamp,
    /// Footholds in the window.
    pub footholds: usize,
    /// The surface; its map's stamp is `start`.
    pub surface: SupportSurface,
}

/// One support surface per time window, plus the rule that picks the map for a camera frame.
#[derive(Debug, Clone, PartialEq)]
pub struct LocalMaps {
    /// Maps in order of their window start; windows without footholds are left out.
    pub maps: Vec<LocalMap>,
}

impl LocalMaps {
    /// Split footholds `(stamp, [x, y, z])` (metres in `tiled.frame_id`, any order) into windows
    /// and build a surface for each.
    ///
    /// Windows start at `t0 + k·step` (`t0` = earliest foothold) for `k = 0, 1, …` while a full
    /// window still ends before the last foothold; the last window is stretched to the last
    /// foothold (as the reference does, notes A5). A recording shorter than one window gives a
    /// single window over everything (where the reference fails).
    ///
    /// # Errors
    /// [`GpError::NoFootholds`] for an empty input, plus the errors of
    /// [`WindowConfig::validate`] and [`SupportSurface::build`].
    pub fn build(
        footholds: &[(Stamp, [f64; 3])],
        window: &WindowConfig,
        tiled: &TiledGpConfig,
    ) -> Result<Self> {
        window.validate()?;
        tiled.validate()?;
        if footholds.is_empty() {
            return Err(GpError::NoFootholds { what: "local maps" });
        }
        let mut sorted: Vec<(Stamp, [f64; 3])> = footholds.to_vec();
        sorted.sort_by_key(|f| f.0);
        let t0 = sorted[0].0.ns();
        let t_last = sorted[sorted.len() - 1].0.ns();
        let window_ns = (window.window_s * 1e9).round() as i64;
        let step_ns = (window.step_s * 1e9).round() as i64;

        let mut bounds: Vec<(i64, i64)> = Vec::new();
        let mut start = t0;
        loop {
            bounds.push((start, start + window_ns));
            let next = start + step_ns;
            if next + window_ns >= t_last {
                break;
            }
            start = next;
        }
        if let Some(last) = bounds.last_mut() {
            last.1 = t_last;
        }

        let mut maps = Vec::with_capacity(bounds.len());
        let n_windows = bounds.len();
        for (w, &(s, e)) in bounds.iter().enumerate() {
            let is_last = w + 1 == n_windows;
            let lo = sorted.partition_point(|f| f.0.ns() < s);
            let hi = if is_last {
                sorted.len()
            } else {
                sorted.partition_point(|f| f.0.ns() < e)
            };
            if lo >= hi {
                continue;
            }
            let pts: Vec<[f64; 3]> = sorted[lo..hi].iter().map(|f| f.1).collect();
            let mut surface = SupportSurface::build(&pts, tiled)?;
            surface.map.stamp = Stamp(s);
            maps.push(LocalMap {
                start: Stamp(s),
                end: Stamp(e),
                footholds: hi - lo,
                surface,
            });
        }
        Ok(LocalMaps { maps })
    }

    /// The map for a camera frame at `t`: the window that started most recently at or before
    /// `t` (reference notes A5.6). It contains `t` and the 25–50 s of footholds *after* it, i.e.
    /// the ground the forward camera sees. Before the first window: the first map. `None` only
    /// when there are no maps.
    pub fn map_for(&self, t: Stamp) -> Option<&LocalMap> {
        let k = self.maps.partition_point(|m| m.start <= t);
        self.maps.get(k.saturating_sub(1))
    }

    /// Number of maps.
    pub fn len(&self) -> usize {
        self.maps.len()
    }

    /// `true` when there are no maps.
    pub fn is_empty(&self) -> bool {
        self.maps.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Footholds every 0.5 s from t = 0 to `end_s`, walking along +x at 0.5 m/s on a plane
    /// z = 0.1 x.
    fn walk(end_s: f64) -> Vec<(Stamp, [f64; 3])> {
        let n = (end_s / 0.5).round() as usize;
        (0..=n)
            .map(|i| {
                let t = i as f64 * 0.5;
                let x = 0.5 * t;
                let y = if i % 2 == 0 { 0.15 } else { -0.15 };
                (Stamp::from_secs_f64(t), [x, y, 0.1 * x])
            })
            .collect()
    }

    #[test]
    fn windows_overlap_by_half_and_the_last_is_stretched() -> Result<()> {
        // 0..=120 s, 50 s windows every 25 s: starts 0, 25, 50 (50 + 50 < 120), then 75 would end
        // at 125 ≥ 120, so the 50 s window is the last and runs to 120 s.
        let maps = LocalMaps::build(
            &walk(120.0),
            &WindowConfig::default(),
            &TiledGpConfig::default(),
        )?;
        let starts: Vec<f64> = maps.maps.iter().map(|m| m.start.as_secs_f64()).collect();
        assert_eq!(starts, vec![0.0, 25.0, 50.0]);
        assert_eq!(maps.maps[0].end, Stamp::from_secs_f64(50.0));
        assert_eq!(maps.maps[2].end, Stamp::from_secs_f64(120.0));
        // Window [0, 50): samples at 0, 0.5, …, 49.5 → 100 footholds; last window [50, 120]: 141.
        assert_eq!(maps.maps[0].footholds, 100);
        assert_eq!(maps.maps[2].footholds, 141);
        assert_eq!(maps.maps[1].surface.map.stamp, Stamp::from_secs_f64(25.0));
        Ok(())
    }

    #[test]
    fn short_recording_gives_one_window() -> Result<()> {
        let maps = LocalMaps::build(
            &walk(10.0),
            &WindowConfig::default(),
            &TiledGpConfig::default(),
        )?;
        assert_eq!(maps.len(), 1);
        assert_eq!(maps.maps[0].footholds, 21);
        Ok(())
    }

    #[test]
    fn map_for_picks_the_latest_window_started() -> Result<()> {
        let maps = LocalMaps::build(
            &walk(120.0),
            &WindowConfig::default(),
            &TiledGpConfig::default(),
        )?;
        let pick = |s: f64| {
            maps.map_for(Stamp::from_secs_f64(s))
                .map(|m| m.start.as_secs_f64())
        };
        assert_eq!(pick(-5.0), Some(0.0));
        assert_eq!(pick(0.0), Some(0.0));
        assert_eq!(pick(24.9), Some(0.0));
        assert_eq!(pick(25.0), Some(25.0));
        assert_eq!(pick(60.0), Some(50.0));
        assert_eq!(pick(500.0), Some(50.0));
        Ok(())
    }

    #[test]
    fn bad_windows_are_rejected() {
        let cfg = TiledGpConfig::default();
        let w = WindowConfig {
            window_s: 10.0,
            step_s: 20.0,
        };
        assert!(matches!(
            LocalMaps::build(&walk(30.0), &w, &cfg),
            Err(GpError::InvalidParameter { name: "step_s", .. })
        ));
        assert!(matches!(
            LocalMaps::build(&[], &WindowConfig::default(), &cfg),
            Err(GpError::NoFootholds { .. })
        ));
    }
}
