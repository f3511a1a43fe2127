//! The state carried by the real particles between steps, and the compact
//! storage of stress-like arrays.

use rayon::prelude::*;
use tsph_kernels::Real;
use tsph_kernels::nalgebra::SVector;
use tsph_materials::{StressState, Sym3, VOIGT_NAMES};

/// The Voigt components ([`tsph_materials::voigt_index`]) the widest stress
/// state of dimension `D` carries, in storage order: the bar's uniaxial
/// stress `σ_xx` alone; in 2D plane strain's `σ_xx, σ_yy, σ_zz, σ_xy` (it
/// needs the out-of-plane `σ_zz` for the Von Mises invariant); in 3D all
/// six. Plane stress stores one fewer ([`StressLayout`]). Every other
/// component is zero by construction: the flux and the sources are stress
/// rates [`tsph_materials::StressState::stress_rate`] sets only on these.
pub const fn stored_components<const D: usize>() -> &'static [usize] {
    match D {
        1 => &[0],
        2 => &[0, 1, 2, 5],
        _ => &[0, 1, 2, 3, 4, 5],
    }
}

/// The Voigt components plane stress stores (`σ_xx, σ_yy, σ_xy`: its
/// `σ_zz` is zero): [`StressLayout::stored`] in 2D plane stress, and the
/// storage slots of the interior rows' sums.
pub(crate) const PLANE_STRESS_COMPONENTS: &[usize] = &[0, 1, 5];

/// Which Voigt components a stress-like array of dimension `D` stores per
/// particle: those of its stress state. In 1D and 3D the dimension fixes
/// them ([`stored_components`]); in 2D plane strain stores `σ_xx, σ_yy,
/// σ_zz, σ_xy` and plane stress, whose `σ_zz` is zero, `σ_xx, σ_yy, σ_xy`.
/// The choice is made once per solver and read per particle: in 1D and 3D
/// it folds away at compile time, in 2D it is one predictable branch.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct StressLayout<const D: usize> {
    /// 2D only: `σ_zz` is not stored (plane stress).
    without_zz: bool,
}

impl<const D: usize> StressLayout<D> {
    /// The dimension's widest layout ([`stored_components`]): what
    /// [`StressArray::zeros`] and a checkpoint's tensors load into.
    pub const WIDEST: Self = Self { without_zz: false };

    /// The layout of a stress state of dimension `D`: plane stress drops
    /// `σ_zz` in 2D; every other state stores [`stored_components`].
    pub fn of(state: StressState) -> Self {
        Self {
            without_zz: D == 2 && state == StressState::PlaneStress,
        }
    }

    /// True for plane stress in 2D (`σ_zz` not stored); always false in
    /// 1D and 3D.
    #[inline(always)]
    pub fn plane_stress(self) -> bool {
        D == 2 && self.without_zz
    }

    /// The stored components, in storage order.
    #[inline(always)]
    pub fn stored(self) -> &'static [usize] {
        if D == 2 && self.without_zz {
            PLANE_STRESS_COMPONENTS
        } else {
            stored_components::<D>()
        }
    }

    /// The number of stored components per particle.
    #[inline(always)]
    pub fn stride(self) -> usize {
        if D == 2 && self.without_zz {
            3
        } else {
            stored_components::<D>().len()
        }
    }

    /// The tensor of one particle's stored components (zero in the others).
    #[inline(always)]
    pub fn load<T: Real>(self, slot: &[T]) -> Sym3<T> {
        let mut s = Sym3::<T>::zeros();
        if D == 2 && self.without_zz {
            let slot = &slot[..3];
            (s[0], s[1], s[5]) = (slot[0], slot[1], slot[2]);
        } else {
            let stored = stored_components::<D>();
            let slot = &slot[..stored.len()];
            for (c, &k) in stored.iter().enumerate() {
                s[k] = slot[c];
            }
        }
        s
    }

    /// Writes the stored components of `s` into one particle's slot.
    #[inline(always)]
    pub fn store<T: Real>(self, slot: &mut [T], s: &Sym3<T>) {
        if D == 2 && self.without_zz {
            let slot = &mut slot[..3];
            (slot[0], slot[1], slot[2]) = (s[0], s[1], s[5]);
        } else {
            let stored = stored_components::<D>();
            let slot = &mut slot[..stored.len()];
            for (c, &k) in stored.iter().enumerate() {
                slot[c] = s[k];
            }
        }
    }
}

