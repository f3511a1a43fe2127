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

#[test]
fn viscoplastic_bar_at_the_papers_resolution() {
    let r = run("bar-1d.json", 50, &[]);
    assert!(r.bar.eq25_applies());
    let e = r.error();
    eprintln!("bar-1d, 50 real particles: e = {e:.4}");
    assert!(e <= 0.15, "e = {e}");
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
    assert!(es[3] <= 0.05, "e at 400 = {}", es[3]);
}

#[test]
fn viscoplastic_plateau_follows_the_analytic_line_at_200() {
    let r = run("bar-1d.json", 200, &[]);
    let d = r.plateau_max_deviation();
    eprintln!("bar-1d, 200: plateau max deviation {d:.4}");
    assert!(d <= 0.02, "{d}");
}

#[test]
fn another_parameter_set_meets_the_same_bounds() {
    let r = run("bar-1d.json", 50, OTHER);
    assert!(r.bar.eq25_applies(), "{:?}", r.bar);
    assert!((r.bar.t0() - 1.5 / (2e8f64 / 2500.0).sqrt()).abs() < 1e-12);
    assert!(r.error() <= 0.15, "e = {}", r.error());
    let r = run("bar-1d.json", 200, OTHER);
    assert!(
        r.plateau_max_deviation() <= 0.02,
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
    assert!(r.error() > 0.15, "{}", r.error());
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
        // 6–19 % from 50 to 400 particles. 25 % flags a change of scheme.
        assert!(over < 0.25, "overshoot {over} at {n}");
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

/// The backward-Euler source meets the same bounds on the paper's bar
/// (measured e = 0.128, 0.089, 0.055, 0.037 at 50–400).
#[test]
fn implicit_source_meets_the_bar_bounds() {
    let o = ["discretisation.source_update=implicit"];
    let es: Vec<f64> = [50, 100, 200, 400]
        .iter()
        .map(|&n| run("bar-1d.json", n, &o).error())
        .collect();
    eprintln!("bar-1d, implicit source, e at 50/100/200/400: {es:.4?}");
    assert!(es[0] <= 0.15 && es[3] <= 0.05, "{es:?}");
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
    assert!(implicit.is_finite());
    assert!(local.is_finite() && local <= reflected, "{local}");
}
