//! The long group: the 2D plane-strain step (elastic and viscoplastic)
//! and the operator build at 10⁵ and 10⁶ real particles, sizes that no
//! cache holds (`cargo bench -p tsph-benches --bench long`; about 10
//! minutes on a 2-core machine). The blocks have the shear band's aspect
//! (0.5 m × 1 m): 224 × 447 and 708 × 1413 particles.
//!
//! Under `cargo test --benches` (CI's smoke run, which runs each benchmark
//! once) the group runs at 10⁴ particles instead, and says so: the large
//! sets take minutes to build unoptimised.

mod common;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use tsph_benches::block;
use tsph_core::Solver;

/// The `(nx, ny)` of the group: 10⁵ and 10⁶ under `cargo bench`, 10⁴
/// under `cargo test --benches`.
fn sizes() -> Vec<(usize, usize)> {
    if std::env::args().any(|a| a == "--bench") {
        vec![(224, 447), (708, 1413)]
    } else {
        eprintln!(
            "long benches in test mode: 71 x 141 particles only (cargo bench --bench long runs 1e5 and 1e6)"
        );
        vec![(71, 141)]
    }
}

fn steps(c: &mut Criterion) {
    let mut g = c.benchmark_group("long_step");
    g.sample_size(10);
    for (nx, ny) in sizes() {
        for plastic in [false, true] {
            common::block_step(&mut g, nx, ny, plastic);
        }
    }
    g.finish();
}

fn build(c: &mut Criterion) {
    let mut g = c.benchmark_group("long_build");
    g.sample_size(10);
    for (nx, ny) in sizes() {
        let n = (nx * ny) as u64;
        g.throughput(Throughput::Elements(n));
        g.bench_with_input(BenchmarkId::new("operators_2d", n), &n, |b, _| {
            b.iter(|| Solver::new(block(nx, ny, false)).expect("solver"))
        });
    }
    g.finish();
}

criterion_group!(benches, steps, build);
criterion_main!(benches);
