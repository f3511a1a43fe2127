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
mod second_step;
mod sources;
mod workspace;

pub use check::{Diagnostics, Instability, InstabilityKind, check};
pub use coefficients::Coefficients;
pub use displacement::update_displacement;
pub use first_step::{RealFields, first_step};
pub use second_step::{SecondInputs, SecondOutputs, free_face_rate, second_step};
pub use sources::{plastic_source, real_sources};
pub use workspace::{Half, Workspace};

use crate::boundary::mirror::Ghosts;
use tsph_kernels::Real;
use tsph_kernels::nalgebra::SVector;
use tsph_materials::Sym3;

/// The velocity and stress of source `j` of an operator whose first `n`
/// sources are particles and the rest the images `g` of them.
#[inline(always)]
fn source<T: Real, const D: usize>(
    j: usize,
    n: usize,
    vel: &[SVector<T, D>],
    sig: &[Sym3<T>],
    g: &Ghosts<T, D>,
) -> (SVector<T, D>, Sym3<T>) {
    if j < n {
        (vel[j], sig[j])
    } else {
        let k = j - n;
        (g.velocity(k, vel), g.stress(k, sig))
    }
}

/// The particle whose values source `j` carries, and the image index when
/// `j` is an image (the first `n` sources are particles, the rest images).
#[inline(always)]
fn image<T: Real, const D: usize>(j: usize, n: usize, g: &Ghosts<T, D>) -> (usize, Option<usize>) {
    if j < n {
        (j, None)
    } else {
        (g.parent[j - n] as usize, Some(j - n))
    }
}
