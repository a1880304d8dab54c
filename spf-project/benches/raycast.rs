//! One 540×720 equidistant label image ray-cast against a 20 m × 20 m map at 0.1 m: the default
//! rasteriser (with and without the per-camera ray table and surface preparation), the per-ray
//! DDA, and the peer, parry3d 0.31's `HeightField::cast_local_ray`, on the same rays (rayon
//! over rows). Run: `cargo bench -p spf-project --bench raycast`.
//!
//! On a shared machine wall-clock times swing with the load; `SPF_CPU_TIME=1 cargo bench -p
//! spf-project --bench raycast` instead prints the CPU time per image on one rayon thread
//! (from `/proc/thread-self/stat`, 10 ms ticks, averaged over 10–40 images) and exits;
//! `SPF_CPU_TIME=raster` (or `dda`, `parry`, `rays`) times that one alone, `SPF_CPU_TIME_IMAGES=N` over
//! N images (e.g. 1 under `valgrind --tool=cachegrind`, whose instruction counts do not depend
//! on the machine's load).

mod common;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use nalgebra::Vector3;
use parry3d::math::Vector;
use parry3d::query::{Ray, RayCast};
use parry3d::shape::HeightField;
use parry3d::utils::Array2;
use rayon::prelude::*;
use spf_project::{
    PixelRays, RaycastConfig, RaycastMethod, SupportSurface, raycast_support, raycast_support_with,
};
use spf_types::{GridMap, Isometry};

/// parry's height field with vertices at the cell centres, and its centre in map coordinates.
fn parry_field(map: &GridMap) -> (HeightField, [f64; 2]) {
    let e = map.layer("elevation").expect("layer");
    let (rows, cols) = (map.rows, map.cols);
    let mut data = vec![0.0f32; rows * cols];
    for r in 0..rows {
        for c in 0..cols {
            data[r + c * rows] = e[r * cols + c];
        }
    }
    let res = map.resolution_m;
    let scale = Vector::new(
        ((cols - 1) as f64 * res) as f32,
        1.0,
        ((rows - 1) as f64 * res) as f32,
    );
    let first = map.cell_center(0, 0);
    let centre = [
        first[0] + 0.5 * (cols - 1) as f64 * res,
        first[1] + 0.5 * (rows - 1) as f64 * res,
    ];
    (
        HeightField::new(Array2::new(rows, cols, data), scale),
        centre,
    )
}

/// Range image (0 = no hit) from parry, same rays and maximum range.
fn parry_image(
    hf: &HeightField,
    centre: [f64; 2],
    rays: &PixelRays,
    pose: &Isometry,
    max_range_m: f64,
) -> Vec<f32> {
    let w = rays.width as usize;
    let o = pose.translation.vector;
    let origin = Vector::new(
        (o.x - centre[0]) as f32,
        o.z as f32,
        (o.y - centre[1]) as f32,
    );
    let mut out = vec![0.0f32; rays.rays_cam.len()];
    out.par_chunks_mut(w)
        .zip(rays.rays_cam.par_chunks(w))
        .for_each(|(out_row, ray_row)| {
            for (px, ray) in out_row.iter_mut().zip(ray_row) {
                let Some(d) = ray else { continue };
                let d = pose.rotation * Vector3::new(d[0], d[1], d[2]);
                let r = Ray::new(origin, Vector::new(d.x as f32, d.z as f32, d.y as f32));
                if let Some(t) = hf.cast_local_ray(&r, max_range_m as f32, true) {
                    *px = t;
                }
            }
        });
    out
}

