//! What a run carries from one step to the next, taken out of a solver and
//! put back into one built from the same setup: the foundation of a
//! resumable run (issue: "runs resume bit-identical").
//!
//! A solver's state between steps is its real particles' fields, the time,
//! the step count and the energy ledger; everything else (the operators,
//! the boundary plan, the step's coefficients, the virtual particles'
//! values, the workspace) is derived from the setup or rebuilt within
//! every step. A [`Checkpoint`] holds exactly that state, so a solver
//! restored from one continues bit-identically to the one it was taken
//! from (tested on every shipped scene, through a JSON round trip, in
//! `tsph-validation/tests/checkpoint.rs`).

use crate::energy::EnergyLedger;
use crate::state::State;
use tsph_kernels::Real;

/// The state of a solver between two steps.
#[derive(Clone, Debug)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(
    feature = "serde",
    serde(bound(
        serialize = "T: Real + serde::Serialize",
        deserialize = "T: Real + serde::Deserialize<'de>"
    ))
)]
pub struct Checkpoint<T, const D: usize> {
    /// The time `t^n` (s).
    pub time: f64,
    /// The steps taken, `n`.
    pub steps: u64,
    /// The real particles' fields at `t^n`.
    pub state: State<T, D>,
    /// The energy account and the sums it carries across steps.
    pub ledger: EnergyLedger,
}

/// Equal when every field is ([`State`]'s equality: the same values,
/// whatever the stress layouts).
impl<T: Real, const D: usize> PartialEq for Checkpoint<T, D> {
    fn eq(&self, o: &Self) -> bool {
        self.time == o.time
            && self.steps == o.steps
            && self.state == o.state
            && self.ledger == o.ledger
    }
}

/// Why a checkpoint does not fit a solver.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum RestoreError {
    /// The checkpoint's fields are not one value per real particle.
    #[error(
        "the checkpoint's `{field}` holds {found} values, the solver has {expected} real particles"
    )]
    Particles {
        /// The field.
        field: &'static str,
        /// Real particles of the solver.
        expected: usize,
        /// Values in the checkpoint.
        found: usize,
    },
    /// An elastic solver's checkpoint holds a non-zero `ε̄vp` (one of a
    /// viscoplastic run of another scene).
    #[error(
        "the checkpoint holds a non-zero eq_vp_strain, and this scene's material is elastic (a different scene?)"
    )]
    PlasticStrain,
    /// The checkpoint's stress has a non-zero component this scene's
    /// stress state does not carry (`σ_zz` for plane stress: a plane-strain
    /// run's checkpoint?).
    #[error(
        "the checkpoint's stress at particle {particle} has a non-zero sigma_{component}, which this scene's stress state does not carry (a different scene?)"
    )]
    NotCarried {
        /// The first such particle.
        particle: usize,
        /// The component (Voigt name, `zz`).
        component: &'static str,
    },
    /// A value is NaN or infinite.
    #[error("the checkpoint's `{field}` holds a non-finite value")]
    NonFinite {
        /// The field.
        field: &'static str,
    },
    /// The time does not belong to this solver's time step: it is not
    /// within one step of `steps × Δt`, or it is negative.
    #[error(
        "the checkpoint's time {time} s after {steps} steps does not fit a time step of {dt} s (a different scene or discretisation?)"
    )]
    Time {
        /// The checkpoint's time (s).
        time: f64,
        /// The checkpoint's step count.
        steps: u64,
        /// The solver's Δt (s).
        dt: f64,
    },
}
