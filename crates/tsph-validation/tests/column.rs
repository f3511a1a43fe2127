//! The confined column (2D plane strain and 3D) against d'Alembert with the
//! constrained modulus and against the 1D bar run with that modulus.

use tsph_validation::column::{constrained_modulus, run_probe};
use tsph_validation::scene;

type History = Vec<(f64, f64)>;

const E: f64 = 8e7;
const NU: f64 = 0.3;
const RHO: f64 = 2000.0;
/// Drive duration (s) and column height (m).
const TF: f64 = 2.5e-3;
const L: f64 = 1.0;

fn wave() -> (f64, f64, f64) {
    let m = constrained_modulus(E, NU);
    let cp = (m / RHO).sqrt();
    (m, cp, 2.0 * RHO * cp * 1.0)
}

/// Mean |σ| over the plateau at the base, `t0 + 1 ms < t < t0 + tf − 0.5 ms`.
fn plateau_mean(h: &History, t0: f64) -> f64 {
    let p: Vec<f64> = h
        .iter()
        .filter(|(t, _)| *t > t0 + 1e-3 && *t < t0 + TF - 0.5e-3)
        .map(|(_, s)| s.abs())
        .collect();
    p.iter().sum::<f64>() / p.len() as f64
}

/// First time |σ| reaches half the plateau.
fn arrival(h: &History, plateau: f64) -> f64 {
    h.iter()
        .find(|(_, s)| s.abs() >= 0.5 * plateau)
        .map(|p| p.0)
        .expect("the wave arrives")
}

/// (max, mean) over the history of |a − b|, both sampled every step.
fn difference(a: &History, b: &History) -> (f64, f64) {
    assert_eq!(a.len(), b.len(), "same number of steps");
    let d: Vec<f64> = a.iter().zip(b).map(|(x, y)| (x.1 - y.1).abs()).collect();
    (
        d.iter().copied().fold(0.0, f64::max),
        d.iter().sum::<f64>() / d.len() as f64,
    )
}

/// The 1D bar with E = M and `n` particles over the height.
fn bar(n: usize) -> (History, f64) {
    let (m, _, _) = wave();
    let o = [
        format!("material.elastic.youngs_modulus={m}"),
        "time.end=0.008".to_string(),
        format!("geometry.lattice.real_counts=[{n}]"),
    ];
    run_probe::<1>(&scene("bar-1d-elastic.json"), &o, "stress_at_L").expect("bar runs")
}

/// A column scene with `n` particles over the height (5 across, the same
/// spacing), with `extra` overrides.
fn column<const D: usize>(n: usize, extra: &[&str]) -> (History, f64) {
    let file = if D == 2 {
        "confined-column-2d.json"
    } else {
        "confined-column-3d.json"
    };
    let w = 4.0 / (n - 1) as f64;
    let c = w / 2.0;
    let lateral = |v: f64| {
        if D == 2 {
            format!("[{c},{v}]")
        } else {
            format!("[{c},{v},{c}]")
        }
    };
    let mut o = vec![
        if D == 2 {
            format!("geometry.lattice.real_counts=[5,{n}]")
        } else {
            format!("geometry.lattice.real_counts=[5,{n},5]")
        },
        if D == 2 {
            format!("geometry.lattice.max=[{w},1.0]")
        } else {
            format!("geometry.lattice.max=[{w},1.0,{w}]")
        },
        format!("probes.0.position={}", lateral(0.0)),
        format!("probes.1.position={}", lateral(0.5)),
        format!("probes.2.position={}", lateral(0.5)),
    ];
    o.extend(extra.iter().map(|s| s.to_string()));
    run_probe::<D>(&scene(file), &o, "stress_at_base").expect("column runs")
}

/// The shipped columns (tensor-product kernel): d'Alembert's plateau and
/// arrival, and the 1D bar's history to round-off. Every row of a
/// laterally uniform field sees the 1D stencil times a constant that the
/// corrections normalise away, so the only difference is round-off
/// (measured: 6e-14 of the plateau in 2D, 5e-13 in 3D, over 228 steps). The scenes have 100: at 50 the plateau
/// mean is 1.0 % low, the bar's as well (the oscillation behind the front,
/// sampled over 1 ms), at 100 0.13 %.
/// 1e-9 leaves four orders for round-off and fails on any error of the
/// lateral images: the corner image volumes fixed in this version made it
/// 4e-4.
#[test]
fn confined_columns_match_dalembert_and_reproduce_the_1d_bar() {
    let (_, cp, plateau) = wave();
    let t0 = L / cp;
    let dy = L / 99.0;
    let (bar, dt1) = bar(100);
    for (d, (col, dt)) in [
        (
            2,
            run_probe::<2>(&scene("confined-column-2d.json"), &[], "stress_at_base"),
        ),
        (
            3,
            run_probe::<3>(&scene("confined-column-3d.json"), &[], "stress_at_base"),
        ),
    ]
    .map(|(d, r)| (d, r.expect("column runs")))
    {
        assert!((dt - dt1).abs() < 1e-15 * dt1, "same time step");
        let mean = plateau_mean(&col, t0);
        let late = (arrival(&col, plateau) - t0) * cp / dy;
        let (max, _) = difference(&bar, &col);
        eprintln!(
            "{d}D column: plateau mean / 2ρc_p v0 = {:.5}; half-height arrival − t0 = {late:.2} Δy/c_p; max |Δσ| vs the 1D bar = {:.1e} of the plateau",
            mean / plateau,
            max / plateau
        );
        assert!((mean / plateau - 1.0).abs() <= 0.01, "{d}D plateau");
        assert!(late.abs() <= 5.0, "{d}D arrival");
        assert!(max <= 1e-9 * plateau, "{d}D column vs 1D bar: {max}");
    }
}

