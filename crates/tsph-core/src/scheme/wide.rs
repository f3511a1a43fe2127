//! Both steps' interior runs of [`WIDE`] rows in 512-bit vectors
//! (AVX-512F): 2D plane strain in double precision, the step of the
//! shear band and of `tsph bench --dimension 2` ([`applies`] says when);
//! and the assembled hourglass control's runs of 8, 16 or 32 rows
//! ([`control`]).
//!
//! A run is [`WIDE`] consecutive interior rows of one pattern, row `b`
//! reading the sources of the first shifted by `b`
//! ([`tsph_kernels::Operator::run_row`]). Each lane of a vector is one
//! row: a pattern entry's weight and gradient are broadcast, the eight
//! sources' velocities (two vectors of pairs) and stresses (four vectors
//! of four components) are transposed into one vector per component, and
//! every sum of [`super::gather::row_sums`] is one vector product and one
//! vector addition for the eight rows. The scalar walk makes about twenty
//! instructions per row and pattern entry; this one about six.
//!
//! Hand-written because the compiler does not find it: the same generic
//! walk over eight rows (`row_sums` with `B = 8`) compiled for AVX-512
//! ran the first step 4.5 times slower than one row at a time, gathering
//! each component, and in AVX2 it spilled (1.5 times slower).
//!
//! The same bits as one row at a time: each lane adds the same products in
//! the same order, each a product and a sum rounded apart (no fused
//! multiply-add, which would round once), as Rust compiles the scalar
//! walk. A product of zero may differ in its sign (the scalar outer
//! product may form `0 + v g`), but an accumulator starts at `+0` and a
//! sum that starts at `+0` is never `−0`, so every sum is the same
//! (`super::gather`'s tests pin the general walk to the same argument;
//! `tests::a_wide_run_is_each_rows_own_{first,second}_step` pin these,
//! bit for bit, against the walk and the update of each row alone;
//! `hourglass::tests::runs_of_assembled_rows_are_swept_as_one_row_at_a_time`
//! pins [`control`] to the rows swept one at a time).

use super::Coefficients;
use tsph_kernels::nalgebra::SVector;
use tsph_kernels::{Operator, Real, Row};
use tsph_materials::{IsotropicElastic, StressState};

/// The rows of a run stepped at a time: the lanes of a 512-bit vector of
/// `f64`.
pub(super) const WIDE: usize = 8;

/// The stored stress components of 2D plane strain
/// (`crate::state::stored_components::<2>()`: `σxx, σyy, σzz, σxy`).
pub(super) const S: usize = 4;

/// Whether a step of coefficients `c` may take its interior runs wide:
/// a CPU with AVX-512F ([`crate::isa::avx512`]), 2D plane strain, no
/// body force (each step adds its own conditions).
pub(super) fn applies<T: Real>(c: &Coefficients<T>) -> bool {
    crate::isa::avx512() && !c.has_loads && c.stress_state == StressState::PlaneStrain
}

/// The constants of one step's update over the increment `dt` (`Δt/2`
/// in the first step, `Δt` in the second), as the scalar step forms
/// them.
#[derive(Clone, Copy, Debug)]
pub(super) struct Constants {
    /// Lamé's `λ` (Pa): `IsotropicElastic::lame_lambda`.
    pub lambda: f64,
    /// `2μ` (Pa): `2 × IsotropicElastic::shear_modulus`.
    pub two_mu: f64,
    /// The step's increment (s).
    pub dt: f64,
    /// `dt/ρ` as the scalar step forms it, `(1/ρ) × dt`.
    pub velocity_factor: f64,
}

impl Constants {
    /// The constants of material `el` of inverse density `rho_inv`
    /// (m³/kg) over `dt` (s) (exact conversions where `T` is `f64`, the
    /// only type the runs take).
    pub fn new<T: Real>(el: &IsotropicElastic<T>, rho_inv: T, dt: T) -> Self {
        Self {
            lambda: el.lame_lambda().to_f64(),
            two_mu: (T::of(2.0) * el.shear_modulus()).to_f64(),
            dt: dt.to_f64(),
            velocity_factor: (rho_inv * dt).to_f64(),
        }
    }
}

/// The row of the run of [`WIDE`] interior rows of `op` from target `i0`,
/// where they form one and every source of it is among the first `n`
/// (particles, not images); `None` otherwise.
#[inline]
pub(super) fn run_of(op: &Operator<f64, 2>, i0: usize, n: usize) -> Option<Row<'_, f64, 2>> {
    op.run_row(i0, WIDE).filter(|row| row.last() + WIDE - 1 < n)
}

