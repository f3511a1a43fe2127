//! The method-of-characteristics reference of the bar
//! (`tsph_validation::characteristics`) checked against what is known
//! independently of it: eq. 25 and d'Alembert where they hold, its own
//! refinement where they do not, and the two limits of the Perzyna law
//! (γ → 0 is elastic, γ → ∞ is rate-independent plasticity).

use tsph_validation::analytic::Bar;
use tsph_validation::bar::History;
use tsph_validation::characteristics::{Characteristics, interpolate};

fn wall(bar: Bar, cells: usize) -> History {
    Characteristics::new(bar, cells)
        .expect("valid reference")
        .wall_stress(bar.tr() + 1e-3)
}

/// 999 times evenly inside `t0 < t < tr`.
fn window(bar: &Bar) -> impl Iterator<Item = f64> + '_ {
    (1..1000).map(|k| bar.t0() + (bar.tr() - bar.t0()) * k as f64 / 1000.0)
}

/// Largest `| |σ_h| − f |` over `2 ρ c v0` at the times of `h` in
/// `t0 + Δt ≤ t ≤ tr − Δt`: the grid puts the jumps at `t0` and `tr` to
/// within one step (`tr` falls between nodes when `tf c / Δx` is not a
/// whole number), so the comparison leaves one step at each end.
fn nodal_deviation(bar: &Bar, h: &History, dt: f64, f: impl Fn(f64) -> f64) -> f64 {
    h.iter()
        .filter(|(t, _)| *t >= bar.t0() + dt && *t <= bar.tr() - dt)
        .map(|(t, s)| (s.abs() - f(*t)).abs() / bar.reflected())
        .fold(0.0, f64::max)
}

/// Mean and largest `| |σ_h| − f |` on the window, over `2 ρ c v0`.
fn deviation(bar: &Bar, h: &History, f: impl Fn(f64) -> f64) -> (f64, f64) {
    let d: Vec<f64> = window(bar)
        .map(|t| (interpolate(h, t).abs() - f(t)).abs() / bar.reflected())
        .collect();
    (
        d.iter().sum::<f64>() / d.len() as f64,
        d.iter().cloned().fold(0.0, f64::max),
    )
}

/// Mean `|σ_a − σ_b|` on the window over `2 ρ c v0`.
fn difference(bar: &Bar, a: &History, b: &History) -> f64 {
    deviation(bar, a, |t| interpolate(b, t).abs()).0
}

/// Where eq. 25 holds the reference reproduces it at its nodes to the
/// staircase of its node-wise relaxation, `E γ Δt / 2`, at every
/// resolution (measured: the largest deviation is that bound to
/// round-off, 1e-3 / 5e-4 / 2.5e-4 / 1.25e-4 of `2 ρ c v0` on 250 / 500 /
/// 1000 / 2000 cells of the paper's bar), on the paper's bar and on a
/// second set with other E, ρ, L, v0, tf, σY, γ and H. A modulus 5 % off
/// or a fluidity 10 % off breaks that bound by far.
#[test]
fn the_reference_reproduces_eq25_where_it_holds() {
    let mut other = Bar::paper();
    other.youngs_modulus = 2e8;
    other.density = 2500.0;
    other.yield_stress = 7e5;
    other.fluidity = 0.5;
    other.hardening = -2e7;
    other.length = 1.5;
    other.v0 = 0.8;
    other.pulse = 3e-3;
    for bar in [Bar::paper(), other] {
        assert!(bar.eq25_applies(), "{bar:?}");
        for cells in [250, 500, 1000, 2000] {
            let m = Characteristics::new(bar, cells).unwrap();
            let staircase = bar.youngs_modulus * bar.fluidity * m.dt() / 2.0 / bar.reflected();
            let max = nodal_deviation(&bar, &wall(bar, cells), m.dt(), |t| bar.magnitude(t));
            eprintln!("{cells} cells: max {max:.3e}, E γ Δt / 2 = {staircase:.3e}");
            assert!(
                max <= staircase * (1.0 + 1e-6),
                "{cells}: {max} > {staircase}"
            );
        }
        for (what, wrong) in [
            (
                "E + 5 %",
                Bar {
                    youngs_modulus: 1.05 * bar.youngs_modulus,
                    ..bar
                },
            ),
            (
                "γ + 10 %",
                Bar {
                    fluidity: 1.1 * bar.fluidity,
                    ..bar
                },
            ),
        ] {
            let dt = Characteristics::new(wrong, 1000).unwrap().dt();
            let max = nodal_deviation(&bar, &wall(wrong, 1000), dt, |t| bar.magnitude(t));
            eprintln!("{what}: max {max:.3e}");
            assert!(max > 1e-2, "{what}: {max}");
        }
    }
}

