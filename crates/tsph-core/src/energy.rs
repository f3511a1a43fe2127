//! The energy account of a run: the account itself, the ledger that books
//! each step into it, and the sums it is made of.

use crate::exact::ExactSum;
use crate::geometry::Face;
use crate::numerics::{exact_over, stress_dot};
use crate::runs::Runs;
use crate::state::{State, StressArray};
use tsph_kernels::Real;
use tsph_kernels::nalgebra::SVector;
use tsph_materials::Material;

/// Energies of the real particles and works accumulated since the start
/// (J per unit section in 1D, per unit thickness in 2D, J in 3D).
///
/// The balance is
///
/// ```text
/// initial + external_work = kinetic + elastic + dissipated + damped + residual
/// ```
///
/// where `residual` is what the scheme itself loses (numerical dissipation,
/// positive) or gains (negative: a warning sign).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct EnergyAccount {
    /// `Σ ½ ρ Ω |v|²` now.
    pub kinetic: f64,
    /// `Σ Ω ½ σ : C⁻¹ : σ` now.
    pub elastic: f64,
    /// Energy removed by the viscoplastic source terms since the start:
    /// `Σ_steps Σ_real −Ω σ_mid : C⁻¹ : (Δt S̃)`, with `S̃` the source the
    /// real particle receives (eq. 24) and `σ_mid` the mean of its stress
    /// before and after the step — the discrete `∫ σ : ε̇vp dt`.
    pub dissipated: f64,
    /// The work done on the body by its boundaries and loads since the
    /// start. Trapezoid displacement update (the default): `∫ ∮ (σ·n)·v dA
    /// dt` (trapezoid in time) on the faces without a prescribed traction,
    /// the image offsets' force times the mean real velocity on those with
    /// one, and `Σ Ω b·(vⁿ + vⁿ⁺¹)/2 Δt` for body forces. Midpoint update:
    /// every face's `Σ m (σ̄·n)·Δu` (face measures `m`, `σ̄` the mean of the
    /// two levels) and `Σ Ω b·Δu`, the work on the motion the stresses see.
    pub external_work: f64,
    /// Kinetic + elastic energy at t = 0.
    pub initial: f64,
    /// Energy removed by mass-proportional damping since the start.
    pub damped: f64,
    /// Energy stored in the hourglass control now, `Φ(u)` (0 without it;
    /// see `tsph_core::hourglass`). A state function, not booked per step:
    /// the ledger holds its value at the start, `Solver::energy` the
    /// current one.
    pub hourglass: f64,
}

impl EnergyAccount {
    /// `initial + external_work − kinetic − elastic − hourglass − dissipated
    /// − damped`.
    pub fn residual(&self) -> f64 {
        self.initial + self.external_work
            - self.kinetic
            - self.elastic
            - self.hourglass
            - self.dissipated
            - self.damped
    }

    /// The energy scale a rest criterion compares motion with: the larger of
    /// the energy that entered the body (`initial + |external_work|`) and
    /// the energy it holds (`kinetic + elastic + hourglass`).
    pub fn rest_scale(&self) -> f64 {
        (self.initial + self.external_work.abs()).max(self.kinetic + self.elastic + self.hourglass)
    }

    /// The residual relative to the energy that entered the body
    /// (`initial + |external_work|`), or 0 when none did.
    pub fn relative_residual(&self) -> f64 {
        let scale = self.initial + self.external_work.abs();
        if scale > 0.0 {
            self.residual() / scale
        } else {
            0.0
        }
    }
}

/// The energy account and what it needs between steps: the last face power
/// (the external work is integrated by the trapezoid rule in time), the
/// largest `|external work|` so far (the scale of the energy growth check,
/// so that a load whose work swings back through zero, an undamped
/// oscillation, does not read as growth) and, under the midpoint
/// displacement update, the work measured on the real velocities as under
/// the trapezoid one, kept for the growth check only.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct EnergyLedger {
    /// The account.
    pub account: EnergyAccount,
    last_power: f64,
    peak_work: f64,
    guard_work: f64,
    peak_guard: f64,
}

/// The energy terms of one step, as the stages measured them.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepEnergy {
    /// Kinetic energy at `t^{n+1}` (J).
    pub kinetic: f64,
    /// Elastic energy at `t^{n+1}` (J).
    pub elastic: f64,
    /// Energy removed by the viscoplastic source in the step (J).
    pub dissipated: f64,
    /// Energy removed by damping in the step (J).
    pub damped: f64,
    /// `∮ (σ·n)·v dA` at `t^{n+1}` on the faces without a prescribed
    /// traction (W).
    pub power: f64,
    /// The traction force's and the loads' work on the real velocities in
    /// the step (J).
    pub load_work: f64,
    /// Under the midpoint update: every face's and load's work on the
    /// displacement increments (J), which the account books instead.
    pub displacement_work: Option<f64>,
    /// `Δt` (s).
    pub dt: f64,
}

