//! `cargo run --release -p spf-sim --example preview -- WORLD T_S OUT_DIR [SCALE]`: render one
//! frame and scan of a world at time T_S, write the preview PNGs, print timings and the raw
//! LiDAR error against the true support surface (paper Table I protocol, pixels within 5 m).

use std::time::Instant;

/// CPU time of this process (all threads), seconds, from /proc/self/stat (Linux; 0 elsewhere).
fn cpu_s() -> f64 {
    let Ok(stat) = std::fs::read_to_string("/proc/self/stat") else {
        return 0.0;
    };
    let fields: Vec<&str> = stat
        .rsplit(')')
        .next()
        .unwrap_or("")
        .split_whitespace()
        .collect();
    let ticks: f64 = fields.get(11..13).map_or(0.0, |f| {
        f.iter().filter_map(|v| v.parse::<f64>().ok()).sum()
    });
    ticks / 100.0
}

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
    if let Some(r) = std::env::var("SPF_SIM_BLADE_RANGE_M")
        .ok()
        .and_then(|v| v.parse().ok())
    {
        cfg.camera.blade_range_m = r;
    }
    let sim = Simulation::new(world, cfg)?;
    let (mut rmse_all, mut n_all) = (0.0, 0usize);
    for &t in &times {
        let (t1, c1) = (Instant::now(), cpu_s());
        let frame = sim.render_camera(t);
        let (dt_cam, cpu_cam) = (t1.elapsed().as_secs_f64(), cpu_s() - c1);
        let (t2, c2) = (Instant::now(), cpu_s());
        let scan = sim.lidar_scan(t);
        let (dt_scan, cpu_scan) = (t2.elapsed().as_secs_f64(), cpu_s() - c2);
        let (rmse, rel, n) = sim.raw_lidar_support_error(&frame, &scan, t, 5.0);
        let st = sim.robot_state(t);
        println!(
            "{world_name} t={t:.1}s camera {:.1} ms (cpu {:.0} ms), scan {:.1} ms (cpu {:.0} ms, {} returns), raw lidar vs support: RMSE {rmse:.3} m, REL {rel:.3}, n={n}; base z {:.2}, contacts {:?}, ik {}",
            1e3 * dt_cam,
            1e3 * cpu_cam,
            1e3 * dt_scan,
            1e3 * cpu_scan,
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
