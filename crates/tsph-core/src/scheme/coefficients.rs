//! The constants of one step.

use crate::settings::{DisplacementUpdate, Settings, SourceUpdate};
use tsph_kernels::Real;
use tsph_materials::{Material, StressState, Sym3, voigt_index};

/// What every stage of one step reads besides the fields: the step sizes,
/// the material and its stress state, and the options that select a
/// stage's variant.
#[derive(Clone, Copy, Debug)]
pub struct Coefficients<T> {
    /// `Δt` (s).
    pub dt: T,
    /// `Δt/2` (s).
    pub half_dt: T,
    /// `1/ρ` (m³/kg).
    pub rho_inv: T,
    /// The material.
    pub material: Material<T>,
    /// The stress state (which components exist, `D` of eq. 2).
    pub stress_state: StressState,
    /// How the viscoplastic source is evaluated.
    pub source_update: SourceUpdate,
    /// `e^{−α Δt}` of the mass damping `α` (1 without damping).
    pub decay: T,
    /// True when loads act (the body force enters both steps).
    pub has_loads: bool,
    /// True under [`DisplacementUpdate::Midpoint`].
    pub midpoint: bool,
    /// `D : (e_d ⊗ e_d)` under the stress state, per axis `d` (the
    /// free-face stress rate).
    pub free_columns: [Sym3<T>; 3],
}

impl<T: Real> Coefficients<T> {
    /// The coefficients of a step of size `dt`.
    pub fn new(
        dt: T,
        material: Material<T>,
        stress_state: StressState,
        settings: &Settings<T>,
        has_loads: bool,
        dimension: usize,
    ) -> Self {
        let decay = if settings.mass_damping > T::zero() {
            (-settings.mass_damping * dt).exp()
        } else {
            T::one()
        };
        Self {
            dt,
            half_dt: dt * T::of(0.5),
            rho_inv: T::one() / material.density,
            material,
            stress_state,
            source_update: settings.source_update,
            decay,
            has_loads,
            midpoint: settings.displacement_update == DisplacementUpdate::Midpoint,
            free_columns: std::array::from_fn(|d| {
                let mut e = Sym3::<T>::zeros();
                if d < dimension {
                    e[voigt_index(d, d)] = T::one();
                }
                stress_state.stress_rate(&material.elastic, &e)
            }),
        }
    }

    /// The time the first-step sources act over under a backward-Euler
    /// update (`Δt/2`), `None` for the explicit source.
    pub fn first_source_dt(&self) -> Option<T> {
        (self.source_update != SourceUpdate::Explicit).then_some(self.half_dt)
    }

    /// The same for the second step (`Δt`).
    pub fn second_source_dt(&self) -> Option<T> {
        (self.source_update != SourceUpdate::Explicit).then_some(self.dt)
    }

    /// True when the second step relaxes each real particle's own stress
    /// ([`SourceUpdate::Local`]).
    pub fn local_return(&self) -> bool {
        self.source_update == SourceUpdate::Local
    }
}
