//! Boundary conditions imposed on real particles: selections, conditions,
//! and their compilation into flat lists ([`Constraints`]).
//!
//! As in the related stress-point codes (`../shared/notes/method.md`), a
//! condition overwrites the values of the boundary real particles after each
//! update; virtual particles are never constrained and only see boundary
//! values through interpolation.

use crate::geometry::Particles;
use crate::state::State;
use crate::time_function::TimeFunction;
use tsph_kernels::Real;
use tsph_materials::voigt_index;

/// Which real particles a group applies to.
#[derive(Clone, Debug, PartialEq)]
pub enum Selection {
    /// The particles on a side of the generated box: `x_min`, `x_max`,
    /// `y_min`, `y_max`, `z_min`, `z_max`. The side also gives the normal of
    /// traction-free and symmetry conditions.
    Side(String),
    /// The particles whose reference position lies in the closed box
    /// `[min, max]` (m; a tolerance of 1e-9 Δx is added on every side).
    Box {
        /// Lower corner (m), one entry per dimension.
        min: Vec<f64>,
        /// Upper corner (m), one entry per dimension.
        max: Vec<f64>,
    },
    /// Explicit real-particle indices.
    Indices(Vec<usize>),
}

/// A condition on the unknowns of the selected particles.
#[derive(Clone, Debug, PartialEq)]
pub enum Condition {
    /// All velocity components are zero.
    Fixed,
    /// Velocity component `component` (0 = x, 1 = y, 2 = z) is `function(t)`
    /// (m/s).
    Velocity {
        /// Velocity component.
        component: usize,
        /// Prescribed value.
        function: TimeFunction,
    },
    /// Traction free: the normal stress and the shear stresses on the face
    /// are zero, `σ_nn = σ_nt = 0`; tangential normal stresses are kept.
    /// `normal` is the axis of the face normal (from the side if `None`).
    TractionFree {
        /// Axis of the normal (0 = x, 1 = y, 2 = z).
        normal: Option<usize>,
    },
    /// Symmetry plane: `v_n = 0` and `σ_nt = 0`; with `velocity`, a plane
    /// moving along its normal, `v_n = velocity(t)` (a frictionless wall
    /// driving the body; with the mirror treatment the images carry
    /// `v_n` odd about the plane's velocity).
    Symmetry {
        /// Axis of the normal (0 = x, 1 = y, 2 = z).
        normal: Option<usize>,
        /// Normal velocity of the plane (m/s along +axis); `None` = 0.
        velocity: Option<TimeFunction>,
    },
    /// A prescribed traction on a side: component `component` of
    /// `t = σ·n` (n the outward normal of the side) is `function(t)` (Pa);
    /// the traction components not prescribed by a condition of the group
    /// are zero (the side is otherwise traction free). The integral over
    /// the side, `t × area`, is the applied force, exactly, since the face
    /// measures integrate the side exactly. Only on a side.
    Traction {
        /// Traction component (0 = x, 1 = y, 2 = z).
        component: usize,
        /// Its mean over the side (Pa): the force on the side is
        /// `function(t) × area`.
        function: TimeFunction,
        /// How it is distributed over the side.
        profile: Profile,
    },
}

/// The distribution of a prescribed traction over a side.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(rename_all = "snake_case")
)]
pub enum Profile {
    /// The same value everywhere.
    #[default]
    Uniform,
    /// `∝ Π_t (1 − s_t²)`, `s_t ∈ [−1, 1]` across each tangential extent of
    /// the side: zero at its edges. The end shear of a cantilever in the
    /// elasticity solution (Timoshenko & Goodier, Theory of Elasticity, §21)
    /// is parabolic across the depth, and a shear traction must vanish
    /// where the end meets the traction-free faces.
    Parabolic,
}

/// The weight of `profile` at `x` on `face`, normalised so that its
/// face-measure average over the face particles is 1: a traction
/// `t̄ · weight` then integrates to exactly `t̄ × area` with the face
/// measures.
pub fn profile_weight<T: Real, const D: usize>(
    profile: Profile,
    face: &crate::geometry::Face<T, D>,
    positions: &[tsph_kernels::nalgebra::SVector<T, D>],
    x: &tsph_kernels::nalgebra::SVector<T, D>,
) -> f64 {
    let raw = |x: &tsph_kernels::nalgebra::SVector<T, D>| -> f64 {
        match profile {
            Profile::Uniform => 1.0,
            Profile::Parabolic => {
                let mut w = 1.0;
                for d in 0..D {
                    if face.normal[d] != T::zero() {
                        continue;
                    }
                    let (lo, hi) =
                        face.particles
                            .iter()
                            .fold((f64::MAX, f64::MIN), |(a, b), &i| {
                                let v = positions[i][d].to_f64();
                                (a.min(v), b.max(v))
                            });
                    if hi > lo {
                        let s = (2.0 * x[d].to_f64() - lo - hi) / (hi - lo);
                        w *= (1.0 - s * s).max(0.0);
                    }
                }
                w
            }
        }
    };
    let (num, den) = face
        .particles
        .iter()
        .zip(&face.measures)
        .fold((0.0, 0.0), |(n, d), (&i, &m)| {
            (n + m.to_f64() * raw(&positions[i]), d + m.to_f64())
        });
    raw(x) * den / num
}

