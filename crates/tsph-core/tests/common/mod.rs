//! Setups shared by the integration tests of the core.

use tsph_core::tsph_kernels::nalgebra::SVector;
use tsph_core::tsph_materials::{IsotropicElastic, Material, StressState};
use tsph_core::*;

/// An elastic 1D bar on [0, 1] m, `n` real particles, ρ = 2000 kg/m³,
/// E = 8e7 Pa (c = 200 m/s), with one boundary group per `(side,
/// condition)` (named after its side) and `settings`.
pub fn bar(ends: Vec<(&str, Condition)>, settings: Settings<f64>, n: usize) -> Setup<f64, 1> {
    Setup {
        particles: Particles::lattice(SVector::from([0.0]), SVector::from([1.0]), [n])
            .expect("lattice"),
        material: Material {
            density: 2000.0,
            elastic: IsotropicElastic::new(8e7, 0.0).expect("elastic"),
            viscoplastic: None,
        },
        stress_state: StressState::UniaxialStress,
        boundaries: ends
            .into_iter()
            .map(|(side, c)| BoundaryGroup {
                name: side.into(),
                selection: Selection::Side(side.into()),
                conditions: vec![c],
            })
            .collect(),
        loads: vec![],
        settings,
    }
}
