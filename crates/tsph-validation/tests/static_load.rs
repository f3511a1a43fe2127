//! Loads and damping: a bar held at x = 0, free at x = L, under a body
//! force b spread over the whole bar (total F = b L per unit section),
//! damped to rest. The static stress is σ(x) = b (L − x), linear, which the
//! corrected operators reproduce exactly; the damping vanishes at rest, so
//! two damping coefficients give the same static answer. The wall is a
//! mirrored rigid wall (in 1D the symmetry condition: v odd, σ even): with
//! v = 0 imposed directly (`fixed`) the particle next to the wall keeps
//! drifting at constant speed under a static load (a zero-frequency mode of
//! the direct treatment), and the stress stays 6 % off.

use std::path::Path;
use tsph_core::Solver;

fn scene(damping: f64) -> String {
    format!(
        r#"{{
  "name": "hanging-bar", "dimension": 1,
  "geometry": {{ "lattice": {{ "min": [0.0], "max": [1.0], "real_counts": [40] }} }},
  "material": {{ "density": 2000.0, "elastic": {{ "youngs_modulus": 8e7 }} }},
  "discretisation": {{ "smoothing_ratio": 0.9, "courant": 0.8, "mass_damping": {damping} }},
  "time": {{ "end": 1.0 }},
  "boundaries": [
    {{ "name": "wall", "select": {{ "side": "x_min" }}, "conditions": [ {{ "symmetry": {{}} }} ] }},
    {{ "name": "free", "select": {{ "side": "x_max" }}, "conditions": [ {{ "traction_free": {{}} }} ] }}
  ],
  "loads": [ {{ "name": "gravity", "select": {{ "box": {{ "min": [0.0], "max": [1.0] }} }}, "component": "x", "total": 19620.0 }} ]
}}"#
    )
}

fn at_rest(damping: f64) -> (Vec<f64>, Vec<f64>, tsph_core::EnergyAccount) {
    let path = Path::new("<hanging-bar>");
    let sc = tsph_io::parse(&scene(damping), path, &[]).expect("scene");
    let built = tsph_io::build::<f64, 1>(&sc, path).expect("build");
    let mut s = Solver::new(built.setup).expect("solver");
    let mut steps = 0;
    loop {
        s.step().expect("stable");
        steps += 1;
        let e = s.energy();
        if s.time() > 0.01 && e.kinetic <= 1e-8 * e.external_work {
            break;
        }
        assert!(
            steps < 1_000_000,
            "not at rest after {steps} steps: K/W = {:.3e}",
            e.kinetic / e.external_work
        );
    }
    let x = s.particles().real.positions.iter().map(|p| p[0]).collect();
    let sig = s.state().stress.iter().map(|p| p[0]).collect();
    (x, sig, s.energy())
}

#[test]
fn damped_bar_under_a_body_force_reaches_the_static_solution() {
    let b = 19620.0; // N/m³: ρ g with g = 9.81
    let (x, s1, e1) = at_rest(300.0);
    let (_, s2, e2) = at_rest(900.0);
    let mut worst = 0.0f64;
    let mut dmax = 0.0f64;
    for i in 0..x.len() {
        let exact = b * (1.0 - x[i]);
        worst = worst.max((s1[i] - exact).abs() / b);
        // the static answer does not depend on the damping
        dmax = dmax.max((s1[i] - s2[i]).abs() / b);
    }
    eprintln!(
        "hanging bar at rest: max |σ − b(L − x)| / (b L) = {worst:.2e}, damping 300 vs 900: {dmax:.2e}; damped {:.3} J and {:.3} J; residual {:.2e}, {:.2e}",
        e1.damped,
        e2.damped,
        e1.residual(),
        e2.residual()
    );
    // The mirrored wall makes σ even across x = 0 (zero slope), where
    // equilibrium under a body force needs slope −b: an O(Δx) kink error
    // near the wall (measured 0.45 % of b L at 40 particles).
    assert!(worst <= 0.01, "{worst}");
    // the reaction at the wall carries the whole load, to the same accuracy
    assert!(
        (s1[0] - b).abs() <= 0.01 * b,
        "wall stress {} vs {b}",
        s1[0]
    );
    // the static answer does not depend on the damping, up to the rest
    // criterion (K ≤ 1e-8 W; measured 3.9e-4 of b L)
    assert!(dmax <= 1e-3, "{dmax}");
    // for a suddenly applied load, half the work is stored and half damped
    assert!(
        (e1.damped / e1.external_work - 0.5).abs() < 0.02,
        "{}",
        e1.damped / e1.external_work
    );
}
