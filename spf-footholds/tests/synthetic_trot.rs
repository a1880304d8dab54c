//! End-to-end checks of the paper's foothold rule on a seeded synthetic trot
//! (`spf_footholds::synthetic`): precision, stance-phase recall, stance heights and
//! independence from the sample rate.

use spf_footholds::synthetic::{SyntheticTrotConfig, synthetic_trot};
use spf_footholds::{
    FootholdConfig, Leg, ReferenceFootholdConfig, StancePhase, detect_footholds,
    detect_footholds_reference, evaluate_against_truth, stance_phases,
};

/// Gap bridged when grouping foothold samples into stance phases (s): shorter than the 0.32 s
/// swing of the default trot, longer than a few samples lost to noise.
const MAX_GAP_S: f64 = 0.05;

fn phases_at(rate_hz: f64, seed: u64) -> (SyntheticTrotConfig, Vec<Vec<StancePhase>>) {
    let cfg = SyntheticTrotConfig {
        duration_s: 12.0,
        rate_hz,
        seed,
        ..Default::default()
    };
    let trot = synthetic_trot(&cfg).unwrap();
    let phases = Leg::ALL
        .iter()
        .map(|&leg| {
            let f = detect_footholds(trot.feet.foot(leg), &FootholdConfig::default()).unwrap();
            stance_phases(&f, MAX_GAP_S)
        })
        .collect();
    (cfg, phases)
}

#[test]
fn paper_rule_finds_every_stance_at_the_right_height() {
    let cfg = SyntheticTrotConfig {
        duration_s: 12.0,
        ..Default::default()
    };
    let trot = synthetic_trot(&cfg).unwrap();
    for leg in Leg::ALL {
        let footholds = detect_footholds(trot.feet.foot(leg), &FootholdConfig::default()).unwrap();
        let eval = evaluate_against_truth(&footholds, leg, &trot.in_contact[leg.index()]).unwrap();
        // 12 s / 0.8 s = 15 gait cycles, so 15 or 16 stance phases per foot, of which those cut
        // by the start or end of the recording are counted apart.
        assert!(
            eval.true_stance_phases + eval.clipped_stance_phases >= 15,
            "{leg:?} {eval:?}"
        );
        assert!(eval.true_stance_phases >= 14, "{leg:?} {eval:?}");
        assert_eq!(eval.recall, Some(1.0), "{leg:?} {eval:?}");
        // Swing samples never pass (the foot leaves the ground at ~0.8 m/s, i.e. > r_t within
        // W_S/2), so precision is ~1; allow 1 % for noise.
        assert!(eval.precision.unwrap() >= 0.99, "{leg:?} {eval:?}");
        // Most of each 0.48 s stance is found: all but ~W_S/2 at each end plus the lift-off ramp.
        let stance_samples = trot.in_contact[leg.index()].iter().filter(|&&c| c).count();
        assert!(
            eval.true_positive_samples as f64 >= 0.7 * stance_samples as f64,
            "{leg:?} {eval:?}"
        );

        // One detected phase per true phase, each at the true ground height (< 1 cm; noise of
        // 1 mm averages down to ~0.1 mm).
        let phases = stance_phases(&footholds, MAX_GAP_S);
        assert!(
            (eval.true_stance_phases..=eval.true_stance_phases + eval.clipped_stance_phases)
                .contains(&phases.len()),
            "{leg:?}"
        );
        for p in &phases {
            let [x, y, z] = p.mean_position_odom;
            let ground = cfg.ground_height_m(x, y);
            assert!(
                (z - ground).abs() < 0.01,
                "{leg:?} phase at x = {x:.3}: z {z:.4} vs {ground:.4}"
            );
        }
    }
}

#[test]
fn stance_phases_do_not_depend_on_the_rate() {
    let (_, slow) = phases_at(200.0, 11);
    let (_, fast) = phases_at(400.0, 12);
    for leg in Leg::ALL {
        let (a, b) = (&slow[leg.index()], &fast[leg.index()]);
        assert_eq!(
            a.len(),
            b.len(),
            "{leg:?}: {} phases at 200 Hz, {} at 400 Hz",
            a.len(),
            b.len()
        );
        for (p, q) in a.iter().zip(b) {
            // Boundaries agree to two 200 Hz periods (10 ms); positions to 3 mm (independent
            // 1 mm noise, averaged over ~60–120 samples).
            let ds = (p.start.ns() - q.start.ns()).abs();
            let de = (p.end.ns() - q.end.ns()).abs();
            assert!(
                ds <= 10_000_000 && de <= 10_000_000,
                "{leg:?}: {p:?} vs {q:?}"
            );
            for k in 0..3 {
                let d = (p.mean_position_odom[k] - q.mean_position_odom[k]).abs();
                assert!(d < 0.003, "{leg:?}: {p:?} vs {q:?}");
            }
        }
    }
}

#[test]
fn reference_mode_finds_the_stances_too() {
    // The authors' rule (min below the big-window mean, window at the sample's start) on the
    // same trot: it also finds every stance phase; its window-start positions are still stance
    // samples, but shifted by up to the 40-sample window, so precision is only checked loosely.
    let cfg = SyntheticTrotConfig {
        duration_s: 12.0,
        ..Default::default()
    };
    let trot = synthetic_trot(&cfg).unwrap();
    for leg in Leg::ALL {
        let f =
            detect_footholds_reference(trot.feet.foot(leg), &ReferenceFootholdConfig::default())
                .unwrap();
        let eval = evaluate_against_truth(&f, leg, &trot.in_contact[leg.index()]).unwrap();
        // Every stance phase but the partial ones at the two ends: RF/LH start with 0.08 s
        // (32 samples) of stance, shorter than the 40-sample window, and the last 41 samples
        // are never tested.
        assert!(
            eval.detected_stance_phases + 2 >= eval.true_stance_phases,
            "{leg:?} {eval:?}"
        );
        assert!(eval.precision.unwrap() >= 0.9, "{leg:?} {eval:?}");
    }
}
