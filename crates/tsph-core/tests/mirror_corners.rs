//! Mirrored sides meet at corners: a field that the sides' symmetry allows
//! to be uniform along them must stay uniform there, in the rows next to
//! the other side as well.
//!
//! A column between two symmetry planes (x sides) with a mirrored base
//! (y_min: symmetry or a no-slip wall) starts from a state that varies
//! along y only. After one step every row must still be uniform in x and
//! v_x must still be zero: the symmetry planes make the extended lattice
//! periodic-like in x, so any departure is an error of the images (their
//! positions, parities or volumes) where the base meets the sides. The
//! images across x of the base particles lie on the base plane, and stand
//! for themselves and their image across the base just as the base
//! particles do; without their volume doubled the base row varied by
//! 5e-3 of σyy after one step (measured).

use tsph_core::tsph_kernels::KernelShape;
use tsph_core::tsph_kernels::nalgebra::SVector;
use tsph_core::tsph_materials::{IsotropicElastic, Material, StressState};
use tsph_core::*;

fn column<const D: usize>(base: Condition, kernel: KernelShape) -> Setup<f64, D> {
    let dx = 1.0 / 24.0;
    let mut min = SVector::<f64, D>::zeros();
    let mut max = SVector::<f64, D>::repeat(4.0 * dx);
    let mut counts = [5usize; D];
    max[1] = 1.0;
    counts[1] = 25;
    min[1] = 0.0;
    let mut groups = vec![BoundaryGroup {
        name: "base".into(),
        selection: Selection::Side("y_min".into()),
        conditions: vec![base],
    }];
    for (d, a) in ["x", "y", "z"].iter().enumerate().take(D) {
        if d == 1 {
            continue;
        }
        for s in ["min", "max"] {
            groups.push(BoundaryGroup {
                name: format!("{a}_{s}"),
                selection: Selection::Side(format!("{a}_{s}")),
                conditions: vec![Condition::Symmetry {
                    normal: None,
                    velocity: None,
                }],
            });
        }
    }
    Setup {
        particles: Particles::lattice(min, max, counts).expect("lattice"),
        material: Material {
            density: 2000.0,
            elastic: IsotropicElastic::new(8e7, 0.3).expect("elastic"),
            viscoplastic: None,
        },
        stress_state: if D == 2 {
            StressState::PlaneStrain
        } else {
            StressState::ThreeD
        },
        boundaries: groups,
        loads: vec![],
        settings: Settings {
            smoothing_ratio: 1.2,
            courant: 0.5,
            kernel,
            ..Default::default()
        },
    }
}

/// The largest spread across a row (relative to the field's largest value)
/// of σyy and v_y, and the largest |v_x| over |v_y|, after one step.
fn spread<const D: usize>(setup: Setup<f64, D>) -> (f64, f64, f64) {
    let mut s = Solver::new(setup).expect("setup");
    let x = s.particles().real.positions.clone();
    let mut st = State::<f64, D>::zeros(x.len());
    for (i, p) in x.iter().enumerate() {
        // zero at the base, so that both base conditions allow it
        st.velocity[i][1] = (3.0 * p[1]).sin();
        st.stress.set_component(i, 1, 1e5 * (2.0 * p[1]).cos());
        st.stress.set_component(i, 0, 4e4 * (2.0 * p[1]).cos());
    }
    s.set_state(st);
    s.step().expect("one step");
    let st = s.state();
    let row = |p: &SVector<f64, D>| (p[1] * 24.0).round() as usize;
    let mut first: Vec<Option<usize>> = vec![None; 25];
    let (mut ds, mut dv, mut vx) = (0.0f64, 0.0f64, 0.0f64);
    let smax = st.stress.iter().map(|t| t[1].abs()).fold(0.0, f64::max);
    let vmax = st.velocity.iter().map(|v| v[1].abs()).fold(0.0, f64::max);
    for (i, p) in x.iter().enumerate() {
        let r = row(p);
        let f = *first[r].get_or_insert(i);
        ds = ds.max((st.stress.component(i, 1) - st.stress.component(f, 1)).abs() / smax);
        dv = dv.max((st.velocity[i][1] - st.velocity[f][1]).abs() / vmax);
        for d in 0..D {
            if d != 1 {
                vx = vx.max(st.velocity[i][d].abs() / vmax);
            }
        }
    }
    (ds, dv, vx)
}

#[test]
fn a_field_uniform_along_two_symmetry_planes_stays_uniform_at_the_corners() {
    let wall = || Condition::Fixed;
    let sym = || Condition::Symmetry {
        normal: None,
        velocity: None,
    };
    for kernel in [KernelShape::Radial, KernelShape::TensorProduct] {
        for (name, base) in [("symmetry", sym()), ("no-slip", wall())] {
            let (ds, dv, vx) = spread(column::<2>(base.clone(), kernel));
            eprintln!(
                "2D {kernel:?}, {name} base: row spread σyy {ds:.1e}, v_y {dv:.1e}, |v_x| {vx:.1e}"
            );
            assert!(
                ds < 1e-12 && dv < 1e-12 && vx < 1e-12,
                "2D {kernel:?} {name}"
            );
            let (ds, dv, vx) = spread(column::<3>(base, kernel));
            eprintln!(
                "3D {kernel:?}, {name} base: row spread σyy {ds:.1e}, v_y {dv:.1e}, |v_x,z| {vx:.1e}"
            );
            assert!(
                ds < 1e-12 && dv < 1e-12 && vx < 1e-12,
                "3D {kernel:?} {name}"
            );
        }
    }
}