impl EnergyLedger {
    /// True when every sum of the ledger is finite.
    pub fn is_finite(&self) -> bool {
        let a = &self.account;
        [
            a.initial,
            a.external_work,
            a.kinetic,
            a.elastic,
            a.dissipated,
            a.damped,
            a.hourglass,
            self.last_power,
            self.peak_work,
            self.guard_work,
            self.peak_guard,
        ]
        .iter()
        .all(|x| x.is_finite())
    }
}

impl EnergyLedger {
    /// A ledger that starts from the energies `kinetic`, `elastic` and
    /// `hourglass` (J) with face power `power` (W).
    pub fn start(kinetic: f64, elastic: f64, hourglass: f64, power: f64) -> Self {
        Self {
            account: EnergyAccount {
                kinetic,
                elastic,
                hourglass,
                initial: kinetic + elastic + hourglass,
                ..Default::default()
            },
            last_power: power,
            ..Default::default()
        }
    }

    /// Books one step.
    pub fn close_step(&mut self, s: StepEnergy) {
        let a = &mut self.account;
        a.kinetic = s.kinetic;
        a.elastic = s.elastic;
        a.dissipated += s.dissipated;
        let real_work = 0.5 * (self.last_power + s.power) * s.dt + s.load_work;
        match s.displacement_work {
            Some(w) => {
                a.external_work += w;
                self.guard_work += real_work;
                self.peak_guard = self.peak_guard.max(self.guard_work.abs());
            }
            None => a.external_work += real_work,
        }
        a.damped += s.damped;
        self.last_power = s.power;
        self.peak_work = self.peak_work.max(a.external_work.abs());
    }

    /// The energy that entered the body, the scale of the growth check:
    /// the initial energy plus the largest `|external work|` so far (under
    /// the midpoint update the work on Δu lags the real velocities in the
    /// first steps of a sudden load; the larger of the two measures is
    /// taken).
    pub fn supplied(&self) -> f64 {
        self.account.initial + self.peak_work.max(self.peak_guard)
    }
}

/// `Σ ½ ρ Ω |w|²` of a velocity field `w` (J per unit section / thickness),
/// independent of the thread count.
/// The terms of the particles `range`, exact (any split of them gives the
/// same sum).
pub fn kinetic_over<T: Real, const D: usize>(
    rho: T,
    volumes: &[T],
    w: &[SVector<T, D>],
    range: &Runs,
) -> ExactSum {
    exact_over(range, |i| kinetic_term(rho, volumes[i], &w[i]))
}

/// `½ ρ Ω |w|²` of one particle (J per unit section / thickness): the one
/// term of the exact sums and of the step's estimate.
#[inline]
fn kinetic_term<T: Real, const D: usize>(rho: T, volume: T, w: &SVector<T, D>) -> f64 {
    (T::of(0.5) * rho * volume * w.norm_squared()).to_f64()
}

/// `Ω ½ σ : C⁻¹ : σ` of particle `i` (J per unit section / thickness).
#[inline]
fn elastic_term<T: Real, const D: usize>(
    material: &Material<T>,
    volumes: &[T],
    state: &State<T, D>,
    i: usize,
) -> f64 {
    (volumes[i] * material.elastic.energy_density(&state.stress.get(i))).to_f64()
}

/// The terms of [`kinetic_elastic_over`] summed in floating point, with
/// the sum of their magnitudes: `[Σ kinetic, Σ elastic, Σ |terms|]`. The
/// order of the additions follows the thread pool's split, so the sums
/// may differ in their last bits from run to run; each lies within
/// `γ_{n−1} Σ |terms|` (`γ_k = kε / (1 − kε)`, Higham 2002, "Accuracy and
/// Stability of Numerical Algorithms", eq. 4.4, any order) of the exact sum
/// of the same terms. The step's stability check decides on it, and on the
/// exact sums only when it lies within that bound of the limit
/// (`Solver::check`), so that its verdict is that of the exact sums; one
/// pass at a floating-point add per term costs about a third of the two
/// exact sums, which every step paid before (6 % of a 2D elastic step's
/// instructions).
pub fn kinetic_elastic_estimate<T: Real, const D: usize>(
    material: &Material<T>,
    volumes: &[T],
    state: &State<T, D>,
    range: &Runs,
) -> [f64; 3] {
    let rho = material.density;
    range.par_fold(
        crate::numerics::CHUNK,
        || [0.0; 3],
        |s, r| {
            for i in r {
                let k = kinetic_term(rho, volumes[i], &state.velocity[i]);
                let e = elastic_term(material, volumes, state, i);
                s[0] += k;
                s[1] += e;
                s[2] += k.abs() + e.abs();
            }
        },
        |a, b| [a[0] + b[0], a[1] + b[1], a[2] + b[2]],
    )
}

