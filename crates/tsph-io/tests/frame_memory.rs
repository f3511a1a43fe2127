//! A frame is written to its file an array at a time: beside the model,
//! the heap holds one array's compressed blocks and the file's buffer,
//! never the frame's text (which, for a developed 10⁶-particle shear band,
//! was 160 MB, and with its copies 530 B a point above the model,
//! `examples/frame_memory.rs`).
//!
//! Its own test binary: the allocator ([`peak_alloc::PeakAlloc`]) counts
//! every thread's allocations, so no other test may run beside it.

use peak_alloc::PeakAlloc;
use vtkio::model::*;

#[global_allocator]
static ALLOCATOR: PeakAlloc = PeakAlloc;

/// `n` points on a line, one line cell between neighbours, and the
/// fields `velocity` (3-vector) and `stress` (3 × 3 tensor), in [1, 2)
/// with pseudo-random mantissas (they deflate to about 7/8).
fn model(n: usize) -> Vtk {
    let mut x = 0x2545_f491_4f6c_dd1d_u64;
    let mut noise = |k: usize| -> Vec<f64> {
        (0..k)
            .map(|_| {
                x = x.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
                f64::from_bits(0x3ff0_0000_0000_0000 | (x >> 12))
            })
            .collect()
    };
    let points: Vec<f64> = (0..n).flat_map(|i| [i as f64, 0.0, 0.0]).collect();
    let conn: Vec<u64> = (0..n as u64 - 1).flat_map(|i| [i, i + 1]).collect();
    let offsets: Vec<u64> = (1..n as u64).map(|c| 2 * c).collect();
    let field = |name: &str, elem, data: Vec<f64>| {
        Attribute::DataArray(DataArray {
            name: name.into(),
            elem,
            data: data.into(),
        })
    };
    let point = vec![
        field("velocity", ElementType::Vectors, noise(3 * n)),
        field("stress", ElementType::Tensors, noise(9 * n)),
    ];
    let cells = (conn, offsets, vec![CellType::Line; n - 1]);
    tsph_io::output::unstructured_grid("t", points, cells, point)
}

/// The peak heap above what was allocated before `f` ran.
fn peak_of(f: impl FnOnce()) -> usize {
    let base = ALLOCATOR.current_usage();
    ALLOCATOR.reset_peak_usage();
    f();
    ALLOCATOR.peak_usage().saturating_sub(base)
}

#[test]
fn a_frame_is_written_holding_one_array_not_the_frame() {
    let n = 200_000;
    let frame = model(n);
    let dir = tempfile::tempdir().expect("a temporary folder");
    let path = dir.path().join("frame.vtu");
    let mut writer = tsph_io::vtu::FrameWriter::default();
    // the bound: the largest array's bytes (the tensor, 72 B a point) as
    // zlib blocks that do not compress (stored blocks add 5 B in 32 KiB),
    // plus 4 MiB for the file's 1 MiB buffer, each thread's zlib state
    // (a few hundred KiB) and block buffer, and the header
    let largest = 9 * 8 * n;
    let bound = largest + largest / 100 + (4 << 20);
    let streamed = peak_of(|| writer.write_file(&frame, &path).expect("a frame"));
    let bytes = std::fs::read(&path).expect("the frame back");
    // the frame's text (4/3 of its compressed arrays) alone is above the
    // bound, which so tells a writer that holds it from one that streams
    assert!(bytes.len() > bound, "{} B against {bound}", bytes.len());
    assert!(
        streamed <= bound,
        "streamed: peak {streamed} B above the model, bound {bound} B"
    );
    // and the same bytes as the frame written whole into memory, which
    // holds the text and fails the bound
    let mut whole = Vec::new();
    let in_memory = peak_of(|| whole = writer.write(&frame).expect("a frame"));
    assert_eq!(whole, bytes);
    assert!(
        in_memory > bound,
        "in memory: peak {in_memory} B, bound {bound} B"
    );
}