/// `WIDE` velocity slots as the pairs of `f64` they are (`T` is `f64`,
/// `D` 2; `None` otherwise, or for another count).
pub(super) fn pairs_of<T: Real, const D: usize>(
    v: &mut [SVector<T, D>],
) -> Option<&mut [[f64; 2]; WIDE]> {
    use std::any::Any;
    let v = <&mut [SVector<T, D>; WIDE]>::try_from(v).ok()?;
    let v = (v as &mut dyn Any).downcast_mut::<[SVector<f64, 2>; WIDE]>()?;
    Some(bytemuck::cast_mut(v))
}

/// `WIDE` stored plane strain stress slots as the `f64` they are (`T` is
/// `f64`; `None` otherwise, or for another length).
pub(super) fn stresses_of<T: Real>(s: &mut [T]) -> Option<&mut [[f64; S]; WIDE]> {
    use std::any::Any;
    let s = <&mut [T; S * WIDE]>::try_from(s).ok()?;
    let s = (s as &mut dyn Any).downcast_mut::<[f64; S * WIDE]>()?;
    Some(bytemuck::cast_mut(s))
}

/// The first step (eq. 22) of the [`WIDE`] virtual particles of a run of
/// interior rows from `row`, elastic (`VP` false) or viscoplastic under
/// the local return (`VP`: `+ Δt/2 ĨS`), without body forces:
/// `v^{n+½} = Ĩv + Δt/(2ρ) ∇̃·σ` into `hv`, `σ^{n+½} = Ĩσ + Δt/2 (D:ε̇(∇̃v)
/// [+ ĨS])` into `hs`, from the velocities `vel`, the stored stresses `sig`
/// and (with `VP`) stress sources `src` of the real particles. Returns
/// false, writing nothing, where this CPU has no AVX-512F (the caller
/// walks each row then). The run's last source, `row.last() + WIDE − 1`,
/// must be a particle.
#[inline]
pub(super) fn step<const VP: bool>(
    row: &Row<'_, f64, 2>,
    vel: &[[f64; 2]],
    sig: &[[f64; S]],
    src: &[[f64; S]],
    k: Constants,
    hv: &mut [[f64; 2]; WIDE],
    hs: &mut [[f64; S]; WIDE],
) -> bool {
    #[cfg(target_arch = "x86_64")]
    if crate::isa::avx512() {
        // SAFETY: `isa::avx512` is true only on a CPU with AVX-512F, the
        // feature `x86::step` is compiled with
        #[allow(unsafe_code)]
        unsafe {
            x86::step::<VP>(row, vel, sig, src, k, hv, hs)
        };
        return true;
    }
    let _ = (row, vel, sig, src, k, hv, hs);
    false
}

/// The second step's sums and elastic update (eq. 24) of the [`WIDE`]
/// real particles of a run of interior rows from `row`, without body
/// forces, damping or free faces: `vⁿ⁺¹ = vⁿ + Δt/ρ ∇̃·σ^{n+½}` into
/// `nv`, the trial `σⁿ + Δt D:ε̇(∇̃v^{n+½})` into `ns` (the caller adds a
/// viscoplastic source), and with `MID` `Ĩv^{n+½}` into `nmid`, from the
/// virtual particles' `hvel` and stored `hsig` at n+½ and the targets'
/// own `vel` and `sig` at `tⁿ`. False, writing nothing, where this CPU
/// has no AVX-512F. The run's last source must be a virtual particle.
#[allow(clippy::too_many_arguments)]
#[inline]
pub(super) fn second<const MID: bool>(
    row: &Row<'_, f64, 2>,
    hvel: &[[f64; 2]],
    hsig: &[[f64; S]],
    own: (&[[f64; 2]; WIDE], &[[f64; S]; WIDE]),
    k: Constants,
    nv: &mut [[f64; 2]; WIDE],
    ns: &mut [[f64; S]; WIDE],
    nmid: &mut [[f64; 2]; WIDE],
) -> bool {
    #[cfg(target_arch = "x86_64")]
    if crate::isa::avx512() {
        // SAFETY: `isa::avx512` is true only on a CPU with AVX-512F, the
        // feature `x86::second` is compiled with
        #[allow(unsafe_code)]
        unsafe {
            x86::second::<MID>(row, hvel, hsig, own, k, nv, ns, nmid)
        };
        return true;
    }
    let _ = (row, hvel, hsig, own, k, nv, ns, nmid);
    false
}

