//! Problem builders shared by the tsph benchmarks (`benches/step.rs`).
//! Run them with `cargo bench -p tsph-benches`; `cargo test --benches`
//! smoke-runs each once.

use tsph_core::tsph_kernels::nalgebra::SVector;
use tsph_core::tsph_materials::{IsotropicElastic, Material, Perzyna, StressState};
use tsph_core::*;

/// The paper's viscoplastic bar with `n` real particles.
pub fn bar(n: usize) -> Setup<f64, 1> {
    Setup {
        particles: Particles::lattice(SVector::from([0.0]), SVector::from([1.0]), [n])
            .expect("lattice"),
        material: Material {
            density: 2000.0,
            elastic: IsotropicElastic::new(8e7, 0.0).expect("elastic"),
            viscoplastic: Some(Perzyna::new(4e5, -8e6, 1.0, 0.0).expect("perzyna")),
        },
        stress_state: StressState::UniaxialStress,
        boundaries: vec![
            BoundaryGroup {
                name: "driven".into(),
                selection: Selection::Side("x_min".into()),
                conditions: vec![Condition::Velocity {
                    component: 0,
                    function: TimeFunction::Constant(1.0),
                }],
            },
            BoundaryGroup {
                name: "wall".into(),
                selection: Selection::Side("x_max".into()),
                conditions: vec![Condition::Fixed],
            },
        ],
        loads: vec![],
        settings: Settings {
            smoothing_ratio: 0.9,
            courant: 0.8,
            ..Default::default()
        },
    }
}

/// A plane-strain block of `nx × ny` real particles, viscoplastic if
/// `plastic`, driven at the top and fixed at the bottom.
pub fn block(nx: usize, ny: usize, plastic: bool) -> Setup<f64, 2> {
    Setup {
        particles: Particles::lattice(
            SVector::from([0.0, 0.0]),
            SVector::from([0.5, 1.0]),
            [nx, ny],
        )
        .expect("lattice"),
        material: Material {
            density: 2000.0,
            elastic: IsotropicElastic::new(8e7, 0.3).expect("elastic"),
            viscoplastic: plastic.then(|| Perzyna::new(5e5, -8e6, 25.0, 1.0).expect("perzyna")),
        },
        stress_state: StressState::PlaneStrain,
        boundaries: vec![
            BoundaryGroup {
                name: "bottom".into(),
                selection: Selection::Side("y_min".into()),
                conditions: vec![Condition::Fixed],
            },
            BoundaryGroup {
                name: "top".into(),
                selection: Selection::Side("y_max".into()),
                conditions: vec![Condition::Velocity {
                    component: 1,
                    function: TimeFunction::Constant(-1.0),
                }],
            },
        ],
        loads: vec![],
        settings: Settings {
            smoothing_ratio: 1.2,
            courant: 0.3,
            ..Default::default()
        },
    }
}
