//! Time synchronisation: nearest-stamp matching of streams with a tolerance, and resampling of a
//! stream to a fixed rate (the paper samples 10 Hz streams at 2 Hz).

use spf_types::Stamp;

/// Index of the stamp in `sorted` nearest to `t`, if within `tolerance` (ties go to the earlier).
pub fn nearest(sorted: &[Stamp], t: Stamp, tolerance: Stamp) -> Option<usize> {
    let i = sorted.partition_point(|s| *s < t);
    let mut best: Option<(usize, i64)> = None;
    for j in [i.checked_sub(1), Some(i)].into_iter().flatten() {
        if let Some(s) = sorted.get(j) {
            let d = (s.0 - t.0).abs();
            if d <= tolerance.0 && best.is_none_or(|(_, bd)| d < bd) {
                best = Some((j, d));
            }
        }
    }
    best.map(|(j, _)| j)
}

/// For each stamp of `reference`, the index of the nearest stamp in each of `others` (all sorted),
/// keeping only reference entries that have a match within `tolerance` in every other stream.
/// Returns (reference index, one index per other stream).
pub fn match_streams(
    reference: &[Stamp],
    others: &[&[Stamp]],
    tolerance: Stamp,
) -> Vec<(usize, Vec<usize>)> {
    reference
        .iter()
        .enumerate()
        .filter_map(|(i, &t)| {
            let m: Option<Vec<usize>> = others.iter().map(|o| nearest(o, t, tolerance)).collect();
            m.map(|m| (i, m))
        })
        .collect()
}

/// Pick samples of a sorted stream at a fixed rate: the first stamp, then at each multiple of
/// `1 / rate_hz` after it the nearest stamp within half a period (gaps leave holes, and a stamp is
/// never picked twice).
pub fn resample(sorted: &[Stamp], rate_hz: f64) -> Vec<usize> {
    let (Some(first), Some(last)) = (sorted.first(), sorted.last()) else {
        return Vec::new();
    };
    if !(rate_hz > 0.0 && rate_hz.is_finite()) {
        return Vec::new();
    }
    let period = 1e9 / rate_hz;
    let half = Stamp((period / 2.0) as i64);
    let mut out: Vec<usize> = Vec::new();
    let mut k = 0u64;
    loop {
        let t = Stamp(first.0 + (k as f64 * period).round() as i64);
        if t > Stamp(last.0 + half.0) {
            break;
        }
        if let Some(i) = nearest(sorted, t, half)
            && out.last() != Some(&i)
        {
            out.push(i);
        }
        k += 1;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stamps(ms: &[i64]) -> Vec<Stamp> {
        ms.iter().map(|m| Stamp(m * 1_000_000)).collect()
    }

    #[test]
    fn nearest_with_tolerance() {
        let s = stamps(&[0, 100, 200]);
        assert_eq!(nearest(&s, Stamp(140_000_000), Stamp(50_000_000)), Some(1));
        assert_eq!(nearest(&s, Stamp(160_000_000), Stamp(50_000_000)), Some(2));
        assert_eq!(nearest(&s, Stamp(260_000_000), Stamp(50_000_000)), None);
        assert_eq!(nearest(&[], Stamp(0), Stamp(1)), None);
    }

    #[test]
    fn resample_10hz_to_2hz() {
        // 10 Hz with jitter and a gap between 1.0 and 2.0 s.
        let s = stamps(&[
            0, 101, 199, 302, 398, 500, 601, 699, 800, 903, 1000, 2000, 2100, 2200, 2300, 2400,
            2500,
        ]);
        let picked: Vec<i64> = resample(&s, 2.0)
            .iter()
            .map(|&i| s[i].0 / 1_000_000)
            .collect();
        assert_eq!(picked, vec![0, 500, 1000, 2000, 2500]);
    }

    #[test]
    fn match_streams_drops_unmatched() {
        let cam = stamps(&[0, 100, 200, 300]);
        let lidar = stamps(&[5, 95, 310]);
        let m = match_streams(&cam, &[&lidar], Stamp(20_000_000));
        assert_eq!(m, vec![(0, vec![0]), (1, vec![1]), (3, vec![2])]);
    }
}
