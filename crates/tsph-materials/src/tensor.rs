//! Symmetric second-order tensors in Voigt order.

use tsph_kernels::Real;
use tsph_kernels::nalgebra::SVector;

/// A symmetric 3 × 3 tensor stored as `[xx, yy, zz, yz, xz, xy]` with
/// *tensor* (not engineering) shear components. Stresses in Pa, strains and
/// strain rates dimensionless and s⁻¹.
pub type Sym3<T> = SVector<T, 6>;

/// Index of the `(i, j)` component of a [`Sym3`] (`i, j < 3`).
#[inline]
pub const fn voigt_index(i: usize, j: usize) -> usize {
    match (i, j) {
        (0, 0) => 0,
        (1, 1) => 1,
        (2, 2) => 2,
        (1, 2) | (2, 1) => 3,
        (0, 2) | (2, 0) => 4,
        _ => 5,
    }
}

/// Component names in storage order, as written to output files.
pub const VOIGT_NAMES: [&str; 6] = ["xx", "yy", "zz", "yz", "xz", "xy"];

/// `tr a`.
#[inline]
pub fn trace<T: Real>(a: &Sym3<T>) -> T {
    a[0] + a[1] + a[2]
}

/// The deviator `a − (tr a / 3) 1`.
#[inline]
pub fn deviator<T: Real>(a: &Sym3<T>) -> Sym3<T> {
    let m = trace(a) / T::of(3.0);
    let mut s = *a;
    s[0] -= m;
    s[1] -= m;
    s[2] -= m;
    s
}

/// The double contraction `a : b = a_ij b_ij`.
#[inline]
pub fn contract<T: Real>(a: &Sym3<T>, b: &Sym3<T>) -> T {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + T::of(2.0) * (a[3] * b[3] + a[4] * b[4] + a[5] * b[5])
}

/// The Von Mises equivalent stress `sqrt(3 J2) = sqrt(3/2 s:s)` (Pa).
#[inline]
pub fn von_mises<T: Real>(sigma: &Sym3<T>) -> T {
    let s = deviator(sigma);
    (T::of(1.5) * contract(&s, &s)).sqrt()
}
