//! Foothold extraction on a 10-minute, 400 Hz, four-foot synthetic trot (240 000 samples per
//! foot): the paper rule (windows in seconds; also on stamps with 0.1 ms of jitter) and the
//! reference-compatible mode. The Python peer `bench/reference_footholds.py` runs the authors'
//! algorithm on the same trajectory (exported by `examples/export_bench_trot.rs`); see
//! `bench/README.md`.

use criterion::{Criterion, criterion_group, criterion_main};
use spf_footholds::synthetic::{SyntheticTrotConfig, synthetic_trot};
use spf_footholds::{
    FootholdConfig, ReferenceFootholdConfig, detect_footholds, detect_footholds_reference,
    foothold_indices_into, reference_foothold_indices_into,
};

fn bench(c: &mut Criterion) {
    let trot = synthetic_trot(&SyntheticTrotConfig {
        duration_s: 600.0,
        ..Default::default()
    })
    .expect("valid synthetic config");
    let feet = &trot.feet.feet;
    let paper = FootholdConfig::default();
    let reference = ReferenceFootholdConfig::default();
    let mut group = c.benchmark_group("footholds_10min_400hz_4feet");
    group.sample_size(20);
    group.bench_function("paper_rule", |b| {
        b.iter(|| {
            feet.iter()
                .map(|f| detect_footholds(f, &paper).expect("valid").len())
                .sum::<usize>()
        })
    });
    group.bench_function("reference_mode", |b| {
        b.iter(|| {
            feet.iter()
                .map(|f| {
                    detect_footholds_reference(f, &reference)
                        .expect("long enough")
                        .len()
                })
                .sum::<usize>()
        })
    });
    // Index-only variants into reused buffers: what the detectors cost without materialising
    // 48-byte `Foothold`s (the reference mode emits ~490 000 of them here).
    let mut buffers: Vec<Vec<usize>> = vec![Vec::new(); 4];
    group.bench_function("paper_rule_indices", |b| {
        b.iter(|| {
            for (f, buf) in feet.iter().zip(&mut buffers) {
                foothold_indices_into(f, &paper, buf).expect("valid");
            }
            buffers.iter().map(Vec::len).sum::<usize>()
        })
    });
    // The same trot with 0.1 ms of uniform stamp jitter, as a real robot's joint states have:
    // with windows a whole number of periods wide, whether an edge moves then depends on the
    // sign of a jitter difference (see `src/edges.rs`).
    let jittered = synthetic_trot(&SyntheticTrotConfig {
        duration_s: 600.0,
        stamp_jitter_s: 1e-4,
        ..Default::default()
    })
    .expect("valid synthetic config");
    group.bench_function("paper_rule_indices_jitter_0.1ms", |b| {
        b.iter(|| {
            for (f, buf) in jittered.feet.feet.iter().zip(&mut buffers) {
                foothold_indices_into(f, &paper, buf).expect("valid");
            }
            buffers.iter().map(Vec::len).sum::<usize>()
        })
    });
    group.bench_function("reference_mode_indices", |b| {
        b.iter(|| {
            for (f, buf) in feet.iter().zip(&mut buffers) {
                reference_foothold_indices_into(f, &reference, buf).expect("long enough");
            }
            buffers.iter().map(Vec::len).sum::<usize>()
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
