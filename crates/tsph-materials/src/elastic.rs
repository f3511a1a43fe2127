//! Isotropic linear elasticity and the stress states of reduced dimensions.

use crate::tensor::{Sym3, trace};
use tsph_kernels::Real;

/// Errors in elastic parameters.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum ElasticError {
    /// E must be positive and finite.
    #[error("Young's modulus E = {0} Pa must be > 0")]
    YoungsModulus(f64),
    /// ν must lie in (−1, 0.5).
    #[error("Poisson's ratio ν = {0} must lie in (-1, 0.5)")]
    PoissonRatio(f64),
    /// Moduli given in another form that do not give a valid (E, ν).
    #[error("the moduli given ({0}) do not describe a stable isotropic solid")]
    Moduli(String),
}

/// Isotropic linear elasticity `σ = λ tr(ε) 1 + 2G ε`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IsotropicElastic<T> {
    youngs_modulus: T,
    poisson_ratio: T,
}

/// An error when the `E` and `ν` derived from a pair of moduli (`given`)
/// are not finite: the moduli are too large for the float type.
fn finite_derived<T: Real>(e: T, nu: T, given: impl Fn() -> String) -> Result<(), ElasticError> {
    if e.is_finite() && nu.is_finite() {
        return Ok(());
    }
    Err(ElasticError::Moduli(format!(
        "{}: the Young's modulus and Poisson's ratio computed from them are not finite (the moduli overflow the float type)",
        given()
    )))
}

impl<T: Real> IsotropicElastic<T> {
    /// From Young's modulus `E` (Pa, > 0) and Poisson's ratio `ν` (in (−1, 0.5)).
    pub fn new(youngs_modulus: T, poisson_ratio: T) -> Result<Self, ElasticError> {
        if !(youngs_modulus > T::zero() && youngs_modulus.is_finite()) {
            return Err(ElasticError::YoungsModulus(youngs_modulus.to_f64()));
        }
        if !(poisson_ratio > -T::one() && poisson_ratio < T::of(0.5)) {
            return Err(ElasticError::PoissonRatio(poisson_ratio.to_f64()));
        }
        Ok(Self {
            youngs_modulus,
            poisson_ratio,
        })
    }

    /// From the Lamé constants `λ` and `G` (Pa).
    pub fn from_lame(lambda: T, shear: T) -> Result<Self, ElasticError> {
        if !(shear > T::zero()) || !(lambda + shear > T::zero()) {
            return Err(ElasticError::Moduli(format!(
                "λ = {}, G = {}",
                lambda.to_f64(),
                shear.to_f64()
            )));
        }
        let e = shear * (T::of(3.0) * lambda + T::of(2.0) * shear) / (lambda + shear);
        let nu = lambda / (T::of(2.0) * (lambda + shear));
        finite_derived(e, nu, || {
            format!("λ = {:e}, G = {:e}", lambda.to_f64(), shear.to_f64())
        })?;
        Self::new(e, nu)
    }

    /// From the bulk modulus `K` and the shear modulus `G` (Pa).
    pub fn from_bulk_shear(bulk: T, shear: T) -> Result<Self, ElasticError> {
        if !(bulk > T::zero()) || !(shear > T::zero()) {
            return Err(ElasticError::Moduli(format!(
                "K = {}, G = {}",
                bulk.to_f64(),
                shear.to_f64()
            )));
        }
        let e = T::of(9.0) * bulk * shear / (T::of(3.0) * bulk + shear);
        let nu =
            (T::of(3.0) * bulk - T::of(2.0) * shear) / (T::of(2.0) * (T::of(3.0) * bulk + shear));
        finite_derived(e, nu, || {
            format!("K = {:e}, G = {:e}", bulk.to_f64(), shear.to_f64())
        })?;
        Self::new(e, nu)
    }

