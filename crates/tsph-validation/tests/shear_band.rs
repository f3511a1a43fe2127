//! The shear-band configuration (paper §4.3): symmetry axis, free face,
//! fixed base, driven top. Elastic, it must stay bounded for 10× the
//! scene's end time.

use tsph_core::Solver;
use tsph_io::{build, load};
use tsph_validation::{scene, shear_band};

#[test]
fn elastic_shear_band_configuration_stays_bounded_for_ten_end_times() {
    let path = scene("shear-band.json");
    let sc = load(&path, &["material.viscoplastic=null".to_string()]).expect("scene");
    let end = 10.0 * sc.time.end;
    let built = build::<f64, 2>(&sc, &path).expect("build");
    let mut solver = Solver::new(built.setup).expect("solver");
    let drive_end = 0.008;
    let mut after: Option<f64> = None;
    let mut max_after = 0.0f64;
    for _ in 0..solver.steps_to(end) {
        solver.step().expect("stays stable");
        let e = solver.energy();
        let k = e.kinetic + e.elastic;
        if solver.time() > drive_end + 5e-4 {
            after.get_or_insert(k);
            max_after = max_after.max(k);
        }
    }
    let first = after.expect("ran past the drive");
    let e = solver.energy();
    eprintln!(
        "elastic shear band to {end} s: K+E {first:.2} J after the drive, max {max_after:.2} J, {:.2} J at the end; external work {:.2} J",
        e.kinetic + e.elastic,
        e.external_work
    );
    // no energy growth once the drive has stopped
    assert!(max_after <= first * (1.0 + 1e-9), "{max_after} > {first}");
    assert!(e.kinetic + e.elastic <= e.initial + e.external_work);
}

/// The whole 2D state (viscoplastic, mirrored sides, 7381 particles: more
/// than one reduction chunk) and the energy account are bit-identical for
/// 1, 2 and 3 threads.
#[test]
fn the_2d_viscoplastic_state_does_not_depend_on_the_number_of_threads() {
    let go = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("pool");
        pool.install(|| {
            let path = scene("shear-band.json");
            let sc = load(
                &path,
                &["geometry.lattice.real_counts=[61, 121]".to_string()],
            )
            .expect("scene");
            let built = build::<f64, 2>(&sc, &path).expect("build");
            let mut solver = Solver::new(built.setup).expect("solver");
            for _ in 0..150 {
                solver.step().expect("stable");
            }
            let e = solver.energy();
            (
                solver.state().clone(),
                [e.kinetic, e.elastic, e.dissipated, e.external_work],
            )
        })
    };
    let (a, ea) = go(1);
    assert!(a.eq_vp_strain.iter().any(|x| *x > 0.0) || a.velocity.iter().any(|v| v.norm() > 0.0));
    for t in [2, 3] {
        let (b, eb) = go(t);
        assert!(a == b, "state differs with {t} threads");
        assert_eq!(ea, eb, "energy differs with {t} threads");
    }
}

/// The shipped shear band on a `counts` lattice with `extra` overrides, run
/// to the scene's end (30 ms).
fn run_to_end(counts: [usize; 2], extra: &[&str]) -> Solver<f64, 2> {
    let mut o = vec![format!(
        "geometry.lattice.real_counts=[{}, {}]",
        counts[0], counts[1]
    )];
    o.extend(extra.iter().map(|s| s.to_string()));
    shear_band::run_to_end(&o).expect("runs and stays stable")
}

/// The shear band with the paper's softening, to the scene's end (30 ms), at
/// 21 × 41 and 41 × 81: `(residual / external work, p99/median of ε̄vp)`.
fn softening_run(counts: [usize; 2], extra: &[&str]) -> (f64, f64) {
    let solver = run_to_end(counts, extra);
    let e = solver.energy();
    let l = tsph_io::run::localisation(&solver).expect("yielded");
    (e.residual() / e.external_work, l.p99 / l.median)
}

