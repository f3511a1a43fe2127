//! Mirror (ghost) particles across symmetry, traction-free and fixed sides.
//!
//! With the conditions imposed on the boundary particles only, the 2D scheme
//! has growing modes along every symmetry or traction-free edge (measured in
//! `../shared/notes/method.md`, "Stability in 2D", and by
//! `tsph_core::stability`). Mirroring the particles within the support
//! radius of such a side across it, each field with the sign the side's
//! symmetry gives it, closes the operators with a symmetric support. The
//! conditions are still imposed on the boundary particles afterwards, so
//! prescribed values stay exact.
//!
//! Parities for a reflection across a side with normal axis `n`:
//!
//! | field | symmetry | traction free | no-slip wall |
//! | --- | --- | --- | --- |
//! | `v_n` | odd | even | odd |
//! | `v_t` | even | even | odd |
//! | `σ_nn` | even | odd | even |
//! | `σ_nt` | odd | odd | even |
//! | `σ_tt`, `σ_zz` | even | even | even |
//!
//! At a corner of two mirrored sides the image across both carries the
//! product of the two parities. A body thinner than the support gets one
//! image across each of its sides, never images of images along one axis.
//!
//! ## Linear continuation across free faces
//!
//! The even image of a traction-free face is not the field's continuation:
//! in bending `v_t` and `σ_tt` are linear across the depth and do not
//! vanish at the face, so their even images give `∂v_t/∂n = ∂σ_tt/∂n = 0`
//! there, and a beam a few particles deep comes out far too soft (the
//! first-order deficit measured on the cantilever). With
//! [`MirrorSide::linear`] every component is continued *odd about its face
//! value*: `f(x̃) = 2 f(x_f) − f(x)`, `x̃` the image of `x` and `x_f` their
//! common foot on the face. The face value is zero for the odd components
//! (`σ_nn`, `σ_nt`, or the prescribed traction through the stress offset),
//! and for the even ones it is read from the set itself: the particle at the
//! foot when there is one (the real lattice's face row), else the linear
//! extrapolation along the normal from the two nearest particles with the
//! same tangential coordinates (the virtual lattice's cell centres,
//! weights `(d₂, −d₁)/(d₂ − d₁)`). Constant and linear fields are then
//! continued exactly, so the corrected operators stay exact for them at
//! the face too. Each image's value is `s ⊙ f(parent) + Σ c_k ⊙ f(anchor_k)`
//! ([`Ghosts::anchors`]); at corners the reflections compose term by term.

use crate::state::StressArray;
use tsph_kernels::Real;
use tsph_kernels::nalgebra::SVector;
use tsph_materials::{Sym3, voigt_index};

/// The symmetry type of a mirrored side.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MirrorKind {
    /// Symmetry plane: `v_n` and `σ_nt` odd.
    Symmetry,
    /// Traction-free face: `σ_nn` and `σ_nt` odd.
    TractionFree,
    /// No-slip wall (a `fixed` side): every velocity component odd, every
    /// stress component even, the image of a rigid wall (exact for plane
    /// waves at normal incidence, P and S alike).
    NoSlip,
}

/// A mirrored side of the lattice box.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MirrorSide<T> {
    /// Normal axis.
    pub axis: usize,
    /// 0 = the `min` side, 1 = the `max` side.
    pub side: usize,
    /// Coordinate of the side (m).
    pub at: T,
    /// Its type.
    pub kind: MirrorKind,
    /// Continue every component odd about its face value (see the module
    /// docs, "Linear continuation") instead of reflecting with the parities
    /// of `kind`. Only used for [`MirrorKind::TractionFree`] sides.
    pub linear: bool,
}

/// One anchor term of an image's value: `velocity ⊙ v[index]` and
/// `stress ⊙ σ[index]` are added to the signed parent value.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Anchor<T, const D: usize> {
    /// Particle of the same set.
    pub index: u32,
    /// Coefficient per velocity component.
    pub velocity: SVector<T, D>,
    /// Coefficient per stress component (Voigt).
    pub stress: Sym3<T>,
}

/// Why linear-continuation images cannot be built.
#[derive(Clone, Debug, PartialEq)]
pub struct AnchorError {
    /// The particle whose foot on the face could not be read.
    pub particle: usize,
    /// The normal axis of the face.
    pub axis: usize,
}

