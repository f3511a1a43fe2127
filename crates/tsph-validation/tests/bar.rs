//! The 1D bar against its analytic solutions (paper §4.1, eq. 25;
//! d'Alembert for the elastic bar). The reference is computed from each
//! scene's own parameters, so the same checks hold for other E, ρ, v0, γ,
//! L and tf.

use tsph_validation::analytic::Bar;
use tsph_validation::bar::{BarRun, run_bar};
use tsph_validation::scene;

fn run(name: &str, n: usize, extra: &[&str]) -> BarRun {
    let mut o: Vec<String> = extra.iter().map(|s| s.to_string()).collect();
    o.push(format!("geometry.lattice.real_counts=[{n}]"));
    let sc = tsph_io::load(&scene(name), &o).expect("scene loads");
    let bar = Bar::from_scene(&sc).expect("bar parameters");
    run_bar(&scene(name), &o, "stress_at_L", bar.tr() + 1e-3).expect("bar runs")
}

/// A second parameter set for which eq. 25 applies: stiffer, denser, longer
/// bar, a slower and longer pulse, a higher yield stress and a lower
/// fluidity.
const OTHER: &[&str] = &[
    "material.elastic.youngs_modulus=2e8",
    "material.density=2500",
    "material.viscoplastic.yield_stress=7e5",
    "material.viscoplastic.fluidity=0.5",
    "material.viscoplastic.hardening_modulus=-2e7",
    "geometry.lattice.max=[1.5]",
    "boundaries.0.conditions.0.velocity.value.step.value=0.8",
    "boundaries.0.conditions.0.velocity.value.step.end=0.003",
    "probes.0.position=[1.5]",
    "probes.1.position=[0.75]",
    "probes.2.position=[0.75]",
];

// The bounds below are the measured values plus about 15 % (30 % where
// the value is small enough that a 15 % margin is below the changes a
// round-off-level edit of the scheme can make): the computation is
// deterministic, so the margin only admits small scheme changes, and a
// larger change of the physics is meant to fail.
// `the_bar_checks_catch_a_modulus_5_percent_off_and_a_fluidity_10_percent_off`
// shows that a wrong parameter does.

/// Measured e = 0.1098 at 50 real particles.
#[test]
fn viscoplastic_bar_at_the_papers_resolution() {
    let r = run("bar-1d.json", 50, &[]);
    assert!(r.bar.eq25_applies());
    let e = r.error();
    eprintln!("bar-1d, 50 real particles: e = {e:.4}");
    assert!(e <= 0.125, "e = {e}");
}

#[test]
fn viscoplastic_bar_converges_under_refinement() {
    let es: Vec<f64> = [50, 100, 200, 400]
        .iter()
        .map(|&n| run("bar-1d.json", n, &[]).error())
        .collect();
    eprintln!("bar-1d e at 50/100/200/400: {es:.4?}");
    for w in es.windows(2) {
        assert!(w[1] < w[0], "e must decrease under refinement: {es:?}");
    }
    // measured 0.1098 / 0.0809 / 0.0529 / 0.0351: observed order 0.44,
    // 0.61, 0.59 (the front is a discontinuity: below first order)
    assert!(es[3] <= 0.040, "e at 400 = {}", es[3]);
    let order = (es[1] / es[3]).log2() / 2.0;
    assert!(order >= 0.5, "observed order from 100 to 400: {order}");
}

#[test]
fn viscoplastic_plateau_follows_the_analytic_line_at_200() {
    let r = run("bar-1d.json", 200, &[]);
    let d = r.plateau_max_deviation();
    eprintln!("bar-1d, 200: plateau max deviation {d:.4}");
    // measured 0.0140
    assert!(d <= 0.016, "{d}");
}

#[test]
fn another_parameter_set_meets_the_same_bounds() {
    let r = run("bar-1d.json", 50, OTHER);
    assert!(r.bar.eq25_applies(), "{:?}", r.bar);
    assert!((r.bar.t0() - 1.5 / (2e8f64 / 2500.0).sqrt()).abs() < 1e-12);
    // measured e = 0.1016 at 50 and a plateau deviation of 0.0158 at 200
    assert!(r.error() <= 0.115, "e = {}", r.error());
    let r = run("bar-1d.json", 200, OTHER);
    assert!(
        r.plateau_max_deviation() <= 0.018,
        "{}",
        r.plateau_max_deviation()
    );
}

