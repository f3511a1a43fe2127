//! Throughput of the time step (particle-steps per second) and cost of
//! building the operators, in 1D and 2D; the viscoplastic return of one
//! yielding stress point, closed form against bisection.

mod common;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use tsph_benches::{bar, block};
use tsph_core::Solver;

fn steps(c: &mut Criterion) {
    let mut g = c.benchmark_group("step");
    for n in [10_000usize, 100_000] {
        let mut s = Solver::new(bar(n)).expect("solver");
        g.throughput(Throughput::Elements(n as u64));
        g.bench_with_input(BenchmarkId::new("bar_1d_viscoplastic", n), &n, |b, _| {
            b.iter(|| s.step().expect("stable"))
        });
    }
    for plastic in [false, true] {
        common::block_step(&mut g, 101, 201, plastic);
    }
    g.finish();
}

fn build(c: &mut Criterion) {
    let mut g = c.benchmark_group("build");
    g.sample_size(10);
    g.bench_function("operators_2d_101x201", |b| {
        b.iter(|| Solver::new(block(101, 201, false)).expect("solver"))
    });
    g.finish();
}

/// `Perzyna::flow_implicit`'s increment for 1,000 yielding stress points
/// of the shear band's material (σY 5e5 Pa, H −8e6 Pa, γ 25 1/s, N 1,
/// floor 0.1; `k = 3G`, Δt 5.39e-5 s): trial stresses from just above the
/// current yield stress to 3 ×, accumulated strains from 0 to past the
/// floor. The closed form (what the step uses for N = 0 and 1) against the
/// bisection (every other exponent).
fn plastic_return(c: &mut Criterion) {
    use std::hint::black_box;
    use tsph_core::tsph_materials::Perzyna;
    let m = Perzyna::with_floor(5e5, -8e6, 25.0, 1.0, 0.1).expect("perzyna");
    let (k, dt) = (3.0 * 8e7 / 2.6, 5.39e-5);
    let points: Vec<(f64, f64)> = (0..1000)
        .map(|i| {
            let eq = 0.06 * (i % 40) as f64 / 39.0;
            let over = 1.0 + 2.0 * ((i * 37) % 1000) as f64 / 999.0 + 1e-6;
            (m.current_yield(eq) * over, eq)
        })
        .collect();
    let mut g = c.benchmark_group("return");
    g.throughput(Throughput::Elements(points.len() as u64));
    g.bench_function("closed_form", |b| {
        b.iter(|| {
            points
                .iter()
                .map(|&(f, eq)| {
                    m.closed_form_increment(black_box(f), eq, dt, k)
                        .expect("N = 1")
                })
                .sum::<f64>()
        })
    });
    g.bench_function("bisection", |b| {
        b.iter(|| {
            points
                .iter()
                .map(|&(f, eq)| m.bisected_increment(black_box(f), eq, dt, k))
                .sum::<f64>()
        })
    });
    g.finish();
}

criterion_group!(benches, steps, build, plastic_return);
criterion_main!(benches);
