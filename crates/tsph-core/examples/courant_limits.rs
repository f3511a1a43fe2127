//! The largest stable Courant number of the 1D elastic scheme against
//! h/Δx: the von Neumann limit of the periodic interior
//! (`stability::von_neumann_courant_limit_1d`) beside the limits of a
//! 40-particle bar found by bisection on the spectral radius of its step
//! matrix, for each closure of its ends, and on 10⁴-step runs from a random
//! state (growth of K + E, `stability::amplification`):
//! `cargo run --release -p tsph-core --example courant_limits`

use tsph_core::stability::{amplification, spectral_radius, von_neumann_courant_limit_1d};
use tsph_core::tsph_kernels::OperatorSettings;
use tsph_core::tsph_kernels::nalgebra::SVector;
use tsph_core::tsph_materials::{IsotropicElastic, Material, StressState};
use tsph_core::*;

fn bar(a: Condition, b: Condition, h: f64, c: f64) -> Setup<f64, 1> {
    let g = |s: &str, c: Condition| BoundaryGroup {
        name: s.into(),
        selection: Selection::Side(s.into()),
        conditions: vec![c],
    };
    Setup {
        particles: Particles::lattice(SVector::from([0.0]), SVector::from([1.0]), [40])
            .expect("lattice"),
        material: Material {
            density: 2000.0,
            elastic: IsotropicElastic::new(8e7, 0.0).expect("elastic"),
            viscoplastic: None,
        },
        stress_state: StressState::UniaxialStress,
        boundaries: vec![g("x_min", a), g("x_max", b)],
        loads: vec![],
        settings: Settings {
            smoothing_ratio: h,
            courant: c,
            ..Default::default()
        },
    }
}

/// The largest C in [lo, hi] with `stable(C)`, by bisection to 1e-4; 0
/// when `lo` is not stable. (Not from C → 0: with clustered eigenvalues
/// near 1 the Schur iteration of a very small C's step matrix may not
/// converge, which `spectral_radius` reports as infinite.)
fn bisect(mut stable: impl FnMut(f64) -> bool, lo: f64, hi: f64) -> f64 {
    let (mut lo, mut hi) = (lo, hi);
    if !stable(lo) {
        return 0.0;
    }
    while hi - lo > 1e-4 {
        let m = 0.5 * (lo + hi);
        if stable(m) { lo = m } else { hi = m }
    }
    lo
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    if let Some(h) = std::env::args().nth(1) {
        let h: f64 = h.parse()?;
        for c in [0.1, 0.5, 1.0] {
            let r = spectral_radius(bar(Condition::Fixed, Condition::Fixed, h, c))?;
            let s = spectral_radius(bar(
                Condition::Symmetry {
                    normal: None,
                    velocity: None,
                },
                Condition::Symmetry {
                    normal: None,
                    velocity: None,
                },
                h,
                c,
            ))?;
            println!("h {h} C {c}: fixed-fixed {r:.12}, symmetry {s:.12}");
        }
        return Ok(());
    }
    let sym = || Condition::Symmetry {
        normal: None,
        velocity: None,
    };
    let free = || Condition::TractionFree { normal: None };
    println!(
        "h/dx,von_neumann,theta_over_pi,symmetry_symmetry,fixed_fixed,free_fixed,free_free,fixed_fixed_long_run"
    );
    for k in 0..=14 {
        let h = 0.6 + 0.1 * k as f64;
        let (vn, th) = von_neumann_courant_limit_1d(&OperatorSettings::isotropic(h), 4000)?;
        let hi = (1.5 * vn).min(tsph_core::MAX_COURANT);
        let radius = |a: Condition, b: Condition| {
            bisect(
                |c| spectral_radius(bar(a.clone(), b.clone(), h, c)).is_ok_and(|r| r <= 1.0 + 1e-9),
                0.5 * vn,
                hi,
            )
        };
        let long = bisect(
            |c| {
                amplification(bar(Condition::Fixed, Condition::Fixed, h, c), 10_000, 7)
                    .is_ok_and(|r| r <= 1.0 + 1e-5)
            },
            0.5 * vn,
            hi,
        );
        println!(
            "{h:.1},{vn:.4},{:.3},{:.4},{:.4},{:.4},{:.4},{long:.4}",
            th / std::f64::consts::PI,
            radius(sym(), sym()),
            radius(Condition::Fixed, Condition::Fixed),
            radius(free(), Condition::Fixed),
            radius(free(), free()),
        );
    }
    Ok(())
}
