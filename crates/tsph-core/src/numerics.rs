//! Small numerics shared by the stages of the step, the hourglass control
//! and the energy account: a thread-count-independent sum and the two
//! tensor contractions of the velocity–stress equations.

use rayon::prelude::*;
use tsph_kernels::Real;
use tsph_kernels::nalgebra::{SMatrix, SVector};
use tsph_materials::{Sym3, voigt_index};

/// The chunk length of [`det_sum`].
const CHUNK: usize = 4096;

/// A sum over `0..n` that does not depend on the number of threads: fixed
/// chunks summed in parallel, then the partial sums in order.
pub(crate) fn det_sum<F: Fn(usize) -> f64 + Sync>(n: usize, f: F) -> f64 {
    let nchunks = n.div_ceil(CHUNK);
    let parts: Vec<f64> = (0..nchunks)
        .into_par_iter()
        .map(|c| (c * CHUNK..((c + 1) * CHUNK).min(n)).map(&f).sum())
        .collect();
    parts.iter().sum()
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
    fn det_sum_is_the_same_for_any_thread_count() {
        let f = |i: usize| 1.0 / (1.0 + i as f64);
        let n = 3 * CHUNK + 17;
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .map(|p| p.install(|| det_sum(n, f)));
        let three = rayon::ThreadPoolBuilder::new()
            .num_threads(3)
            .build()
            .map(|p| p.install(|| det_sum(n, f)));
        assert_eq!(one.ok(), three.ok());
        let serial: f64 = (0..n).map(f).sum();
        assert!((det_sum(n, f) - serial).abs() < 1e-12 * serial);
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
