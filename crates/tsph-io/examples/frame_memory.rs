//! The heap a frame's writing needs beyond the frame's model: a 2D
//! lattice frame of `N` points (default 10⁶) with the arrays of a 2D
//! viscoplastic frame (velocity, displacement, the stress tensor, four
//! stress components, Von Mises stress, `ε̄vp`, volume: 22 values a
//! point, and the quadrilateral cells), the fields pseudo-random so that
//! they deflate no better than a developed shear band's (its 10⁶ frames
//! at 30 ms were 160 MB, against 20–40 MB for the near-uniform state
//! `tsph bench` writes). Writes the first frame (points and cells
//! encoded) and a later one (reused) to a temporary folder, as a run
//! does, and prints the peak heap above the model during each, per point.
//!
//!     cargo run --release -p tsph-io --example frame_memory -- [N] [LEVEL]
//!
//! The allocator is [`peak_alloc::PeakAlloc`], which counts every
//! allocation's bytes (the heap, not the resident pages).

use peak_alloc::PeakAlloc;
use std::time::Instant;
use tsph_io::output::{scalar_array, unstructured_grid};
use vtkio::model::*;

#[global_allocator]
static ALLOCATOR: PeakAlloc = PeakAlloc;

/// `n` pseudo-random values in (−1, 1) (a 64-bit LCG's high bits).
fn noise(n: usize, seed: u64) -> Vec<f64> {
    let mut x = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
    (0..n)
        .map(|_| {
            x = x.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
            (x >> 11) as f64 / (1u64 << 52) as f64 - 1.0
        })
        .collect()
}

fn array(name: &str, elem: ElementType, data: Vec<f64>) -> Attribute {
    Attribute::DataArray(DataArray {
        name: name.into(),
        elem,
        data: data.into(),
    })
}

/// A `nx × ny` lattice of points with quadrilateral cells and the fields
/// of a 2D viscoplastic frame.
fn model(nx: usize, ny: usize, seed: u64) -> Vtk {
    let n = nx * ny;
    let mut points = Vec::with_capacity(3 * n);
    for j in 0..ny {
        for i in 0..nx {
            points.extend_from_slice(&[i as f64 * 1e-3, j as f64 * 1e-3, 0.0]);
        }
    }
    let (mut conn, mut offsets) = (Vec::new(), Vec::new());
    for j in 0..ny - 1 {
        for i in 0..nx - 1 {
            let a = (j * nx + i) as u64;
            conn.extend_from_slice(&[a, a + 1, a + 1 + nx as u64, a + nx as u64]);
            offsets.push(conn.len() as u64);
        }
    }
    let types = vec![CellType::Quad; offsets.len()];
    let mut point = vec![
        array("velocity", ElementType::Vectors, noise(3 * n, seed)),
        array("displacement", ElementType::Vectors, noise(3 * n, seed + 1)),
        array("stress", ElementType::Tensors, noise(9 * n, seed + 2)),
    ];
    let scalars = [
        "stress_xx",
        "stress_yy",
        "stress_zz",
        "stress_xy",
        "von_mises_stress",
        "eq_vp_strain",
        "volume",
    ];
    for (k, name) in scalars.iter().enumerate() {
        point.push(scalar_array(name, noise(n, seed + 3 + k as u64)));
    }
    unstructured_grid("frame_memory", points, (conn, offsets, types), point)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let n: f64 = args.get(1).map_or(1e6, |a| a.parse().expect("N, a number"));
    let level = args.get(2).map_or(tsph_io::vtu::Level::DEFAULT, |a| {
        tsph_io::vtu::Level::new(a.parse().expect("LEVEL, 0-9")).expect("LEVEL, 0-9")
    });
    let nx = (n / 2.0).sqrt().round().max(2.0) as usize;
    let ny = 2 * nx;
    let dir = tempfile::tempdir().expect("a temporary folder");
    let mut writer = tsph_io::vtu::FrameWriter::new(level);
    for (k, what) in ["first frame", "later frame"].iter().enumerate() {
        let frame = model(nx, ny, 17 * k as u64);
        let base = ALLOCATOR.current_usage();
        ALLOCATOR.reset_peak_usage();
        let t = Instant::now();
        let path = dir.path().join(format!("frame_{k}.vtu"));
        writer.write_file(&frame, &path).expect("a frame");
        let extra = ALLOCATOR.peak_usage().saturating_sub(base);
        let points = nx * ny;
        println!(
            "{what}: {points} points, model {:.0} B/point, peak heap above it {:.0} B/point, {:.2} s, {:.1} MB",
            base as f64 / points as f64,
            extra as f64 / points as f64,
            t.elapsed().as_secs_f64(),
            std::fs::metadata(&path).map_or(0, |m| m.len()) as f64 / 1e6
        );
    }
}