impl std::fmt::Display for AnchorError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "particle {} has no face value on the linearly continued side normal to axis {}: \
             it needs a particle of its set on the face or two with its tangential coordinates \
             (a lattice); use the parity images (free_face_image = \"parity\") for scattered sets",
            self.particle, self.axis
        )
    }
}

impl std::error::Error for AnchorError {}

/// Ghost images of one particle set.
#[derive(Clone, Debug)]
pub struct Ghosts<T, const D: usize> {
    /// Image positions (m).
    pub positions: Vec<SVector<T, D>>,
    /// Volumes (the parent's, mᴰ).
    pub volumes: Vec<T>,
    /// Parent particle of each image.
    pub parent: Vec<u32>,
    /// ±1 per velocity component.
    pub velocity_sign: Vec<SVector<T, D>>,
    /// ±1 per stress component (Voigt).
    pub stress_sign: Vec<Sym3<T>>,
    /// The sides (bits, indices into the `sides` given to
    /// [`Ghosts::build`]) each image was reflected across.
    pub crossed: Vec<u8>,
    /// Added to the signed parent stress of each image (Pa): across a side
    /// with a prescribed traction `t̄` the image of `σ_nt` is `2 t̄ − σ_nt`,
    /// odd about the prescribed value. Zero without prescribed tractions;
    /// set by the solver every step.
    pub stress_offset: Vec<Sym3<T>>,
    /// Added to the signed parent velocity of each image (m/s): across a
    /// symmetry plane that moves with a prescribed normal velocity `v̄` the
    /// image of `v_n` is `2 v̄ − v_n`, odd about the plane's velocity. Zero
    /// for fixed planes; set by the solver every step.
    pub velocity_offset: Vec<SVector<T, D>>,
    /// The anchor terms of image `k` are
    /// `anchors[anchor_start[k]..anchor_start[k + 1]]`; empty unless the
    /// image crossed a linearly continued side. Empty vector (no entry per
    /// image) when no image has anchors.
    pub anchor_start: Vec<u32>,
    /// Anchor terms (see [`Anchor`]).
    pub anchors: Vec<Anchor<T, D>>,
}

impl<T: Real, const D: usize> Default for Ghosts<T, D> {
    fn default() -> Self {
        Self {
            positions: Vec::new(),
            volumes: Vec::new(),
            parent: Vec::new(),
            velocity_sign: Vec::new(),
            stress_sign: Vec::new(),
            crossed: Vec::new(),
            stress_offset: Vec::new(),
            velocity_offset: Vec::new(),
            anchor_start: Vec::new(),
            anchors: Vec::new(),
        }
    }
}

impl<T: Real, const D: usize> Ghosts<T, D> {
    /// Number of images.
    pub fn len(&self) -> usize {
        self.parent.len()
    }
    /// True when there is none.
    pub fn is_empty(&self) -> bool {
        self.parent.is_empty()
    }

    /// The bytes an operator pass over every image reads (parents, signs,
    /// offsets and anchors; not the positions and volumes, which only the
    /// operator build reads).
    pub fn bytes_read(&self) -> usize {
        use std::mem::size_of_val;
        size_of_val(self.parent.as_slice())
            + size_of_val(self.velocity_sign.as_slice())
            + size_of_val(self.stress_sign.as_slice())
            + size_of_val(self.velocity_offset.as_slice())
            + size_of_val(self.stress_offset.as_slice())
            + size_of_val(self.anchor_start.as_slice())
            + size_of_val(self.anchors.as_slice())
    }

    /// The anchor terms of image `k` (empty for plain parity images).
    #[inline(always)]
    pub fn anchors_of(&self, k: usize) -> &[Anchor<T, D>] {
        if self.anchor_start.is_empty() {
            &[]
        } else {
            &self.anchors[self.anchor_start[k] as usize..self.anchor_start[k + 1] as usize]
        }
    }

    /// The velocity of image `k` given the velocities of its set (m/s).
    #[inline(always)]
    pub fn velocity(&self, k: usize, vel: &[SVector<T, D>]) -> SVector<T, D> {
        self.vector(k, vel) + self.velocity_offset[k]
    }

    /// The stress of image `k` given the stresses of its set (Pa).
    #[inline(always)]
    pub fn stress(&self, k: usize, sig: &StressArray<T, D>) -> Sym3<T> {
        self.tensor(k, sig) + self.stress_offset[k]
    }