/// The elastic bar: d'Alembert's `2 ρ c v0` exactly (γ = 0, and a yield
/// stress above the reflection).
#[test]
fn the_reference_is_dalembert_for_an_elastic_bar() {
    for bar in [
        Bar {
            fluidity: 0.0,
            ..Bar::paper()
        },
        Bar {
            yield_stress: 1e6,
            ..Bar::paper()
        },
    ] {
        assert!(bar.elastic());
        let (_, max) = deviation(&bar, &wall(bar, 400), |_| bar.reflected());
        assert!(max <= 1e-12, "{max}");
    }
}

/// Where eq. 25 does not hold (the incident wave yields: E doubled, or
/// σY = 3e5 Pa; N = 1) the reference converges under refinement (measured
/// mean changes 3.1e-3 → 8.9e-4, 2.9e-3 → 1.9e-3 and 6.5e-3 → 2.4e-3 of
/// `2 ρ c v0` from 250 → 500 to 500 → 1000 cells), and eq. 25's line is
/// 0.27–1.1 away from it: a formula that does not apply.
#[test]
fn where_eq25_does_not_hold_the_reference_converges_and_differs_from_it() {
    let cases = [
        (
            "E doubled",
            Bar {
                youngs_modulus: 1.6e8,
                ..Bar::paper()
            },
            0.25,
        ),
        (
            "σY = 3e5",
            Bar {
                yield_stress: 3e5,
                ..Bar::paper()
            },
            0.25,
        ),
        (
            "N = 1, γ = 25",
            Bar {
                exponent: 1.0,
                fluidity: 25.0,
                ..Bar::paper()
            },
            0.9,
        ),
    ];
    for (what, bar, away) in cases {
        assert!(!bar.eq25_applies(), "{what}");
        let h: Vec<History> = [250, 500, 1000].iter().map(|&c| wall(bar, c)).collect();
        let d = [
            difference(&bar, &h[0], &h[1]),
            difference(&bar, &h[1], &h[2]),
        ];
        let eq25 =
            |t: f64| bar.reflected() - 0.5 * bar.youngs_modulus * bar.fluidity * (t - bar.t0());
        let (formula, _) = deviation(&bar, &h[2], eq25);
        eprintln!(
            "{what}: changes {:.2e}, {:.2e}; eq. 25 off by {formula:.3}",
            d[0], d[1]
        );
        assert!(d[1] < d[0] && d[1] <= 3e-3, "{what}: {d:?}");
        assert!(formula > away, "{what}: {formula}");
    }
}

