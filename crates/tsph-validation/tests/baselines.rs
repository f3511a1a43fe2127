//! The baselines verified on their own before they are compared with
//! Taylor-SPH: each reproduces the elastic bar (d'Alembert: |σ(L)| = 2ρcv0 on
//! t0 < t < tr) and converges under refinement on the viscoplastic bar
//! (eq. 25).

use tsph_validation::baselines::{BarProblem, Method};
use tsph_validation::scene;

fn problem(name: &str, n: usize) -> BarProblem {
    BarProblem::from_scene(
        &scene(name),
        &[format!("geometry.lattice.real_counts=[{n}]")],
    )
    .expect("scene")
}

#[test]
fn every_baseline_reproduces_dalembert() {
    for m in Method::ALL {
        let p = problem("bar-1d-elastic.json", 200);
        let r = p.run(m, p.bar.tr());
        let plateau = r.plateau_mean() / p.bar.reflected();
        eprintln!("{}: elastic plateau {plateau:.4}", m.label());
        // the plateau mean over t0 + 1 ms .. tr − 0.5 ms; the collocated SPH
        // rings most (±1 %), the FEM schemes within 0.2 %
        assert!(
            (plateau - 1.0).abs() < 0.015,
            "{}: plateau {plateau}",
            m.label()
        );
    }
}

#[test]
fn every_baseline_converges_on_the_viscoplastic_bar() {
    for m in Method::ALL {
        let e: Vec<f64> = [50, 100, 200]
            .iter()
            .map(|&n| {
                let p = problem("bar-1d.json", n);
                p.run(m, p.bar.tr()).error()
            })
            .collect();
        eprintln!("{}: e = {e:?}", m.label());
        assert!(
            e[0] > e[1] && e[1] > e[2],
            "{}: e does not fall: {e:?}",
            m.label()
        );
        assert!(e[2] < 0.12, "{}: e at 200 = {}", m.label(), e[2]);
    }
}

#[test]
fn a_broken_baseline_fails_the_checks() {
    // a 20 % wrong modulus in the problem the baseline solves moves its
    // plateau away from the analytic 2ρcv0 of the scene
    let mut p = problem("bar-1d-elastic.json", 200);
    let reference = p.bar.reflected();
    p.bar.youngs_modulus *= 1.2;
    let r = p.run(Method::FemTaylorGalerkin, p.bar.tr());
    let plateau = r.plateau_mean() / reference;
    assert!((plateau - 1.0).abs() > 0.05, "plateau {plateau}");
}
