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
#[derive(Clone, Copy)]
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
pub(super) const fn div_slots<const D: usize, const S: usize>() -> [[usize; D]; D] {
    let stored: &[usize] = if D == 2 && S == 3 {
        crate::state::PLANE_STRESS_COMPONENTS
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

/// The targets the second step sums at a time where they form a run
/// ([`tsph_kernels::Operator::run_row`]): each pattern entry
/// (source, weight, gradient) is read once for all of them and their
/// sources are consecutive, so that each entry's work is that many
/// independent sums the compiler keeps in registers and issues together,
/// instead of one sum whose additions wait on each other. Each target's
/// sums add the same terms in the same order as alone, so the same bits.
/// As many as the sums' accumulators leave registers for (16 on x86-64):
/// the second step keeps 8 per target and sums two rows at a time; the
/// first step keeps 12 to 16 and sums one (four at a time spilled and ran
/// 1.7 × slower); the hourglass control's assembled rows keep 2 and go
/// eight at a time ([`CONTROL_LANES`]).
pub(crate) const SECOND_LANES: usize = 2;
/// See [`SECOND_LANES`].
pub(crate) const CONTROL_LANES: usize = 8;
/// The test's run length.
#[cfg(test)]
const LANES: usize = 4;

/// [`RowSums`] of the `B` interior rows of a run whose first row is `row`
/// (row `b` reads the sources of `row` shifted by `b`; `B = 1`: one row):
/// one walk over the pattern, each target's sums adding its terms in the
/// row's order, as the general walk over a row (`gather_with` of each
/// step) does with [`Sym3`] tensors, so the same bits. The general walk
/// forms each source's `(σ g)_i` as `(0 + σ_i0 g_0) + σ_i1 g_1 …`; this
/// one drops the leading `0 +`, which changes a term only where it is
/// `−0`, to `+0`, and a sum that starts at `+0` is never `−0`, so adding
/// either gives the same sum. Written over arrays of the stored
/// components rather than [`Sym3`]: the compiler then keeps the
/// accumulators in registers (with `Sym3` it kept the interpolated stress
/// in memory, a store and a load per source).
#[inline(always)]
pub(super) fn row_sums<
    T: Real,
    const D: usize,
    const S: usize,
    const V: bool,
    const SIG: bool,
    const VP: bool,
    const EQ: bool,
    const B: usize,
>(
    row: &Row<'_, T, D>,
    vel: &[SVector<T, D>],
    sig: &[[T; S]],
    src: &[[T; S]],
    eq: &[T],
    eqr: &[T],
) -> [RowSums<T, D, S>; B] {
    let slots = const { div_slots::<D, S>() };
    let mut out = [RowSums {
        v: SVector::<T, D>::zeros(),
        s: [T::zero(); S],
        l: SMatrix::<T, D, D>::zeros(),
        div: SVector::<T, D>::zeros(),
        src: [T::zero(); S],
        eq: T::zero(),
        eqr: T::zero(),
    }; B];
    let first = row.first as usize;
    for ((&r, &w), g) in row.relative.iter().zip(row.weights).zip(row.gradients) {
        let j = first + r as usize;
        // the run's sources of this entry, one bounds check for all
        let vj = &vel[j..j + B];
        let sj = &sig[j..j + B];
        let srcj = if VP { &src[j..j + B] } else { &[] };
        let (eqj, eqrj) = if EQ {
            (&eq[j..j + B], &eqr[j..j + B])
        } else {
            (&[][..], &[][..])
        };
        for b in 0..B {
            let o = &mut out[b];
            let (vj, sj) = (vj[b], &sj[b]);
            if V {
                o.v += vj * w;
            }
            if SIG {
                for c in 0..S {
                    o.s[c] += sj[c] * w;
                }
            }
            o.l += vj * g.transpose();
            for i in 0..D {
                let mut t = sj[slots[i][0]] * g[0];
                for k in 1..D {
                    t += sj[slots[i][k]] * g[k];
                }
                o.div[i] += t;
            }
            if VP {
                let sj = &srcj[b];
                for c in 0..S {
                    o.src[c] += sj[c] * w;
                }
            }
            if EQ {
                o.eq += eqj[b] * w;
                o.eqr += eqrj[b] * w;
            }
        }
    }
    out
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;
    use crate::numerics::stress_dot;
    use crate::state::StressLayout;
    use proptest::prelude::*;
    use tsph_materials::StressState;

    /// The general walk's sums of a row (each step's `gather_with`, over
    /// [`Sym3`] tensors): `Ĩv`, `Ĩσ`, `∇̃v`, `∇̃·σ`.
    fn general<const D: usize>(
        row: &Row<'_, f64, D>,
        vel: &[SVector<f64, D>],
        sig: &StressArray<f64, D>,
    ) -> (
        SVector<f64, D>,
        Sym3<f64>,
        SMatrix<f64, D, D>,
        SVector<f64, D>,
    ) {
        let mut v = SVector::zeros();
        let mut s = Sym3::zeros();
        let mut l = SMatrix::zeros();
        let mut div = SVector::zeros();
        for k in 0..row.len() {
            let (w, g) = (row.weights[k], &row.gradients[k]);
            let (vj, sj) = (vel[row.source(k)], sig.get(row.source(k)));
            v += vj * w;
            StressArray::<f64, D>::add_scaled(&mut s, &sj, w);
            l += vj * g.transpose();
            div += stress_dot(&sj, g);
        }
        (v, s, l, div)
    }

    /// The elastic first step's [`row_sums`] (`Ĩv`, `Ĩσ`, `∇̃v`, `∇̃·σ`) of
    /// the `B` rows of a run from `row`.
    fn sums<const D: usize, const S: usize, const B: usize>(
        row: &Row<'_, f64, D>,
        vel: &[SVector<f64, D>],
        sig: &StressArray<f64, D>,
    ) -> [RowSums<f64, D, S>; B] {
        row_sums::<f64, D, S, true, true, false, false, B>(
            row,
            vel,
            sig.fixed::<S>(),
            &[],
            &[],
            &[],
        )
    }

    /// The values `draw[0], draw[stride], …` (cyclically), every fourth
    /// of them replaced by `−0` or `+0` in turn, so that the `−0` terms
    /// the general walk turns into `+0` occur.
    pub(in crate::scheme) fn values(draw: &[f64], stride: usize) -> impl FnMut() -> f64 + '_ {
        let mut k = 0;
        move || {
            let x = draw[(k * stride) % draw.len()];
            k += 1;
            match k % 8 {
                0 => -0.0,
                4 => 0.0,
                _ => x,
            }
        }
    }

    /// `row_sums` of a row of `n` sources from `first` and of the run of
    /// [`LANES`] rows from it against the general walk of each row, bit for
    /// bit, with the stress in the layout of `state`; values
    /// drawn from `draw`, a quarter of them `±0` so that the `−0` terms the
    /// general walk turns into `+0` occur.
    fn same_bits_as_the_general_walk<const D: usize, const S: usize>(
        state: StressState,
        draw: &[f64],
    ) {
        let n = 12;
        let total = n + 4 + LANES;
        let mut next = values(draw, 1);
        let vel: Vec<SVector<f64, D>> = (0..total)
            .map(|_| SVector::from_fn(|_, _| next()))
            .collect();
        let mut sig = StressArray::<f64, D>::zeros_in(total, StressLayout::of(state));
        for j in 0..total {
            let mut s = Sym3::zeros();
            for &c in sig.layout().stored() {
                s[c] = next();
            }
            sig.set(j, &s);
        }
        let relative: Vec<u32> = (0..n as u32).map(|r| r + r / 3).collect();
        let weights: Vec<f64> = (0..n).map(|_| next()).collect();
        let gradients: Vec<SVector<f64, D>> =
            (0..n).map(|_| SVector::from_fn(|_, _| next())).collect();
        let row = Row {
            first: 1,
            relative: &relative,
            weights: &weights,
            gradients: &gradients,
        };
        // the run of `LANES` rows from `row`, and each row alone
        let run = sums::<D, S, LANES>(&row, &vel, &sig);
        let bits = |x: &[f64]| x.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for (b, lane) in run.iter().enumerate() {
            let row = row.shifted(b);
            let [alone] = sums::<D, S, 1>(&row, &vel, &sig);
            let (v, s, l, div) = general(&row, &vel, &sig);
            for r in [lane, &alone] {
                assert_eq!(bits(r.v.as_slice()), bits(v.as_slice()), "Ĩv");
                assert_eq!(
                    bits(sig.layout().load(&r.s).as_slice()),
                    bits(s.as_slice()),
                    "Ĩσ"
                );
                assert_eq!(bits(r.l.as_slice()), bits(l.as_slice()), "∇̃v");
                assert_eq!(bits(r.div.as_slice()), bits(div.as_slice()), "∇̃·σ");
            }
        }
    }

    proptest! {
        #[test]
        fn the_interior_sums_are_the_general_walks_bit_for_bit(
            draw in proptest::collection::vec(-1e3f64..1e3, 64..65)
        ) {
            same_bits_as_the_general_walk::<1, 1>(StressState::UniaxialStress, &draw);
            same_bits_as_the_general_walk::<2, 3>(StressState::PlaneStress, &draw);
            same_bits_as_the_general_walk::<2, 4>(StressState::PlaneStrain, &draw);
            same_bits_as_the_general_walk::<3, 6>(StressState::ThreeD, &draw);
        }
    }
}