    /// Young's modulus `E` (Pa).
    pub fn youngs_modulus(&self) -> T {
        self.youngs_modulus
    }
    /// Poisson's ratio `ν`.
    pub fn poisson_ratio(&self) -> T {
        self.poisson_ratio
    }
    /// Shear modulus `G = E / (2(1 + ν))` (Pa).
    pub fn shear_modulus(&self) -> T {
        self.youngs_modulus / (T::of(2.0) * (T::one() + self.poisson_ratio))
    }
    /// Lamé's first constant `λ = E ν / ((1 + ν)(1 − 2ν))` (Pa).
    pub fn lame_lambda(&self) -> T {
        let nu = self.poisson_ratio;
        self.youngs_modulus * nu / ((T::one() + nu) * (T::one() - T::of(2.0) * nu))
    }
    /// Bulk modulus `K = E / (3(1 − 2ν))` (Pa).
    pub fn bulk_modulus(&self) -> T {
        self.youngs_modulus / (T::of(3.0) * (T::one() - T::of(2.0) * self.poisson_ratio))
    }
    /// Constrained (P-wave) modulus `λ + 2G = E(1 − ν)/((1 + ν)(1 − 2ν))` (Pa).
    pub fn constrained_modulus(&self) -> T {
        self.lame_lambda() + T::of(2.0) * self.shear_modulus()
    }

    /// `a : C⁻¹ : b` (J/m³ for stresses in Pa): the symmetric bilinear form
    /// of [`Self::energy_density`], `energy_density(σ) = ½ σ:C⁻¹:σ`.
    pub fn energy_bilinear(&self, a: &Sym3<T>, b: &Sym3<T>) -> T {
        let e = self.youngs_modulus;
        let nu = self.poisson_ratio;
        let ab = a[0] * b[0]
            + a[1] * b[1]
            + a[2] * b[2]
            + T::of(2.0) * (a[3] * b[3] + a[4] * b[4] + a[5] * b[5]);
        ((T::one() + nu) * ab - nu * trace(a) * trace(b)) / e
    }

    /// `½ σ : C⁻¹ : σ` (J/m³), the elastic energy density of the full 3D
    /// stress `σ`. Valid for every [`StressState`], because each of them is a
    /// 3D stress state with some components constrained.
    pub fn energy_density(&self, sigma: &Sym3<T>) -> T {
        let e = self.youngs_modulus;
        let nu = self.poisson_ratio;
        let tr = trace(sigma);
        let s2 = sigma[0] * sigma[0]
            + sigma[1] * sigma[1]
            + sigma[2] * sigma[2]
            + T::of(2.0) * (sigma[3] * sigma[3] + sigma[4] * sigma[4] + sigma[5] * sigma[5]);
        ((T::one() + nu) * s2 - nu * tr * tr) / (T::of(2.0) * e)
    }
}

/// Which stress components a reduced-dimension model carries, and how the
/// elastic law is constrained.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StressState {
    /// 1D bar, `σ = σ_xx e_x ⊗ e_x` (lateral faces free): `σ̇_xx = E ε̇_xx`.
    UniaxialStress,
    /// 2D, `ε_zz = 0`: `σ_xx, σ_yy, σ_xy` and the out-of-plane `σ_zz` (needed
    /// for the Von Mises invariant) from the full isotropic law.
    PlaneStrain,
    /// 2D, `σ_zz = σ_xz = σ_yz = 0`: the reduced law
    /// `σ̇ = E/(1−ν²) [ε̇xx + ν ε̇yy, ε̇yy + ν ε̇xx, (1−ν) ε̇xy]`.
    PlaneStress,
    /// 3D, all six components.
    ThreeD,
}

impl StressState {
    /// The stress rate `σ̇` caused by a strain rate `ε̇` (s⁻¹, tensor Voigt
    /// components; entries that the state does not resolve, e.g. `ε̇_zz` in
    /// plane strain, are ignored) under this state's constraints: this is
    /// the flux term `D : ε̇` of eq. (2) and (6). Linear in `ε̇`, so the
    /// viscoplastic source of eq. (6) is `−stress_rate(ε̇vp)`.
    #[inline]
    pub fn stress_rate<T: Real>(&self, el: &IsotropicElastic<T>, eps: &Sym3<T>) -> Sym3<T> {
        let mut s = Sym3::<T>::zeros();
        match self {
            StressState::UniaxialStress => {
                s[0] = el.youngs_modulus * eps[0];
            }
            StressState::PlaneStrain => {
                let lam = el.lame_lambda();
                let g2 = T::of(2.0) * el.shear_modulus();
                // ε̇zz of the total strain is zero; a plastic ε̇vp_zz is kept.
                let tr = eps[0] + eps[1] + eps[2];
                s[0] = lam * tr + g2 * eps[0];
                s[1] = lam * tr + g2 * eps[1];
                s[2] = lam * tr + g2 * eps[2];
                s[5] = g2 * eps[5];
            }
            StressState::PlaneStress => {
                let e = el.youngs_modulus;
                let nu = el.poisson_ratio;
                let f = e / (T::one() - nu * nu);
                s[0] = f * (eps[0] + nu * eps[1]);
                s[1] = f * (eps[1] + nu * eps[0]);
                s[5] = f * (T::one() - nu) * eps[5];
            }
            StressState::ThreeD => {
                let lam = el.lame_lambda();
                let g2 = T::of(2.0) * el.shear_modulus();
                let tr = trace(eps);
                for k in 0..3 {
                    s[k] = lam * tr + g2 * eps[k];
                }
                for k in 3..6 {
                    s[k] = g2 * eps[k];
                }
            }
        }
        s
    }