/// The assembled hourglass control's forces on a run of `B` rows
/// (`crate::hourglass`: one pattern of columns `cols` and values `c`, row
/// `b` the target of local index `k0 + b` reading the columns of the
/// first, `first + cols[m]`, shifted by `b`), at the mid-step displacement
/// `u` (two components per particle of the window): `f_I = Σ_K c_IK (u_K
/// − u_I)`, each lane summing its columns in the pattern's order with the
/// difference, the product and the sum rounded apart, as the generic
/// sweep does. `B` is 8, 16 or 32 (two, four or eight vectors of sums).
/// `None`, computing nothing, where this CPU has no AVX-512F.
///
/// Hand-written because the compiler keeps the rows' `u_I` in memory and
/// reads it again for every column (a load and a subtraction from
/// memory per vector); here the `u_I` and the sums stay in registers
/// (the control stage of `tsph bench --dimension 2 --viscoplastic`:
/// README, "The hourglass sweep in 512-bit vectors").
#[inline]
pub(crate) fn control<const B: usize>(
    u: &[f64],
    cols: &[u32],
    c: &[f64],
    first: usize,
    k0: usize,
) -> Option<[[f64; 2]; B]> {
    #[cfg(target_arch = "x86_64")]
    if crate::isa::avx512() {
        let mut f = [[0.0; 2]; B];
        // SAFETY: `isa::avx512` is true only on a CPU with AVX-512F, the
        // feature `x86::control` is compiled with
        #[allow(unsafe_code)]
        unsafe {
            x86::control::<B>(u, cols, c, first, k0, &mut f)
        };
        return Some(f);
    }
    let _ = (u, cols, c, first, k0);
    None
}

