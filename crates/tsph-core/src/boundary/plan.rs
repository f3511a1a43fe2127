//! The boundary plan: the boundary groups interpreted once, into everything
//! the time step needs — the constraints imposed on the real particles, the
//! mirrored sides, the images of both particle sets with their typed offset
//! terms (prescribed tractions, moving planes), the particles on free faces
//! and the faces whose work is measured through the traction force.
//!
//! [`BoundaryPlan::compile`] is the only place outside [`super`] that reads
//! a [`Condition`]: a new condition kind touches `boundary/` only.

use super::conditions::{
    BoundaryError, BoundaryGroup, Condition, Constraints, Profile, Selection, profile_weight,
};
use super::mirror::{AnchorError, Ghosts, MirrorKind, MirrorSide, parity};
use crate::geometry::{Face, ParticleSet, Particles};
use crate::settings::{BoundaryTreatment, FreeFaceImage, Settings};
use crate::time_function::TimeFunction;
use tsph_kernels::nalgebra::SVector;
use tsph_kernels::{Operator, Real};
use tsph_materials::{Sym3, voigt_index};

/// Errors while compiling a boundary plan.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// A boundary group is invalid.
    #[error(transparent)]
    Boundary(#[from] BoundaryError),
    /// A side is given two conditions that mirror it differently.
    #[error(
        "side `{side}` is given a {} condition and a {} condition, which mirror it differently: give it one kind",
        kind_name(*first),
        kind_name(*second)
    )]
    MirrorConflict {
        /// The side.
        side: String,
        /// The kind of the first condition.
        first: MirrorKind,
        /// The kind of the conflicting one.
        second: MirrorKind,
    },
    /// Linear-continuation images found no face value for a particle.
    #[error("{set} particles, free_face_image = \"linear\"")]
    Anchor {
        /// `real` or `virtual`.
        set: &'static str,
        /// The cause.
        source: AnchorError,
    },
}

/// The scene's names of the conditions that mirror a side one way.
fn kind_name(k: MirrorKind) -> &'static str {
    match k {
        MirrorKind::Symmetry => "symmetry",
        MirrorKind::TractionFree => "traction_free (or traction)",
        MirrorKind::NoSlip => "fixed",
    }
}

/// One term of an image's offset: the `component` of image `image`'s
/// offset (a Voigt index for a stress offset, an axis for a velocity
/// offset) receives `factor · functions[function](t)` each step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OffsetTerm<T> {
    /// Index of the image in its [`Ghosts`].
    pub image: u32,
    /// Voigt index (stress offsets) or axis (velocity offsets).
    pub component: u8,
    /// Index into [`Constraints::functions`].
    pub function: u16,
    /// The factor (the side's sign and profile weight, the parities of the
    /// later reflections, the traction normalisation).
    pub factor: T,
}

/// The offset terms of one prescribed traction, the normal axis of its side
/// and the side's area (sum of the face measures, m^(D−1)).
#[derive(Clone, Debug)]
struct TractionCondition<T> {
    terms: std::ops::Range<usize>,
    normal: usize,
    area: T,
}

/// The images of one particle set and the offsets they carry.
#[derive(Clone, Debug)]
pub struct ImagePlan<T, const D: usize> {
    /// The images.
    pub ghosts: Ghosts<T, D>,
    /// Prescribed-traction terms of the images' stress offsets.
    pub traction: Vec<OffsetTerm<T>>,
    /// Moving-plane terms of the images' velocity offsets.
    pub velocity: Vec<OffsetTerm<T>>,
    conditions: Vec<TractionCondition<T>>,
}

/// A side group as the plan reads it: its face, normal axis, end, how it is
/// mirrored, and the prescribed tractions and plane velocity it carries.
struct SideGroup<'a, T, const D: usize> {
    face: &'a Face<T, D>,
    axis: usize,
    side: usize,
    mirrors: Vec<MirrorKind>,
    tractions: Vec<(usize, &'a TimeFunction, Profile)>,
    moving: Option<&'a TimeFunction>,
}

