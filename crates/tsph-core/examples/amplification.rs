//! Prints the spectral radius of one step of the homogeneous elastic scheme
//! (assembled step matrix; and a power-iteration estimate in 1D) for the 1D bar and for small 2D blocks with each kind
//! of boundary:
//! `cargo run --release -p tsph-core --example amplification`

use tsph_core::stability::{amplification, spectral_radius};
use tsph_core::tsph_kernels::nalgebra::SVector;
use tsph_core::tsph_materials::{IsotropicElastic, Material, StressState};
use tsph_core::*;

fn group(name: &str, side: &str, c: Condition) -> BoundaryGroup {
    BoundaryGroup {
        name: name.into(),
        selection: Selection::Side(side.into()),
        conditions: vec![c],
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mat = |nu| Material {
        density: 2000.0,
        elastic: IsotropicElastic::new(8e7, nu).expect("elastic"),
        viscoplastic: None,
    };
    for (name, a, b) in [
        ("driven + fixed", Condition::Fixed, Condition::Fixed),
        (
            "free + fixed",
            Condition::TractionFree { normal: None },
            Condition::Fixed,
        ),
        (
            "free + free",
            Condition::TractionFree { normal: None },
            Condition::TractionFree { normal: None },
        ),
    ] {
        for (h, c) in [(0.9, 0.8), (1.0, 0.5), (1.2, 0.5)] {
            let setup = Setup::<f64, 1> {
                particles: Particles::lattice(SVector::from([0.0]), SVector::from([1.0]), [50])?,
                material: mat(0.0),
                stress_state: StressState::UniaxialStress,
                boundaries: vec![
                    group("a", "x_min", a.clone()),
                    group("b", "x_max", b.clone()),
                ],
                loads: vec![],
                settings: Settings {
                    smoothing_ratio: h,
                    courant: c,
                    ..Default::default()
                },
            };
            let est = amplification(setup.clone(), 4000, 1)?;
            println!(
                "1D {name:>15}, h/dx {h}, C {c}: spectral radius {:.9} (power iteration, 4000 steps: {est:.6})",
                spectral_radius(setup)?
            );
        }
    }
    let sym = |s| {
        group(
            s,
            s,
            Condition::Symmetry {
                normal: None,
                velocity: None,
            },
        )
    };
    let free = |s| group(s, s, Condition::TractionFree { normal: None });
    let fixed = |s| group(s, s, Condition::Fixed);
    let vy = |s| {
        group(
            s,
            s,
            Condition::Velocity {
                component: 1,
                function: TimeFunction::Constant(0.0),
            },
        )
    };
    let cases: Vec<(&str, Vec<BoundaryGroup>)> = vec![
        ("no conditions", vec![]),
        (
            "all fixed",
            vec![
                fixed("x_min"),
                fixed("x_max"),
                fixed("y_min"),
                fixed("y_max"),
            ],
        ),
        (
            "all free",
            vec![free("x_min"), free("x_max"), free("y_min"), free("y_max")],
        ),
        (
            "all symmetry",
            vec![sym("x_min"), sym("x_max"), sym("y_min"), sym("y_max")],
        ),
        (
            "shear band",
            vec![fixed("y_min"), sym("x_min"), free("x_max"), vy("y_max")],
        ),
        (
            "confined column",
            vec![fixed("y_min"), sym("x_min"), sym("x_max"), vy("y_max")],
        ),
    ];
    let n2: usize = std::env::var("N2")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(7);
    for (name, bcs) in cases {
        for treatment in [BoundaryTreatment::Direct, BoundaryTreatment::Mirror] {
            for (h, c) in [(1.2, 0.5), (1.0, 0.8)] {
                let setup = Setup::<f64, 2> {
                    particles: Particles::lattice(
                        SVector::from([0.0, 0.0]),
                        SVector::from([1.0, 1.0]),
                        [n2, n2],
                    )?,
                    material: mat(0.3),
                    stress_state: StressState::PlaneStrain,
                    boundaries: bcs.clone(),
                    loads: vec![],
                    settings: Settings {
                        smoothing_ratio: h,
                        courant: c,
                        boundary_treatment: treatment,
                        ..Default::default()
                    },
                };
                println!(
                    "2D {n2}x{n2} {name:>15} {treatment:?}, h/dx {h}, C {c}: spectral radius = {:.10}",
                    spectral_radius(setup)?
                );
            }
        }
    }
    Ok(())
}
