//! A Perzyna / Von Mises stress point driven by hand: constant shear strain
//! rate in plane strain, stress integrated with explicit steps, and the
//! softening of the yield stress printed as it goes.
//!
//! `cargo run -p tsph-materials --example perzyna`

use tsph_materials::{IsotropicElastic, Perzyna, StressState, Sym3, von_mises};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let el = IsotropicElastic::new(8e7, 0.3)?;
    let vp = Perzyna::new(5e5, -8e6, 25.0, 1.0)?;
    let state = StressState::PlaneStrain;
    // ε̇xy = 0.5 (1/s): simple shear at γ̇ = 1/s
    let mut rate = Sym3::<f64>::zeros();
    rate[5] = 0.5;
    let (mut sigma, mut eq, dt) = (Sym3::<f64>::zeros(), 0.0, 1e-5);
    for step in 0..=3000 {
        let flow = vp.flow(&sigma, eq);
        sigma += (state.stress_rate(&el, &rate) - state.stress_rate(&el, &flow.strain_rate)) * dt;
        eq += flow.equivalent_rate * dt;
        if step % 500 == 0 {
            println!(
                "t = {:.3} s: σxy = {:.4e} Pa, Von Mises {:.4e} Pa, F0 = {:.4e} Pa, ε̄vp = {:.3e}",
                step as f64 * dt,
                sigma[5],
                von_mises(&sigma),
                vp.current_yield(eq),
                eq
            );
        }
    }
    Ok(())
}