/// A stress-like array (stress in Pa, stress sources in Pa/s) of one set of
/// particles, stored as the components its stress state carries
/// ([`StressLayout`]): one `T` per component and particle, particle by
/// particle. Read and written as whole [`Sym3`] tensors, the components it
/// does not store reading as zero, so the arithmetic is that of six
/// components and the results are bit-identical to them; the bytes a step
/// moves per particle for it are 1/6 (1D), 3/6 (plane stress), 4/6 (plane
/// strain) of six.
#[derive(Clone, Debug)]
pub struct StressArray<T, const D: usize> {
    data: Vec<T>,
    layout: StressLayout<D>,
}

/// Equal when they hold the same tensors, whatever their layouts (a
/// checkpoint's tensors load into the widest layout; a plane-stress
/// solver's are in three components).
impl<T: Real, const D: usize> PartialEq for StressArray<T, D> {
    fn eq(&self, other: &Self) -> bool {
        if self.layout == other.layout {
            self.data == other.data
        } else {
            self.len() == other.len() && self.iter().eq(other.iter())
        }
    }
}

impl<T: Real, const D: usize> StressArray<T, D> {
    /// A zero field of `n` particles in the dimension's widest layout.
    pub fn zeros(n: usize) -> Self {
        Self::zeros_in(n, StressLayout::WIDEST)
    }

    /// A zero field of `n` particles in `layout`.
    pub fn zeros_in(n: usize, layout: StressLayout<D>) -> Self {
        Self {
            data: vec![T::zero(); n * layout.stride()],
            layout,
        }
    }

    /// The field of the tensors `t` in the widest layout, or the first
    /// particle and component name where a tensor has a non-zero component
    /// the dimension does not carry.
    pub fn from_tensors(t: &[Sym3<T>]) -> Result<Self, (usize, &'static str)> {
        Self::collect_in(StressLayout::WIDEST, t.len(), t.iter().copied())
    }

    /// The same tensors in `layout`, or the first particle and component
    /// name that `layout` cannot hold (a non-zero `σ_zz` for plane stress).
    pub fn in_layout(self, layout: StressLayout<D>) -> Result<Self, (usize, &'static str)> {
        if layout == self.layout {
            return Ok(self);
        }
        Self::collect_in(layout, self.len(), self.iter())
    }

    /// The `n` tensors `t` in `layout`, or the first particle and component
    /// name where a tensor has a non-zero component `layout` does not store.
    fn collect_in(
        layout: StressLayout<D>,
        n: usize,
        t: impl Iterator<Item = Sym3<T>>,
    ) -> Result<Self, (usize, &'static str)> {
        let mut f = Self::zeros_in(n, layout);
        let stored = layout.stored();
        for (i, s) in t.enumerate() {
            if let Some(k) = (0..6).find(|k| !stored.contains(k) && s[*k] != T::zero()) {
                return Err((i, VOIGT_NAMES[k]));
            }
            f.set(i, &s);
        }
        Ok(f)
    }

    /// The layout: which components are stored.
    #[inline(always)]
    pub fn layout(&self) -> StressLayout<D> {
        self.layout
    }

    /// The number of stored components per particle.
    #[inline(always)]
    pub fn stride(&self) -> usize {
        self.layout.stride()
    }

    /// Number of particles.
    #[inline]
    pub fn len(&self) -> usize {
        self.data.len() / self.stride()
    }

    /// True for a field of no particle.
    #[inline]
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// The tensor of particle `i` (zero in the components not stored).
    #[inline(always)]
    pub fn get(&self, i: usize) -> Sym3<T> {
        let stride = self.stride();
        self.layout.load(&self.data[i * stride..])
    }

    /// Stores the carried components of `s` as particle `i`'s tensor.
    #[inline(always)]
    pub fn set(&mut self, i: usize, s: &Sym3<T>) {
        let stride = self.stride();
        self.layout.store(&mut self.data[i * stride..], s);
    }

