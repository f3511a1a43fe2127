//! The scratch of one step, apart from the state.

use super::coefficients::Coefficients;
use crate::state::{StressArray, StressLayout};
use rayon::iter::Either;
use rayon::prelude::*;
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

/// Every buffer one step writes besides the next state, allocated once:
/// by [`Workspace::for_step`] only those the scene's step uses, each of the
/// others empty (length 0), so that an elastic scene holds no source, a
/// scene without damping no damped energy, and so on.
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
    /// The buffers the step of coefficients `c` uses for `nr` real and `nv`
    /// virtual particles and `nf` boundary functions, the others empty:
    /// the sources at the real particles and the dissipation for a
    /// viscoplastic material, the n+½ sources also unless the local return
    /// replaces their interpolation, the damped energy under damping, the
    /// traction force with tractions (`has_tractions`), `Ĩ v^{n+½}` under
    /// the midpoint update, the body force with loads.
    pub fn for_step(
        nr: usize,
        nv: usize,
        nf: usize,
        c: &Coefficients<T>,
        has_tractions: bool,
    ) -> Self {
        let vp = c.material.viscoplastic.is_some();
        let half_sources = vp && !c.local_return();
        let n = |used: bool, n: usize| if used { n } else { 0 };
        let layout = StressLayout::of(c.stress_state);
        Self {
            half: Half {
                velocity: vec![SVector::zeros(); nv],
                stress: StressArray::zeros_in(nv, layout),
                source: StressArray::zeros_in(n(half_sources, nv), layout),
                eq_rate: vec![T::zero(); n(half_sources, nv)],
            },
            real_source: StressArray::zeros_in(n(vp, nr), layout),
            real_eq_rate: vec![T::zero(); n(vp, nr)],
            dissipation: vec![T::zero(); n(vp, nr)],
            damped: vec![T::zero(); n(c.decay < T::one(), nr)],
            traction_force: vec![SVector::zeros(); n(has_tractions, nr)],
            mid_velocity: vec![SVector::zeros(); n(c.midpoint, nr)],
            body: vec![SVector::zeros(); n(c.has_loads, nr)],
            displacement_rate: vec![SVector::zeros(); nr],
            function_values: vec![T::zero(); nf],
        }
    }

    /// Every buffer at full size for `nr` real and `nv` virtual particles
    /// and `nf` boundary functions, whatever the step uses, the stresses in
    /// the dimension's widest layout.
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

/// The chunks of `size` elements of `v` for a parallel loop over `count`
/// groups of targets, one chunk per group (the last one maybe shorter):
/// `Some` of each chunk, or
/// `None` for every chunk when `v` is an unused (empty) buffer of the
/// [`Workspace`].
pub fn chunks<X: Send>(
    v: &mut [X],
    count: usize,
    size: usize,
) -> impl IndexedParallelIterator<Item = Option<&mut [X]>> {
    if v.is_empty() {
        Either::Left((0..count).into_par_iter().map(|_| None))
    } else {
        Either::Right(v.par_chunks_mut(size).map(Some))
    }
}
