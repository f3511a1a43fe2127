//! Throughput of the time step (particle-steps per second) and cost of
//! building the operators, in 1D and 2D.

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

criterion_group!(benches, steps, build);
criterion_main!(benches);
