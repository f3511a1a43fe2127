//! Loads: body forces on groups of real particles.

use crate::boundary::{BoundaryError, Selection, select};
use crate::geometry::Particles;
use crate::time_function::TimeFunction;
use tsph_kernels::Real;
use tsph_kernels::nalgebra::SVector;

/// A load on a group of real particles: a body force in one direction,
/// distributed over the group in proportion to the particle volumes, so that
/// it integrates exactly to `total · function(t)`:
/// `b_i = total f(t) / Σ_group Ω` (N/mᴰ), the same on every particle of the
/// group. It enters the momentum equation as the source `b/ρ`; each step
/// uses `f(t^{n+½})` (exact for constant loads).
#[derive(Clone, Debug, PartialEq)]
pub struct Load {
    /// Name used in messages.
    pub name: String,
    /// Which particles.
    pub selection: Selection,
    /// Force component (0 = x, 1 = y, 2 = z).
    pub component: usize,
    /// Total force (N per unit thickness in 2D, N per unit section in 1D, N
    /// in 3D).
    pub total: f64,
    /// Multiplier as a function of time.
    pub function: TimeFunction,
}

/// One load resolved against the particles.
#[derive(Clone, Debug)]
struct CompiledLoad<T> {
    particles: Vec<u32>,
    component: usize,
    /// Force density per unit multiplier, `total / Σ Ω` (N/mᴰ).
    density: T,
    function: TimeFunction,
}

/// The loads of a run, resolved once.
#[derive(Clone, Debug)]
pub struct LoadPlan<T> {
    loads: Vec<CompiledLoad<T>>,
    /// The real particles some load acts on, sorted, each once.
    loaded: Vec<u32>,
}

impl<T: Real> LoadPlan<T> {
    /// The number of real particles some load acts on (each once) and the
    /// number of (load, particle) entries.
    pub fn counts(&self) -> (usize, usize) {
        let entries = self.loads.iter().map(|l| l.particles.len()).sum();
        (self.loaded.len(), entries)
    }

    /// Resolves `loads` against the particles, checking selections,
    /// components, totals and functions.
    pub fn compile<const D: usize>(
        loads: &[Load],
        particles: &Particles<T, D>,
    ) -> Result<Self, BoundaryError> {
        let mut out = Self {
            loads: Vec::new(),
            loaded: Vec::new(),
        };
        for l in loads {
            let (sel, _) = select(&l.name, &l.selection, particles)?;
            if l.component >= D {
                return Err(BoundaryError::Component {
                    group: l.name.clone(),
                    component: l.component,
                    dim: D,
                });
            }
            if !l.total.is_finite() {
                return Err(BoundaryError::Function {
                    group: l.name.clone(),
                    message: format!("total {} is not a finite force (N)", l.total),
                });
            }
            l.function
                .validate()
                .map_err(|message| BoundaryError::Function {
                    group: l.name.clone(),
                    message,
                })?;
            let vol = sel
                .iter()
                .fold(T::zero(), |a, &i| a + particles.real.volumes[i]);
            out.loads.push(CompiledLoad {
                particles: sel.iter().map(|&i| i as u32).collect(),
                component: l.component,
                density: T::of(l.total) / vol,
                function: l.function.clone(),
            });
        }
        out.loaded = out
            .loads
            .iter()
            .flat_map(|l| l.particles.iter().copied())
            .collect();
        out.loaded.sort_unstable();
        out.loaded.dedup();
        Ok(out)
    }

    /// True when no load acts.
    pub fn is_empty(&self) -> bool {
        self.loads.is_empty()
    }

    /// The body force density at `t` (s) into `body` (N/mᴰ, per real
    /// particle; only the loaded particles are written).
    pub fn body_force<const D: usize>(&self, t: f64, body: &mut [SVector<T, D>]) {
        if self.is_empty() {
            return;
        }
        for &p in &self.loaded {
            body[p as usize] = SVector::zeros();
        }
        for l in &self.loads {
            let b = l.density * T::of(l.function.eval(t));
            for &p in &l.particles {
                body[p as usize][l.component] += b;
            }
        }
    }

    /// `Σ Ω b·w(p)` over the loaded particles (J per unit section /
    /// thickness), `w(p)` their motion over the step (m).
    pub fn work<const D: usize>(
        &self,
        volumes: &[T],
        body: &[SVector<T, D>],
        w: impl Fn(usize) -> SVector<T, D>,
    ) -> f64 {
        let n = volumes.len();
        self.work_over(volumes, body, w, &crate::runs::Runs::all(n))
            .value()
    }

    /// The terms of [`LoadPlan::work`] of the loaded particles in `owned`.
    pub fn work_over<const D: usize>(
        &self,
        volumes: &[T],
        body: &[SVector<T, D>],
        w: impl Fn(usize) -> SVector<T, D>,
        owned: &crate::runs::Runs,
    ) -> crate::exact::ExactSum {
        let mut s = crate::exact::ExactSum::new();
        for &p in &self.loaded {
            let p = p as usize;
            if owned.contains(p) {
                s.add((volumes[p] * body[p].dot(&w(p))).to_f64());
            }
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_load_integrates_to_its_total_and_overlaps_add() {
        let p = Particles::<f64, 1>::lattice(SVector::from([0.0]), SVector::from([1.0]), [5])
            .expect("lattice");
        let all = Load {
            name: "all".into(),
            selection: Selection::Indices(vec![0, 1, 2, 3, 4]),
            component: 0,
            total: 10.0,
            function: TimeFunction::Constant(1.0),
        };
        let end = Load {
            name: "end".into(),
            selection: Selection::Indices(vec![4]),
            total: 1.0,
            ..all.clone()
        };
        let plan = LoadPlan::compile(&[all.clone(), end], &p).expect("loads");
        let mut body = vec![SVector::from([99.0]); 5];
        plan.body_force(0.0, &mut body);
        let total: f64 = (0..5).map(|i| body[i][0] * p.real.volumes[i]).sum();
        assert!((total - 11.0).abs() < 1e-12);
        // the work on a unit motion is the total force
        assert!((plan.work(&p.real.volumes, &body, |_| SVector::from([1.0])) - 11.0).abs() < 1e-12);
        let bad = Load {
            component: 1,
            ..all.clone()
        };
        assert!(LoadPlan::compile(&[bad], &p).is_err());
        let inf = Load {
            total: f64::INFINITY,
            ..all
        };
        assert!(LoadPlan::compile(&[inf], &p).is_err());
    }
}