/// The checks are not blind: a solver whose relaxation rate differs from
/// the reference by 60 % is caught by the plateau check, and the literal
/// eq. (19)–(20) correction, which is inexact at the bar ends, is caught by
/// the error bound.
#[test]
fn the_bar_checks_fail_when_the_physics_breaks() {
    let mut r = run("bar-1d.json", 200, &["material.viscoplastic.fluidity=1.6"]);
    r.bar.fluidity = 1.0;
    assert!(
        r.plateau_max_deviation() > 0.02,
        "{}",
        r.plateau_max_deviation()
    );
    let r = run(
        "bar-1d.json",
        50,
        &["discretisation.correction=gradient_matrix_only"],
    );
    assert!(r.error() > 0.125, "{}", r.error());
}

/// The reference and the bounds are sharp enough to catch a wrong
/// parameter of the size a user could mistype: the modulus 5 % off or the
/// fluidity 10 % off, either way, each run against the reference of the
/// correct parameters. At 50–400 particles the scheme's own relaxation
/// bias is larger than a 10 % change of γ (a fluidity 10 % low even fits
/// the reference better there: e 0.0299 against 0.0351 at 400), so this
/// runs at 1600 real particles, where the correct run's plateau deviation
/// (0.0042) is below every wrong one's (≥ 0.0074). Measured at 1600:
///
/// | run | e | plateau deviation |
/// | --- | --- | --- |
/// | correct | 0.0154 | 0.0042 |
/// | E + 5 % | 0.0539 | 0.0262 |
/// | E − 5 % | 0.0746 | 0.0207 |
/// | γ + 10 % | 0.0217 | 0.0151 |
/// | γ − 10 % | 0.0148 | 0.0074 |
///
/// and on the second parameter set (γ = 0.5 1/s) the plateau deviation is
/// 0.0002 against 0.0125 / 0.0123 with γ 10 % high / low.
#[test]
fn the_bar_checks_catch_a_modulus_5_percent_off_and_a_fluidity_10_percent_off() {
    let (e_bound, plateau_bound) = (0.018, 0.0055);
    let passes = |r: &BarRun| r.error() <= e_bound && r.plateau_max_deviation() <= plateau_bound;
    let correct = run("bar-1d.json", 1600, &[]);
    eprintln!(
        "1600, correct: e {:.4}, plateau {:.4}",
        correct.error(),
        correct.plateau_max_deviation()
    );
    assert!(passes(&correct));
    let wrong = [
        ("material.elastic.youngs_modulus=8.4e7", "E + 5 %"),
        ("material.elastic.youngs_modulus=7.6e7", "E − 5 %"),
        ("material.viscoplastic.fluidity=1.1", "γ + 10 %"),
        ("material.viscoplastic.fluidity=0.9", "γ − 10 %"),
    ];
    for (set, what) in wrong {
        let mut r = run("bar-1d.json", 1600, &[set]);
        // scored against the reference of the correct parameters
        r.score_against(&correct);
        eprintln!(
            "1600, {what}: e {:.4}, plateau {:.4}",
            r.error(),
            r.plateau_max_deviation()
        );
        assert!(!passes(&r), "{what} passes the bar checks");
    }
    let other = run("bar-1d.json", 1600, OTHER);
    assert!(
        other.plateau_max_deviation() <= 1e-3,
        "{}",
        other.plateau_max_deviation()
    );
    for gamma in ["0.55", "0.45"] {
        let mut o = OTHER.to_vec();
        let set = format!("material.viscoplastic.fluidity={gamma}");
        o.push(&set);
        let mut r = run("bar-1d.json", 1600, &o);
        r.score_against(&other);
        assert!(
            r.plateau_max_deviation() > 1e-3,
            "γ = {gamma}: {}",
            r.plateau_max_deviation()
        );
    }
}

