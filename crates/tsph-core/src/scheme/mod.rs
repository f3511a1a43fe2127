//! The Taylor-SPH time step as named stages, in the paper's order (eqs.
//! 21–24; `../shared/notes/method.md`). [`crate::Solver::step`] calls them
//! one after the other:
//!
//! | stage | function | paper |
//! | --- | --- | --- |
//! | body forces at `t^{n+½}` | [`crate::LoadPlan::body_force`] | source `b/ρ` of eq. 6 |
//! | image offsets | [`crate::BoundaryPlan::set_offsets`] | — (mirror closure) |
//! | sources at the real particles | [`real_sources`] | eq. 3 |
//! | first step, real → virtual | [`first_step`] | eq. 22 |
//! | second step, virtual → real | [`second_step`] | eq. 24 |
//! | closures (hourglass) | [`crate::hourglass::Hourglass::accelerate`] | — |
//! | boundary conditions at `t^{n+1}` | [`crate::Constraints::impose`] | §3 |
//! | displacement | [`update_displacement`] | — (output) |
//! | energy account | [`crate::EnergyLedger`] | conservation check |
//! | stability check | [`check`] | — |
//!
//! Every stage takes the data it reads and writes explicitly: the state of
//! the real particles ([`crate::State`]), the scratch of the step
//! ([`Workspace`]), the operators and their images, and the step's
//! [`Coefficients`]. None allocates.

mod check;
mod coefficients;
mod displacement;
mod first_step;
mod gather;
mod second_step;
mod sources;
mod wide;
mod workspace;

pub use check::{Diagnostics, Instability, InstabilityKind, check};
pub use coefficients::Coefficients;
pub use displacement::update_displacement;
pub use first_step::{RealFields, first_step};
pub(crate) use gather::CONTROL_LANES;
pub use second_step::{SecondInputs, SecondOutputs, free_face_rate, second_step};
pub use sources::{plastic_source, real_sources};
/// The hourglass sweep's runs in 512-bit vectors ([`wide::control`]).
pub(crate) use wide::control as wide_control;
pub(crate) use wide::control_energy as wide_control_energy;
pub use workspace::{Half, Workspace};