/// The energy account closes (external work = kinetic + elastic +
/// dissipated + hourglass + a numerical residual that is positive and
/// below 2.5 % of the work) and the band localises more on the finer
/// lattice. Measured with the shipped scene (hourglass control α = 0.1):
/// residual +1.72 / +1.79 %, p99/median 52.0 / 60.3 at 21 × 41 / 41 × 81;
/// the residual's fall under refinement shows at 61 × 121 (+1.09 %, the
/// release study `the_shear_band_at_61_by_121_closes_its_energy_and_sharpens`),
/// not between these two levels. The independent reference is the
/// conservation law: a scheme that creates energy fails it, as the
/// published interpolated source does on the same set (checked last).
#[test]
fn softening_shear_band_energy_closes_and_the_band_sharpens_under_refinement() {
    let (r1, l1) = softening_run([21, 41], &[]);
    let (r2, l2) = softening_run([41, 81], &[]);
    eprintln!(
        "shear band: residual {:.3} % / {:.3} %, p99/median {l1:.1} / {l2:.1} at 21 x 41 / 41 x 81",
        100.0 * r1,
        100.0 * r2
    );
    // bounds: the larger measured residual (1.79 %) + 40 %
    assert!(r1 > 0.0 && r1 < 0.025, "21 x 41 residual {r1}");
    assert!(r2 > 0.0 && r2 < 0.025, "41 x 81 residual {r2}");
    assert!(l2 > l1, "p99/median {l2} at 41 x 81 against {l1}");
    let (published, _) = softening_run([21, 41], &["discretisation.source_update=implicit"]);
    eprintln!(
        "shear band, interpolated (published) source: residual {:.2} %",
        100.0 * published
    );
    assert!(published < 0.0, "{published}");
}

/// The zero-energy mode of the softening zone, measured on the final
/// (30 ms) displacement with [`shear_band::modes`] against the platen
/// travel (8 mm): the odd/even part along any lattice line away from the
/// singular corner (0.1 m) below 5 % of it, and no two lattice neighbours
/// farther apart than it anywhere. Measured at 21 × 41 / 41 × 81:
///
/// | hourglass α | odd/even away from the corner | largest neighbour jump |
/// | --- | --- | --- |
/// | 0 (trapezoid update) | 7.88 / 2.72 mm | 92.3 / 118.3 mm |
/// | 0.1 (midpoint update: the shipped scene) | 0.120 / 0.126 mm | 5.80 / 5.23 mm |
///
/// Without the control the free face next to the corner alternates
/// (+60.2, −31.6, +25.2 mm at y = 0.025, 0.05, 0.075 m at 21 × 41); with
/// α = 0.1 it reads 5.7, 5.9, 4.8 mm. α = 0.1 is the smallest of 0.01,
/// 0.03, 0.1, 0.3 that meets both criteria at 21 × 41 (odd/even
/// including the corner: 2.21, 1.96, 1.39, 0.96 mm); the corner's own kink
/// (0 to 5.7 mm over one spacing) stays, as a stress singularity should.
/// Away from the corner the band sharpens under refinement.
#[test]
fn the_hourglass_control_removes_the_zero_energy_mode_of_the_band() {
    let travel = 8e-3;
    let corner = [0.5, 0.0];
    // the shipped scene carries the control; without it:
    let uncontrolled = [
        "discretisation.hourglass=0",
        "discretisation.displacement_update=trapezoid",
    ];
    let run = |counts: [usize; 2], hourglass: bool| {
        let solver = run_to_end(counts, if hourglass { &[] } else { &uncontrolled });
        (
            shear_band::modes(&solver, corner, 0.1),
            shear_band::modes(&solver, corner, 0.0),
            shear_band::band_without_corner(&solver, corner, 0.1),
        )
    };
    let mut sharpness = Vec::new();
    for counts in [[21, 41], [41, 81]] {
        let (away, all, band) = run(counts, true);
        eprintln!(
            "{counts:?}, α = 0.1: away from the corner ε̄vp max {:.4}, p99/median {:.1}; top-5 % share within 0.1 m of it {:.3}",
            band.0, band.2, band.3
        );
        sharpness.push(band.2);
        eprintln!(
            "{counts:?}, α = 0.1: odd/even {:.3} mm away from the corner, largest jump {:.3} mm",
            away.odd_even * 1e3,
            all.neighbour_jump * 1e3
        );
        // measured 0.120 / 0.126 mm (1.5 %, 1.6 %) and 5.80 / 5.23 mm
        assert!(away.odd_even <= 0.05 * travel, "{counts:?}: {away:?}");
        assert!(all.neighbour_jump <= travel, "{counts:?}: {all:?}");
        let (away, all, _) = run(counts, false);
        eprintln!(
            "{counts:?}, no control: odd/even {:.3} mm away from the corner, largest jump {:.3} mm",
            away.odd_even * 1e3,
            all.neighbour_jump * 1e3
        );
        assert!(
            away.odd_even > 0.05 * travel && all.neighbour_jump > travel,
            "the measure must see the mode of the uncontrolled band: {away:?}, {all:?}"
        );
    }
    // away from the corner the band sharpens under refinement (measured
    // p99/median 28.2 → 47.7; the corner's share of the top-5 % strain
    // 0.58 → 0.39, its maximum ε̄vp 0.19 → 0.38: not converged)
    assert!(sharpness[1] > sharpness[0], "{sharpness:?}");
}