/// The limits of the law. γ → 0: the reflected stress stays at
/// `2 ρ c v0`. γ → ∞ without hardening: rate-independent perfect
/// plasticity, the wall at `σY` for N = 0 and 1. For N = 10 the
/// overstress `(|σ| − σY)/σY = (ε̇vp/γ)^{1/N}` falls only as `γ^{-1/10}`
/// (34 % at γ = 1e6): a hundredfold γ divides it by `100^{1/10}` = 1.585,
/// measured within 2 %. γ → ∞ with the paper's softening and N = 0: the
/// yield stress softens at once to the floor `r σY`.
#[test]
fn the_reference_has_the_elastic_and_the_rate_independent_limits() {
    let slow = Bar {
        fluidity: 1e-9,
        ..Bar::paper()
    };
    let (_, max) = deviation(&slow, &wall(slow, 400), |_| slow.reflected());
    assert!(max <= 1e-9, "γ → 0: {max}");
    // the mean and largest |σ(L)|/σY − 1 after the front has passed
    let overstress = |n: f64, fluidity: f64| {
        let stiff = Bar {
            fluidity,
            exponent: n,
            hardening: 0.0,
            ..Bar::paper()
        };
        let h = wall(stiff, 250);
        let o: Vec<f64> = window(&stiff)
            .filter(|&t| t > stiff.t0() + 1e-4)
            .map(|t| interpolate(&h, t).abs() / stiff.yield_stress - 1.0)
            .collect();
        let mean = o.iter().sum::<f64>() / o.len() as f64;
        (mean, o.iter().map(|x| x.abs()).fold(0.0, f64::max))
    };
    for (n, tol) in [(0.0, 1e-9), (1.0, 1e-3)] {
        let (_, worst) = overstress(n, 1e6);
        eprintln!("γ = 1e6, N = {n}, H = 0: |σ(L)| / σY − 1 up to {worst:.2e}");
        assert!(worst <= tol, "N = {n}: {worst}");
    }
    let (o6, _) = overstress(10.0, 1e6);
    let (o8, _) = overstress(10.0, 1e8);
    let ratio = o6 / o8;
    eprintln!("N = 10: overstress {o6:.4} at γ = 1e6, {o8:.4} at 1e8, ratio {ratio:.4}");
    assert!((ratio / 100f64.powf(0.1) - 1.0).abs() <= 0.02, "{ratio}");
    let soft = Bar {
        fluidity: 1e6,
        ..Bar::paper()
    };
    let h = wall(soft, 500);
    let floor = soft.floor_ratio * soft.yield_stress;
    let worst = window(&soft)
        .filter(|&t| t > soft.t0() + 1e-4)
        .map(|t| (interpolate(&h, t).abs() / floor - 1.0).abs())
        .fold(0.0, f64::max);
    assert!(worst <= 1e-3, "softening to the floor: {worst}");
}

/// The default sub-step tolerance of the `N > 0` relaxation costs a
/// tenth of the grid's own error or less: a tolerance 100 times smaller
/// changes the wall stress by 2.5e-4 of `2 ρ c v0` at 100 cells (N = 1,
/// γ = 25), where halving the cells changes it by 3.3e-2.
#[test]
fn the_sub_step_tolerance_is_tight_enough() {
    let bar = Bar {
        exponent: 1.0,
        fluidity: 25.0,
        ..Bar::paper()
    };
    let m = Characteristics::new(bar, 100).unwrap();
    let a = m.clone().wall_stress(bar.tr());
    let tight = m.with_tolerance(1e-5).wall_stress(bar.tr());
    let coarse = Characteristics::new(bar, 50).unwrap().wall_stress(bar.tr());
    let d = difference(&bar, &a, &tight);
    let grid = difference(&bar, &a, &coarse);
    eprintln!("tolerance 1e-3 against 1e-5: {d:.2e}; 100 against 50 cells: {grid:.2e}");
    assert!(d <= 0.1 * grid, "{d} against {grid}");
}

/// Bad parameters are errors, not a wrong reference.
#[test]
fn the_reference_rejects_what_it_cannot_solve() {
    assert!(Characteristics::new(Bar::paper(), 0).is_err());
    assert!(
        Characteristics::new(
            Bar {
                hardening: -8e7,
                ..Bar::paper()
            },
            10
        )
        .is_err()
    );
    assert!(
        Characteristics::new(
            Bar {
                density: 0.0,
                ..Bar::paper()
            },
            10
        )
        .is_err()
    );
}
