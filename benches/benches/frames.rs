//! Cost of listing one more frame in a run's `.pvd` collection, with 10
//! and with 10,000 frames already listed: the two are the same when the
//! cost per frame does not grow with the number of frames (the collection
//! is appended to in place, not rewritten).

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use tsph_io::output::{Collection, CollectionFile};

fn pvd_push(c: &mut Criterion) {
    let dir = std::env::temp_dir().join(format!("tsph-bench-pvd-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temporary folder");
    let mut g = c.benchmark_group("pvd_push");
    for listed in [10usize, 10_000] {
        let mut start = Collection::default();
        for k in 0..listed {
            start.push(k as f64 * 1e-3, format!("frame_{k:05}.vtu"));
        }
        let path = dir.join(format!("listed_{listed}.pvd"));
        // a fresh collection for each sample keeps the file near its
        // starting size; only the pushes are timed
        g.bench_with_input(BenchmarkId::from_parameter(listed), &listed, |b, _| {
            b.iter_custom(|iters| {
                let mut pvd = CollectionFile::create(&path, start.clone()).expect("collection");
                let t = std::time::Instant::now();
                for _ in 0..iters {
                    pvd.push(1.0, "frame_99999.vtu".into()).expect("push");
                }
                t.elapsed()
            })
        });
    }
    g.finish();
    let _ = std::fs::remove_dir_all(&dir);
}

criterion_group!(benches, pvd_push);
criterion_main!(benches);
