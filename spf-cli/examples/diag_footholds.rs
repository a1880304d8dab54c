use spf_footholds::*;
use spf_io::Recording;
fn main() {
    let path = std::env::args().nth(1).unwrap();
    let rec = Recording::open(&path, &Default::default()).unwrap();
    let traj = foot_trajectories_with(
        &rec.joint_states,
        |t| rec.tf.lookup("odom", "base", t).ok(),
        &LegModel::default(),
    )
    .unwrap();
    let n = rec.topics["/gt/contact"].1 as usize;
    let truth: Vec<spf_types::JointState> = rec
        .load("/gt/contact", &(0..n).collect::<Vec<_>>())
        .unwrap();
    for leg in Leg::ALL {
        let t = traj.foot(leg);
        let fh = detect_footholds(t, &FootholdConfig::default()).unwrap();
        let mut det = vec![false; t.len()];
        for f in &fh {
            det[f.index] = true;
        }
        let c: Vec<bool> = truth
            .iter()
            .map(|m| m.position[leg.index()] > 0.5)
            .collect();
        let mut i = 0;
        while i < c.len() {
            if c[i] {
                let s = i;
                while i < c.len() && c[i] {
                    i += 1;
                }
                let hit = det[s..i].iter().any(|&d| d);
                let z = t.points_odom()[s][2];
                if !hit {
                    println!(
                        "{leg:?} missed stance {:.3}-{:.3}s ({} samples) z={z:.3}",
                        (s as f64) / 400.0,
                        (i as f64) / 400.0,
                        i - s
                    );
                }
            } else {
                i += 1;
            }
        }
        // height range inside stance
    }
}