    /// The image `k` of a vector field of the set, without offsets (body
    /// forces: the velocity's rule).
    #[inline(always)]
    pub fn vector(&self, k: usize, f: &[SVector<T, D>]) -> SVector<T, D> {
        let mut out = f[self.parent[k] as usize].component_mul(&self.velocity_sign[k]);
        for a in self.anchors_of(k) {
            out += f[a.index as usize].component_mul(&a.velocity);
        }
        out
    }

    /// The image `k` of a stress-like field of the set, without offsets
    /// (viscoplastic sources: the stress's rule).
    #[inline(always)]
    pub fn tensor(&self, k: usize, f: &StressArray<T, D>) -> Sym3<T> {
        let mut out = f
            .get(self.parent[k] as usize)
            .component_mul(&self.stress_sign[k]);
        for a in self.anchors_of(k) {
            out += f.get(a.index as usize).component_mul(&a.stress);
        }
        out
    }

    /// Images of `positions`/`volumes` across `sides` within `reach` (m, per
    /// normal axis: the support radius along that axis) of them. Particles
    /// on a side (closer than `tol`) are their own image and get none across
    /// it. Fails only when a linearly continued side finds no face value
    /// for a particle (see [`AnchorError`]).
    pub fn build(
        positions: &[SVector<T, D>],
        volumes: &[T],
        sides: &[MirrorSide<T>],
        reach: &SVector<T, D>,
        tol: T,
    ) -> Result<Self, AnchorError> {
        let mut g = Self::default();
        if sides.is_empty() {
            return Ok(g);
        }
        let feet: Vec<Option<Feet<T>>> = sides
            .iter()
            .map(|s| {
                (s.linear && s.kind == MirrorKind::TractionFree)
                    .then(|| Feet::new(positions, s, tol))
            })
            .collect();
        let linear = feet.iter().any(Option::is_some);
        if linear {
            g.anchor_start.push(0);
        }
        // (particle, velocity coefficient, stress coefficient) of the value
        // being composed; reused per image
        let mut terms: Terms<T, D> = Vec::new();
        let mut next: Terms<T, D> = Vec::new();
        for (i, x) in positions.iter().enumerate() {
            // per axis: the reflections available (none always is), as (index into `sides`, side)
            type Options<'a, T> = Vec<Vec<Option<(usize, &'a MirrorSide<T>)>>>;
            let mut options: Options<'_, T> = vec![vec![None]; D];
            for (si, s) in sides.iter().enumerate() {
                let d = (x[s.axis] - s.at).abs();
                if d > tol && d < reach[s.axis] {
                    options[s.axis].push(Some((si, s)));
                }
            }
            let mut idx = [0usize; 3];
            loop {
                let picks: Vec<(usize, &MirrorSide<T>)> =
                    (0..D).filter_map(|d| options[d][idx[d]]).collect();
                if !picks.is_empty() {
                    let (p, bits) = compose(i, x, &picks, &feet, &mut terms, &mut next)?;
                    g.push_image(i, p, bits, volumes[i], &terms, linear);
                }
                // odometer over the per-axis options
                let mut d = 0;
                loop {
                    if d == D {
                        break;
                    }
                    idx[d] += 1;
                    if idx[d] < options[d].len() {
                        break;
                    }
                    idx[d] = 0;
                    d += 1;
                }
                if d == D {
                    break;
                }
            }
        }
        Ok(g)
    }

    /// Appends the image of particle `i` at `p` that crossed the sides
    /// `bits`, its value the composed `terms`: the parent's own term (first
    /// for the parent) becomes the sign, the rest anchors, repeated
    /// particles merged.
    fn push_image(
        &mut self,
        i: usize,
        p: SVector<T, D>,
        bits: u8,
        volume: T,
        terms: &Terms<T, D>,
        linear: bool,
    ) {
        let mut vs = SVector::<T, D>::zeros();
        let mut ss = Sym3::<T>::zeros();
        let first = self.anchors.len();
        for &(q, cv, cs) in terms {
            if q == i {
                vs += cv;
                ss += cs;
            } else if let Some(a) = self.anchors[first..]
                .iter_mut()
                .find(|a| a.index as usize == q)
            {
                a.velocity += cv;
                a.stress += cs;
            } else {
                self.anchors.push(Anchor {
                    index: q as u32,
                    velocity: cv,
                    stress: cs,
                });
            }
        }
        if linear {
            self.anchor_start.push(self.anchors.len() as u32);
        }
        self.positions.push(p);
        self.volumes.push(volume);
        self.parent.push(i as u32);
        self.velocity_sign.push(vs);
        self.stress_sign.push(ss);
        self.crossed.push(bits);
        self.stress_offset.push(Sym3::zeros());
        self.velocity_offset.push(SVector::zeros());
    }
}

