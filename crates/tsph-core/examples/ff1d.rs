//! Diagnostic: power iteration on the 1D free/free bar with mirrors, at
//! increasing lengths, to tell slow growth from estimator bias.
use tsph_core::stability::amplification;
use tsph_core::tsph_kernels::nalgebra::SVector;
use tsph_core::tsph_materials::{IsotropicElastic, Material, StressState};
use tsph_core::*;
fn main() {
    let t: BoundaryTreatment = if std::env::args().nth(1).as_deref() == Some("direct") {
        BoundaryTreatment::Direct
    } else {
        BoundaryTreatment::Mirror
    };
    let g = |s: &str| BoundaryGroup {
        name: s.into(),
        selection: Selection::Side(s.into()),
        conditions: vec![Condition::TractionFree { normal: None }],
    };
    let setup = Setup::<f64, 1> {
        particles: Particles::lattice(SVector::from([0.0]), SVector::from([1.0]), [40]).expect("l"),
        material: Material {
            density: 2000.0,
            elastic: IsotropicElastic::new(8e7, 0.0).expect("e"),
            viscoplastic: None,
        },
        stress_state: StressState::UniaxialStress,
        boundaries: vec![g("x_min"), g("x_max")],
        settings: Settings {
            smoothing_ratio: 0.9,
            courant: 0.8,
            boundary_treatment: t,
            ..Default::default()
        },
    };
    for n in [4000, 16000, 64000] {
        println!(
            "{t:?} N = {n}: {:.8}",
            amplification(setup.clone(), n, 7).expect("a")
        );
    }
}