    /// Component `k` (Voigt) of particle `i`: zero where not stored.
    #[inline]
    pub fn component(&self, i: usize, k: usize) -> T {
        match self.layout.stored().iter().position(|&c| c == k) {
            Some(c) => self.data[i * self.stride() + c],
            None => T::zero(),
        }
    }

    /// Sets component `k` (Voigt) of particle `i`. Setting a component the
    /// layout does not store is allowed only to zero, which it is.
    ///
    /// # Panics
    /// On a non-zero value for a component not stored.
    #[inline]
    pub fn set_component(&mut self, i: usize, k: usize, v: T) {
        match self.layout.stored().iter().position(|&c| c == k) {
            Some(c) => {
                let stride = self.stride();
                self.data[i * stride + c] = v
            }
            None => assert!(
                v == T::zero(),
                "σ_{} is not carried by this {D}D stress state",
                VOIGT_NAMES[k]
            ),
        }
    }

    /// The tensors in particle order.
    pub fn iter(&self) -> impl ExactSizeIterator<Item = Sym3<T>> + '_ {
        let layout = self.layout;
        self.data
            .chunks_exact(self.stride())
            .map(move |s| layout.load(s))
    }

    /// The tensors as a vector of [`Sym3`].
    pub fn to_tensors(&self) -> Vec<Sym3<T>> {
        self.iter().collect()
    }

    /// Each particle's stored components, for a parallel loop that writes
    /// them with [`StressLayout::store`] of [`Self::layout`].
    pub fn par_slots_mut(&mut self) -> rayon::slice::ChunksExactMut<'_, T> {
        let stride = self.stride();
        self.data.par_chunks_exact_mut(stride)
    }

    /// Each particle's stored components, mutable, in order.
    pub fn slots_mut(&mut self) -> std::slice::ChunksExactMut<'_, T> {
        let stride = self.stride();
        self.data.chunks_exact_mut(stride)
    }

    /// Each particle's stored components as an array of `S`, the layout's
    /// [`StressLayout::stride`] (what the interior rows' sums index: one
    /// bounds check per source, the components in registers). Panics when
    /// `S` is not the stride.
    #[inline(always)]
    pub fn fixed<const S: usize>(&self) -> &[[T; S]] {
        assert_eq!(
            S,
            self.stride(),
            "{S} components per particle asked of a stride of {}",
            self.stride()
        );
        self.data.as_chunks::<S>().0
    }

    /// The stored components, particle by particle (what a step streams).
    pub fn as_slice(&self) -> &[T] {
        &self.data
    }

    /// The stored components, particle by particle, mutable (a halo
    /// exchange's unpacking).
    pub fn as_mut_slice(&mut self) -> &mut [T] {
        &mut self.data
    }

    /// `acc += s w` in the dimension's widest stored components
    /// ([`stored_components`]): the per-pair sum of the gathers. `s`'s other
    /// components are zero (and a plane-stress `σ_zz` is), so `acc`'s stay
    /// as they are (zero) and each stored one is rounded as in
    /// `acc += s * w`; the arithmetic the dimension does not carry is
    /// skipped.
    #[inline(always)]
    pub fn add_scaled(acc: &mut Sym3<T>, s: &Sym3<T>, w: T) {
        for &k in stored_components::<D>() {
            acc[k] += s[k] * w;
        }
    }

    /// Resizes to `n` particles, new ones zero.
    pub fn resize(&mut self, n: usize) {
        let stride = self.stride();
        self.data.resize(n * stride, T::zero());
    }
}

/// Serialised as the sequence of six-component tensors (the format of the
/// checkpoints written before the compact storage, which therefore still
/// load).
#[cfg(feature = "serde")]
impl<T: Real + serde::Serialize, const D: usize> serde::Serialize for StressArray<T, D> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(self.iter())
    }
}

#[cfg(feature = "serde")]
impl<'de, T: Real + serde::Deserialize<'de>, const D: usize> serde::Deserialize<'de>
    for StressArray<T, D>
{
    fn deserialize<De: serde::Deserializer<'de>>(d: De) -> Result<Self, De::Error> {
        let t = Vec::<Sym3<T>>::deserialize(d)?;
        Self::from_tensors(&t).map_err(|(i, name)| {
            serde::de::Error::custom(format!(
                "particle {i}: σ_{name} is not zero, and a {D}D state does not carry it"
            ))
        })
    }
}