/// A named group of real particles and the conditions imposed on them.
#[derive(Clone, Debug, PartialEq)]
pub struct BoundaryGroup {
    /// Name used in messages and output.
    pub name: String,
    /// Which particles.
    pub selection: Selection,
    /// What is imposed on them.
    pub conditions: Vec<Condition>,
}

/// Errors in boundary groups.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum BoundaryError {
    /// The selection selects nothing.
    #[error("boundary group `{group}` selects no particle")]
    Empty {
        /// The group.
        group: String,
    },
    /// An unknown side name.
    #[error("boundary group `{group}`: unknown side `{side}` (allowed: {allowed})")]
    UnknownSide {
        /// The group.
        group: String,
        /// The name given.
        side: String,
        /// What is allowed.
        allowed: String,
    },
    /// An index beyond the real particle count.
    #[error(
        "boundary group `{group}`: particle index {index} is out of range (there are {count} real particles)"
    )]
    Index {
        /// The group.
        group: String,
        /// The index.
        index: usize,
        /// Number of real particles.
        count: usize,
    },
    /// A component or axis beyond the dimension.
    #[error(
        "boundary group `{group}`: component/axis {component} is out of range for dimension {dim}"
    )]
    Component {
        /// The group.
        group: String,
        /// The component.
        component: usize,
        /// Dimension.
        dim: usize,
    },
    /// A box whose corners do not have one entry per dimension.
    #[error("boundary group `{group}`: a box needs min and max with {dim} entries each")]
    BoxShape {
        /// The group.
        group: String,
        /// Dimension.
        dim: usize,
    },
    /// A traction-free or symmetry condition without a normal on a
    /// selection that is not a side.
    #[error(
        "boundary group `{group}`: a traction_free or symmetry condition needs `normal` unless the group selects a side, and a traction condition needs a side"
    )]
    NoNormal {
        /// The group.
        group: String,
    },
    /// Two groups prescribe different values of the same velocity component
    /// of one particle.
    #[error(
        "conflicting conditions: {} prescribe different values of velocity component {} at real particle {particle} ({position:?})",
        if first == second { format!("two conditions of group `{first}`") } else { format!("groups `{first}` and `{second}`") },
        ["x", "y", "z"].get(*component).copied().unwrap_or("?")
    )]
    Conflict {
        /// First group.
        first: String,
        /// Second group.
        second: String,
        /// Particle index.
        particle: usize,
        /// Its position (m).
        position: Vec<f64>,
        /// Component.
        component: usize,
    },
    /// Two tractions prescribe the same stress component of one particle
    /// (a corner of two loaded sides, or one side loaded twice).
    #[error(
        "conflicting tractions: two traction conditions prescribe the same stress component at real particle {particle} ({position:?})"
    )]
    TractionConflict {
        /// Particle index.
        particle: usize,
        /// Its position (m).
        position: Vec<f64>,
    },
    /// A time function with invalid parameters.
    #[error("boundary group `{group}`: {message}")]
    Function {
        /// The group.
        group: String,
        /// What is wrong.
        message: String,
    },
}

/// Boundary conditions compiled into flat lists for the time loop.
#[derive(Clone, Debug, Default)]
pub struct Constraints {
    /// `(particle, component, function index)`: prescribed velocities.
    pub velocity: Vec<(u32, u8, u16)>,
    /// `(particle, Voigt index)`: stress components held at zero.
    pub stress_zero: Vec<(u32, u8)>,
    /// `(particle, Voigt index, function index, factor)`: stress components
    /// held at `factor · function(t)` (prescribed tractions: the factor is
    /// the sign of the outward normal times the profile weight; imposed
    /// after `stress_zero`).
    pub stress_value: Vec<(u32, u8, u16, f64)>,
    /// The distinct time functions.
    pub functions: Vec<TimeFunction>,
}