/// With the paper's radial kernel a row sees the radial kernel summed over
/// the lateral particles: another 1D stencil, with another front. The
/// columns then differ from the bar at the fronts (the plateau is the
/// same); the mean difference over the history is the measure. It
/// must be a discretisation error, so it must fall under refinement
/// (measured, mean of the plateau: 2D 0.72 % → 0.65 %, 3D 1.47 % → 1.25 %
/// from 50 to 100 particles over the height; it falls slowly because the
/// fronts are jumps).
#[test]
fn with_the_radial_kernel_the_columns_differ_from_the_bar_at_the_fronts_less_when_refined() {
    let (_, cp, plateau) = wave();
    let t0 = L / cp;
    let radial = ["discretisation.kernel=\"radial\""];
    let mut means = Vec::new();
    for n in [50, 100] {
        let (b, _) = bar(n);
        let (c2, _) = column::<2>(n, &radial);
        let (c3, _) = column::<3>(n, &radial);
        let (m2, a2) = difference(&b, &c2);
        let (m3, a3) = difference(&b, &c3);
        eprintln!(
            "radial kernel, {n} particles over the height: |Δσ| vs the 1D bar, of the plateau: 2D mean {:.4} max {:.4}; 3D mean {:.4} max {:.4}",
            a2 / plateau,
            m2 / plateau,
            a3 / plateau,
            m3 / plateau
        );
        for (d, c) in [(2, &c2), (3, &c3)] {
            let mean = plateau_mean(c, t0);
            assert!(
                (mean / plateau - 1.0).abs() <= 0.01,
                "{d}D radial plateau at {n}: {}",
                mean / plateau
            );
        }
        means.push((a2 / plateau, a3 / plateau));
    }
    assert!(
        means[0].0 <= 0.01,
        "2D radial column vs bar: {}",
        means[0].0
    );
    assert!(means[1].0 < means[0].0, "2D difference falls: {means:?}");
    assert!(means[1].1 < means[0].1, "3D difference falls: {means:?}");
}

/// The column reference of the studies (`"reference": "column"`): the
/// shipped 2D column's base stress scored as the bar's `e` against
/// d'Alembert with the constrained modulus, plus the plateau mean against
/// `2 ρ c_p v0`; and the same column with E 5 % off scored against the
/// correct reference. Measured: e 0.0744 and plateau 0.13 % (correct),
/// e 0.0702 and 2.41 % (E 5 % high: the earlier front offsets part of its
/// smearing, so e alone would pass), e 0.1168 and 2.23 % (E 5 % low). The bounds are the measured values
/// plus a margin (e 0.080, 7.5 % of it; plateau 0.5 %, against a 2.5 %
/// change of `2 ρ c_p v0` for 5 % of E), and each wrong modulus fails one.
#[test]
fn the_column_reference_catches_a_modulus_5_percent_off() {
    use tsph_validation::column::scored;
    let file = scene("confined-column-2d.json");
    let (e_bound, plateau_bound) = (0.080, 0.005);
    let plateau = |r: &tsph_validation::bar::BarRun| {
        (r.plateau_mean() - r.bar.reflected()).abs() / r.bar.reflected()
    };
    let passes =
        |r: &tsph_validation::bar::BarRun| r.error() <= e_bound && plateau(r) <= plateau_bound;
    let correct = scored::<2>(&file, &[]).expect("column runs");
    eprintln!(
        "column, correct: e {:.4}, plateau {:.4}",
        correct.error(),
        plateau(&correct)
    );
    assert!(passes(&correct));
    for (set, what) in [(E * 1.05, "E + 5 %"), (E * 0.95, "E − 5 %")] {
        let o = [format!("material.elastic.youngs_modulus={set}")];
        let mut r = scored::<2>(&file, &o).expect("column runs");
        r.score_against(&correct);
        eprintln!(
            "column, {what}: e {:.4}, plateau {:.4}",
            r.error(),
            plateau(&r)
        );
        assert!(!passes(&r), "{what} passes the column checks");
    }
}
