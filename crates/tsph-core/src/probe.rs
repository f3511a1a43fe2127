//! Probes: time histories of a field at a chosen position.

use crate::solver::Solver;
use tsph_kernels::nalgebra::SVector;
use tsph_kernels::{Correction, Operator, OperatorSettings, Real};
use tsph_materials::von_mises;

/// The quantity a probe samples.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Quantity {
    /// A velocity component (m/s).
    Velocity(usize),
    /// A displacement component (m).
    Displacement(usize),
    /// A stress component by Voigt index `[xx, yy, zz, yz, xz, xy]` (Pa,
    /// tension positive).
    Stress(usize),
    /// The Von Mises equivalent stress (Pa).
    VonMises,
    /// The accumulated equivalent viscoplastic strain.
    EqVpStrain,
}

/// A named probe at a reference position.
#[derive(Clone, Debug, PartialEq)]
pub struct Probe<T, const D: usize> {
    /// Name, used as the column header in `probes.csv`.
    pub name: String,
    /// What is sampled.
    pub quantity: Quantity,
    /// Reference position (m).
    pub position: SVector<T, D>,
}

/// How a probe is evaluated.
#[derive(Clone, Debug, PartialEq)]
pub enum Sampling {
    /// A real particle sits at the position (within 1e-6 Δx): its value.
    Particle(usize),
    /// Otherwise: the corrected interpolation (eq. 18) from the real
    /// particles, row `k` of the probe operator.
    Interpolated(usize),
}

/// A set of probes compiled against a solver's particle layout.
#[derive(Clone, Debug)]
pub struct Probes<T, const D: usize> {
    probes: Vec<Probe<T, D>>,
    sampling: Vec<Sampling>,
    op: Option<Operator<T, D>>,
}

impl<T: Real, const D: usize> Probes<T, D> {
    /// Compiles `probes`: each is evaluated at the real particle that sits at
    /// its position, or else by corrected interpolation from the real
    /// particles with the solver's kernel.
    pub fn new(
        probes: Vec<Probe<T, D>>,
        solver: &Solver<T, D>,
    ) -> Result<Self, tsph_kernels::OperatorError> {
        let parts = solver.particles();
        let tol = parts.spacing * T::of(1e-6);
        let mut interp = Vec::new();
        let sampling = probes
            .iter()
            .map(|p| {
                let hit = parts
                    .real
                    .positions
                    .iter()
                    .position(|x| (x - p.position).norm() <= tol);
                match hit {
                    Some(i) => Sampling::Particle(i),
                    None => {
                        interp.push(p.position);
                        Sampling::Interpolated(interp.len() - 1)
                    }
                }
            })
            .collect();
        let op = if interp.is_empty() {
            None
        } else {
            Some(Operator::build(
                &parts.real.positions,
                &parts.real.volumes,
                &interp,
                &OperatorSettings {
                    correction: Correction::Complete,
                    ..solver.operator_settings()
                },
            )?)
        };
        Ok(Self {
            probes,
            sampling,
            op,
        })
    }

    /// The probes.
    pub fn probes(&self) -> &[Probe<T, D>] {
        &self.probes
    }

    /// How each probe is sampled.
    pub fn sampling(&self) -> &[Sampling] {
        &self.sampling
    }

    /// The real particles the probes read, increasing: each probe's
    /// particle or its interpolation row's sources. A distributed run
    /// brings only these to the rank that writes the history
    /// ([`Solver::gather_only`]).
    pub fn reads(&self) -> Vec<u32> {
        let mut r: Vec<u32> = Vec::new();
        for s in &self.sampling {
            match s {
                Sampling::Particle(i) => r.push(*i as u32),
                Sampling::Interpolated(k) => {
                    if let Some(op) = &self.op {
                        let row = op.row(*k);
                        r.extend((0..row.len()).map(|j| row.source(j) as u32));
                    }
                }
            }
        }
        r.sort_unstable();
        r.dedup();
        r
    }

    /// Evaluates every probe on the solver's current state into `out`.
    pub fn sample(&mut self, solver: &Solver<T, D>, out: &mut Vec<f64>) {
        out.clear();
        let st = solver.state();
        for (p, s) in self.probes.iter().zip(&self.sampling) {
            let value = |i: usize| -> T {
                match p.quantity {
                    Quantity::Velocity(c) => st.velocity[i][c],
                    Quantity::Displacement(c) => st.displacement[i][c],
                    Quantity::Stress(k) => st.stress.component(i, k),
                    Quantity::VonMises => von_mises(&st.stress.get(i)),
                    Quantity::EqVpStrain => st.eq_vp_strain.get(i).copied().unwrap_or(T::zero()),
                }
            };
            let v = match s {
                Sampling::Particle(i) => value(*i),
                Sampling::Interpolated(k) => {
                    let Some(op) = &self.op else {
                        unreachable!("interpolated probes have an operator")
                    };
                    let row = op.row(*k);
                    let mut acc = T::zero();
                    for k in 0..row.len() {
                        acc += value(row.source(k)) * row.weights[k];
                    }
                    acc
                }
            };
            out.push(v.to_f64());
        }
    }
}

/// The Voigt components a stress state carries (the others stay zero).
pub fn carried_components(st: tsph_materials::StressState) -> Vec<usize> {
    use tsph_materials::StressState::*;
    match st {
        UniaxialStress => vec![0],
        PlaneStrain => vec![0, 1, 2, 5],
        PlaneStress => vec![0, 1, 5],
        ThreeD => (0..6).collect(),
    }
}
