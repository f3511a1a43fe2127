//! # tsph-materials
//!
//! Constitutive laws for the velocity–stress form of Taylor-SPH, with no
//! knowledge of particles or time stepping:
//!
//! * [`IsotropicElastic`]: `D^e` of eq. (2) from E and ν (or Lamé, or bulk
//!   and shear moduli), and [`StressState`]: the constrained laws of a bar
//!   (uniaxial stress), plane strain, plane stress and 3D;
//! * [`Perzyna`]: the viscoplastic law of eq. (3) with a Von Mises yield
//!   function and linear hardening or softening, floored;
//! * [`Material`]: density, elasticity and an optional viscoplastic law, the
//!   unit the solver assigns to particles.
//!
//! All stresses and strains are full 3D symmetric tensors ([`Sym3`], Voigt
//! order, tensor shear components), so one Von Mises law serves every
//! dimension. Discretisation lives in `tsph-kernels`, the scheme in
//! `tsph-core`.

mod elastic;
mod perzyna;
mod tensor;

pub use elastic::{ElasticError, IsotropicElastic, StressState};
pub use perzyna::{Flow, Perzyna, PerzynaError};
pub use tensor::{Sym3, VOIGT_NAMES, contract, deviator, trace, voigt_index, von_mises};

/// A homogeneous material: density, isotropic elasticity and, if the scene
/// requires it, Perzyna viscoplasticity (`None` = purely elastic, and the
/// solver then skips every source-term computation).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Material<T> {
    /// Mass density `ρ` (kg/m³).
    pub density: T,
    /// Elastic law.
    pub elastic: IsotropicElastic<T>,
    /// Viscoplastic law, if any.
    pub viscoplastic: Option<Perzyna<T>>,
}
