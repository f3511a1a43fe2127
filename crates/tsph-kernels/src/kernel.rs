//! The cubic B-spline kernel of Monaghan & Lattanzio (paper eq. 14).

use crate::Real;
use nalgebra::SVector;

/// The cubic B-spline kernel, eq. (14) of the paper,
///
/// ```text
///            ⎧ 2/3 − ξ² + ξ³/2   0 ≤ ξ ≤ 1
/// W(ξ) = C · ⎨ (2 − ξ)³ / 6       1 ≤ ξ ≤ 2        ξ = r / h
///            ⎩ 0                  ξ ≥ 2
/// ```
///
/// with `C = 1/h`, `15/(7π h²)`, `3/(2π h³)` in 1D, 2D, 3D, so that the
/// kernel integrates to one. The dimension is the const parameter `D`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CubicBSpline<T, const D: usize> {
    h: T,
    norm: T,
}

impl<T: Real, const D: usize> CubicBSpline<T, D> {
    /// A kernel with smoothing length `h` (m). Its support radius is `2h`.
    ///
    /// # Panics
    /// If `D` is not 1, 2 or 3, or `h` is not positive and finite (callers
    /// validate user input before; a non-positive `h` is a programming error).
    pub fn new(h: T) -> Self {
        assert!(
            h > T::zero() && h.is_finite(),
            "smoothing length must be > 0"
        );
        let pi = T::pi();
        let norm = match D {
            1 => T::one() / h,
            2 => T::of(15.0) / (T::of(7.0) * pi * h * h),
            3 => T::of(3.0) / (T::of(2.0) * pi * h * h * h),
            _ => panic!("the cubic B-spline is defined for D = 1, 2, 3"),
        };
        Self { h, norm }
    }

    /// The smoothing length `h` (m).
    pub fn smoothing_length(&self) -> T {
        self.h
    }

    /// The radius beyond which the kernel vanishes, `2h` (m).
    pub fn support_radius(&self) -> T {
        T::of(2.0) * self.h
    }

    /// `W(r)` for a distance `r ≥ 0` (unit m⁻ᴰ).
    #[inline]
    pub fn value(&self, r: T) -> T {
        let q = r / self.h;
        let two = T::of(2.0);
        if q < T::one() {
            self.norm * (T::of(2.0 / 3.0) - q * q + T::of(0.5) * q * q * q)
        } else if q < two {
            let a = two - q;
            self.norm * a * a * a / T::of(6.0)
        } else {
            T::zero()
        }
    }

    /// `dW/dr` for a distance `r ≥ 0` (unit m⁻ᴰ⁻¹).
    #[inline]
    pub fn derivative(&self, r: T) -> T {
        let q = r / self.h;
        let two = T::of(2.0);
        let d = if q < T::one() {
            -T::of(2.0) * q + T::of(1.5) * q * q
        } else if q < two {
            let a = two - q;
            -T::of(0.5) * a * a
        } else {
            T::zero()
        };
        self.norm * d / self.h
    }

    /// `∇_x W(|x − y|)`: the gradient with respect to the evaluation point
    /// `x` of the kernel centred at `y` (eq. 17: `∇W_IJ = W'/h · X_IJ/|X_IJ|`).
    #[inline]
    pub fn gradient(&self, x: &SVector<T, D>, y: &SVector<T, D>) -> SVector<T, D> {
        let d = x - y;
        let r = d.norm();
        if r <= T::zero() {
            return SVector::zeros();
        }
        d * (self.derivative(r) / r)
    }
}

/// The shape of the kernel in more than one dimension. In 1D both shapes
/// are the B-spline of eq. (14).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(rename_all = "snake_case")
)]
pub enum KernelShape {
    /// `W(|X|)`: the round kernel of eq. (14) with the `D`-dimensional
    /// normalisation (the paper's kernel; default).
    #[default]
    Radial,
    /// `W(X) = Π_d W₁(|X_d|)`: the product of the 1D B-spline along each
    /// axis, with a box support of half-width `2h`. The tensor-product
    /// B-spline of B-spline MPM (Steffen, Kirby & Berzins 2008) and of
    /// tensor-product reproducing kernels (Liu, Jun & Zhang 1995). On a
    /// lattice, a field that varies along one axis only sees exactly the 1D
    /// stencil along that axis (the other factors sum to a constant that
    /// the corrections normalise away), so a laterally uniform problem
    /// reduces to the 1D scheme to round-off; with the radial kernel it
    /// reduces to a different 1D stencil (the radial kernel summed over the
    /// lateral rows).
    TensorProduct,
}

/// A cubic B-spline kernel of either [`KernelShape`], evaluated on a
/// separation vector `d = X_I − X_J` (m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Kernel<T, const D: usize> {
    shape: KernelShape,
    radial: CubicBSpline<T, D>,
    axis: CubicBSpline<T, 1>,
}

impl<T: Real, const D: usize> Kernel<T, D> {
    /// A kernel of `shape` with smoothing length `h` (m).
    ///
    /// # Panics
    /// As [`CubicBSpline::new`].
    pub fn new(shape: KernelShape, h: T) -> Self {
        Self {
            shape,
            radial: CubicBSpline::new(h),
            axis: CubicBSpline::new(h),
        }
    }

    /// The shape.
    pub fn shape(&self) -> KernelShape {
        self.shape
    }

    /// The radius of the ball that contains the support truncated at `κh`
    /// (`support_factor` = κ): `κh` for the radial kernel, `κh√D` for the
    /// box of the tensor product (m).
    pub fn search_radius(&self, support_factor: T) -> T {
        let r = support_factor * self.radial.smoothing_length();
        match self.shape {
            KernelShape::Radial => r,
            KernelShape::TensorProduct => r * T::of(D as f64).sqrt(),
        }
    }

