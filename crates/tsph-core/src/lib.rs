//! # tsph-core
//!
//! The Taylor-SPH scheme of Mabssout & Herreros for the velocity–stress
//! equations of elastic and viscoplastic solids (paper eq. 6), generic over
//! the dimension `D` (1, 2, 3) and the float type:
//!
//! * [`Particles`]: the real and virtual particle sets (a lattice with
//!   virtual particles at the cell centres) and the boundary faces;
//! * [`BoundaryGroup`], [`Condition`], [`TimeFunction`]: conditions imposed
//!   on the real particles;
//! * [`Solver`]: the two operators (built once), the two-step update
//!   (eqs. 21–24), the energy account and the stability check;
//! * [`Probes`]: time histories at chosen positions.
//!
//! Scene files and output formats live in `tsph-io`; kernels and operators
//! in `tsph-kernels`; constitutive laws in `tsph-materials`.

mod boundary;
mod energy;
mod geometry;
pub mod hourglass;
pub mod mirror;
mod probe;
mod solver;
pub mod stability;
mod time_function;

pub use boundary::{
    BoundaryError, BoundaryGroup, Condition, Constraints, Profile, Selection, profile_weight,
    select,
};
pub use energy::EnergyAccount;
pub use geometry::{Face, GeometryError, ParticleSet, Particles, SIDE_NAMES};
pub use probe::{Probe, Probes, Quantity, Sampling, carried_components};
pub use solver::{
    BoundaryTreatment, DisplacementUpdate, FreeFaceImage, Instability, InstabilityKind, Load,
    Settings, Setup, SetupError, Solver, SourceUpdate, State,
};
pub use time_function::TimeFunction;
pub use tsph_kernels;
pub use tsph_materials;
