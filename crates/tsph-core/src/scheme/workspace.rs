//! The scratch of one step, apart from the state.

use crate::state::StressArray;
use tsph_kernels::Real;
use tsph_kernels::nalgebra::SVector;

/// Values at the virtual particles at `t^{n+½}`, rebuilt every step by
/// [`super::first_step`] (the virtual particles carry no state between
/// steps).
#[derive(Clone, Debug)]
pub struct Half<T, const D: usize> {
    /// Velocity `v^{n+½}` (m/s).
    pub velocity: Vec<SVector<T, D>>,
    /// Stress `σ^{n+½}` (Pa).
    pub stress: StressArray<T, D>,
    /// Viscoplastic stress source `S = −D:ε̇vp` at n+½ (Pa/s).
    pub source: StressArray<T, D>,
    /// `ε̄̇vp` at n+½ (1/s).
    pub eq_rate: Vec<T>,
}

/// Every buffer one step writes besides the next state, allocated once.
#[derive(Clone, Debug)]
pub struct Workspace<T, const D: usize> {
    /// The virtual particles' values at n+½.
    pub half: Half<T, D>,
    /// Stress source at the real particles at `tⁿ` (Pa/s).
    pub real_source: StressArray<T, D>,
    /// `ε̄̇vp` at the real particles at `tⁿ` (1/s).
    pub real_eq_rate: Vec<T>,
    /// Energy removed by the viscoplastic source in the last step, per real
    /// particle (J per unit section / thickness).
    pub dissipation: Vec<T>,
    /// Kinetic energy removed by damping in the last step, per real particle.
    pub damped: Vec<T>,
    /// The force density of the prescribed tractions on each real particle
    /// in the last second step (N/mᴰ): the image offsets' share of `∇·σ`.
    pub traction_force: Vec<SVector<T, D>>,
    /// `Ĩ v^{n+½}` at the real particles in the last second step (m/s),
    /// under the midpoint displacement update.
    pub mid_velocity: Vec<SVector<T, D>>,
    /// Body force density at the real particles for the current step (N/mᴰ).
    pub body: Vec<SVector<T, D>>,
    /// The displacement rate `(uⁿ⁺¹ − uⁿ)/Δt` of the last step (m/s).
    pub displacement_rate: Vec<SVector<T, D>>,
    /// The boundary functions' values at the last imposition.
    pub function_values: Vec<T>,
}

impl<T: Real, const D: usize> Workspace<T, D> {
    /// Buffers for `nr` real and `nv` virtual particles and `nf` boundary
    /// functions.
    pub fn new(nr: usize, nv: usize, nf: usize) -> Self {
        Self {
            half: Half {
                velocity: vec![SVector::zeros(); nv],
                stress: StressArray::zeros(nv),
                source: StressArray::zeros(nv),
                eq_rate: vec![T::zero(); nv],
            },
            real_source: StressArray::zeros(nr),
            real_eq_rate: vec![T::zero(); nr],
            dissipation: vec![T::zero(); nr],
            damped: vec![T::zero(); nr],
            traction_force: vec![SVector::zeros(); nr],
            mid_velocity: vec![SVector::zeros(); nr],
            body: vec![SVector::zeros(); nr],
            displacement_rate: vec![SVector::zeros(); nr],
            function_values: vec![T::zero(); nf],
        }
    }
}
