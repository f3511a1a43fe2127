//! The state carried by the real particles between steps.

use tsph_kernels::Real;
use tsph_kernels::nalgebra::SVector;
use tsph_materials::Sym3;

/// The state carried by the real particles between steps, one array per
/// field (structure of arrays). The virtual particles carry none: their
/// values are rebuilt every step ([`crate::scheme::Workspace`]).
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(
    feature = "serde",
    serde(bound(
        serialize = "T: Real + serde::Serialize",
        deserialize = "T: Real + serde::Deserialize<'de>"
    ))
)]
pub struct State<T, const D: usize> {
    /// Velocity `v` (m/s).
    pub velocity: Vec<SVector<T, D>>,
    /// Cauchy stress `σ` (Pa, tension positive), Voigt order.
    pub stress: Vec<Sym3<T>>,
    /// Displacement `u` (m), integrated as
    /// [`crate::Settings::displacement_update`] says.
    pub displacement: Vec<SVector<T, D>>,
    /// Accumulated equivalent viscoplastic strain `ε̄vp` (dimensionless).
    pub eq_vp_strain: Vec<T>,
}

impl<T: Real, const D: usize> State<T, D> {
    /// A state at rest, unstressed, for `n` particles.
    pub fn zeros(n: usize) -> Self {
        Self {
            velocity: vec![SVector::zeros(); n],
            stress: vec![Sym3::zeros(); n],
            displacement: vec![SVector::zeros(); n],
            eq_vp_strain: vec![T::zero(); n],
        }
    }

    /// Number of particles.
    pub fn len(&self) -> usize {
        self.velocity.len()
    }

    /// True for a state of no particle.
    pub fn is_empty(&self) -> bool {
        self.velocity.is_empty()
    }
}