    /// The fastest elastic wave speed (m/s) for density `rho` (kg/m³):
    /// `sqrt(E/ρ)` in a bar, `sqrt(E/((1−ν²)ρ))` in plane stress and the
    /// P-wave speed `sqrt((λ+2G)/ρ)` in plane strain and 3D.
    pub fn wave_speed<T: Real>(&self, el: &IsotropicElastic<T>, rho: T) -> T {
        let m = match self {
            StressState::UniaxialStress => el.youngs_modulus,
            StressState::PlaneStress => {
                el.youngs_modulus / (T::one() - el.poisson_ratio * el.poisson_ratio)
            }
            StressState::PlaneStrain | StressState::ThreeD => el.constrained_modulus(),
        };
        (m / rho).sqrt()
    }

    /// The spatial dimension this state belongs to.
    pub fn dimension(&self) -> usize {
        match self {
            StressState::UniaxialStress => 1,
            StressState::PlaneStrain | StressState::PlaneStress => 2,
            StressState::ThreeD => 3,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overflowing_moduli_are_named_not_reported_as_nan() {
        let e = IsotropicElastic::<f64>::from_lame(1e308, 1e308).expect_err("overflow");
        assert!(e.to_string().contains("not finite"), "{e}");
        assert!(!e.to_string().contains("NaN Pa"), "{e}");
        assert!(IsotropicElastic::<f64>::from_bulk_shear(1e308, 1e308).is_err());
    }

    #[test]
    fn conversions_round_trip() {
        let el = IsotropicElastic::<f64>::new(8e7, 0.3).unwrap();
        let a = IsotropicElastic::from_lame(el.lame_lambda(), el.shear_modulus()).unwrap();
        let b = IsotropicElastic::from_bulk_shear(el.bulk_modulus(), el.shear_modulus()).unwrap();
        for x in [a, b] {
            assert!((x.youngs_modulus() / 8e7 - 1.0).abs() < 1e-12);
            assert!((x.poisson_ratio() - 0.3).abs() < 1e-12);
        }
        assert!(IsotropicElastic::new(1.0, 0.5).is_err());
        assert!(IsotropicElastic::new(-1.0, 0.2).is_err());
        assert!(IsotropicElastic::new(f64::NAN, 0.2).is_err());
    }

    #[test]
    fn energy_is_half_stress_times_strain() {
        let el = IsotropicElastic::new(2e9, 0.25).unwrap();
        let eps = Sym3::<f64>::from_column_slice(&[1e-3, -2e-4, 3e-4, 1e-4, -5e-5, 2e-4]);
        let sig = StressState::ThreeD.stress_rate(&el, &eps);
        let w = 0.5 * crate::tensor::contract(&sig, &eps);
        assert!((el.energy_density(&sig) / w - 1.0).abs() < 1e-12);
    }

    #[test]
    fn plane_states_satisfy_their_constraints() {
        let el = IsotropicElastic::new(1e8, 0.3).unwrap();
        let eps = Sym3::<f64>::from_column_slice(&[1e-3, 4e-4, 0.0, 0.0, 0.0, 2e-4]);
        let ps = StressState::PlaneStress.stress_rate(&el, &eps);
        // plane stress: the full law with the ε_zz that makes σ_zz vanish
        let ezz = -el.poisson_ratio() / (1.0 - el.poisson_ratio()) * (eps[0] + eps[1]);
        let mut e3 = eps;
        e3[2] = ezz;
        let full = StressState::ThreeD.stress_rate(&el, &e3);
        assert!(full[2].abs() < 1e-6);
        for k in [0, 1, 5] {
            assert!((full[k] - ps[k]).abs() < 1e-6 * full[k].abs().max(1.0));
        }
        let pe = StressState::PlaneStrain.stress_rate(&el, &eps);
        let f3 = StressState::ThreeD.stress_rate(&el, &eps);
        assert_eq!(pe, f3);
    }
}
