//! # tsph-core
//!
//! The Taylor-SPH scheme of Mabssout & Herreros for the velocity–stress
//! equations of elastic and viscoplastic solids (paper eq. 6), generic over
//! the dimension `D` (1, 2, 3) and the float type:
//!
//! * [`Particles`]: the real and virtual particle sets (a lattice with
//!   virtual particles at the cell centres) and the boundary faces;
//! * [`Settings`]: the numerical options, with every range and coupling in
//!   [`Settings::validate`] and the time step in [`TimeStep`];
//! * [`BoundaryGroup`], [`Condition`], [`TimeFunction`]: conditions on the
//!   real particles, compiled once into a [`BoundaryPlan`] (constraints,
//!   mirror images and their offsets);
//! * [`scheme`]: the stages of one step (eqs. 21–24), each on its own;
//! * [`Solver`]: the setup compiled once and the step that calls the
//!   stages in order, with the [`EnergyLedger`] and the stability check;
//! * [`Probes`]: time histories at chosen positions;
//! * [`isa`]: the hot stages' two copies, portable and AVX2 with FMA, the
//!   one the CPU runs chosen at run time (the same bits).
//!
//! The solver's entry points are compiled once, in this crate, for `f32`
//! and `f64` in 1, 2 and 3 dimensions, so that a crate stepping a solver
//! does not compile the scheme again (`src/compiled.rs`).
//!
//! Scene files and output formats live in `tsph-io`; kernels and operators
//! in `tsph-kernels`; constitutive laws in `tsph-materials`.

mod boundary;
pub mod checkpoint;
mod compiled;
pub mod decomposition;
mod energy;
pub mod exact;
mod geometry;
pub mod hourglass;
pub mod isa;
mod loads;
mod numerics;
mod probe;
pub mod runs;
pub mod scheme;
mod settings;
mod setup;
mod solver;
pub mod stability;
pub mod stage_times;
mod state;
mod time_function;
pub mod traffic;

pub use boundary::mirror;
pub use boundary::{
    BoundaryError, BoundaryGroup, BoundaryPlan, Condition, Constraints, ImagePlan, OffsetTerm,
    PlanError, Profile, Selection, profile_weight, select,
};
pub use checkpoint::{Checkpoint, RestoreError};
pub use energy::{EnergyAccount, EnergyLedger, StepEnergy};
pub use geometry::{Face, GeometryError, ParticleSet, Particles, SIDE_NAMES};
pub use loads::{Load, LoadPlan};
pub use numerics::on_pool;
pub use probe::{Probe, Probes, Quantity, Sampling, carried_components};
pub use runs::Runs;
pub use scheme::{Instability, InstabilityKind};
pub use settings::{
    BoundaryTreatment, DisplacementUpdate, FreeFaceImage, Precision, Settings, SettingsError,
    SourceUpdate, TimeStep, show,
};
pub use setup::{MAX_COORDINATE, MAX_COURANT, Setup, SetupError};
pub use solver::Solver;
pub use stage_times::StageTimes;
pub use state::{State, StressArray, StressLayout, stored_components};
pub use time_function::TimeFunction;
pub use traffic::{StepTraffic, Stream};
pub use tsph_kernels;
pub use tsph_materials;
