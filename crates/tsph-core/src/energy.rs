//! The energy account of a run.

/// Energies of the real particles and works accumulated since the start
/// (J per unit section in 1D, per unit thickness in 2D, J in 3D).
///
/// The balance is
///
/// ```text
/// initial + external_work = kinetic + elastic + dissipated + damped + residual
/// ```
///
/// where `residual` is what the scheme itself loses (numerical dissipation,
/// positive) or gains (negative: a warning sign).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct EnergyAccount {
    /// `Σ ½ ρ Ω |v|²` now.
    pub kinetic: f64,
    /// `Σ Ω ½ σ : C⁻¹ : σ` now.
    pub elastic: f64,
    /// Energy removed by the viscoplastic source terms since the start:
    /// `Σ_steps Σ_real −Ω σ_mid : C⁻¹ : (Δt S̃)`, with `S̃` the source the
    /// real particle receives (eq. 24) and `σ_mid` the mean of its stress
    /// before and after the step — the discrete `∫ σ : ε̇vp dt`.
    pub dissipated: f64,
    /// The work done on the body by its boundaries and loads since the
    /// start. Trapezoid displacement update (the default): `∫ ∮ (σ·n)·v dA
    /// dt` (trapezoid in time) on the faces without a prescribed traction,
    /// the image offsets' force times the mean real velocity on those with
    /// one, and `Σ Ω b·(vⁿ + vⁿ⁺¹)/2 Δt` for body forces. Midpoint update:
    /// every face's `Σ m (σ̄·n)·Δu` (face measures `m`, `σ̄` the mean of the
    /// two levels) and `Σ Ω b·Δu`, the work on the motion the stresses see.
    pub external_work: f64,
    /// Kinetic + elastic energy at t = 0.
    pub initial: f64,
    /// Energy removed by mass-proportional damping since the start.
    pub damped: f64,
    /// Energy stored in the hourglass control now, `Φ(u)` (0 without it;
    /// see `tsph_core::hourglass`).
    pub hourglass: f64,
}

impl EnergyAccount {
    /// `initial + external_work − kinetic − elastic − hourglass − dissipated
    /// − damped`.
    pub fn residual(&self) -> f64 {
        self.initial + self.external_work
            - self.kinetic
            - self.elastic
            - self.hourglass
            - self.dissipated
            - self.damped
    }

    /// The energy scale a rest criterion compares motion with: the larger of
    /// the energy that entered the body (`initial + |external_work|`) and
    /// the energy it holds (`kinetic + elastic + hourglass`).
    pub fn rest_scale(&self) -> f64 {
        (self.initial + self.external_work.abs()).max(self.kinetic + self.elastic + self.hourglass)
    }

    /// The residual relative to the energy that entered the body
    /// (`initial + |external_work|`), or 0 when none did.
    pub fn relative_residual(&self) -> f64 {
        let scale = self.initial + self.external_work.abs();
        if scale > 0.0 {
            self.residual() / scale
        } else {
            0.0
        }
    }
}
