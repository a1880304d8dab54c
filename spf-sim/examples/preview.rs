//! `cargo run --release -p spf-sim --example preview -- WORLD T_S OUT_DIR [SCALE]`: render one
//! frame and scan of a world at time T_S, write the preview PNGs, print timings and the raw
//! LiDAR error against the true support surface (paper Table I protocol, pixels within 5 m).

use std::time::Instant;

use spf_sim::{SimConfig, Simulation, World, preview::write_preview};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let world_name = args.get(1).map_or("meadow", String::as_str);
    let times: Vec<f64> = args
        .get(2)
        .map_or("10", String::as_str)
        .split(',')
        .map(|s| s.parse())
        .collect::<Result<_, _>>()?;
    let out = std::path::PathBuf::from(args.get(3).map_or("/tmp/sim-preview", String::as_str));
    let scale: f64 = args.get(4).map_or(Ok(1.0), |s| s.parse())?;
    let t0 = Instant::now();
    let world = World::preset(world_name)
        .or_else(|_| World::build(&spf_sim::WorldDesc::load(world_name)?))?;
    println!(
        "built {world_name} in {:.2} s ({} obstacles)",
        t0.elapsed().as_secs_f64(),
        world.obstacles().len()
    );
    let mut cfg = SimConfig::default();
    cfg.camera.width = (720.0 * scale) as u32;
    cfg.camera.height = (540.0 * scale) as u32;
    let sim = Simulation::new(world, cfg)?;
    let (mut rmse_all, mut n_all) = (0.0, 0usize);
    for &t in &times {
        let t1 = Instant::now();
        let frame = sim.render_camera(t);
        let dt_cam = t1.elapsed().as_secs_f64();
        let t2 = Instant::now();
        let scan = sim.lidar_scan(t);
        let dt_scan = t2.elapsed().as_secs_f64();
        let (rmse, rel, n) = sim.raw_lidar_support_error(&frame, &scan, t, 5.0);
        let st = sim.robot_state(t);
        println!(
            "{world_name} t={t:.1}s camera {:.1} ms, scan {:.1} ms ({} returns), raw lidar vs support: RMSE {rmse:.3} m, REL {rel:.3}, n={n}; base z {:.2}, contacts {:?}, ik {}",
            1e3 * dt_cam,
            1e3 * dt_scan,
            scan.finite_count(),
            st.odom_from_base.translation.z,
            st.contact,
            st.joint_positions.is_some()
        );
        if n > 0 {
            rmse_all += rmse * rmse * n as f64;
            n_all += n;
        }
        write_preview(
            &sim,
            &frame,
            &scan,
            t,
            &out,
            &format!("{world_name}_t{t:05.1}"),
        )?;
    }
    if n_all > 0 {
        println!(
            "{world_name}: pooled raw RMSE {:.3} m over {n_all} points",
            (rmse_all / n_all as f64).sqrt()
        );
    }
    Ok(())
}