/// The state carried by the real particles between steps, one array per
/// field (structure of arrays). The virtual particles carry none: their
/// values are rebuilt every step ([`crate::scheme::Workspace`]). Equal
/// states hold the same values, whatever their stress layouts.
#[derive(Clone, Debug)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(
    feature = "serde",
    serde(bound(
        serialize = "T: Real + serde::Serialize",
        deserialize = "T: Real + serde::Deserialize<'de>"
    ))
)]
pub struct State<T, const D: usize> {
    /// Velocity `v` (m/s).
    pub velocity: Vec<SVector<T, D>>,
    /// Cauchy stress `σ` (Pa, tension positive), the components the
    /// dimension carries ([`StressArray`]).
    pub stress: StressArray<T, D>,
    /// Displacement `u` (m), integrated as
    /// [`crate::Settings::displacement_update`] says.
    pub displacement: Vec<SVector<T, D>>,
    /// Accumulated equivalent viscoplastic strain `ε̄vp` (dimensionless);
    /// empty for an elastic material, whose `ε̄vp` is zero
    /// ([`State::for_material`]).
    pub eq_vp_strain: Vec<T>,
}

impl<T: Real, const D: usize> PartialEq for State<T, D> {
    fn eq(&self, o: &Self) -> bool {
        self.velocity == o.velocity
            && self.stress == o.stress
            && self.displacement == o.displacement
            && self.eq_vp_strain == o.eq_vp_strain
    }
}

impl<T: Real, const D: usize> State<T, D> {
    /// A state at rest, unstressed, for `n` particles, its stress in the
    /// dimension's widest layout ([`StressLayout::WIDEST`]; a solver puts
    /// a state it is given into its own, [`crate::Solver::set_state`]).
    pub fn zeros(n: usize) -> Self {
        Self::for_material(n, true, StressLayout::WIDEST)
    }

    /// A state at rest, unstressed, for `n` particles of a material that is
    /// viscoplastic or not, its stress in `layout`: an elastic material's
    /// state carries no `ε̄vp` (`eq_vp_strain` empty; it reads as zero).
    pub fn for_material(n: usize, viscoplastic: bool, layout: StressLayout<D>) -> Self {
        Self {
            velocity: vec![SVector::zeros(); n],
            stress: StressArray::zeros_in(n, layout),
            displacement: vec![SVector::zeros(); n],
            eq_vp_strain: vec![T::zero(); if viscoplastic { n } else { 0 }],
        }
    }

    /// Number of particles.
    pub fn len(&self) -> usize {
        self.velocity.len()
    }

    /// True for a state of no particle.
    pub fn is_empty(&self) -> bool {
        self.velocity.is_empty()
    }

    /// Sets every value of particle `i` to NaN: a value no one computed
    /// or read here (a distributed rank's particles outside its block and
    /// halo), so that a read of it shows as a non-finite result instead of
    /// a silently stale one.
    pub fn set_unknown(&mut self, i: usize) {
        let nan = T::of(f64::NAN);
        let stride = self.stress.stride();
        self.velocity[i].fill(nan);
        self.displacement[i].fill(nan);
        self.stress.as_mut_slice()[i * stride..(i + 1) * stride].fill(nan);
        if let Some(e) = self.eq_vp_strain.get_mut(i) {
            *e = nan;
        }
    }

    /// The state of the particles `part` only, in increasing order, in
    /// this state's layout (a rank's part of a checkpoint).
    pub fn part(&self, part: &crate::Runs) -> Self {
        let mut p = Self::for_material(
            part.len(),
            !self.eq_vp_strain.is_empty(),
            self.stress.layout(),
        );
        p.put(part, self, false);
        p
    }

    /// Puts `values`, the state of the particles `part` in increasing
    /// order (as [`State::part`] gives it), into those particles: the
    /// inverse of [`State::part`], whatever the two layouts. `ε̄vp` is put
    /// where both states carry it.
    pub fn put_part(&mut self, part: &crate::Runs, values: &Self) {
        self.put(part, values, true);
    }