/// Where eq. 25 does not hold the run is scored against the
/// method-of-characteristics reference (`tests/characteristics.rs`), and
/// the scheme converges to it. The incident wave yields with E doubled
/// (ρ c v0 = 5.7e5 Pa > σY) or with σY = 3e5 Pa; eq. 25's line is 0.27 –
/// 0.31 away there. Measured e against the reference:
///
/// | set | 50 | 200 | 400 |
/// | --- | --- | --- | --- |
/// | E doubled | 0.0385 | 0.0230 | 0.0171 |
/// | σY = 3e5 | 0.0551 | 0.0321 | 0.0246 |
///
/// (0.0094 and 0.0138 at 1600), bounded by the measured values plus 15 %.
/// On the E-doubled set a modulus 5 % low is caught at 400 (e 0.0467) and
/// one 5 % high at 1600 (0.0159 against 0.0094), a fluidity 10 % low at
/// 400 (0.0250 against 0.0171). A fluidity 10 % high is not caught at
/// these resolutions (e 0.0130 at 400, 0.0085 at 1600): the smeared
/// front relaxes more slowly than the sharp one, a bias of the same size
/// as the 10 % (the paper's set catches it at 1600, above).
#[test]
fn where_eq25_does_not_hold_the_bar_converges_to_the_characteristics_reference() {
    let sets = [
        (
            "E doubled",
            "material.elastic.youngs_modulus=1.6e8",
            [0.044, 0.0265, 0.0197],
        ),
        (
            "σY = 3e5",
            "material.viscoplastic.yield_stress=3e5",
            [0.063, 0.037, 0.0283],
        ),
    ];
    for (what, set, bounds) in sets {
        let mut es = Vec::new();
        for (n, bound) in [50, 200, 400].into_iter().zip(bounds) {
            let r = run("bar-1d.json", n, &[set]);
            assert!(!r.bar.eq25_applies() && r.reference().is_some(), "{what}");
            let e = r.error();
            eprintln!("{what}, {n}: e against the characteristics reference {e:.4}");
            assert!(e <= bound, "{what}, {n}: e = {e}");
            es.push(e);
        }
        assert!(es[0] > es[1] && es[1] > es[2], "{what}: {es:?}");
    }
    let correct = run(
        "bar-1d.json",
        400,
        &["material.elastic.youngs_modulus=1.6e8"],
    );
    for wrong in [
        "material.elastic.youngs_modulus=1.52e8",
        "material.viscoplastic.fluidity=0.9",
    ] {
        let o = ["material.elastic.youngs_modulus=1.6e8", wrong];
        let mut r = run("bar-1d.json", 400, &o);
        r.score_against(&correct);
        eprintln!("E doubled, 400, {wrong}: e {:.4}", r.error());
        assert!(r.error() > 0.0197, "{wrong}: {}", r.error());
    }
    let correct = run(
        "bar-1d.json",
        1600,
        &["material.elastic.youngs_modulus=1.6e8"],
    );
    let mut high = run(
        "bar-1d.json",
        1600,
        &["material.elastic.youngs_modulus=1.68e8"],
    );
    high.score_against(&correct);
    eprintln!(
        "E doubled, 1600: e {:.4}, E 5 % higher {:.4}",
        correct.error(),
        high.error()
    );
    assert!(correct.error() <= 0.0108, "{}", correct.error());
    assert!(high.error() > 0.0108, "{}", high.error());
}

#[test]
fn elastic_bar_plateau_arrival_and_overshoot() {
    let mut arrivals = Vec::new();
    for n in [50, 100, 200, 400] {
        let r = run("bar-1d-elastic.json", n, &[]);
        let b = r.bar;
        let c = b.wave_speed();
        let lag = r.half_height_arrival() - b.t0();
        let over = r.overshoot();
        eprintln!(
            "elastic bar, {n}: plateau mean / 2ρcv0 = {:.5}, arrival − t0 = {:.3e} s ({:.2} Δx/c), overshoot {:.2} % of 2ρcv0",
            r.plateau_mean() / b.reflected(),
            lag,
            lag * c / r.spacing,
            100.0 * over
        );
        if n == 50 {
            assert!((r.plateau_mean() / b.reflected() - 1.0).abs() <= 0.01);
        }
        assert!(
            lag.abs() <= 5.0 * r.spacing / c,
            "arrival lag {lag} s at {n}"
        );
        // The front of a second-order scheme overshoots (Gibbs); measured
        // 12.9 / 16.4 / 19.2 / 21.4 % at 50 / 100 / 200 / 400 particles,
        // arrival 1.79 / 2.14 / 2.56 / 3.06 Δx/c (converging in time).
        assert!(over < 0.245, "overshoot {over} at {n}");
        assert!(
            lag.abs() <= 3.5 * r.spacing / c,
            "arrival lag {lag} s at {n}"
        );
        arrivals.push(lag.abs());
    }
    for w in arrivals.windows(2) {
        assert!(w[1] < w[0], "arrival must converge to t0: {arrivals:?}");
    }
}

