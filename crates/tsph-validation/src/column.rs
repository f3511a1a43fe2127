//! The laterally confined column: a 2D (or 3D) problem that reduces to the
//! 1D bar with the constrained modulus `M = E(1−ν)/((1+ν)(1−2ν))`.

use crate::bar::History;
use std::path::Path;
use tsph_core::{Probes, Solver};
use tsph_io::{build, load};

/// Runs a scene of dimension `D` to its end time and records the probe
/// named `probe` every step (with the time step it used).
pub fn run_probe<const D: usize>(
    scene: &Path,
    overrides: &[String],
    probe: &str,
) -> anyhow::Result<(History, f64)> {
    let sc = load(scene, overrides)?;
    let built = build::<f64, D>(&sc, scene)?;
    let mut solver = Solver::new(built.setup)?;
    let k = built
        .probes
        .iter()
        .position(|p| p.name == probe)
        .ok_or_else(|| anyhow::anyhow!("no probe `{probe}`"))?;
    let mut probes = Probes::new(built.probes, &solver)?;
    let mut out = Vec::new();
    let mut h = Vec::new();
    for _ in 0..solver.steps_to(built.end_time) {
        solver.step()?;
        probes.sample(&solver, &mut out);
        h.push((solver.time(), out[k]));
    }
    Ok((h, solver.dt()))
}

/// The constrained modulus (Pa).
pub fn constrained_modulus(e: f64, nu: f64) -> f64 {
    e * (1.0 - nu) / ((1.0 + nu) * (1.0 - 2.0 * nu))
}
