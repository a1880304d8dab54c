use serde::{Deserialize, Serialize};

/// A point in time: signed integer nanoseconds since the recording's clock epoch (ROS time).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default, Serialize, Deserialize,
)]
pub struct Stamp(pub i64);

impl Stamp {
    /// From ROS `builtin_interfaces/Time` (`sec`, `nanosec`).
    pub fn from_sec_nsec(sec: i64, nanosec: u32) -> Self {
        Stamp(sec * 1_000_000_000 + i64::from(nanosec))
    }

    /// From seconds (rounded to the nearest nanosecond).
    pub fn from_secs_f64(secs: f64) -> Self {
        Stamp((secs * 1e9).round() as i64)
    }

    /// Nanoseconds.
    pub fn ns(self) -> i64 {
        self.0
    }

    /// Seconds as f64.
    pub fn as_secs_f64(self) -> f64 {
        self.0 as f64 * 1e-9
    }

    /// Split into ROS (`sec`, `nanosec`), `nanosec` in [0, 1e9).
    pub fn to_sec_nsec(self) -> (i64, u32) {
        (
            self.0.div_euclid(1_000_000_000),
            self.0.rem_euclid(1_000_000_000) as u32,
        )
    }

    /// `self - earlier` in seconds.
    pub fn secs_since(self, earlier: Stamp) -> f64 {
        (self.0 - earlier.0) as f64 * 1e-9
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sec_nsec_round_trip_including_negative_times() {
        for ns in [0i64, 1, 999_999_999, 1_000_000_000, -1, -1_500_000_000] {
            let (s, n) = Stamp(ns).to_sec_nsec();
            assert_eq!(Stamp::from_sec_nsec(s, n), Stamp(ns));
        }
    }
}