    /// Whether the separation `d` lies inside the support truncated at `κh`:
    /// `|d| ≤ κh` (radial) or `max_d |d_d| ≤ κh` (tensor product).
    pub fn within(&self, d: &SVector<T, D>, support_factor: T) -> bool {
        let r = support_factor * self.radial.smoothing_length();
        match self.shape {
            KernelShape::Radial => d.norm() <= r,
            KernelShape::TensorProduct => d.iter().all(|c| c.abs() <= r),
        }
    }

    /// `W(d)` (m⁻ᴰ).
    #[inline]
    pub fn value(&self, d: &SVector<T, D>) -> T {
        match self.shape {
            KernelShape::Radial => self.radial.value(d.norm()),
            KernelShape::TensorProduct => {
                d.iter().fold(T::one(), |p, c| p * self.axis.value(c.abs()))
            }
        }
    }

    /// `∇W(d)` with respect to `X_I` for `d = X_I − X_J` (m⁻ᴰ⁻¹).
    #[inline]
    pub fn gradient(&self, d: &SVector<T, D>) -> SVector<T, D> {
        match self.shape {
            KernelShape::Radial => self.radial.gradient(d, &SVector::zeros()),
            KernelShape::TensorProduct => {
                let w: SVector<T, D> = d.map(|c| self.axis.value(c.abs()));
                // W₁'(0) = 0, so the sign at c = 0 does not matter
                SVector::from_fn(|k, _| {
                    let dk = self.axis.derivative(d[k].abs()) * d[k].signum();
                    (0..D).filter(|&e| e != k).fold(dk, |p, e| p * w[e])
                })
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_tensor_product_in_1d_is_the_b_spline() {
        let r = Kernel::<f64, 1>::new(KernelShape::Radial, 0.3);
        let t = Kernel::<f64, 1>::new(KernelShape::TensorProduct, 0.3);
        for i in -70..70 {
            let d = SVector::<f64, 1>::new(i as f64 * 0.01 + 0.001);
            assert!((r.value(&d) - t.value(&d)).abs() < 1e-14);
            assert!((r.gradient(&d) - t.gradient(&d)).norm() < 1e-12);
        }
    }

    #[test]
    fn the_tensor_product_is_normalised_and_its_gradient_is_its_derivative() {
        let k = Kernel::<f64, 2>::new(KernelShape::TensorProduct, 0.4);
        let n = 200;
        let dx = 1.6 / n as f64;
        let mut sum = 0.0;
        for i in 0..n {
            for j in 0..n {
                let d = SVector::<f64, 2>::new(
                    -0.8 + (i as f64 + 0.5) * dx,
                    -0.8 + (j as f64 + 0.5) * dx,
                );
                sum += k.value(&d) * dx * dx;
            }
        }
        assert!((sum - 1.0).abs() < 1e-4, "{sum}");
        let eps = 1e-6;
        for d in [[0.1, -0.3], [-0.5, 0.2], [0.7, 0.75], [0.0, 0.33]] {
            let d = SVector::<f64, 2>::new(d[0], d[1]);
            let g = k.gradient(&d);
            for a in 0..2 {
                let mut e = SVector::<f64, 2>::zeros();
                e[a] = eps;
                let fd = (k.value(&(d + e)) - k.value(&(d - e))) / (2.0 * eps);
                assert!((fd - g[a]).abs() < 1e-6 * (1.0 + fd.abs()), "{d:?} {a}");
            }
        }
        assert_eq!(k.value(&SVector::<f64, 2>::new(0.81, 0.0)), 0.0);
        assert!(k.value(&SVector::<f64, 2>::new(0.79, 0.79)) > 0.0);
    }

    /// Integrates `W` over its support numerically (midpoint rule on a
    /// lattice) and checks that it is one in 1D, 2D and 3D.
    fn integral<const D: usize>(n: usize) -> f64 {
        let h = 0.7;
        let k = CubicBSpline::<f64, D>::new(h);
        let r = k.support_radius();
        let dx = 2.0 * r / n as f64;
        let mut sum = 0.0;
        let total = n.pow(D as u32);
        for idx in 0..total {
            let mut p = SVector::<f64, D>::zeros();
            let mut rem = idx;
            for d in 0..D {
                p[d] = -r + (rem % n) as f64 * dx + 0.5 * dx;
                rem /= n;
            }
            sum += k.value(p.norm());
        }
        sum * dx.powi(D as i32)
    }

    #[test]
    fn normalised_in_every_dimension() {
        assert!((integral::<1>(4000) - 1.0).abs() < 1e-6);
        assert!((integral::<2>(400) - 1.0).abs() < 1e-4);
        assert!((integral::<3>(100) - 1.0).abs() < 2e-3);
    }

    #[test]
    fn derivative_matches_finite_difference() {
        let k = CubicBSpline::<f64, 2>::new(0.3);
        for i in 1..60 {
            let r = i as f64 * 0.01;
            let eps = 1e-6;
            let fd = (k.value(r + eps) - k.value(r - eps)) / (2.0 * eps);
            assert!(
                (fd - k.derivative(r)).abs() < 1e-6 * (1.0 + fd.abs()),
                "r = {r}"
            );
        }
    }

    #[test]
    fn continuous_at_the_knots_and_zero_outside() {
        let k = CubicBSpline::<f64, 1>::new(1.0);
        assert!((k.value(1.0 - 1e-12) - k.value(1.0 + 1e-12)).abs() < 1e-10);
        assert_eq!(k.value(2.0), 0.0);
        assert_eq!(k.derivative(2.5), 0.0);
        assert!((k.value(0.0) - 2.0 / 3.0).abs() < 1e-15);
    }
}
