//! Boundary conditions imposed on real particles.
//!
//! As in the related stress-point codes (`../shared/notes/method.md`), a
//! condition overwrites the values of the boundary real particles after each
//! update; virtual particles are never constrained and only see boundary
//! values through interpolation.

pub mod mirror;
mod plan;

pub use plan::{BoundaryPlan, ImagePlan, OffsetTerm, PlanError};

use crate::TimeFunction;
use crate::geometry::Particles;
use crate::state::State;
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
        "conflicting conditions: groups `{first}` and `{second}` prescribe different values of velocity component {component} at real particle {particle} ({position:?})"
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
            state.stress[p as usize][k as usize] = T::zero();
        }
        for &(p, k, f, s) in &self.stress_value {
            state.stress[p as usize][k as usize] = values[f as usize] * T::of(s);
        }
    }

    /// Resolves `groups` against the particle layout, checking selections,
    /// components and conflicts.
    pub fn compile<T: Real, const D: usize>(
        groups: &[BoundaryGroup],
        particles: &Particles<T, D>,
    ) -> Result<Self, BoundaryError> {
        let n = particles.real.len();
        let mut out = Constraints::default();
        // (group index, function index) per (particle, component)
        let mut owner: Vec<Option<(usize, usize)>> = vec![None; n * D];
        let intern = |f: &TimeFunction, out: &mut Constraints| match out
            .functions
            .iter()
            .position(|x| x == f)
        {
            Some(k) => k,
            None => {
                out.functions.push(f.clone());
                out.functions.len() - 1
            }
        };
        for (gi, g) in groups.iter().enumerate() {
            let err_group = || g.name.clone();
            // `select` rejects an empty selection
            let (sel, side_normal) = select(&g.name, &g.selection, particles)?;
            let mut prescribe = |component: usize,
                                 f: TimeFunction,
                                 out: &mut Constraints|
             -> Result<(), BoundaryError> {
                if component >= D {
                    return Err(BoundaryError::Component {
                        group: err_group(),
                        component,
                        dim: D,
                    });
                }
                f.validate().map_err(|message| BoundaryError::Function {
                    group: err_group(),
                    message,
                })?;
                let fi = intern(&f, out);
                for &p in &sel {
                    match owner[p * D + component] {
                        Some((_, k)) if k == fi => {}
                        Some((other, _)) => {
                            return Err(BoundaryError::Conflict {
                                first: groups[other].name.clone(),
                                second: g.name.clone(),
                                particle: p,
                                position: particles.real.positions[p]
                                    .iter()
                                    .map(|x| x.to_f64())
                                    .collect(),
                                component,
                            });
                        }
                        None => {
                            owner[p * D + component] = Some((gi, fi));
                            out.velocity.push((p as u32, component as u8, fi as u16));
                        }
                    }
                }
                Ok(())
            };
            for c in &g.conditions {
                match c {
                    Condition::Fixed => {
                        for d in 0..D {
                            prescribe(d, TimeFunction::Constant(0.0), &mut out)?;
                        }
                    }
                    Condition::Velocity {
                        component,
                        function,
                    } => prescribe(*component, function.clone(), &mut out)?,
                    Condition::TractionFree { normal } | Condition::Symmetry { normal, .. } => {
                        let axis = normal
                            .or(side_normal)
                            .ok_or_else(|| BoundaryError::NoNormal { group: err_group() })?;
                        if axis >= D {
                            return Err(BoundaryError::Component {
                                group: err_group(),
                                component: axis,
                                dim: D,
                            });
                        }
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
                            prescribe(axis, v, &mut out)?;
                        }
                        for &p in &sel {
                            for &k in &zero {
                                out.stress_zero.push((p as u32, k as u8));
                            }
                        }
                    }
                    Condition::Traction {
                        component,
                        function,
                        profile,
                    } => {
                        let Selection::Side(side) = &g.selection else {
                            return Err(BoundaryError::NoNormal { group: err_group() });
                        };
                        let axis = side_normal
                            .ok_or_else(|| BoundaryError::NoNormal { group: err_group() })?;
                        if *component >= D {
                            return Err(BoundaryError::Component {
                                group: err_group(),
                                component: *component,
                                dim: D,
                            });
                        }
                        function
                            .validate()
                            .map_err(|message| BoundaryError::Function {
                                group: err_group(),
                                message,
                            })?;
                        let sign = if side.ends_with("_max") { 1.0 } else { -1.0 };
                        let fi = intern(function, &mut out);
                        let face = particles
                            .face(side)
                            .ok_or_else(|| BoundaryError::NoNormal { group: err_group() })?;
                        for &p in &sel {
                            let w = profile_weight(
                                *profile,
                                face,
                                &particles.real.positions,
                                &particles.real.positions[p],
                            );
                            for t in 0..D {
                                out.stress_zero.push((p as u32, voigt_index(axis, t) as u8));
                            }
                            out.stress_value.push((
                                p as u32,
                                voigt_index(axis, *component) as u8,
                                fi as u16,
                                sign * w,
                            ));
                        }
                    }
                }
            }
        }
        out.stress_zero.sort_unstable();
        out.stress_zero.dedup();
        out.velocity.sort_unstable();
        out.stress_value.sort_unstable_by_key(|a| (a.0, a.1, a.2));
        if let Some(w) = out
            .stress_value
            .windows(2)
            .find(|w| w[0].0 == w[1].0 && w[0].1 == w[1].1)
        {
            return Err(BoundaryError::TractionConflict {
                particle: w[0].0 as usize,
                position: particles.real.positions[w[0].0 as usize]
                    .iter()
                    .map(|x| x.to_f64())
                    .collect(),
            });
        }
        out.stress_value.dedup();
        Ok(out)
    }
}