/// Everything the step needs from the boundary groups, compiled once.
#[derive(Clone, Debug)]
pub struct BoundaryPlan<T, const D: usize> {
    /// The values imposed on the real particles after each step.
    pub constraints: Constraints,
    /// The mirrored sides (empty with [`BoundaryTreatment::Direct`]).
    pub sides: Vec<MirrorSide<T>>,
    /// Images of the real particles (sources of the first step beyond the
    /// real particles).
    pub real: ImagePlan<T, D>,
    /// Images of the virtual particles (sources of the second step).
    pub virt: ImagePlan<T, D>,
    /// Indices into [`Particles::faces`] of the sides with a prescribed
    /// traction: their work is measured by the traction force, not by the
    /// face power.
    pub traction_faces: Vec<usize>,
    /// Per real particle, the normal axes (bits) of the mirrored
    /// traction-free or traction sides it lies on; empty when there are
    /// none (the free-face stress rate, [`crate::scheme::free_face_rate`]).
    pub free_axes: Vec<u8>,
    /// Per real particle, the velocity components (bits) that are
    /// prescribed.
    pub prescribed: Vec<u8>,
    /// Distance below which a point lies on a side (m, 1e-9 Δx).
    pub tol: T,
}

/// The face a group selects by `side`, with its normal axis and which end
/// of that axis it is (0 = min, 1 = max); `None` for other selections.
fn group_side<'a, T: Real, const D: usize>(
    g: &BoundaryGroup,
    particles: &'a Particles<T, D>,
) -> Option<(&'a Face<T, D>, usize, usize)> {
    let Selection::Side(name) = &g.selection else {
        return None;
    };
    let face = particles.face(name)?;
    let axis = (0..D).find(|&d| face.normal[d] != T::zero())?;
    Some((face, axis, usize::from(face.normal[axis] > T::zero())))
}

/// The side groups, each condition read once.
fn side_groups<'a, T: Real, const D: usize>(
    groups: &'a [BoundaryGroup],
    particles: &'a Particles<T, D>,
) -> Vec<SideGroup<'a, T, D>> {
    let mut out = Vec::new();
    for g in groups {
        let Some((face, axis, side)) = group_side(g, particles) else {
            continue;
        };
        let mut s = SideGroup {
            face,
            axis,
            side,
            mirrors: Vec::new(),
            tractions: Vec::new(),
            moving: None,
        };
        for c in &g.conditions {
            let on_axis = |normal: &Option<usize>| normal.is_none_or(|n| n == axis);
            match c {
                Condition::Symmetry { normal, velocity } if on_axis(normal) => {
                    s.mirrors.push(MirrorKind::Symmetry);
                    if let (None, Some(f)) = (s.moving, velocity) {
                        s.moving = Some(f);
                    }
                }
                Condition::TractionFree { normal } if on_axis(normal) => {
                    s.mirrors.push(MirrorKind::TractionFree);
                }
                Condition::Traction {
                    component,
                    function,
                    profile,
                } => {
                    s.mirrors.push(MirrorKind::TractionFree);
                    s.tractions.push((*component, function, *profile));
                }
                Condition::Fixed => s.mirrors.push(MirrorKind::NoSlip),
                _ => {}
            }
        }
        out.push(s);
    }
    out
}