/// The terms of an image's value being composed: (particle, velocity
/// coefficient, stress coefficient).
type Terms<T, const D: usize> = Vec<(usize, SVector<T, D>, Sym3<T>)>;

/// Composes the reflections `picks` of particle `i` at `x` (in axis order):
/// the image position and the sides crossed (bits), the value's terms in
/// `terms` (`next` is scratch).
fn compose<T: Real, const D: usize>(
    i: usize,
    x: &SVector<T, D>,
    picks: &[(usize, &MirrorSide<T>)],
    feet: &[Option<Feet<T>>],
    terms: &mut Terms<T, D>,
    next: &mut Terms<T, D>,
) -> Result<(SVector<T, D>, u8), AnchorError> {
    let mut p = *x;
    let mut bits = 0u8;
    terms.clear();
    terms.push((i, SVector::repeat(T::one()), Sym3::repeat(T::one())));
    for (si, s) in picks {
        bits |= 1 << si;
        p[s.axis] = T::of(2.0) * s.at - p[s.axis];
        let (v, st) = parity::<T, D>(s.axis, s.kind);
        match &feet[*si] {
            None => {
                for t in terms.iter_mut() {
                    t.1.component_mul_assign(&v);
                    t.2.component_mul_assign(&st);
                }
            }
            Some(feet) => {
                // f(x̃) = 2 f_even(x_f) − f(x): every term flips, and each
                // even component gains the face value at the term's foot
                let even_v = v.map(|c| if c > T::zero() { T::of(2.0) } else { T::zero() });
                let even_s = st.map(|c| if c > T::zero() { T::of(2.0) } else { T::zero() });
                next.clear();
                for &(q, cv, cs) in terms.iter() {
                    next.push((q, -cv, -cs));
                    for &(a, w) in feet.of(q).ok_or(AnchorError {
                        particle: q,
                        axis: s.axis,
                    })? {
                        next.push((
                            a,
                            cv.component_mul(&even_v) * w,
                            cs.component_mul(&even_s) * w,
                        ));
                    }
                }
                std::mem::swap(terms, next);
            }
        }
    }
    Ok((p, bits))
}

/// The face values of a linearly continued side: per particle, the
/// particles and weights whose sum is the field at its foot.
struct Feet<T> {
    of: Vec<Option<Vec<(usize, T)>>>,
}

impl<T: Real> Feet<T> {
    fn new<const D: usize>(positions: &[SVector<T, D>], side: &MirrorSide<T>, tol: T) -> Self {
        // columns of particles sharing the tangential coordinates, found by
        // sorting on them (tolerance `tol`); a hash map on rounded keys would
        // split columns that straddle a rounding boundary
        let key = |i: usize| -> Vec<T> {
            (0..D)
                .filter(|&d| d != side.axis)
                .map(|d| positions[i][d])
                .collect()
        };
        let mut order: Vec<usize> = (0..positions.len()).collect();
        order.sort_by(|&a, &b| {
            let (ka, kb) = (key(a), key(b));
            for (x, y) in ka.iter().zip(kb.iter()) {
                if (*x - *y).abs() > tol {
                    return x.partial_cmp(y).unwrap_or(std::cmp::Ordering::Equal);
                }
            }
            std::cmp::Ordering::Equal
        });
        let same = |a: usize, b: usize| {
            key(a)
                .iter()
                .zip(key(b).iter())
                .all(|(x, y)| (*x - *y).abs() <= tol)
        };
        let mut of = vec![None; positions.len()];
        let mut start = 0;
        while start < order.len() {
            let mut end = start + 1;
            while end < order.len() && same(order[start], order[end]) {
                end += 1;
            }
            let mut column: Vec<(T, usize)> = order[start..end]
                .iter()
                .map(|&i| ((positions[i][side.axis] - side.at).abs(), i))
                .collect();
            column.sort_by(|a, b| a.0.partial_cmp(&b.0).unwrap_or(std::cmp::Ordering::Equal));
            let foot = match column.as_slice() {
                [(d1, i1), ..] if *d1 <= tol => Some(vec![(*i1, T::one())]),
                [(d1, i1), (d2, i2), ..] if *d2 - *d1 > tol => {
                    let w = T::one() / (*d2 - *d1);
                    Some(vec![(*i1, *d2 * w), (*i2, -*d1 * w)])
                }
                _ => None,
            };
            for &(_, i) in &column {
                of[i] = foot.clone();
            }
            start = end;
        }
        Self { of }
    }

