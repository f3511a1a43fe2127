//! Times the pieces of the 2D spectral-radius computation (diagnostic).
use std::time::Instant;
use tsph_core::stability::{eigenvalues, step_matrix};
use tsph_core::tsph_kernels::nalgebra::SVector;
use tsph_core::tsph_materials::{IsotropicElastic, Material, StressState};
use tsph_core::*;
fn main() {
    let n2: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(5);
    let setup = Setup::<f64, 2> {
        particles: Particles::lattice(
            SVector::from([0.0, 0.0]),
            SVector::from([1.0, 1.0]),
            [n2, n2],
        )
        .expect("l"),
        material: Material {
            density: 2000.0,
            elastic: IsotropicElastic::new(8e7, 0.3).expect("e"),
            viscoplastic: None,
        },
        stress_state: StressState::PlaneStrain,
        boundaries: vec![],
        settings: Settings {
            smoothing_ratio: 1.2,
            courant: 0.5,
            ..Default::default()
        },
    };
    let t = Instant::now();
    let a = step_matrix(setup).expect("m");
    eprintln!("matrix {}x{} in {:?}", a.nrows(), a.ncols(), t.elapsed());
    let t = Instant::now();
    let ev = eigenvalues(&a);
    eprintln!(
        "eigenvalues in {:?}: {:?}",
        t.elapsed(),
        ev.map(|e| e.iter().map(|l| l.norm()).fold(0.0, f64::max))
    );
}
