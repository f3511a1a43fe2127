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
}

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

    /// Images of `positions`/`volumes` across `sides` within `reach` (m, per
    /// normal axis: the support radius along that axis) of them. Particles on a side (closer than `tol`) are their own image and
    /// get none across it.
    pub fn build(
        positions: &[SVector<T, D>],
        volumes: &[T],
        sides: &[MirrorSide<T>],
        reach: &SVector<T, D>,
        tol: T,
    ) -> Self {
        let mut g = Self::default();
        if sides.is_empty() {
            return g;
        }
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
                    let mut p = *x;
                    let mut vs = SVector::<T, D>::repeat(T::one());
                    let mut ss = Sym3::<T>::repeat(T::one());
                    let mut bits = 0u8;
                    for (si, s) in &picks {
                        bits |= 1 << si;
                        p[s.axis] = T::of(2.0) * s.at - p[s.axis];
                        let (v, st) = parity::<T, D>(s.axis, s.kind);
                        vs.component_mul_assign(&v);
                        ss.component_mul_assign(&st);
                    }
                    g.positions.push(p);
                    g.volumes.push(volumes[i]);
                    g.parent.push(i as u32);
                    g.velocity_sign.push(vs);
                    g.stress_sign.push(ss);
                    g.crossed.push(bits);
                    g.stress_offset.push(Sym3::zeros());
                    g.velocity_offset.push(SVector::zeros());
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
        g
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
            },
            MirrorSide {
                axis: 1,
                side: 0,
                at: 0.0,
                kind: MirrorKind::TractionFree,
            },
        ];
        let p = [
            SVector::<f64, 2>::new(0.1, 0.1),
            SVector::<f64, 2>::new(0.0, 0.1),
            SVector::<f64, 2>::new(5.0, 5.0),
        ];
        let g = Ghosts::build(&p, &[1.0, 1.0, 1.0], &sides, &SVector::repeat(0.5), 1e-9);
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
}
