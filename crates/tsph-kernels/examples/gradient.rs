//! Corrected gradients on your own points: builds the operator from a
//! scattered 2D point cloud to a few target points and differentiates a
//! field, printing the error against the exact gradient.
//!
//! `cargo run -p tsph-kernels --example gradient`

use tsph_kernels::nalgebra::SVector;
use tsph_kernels::{Correction, Operator, OperatorSettings};

fn main() -> Result<(), tsph_kernels::OperatorError> {
    // a jittered 30 × 30 cloud on the unit square, each point with volume dx²
    let n = 30;
    let dx = 1.0 / (n - 1) as f64;
    let mut s = 7u64;
    let mut rnd = || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((s >> 11) as f64 / (1u64 << 53) as f64) - 0.5
    };
    let mut pts = Vec::new();
    for j in 0..n {
        for i in 0..n {
            pts.push(SVector::<f64, 2>::new(
                i as f64 * dx + 0.3 * dx * rnd(),
                j as f64 * dx + 0.3 * dx * rnd(),
            ));
        }
    }
    let vol = vec![dx * dx; pts.len()];
    let targets = [
        SVector::<f64, 2>::new(0.5, 0.5),
        SVector::<f64, 2>::new(0.0, 0.0),
        SVector::<f64, 2>::new(1.0, 0.3),
    ];
    let f: Vec<f64> = pts.iter().map(|p| (3.0 * p[0]).sin() * p[1]).collect();
    for correction in [
        Correction::Complete,
        Correction::GradientMatrixOnly,
        Correction::None,
    ] {
        let op = Operator::build(
            &pts,
            &vol,
            &targets,
            &OperatorSettings {
                smoothing_length: 1.3 * dx,
                support_factor: 2.0,
                correction,
                stretch: [1.0; 3],
                kernel: tsph_kernels::KernelShape::Radial,
                snap: None,
            },
        )?;
        let mut g = vec![SVector::<f64, 2>::zeros(); targets.len()];
        op.gradient(&f, &mut g);
        for (t, gi) in targets.iter().zip(&g) {
            let exact = SVector::<f64, 2>::new(3.0 * (3.0 * t[0]).cos() * t[1], (3.0 * t[0]).sin());
            println!(
                "{correction:?} at ({:.1}, {:.1}): |error| = {:.2e}",
                t[0],
                t[1],
                (gi - exact).norm()
            );
        }
    }
    Ok(())
}