/// The mirrored sides of the side groups, one per face, in the order the
/// faces first appear; a face mirrored two ways is an error.
fn mirror_sides<T: Real, const D: usize>(
    groups: &[SideGroup<'_, T, D>],
    particles: &Particles<T, D>,
    linear: bool,
) -> Result<Vec<MirrorSide<T>>, PlanError> {
    let mut out: Vec<(&str, MirrorSide<T>)> = Vec::new();
    for g in groups {
        let name = g.face.name.as_str();
        let at = particles.real.positions[g.face.particles[0]][g.axis];
        for &kind in &g.mirrors {
            match out.iter().find(|(n, _)| *n == name) {
                Some((_, m)) if m.kind != kind => {
                    return Err(PlanError::MirrorConflict {
                        side: name.to_string(),
                        first: m.kind,
                        second: kind,
                    });
                }
                Some(_) => {}
                None => out.push((
                    name,
                    MirrorSide {
                        axis: g.axis,
                        side: g.side,
                        at,
                        kind,
                        linear: linear && kind == MirrorKind::TractionFree,
                    },
                )),
            }
        }
    }
    Ok(out.into_iter().map(|(_, m)| m).collect())
}

/// The product of the velocity and stress parities of the sides an image
/// crossed (`bits`) whose normal axis comes after `axis`: the reflections
/// [`Ghosts::build`] composes after the one across a side normal to `axis`,
/// which carry an offset added there with their signs.
fn later_parities<T: Real, const D: usize>(
    bits: u8,
    sides: &[MirrorSide<T>],
    axis: usize,
) -> (SVector<T, D>, Sym3<T>) {
    let mut v = SVector::<T, D>::repeat(T::one());
    let mut st = Sym3::<T>::repeat(T::one());
    for (si, s) in sides.iter().enumerate() {
        if bits & (1 << si) != 0 && s.axis > axis {
            let (pv, ps) = parity::<T, D>(s.axis, s.kind);
            v.component_mul_assign(&pv);
            st.component_mul_assign(&ps);
        }
    }
    (v, st)
}

impl<T: Real, const D: usize> ImagePlan<T, D> {
    /// The images of `set` across `sides` and their offset terms.
    fn compile(
        name: &'static str,
        set: &ParticleSet<T, D>,
        groups: &[SideGroup<'_, T, D>],
        plan: &BoundaryPlan<T, D>,
        particles: &Particles<T, D>,
        reach: &SVector<T, D>,
    ) -> Result<Self, PlanError> {
        let ghosts = Ghosts::build(&set.positions, &set.volumes, &plan.sides, reach, plan.tol)
            .map_err(|source| PlanError::Anchor { set: name, source })?;
        let mut out = Self {
            ghosts,
            traction: Vec::new(),
            velocity: Vec::new(),
            conditions: Vec::new(),
        };
        for g in groups {
            out.add_tractions(g, plan, particles, &set.positions);
        }
        for g in groups {
            out.add_moving_plane(g, plan);
        }
        Ok(out)
    }

    /// The mirrored side of `g` (its index in `sides`) and the function
    /// index of `f`, when both exist.
    fn side_and_function(
        g: &SideGroup<'_, T, D>,
        plan: &BoundaryPlan<T, D>,
        f: &TimeFunction,
    ) -> Option<(usize, u16)> {
        let m = plan
            .sides
            .iter()
            .position(|s| s.axis == g.axis && s.side == g.side)?;
        let fi = plan.constraints.functions.iter().position(|x| x == f)?;
        Some((m, fi as u16))
    }

    /// The offsets prescribed tractions give the images: across a side
    /// where `σ_{n c}` is held at `s·f(t)` the image carries
    /// `2 s f(t) − σ_{n c}`; an image reflected across further sides after
    /// that one (in axis order, as [`Ghosts::build`] composes them) gets the
    /// offset with their parities.
    fn add_tractions(
        &mut self,
        g: &SideGroup<'_, T, D>,
        plan: &BoundaryPlan<T, D>,
        particles: &Particles<T, D>,
        parents: &[SVector<T, D>],
    ) {
        let sign = if g.side == 1 { T::one() } else { -T::one() };
        let face_at = particles.real.positions[g.face.particles[0]][g.axis];
        for &(component, function, profile) in &g.tractions {
            let Some((m, fi)) = Self::side_and_function(g, plan, function) else {
                continue;
            };
            let start = self.traction.len();
            let k = voigt_index(g.axis, component);
            for gi in 0..self.ghosts.len() {
                let bits = self.ghosts.crossed[gi];
                if bits & (1 << m) == 0 {
                    continue;
                }
                // the prescribed value at the foot of the image's parent
                let mut foot = parents[self.ghosts.parent[gi] as usize];
                foot[g.axis] = face_at;
                let w = profile_weight(profile, g.face, &particles.real.positions, &foot);
                let factor =
                    T::of(2.0 * w) * sign * later_parities::<T, D>(bits, &plan.sides, g.axis).1[k];
                self.traction.push(OffsetTerm {
                    image: gi as u32,
                    component: k as u8,
                    function: fi,
                    factor,
                });
            }
            let area = g.face.measures.iter().fold(T::zero(), |a, &m| a + m);
            self.conditions.push(TractionCondition {
                terms: start..self.traction.len(),
                normal: g.axis,
                area,
            });
        }
    }

    /// The offsets a moving symmetry plane gives the images: across a plane
    /// moving with normal velocity `v̄(t)` the image of `v_n` is
    /// `2 v̄ − v_n`. An image reflected across further sides after that one
    /// gets the offset with their parities of `v_n` (even across symmetry
    /// and free sides, odd across a no-slip wall).
    fn add_moving_plane(&mut self, g: &SideGroup<'_, T, D>, plan: &BoundaryPlan<T, D>) {
        let Some(function) = g.moving else {
            return;
        };
        let Some((m, fi)) = Self::side_and_function(g, plan, function) else {
            return;
        };
        for gi in 0..self.ghosts.len() {
            let bits = self.ghosts.crossed[gi];
            if bits & (1 << m) == 0 {
                continue;
            }
            let factor = T::of(2.0) * later_parities::<T, D>(bits, &plan.sides, g.axis).0[g.axis];
            self.velocity.push(OffsetTerm {
                image: gi as u32,
                component: g.axis as u8,
                function: fi,
                factor,
            });
        }
    }

    /// The set extended by its images, as the operator whose sources they
    /// are sees it: positions and volumes. A particle on a mirrored side is
    /// its own image, so in the extended set it stands for itself and its
    /// image and its volume is doubled per mirrored side it lies on; the
    /// same holds for an image that lies on the plane of another mirrored
    /// side (the image across x of a particle on the y side). Without that
    /// the extended volumes are not separable at a corner of two mirrored
    /// sides (`tests/mirror_corners.rs`).
    pub fn extended(
        &self,
        set: &ParticleSet<T, D>,
        sides: &[MirrorSide<T>],
        tol: T,
    ) -> (Vec<SVector<T, D>>, Vec<T>) {
        let mut p = set.positions.clone();
        p.extend_from_slice(&self.ghosts.positions);
        let mut v = set.volumes.clone();
        v.extend_from_slice(&self.ghosts.volumes);
        for (x, vol) in p.iter().zip(v.iter_mut()) {
            for m in sides {
                if (x[m.axis] - m.at).abs() <= tol {
                    *vol *= T::of(2.0);
                }
            }
        }
        (p, v)
    }

    /// Scales the offset terms of each prescribed traction so that the
    /// force they exert through `op` (whose sources past the first `n` are
    /// these images) on targets of volumes `volumes` is the requested one,
    /// `area × value` along the traction's component:
    /// `Σ_I Ω_I Σ_k o_k g_Ik,n`. The image offsets are the only way the
    /// prescribed value enters the momentum equation, and near a face a few
    /// particles deep their resultant falls short of it (ARCHITECTURE.md,
    /// "Prescribed tractions"), so an unnormalised traction is a smaller
    /// load.
    pub fn normalise_tractions(&mut self, op: &Operator<T, D>, n: usize, volumes: &[T]) {
        let terms = &mut self.traction;
        let conditions = &self.conditions;
        // per image, the offset terms that act on it (few images carry any)
        let mut by_image: Vec<Vec<(usize, usize)>> = Vec::new();
        for (ci, c) in conditions.iter().enumerate() {
            for t in c.terms.clone() {
                let gi = terms[t].image as usize;
                if by_image.len() <= gi {
                    by_image.resize(gi + 1, Vec::new());
                }
                by_image[gi].push((ci, t));
            }
        }
        let mut resultant = vec![T::zero(); conditions.len()];
        for (i, &vol) in volumes.iter().enumerate() {
            let row = op.row(i);
            for k in 0..row.len() {
                let j = row.source(k);
                if j < n || j - n >= by_image.len() {
                    continue;
                }
                for &(ci, t) in &by_image[j - n] {
                    resultant[ci] +=
                        vol * terms[t].factor * row.gradients[k][conditions[ci].normal];
                }
            }
        }
        for (c, r) in conditions.iter().zip(&resultant) {
            // a resultant of the wrong sign or near zero is left as it is
            let scale = if *r > c.area * T::of(1e-3) {
                c.area / *r
            } else {
                T::one()
            };
            for t in c.terms.clone() {
                terms[t].factor *= scale;
            }
        }
    }

    /// Sets the images' offsets at time `t` from the function values.
    pub fn set_offsets(&mut self, functions: &[TimeFunction], t: f64) {
        for o in &self.traction {
            self.ghosts.stress_offset[o.image as usize][o.component as usize] = T::zero();
        }
        for o in &self.traction {
            self.ghosts.stress_offset[o.image as usize][o.component as usize] +=
                o.factor * T::of(functions[o.function as usize].eval(t));
        }
        for o in &self.velocity {
            self.ghosts.velocity_offset[o.image as usize][o.component as usize] =
                o.factor * T::of(functions[o.function as usize].eval(t));
        }
    }

    /// True when the images carry offsets that change with time.
    pub fn has_offsets(&self) -> bool {
        !self.traction.is_empty() || !self.velocity.is_empty()
    }
}

impl<T: Real, const D: usize> BoundaryPlan<T, D> {
    /// Interprets `groups` once against the particle layout: the
    /// constraints, and under [`BoundaryTreatment::Mirror`] the mirrored
    /// sides, the images of both sets within `reach` (m, per axis: the
    /// kernel support) and their offset terms, the free-face particles and
    /// the traction faces. The traction offsets still need
    /// [`BoundaryPlan::normalise_tractions`] once the operators exist.
    pub fn compile(
        groups: &[BoundaryGroup],
        particles: &Particles<T, D>,
        settings: &Settings<T>,
        reach: &SVector<T, D>,
    ) -> Result<Self, PlanError> {
        let constraints = Constraints::compile(groups, particles)?;
        let mirrored = settings.boundary_treatment == BoundaryTreatment::Mirror;
        let sides_of = if mirrored {
            side_groups(groups, particles)
        } else {
            Vec::new()
        };
        let linear = settings.free_face_image == FreeFaceImage::Linear;
        let nr = particles.real.len();
        let mut prescribed = vec![0u8; nr];
        for &(p, c, _) in &constraints.velocity {
            prescribed[p as usize] |= 1 << c;
        }
        let empty = ImagePlan {
            ghosts: Ghosts::default(),
            traction: Vec::new(),
            velocity: Vec::new(),
            conditions: Vec::new(),
        };
        let mut plan = Self {
            constraints,
            sides: mirror_sides(&sides_of, particles, linear)?,
            real: empty.clone(),
            virt: empty,
            traction_faces: sides_of
                .iter()
                .filter(|g| !g.tractions.is_empty())
                .filter_map(|g| particles.faces.iter().position(|x| x.name == g.face.name))
                .collect(),
            free_axes: Vec::new(),
            prescribed,
            tol: particles.spacing * T::of(1e-9),
        };
        plan.real =
            ImagePlan::compile("real", &particles.real, &sides_of, &plan, particles, reach)?;
        plan.virt = ImagePlan::compile(
            "virtual",
            &particles.virt,
            &sides_of,
            &plan,
            particles,
            reach,
        )?;
        for m in plan
            .sides
            .iter()
            .filter(|m| m.kind == MirrorKind::TractionFree)
        {
            plan.free_axes.resize(nr, 0u8);
            for (i, x) in particles.real.positions.iter().enumerate() {
                if (x[m.axis] - m.at).abs() <= plan.tol {
                    plan.free_axes[i] |= 1 << m.axis;
                }
            }
        }
        Ok(plan)
    }

    /// Makes each prescribed traction exert exactly the requested force
    /// through the operators: `r2v` (first step, sources the real particles
    /// and their images, targets the virtual particles) and `v2r`.
    pub fn normalise_tractions(
        &mut self,
        particles: &Particles<T, D>,
        r2v: &Operator<T, D>,
        v2r: &Operator<T, D>,
    ) {
        self.real
            .normalise_tractions(r2v, particles.real.len(), &particles.virt.volumes);
        self.virt
            .normalise_tractions(v2r, particles.virt.len(), &particles.real.volumes);
    }

    /// Sets the image offsets for one step starting at `t`: the real
    /// images' at `t` (the first step reads the real values at `tⁿ`), the
    /// virtual images' at `t + Δt/2`.
    pub fn set_offsets(&mut self, t: f64, t_mid: f64) {
        let f = &self.constraints.functions;
        self.real.set_offsets(f, t);
        self.virt.set_offsets(f, t_mid);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::settings::BoundaryTreatment;

    fn side(name: &str, conditions: Vec<Condition>) -> BoundaryGroup {
        BoundaryGroup {
            name: name.into(),
            selection: Selection::Side(name.into()),
            conditions,
        }
    }

    fn block() -> (Particles<f64, 2>, Vec<BoundaryGroup>) {
        let p = Particles::<f64, 2>::lattice(
            SVector::from([0.0, 0.0]),
            SVector::from([1.0, 1.0]),
            [5, 5],
        )
        .expect("lattice");
        let groups = vec![
            side(
                "x_min",
                vec![Condition::Symmetry {
                    normal: None,
                    velocity: Some(TimeFunction::Constant(0.5)),
                }],
            ),
            side(
                "y_min",
                vec![Condition::Symmetry {
                    normal: None,
                    velocity: None,
                }],
            ),
            side("x_max", vec![Condition::Fixed]),
            side(
                "y_max",
                vec![Condition::Traction {
                    component: 0,
                    function: TimeFunction::Constant(1e3),
                    profile: Profile::Uniform,
                }],
            ),
        ];
        (p, groups)
    }

    fn at(p: &Particles<f64, 2>, x: f64, y: f64) -> usize {
        p.real
            .positions
            .iter()
            .position(|q| (q[0] - x).abs() < 1e-12 && (q[1] - y).abs() < 1e-12)
            .expect("particle")
    }

    #[test]
    fn the_plan_reads_each_group_once_into_sides_images_and_masks() {
        let (p, groups) = block();
        let reach = SVector::from([0.5, 0.5]);
        let s = Settings::<f64>::default();
        let plan = BoundaryPlan::compile(&groups, &p, &s, &reach).expect("plan");
        let kinds: Vec<_> = plan
            .sides
            .iter()
            .map(|m| (m.axis, m.side, m.kind))
            .collect();
        assert_eq!(
            kinds,
            vec![
                (0, 0, MirrorKind::Symmetry),
                (1, 0, MirrorKind::Symmetry),
                (0, 1, MirrorKind::NoSlip),
                (1, 1, MirrorKind::TractionFree),
            ]
        );
        let y_max = p.faces.iter().position(|f| f.name == "y_max");
        assert_eq!(plan.traction_faces, vec![y_max.expect("face")]);
        assert_eq!(plan.free_axes[at(&p, 1.0, 0.5)], 0);
        assert_eq!(plan.free_axes[at(&p, 0.5, 1.0)], 0b10);
        assert_eq!(plan.free_axes[at(&p, 0.0, 1.0)], 0b10);
        assert_eq!(plan.free_axes[at(&p, 0.5, 0.5)], 0);
        assert_eq!(plan.prescribed[at(&p, 0.0, 0.5)], 0b01);
        assert_eq!(plan.prescribed[at(&p, 0.5, 0.0)], 0b10);
        assert_eq!(plan.prescribed[at(&p, 1.0, 0.5)], 0b11);
        assert_eq!(plan.prescribed[at(&p, 0.5, 1.0)], 0);
        for images in [&plan.real, &plan.virt] {
            assert!(!images.ghosts.is_empty());
            assert!(!images.traction.is_empty());
            assert!(images.velocity.iter().all(|o| o.component == 0));
            assert!(images.velocity.iter().all(|o| o.factor.abs() == 2.0));
        }
        // the moving plane's offsets: 2 v̄ on the images across it
        let mut plan = plan;
        plan.set_offsets(0.0, 0.0);
        for o in &plan.real.velocity {
            let off = plan.real.ghosts.velocity_offset[o.image as usize][0];
            assert_eq!(off, o.factor * 0.5);
        }
    }

    #[test]
    fn the_direct_treatment_has_constraints_but_no_images() {
        let (p, groups) = block();
        let s = Settings::<f64> {
            boundary_treatment: BoundaryTreatment::Direct,
            ..Default::default()
        };
        let plan =
            BoundaryPlan::compile(&groups, &p, &s, &SVector::from([0.5, 0.5])).expect("plan");
        assert!(plan.sides.is_empty() && plan.real.ghosts.is_empty());
        assert!(!plan.real.has_offsets() && plan.traction_faces.is_empty());
        assert!(!plan.constraints.velocity.is_empty());
    }

    #[test]
    fn a_side_mirrored_two_ways_is_an_error() {
        let (p, mut groups) = block();
        groups[2]
            .conditions
            .push(Condition::TractionFree { normal: None });
        let e = BoundaryPlan::compile(
            &groups,
            &p,
            &Settings::default(),
            &SVector::from([0.5, 0.5]),
        )
        .expect_err("conflict");
        assert_eq!(
            e,
            PlanError::MirrorConflict {
                side: "x_max".into(),
                first: MirrorKind::NoSlip,
                second: MirrorKind::TractionFree,
            }
        );
        let m = e.to_string();
        assert!(
            m.contains("x_max") && m.contains("fixed") && m.contains("traction_free"),
            "{m}"
        );
    }
}
