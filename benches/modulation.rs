//! Batched modulate + project: the per-iteration trajectory work of the optimiser.
//! Target (issue 2): 256 candidates × 10 steps in ≤ 100 µs on one thread.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use slipmpc::{AccelerationBounds, GaussianBasis, Modulator, Real};
use std::hint::black_box;

/// Deterministic pseudo-random values in [-scale, scale] (no rand dependency in benches).
fn values<T: Real>(count: usize, seed: u64, scale: f64) -> Vec<T> {
    let mut state = seed.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
    (0..count)
        .map(|_| {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            let unit = (state >> 11) as f64 / (1_u64 << 53) as f64;
            T::from_f64((2.0 * unit - 1.0) * scale)
        })
        .collect()
}

fn bench_for<T: Real>(c: &mut Criterion, label: &str) {
    let basis = GaussianBasis::default();
    let reference: Vec<T> = values(basis.horizon() * 6, 1, 0.3);
    let observed: [T; 6] = [T::ZERO; 6];
    let bounds = AccelerationBounds::symmetric([T::from_f64(0.05); 6]);
    let (Ok(modulator), Ok(bounds)) = (Modulator::new(&basis, &reference), bounds) else {
        return;
    };
    let mut group = c.benchmark_group(format!("modulate_project_{label}"));
    for candidates in [64_usize, 256] {
        let weights: Vec<T> = values(candidates * modulator.weights_len(), 2, 0.2);
        let mut out = vec![T::ZERO; candidates * modulator.trajectory_len()];
        group.throughput(Throughput::Elements(candidates as u64));
        group.bench_with_input(
            BenchmarkId::from_parameter(candidates),
            &candidates,
            |b, _| {
                b.iter(|| {
                    let _ = modulator.modulate_batch_into(black_box(&weights), &mut out);
                    let _ = bounds.project_batch_in_place(&mut out, basis.horizon(), &observed);
                    black_box(&out);
                });
            },
        );
    }
    group.finish();

    // The two halves apart, at 256 candidates, to see where the time goes.
    let candidates = 256;
    let weights: Vec<T> = values(candidates * modulator.weights_len(), 2, 0.2);
    let mut out = vec![T::ZERO; candidates * modulator.trajectory_len()];
    c.bench_function(&format!("modulate_only_{label}/256"), |b| {
        b.iter(|| {
            let _ = modulator.modulate_batch_into(black_box(&weights), &mut out);
            black_box(&out);
        });
    });
    c.bench_function(&format!("project_only_{label}/256"), |b| {
        b.iter(|| {
            let _ = bounds.project_batch_in_place(black_box(&mut out), basis.horizon(), &observed);
        });
    });
}

fn modulate_project(c: &mut Criterion) {
    bench_for::<f32>(c, "f32");
    bench_for::<f64>(c, "f64");
}

criterion_group!(benches, modulate_project);
criterion_main!(benches);
