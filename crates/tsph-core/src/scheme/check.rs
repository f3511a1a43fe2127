//! The stability check that ends every step.

use crate::state::State;
use tsph_kernels::Real;
use tsph_kernels::nalgebra::SVector;

/// Why a run was stopped as unstable.
#[derive(Debug, Clone, PartialEq)]
pub enum InstabilityKind {
    /// A velocity or stress became NaN or infinite.
    NonFinite {
        /// The first real particle affected.
        particle: usize,
        /// Which field.
        field: &'static str,
    },
    /// Kinetic + elastic energy grew beyond the limit.
    EnergyGrowth {
        /// Kinetic + elastic energy now (J).
        energy: f64,
        /// Energy that entered the body (J).
        supplied: f64,
    },
}

/// A diagnosis of an unstable run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}", self.describe())]
pub struct Instability {
    /// Step at which it was detected.
    pub step: u64,
    /// Time (s).
    pub time: f64,
    /// What happened.
    pub kind: InstabilityKind,
    /// The particle with the largest speed and that speed (m/s).
    pub fastest: (usize, f64),
    /// Its reference position (m).
    pub fastest_position: Vec<f64>,
    /// Courant number in use.
    pub courant: f64,
    /// `h/Δx` in use.
    pub smoothing_ratio: f64,
}

impl Instability {
    fn describe(&self) -> String {
        let what = match &self.kind {
            InstabilityKind::NonFinite { field, .. } if *field == "energy" => {
                "the kinetic + elastic energy became non-finite (the step was undone: the last state is the one before it)".to_string()
            }
            InstabilityKind::NonFinite { particle, field } => format!(
                "the {field} of real particle {particle} became non-finite (the step was undone: the last state is the one before it)"
            ),
            InstabilityKind::EnergyGrowth { energy, supplied } => format!(
                "kinetic + elastic energy {energy:.4e} J exceeds the limit set by the energy supplied, {supplied:.4e} J"
            ),
        };
        format!(
            "the run became unstable at step {} (t = {:.6e} s): {what}; the fastest particle is {} at {:?} with |v| = {:.4e} m/s. Courant number {}, h/dx {}: reduce the Courant number, check the boundary conditions, or see the stability notes in ARCHITECTURE.md",
            self.step,
            self.time,
            self.fastest.0,
            self.fastest_position,
            self.fastest.1,
            self.courant,
            self.smoothing_ratio
        )
    }
}

/// Where and with what a step was taken, for the diagnosis.
#[derive(Clone, Copy, Debug)]
pub struct Diagnostics<'a, T, const D: usize> {
    /// Steps taken.
    pub step: u64,
    /// Time (s).
    pub time: f64,
    /// Reference positions of the real particles (m).
    pub positions: &'a [SVector<T, D>],
    /// The Courant number in use.
    pub courant: f64,
    /// `h/Δx` in use.
    pub smoothing_ratio: f64,
}

/// Checks the state after a step: every velocity and stress finite, and the
/// kinetic + elastic `energy` (J) at most `limit` times `supplied` (the
/// energy that entered the body; no check while it is 0). `None` when the
/// step is sound.
pub fn check<T: Real, const D: usize>(
    state: &State<T, D>,
    energy: f64,
    supplied: f64,
    limit: f64,
    at: &Diagnostics<'_, T, D>,
) -> Option<Instability> {
    let kind = if !energy.is_finite() {
        let bad = (0..state.len())
            .find_map(|i| {
                if !state.velocity[i].iter().all(|x| x.is_finite()) {
                    Some((i, "velocity"))
                } else if !state.stress.get(i).iter().all(|x| x.is_finite()) {
                    Some((i, "stress"))
                } else {
                    None
                }
            })
            .unwrap_or((0, "energy"));
        InstabilityKind::NonFinite {
            particle: bad.0,
            field: bad.1,
        }
    } else if supplied > 0.0 && energy > limit * supplied {
        InstabilityKind::EnergyGrowth { energy, supplied }
    } else {
        return None;
    };
    let (fi, fv) = state
        .velocity
        .iter()
        .enumerate()
        .map(|(i, v)| (i, v.norm().to_f64()))
        .fold(
            (0, f64::NEG_INFINITY),
            |a, b| if !(b.1 <= a.1) { b } else { a },
        );
    Some(Instability {
        step: at.step,
        time: at.time,
        kind,
        fastest: (fi, fv),
        fastest_position: at.positions[fi].iter().map(|x| x.to_f64()).collect(),
        courant: at.courant,
        smoothing_ratio: at.smoothing_ratio,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(positions: &[SVector<f64, 1>]) -> Diagnostics<'_, f64, 1> {
        Diagnostics {
            step: 7,
            time: 1e-3,
            positions,
            courant: 0.5,
            smoothing_ratio: 1.0,
        }
    }

    #[test]
    fn a_sound_state_passes_and_growth_is_caught() {
        let pos = [SVector::from([0.0]), SVector::from([1.0])];
        let mut s = State::<f64, 1>::zeros(2);
        s.velocity[1][0] = 3.0;
        assert!(check(&s, 5.0, 1.0, 10.0, &at(&pos)).is_none());
        assert!(
            check(&s, 5.0, 0.0, 10.0, &at(&pos)).is_none(),
            "nothing supplied"
        );
        let e = check(&s, 11.0, 1.0, 10.0, &at(&pos)).expect("growth");
        assert!(matches!(e.kind, InstabilityKind::EnergyGrowth { .. }));
        assert_eq!(e.fastest, (1, 3.0));
        assert_eq!(e.fastest_position, vec![1.0]);
        assert!(e.to_string().contains("step 7"));
    }

    #[test]
    fn the_first_non_finite_field_is_named() {
        let pos = [SVector::from([0.0]), SVector::from([1.0])];
        let mut s = State::<f64, 1>::zeros(2);
        s.stress.set_component(1, 0, f64::NAN);
        let e = check(&s, f64::NAN, 1.0, 10.0, &at(&pos)).expect("non-finite");
        assert_eq!(
            e.kind,
            InstabilityKind::NonFinite {
                particle: 1,
                field: "stress"
            }
        );
    }
}
