//! Small numerics shared by the stages of the step, the hourglass control
//! and the energy account: a thread-count-independent (exact) sum and the two
//! tensor contractions of the velocity–stress equations.

use crate::exact::ExactSum;
use crate::runs::Runs;
use tsph_kernels::Real;
use tsph_kernels::nalgebra::{SMatrix, SVector};
use tsph_materials::{Sym3, voigt_index};

/// The terms of one accumulator of [`exact_over`].
pub(crate) const CHUNK: usize = 4096;

/// Runs `f` on a worker of the global rayon pool when called from outside
/// every pool, else where it is. Each parallel loop called from outside a
/// pool hands its work to the pool and sleeps until it is done; a step of
/// a few hundred particles has a dozen such loops, and the hand-offs were
/// most of its wall time (`tsph run` of the 3 × 21 cantilever: 200 µs a
/// step with the machine busy, against 40 µs in the pool). One hand-off
/// for the whole of `f` instead. Not for work that waits on other threads
/// outside the pool (a rank of a distributed run waiting for its halo): it
/// could hold every worker. A time loop of many small steps and reads of
/// the account (a study's) runs faster wrapped whole in it: no hand-off
/// per step at all.
pub fn on_pool<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    if rayon::current_thread_index().is_some() {
        f()
    } else {
        rayon::scope(|_| f())
    }
}

/// The exact accumulator of `f(i)` over the indices `targets`: a sum that
/// depends neither on the number of threads nor on how the terms are
/// split between them or between ranks; each thread accumulates its terms
/// exactly ([`ExactSum`]) and the total is rounded once, when read.
pub(crate) fn exact_over<F: Fn(usize) -> f64 + Sync>(targets: &Runs, f: F) -> ExactSum {
    exact_fold(targets, |s, range| range.for_each(|i| s.add(f(i))))
}

/// [`exact_over`] of a pass that adds the terms of a range of targets
/// itself (`add(s, range)`), several at a time where it can.
pub(crate) fn exact_fold<F>(targets: &Runs, add: F) -> ExactSum
where
    F: Fn(&mut ExactSum, std::ops::Range<usize>) + Sync + Send,
{
    // one accumulator per chunk, filled in place (a fold would move the
    // 0.5 kB accumulator once per term)
    targets.par_fold(CHUNK, ExactSum::new, add, |mut a, b| {
        a.merge(&b);
        a
    })
}

/// `ε̇ = sym(L)` of a `D × D` velocity gradient, as a 3D tensor.
#[inline]
pub(crate) fn strain_rate<T: Real, const D: usize>(l: &SMatrix<T, D, D>) -> Sym3<T> {
    let mut e = Sym3::zeros();
    let half = T::of(0.5);
    for i in 0..D {
        for j in i..D {
            e[voigt_index(i, j)] = half * (l[(i, j)] + l[(j, i)]);
        }
    }
    e
}

/// `(σ g)_i = Σ_k σ_ik g_k` for `i, k < D`: the contribution of one source to
/// `div σ`.
#[inline]
pub(crate) fn stress_dot<T: Real, const D: usize>(s: &Sym3<T>, g: &SVector<T, D>) -> SVector<T, D> {
    let mut r = SVector::<T, D>::zeros();
    for i in 0..D {
        let mut acc = T::zero();
        for k in 0..D {
            acc += s[voigt_index(i, k)] * g[k];
        }
        r[i] = acc;
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_over_is_the_same_for_any_thread_count() {
        let f = |i: usize| 1.0 / (1.0 + i as f64);
        let n = 3 * CHUNK + 17;
        let sum = || exact_over(&Runs::all(n), f).value();
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .map(|p| p.install(sum));
        let three = rayon::ThreadPoolBuilder::new()
            .num_threads(3)
            .build()
            .map(|p| p.install(sum));
        assert_eq!(one.ok(), three.ok());
        let serial: f64 = (0..n).map(f).sum();
        assert!((sum() - serial).abs() < 1e-12 * serial);
        // and is the exact sum, however the range is split
        assert_eq!(sum(), crate::exact::exact_sum((0..n).map(f)));
        let mut halves = exact_over(&Runs::from(0..n / 3), f);
        halves.merge(&exact_over(&Runs::from(n / 3..n), f));
        assert_eq!(halves.value(), sum());
        // and over scattered runs
        let odd: Vec<bool> = (0..n).map(|i| (i / 100) % 2 == 1).collect();
        let even: Vec<bool> = odd.iter().map(|m| !m).collect();
        let mut parts = exact_over(&Runs::from_mask(&odd), f);
        parts.merge(&exact_over(&Runs::from_mask(&even), f));
        assert_eq!(parts.value(), sum());
    }

    #[test]
    fn strain_rate_is_the_symmetric_part_and_stress_dot_contracts() {
        let l = SMatrix::<f64, 2, 2>::new(1.0, 2.0, 4.0, 3.0);
        let e = strain_rate(&l);
        assert_eq!(e[voigt_index(0, 0)], 1.0);
        assert_eq!(e[voigt_index(1, 1)], 3.0);
        assert_eq!(e[voigt_index(0, 1)], 3.0);
        assert_eq!(e[voigt_index(2, 2)], 0.0);
        let mut s = Sym3::<f64>::zeros();
        s[voigt_index(0, 0)] = 2.0;
        s[voigt_index(0, 1)] = 5.0;
        s[voigt_index(1, 1)] = 7.0;
        let r = stress_dot(&s, &SVector::<f64, 2>::new(1.0, 10.0));
        assert_eq!(r, SVector::<f64, 2>::new(52.0, 75.0));
    }
}
