//! The laterally confined column: a 2D (or 3D) problem that reduces to the
//! 1D bar with the constrained modulus `M = E(1−ν)/((1+ν)(1−2ν))`.

use crate::bar::{History, record};
use std::path::Path;

/// Runs a scene of dimension `D` to its end time and records the probe
/// named `probe` every step (with the time step it used).
pub fn run_probe<const D: usize>(
    scene: &Path,
    overrides: &[String],
    probe: &str,
) -> anyhow::Result<(History, f64)> {
    let r = record::<D>(scene, overrides, probe, None)?;
    Ok((r.probe, r.dt))
}

/// The constrained modulus (Pa).
pub fn constrained_modulus(e: f64, nu: f64) -> f64 {
    e * (1.0 - nu) / ((1.0 + nu) * (1.0 - 2.0 * nu))
}

/// Runs a column scene of dimension `D` with `overrides` and scores its
/// base stress (probe `stress_at_base`) as the bar's `e` against d'Alembert
/// with the constrained modulus ([`crate::analytic::Bar::column`]; what a
/// study with `"reference": "column"` reports).
pub fn scored<const D: usize>(
    scene: &Path,
    overrides: &[String],
) -> anyhow::Result<crate::bar::BarRun> {
    let bar = crate::analytic::Bar::column(&tsph_io::load(scene, overrides)?)?;
    let r = record::<D>(scene, overrides, "stress_at_base", None)?;
    Ok(crate::bar::BarRun::new(
        bar,
        r.probe,
        r.energy,
        r.spacing,
        r.real_particles,
    ))
}