/// `Σ ½ ρ Ω |v|²` and `Σ Ω ½ σ : C⁻¹ : σ` (J per unit section / thickness),
/// independent of the thread count.
pub fn kinetic_elastic<T: Real, const D: usize>(
    material: &Material<T>,
    volumes: &[T],
    state: &State<T, D>,
) -> (f64, f64) {
    let all = Runs::all(volumes.len());
    let (k, e) = kinetic_elastic_over(material, volumes, state, &all);
    (k.value(), e.value())
}

/// The terms of [`kinetic_elastic`] of the particles `range`.
pub fn kinetic_elastic_over<T: Real, const D: usize>(
    material: &Material<T>,
    volumes: &[T],
    state: &State<T, D>,
    range: &Runs,
) -> (ExactSum, ExactSum) {
    let k = kinetic_over(material.density, volumes, &state.velocity, range);
    let e = exact_over(range, |i| elastic_term(material, volumes, state, i));
    (k, e)
}

/// `Σ_faces Σ_p m_p ((σa_p + σb_p)/2 · n)·w_p`: the faces' power on the
/// motion `w` (per particle), with the stress the mean of two levels; the
/// faces listed in `traction_faces` are skipped unless `with_tractions`.
/// The terms of the face particles in `owned`, exact.
pub fn face_flux_over<T: Real, const D: usize>(
    faces: &[Face<T, D>],
    traction_faces: &[usize],
    sa: &StressArray<T, D>,
    sb: &StressArray<T, D>,
    w: &[SVector<T, D>],
    with_tractions: bool,
    owned: &Runs,
) -> ExactSum {
    let mut p = ExactSum::new();
    for (k, f) in faces.iter().enumerate() {
        if !with_tractions && traction_faces.contains(&k) {
            continue;
        }
        for (&i, &m) in f.particles.iter().zip(&f.measures) {
            if !owned.contains(i) {
                continue;
            }
            let t = stress_dot(&((sa.get(i) + sb.get(i)) * T::of(0.5)), &f.normal);
            p.add((m * t.dot(&w[i])).to_f64());
        }
    }
    p
}

/// The work of the prescribed tractions' force density `force` (N/mᴰ) on
/// the real velocities over a step, `Σ Ω f·(vⁿ + vⁿ⁺¹) Δt/2` (J); 0 when
/// there are none (`present` false).
/// The terms of the particles `range`.
pub fn traction_work_over<T: Real, const D: usize>(
    present: bool,
    volumes: &[T],
    force: &[SVector<T, D>],
    v0: &[SVector<T, D>],
    v1: &[SVector<T, D>],
    half_dt: T,
    range: &Runs,
) -> ExactSum {
    if !present {
        return ExactSum::new();
    }
    exact_over(range, |i| {
        (volumes[i] * force[i].dot(&((v0[i] + v1[i]) * half_dt))).to_f64()
    })
}

/// The sum of a per-particle energy (J), independent of the thread count.
/// The terms of the particles `range` (none when the per-particle array
/// is empty: an option the step does not use).
pub fn total_over<T: Real>(per_particle: &[T], range: &Runs) -> ExactSum {
    if per_particle.is_empty() {
        return ExactSum::new();
    }
    exact_over(range, |i| per_particle[i].to_f64())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ledger_integrates_the_face_power_by_the_trapezoid_rule() {
        let mut l = EnergyLedger::start(1.0, 2.0, 0.0, 10.0);
        assert_eq!(l.account.initial, 3.0);
        l.close_step(StepEnergy {
            kinetic: 4.0,
            elastic: 5.0,
            power: 20.0,
            load_work: 1.0,
            dt: 0.1,
            dissipated: 0.5,
            damped: 0.25,
            ..Default::default()
        });
        assert!((l.account.external_work - 2.5).abs() < 1e-15);
        assert_eq!(l.account.dissipated, 0.5);
        assert_eq!(l.account.damped, 0.25);
        assert!((l.supplied() - 5.5).abs() < 1e-15);
        // the residual is what the other terms leave
        assert!((l.account.residual() - (3.0 + 2.5 - 4.0 - 5.0 - 0.5 - 0.25)).abs() < 1e-15);
    }

    #[test]
    fn under_the_midpoint_update_the_work_on_the_displacement_is_booked() {
        let mut l = EnergyLedger::start(0.0, 0.0, 0.0, 0.0);
        l.close_step(StepEnergy {
            power: 10.0,
            dt: 1.0,
            displacement_work: Some(2.0),
            ..Default::default()
        });
        assert_eq!(l.account.external_work, 2.0);
        // the growth check takes the larger of the two works
        assert_eq!(l.supplied(), 5.0);
    }
}