/// The real particles a selection picks, and the normal axis of the side
/// when it is a side. Errors name `group`.
pub fn select<T: Real, const D: usize>(
    group: &str,
    selection: &Selection,
    particles: &Particles<T, D>,
) -> Result<(Vec<usize>, Option<usize>), BoundaryError> {
    let n = particles.real.len();
    let tol = particles.spacing.to_f64() * 1e-9;
    let err_group = || group.to_string();
    let (sel, side_normal): (Vec<usize>, Option<usize>) = match selection {
        Selection::Side(s) => match particles.face(s) {
            Some(f) => {
                let axis = (0..D).find(|&d| f.normal[d] != T::zero());
                (f.particles.clone(), axis)
            }
            None => {
                return Err(BoundaryError::UnknownSide {
                    group: err_group(),
                    side: s.clone(),
                    allowed: particles
                        .faces
                        .iter()
                        .map(|f| f.name.as_str())
                        .collect::<Vec<_>>()
                        .join(", "),
                });
            }
        },
        Selection::Box { min, max } => {
            if min.len() != D || max.len() != D {
                return Err(BoundaryError::BoxShape {
                    group: err_group(),
                    dim: D,
                });
            }
            let sel = (0..n)
                .filter(|&i| {
                    let p = &particles.real.positions[i];
                    (0..D).all(|d| p[d].to_f64() >= min[d] - tol && p[d].to_f64() <= max[d] + tol)
                })
                .collect();
            (sel, None)
        }
        Selection::Indices(ix) => {
            if let Some(&bad) = ix.iter().find(|&&i| i >= n) {
                return Err(BoundaryError::Index {
                    group: err_group(),
                    index: bad,
                    count: n,
                });
            }
            (ix.clone(), None)
        }
    };
    if sel.is_empty() {
        return Err(BoundaryError::Empty { group: err_group() });
    }
    Ok((sel, side_normal))
}

impl Condition {
    /// The same condition with every prescribed value (velocity, plane
    /// velocity, traction) zero: the homogeneous problem whose step is a
    /// linear map of the state ([`crate::stability`]).
    pub fn homogeneous(&self) -> Self {
        let zero = || TimeFunction::Constant(0.0);
        match self {
            Condition::Velocity { component, .. } => Condition::Velocity {
                component: *component,
                function: zero(),
            },
            Condition::Symmetry {
                normal,
                velocity: Some(_),
            } => Condition::Symmetry {
                normal: *normal,
                velocity: Some(zero()),
            },
            Condition::Traction {
                component, profile, ..
            } => Condition::Traction {
                component: *component,
                function: zero(),
                profile: *profile,
            },
            other => other.clone(),
        }
    }
}

impl Constraints {
    /// Imposes the conditions at time `t` on `state`: prescribed velocity
    /// components, then stress components held at zero, then prescribed
    /// tractions. `values` receives the function values at `t` (one per
    /// [`Constraints::functions`]).
    pub fn impose<T: Real, const D: usize>(
        &self,
        values: &mut [T],
        state: &mut State<T, D>,
        t: f64,
    ) {
        for (v, f) in values.iter_mut().zip(&self.functions) {
            *v = T::of(f.eval(t));
        }
        for &(p, comp, f) in &self.velocity {
            state.velocity[p as usize][comp as usize] = values[f as usize];
        }
        for &(p, k) in &self.stress_zero {
            state
                .stress
                .set_component(p as usize, k as usize, T::zero());
        }
        for &(p, k, f, s) in &self.stress_value {
            state
                .stress
                .set_component(p as usize, k as usize, values[f as usize] * T::of(s));
        }
    }

    /// Resolves `groups` against the particle layout, checking selections,
    /// components and conflicts.
    pub fn compile<T: Real, const D: usize>(
        groups: &[BoundaryGroup],
        particles: &Particles<T, D>,
    ) -> Result<Self, BoundaryError> {
        let mut c = Compiler::<T, D> {
            groups,
            particles,
            out: Constraints::default(),
            owner: vec![None; particles.real.len() * D],
        };
        for (gi, g) in groups.iter().enumerate() {
            // `select` rejects an empty selection
            let (sel, side_normal) = select(&g.name, &g.selection, particles)?;
            for cond in &g.conditions {
                c.condition(gi, &sel, side_normal, cond)?;
            }
        }
        c.finish()
    }
}

/// The state of [`Constraints::compile`]: the output so far and, per
/// (particle, velocity component), the group and function that prescribe
/// it.
struct Compiler<'a, T, const D: usize> {
    groups: &'a [BoundaryGroup],
    particles: &'a Particles<T, D>,
    out: Constraints,
    owner: Vec<Option<(usize, usize)>>,
}

