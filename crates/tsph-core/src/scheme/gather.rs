//! Reading an operator's sources: particles first, then their images.

use crate::boundary::mirror::Ghosts;
use crate::state::StressArray;
use tsph_kernels::Real;
use tsph_kernels::nalgebra::SVector;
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
