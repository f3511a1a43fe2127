//! Reading an operator's sources: particles first, then their images.

use crate::boundary::mirror::Ghosts;
use crate::state::StressArray;
use tsph_kernels::nalgebra::SMatrix;
use tsph_kernels::nalgebra::SVector;
use tsph_kernels::{Real, Row};
use tsph_materials::Sym3;

/// The velocity and stress of source `j` of an operator whose first `n`
/// sources are particles and the rest the images `g` of them.
#[inline(always)]
pub(super) fn source<T: Real, const D: usize>(
    j: usize,
    n: usize,
    vel: &[SVector<T, D>],
    sig: &StressArray<T, D>,
    g: &Ghosts<T, D>,
) -> (SVector<T, D>, Sym3<T>) {
    if j < n {
        (vel[j], sig.get(j))
    } else {
        let k = j - n;
        (g.velocity(k, vel), g.stress(k, sig))
    }
}

/// The particle whose values source `j` carries, and the image index when
/// `j` is an image (the first `n` sources are particles, the rest images).
#[inline(always)]
pub(super) fn image<T: Real, const D: usize>(
    j: usize,
    n: usize,
    g: &Ghosts<T, D>,
) -> (usize, Option<usize>) {
    if j < n {
        (j, None)
    } else {
        (g.parent[j - n] as usize, Some(j - n))
    }
}

/// The sums over one interior row (a row of particles only) that the two
/// steps take, with each source's stress as its `S` stored components
/// ([`StressArray::fixed`]): `Ĩv` (with `V`), `Ĩσ` (with `SIG`), `∇̃v`,
/// `∇̃·σ`, and with `VP` the interpolated stress source `ĨS`, with `EQ`
/// `Ĩε̄vp` and `Ĩε̄̇vp`. Unasked sums stay zero.
pub(super) struct RowSums<T, const D: usize, const S: usize> {
    /// `Σ_J w_IJ v_J`.
    pub v: SVector<T, D>,
    /// `Σ_J w_IJ σ_J`, stored components.
    pub s: [T; S],
    /// `Σ_J v_J ⊗ g_IJ`.
    pub l: SMatrix<T, D, D>,
    /// `Σ_J σ_J g_IJ`.
    pub div: SVector<T, D>,
    /// `Σ_J w_IJ S_J`, stored components.
    pub src: [T; S],
    /// `Σ_J w_IJ ε̄vp_J`.
    pub eq: T,
    /// `Σ_J w_IJ ε̄̇vp_J`.
    pub eqr: T,
}

/// The storage slot of `σ_ik` (`i, k < D`) in a layout of `S` stored
/// components ([`crate::state::StressLayout::stored`]: `S` 3 in 2D is
/// plane stress).
const fn div_slots<const D: usize, const S: usize>() -> [[usize; D]; D] {
    let stored: &[usize] = if D == 2 && S == 3 {
        &[0, 1, 5]
    } else {
        crate::state::stored_components::<D>()
    };
    let mut out = [[0; D]; D];
    let mut i = 0;
    while i < D {
        let mut k = 0;
        while k < D {
            let v = tsph_materials::voigt_index(i, k);
            let mut c = 0;
            while stored[c] != v {
                c += 1;
            }
            out[i][k] = c;
            k += 1;
        }
        i += 1;
    }
    out
}

/// [`RowSums`] of an interior row: one walk over its sources, each sum
/// adding its terms in the row's order, as the general walk over a row
/// (`gather_with` of each step) does with [`Sym3`] tensors, so the same
/// bits. The general walk forms each source's `(σ g)_i` as
/// `(0 + σ_i0 g_0) + σ_i1 g_1 …`; this one drops the leading `0 +`,
/// which changes a term only where it is `−0`, to `+0`, and a sum that
/// starts at `+0` is never `−0`, so adding either gives the same sum.
/// Written over arrays of the stored components rather than [`Sym3`]:
/// the compiler then keeps the accumulators in registers (with `Sym3` it
/// kept the interpolated stress in memory, a store and a load per source).
#[inline(always)]
pub(super) fn row_sums<
    T: Real,
    const D: usize,
    const S: usize,
    const V: bool,
    const SIG: bool,
    const VP: bool,
    const EQ: bool,
>(
    row: &Row<'_, T, D>,
    vel: &[SVector<T, D>],
    sig: &[[T; S]],
    src: &[[T; S]],
    eq: &[T],
    eqr: &[T],
) -> RowSums<T, D, S> {
    let slots = const { div_slots::<D, S>() };
    let mut out = RowSums {
        v: SVector::<T, D>::zeros(),
        s: [T::zero(); S],
        l: SMatrix::<T, D, D>::zeros(),
        div: SVector::<T, D>::zeros(),
        src: [T::zero(); S],
        eq: T::zero(),
        eqr: T::zero(),
    };
    let first = row.first as usize;
    for ((&r, &w), g) in row.relative.iter().zip(row.weights).zip(row.gradients) {
        let j = first + r as usize;
        let vj = vel[j];
        let sj = &sig[j];
        if V {
            out.v += vj * w;
        }
        if SIG {
            for c in 0..S {
                out.s[c] += sj[c] * w;
            }
        }
        out.l += vj * g.transpose();
        for i in 0..D {
            let mut t = sj[slots[i][0]] * g[0];
            for k in 1..D {
                t += sj[slots[i][k]] * g[k];
            }
            out.div[i] += t;
        }
        if VP {
            let sj = &src[j];
            for c in 0..S {
                out.src[c] += sj[c] * w;
            }
        }
        if EQ {
            out.eq += eq[j] * w;
            out.eqr += eqr[j] * w;
        }
    }
    out
}
