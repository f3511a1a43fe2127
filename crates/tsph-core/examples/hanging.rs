//! The hanging bar (held at x = 0, free at x = L, body force b, damped) with
//! the wall imposed directly (`fixed`, direct treatment) or mirrored (`fixed`
//! as a no-slip wall, or `symmetry`: the same image in 1D): prints the
//! wall stress against b L, the worst stress error and the drift left after
//! 60 000 damped steps.
//!
//! `cargo run --release -p tsph-core --example hanging`
use tsph_core::tsph_kernels::nalgebra::SVector;
use tsph_core::tsph_materials::{IsotropicElastic, Material, StressState};
use tsph_core::*;
fn main() {
    let b = 19620.0;
    for (name, free, t, wall) in [
        (
            "fixed wall, traction_free, mirror",
            true,
            BoundaryTreatment::Mirror,
            Condition::Fixed,
        ),
        (
            "fixed wall, traction_free, direct",
            true,
            BoundaryTreatment::Direct,
            Condition::Fixed,
        ),
        (
            "symmetry wall, traction_free, mirror",
            true,
            BoundaryTreatment::Mirror,
            Condition::Symmetry {
                normal: None,
                velocity: None,
            },
        ),
    ] {
        let mut groups = vec![BoundaryGroup {
            name: "wall".into(),
            selection: Selection::Side("x_min".into()),
            conditions: vec![wall],
        }];
        if free {
            groups.push(BoundaryGroup {
                name: "free".into(),
                selection: Selection::Side("x_max".into()),
                conditions: vec![Condition::TractionFree { normal: None }],
            });
        }
        let setup = Setup::<f64, 1> {
            particles: Particles::lattice(SVector::from([0.0]), SVector::from([1.0]), [40])
                .expect("l"),
            material: Material {
                density: 2000.0,
                elastic: IsotropicElastic::new(8e7, 0.0).expect("e"),
                viscoplastic: None,
            },
            stress_state: StressState::UniaxialStress,
            boundaries: groups,
            loads: vec![Load {
                name: "g".into(),
                selection: Selection::Box {
                    min: vec![0.0],
                    max: vec![1.0],
                },
                component: 0,
                total: b,
                function: TimeFunction::Constant(1.0),
            }],
            settings: Settings {
                smoothing_ratio: 0.9,
                courant: 0.8,
                boundary_treatment: t,
                mass_damping: 300.0,
                ..Default::default()
            },
        };
        let mut s = Solver::new(setup).expect("s");
        for _ in 0..60000 {
            s.step().expect("stable");
        }
        let st = s.state();
        let (imax, vmax) = st
            .velocity
            .iter()
            .enumerate()
            .map(|(i, v)| (i, v.norm()))
            .fold((0, 0.0), |a, b| if b.1 > a.1 { b } else { a });
        let worst = (0..st.stress.len())
            .map(|i| {
                (st.stress.component(i, 0) - b * (1.0 - s.particles().real.positions[i][0])).abs()
                    / b
            })
            .fold(0.0, f64::max);
        println!(
            "{name}: sigma(0) = {:.1} (exact {b}), max |sigma - exact|/bL = {worst:.2e}, max |v| = {vmax:.2e} at particle {imax}, K/W = {:.2e}",
            st.stress.component(0, 0),
            s.energy().kinetic / s.energy().external_work
        );
    }
}
