use spf_sim::{SimConfig, Simulation, World, WorldDesc};
fn main() {
    let w = std::env::args().nth(1).unwrap();
    let seed: u64 = std::env::args().nth(2).unwrap().parse().unwrap();
    let mut desc = WorldDesc::load(&w).unwrap();
    desc.seed = desc.seed.wrapping_add(seed);
    let sim = Simulation::new(
        World::build(&desc).unwrap(),
        SimConfig {
            seed,
            ..Default::default()
        },
    )
    .unwrap();
    let mut bad = 0;
    let mut first = None;
    for k in 0..16000 {
        let t = k as f64 / 400.0;
        if sim.robot_state(t).joint_positions.is_none() {
            bad += 1;
            first.get_or_insert(t);
        }
    }
    let s = sim.robot_state(0.0);
    println!(
        "{w} seed {seed}: {bad}/16000 IK failures, first at {first:?}; feet_base {:?}",
        s.feet_base
    );
}