    /// Copies between the particles `part` of `self` and the places
    /// `0..part.len()` of `other`: from `other` into `self` when `into`,
    /// else from `other`'s particles `part` into `self`'s places.
    fn put(&mut self, part: &crate::Runs, other: &Self, into: bool) {
        let vp = !self.eq_vp_strain.is_empty() && !other.eq_vp_strain.is_empty();
        for (k, i) in part.iter().enumerate() {
            let (to, from) = if into { (i, k) } else { (k, i) };
            self.velocity[to] = other.velocity[from];
            self.displacement[to] = other.displacement[from];
            self.stress.set(to, &other.stress.get(from));
            if vp {
                self.eq_vp_strain[to] = other.eq_vp_strain[from];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every dimension stores what its stress states resolve, reads the
    /// rest as zero and refuses a tensor with a component it cannot hold.
    #[test]
    fn a_stress_field_stores_the_carried_components_and_reads_the_rest_as_zero() {
        let t = Sym3::<f64>::from_column_slice(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        let mut f1 = StressArray::<f64, 1>::zeros(2);
        f1.set(1, &Sym3::from_column_slice(&[7.0, 0.0, 0.0, 0.0, 0.0, 0.0]));
        assert_eq!(f1.get(1)[0], 7.0);
        assert_eq!(f1.as_slice().len(), 2);
        let mut f2 = StressArray::<f64, 2>::zeros(3);
        let mut t2 = t;
        (t2[3], t2[4]) = (0.0, 0.0);
        f2.set(2, &t2);
        assert_eq!(f2.get(2), t2);
        assert_eq!(f2.get(0), Sym3::zeros());
        assert_eq!(f2.as_slice().len(), 12);
        assert_eq!(f2.component(2, 5), 6.0);
        assert_eq!(f2.component(2, 3), 0.0);
        let mut f3 = StressArray::<f64, 3>::zeros(1);
        f3.set(0, &t);
        assert_eq!(f3.get(0), t);
        assert_eq!(
            StressArray::<f64, 2>::from_tensors(&[t2, t]),
            Err((1, "yz"))
        );
        assert_eq!(
            StressArray::<f64, 1>::from_tensors(&[t2]).map(|f| f.len()),
            Err((0, "yy"))
        );
        assert_eq!(
            StressArray::<f64, 2>::from_tensors(&[t2]).map(|f| f.get(0)),
            Ok(t2)
        );
        assert_eq!(
            f2.iter().collect::<Vec<_>>(),
            vec![Sym3::zeros(), Sym3::zeros(), t2]
        );
    }

    /// Plane stress stores three components and reads `σ_zz` as zero; a
    /// tensor with a non-zero `σ_zz` does not fit it; the other states keep
    /// the dimension's layout.
    #[test]
    fn plane_stress_stores_three_components() {
        let ps = StressLayout::<2>::of(StressState::PlaneStress);
        assert_eq!((ps.stride(), ps.stored()), (3, &[0, 1, 5][..]));
        assert_eq!(
            StressLayout::<2>::of(StressState::PlaneStrain),
            StressLayout::WIDEST
        );
        assert_eq!(
            StressLayout::<1>::of(StressState::UniaxialStress).stride(),
            1
        );
        assert_eq!(StressLayout::<3>::of(StressState::ThreeD).stride(), 6);
        let t = Sym3::<f64>::from_column_slice(&[1.0, 2.0, 0.0, 0.0, 0.0, 6.0]);
        let mut f = StressArray::<f64, 2>::zeros_in(2, ps);
        f.set(1, &t);
        assert_eq!(f.as_slice(), &[0.0, 0.0, 0.0, 1.0, 2.0, 6.0]);
        assert_eq!((f.get(1), f.len(), f.component(1, 2)), (t, 2, 0.0));
        // through the widest layout and back: the same tensors
        let wide = f.clone().in_layout(StressLayout::WIDEST).unwrap();
        assert_eq!((wide.stride(), wide.to_tensors()), (4, f.to_tensors()));
        assert_eq!(wide, f, "equal tensors are equal arrays");
        assert_ne!(wide, StressArray::zeros(2));
        assert_eq!(wide.in_layout(ps), Ok(f));
        let mut zz = t;
        zz[2] = 3.0;
        let strain = StressArray::<f64, 2>::from_tensors(&[t, zz]).unwrap();
        assert_eq!(strain.in_layout(ps), Err((1, "zz")));
    }
}
