//! The state carried by the real particles between steps, and the compact
//! storage of stress-like arrays.

use rayon::prelude::*;
use tsph_kernels::Real;
use tsph_kernels::nalgebra::SVector;
use tsph_materials::{Sym3, VOIGT_NAMES};

/// The Voigt components ([`tsph_materials::voigt_index`]) a `D`-dimensional
/// stress state carries, in storage order: the bar's uniaxial stress
/// `σ_xx` alone; in 2D `σ_xx, σ_yy, σ_zz, σ_xy` (plane strain needs the
/// out-of-plane `σ_zz` for the Von Mises invariant; plane stress stores it
/// too and keeps it at zero, one component more than it resolves, so that
/// one layout serves both 2D states); in 3D all six. Every other component
/// is zero by construction: the flux and the sources are stress rates
/// [`tsph_materials::StressState::stress_rate`] sets only on these.
pub const fn stored_components<const D: usize>() -> &'static [usize] {
    match D {
        1 => &[0],
        2 => &[0, 1, 2, 5],
        _ => &[0, 1, 2, 3, 4, 5],
    }
}

/// A stress-like array (stress in Pa, stress sources in Pa/s) of one set of
/// particles, stored as the components the dimension's stress state
/// carries ([`stored_components`]): one `T` per component and particle,
/// particle by particle. Read and written as whole [`Sym3`] tensors, the
/// components it does not store reading as zero, so the arithmetic is that
/// of six components and the results are bit-identical to them; the bytes a
/// step moves per particle for it are 1/6 (1D), 4/6 (2D) of six.
#[derive(Clone, Debug, PartialEq)]
pub struct StressArray<T, const D: usize> {
    data: Vec<T>,
}

impl<T: Real, const D: usize> StressArray<T, D> {
    /// The components stored per particle, [`stored_components`] of `D`.
    pub const STORED: &'static [usize] = stored_components::<D>();
    /// The number of stored components per particle.
    pub const STRIDE: usize = Self::STORED.len();

    /// A zero field of `n` particles.
    pub fn zeros(n: usize) -> Self {
        Self {
            data: vec![T::zero(); n * Self::STRIDE],
        }
    }

    /// The field of the tensors `t`, or the first particle and component
    /// name where a tensor has a non-zero component the dimension does not
    /// carry.
    pub fn from_tensors(t: &[Sym3<T>]) -> Result<Self, (usize, &'static str)> {
        let mut f = Self::zeros(t.len());
        for (i, s) in t.iter().enumerate() {
            if let Some(k) = (0..6).find(|k| !Self::STORED.contains(k) && s[*k] != T::zero()) {
                return Err((i, VOIGT_NAMES[k]));
            }
            f.set(i, s);
        }
        Ok(f)
    }

    /// Number of particles.
    #[inline]
    pub fn len(&self) -> usize {
        self.data.len() / Self::STRIDE
    }

    /// True for a field of no particle.
    #[inline]
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// The tensor of particle `i` (zero in the components not stored).
    #[inline(always)]
    pub fn get(&self, i: usize) -> Sym3<T> {
        // `[..STRIDE]`: a slice of constant length, so `load` needs no
        // bounds check per component
        Self::load(&self.data[i * Self::STRIDE..][..Self::STRIDE])
    }

    /// Stores the carried components of `s` as particle `i`'s tensor.
    #[inline(always)]
    pub fn set(&mut self, i: usize, s: &Sym3<T>) {
        Self::store(&mut self.data[i * Self::STRIDE..][..Self::STRIDE], s);
    }

    /// Component `k` (Voigt) of particle `i`: zero where not stored.
    #[inline]
    pub fn component(&self, i: usize, k: usize) -> T {
        match Self::STORED.iter().position(|&c| c == k) {
            Some(c) => self.data[i * Self::STRIDE + c],
            None => T::zero(),
        }
    }

