//! Steps the paper's viscoplastic bar (§4.1) built in Rust code, without a
//! scene file, and prints σ(L, t) next to the analytic solution (eq. 25).
//!
//! `cargo run --release -p tsph-core --example bar_probe -- [N_REAL] [H/DX] [COURANT]`

use tsph_core::tsph_kernels::nalgebra::SVector;
use tsph_core::tsph_materials::{IsotropicElastic, Material, Perzyna, StressState};
use tsph_core::*;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let n: usize = args.get(1).map(|s| s.parse()).transpose()?.unwrap_or(50);
    let ratio: f64 = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(1.0);
    let courant: f64 = args.get(3).map(|s| s.parse()).transpose()?.unwrap_or(0.5);
    let (rho, e, sy, gamma, v0, tf, l) = (2000.0, 8e7, 4e5, 1.0, 1.0, 2.5e-3, 1.0);
    let setup = Setup::<f64, 1> {
        particles: Particles::lattice(SVector::from([0.0]), SVector::from([l]), [n])?,
        material: Material {
            density: rho,
            elastic: IsotropicElastic::new(e, 0.0)?,
            viscoplastic: Some(Perzyna::new(sy, -e / 10.0, gamma, 0.0)?),
        },
        stress_state: StressState::UniaxialStress,
        boundaries: vec![
            BoundaryGroup {
                name: "driven".into(),
                selection: Selection::Side("x_min".into()),
                conditions: vec![Condition::Velocity {
                    component: 0,
                    function: TimeFunction::Step {
                        value: v0,
                        start: 0.0,
                        end: tf,
                    },
                }],
            },
            BoundaryGroup {
                name: "wall".into(),
                selection: Selection::Side("x_max".into()),
                conditions: vec![Condition::Fixed],
            },
        ],
        loads: vec![],
        settings: Settings {
            smoothing_ratio: ratio,
            courant,
            ..Default::default()
        },
    };
    let mut solver = Solver::new(setup)?;
    let mut probes = Probes::new(
        vec![Probe {
            name: "stress_at_L".into(),
            quantity: Quantity::Stress(0),
            position: SVector::from([l]),
        }],
        &solver,
    )?;
    let c = (e / rho).sqrt();
    let t0 = l / c;
    let tr = t0 + tf;
    let mut out = Vec::new();
    let (mut err, mut count) = (0.0, 0);
    let end = tr + 1e-3;
    for _ in 0..solver.steps_to(end) {
        solver.step()?;
        probes.sample(&solver, &mut out);
        let t = solver.time();
        if std::env::var("DUMP").is_ok() {
            println!("{t:.6e} {:.6e}", out[0]);
        }
        if t > t0 && t < tr {
            let exact = 2.0 * v0 * (rho * e).sqrt() - 0.5 * e * gamma * (t - t0);
            err += (out[0].abs() - exact).abs();
            count += 1;
        }
    }
    let e_rel = err / count as f64 / (2.0 * rho * c * v0);
    println!(
        "n = {n}, h/dx = {ratio}, C = {courant}: e = {e_rel:.4}, energy {:?}, residual {:.3e}",
        solver.energy(),
        solver.energy().residual()
    );
    Ok(())
}