#[test]
fn elastic_bar_energy_residual_is_small_and_falls() {
    let mut res = Vec::new();
    for n in [100, 200, 400] {
        let r = run("bar-1d-elastic.json", n, &[]);
        let t0 = r.bar.t0();
        // from 0.2 t0 (before it, the external work is still of the order of
        // the kinetic energy of the driven particle) until the wave reaches
        // the fixed end
        let m = r.max_relative_residual(0.2 * t0, t0);
        eprintln!("elastic bar, {n}: max |residual| / external work on [0.2 t0, t0] = {m:.4}");
        res.push(m);
    }
    assert!(res[1] < 0.01, "200 particles: {}", res[1]);
    assert!(res[1] < res[0] && res[2] < res[1], "{res:?}");
}

/// Thread count does not change a single bit of the result.
#[test]
fn results_do_not_depend_on_the_number_of_threads() {
    let go = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("pool");
        pool.install(|| {
            let o = vec!["geometry.lattice.real_counts=[5000]".to_string()];
            run_bar(&scene("bar-1d.json"), &o, "stress_at_L", 2e-4)
                .expect("runs")
                .stress
        })
    };
    let a = go(1);
    let b = go(2);
    let c = go(3);
    assert_eq!(a, b);
    assert_eq!(a, c);
}

/// The backward-Euler source meets its bounds on the paper's bar
/// (measured e = 0.1074, 0.0796, 0.0524, 0.0349 at 50–400).
#[test]
fn implicit_source_meets_the_bar_bounds() {
    let o = ["discretisation.source_update=implicit"];
    let es: Vec<f64> = [50, 100, 200, 400]
        .iter()
        .map(|&n| run("bar-1d.json", n, &o).error())
        .collect();
    eprintln!("bar-1d, implicit source, e at 50/100/200/400: {es:.4?}");
    assert!(es[0] <= 0.122 && es[3] <= 0.040, "{es:?}");
    for w in es.windows(2) {
        assert!(w[1] < w[0], "{es:?}");
    }
}

/// A stiff source (E γ Δt / σY = 16, N = 1): the explicit source is
/// stopped with a diagnosis; the implicit one completes, and the local
/// return mapping keeps the stress at the fixed end below the elastic
/// reflection 2ρcv0. (The implicit source, interpolated from the virtual
/// particles, does not: the particle at the mirrored fixed end never
/// relaxes its own stress and peaks at 8.05e5 Pa, just above 2ρcv0 =
/// 8.0e5 Pa, where the local one peaks at 3.98e5 Pa ≈ σY.)
#[test]
fn a_stiff_source_is_stopped_explicitly_and_bounded_locally() {
    let stiff = [
        "material.viscoplastic.fluidity=1000",
        "material.viscoplastic.exponent=1",
    ];
    let sc = |extra: &str| {
        let mut o: Vec<String> = stiff.iter().map(|s| s.to_string()).collect();
        o.push(extra.to_string());
        o
    };
    let path = scene("bar-1d.json");
    let explicit = run_bar(
        &path,
        &sc("discretisation.source_update=explicit"),
        "stress_at_L",
        0.0085,
    );
    let err = explicit
        .expect_err("the explicit stiff source must be stopped")
        .to_string();
    assert!(err.contains("unstable"), "{err}");
    let peak = |update: &str| {
        let run = run_bar(
            &path,
            &sc(&format!("discretisation.source_update={update}")),
            "stress_at_L",
            0.0085,
        )
        .unwrap_or_else(|e| panic!("{update} completes: {e}"));
        let p = run.stress.iter().map(|(_, s)| s.abs()).fold(0.0, f64::max);
        (p, run.bar.reflected())
    };
    let (implicit, _) = peak("implicit");
    let (local, reflected) = peak("local");
    eprintln!("stiff source: peak |σ(L)| implicit {implicit:.4e} Pa, local {local:.4e} Pa");
    // measured 1.006 × 2ρcv0: just above the elastic reflection, not far
    assert!(implicit <= 1.02 * reflected, "{implicit}");
    assert!(local.is_finite() && local <= reflected, "{local}");
}