impl<T: Real, const D: usize> Compiler<'_, T, D> {
    /// The index of `f` in the distinct functions, added if new.
    fn intern(&mut self, f: &TimeFunction) -> usize {
        match self.out.functions.iter().position(|x| x == f) {
            Some(k) => k,
            None => {
                self.out.functions.push(f.clone());
                self.out.functions.len() - 1
            }
        }
    }

    fn position(&self, p: usize) -> Vec<f64> {
        self.particles.real.positions[p]
            .iter()
            .map(|x| x.to_f64())
            .collect()
    }

    fn check_component(&self, gi: usize, component: usize) -> Result<(), BoundaryError> {
        if component >= D {
            return Err(BoundaryError::Component {
                group: self.groups[gi].name.clone(),
                component,
                dim: D,
            });
        }
        Ok(())
    }

    fn check_function(&self, gi: usize, f: &TimeFunction) -> Result<(), BoundaryError> {
        f.validate().map_err(|message| BoundaryError::Function {
            group: self.groups[gi].name.clone(),
            message,
        })
    }

    /// Group `gi` prescribes velocity `component` of the particles `sel`.
    fn prescribe(
        &mut self,
        gi: usize,
        sel: &[usize],
        component: usize,
        f: &TimeFunction,
    ) -> Result<(), BoundaryError> {
        self.check_component(gi, component)?;
        self.check_function(gi, f)?;
        let fi = self.intern(f);
        for &p in sel {
            match self.owner[p * D + component] {
                Some((_, k)) if k == fi => {}
                Some((other, _)) => {
                    return Err(BoundaryError::Conflict {
                        first: self.groups[other].name.clone(),
                        second: self.groups[gi].name.clone(),
                        particle: p,
                        position: self.position(p),
                        component,
                    });
                }
                None => {
                    self.owner[p * D + component] = Some((gi, fi));
                    self.out
                        .velocity
                        .push((p as u32, component as u8, fi as u16));
                }
            }
        }
        Ok(())
    }

    /// One condition of group `gi` on the particles `sel`.
    fn condition(
        &mut self,
        gi: usize,
        sel: &[usize],
        side_normal: Option<usize>,
        c: &Condition,
    ) -> Result<(), BoundaryError> {
        let no_normal = || BoundaryError::NoNormal {
            group: self.groups[gi].name.clone(),
        };
        match c {
            Condition::Fixed => {
                for d in 0..D {
                    self.prescribe(gi, sel, d, &TimeFunction::Constant(0.0))?;
                }
            }
            Condition::Velocity {
                component,
                function,
            } => self.prescribe(gi, sel, *component, function)?,
            Condition::TractionFree { normal } | Condition::Symmetry { normal, .. } => {
                let axis = normal.or(side_normal).ok_or_else(no_normal)?;
                self.check_component(gi, axis)?;
                let mut zero: Vec<usize> = (0..D)
                    .filter(|&t| t != axis)
                    .map(|t| voigt_index(axis, t))
                    .collect();
                if matches!(c, Condition::TractionFree { .. }) {
                    zero.push(voigt_index(axis, axis));
                } else {
                    let v = match c {
                        Condition::Symmetry {
                            velocity: Some(f), ..
                        } => f.clone(),
                        _ => TimeFunction::Constant(0.0),
                    };
                    self.prescribe(gi, sel, axis, &v)?;
                }
                for &p in sel {
                    for &k in &zero {
                        self.out.stress_zero.push((p as u32, k as u8));
                    }
                }
            }
            Condition::Traction {
                component,
                function,
                profile,
            } => {
                let Selection::Side(side) = &self.groups[gi].selection else {
                    return Err(no_normal());
                };
                let axis = side_normal.ok_or_else(no_normal)?;
                self.check_component(gi, *component)?;
                self.check_function(gi, function)?;
                let face = self.particles.face(side).ok_or_else(no_normal)?;
                let sign = if side.ends_with("_max") { 1.0 } else { -1.0 };
                let fi = self.intern(function);
                let positions = &self.particles.real.positions;
                for &p in sel {
                    let w = profile_weight(*profile, face, positions, &positions[p]);
                    for t in 0..D {
                        self.out
                            .stress_zero
                            .push((p as u32, voigt_index(axis, t) as u8));
                    }
                    self.out.stress_value.push((
                        p as u32,
                        voigt_index(axis, *component) as u8,
                        fi as u16,
                        sign * w,
                    ));
                }
            }
        }
        Ok(())
    }

    /// Sorts the lists and rejects a stress component prescribed twice.
    fn finish(mut self) -> Result<Constraints, BoundaryError> {
        let out = &mut self.out;
        out.stress_zero.sort_unstable();
        out.stress_zero.dedup();
        out.velocity.sort_unstable();
        out.stress_value.sort_unstable_by_key(|a| (a.0, a.1, a.2));
        if let Some(w) = out
            .stress_value
            .windows(2)
            .find(|w| w[0].0 == w[1].0 && w[0].1 == w[1].1)
        {
            let particle = w[0].0 as usize;
            return Err(BoundaryError::TractionConflict {
                particle,
                position: self.position(particle),
            });
        }
        out.stress_value.dedup();
        Ok(self.out)
    }
}