/// The assembled hourglass control's stored energies on a run of `B`
/// rows (as [`control`]: one pattern of columns `cols` and values `c`, row
/// `b` the target of local index `k0 + b`) at the displacement `u` (two
/// components per particle of the window): `¼ Σ_K c_IK |u_K − u_I|²`,
/// each lane summing its columns in the pattern's order with the
/// difference, the squares, their sum, the product and the sum rounded
/// apart, as the generic walk does (`|d|²` as `d_x² + d_y²`). `B` is 8
/// or 16. `None`, computing nothing, where this CPU has no AVX-512F.
///
/// Hand-written for the same reason as [`control`]: the compiled walk of
/// a run (compiled once, for any CPU) took a third of a shear band's
/// run, whose energy account is read every step.
#[inline]
pub(crate) fn control_energy<const B: usize>(
    u: &[f64],
    cols: &[u32],
    c: &[f64],
    first: usize,
    k0: usize,
) -> Option<[f64; B]> {
    #[cfg(target_arch = "x86_64")]
    if crate::isa::avx512() {
        let mut e = [0.0; B];
        // SAFETY: `isa::avx512` is true only on a CPU with AVX-512F, the
        // feature `x86::control_energy` is compiled with
        #[allow(unsafe_code)]
        unsafe {
            x86::control_energy::<B>(u, cols, c, first, k0, &mut e)
        };
        return Some(e);
    }
    let _ = (u, cols, c, first, k0);
    None
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::{Constants, S, WIDE};
    use std::arch::x86_64::*;
    use tsph_kernels::Row;

    /// Eight `f64` into a vector.
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn load(x: &[f64; 8]) -> __m512d {
        // SAFETY: `x` is eight readable f64, and the load takes any
        // alignment
        #[allow(unsafe_code)]
        unsafe {
            _mm512_loadu_pd(x.as_ptr())
        }
    }

    /// A vector into eight `f64`.
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn store(x: &mut [f64; 8], v: __m512d) {
        // SAFETY: `x` is eight writable f64, and the store takes any
        // alignment
        #[allow(unsafe_code)]
        unsafe {
            _mm512_storeu_pd(x.as_mut_ptr(), v)
        };
    }

    /// The index vector of lanes `e[0], …, e[7]`.
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn index(e: [i64; 8]) -> __m512i {
        _mm512_set_epi64(e[7], e[6], e[5], e[4], e[3], e[2], e[1], e[0])
    }

    /// The four components of eight consecutive stored stresses `s` (two
    /// particles per vector), one vector per component.
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn components(s: &[[f64; S]]) -> [__m512d; S] {
        let (flat, _) = s[..WIDE].as_flattened().as_chunks::<8>();
        let c = [
            load(&flat[0]),
            load(&flat[1]),
            load(&flat[2]),
            load(&flat[3]),
        ];
        // of particles 0-3 (4-7): components 0 and 1, and 2 and 3
        let lo = index([0, 4, 8, 12, 1, 5, 9, 13]);
        let hi = index([2, 6, 10, 14, 3, 7, 11, 15]);
        let e01 = _mm512_permutex2var_pd(c[0], lo, c[1]);
        let o01 = _mm512_permutex2var_pd(c[0], hi, c[1]);
        let e23 = _mm512_permutex2var_pd(c[2], lo, c[3]);
        let o23 = _mm512_permutex2var_pd(c[2], hi, c[3]);
        // the low (high) halves of both: one component of all eight
        [
            _mm512_shuffle_f64x2::<0x44>(e01, e23),
            _mm512_shuffle_f64x2::<0xEE>(e01, e23),
            _mm512_shuffle_f64x2::<0x44>(o01, o23),
            _mm512_shuffle_f64x2::<0xEE>(o01, o23),
        ]
    }

    /// [`components`] back: eight stored stresses from one vector per
    /// component.
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn interleave(c: [__m512d; S], out: &mut [[f64; S]; WIDE]) {
        // pairs of components 0 and 1 (2 and 3) of particles 0-3, 4-7
        let lo = index([0, 8, 1, 9, 2, 10, 3, 11]);
        let hi = index([4, 12, 5, 13, 6, 14, 7, 15]);
        let t01 = [
            _mm512_permutex2var_pd(c[0], lo, c[1]),
            _mm512_permutex2var_pd(c[0], hi, c[1]),
        ];
        let t23 = [
            _mm512_permutex2var_pd(c[2], lo, c[3]),
            _mm512_permutex2var_pd(c[2], hi, c[3]),
        ];
        // particles 0 and 1 (2 and 3) of a half: the four components
        let first = index([0, 1, 8, 9, 2, 3, 10, 11]);
        let second = index([4, 5, 12, 13, 6, 7, 14, 15]);
        let (flat, _) = out.as_flattened_mut().as_chunks_mut::<8>();
        for h in 0..2 {
            store(
                &mut flat[2 * h],
                _mm512_permutex2var_pd(t01[h], first, t23[h]),
            );
            store(
                &mut flat[2 * h + 1],
                _mm512_permutex2var_pd(t01[h], second, t23[h]),
            );
        }
    }

    /// The sums of a run's rows, one vector per component: with `V`
    /// `Ĩv`, with `SIG` `Ĩσ`, always `∇̃v` (`(a, e)` at `2a + e`) and
    /// `∇̃·σ`, with `VP` `ĨS`; unasked sums stay zero. Each lane adds the
    /// terms of `super::super::gather::row_sums` in its order.
    struct Sums {
        v: [__m512d; 2],
        s: [__m512d; S],
        l: [__m512d; 4],
        div: [__m512d; 2],
        src: [__m512d; S],
    }

    #[inline]
    #[target_feature(enable = "avx512f")]
    fn sums<const V: bool, const SIG: bool, const VP: bool>(
        row: &Row<'_, f64, 2>,
        vel: &[[f64; 2]],
        sig: &[[f64; S]],
        src: &[[f64; S]],
    ) -> Sums {
        // `(σ g)_i = σ[slot i0] g_x + σ[slot i1] g_y` (σxx σxy, σxy σyy)
        const SLOTS: [[usize; 2]; 2] = super::super::gather::div_slots::<2, S>();
        let z = _mm512_setzero_pd();
        let mut o = Sums {
            v: [z; 2],
            s: [z; S],
            l: [z; 4],
            div: [z; 2],
            src: [z; S],
        };
        let even = index([0, 2, 4, 6, 8, 10, 12, 14]);
        let odd = index([1, 3, 5, 7, 9, 11, 13, 15]);
        let first = row.first as usize;
        for ((&r, &w), g) in row.relative.iter().zip(row.weights).zip(row.gradients) {
            let j = first + r as usize;
            let (pairs, _) = vel[j..j + WIDE].as_flattened().as_chunks::<8>();
            let (a, b) = (load(&pairs[0]), load(&pairs[1]));
            let vj = [
                _mm512_permutex2var_pd(a, even, b),
                _mm512_permutex2var_pd(a, odd, b),
            ];
            let sj = components(&sig[j..]);
            let w = _mm512_set1_pd(w);
            let g = [_mm512_set1_pd(g[0]), _mm512_set1_pd(g[1])];
            if V {
                for d in 0..2 {
                    o.v[d] = _mm512_add_pd(o.v[d], _mm512_mul_pd(vj[d], w));
                }
            }
            if SIG {
                for c in 0..S {
                    o.s[c] = _mm512_add_pd(o.s[c], _mm512_mul_pd(sj[c], w));
                }
            }
            // ∇̃v: (a, e) += v_a g_e
            for a in 0..2 {
                for e in 0..2 {
                    o.l[2 * a + e] = _mm512_add_pd(o.l[2 * a + e], _mm512_mul_pd(vj[a], g[e]));
                }
            }
            for i in 0..2 {
                let t = _mm512_add_pd(
                    _mm512_mul_pd(sj[SLOTS[i][0]], g[0]),
                    _mm512_mul_pd(sj[SLOTS[i][1]], g[1]),
                );
                o.div[i] = _mm512_add_pd(o.div[i], t);
            }
            if VP {
                let srcj = components(&src[j..]);
                for c in 0..S {
                    o.src[c] = _mm512_add_pd(o.src[c], _mm512_mul_pd(srcj[c], w));
                }
            }
        }
        o
    }

    /// `D:ε̇(∇̃v)` in plane strain, in the stored components:
    /// `numerics::strain_rate` and `StressState::stress_rate` lane by lane.
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn rate(l: &[__m512d; 4], lambda: f64, two_mu: f64) -> [__m512d; S] {
        // ε̇ = sym(∇̃v): ε̇xx, ε̇yy, ε̇zz = 0, ε̇xy
        let half = _mm512_set1_pd(0.5);
        let e = [
            _mm512_mul_pd(half, _mm512_add_pd(l[0], l[0])),
            _mm512_mul_pd(half, _mm512_add_pd(l[3], l[3])),
            _mm512_setzero_pd(),
            _mm512_mul_pd(half, _mm512_add_pd(l[1], l[2])),
        ];
        let (lam, g2) = (_mm512_set1_pd(lambda), _mm512_set1_pd(two_mu));
        let tr = _mm512_add_pd(_mm512_add_pd(e[0], e[1]), e[2]);
        let lam_tr = _mm512_mul_pd(lam, tr);
        [
            _mm512_add_pd(lam_tr, _mm512_mul_pd(g2, e[0])),
            _mm512_add_pd(lam_tr, _mm512_mul_pd(g2, e[1])),
            _mm512_add_pd(lam_tr, _mm512_mul_pd(g2, e[2])),
            _mm512_mul_pd(g2, e[3]),
        ]
    }

    /// Eight velocities from their two component vectors.
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn pairs(vx: __m512d, vy: __m512d, out: &mut [[f64; 2]; WIDE]) {
        let (flat, _) = out.as_flattened_mut().as_chunks_mut::<8>();
        store(
            &mut flat[0],
            _mm512_permutex2var_pd(vx, index([0, 8, 1, 9, 2, 10, 3, 11]), vy),
        );
        store(
            &mut flat[1],
            _mm512_permutex2var_pd(vx, index([4, 12, 5, 13, 6, 14, 7, 15]), vy),
        );
    }

    /// The components of eight velocities.
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn velocities(v: &[[f64; 2]; WIDE]) -> [__m512d; 2] {
        let (flat, _) = v.as_flattened().as_chunks::<8>();
        let (a, b) = (load(&flat[0]), load(&flat[1]));
        [
            _mm512_permutex2var_pd(a, index([0, 2, 4, 6, 8, 10, 12, 14]), b),
            _mm512_permutex2var_pd(a, index([1, 3, 5, 7, 9, 11, 13, 15]), b),
        ]
    }

    /// `super::step` on this CPU. Every line is the scalar step's
    /// arithmetic, in its order, lane by lane: the sums of
    /// `super::super::gather::row_sums`, `numerics::strain_rate`,
    /// `StressState::stress_rate` (plane strain) and the first step's
    /// updates.
    #[target_feature(enable = "avx512f")]
    pub(super) fn step<const VP: bool>(
        row: &Row<'_, f64, 2>,
        vel: &[[f64; 2]],
        sig: &[[f64; S]],
        src: &[[f64; S]],
        k: Constants,
        hv: &mut [[f64; 2]; WIDE],
        hs: &mut [[f64; S]; WIDE],
    ) {
        let o = sums::<true, true, VP>(row, vel, sig, src);
        let rate = rate(&o.l, k.lambda, k.two_mu);
        // σ^{n+½} = Ĩσ + D:ε̇ Δt/2 (+ ĨS Δt/2)
        let h = _mm512_set1_pd(k.dt);
        let mut sig = [_mm512_setzero_pd(); S];
        for c in 0..S {
            sig[c] = _mm512_add_pd(o.s[c], _mm512_mul_pd(rate[c], h));
            if VP {
                sig[c] = _mm512_add_pd(sig[c], _mm512_mul_pd(o.src[c], h));
            }
        }
        interleave(sig, hs);
        // v^{n+½} = Ĩv + ∇̃·σ Δt/(2ρ)
        let f = _mm512_set1_pd(k.velocity_factor);
        let vx = _mm512_add_pd(o.v[0], _mm512_mul_pd(o.div[0], f));
        let vy = _mm512_add_pd(o.v[1], _mm512_mul_pd(o.div[1], f));
        pairs(vx, vy, hv);
    }

    /// `super::second` on this CPU: the second step's sums
    /// (`row_sums` without `Ĩσ`), its velocity update and its trial
    /// stress, lane by lane in the scalar step's order.
    #[allow(clippy::too_many_arguments)]
    #[target_feature(enable = "avx512f")]
    pub(super) fn second<const MID: bool>(
        row: &Row<'_, f64, 2>,
        hvel: &[[f64; 2]],
        hsig: &[[f64; S]],
        (vel, sig): (&[[f64; 2]; WIDE], &[[f64; S]; WIDE]),
        k: Constants,
        nv: &mut [[f64; 2]; WIDE],
        ns: &mut [[f64; S]; WIDE],
        nmid: &mut [[f64; 2]; WIDE],
    ) {
        let o = sums::<MID, false, false>(row, hvel, hsig, &[]);
        // vⁿ⁺¹ = vⁿ + ∇̃·σ Δt/ρ
        let v = velocities(vel);
        let f = _mm512_set1_pd(k.velocity_factor);
        let vx = _mm512_add_pd(v[0], _mm512_mul_pd(o.div[0], f));
        let vy = _mm512_add_pd(v[1], _mm512_mul_pd(o.div[1], f));
        pairs(vx, vy, nv);
        // σⁿ + D:ε̇ Δt
        let rate = rate(&o.l, k.lambda, k.two_mu);
        let sig_n = components(sig);
        let dt = _mm512_set1_pd(k.dt);
        let mut out = [_mm512_setzero_pd(); S];
        for c in 0..S {
            out[c] = _mm512_add_pd(sig_n[c], _mm512_mul_pd(rate[c], dt));
        }
        interleave(out, ns);
        if MID {
            pairs(o.v[0], o.v[1], nmid);
        }
    }

    /// `super::control` on this CPU, into `f`.
    #[target_feature(enable = "avx512f")]
    pub(super) fn control<const B: usize>(
        u: &[f64],
        cols: &[u32],
        c: &[f64],
        first: usize,
        k0: usize,
        f: &mut [[f64; 2]; B],
    ) {
        const { assert!(B == 8 || B == 16 || B == 32) };
        // the vectors of `B` rows' two components
        let n = B / 4;
        let ui = &u[k0 * 2..(k0 + B) * 2];
        let mut own = [_mm512_setzero_pd(); 8];
        for v in 0..n {
            own[v] = load(ui[8 * v..8 * v + 8].try_into().expect("eight"));
        }
        let mut acc = [_mm512_setzero_pd(); 8];
        for (&k, &ck) in cols.iter().zip(c) {
            let k = first + k as usize;
            let uk = &u[k * 2..(k + B) * 2];
            let ck = _mm512_set1_pd(ck);
            for v in 0..n {
                let x = load(uk[8 * v..8 * v + 8].try_into().expect("eight"));
                acc[v] = _mm512_add_pd(acc[v], _mm512_mul_pd(_mm512_sub_pd(x, own[v]), ck));
            }
        }
        let out = f.as_flattened_mut();
        for v in 0..n {
            store(
                (&mut out[8 * v..8 * v + 8]).try_into().expect("eight"),
                acc[v],
            );
        }
    }

    /// `super::control_energy` on this CPU, into `e`.
    #[target_feature(enable = "avx512f")]
    pub(super) fn control_energy<const B: usize>(
        u: &[f64],
        cols: &[u32],
        c: &[f64],
        first: usize,
        k0: usize,
        e: &mut [f64; B],
    ) {
        const { assert!(B == 8 || B == 16) };
        // the vectors of `B` rows' two components (four rows a vector)
        let n = B / 4;
        let ui = &u[k0 * 2..(k0 + B) * 2];
        let mut own = [_mm512_setzero_pd(); 4];
        for v in 0..n {
            own[v] = load(ui[8 * v..8 * v + 8].try_into().expect("eight"));
        }
        // each row's sum twice, in both slots of its pair
        let mut acc = [_mm512_setzero_pd(); 4];
        for (&k, &ck) in cols.iter().zip(c) {
            let k = first + k as usize;
            let uk = &u[k * 2..(k + B) * 2];
            let ck = _mm512_set1_pd(ck);
            for v in 0..n {
                let x = load(uk[8 * v..8 * v + 8].try_into().expect("eight"));
                let d = _mm512_sub_pd(x, own[v]);
                let sq = _mm512_mul_pd(d, d);
                // d_x² + d_y² in both slots (the sum commutes exactly)
                let norm = _mm512_add_pd(sq, _mm512_permute_pd::<0x55>(sq));
                acc[v] = _mm512_add_pd(acc[v], _mm512_mul_pd(ck, norm));
            }
        }
        let quarter = _mm512_set1_pd(0.25);
        for v in 0..n {
            let mut out = [0.0; 8];
            store(&mut out, _mm512_mul_pd(quarter, acc[v]));
            for r in 0..4 {
                e[4 * v + r] = out[2 * r];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::gather::row_sums;
    use super::super::gather::tests::values;
    use super::*;
    use crate::numerics::strain_rate;
    use crate::state::StressLayout;
    use proptest::prelude::*;

    /// `n` velocities from `next`, as vectors and as the pairs the runs
    /// read.
    fn velocities(
        n: usize,
        next: &mut impl FnMut() -> f64,
    ) -> (Vec<SVector<f64, 2>>, Vec<[f64; 2]>) {
        let v: Vec<SVector<f64, 2>> = (0..n)
            .map(|_| SVector::<f64, 2>::new(next(), next()))
            .collect();
        let pairs = v.iter().map(|v| [v[0], v[1]]).collect();
        (v, pairs)
    }

    /// `n` stored stresses from `next`.
    fn stresses(n: usize, next: &mut impl FnMut() -> f64) -> Vec<[f64; S]> {
        (0..n).map(|_| std::array::from_fn(|_| next())).collect()
    }

    /// A row's pattern of `n` entries (columns skipping every fourth),
    /// its weights and gradients from `next`.
    struct Pattern {
        relative: Vec<u32>,
        weights: Vec<f64>,
        gradients: Vec<SVector<f64, 2>>,
    }

    impl Pattern {
        fn new(n: usize, next: &mut impl FnMut() -> f64) -> Self {
            Self {
                relative: (0..n as u32).map(|r| r + r / 3).collect(),
                weights: (0..n).map(|_| next()).collect(),
                gradients: (0..n)
                    .map(|_| SVector::<f64, 2>::new(next(), next()))
                    .collect(),
            }
        }

        /// The row from source 1.
        fn row(&self) -> Row<'_, f64, 2> {
            Row {
                first: 1,
                relative: &self.relative,
                weights: &self.weights,
                gradients: &self.gradients,
            }
        }
    }

    /// A run of [`WIDE`] rows of 12 entries from source 1 over values
    /// drawn from `draw` (a quarter of them `±0`), stepped wide and each
    /// row alone by the scalar walk and the scalar step's arithmetic (the
    /// first step's, through the library's strain rate and plane strain
    /// law): the same bits in every output.
    fn same_bits<const VP: bool>(draw: &[f64], youngs: f64, poisson: f64) {
        let mut next = values(draw, 1);
        let n = 12;
        let total = n + 4 + WIDE + 1;
        let (vel, pairs) = velocities(total, &mut next);
        let sig = stresses(total, &mut next);
        let src = stresses(total, &mut next);
        let pattern = Pattern::new(n, &mut next);
        let row = pattern.row();
        let el = IsotropicElastic::new(youngs, poisson).expect("a material");
        // constants that make the products as large as the sums they join,
        // so that a product rounded with its sum (a fused multiply-add)
        // changes the bits
        let (half_dt, rho_inv) = (0.25 + next().abs() * 1e-3, 1.0 / 2.7);
        let k = Constants::new(&el, rho_inv, half_dt);
        let (mut hv, mut hs) = ([[0.0; 2]; WIDE], [[0.0; S]; WIDE]);
        if !step::<VP>(&row, &pairs, &sig, &src, k, &mut hv, &mut hs) {
            eprintln!("this CPU has no AVX-512F: the wide runs are not taken here");
            return;
        }
        let layout = StressLayout::<2>::of(StressState::PlaneStrain);
        let bits = |x: &[f64]| x.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for b in 0..WIDE {
            let row = row.shifted(b);
            let [r] =
                row_sums::<f64, 2, S, true, true, VP, false, 1>(&row, &vel, &sig, &src, &[], &[]);
            let rate = StressState::PlaneStrain.stress_rate(&el, &strain_rate(&r.l));
            let mut sg = layout.load(&r.s) + rate * half_dt;
            if VP {
                sg += layout.load(&r.src) * half_dt;
            }
            let mut stored = [0.0; S];
            layout.store(&mut stored, &sg);
            let v = r.v + r.div * (rho_inv * half_dt);
            assert_eq!(bits(&hs[b]), bits(&stored), "σ^(n+½), row {b}");
            assert_eq!(bits(&hv[b]), bits(v.as_slice()), "v^(n+½), row {b}");
        }
    }

    /// As [`same_bits`] for the second step: the sums (with `MID`
    /// `Ĩv^{n+½}`), `vⁿ⁺¹ = vⁿ + Δt/ρ ∇̃·σ` and the trial stress
    /// `σⁿ + Δt D:ε̇`, wide and row by row.
    fn same_second_bits<const MID: bool>(draw: &[f64], youngs: f64, poisson: f64) {
        let mut next = values(draw, 7);
        let n = 12;
        let total = n + 4 + WIDE + 1;
        let (hvel, hpairs) = velocities(total, &mut next);
        let hsig = stresses(total, &mut next);
        let vel: [[f64; 2]; WIDE] = std::array::from_fn(|_| [next(), next()]);
        let sig: [[f64; S]; WIDE] = std::array::from_fn(|_| std::array::from_fn(|_| next()));
        let pattern = Pattern::new(n, &mut next);
        let row = pattern.row();
        let el = IsotropicElastic::new(youngs, poisson).expect("a material");
        let (dt, rho_inv) = (0.5 + next().abs() * 1e-3, 1.0 / 2.7);
        let k = Constants::new(&el, rho_inv, dt);
        let (mut nv, mut ns, mut nmid) = ([[0.0; 2]; WIDE], [[0.0; S]; WIDE], [[0.0; 2]; WIDE]);
        if !second::<MID>(
            &row,
            &hpairs,
            &hsig,
            (&vel, &sig),
            k,
            &mut nv,
            &mut ns,
            &mut nmid,
        ) {
            eprintln!("this CPU has no AVX-512F: the wide runs are not taken here");
            return;
        }
        let layout = StressLayout::<2>::of(StressState::PlaneStrain);
        let bits = |x: &[f64]| x.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for b in 0..WIDE {
            let row = row.shifted(b);
            let [r] = row_sums::<f64, 2, S, MID, false, false, false, 1>(
                &row,
                &hvel,
                &hsig,
                &[],
                &[],
                &[],
            );
            let v = SVector::<f64, 2>::new(vel[b][0], vel[b][1]) + r.div * (rho_inv * dt);
            let rate = StressState::PlaneStrain.stress_rate(&el, &strain_rate(&r.l));
            let sg = layout.load(&sig[b]) + rate * dt;
            let mut stored = [0.0; S];
            layout.store(&mut stored, &sg);
            assert_eq!(bits(&nv[b]), bits(v.as_slice()), "v^(n+1), row {b}");
            assert_eq!(bits(&ns[b]), bits(&stored), "trial σ^(n+1), row {b}");
            if MID {
                assert_eq!(bits(&nmid[b]), bits(r.v.as_slice()), "Ĩv^(n+½), row {b}");
            }
        }
    }

    proptest! {
        #[test]
        fn a_wide_run_is_each_rows_own_second_step(
            draw in proptest::collection::vec(-1e3f64..1e3, 64..65),
            youngs in 0.1f64..10.0,
            poisson in 0.0f64..0.49,
        ) {
            same_second_bits::<false>(&draw, youngs, poisson);
            same_second_bits::<true>(&draw, youngs, poisson);
        }

        #[test]
        fn a_wide_run_is_each_rows_own_first_step(
            draw in proptest::collection::vec(-1e3f64..1e3, 64..65),
            youngs in 0.1f64..10.0,
            poisson in 0.0f64..0.49,
        ) {
            same_bits::<false>(&draw, youngs, poisson);
            same_bits::<true>(&draw, youngs, poisson);
        }
    }
}