fn bench(c: &mut Criterion) {
    let camera = common::fisheye();
    let map = common::terrain();
    let pose = common::world_from_cam(&map);
    let config = RaycastConfig::default();
    let dda = RaycastConfig {
        method: RaycastMethod::Dda,
        ..RaycastConfig::default()
    };
    let rays = PixelRays::new(&camera);
    let surface = SupportSurface::from_grid_map(&map, "elevation", "variance").expect("surface");
    let (hf, centre) = parry_field(&map);

    // Agreement on this image (printed once).
    let ours = raycast_support_with(&surface, &pose, &rays, &config).expect("label");
    let walked = raycast_support_with(&surface, &pose, &rays, &dda).expect("label");
    let worst_dda = ours
        .range_m
        .data
        .iter()
        .zip(&walked.range_m.data)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    eprintln!(
        "raster vs dda: same outcome counts: {}, max |Δrange| = {worst_dda:.2e} m",
        ours.report == walked.report
    );
    let theirs = parry_image(&hf, centre, &rays, &pose, config.max_range_m);
    let (mut both, mut differ, mut worst) = (0usize, 0usize, 0.0f32);
    for (&a, &b) in ours.range_m.data.iter().zip(&theirs) {
        match (a > 0.0, b > 0.0) {
            (true, true) => {
                both += 1;
                worst = worst.max((a - b).abs());
            }
            (false, false) => {}
            _ => differ += 1,
        }
    }
    eprintln!(
        "raycast agreement: {} hits ({} valid), {both} hit by both, {differ} pixels hit by one \
         only, max |Δrange| = {worst:.2e} m; report {:?}",
        ours.report.hits, ours.report.valid, ours.report
    );

    if std::env::var_os("SPF_CPU_TIME").is_some() {
        let cpu = || -> f64 {
            let stat = std::fs::read_to_string("/proc/thread-self/stat").unwrap();
            let f: Vec<&str> = stat
                .rsplit(')')
                .next()
                .unwrap()
                .split_whitespace()
                .collect();
            (f[11].parse::<f64>().unwrap() + f[12].parse::<f64>().unwrap()) / 100.0
        };
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        pool.install(|| {
            // SPF_CPU_TIME=dda (or parry, rays) times that one only.
            let only = std::env::var("SPF_CPU_TIME").unwrap_or_default();
            let names = ["raster", "dda", "parry", "rays"];
            for (name, which) in [("raster", 3), ("dda", 0), ("parry", 1), ("rays", 2)] {
                if names.contains(&only.as_str()) && only != name {
                    continue;
                }
                let n = std::env::var("SPF_CPU_TIME_IMAGES")
                    .ok()
                    .and_then(|v| v.parse().ok())
                    .unwrap_or(if which == 1 { 10 } else { 40 });
                let t0 = cpu();
                for _ in 0..n {
                    match which {
                        0 => {
                            std::hint::black_box(
                                raycast_support_with(&surface, &pose, &rays, &dda).unwrap(),
                            );
                        }
                        3 => {
                            std::hint::black_box(
                                raycast_support_with(&surface, &pose, &rays, &config).unwrap(),
                            );
                        }
                        1 => {
                            std::hint::black_box(parry_image(
                                &hf,
                                centre,
                                &rays,
                                &pose,
                                config.max_range_m,
                            ));
                        }
                        _ => {
                            std::hint::black_box(PixelRays::new(&camera));
                        }
                    }
                }
                eprintln!(
                    "{name}: {:.1} ms CPU per image (1 thread)",
                    (cpu() - t0) / n as f64 * 1e3
                );
            }
        });
        std::process::exit(0);
    }
    let pixels = u64::from(camera.width()) * u64::from(camera.height());
    let mut group = c.benchmark_group("raycast_540x720_equidistant_20m_map");
    group.throughput(Throughput::Elements(pixels));
    group.sample_size(20);
    group.bench_function("raster_prepared_rays_and_surface", |b| {
        b.iter(|| raycast_support_with(&surface, &pose, &rays, &config).expect("label"))
    });
    group.bench_function("raster_from_scratch", |b| {
        b.iter(|| raycast_support(&map, &pose, &camera, &config).expect("label"))
    });
    group.bench_function("dda_prepared_rays_and_surface", |b| {
        b.iter(|| raycast_support_with(&surface, &pose, &rays, &dda).expect("label"))
    });
    group.bench_function("parry3d_heightfield", |b| {
        b.iter(|| parry_image(&hf, centre, &rays, &pose, config.max_range_m))
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