/// The local return mapping is robust at the extremes: on the paper's bar
/// (softening H = −E/10 down to the floor) with γ from 1e-2 to 1e6 1/s and
/// N = 0, 1, 10, every run completes, |σ(L)| never exceeds the elastic
/// reflection 2ρcv0 by more than its Gibbs overshoot (measured at most
/// 1.128 × 2ρcv0, at γ = 1e-2 where the bar is nearly elastic; the elastic
/// bar's overshoot is 12.9 % at 50 particles), and the energy account
/// never shows energy created (relative residual measured 0.0029 … 0.184,
/// numerical dissipation at the stiff end). Before the return's bracket
/// end was kept (`Perzyna::flow_implicit`), γ = 1e4 and 1e6 with N = 0
/// drove the wall particle through zero to 6.5e7 Pa.
#[test]
fn the_local_source_is_bounded_for_any_fluidity_and_exponent() {
    for gamma in ["1e-2", "1", "1e2", "1e4", "1e6"] {
        for n in ["0", "1", "10"] {
            let o = [
                format!("material.viscoplastic.fluidity={gamma}"),
                format!("material.viscoplastic.exponent={n}"),
                "discretisation.source_update=local".to_string(),
            ];
            let r = run_bar(&scene("bar-1d.json"), &o, "stress_at_L", 0.01)
                .unwrap_or_else(|e| panic!("γ = {gamma}, N = {n}: {e}"));
            let peak = r.stress.iter().map(|(_, s)| s.abs()).fold(0.0, f64::max);
            let residual = r
                .energy
                .last()
                .map(|&(_, work, res)| res / work.abs().max(f64::MIN_POSITIVE))
                .unwrap_or(0.0);
            // e against eq. 25 or the characteristics reference, scored for
            // N = 0 (exact relaxation; the sub-stepped N > 0 reference
            // would double the test's time)
            let e = if n == "0" { r.error() } else { f64::NAN };
            eprintln!(
                "γ = {gamma}, N = {n}: peak |σ(L)| / 2ρcv0 = {:.3}, residual {residual:.4}, e {e:.4}",
                peak / r.bar.reflected(),
            );
            assert!(
                peak <= 1.2 * r.bar.reflected(),
                "γ = {gamma}, N = {n}: {peak}"
            );
            assert!(
                residual > -0.01,
                "γ = {gamma}, N = {n}: energy created, {residual}"
            );
        }
    }
}

/// At the stiff end the local source converges to the characteristics
/// reference (which, with the paper's softening, drops the reflected
/// stress to the floor `r σY` within `1/γ`): γ = 1e4 1/s, N = 0, measured
/// e = 0.2597 / 0.0892 / 0.0341 at 50 / 200 / 800 real particles (the
/// same at γ = 1e6), bounded by those plus 15 %. At 50 the relaxation
/// is not resolved: e is 2.3 times that of the paper's γ = 1. (At
/// γ = 1e2 the error is not monotone, 0.119 / 0.206 / 0.052: the
/// relaxation time 1/γ then spans a few steps at 200; not asserted.)
#[test]
fn the_local_source_converges_to_the_reference_at_the_stiff_end() {
    let mut es = Vec::new();
    for (n, bound) in [(50, 0.30), (200, 0.103), (800, 0.039)] {
        let o = [
            "material.viscoplastic.fluidity=1e4",
            "discretisation.source_update=local",
        ];
        let r = run("bar-1d.json", n, &o);
        assert!(r.reference().is_some());
        let e = r.error();
        eprintln!("γ = 1e4, N = 0, local, {n}: e {e:.4}");
        assert!(e <= bound, "{n}: {e}");
        es.push(e);
    }
    assert!(es[0] > es[1] && es[1] > es[2], "{es:?}");
}