    fn of(&self, i: usize) -> Option<&[(usize, T)]> {
        self.of[i].as_deref()
    }
}

/// The velocity and stress signs of a reflection across a side with normal
/// `axis` of type `kind` (see the module table).
pub fn parity<T: Real, const D: usize>(axis: usize, kind: MirrorKind) -> (SVector<T, D>, Sym3<T>) {
    let mut v = SVector::<T, D>::repeat(T::one());
    if kind == MirrorKind::Symmetry {
        v[axis] = -T::one();
    }
    if kind == MirrorKind::NoSlip {
        return (SVector::repeat(-T::one()), Sym3::repeat(T::one()));
    }
    let mut s = Sym3::<T>::repeat(T::one());
    for i in 0..3 {
        for j in i..3 {
            let count = usize::from(i == axis) + usize::from(j == axis);
            let odd = match count {
                1 => true,
                2 => kind == MirrorKind::TractionFree,
                _ => false,
            };
            if odd {
                s[voigt_index(i, j)] = -T::one();
            }
        }
    }
    (v, s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parities_follow_the_table() {
        let (v, s) = parity::<f64, 2>(1, MirrorKind::Symmetry);
        assert_eq!(v.as_slice(), &[1.0, -1.0]);
        // [xx, yy, zz, yz, xz, xy]
        assert_eq!(s.as_slice(), &[1.0, 1.0, 1.0, -1.0, 1.0, -1.0]);
        let (v, s) = parity::<f64, 2>(0, MirrorKind::TractionFree);
        assert_eq!(v.as_slice(), &[1.0, 1.0]);
        assert_eq!(s.as_slice(), &[-1.0, 1.0, 1.0, 1.0, -1.0, -1.0]);
    }

    #[test]
    fn corner_images_carry_both_parities() {
        let sides = [
            MirrorSide {
                axis: 0,
                side: 0,
                at: 0.0,
                kind: MirrorKind::Symmetry,
                linear: false,
            },
            MirrorSide {
                axis: 1,
                side: 0,
                at: 0.0,
                kind: MirrorKind::TractionFree,
                linear: false,
            },
        ];
        let p = [
            SVector::<f64, 2>::new(0.1, 0.1),
            SVector::<f64, 2>::new(0.0, 0.1),
            SVector::<f64, 2>::new(5.0, 5.0),
        ];
        let g = Ghosts::build(&p, &[1.0, 1.0, 1.0], &sides, &SVector::repeat(0.5), 1e-9).unwrap();
        // the first: x image, y image, corner image; the second (on x = 0):
        // only its y image; the third is out of reach
        assert_eq!(g.len(), 4);
        assert_eq!(g.parent, vec![0, 0, 0, 1]);
        let corner = g
            .positions
            .iter()
            .position(|x| x[0] < 0.0 && x[1] < 0.0)
            .unwrap();
        assert_eq!(g.velocity_sign[corner].as_slice(), &[-1.0, 1.0]);
        // σxy: odd across both → even
        assert_eq!(g.stress_sign[corner][5], 1.0);
        // σyy: odd across the free side only
        assert_eq!(g.stress_sign[corner][1], -1.0);
    }

    /// A traction-free side y = 0 with linear-continuation images.
    fn linear_bottom() -> MirrorSide<f64> {
        MirrorSide {
            axis: 1,
            side: 0,
            at: 0.0,
            kind: MirrorKind::TractionFree,
            linear: true,
        }
    }

    /// The real lattice (face rows on the sides) and its cell centres.
    fn lattice_and_centres() -> (Vec<SVector<f64, 2>>, Vec<SVector<f64, 2>>) {
        let mut real = Vec::new();
        let mut virt = Vec::new();
        for j in 0..4 {
            for i in 0..6 {
                real.push(SVector::<f64, 2>::new(0.2 * i as f64, 0.25 * j as f64));
                if i < 5 && j < 3 {
                    virt.push(SVector::<f64, 2>::new(
                        0.2 * i as f64 + 0.1,
                        0.25 * j as f64 + 0.125,
                    ));
                }
            }
        }
        (real, virt)
    }

    #[test]
    fn linear_images_continue_linear_fields_exactly_corners_included() {
        let sides: Vec<MirrorSide<f64>> = [(0, 0, 0.0), (0, 1, 1.0), (1, 0, 0.0), (1, 1, 0.75)]
            .iter()
            .map(|&(axis, side, at)| MirrorSide {
                axis,
                side,
                at,
                kind: MirrorKind::TractionFree,
                linear: true,
            })
            .collect();
        let (real, virt) = lattice_and_centres();
        let v = |x: &SVector<f64, 2>| {
            SVector::<f64, 2>::new(
                0.3 + 1.7 * x[0] - 0.4 * x[1],
                -1.1 + 0.2 * x[0] + 2.3 * x[1],
            )
        };
        // velocities and σzz are even across every free face: any linear
        // field continues exactly; the odd components are checked below
        let szz = |x: &SVector<f64, 2>| 5.0 - 3.0 * x[0] + 7.0 * x[1];
        for set in [&real, &virt] {
            let vol = vec![1.0; set.len()];
            let g = Ghosts::build(
                set,
                &vol,
                &sides,
                &SVector::<f64, 2>::from([0.45, 0.55]),
                1e-9,
            )
            .unwrap();
            assert!(!g.is_empty());
            let vel: Vec<_> = set.iter().map(v).collect();
            let sig: Vec<Sym3<f64>> = set
                .iter()
                .map(|x| {
                    let mut s = Sym3::zeros();
                    s[2] = szz(x);
                    s
                })
                .collect();
            let sig = StressArray::<f64, 2>::from_tensors(&sig).unwrap();
            let mut corners = 0;
            for k in 0..g.len() {
                let x = g.positions[k];
                let dv = (g.velocity(k, &vel) - v(&x)).norm();
                assert!(dv < 1e-12, "image {k} at {x:?}: velocity off by {dv}");
                let ds = (g.stress(k, &sig)[2] - szz(&x)).abs();
                assert!(ds < 1e-12, "image {k} at {x:?}: σzz off by {ds}");
                if g.crossed[k].count_ones() == 2 {
                    corners += 1;
                }
            }
            assert!(corners > 0);
        }
    }

    #[test]
    fn linear_images_flip_the_odd_components_about_zero() {
        let sides = [linear_bottom()];
        let (_, virt) = lattice_and_centres();
        let vol = vec![1.0; virt.len()];
        let g = Ghosts::build(
            &virt,
            &vol,
            &sides,
            &SVector::<f64, 2>::from([0.45, 0.3]),
            1e-9,
        )
        .unwrap();
        // σyy and σxy odd across y = 0: the image is minus the parent's value
        let sig: Vec<Sym3<f64>> = virt
            .iter()
            .map(|x| Sym3::from_column_slice(&[1.0, 2.0 + x[1], 3.0, 0.0, 0.0, -4.0 * x[1]]))
            .collect();
        let sig = StressArray::<f64, 2>::from_tensors(&sig).unwrap();
        for k in 0..g.len() {
            let p = g.parent[k] as usize;
            let s = g.stress(k, &sig);
            assert!((s[1] + sig.get(p)[1]).abs() < 1e-12);
            assert!((s[5] + sig.get(p)[5]).abs() < 1e-12);
        }
    }

    #[test]
    fn linear_images_need_lattice_columns() {
        let sides = [linear_bottom()];
        // a lone particle off the face: no face value to continue through
        let p = [
            SVector::<f64, 2>::new(0.1, 0.1),
            SVector::<f64, 2>::new(0.3, 0.0),
        ];
        let e = Ghosts::build(&p, &[1.0, 1.0], &sides, &SVector::repeat(0.5), 1e-9).unwrap_err();
        assert_eq!(e.particle, 0);
        assert!(e.to_string().contains("free_face_image"));
    }
}
