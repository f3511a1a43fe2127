//! What the step benches share.

use criterion::measurement::WallTime;
use criterion::{BenchmarkGroup, BenchmarkId, Throughput};
use tsph_benches::block;
use tsph_core::Solver;

/// Times one step of the `nx × ny` plane-strain block (viscoplastic if
/// `plastic`) in group `g`, with the particles as the throughput.
pub fn block_step(g: &mut BenchmarkGroup<'_, WallTime>, nx: usize, ny: usize, plastic: bool) {
    let mut s = Solver::new(block(nx, ny, plastic)).expect("solver");
    let n = (nx * ny) as u64;
    g.throughput(Throughput::Elements(n));
    let name = if plastic {
        "block_2d_viscoplastic"
    } else {
        "block_2d_elastic"
    };
    g.bench_with_input(BenchmarkId::new(name, n), &n, |b, _| {
        b.iter(|| s.step().expect("stable"))
    });
}
