//! Diagnostic: power iteration on a small shear-band-like block at
//! increasing lengths (growth or estimator bias?).
use tsph_core::stability::amplification;
use tsph_core::tsph_kernels::nalgebra::SVector;
use tsph_core::tsph_materials::{IsotropicElastic, Material, StressState};
use tsph_core::*;
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let n: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(7);
    let h: f64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(1.2);
    let c: f64 = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(0.5);
    let g = |s: &str, c: Condition| BoundaryGroup {
        name: s.into(),
        selection: Selection::Side(s.into()),
        conditions: vec![c],
    };
    let setup = Setup::<f64, 2> {
        particles: Particles::lattice(
            SVector::from([0.0, 0.0]),
            SVector::from([0.5, 1.0]),
            [n, 2 * n - 1],
        )
        .expect("l"),
        material: Material {
            density: 2000.0,
            elastic: IsotropicElastic::new(8e7, 0.3).expect("e"),
            viscoplastic: None,
        },
        stress_state: StressState::PlaneStrain,
        boundaries: vec![
            g("y_min", Condition::Fixed),
            g("x_min", Condition::Symmetry { normal: None }),
            g("x_max", Condition::TractionFree { normal: None }),
            g(
                "y_max",
                Condition::Velocity {
                    component: 1,
                    function: TimeFunction::Constant(0.0),
                },
            ),
        ],
        settings: Settings {
            smoothing_ratio: h,
            courant: c,
            ..Default::default()
        },
    };
    println!(
        "spectral radius {:.10}",
        tsph_core::stability::spectral_radius(setup.clone()).expect("s")
    );
    for it in [4000, 16000, 64000] {
        println!(
            "N = {it}: {:.8}",
            amplification(setup.clone(), it, 7).expect("a")
        );
    }
}