    /// Sets component `k` (Voigt) of particle `i`. Setting a component the
    /// dimension does not store is allowed only to zero, which it is.
    ///
    /// # Panics
    /// On a non-zero value for a component not stored.
    #[inline]
    pub fn set_component(&mut self, i: usize, k: usize, v: T) {
        match Self::STORED.iter().position(|&c| c == k) {
            Some(c) => self.data[i * Self::STRIDE + c] = v,
            None => assert!(
                v == T::zero(),
                "σ_{} is not carried in {D}D",
                VOIGT_NAMES[k]
            ),
        }
    }

    /// The tensors in particle order.
    pub fn iter(&self) -> impl ExactSizeIterator<Item = Sym3<T>> + '_ {
        self.data.chunks_exact(Self::STRIDE).map(Self::load)
    }

    /// The tensors as a vector of [`Sym3`].
    pub fn to_tensors(&self) -> Vec<Sym3<T>> {
        self.iter().collect()
    }

    /// Each particle's stored components, for a parallel loop that writes
    /// them with [`Self::store`].
    pub fn par_slots_mut(&mut self) -> rayon::slice::ChunksExactMut<'_, T> {
        self.data.par_chunks_exact_mut(Self::STRIDE)
    }

    /// Each particle's stored components, mutable, in order.
    pub fn slots_mut(&mut self) -> std::slice::ChunksExactMut<'_, T> {
        self.data.chunks_exact_mut(Self::STRIDE)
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

    /// The tensor of one particle's stored components.
    #[inline(always)]
    pub fn load(slot: &[T]) -> Sym3<T> {
        let slot = &slot[..Self::STRIDE];
        let mut s = Sym3::<T>::zeros();
        for (c, &k) in Self::STORED.iter().enumerate() {
            s[k] = slot[c];
        }
        s
    }

    /// Writes the carried components of `s` into one particle's slot.
    #[inline(always)]
    pub fn store(slot: &mut [T], s: &Sym3<T>) {
        let slot = &mut slot[..Self::STRIDE];
        for (c, &k) in Self::STORED.iter().enumerate() {
            slot[c] = s[k];
        }
    }

    /// `acc += s w` in the stored components only: the per-pair sum of the
    /// gathers. `s`'s other components are zero, so `acc`'s stay as they
    /// are (zero) and each stored one is rounded as in `acc += s * w`; the
    /// arithmetic the dimension does not carry is skipped.
    #[inline(always)]
    pub fn add_scaled(acc: &mut Sym3<T>, s: &Sym3<T>, w: T) {
        for &k in Self::STORED {
            acc[k] += s[k] * w;
        }
    }

    /// Resizes to `n` particles, new ones zero.
    pub fn resize(&mut self, n: usize) {
        self.data.resize(n * Self::STRIDE, T::zero());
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
/// values are rebuilt every step ([`crate::scheme::Workspace`]).
#[derive(Clone, Debug, PartialEq)]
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

impl<T: Real, const D: usize> State<T, D> {
    /// A state at rest, unstressed, for `n` particles.
    pub fn zeros(n: usize) -> Self {
        Self {
            velocity: vec![SVector::zeros(); n],
            stress: StressArray::zeros(n),
            displacement: vec![SVector::zeros(); n],
            eq_vp_strain: vec![T::zero(); n],
        }
    }

    /// A state at rest, unstressed, for `n` particles of a material that is
    /// viscoplastic or not: an elastic material's state carries no `ε̄vp`
    /// (`eq_vp_strain` empty; it reads as zero).
    pub fn for_material(n: usize, viscoplastic: bool) -> Self {
        let mut s = Self::zeros(n);
        if !viscoplastic {
            s.eq_vp_strain = Vec::new();
        }
        s
    }

    /// Number of particles.
    pub fn len(&self) -> usize {
        self.velocity.len()
    }

    /// True for a state of no particle.
    pub fn is_empty(&self) -> bool {
        self.velocity.is_empty()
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
}
