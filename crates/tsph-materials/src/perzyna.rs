//! Perzyna viscoplasticity with a Von Mises yield function (paper eq. 3).

use crate::tensor::{Sym3, contract, deviator, von_mises};
use tsph_kernels::Real;

/// Errors in viscoplastic parameters.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum PerzynaError {
    /// σY must be positive and finite.
    #[error("yield stress σY = {0} Pa must be > 0")]
    YieldStress(f64),
    /// γ must be non-negative and finite.
    #[error("fluidity γ = {0} 1/s must be >= 0")]
    Fluidity(f64),
    /// N must be non-negative and finite.
    #[error("exponent N = {0} must be >= 0")]
    Exponent(f64),
    /// The floor ratio must lie in (0, 1].
    #[error("yield floor ratio = {0} must lie in (0, 1]")]
    Floor(f64),
    /// H must be finite.
    #[error("hardening modulus H = {0} Pa must be finite")]
    Hardening(f64),
}

/// Perzyna's overstress law with a Von Mises yield function,
///
/// ```text
/// ε̇vp = γ ⟨(F − F0)/F0⟩^N ∂F/∂σ,    F = sqrt(3 J2),   ∂F/∂σ = 3 s / (2F)
/// F0(ε̄vp) = max(σY + H ε̄vp, r σY),  ε̄̇vp = sqrt(2/3 ε̇vp : ε̇vp)
/// ```
///
/// (paper eq. 3; `../shared/notes/method.md`). `⟨x⟩` is the Macaulay
/// bracket; `N = 0` is a step: the rate is `γ ∂F/∂σ` when `F > F0` and zero
/// at or below yield. `H < 0` softens; the current yield stress is clipped at
/// the floor `r σY` (`r` = [`Perzyna::floor_ratio`], default 0.1 as in the
/// related codes), so that it never reaches zero.
///
/// With `∂F/∂σ` of unit equivalent norm, `ε̄̇vp = γ ⟨…⟩^N` exactly.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Perzyna<T> {
    /// Initial yield stress `σY` (Pa).
    pub yield_stress: T,
    /// Linear hardening (> 0) or softening (< 0) modulus `H` (Pa).
    pub hardening_modulus: T,
    /// Fluidity `γ` (1/s).
    pub fluidity: T,
    /// Exponent `N ≥ 0` (dimensionless).
    pub exponent: T,
    /// Floor of the current yield stress as a fraction of `σY`.
    pub floor_ratio: T,
}

/// The viscoplastic flow at one stress point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Flow<T> {
    /// `ε̇vp` (1/s), tensor components in Voigt order.
    pub strain_rate: Sym3<T>,
    /// `ε̄̇vp` (1/s).
    pub equivalent_rate: T,
}

impl<T: Real> Perzyna<T> {
    /// Validated constructor with the default floor ratio 0.1.
    pub fn new(
        yield_stress: T,
        hardening_modulus: T,
        fluidity: T,
        exponent: T,
    ) -> Result<Self, PerzynaError> {
        Self::with_floor(
            yield_stress,
            hardening_modulus,
            fluidity,
            exponent,
            T::of(0.1),
        )
    }

    /// Validated constructor with an explicit floor ratio `r ∈ (0, 1]`.
    pub fn with_floor(
        yield_stress: T,
        hardening_modulus: T,
        fluidity: T,
        exponent: T,
        floor_ratio: T,
    ) -> Result<Self, PerzynaError> {
        if !(yield_stress > T::zero() && yield_stress.is_finite()) {
            return Err(PerzynaError::YieldStress(yield_stress.to_f64()));
        }
        if !(fluidity >= T::zero() && fluidity.is_finite()) {
            return Err(PerzynaError::Fluidity(fluidity.to_f64()));
        }
        if !(exponent >= T::zero() && exponent.is_finite()) {
            return Err(PerzynaError::Exponent(exponent.to_f64()));
        }
        if !(floor_ratio > T::zero() && floor_ratio <= T::one()) {
            return Err(PerzynaError::Floor(floor_ratio.to_f64()));
        }
        if !hardening_modulus.is_finite() {
            return Err(PerzynaError::Hardening(hardening_modulus.to_f64()));
        }
        Ok(Self {
            yield_stress,
            hardening_modulus,
            fluidity,
            exponent,
            floor_ratio,
        })
    }

    /// The current yield stress `F0(ε̄vp)` (Pa), floor included.
    #[inline]
    pub fn current_yield(&self, eq_strain: T) -> T {
        (self.yield_stress + self.hardening_modulus * eq_strain)
            .max(self.floor_ratio * self.yield_stress)
    }

    /// The overstress function `φ = ⟨(F − F0)/F0⟩^N` (dimensionless), with
    /// `φ = 1` for `F > F0` and `0` otherwise when `N = 0`.
    #[inline]
    pub fn overstress(&self, f: T, f0: T) -> T {
        if f <= f0 {
            return T::zero();
        }
        if self.exponent == T::zero() {
            T::one()
        } else if self.exponent == T::one() {
            (f - f0) / f0
        } else {
            ((f - f0) / f0).powf(self.exponent)
        }
    }

    /// The flow at stress `σ` (Pa) and accumulated equivalent strain `ε̄vp`.
    #[inline]
    pub fn flow(&self, sigma: &Sym3<T>, eq_strain: T) -> Flow<T> {
        let f = von_mises(sigma);
        let f0 = self.current_yield(eq_strain);
        let phi = self.overstress(f, f0);
        if phi == T::zero() || self.fluidity == T::zero() {
            return Flow {
                strain_rate: Sym3::zeros(),
                equivalent_rate: T::zero(),
            };
        }
        let rate = self.fluidity * phi;
        let s = deviator(sigma);
        Flow {
            strain_rate: s * (rate * T::of(1.5) / f),
            equivalent_rate: rate,
        }
    }

    /// The flow over a step `dt` (s) by a backward-Euler update of the
    /// overstress: the equivalent increment `Δε̄` solves
    ///
    /// ```text
    /// Δε̄ = dt γ φ(F − k Δε̄, F0(ε̄ + Δε̄))
    /// ```
    ///
    /// where `k = n : D : n` (Pa) is the rate at which flow along
    /// `n = ∂F/∂σ` lowers `F` under the elastic law of the stress state
    /// (`3G` in 3D and plane strain, `E` in a bar), passed in by the caller.
    /// The returned rate is `Δε̄/dt` along `n`. For `dt γ k / F0 → 0` it
    /// tends to [`Perzyna::flow`]; for a stiff source (large γ, large N) it
    /// stays bounded: the stress cannot be pushed through the yield surface
    /// in one step, whatever γ, N and softening: the increment is bracketed
    /// in `[0, (F − r σY)/k]`, so the relaxed `F − k Δε̄` lies between the
    /// floor `r σY` and the trial `F` (tested for N = 0…10, γ dt up to 1e6
    /// and softening to the floor).
    ///
    /// For the paper's exponents, `N = 0` and `N = 1`, the root has a closed
    /// form ([`Perzyna::closed_form_increment`]); other exponents, and a
    /// softening that outruns the elastic relaxation (`k + H ≤ 0`), are
    /// solved by bisection to 1e-14 relative (60 halvings; at the bracket end
    /// the root is the end itself), [`Perzyna::bisected_increment`]. The two
    /// agree to 1e-12 relative, or to the bisection's resolution, wherever
    /// both apply (tested). The closed form costs 9.4 ns a stress point
    /// against the bisection's 1.04 µs (criterion, `cargo bench -p
    /// tsph-benches --bench step -- return`, the shear band's material):
    /// the bisection's dependent halvings, each with a division, twice per
    /// yielding particle and step, cost more than ten elastic
    /// particle-steps (about 0.16 µs each on one thread).
    pub fn flow_implicit(&self, sigma: &Sym3<T>, eq_strain: T, dt: T, k: T) -> Flow<T> {
        let f = von_mises(sigma);
        let f0 = self.current_yield(eq_strain);
        if f <= f0 || self.fluidity == T::zero() || !(k > T::zero()) || !(dt > T::zero()) {
            return Flow {
                strain_rate: Sym3::zeros(),
                equivalent_rate: T::zero(),
            };
        }
        let de = self
            .closed_form_increment(f, eq_strain, dt, k)
            .unwrap_or_else(|| self.bisected_increment(f, eq_strain, dt, k));
        let rate = de / dt;
        let s = deviator(sigma);
        Flow {
            strain_rate: s * (rate * T::of(1.5) / f),
            equivalent_rate: rate,
        }
    }

    /// The increment `Δε̄` of [`Perzyna::flow_implicit`] in closed form, for
    /// a trial `F = f` above the current yield stress: `None` unless `N` is
    /// 0 or 1 and `k + H > 0` (then the root is unique and the overstress,
    /// once it vanishes, stays zero). With `a = σY + H ε̄` and the floor
    /// `c = r σY`, the yield stress is `a + H Δε̄` until it reaches `c`,
    /// then `c`:
    ///
    /// - `N = 1`: `Δε̄ (a + H Δε̄) = dt γ (f − k Δε̄ − a − H Δε̄)`, the root
    ///   `2 dt γ (f − a) / (B + sqrt(B² + 4 H dt γ (f − a)))` with
    ///   `B = a + dt γ (k + H)`; past the floor
    ///   `Δε̄ = dt γ (f − c) / (c + dt γ k)`.
    /// - `N = 0`: the step law moves at `dt γ` unless that would cross the
    ///   yield surface, at `Δε̄ = (f − a) / (k + H)` (past the floor
    ///   `(f − c) / k`), where it stops.
    pub fn closed_form_increment(&self, f: T, eq_strain: T, dt: T, k: T) -> Option<T> {
        let h = self.hardening_modulus;
        let n1 = self.exponent == T::one();
        if !(n1 || self.exponent == T::zero()) || !(k + h > T::zero()) {
            return None;
        }
        let gdt = dt * self.fluidity;
        let a = self.yield_stress + h * eq_strain;
        let c = self.floor_ratio * self.yield_stress;
        // where the softened yield stress meets the floor (never, hardening)
        let floor_at = (h < T::zero()).then(|| (a - c) / -h);
        let before_floor = |de: T| floor_at.is_none_or(|x| de <= x);
        // the root while the yield stress softens or hardens, when it is
        // reached before the floor (`a ≤ c`: on the floor already)
        let off_floor = |root: T| (a > c && before_floor(root)).then_some(root);
        let de = if n1 {
            let b = a + gdt * (k + h);
            let root =
                T::of(2.0) * gdt * (f - a) / (b + (b * b + T::of(4.0) * h * gdt * (f - a)).sqrt());
            off_floor(root).unwrap_or_else(|| gdt * (f - c) / (c + gdt * k))
        } else {
            let to_surface = off_floor((f - a) / (k + h)).unwrap_or_else(|| (f - c) / k);
            gdt.min(to_surface)
        };
        // the closed forms hold where their assumptions do; anything else
        // (a non-finite or out-of-bracket value) goes to the bisection
        let hi = (f - c).max(T::zero()) / k;
        (de.is_finite() && de >= T::zero() && de <= hi).then_some(de)
    }

    /// The increment `Δε̄` of [`Perzyna::flow_implicit`] by bisection on
    /// `[0, (F − r σY)/k]` to 1e-14 relative, for any exponent.
    pub fn bisected_increment(&self, f: T, eq_strain: T, dt: T, k: T) -> T {
        let g = |de: T| {
            de - dt
                * self.fluidity
                * self.overstress(f - k * de, self.current_yield(eq_strain + de))
        };
        let mut lo = T::zero();
        let mut hi = (f - self.floor_ratio * self.yield_stress).max(T::zero()) / k;
        if g(hi) < T::zero() {
            // At `hi` F has dropped to the floor, where φ = 0 in exact
            // arithmetic; with N = 0 (a step) round-off can leave F a hair
            // above it, φ = 1 and g(hi) < 0. The root is then the bracket end:
            // the stress returned onto the floored yield surface (taking the
            // explicit increment here instead drove the stress through zero
            // to 6.5e7 Pa on the bar at γ = 1e4, 1e6).
            lo = hi;
        }
        for _ in 0..60 {
            let mid = (lo + hi) * T::of(0.5);
            if g(mid) > T::zero() {
                hi = mid;
            } else {
                lo = mid;
            }
            if hi - lo <= T::of(1e-14) * hi {
                break;
            }
        }
        (lo + hi) * T::of(0.5)
    }

    /// The dissipation density rate `σ : ε̇vp` (W/m³) of a flow.
    #[inline]
    pub fn dissipation_rate(sigma: &Sym3<T>, flow: &Flow<T>) -> T {
        contract(sigma, &flow.strain_rate)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tensor::contract;

    fn model(n: f64) -> Perzyna<f64> {
        Perzyna::new(4e5, -8e6, 1.0, n).unwrap()
    }

    #[test]
    fn uniaxial_matches_the_1d_law() {
        // 1D: ε̇vp = γ ⟨(|σ|-F0)/F0⟩^N sign σ
        let m = model(1.0);
        for s in [-9e5, -5e5, 6e5] {
            let sig = Sym3::<f64>::from_column_slice(&[s, 0.0, 0.0, 0.0, 0.0, 0.0]);
            let fl = m.flow(&sig, 0.0);
            let want = (s.abs() - 4e5) / 4e5 * s.signum();
            assert!((fl.strain_rate[0] - want).abs() < 1e-12);
            assert!((fl.strain_rate[1] + 0.5 * want).abs() < 1e-12);
            assert!((fl.equivalent_rate - want.abs()).abs() < 1e-12);
        }
    }

    #[test]
    fn step_exponent_is_zero_at_and_below_yield() {
        let m = model(0.0);
        let at = Sym3::<f64>::from_column_slice(&[-4e5, 0.0, 0.0, 0.0, 0.0, 0.0]);
        assert_eq!(m.flow(&at, 0.0).equivalent_rate, 0.0);
        let above = Sym3::<f64>::from_column_slice(&[-4.0001e5, 0.0, 0.0, 0.0, 0.0, 0.0]);
        assert_eq!(m.flow(&above, 0.0).equivalent_rate, 1.0);
        assert!((m.flow(&above, 0.0).strain_rate[0] + 1.0).abs() < 1e-15);
    }

    #[test]
    fn pure_shear_and_equivalent_rate() {
        // pure shear τ: F = sqrt(3) τ, ε̇vp_xy = γ φ 3τ/(2F)
        let m = Perzyna::new(1e5, 0.0, 2.0, 1.0).unwrap();
        let tau = 1e5;
        let sig = Sym3::<f64>::from_column_slice(&[0.0, 0.0, 0.0, 0.0, 0.0, tau]);
        let f = 3f64.sqrt() * tau;
        let phi = (f - 1e5) / 1e5;
        let fl = m.flow(&sig, 0.0);
        assert!((fl.strain_rate[5] - 2.0 * phi * 1.5 * tau / f).abs() < 1e-12);
        let eq = (2.0 / 3.0 * contract(&fl.strain_rate, &fl.strain_rate)).sqrt();
        assert!((eq - fl.equivalent_rate).abs() < 1e-12);
        // deviatoric flow: no volume change
        assert!(crate::tensor::trace(&fl.strain_rate).abs() < 1e-15);
    }

    #[test]
    fn implicit_flow_tends_to_the_explicit_one_and_stays_bounded() {
        let m = Perzyna::new(5e5, -8e6, 25.0, 1.0).unwrap();
        let sig = Sym3::<f64>::from_column_slice(&[-7e5, 0.0, 0.0, 0.0, 0.0, 0.0]);
        let e = 8e7;
        let ex = m.flow(&sig, 0.0);
        let im = m.flow_implicit(&sig, 0.0, 1e-9, e);
        assert!((im.equivalent_rate / ex.equivalent_rate - 1.0).abs() < 1e-4);
        // a huge step: the relaxed stress stays above the (softened) yield
        // stress, never below it, and the explicit rate would overshoot
        let dt = 1.0;
        let im = m.flow_implicit(&sig, 0.0, dt, e);
        let de = im.equivalent_rate * dt;
        let f_after = 7e5 - e * de;
        assert!(f_after >= m.current_yield(de) - 1e-6, "{f_after}");
        assert!(
            ex.equivalent_rate * dt * e > 7e5,
            "explicit would overshoot"
        );
        // the residual of the scalar equation vanishes
        let phi = m.overstress(f_after, m.current_yield(de));
        assert!((de - dt * 25.0 * phi).abs() < 1e-10 * de.max(1e-300));
        // N = 0: the step law returns to the surface when the rate would cross it
        let m0 = Perzyna::new(4e5, 0.0, 1.0, 0.0).unwrap();
        let s0 = Sym3::<f64>::from_column_slice(&[-4.1e5, 0.0, 0.0, 0.0, 0.0, 0.0]);
        let r = m0.flow_implicit(&s0, 0.0, 1.0, e);
        assert!(((4.1e5 - e * r.equivalent_rate) - 4e5).abs() < 1e-3);
    }

    /// The return never leaves `[r σY, F_trial]`: for N = 0…10, γ Δt from
    /// 1e-8 to 1e6 s·(1/s), softening from none to H = −E, trial stresses
    /// from just above yield to 100 σY and any accumulated strain, the
    /// relaxed `F − k Δε̄` lies between the floor and the trial value.
    #[test]
    fn the_return_stays_between_the_floor_and_the_trial_stress() {
        let e = 8e7;
        let mut worst: f64 = 0.0;
        for n in [0.0, 0.5, 1.0, 2.0, 10.0] {
            for h in [0.0, -8e6, -8e7] {
                for gdt in [1e-8, 1e-3, 1.0, 1e2, 1e4, 1e6] {
                    let m = Perzyna::new(4e5, h, 1.0, n).unwrap();
                    for eq in [0.0, 0.01, 0.0433, 0.2, 10.0] {
                        let f0 = m.current_yield(eq);
                        for over in [1.0 + 1e-12, 1.01, 1.5, 3.0, 100.0] {
                            let f = f0 * over;
                            let sig =
                                Sym3::<f64>::from_column_slice(&[-f, 0.0, 0.0, 0.0, 0.0, 0.0]);
                            let fl = m.flow_implicit(&sig, eq, gdt, e);
                            let after = f - e * fl.equivalent_rate * gdt;
                            let floor = m.floor_ratio * m.yield_stress;
                            assert!(
                                after >= floor * (1.0 - 1e-9) && after <= f,
                                "N {n}, H {h}, γΔt {gdt}, ε̄ {eq}, F {f}: F after {after}"
                            );
                            worst = worst.max((floor - after) / floor);
                        }
                    }
                }
            }
        }
        eprintln!("largest undershoot of the floor: {worst:e} of r σY");
    }

    /// The closed-form increments of `N = 0` and `N = 1` are the bisection's
    /// roots: over γ Δt from 1e-8 to 1e6, hardening, softening to the floor
    /// and past it, trial stresses from just above yield to 100 σY and any
    /// accumulated strain, they agree to 1e-12 relative or to the resolution
    /// of the residual the bisection tests, `4 ε F / (k + H)` (an overstress
    /// of 1e-12 σY is a few ulps of F; the worst ratio is printed), and the closed
    /// form is taken in every case of the paper's material (`k + H > 0`).
    #[test]
    fn the_closed_form_return_is_the_bisections_root() {
        let e: f64 = 8e7;
        let mut worst: f64 = 0.0;
        let mut closed = 0;
        for n in [0.0, 1.0] {
            for h in [8e6, 0.0, -8e6, -4e7] {
                for gdt in [1e-8, 1e-5, 1e-3, 1.0, 1e2, 1e4, 1e6] {
                    let m = Perzyna::new(4e5, h, 1.0, n).unwrap();
                    for eq in [0.0, 0.01, 0.0433, 0.2, 10.0] {
                        let f0 = m.current_yield(eq);
                        for over in [1.0 + 1e-12, 1.001, 1.01, 1.5, 3.0, 100.0] {
                            let f = f0 * over;
                            let cf = m.closed_form_increment(f, eq, gdt, e);
                            let bi = m.bisected_increment(f, eq, gdt, e);
                            let cf = cf.unwrap_or_else(|| {
                                panic!("N {n}, H {h}, γΔt {gdt}, ε̄ {eq}, F {f}: no closed form")
                            });
                            closed += 1;
                            // the bisection resolves the sign of its residual,
                            // whose stresses carry ulp(F): an uncertainty in
                            // Δε̄ of ulp(F) / (k + H), beside its 1e-14
                            let resolution = 4.0 * f64::EPSILON * f / (e + h);
                            let err = (cf - bi).abs() / (1e-12 * bi + resolution);
                            assert!(
                                err < 1.0,
                                "N {n}, H {h}, γΔt {gdt}, ε̄ {eq}, F {f}: {cf:e} against {bi:e}"
                            );
                            worst = worst.max(err);
                        }
                    }
                }
            }
        }
        assert_eq!(closed, 2 * 4 * 7 * 5 * 6);
        eprintln!("closed form against bisection: worst {worst:.3} of the tolerance");
        // other exponents and a softening faster than the relaxation have none
        let m = Perzyna::new(4e5, -8e6, 1.0, 2.0).unwrap();
        assert!(m.closed_form_increment(5e5, 0.0, 1.0, e).is_none());
        let m = Perzyna::new(4e5, -8e7, 1.0, 1.0).unwrap();
        assert!(m.closed_form_increment(5e5, 0.0, 1.0, e).is_none());
    }

    /// The closed form solves the scalar equation it stands for: with a
    /// deliberately wrong fluidity (10 % high) its residual is of the order
    /// of the increment, with the right one it is round-off.
    #[test]
    fn the_closed_form_solves_the_backward_euler_equation() {
        let (e, gdt) = (8e7, 2e-3);
        let m = Perzyna::new(5e5, -8e6, 25.0, 1.0).unwrap();
        let wrong = Perzyna::new(5e5, -8e6, 27.5, 1.0).unwrap();
        for (eq, f) in [(0.0, 6e5), (0.01, 5.5e5), (0.05, 4e5), (0.06, 2e5)] {
            let residual = |p: &Perzyna<f64>| {
                let de = p.closed_form_increment(f, eq, gdt / 25.0, e).unwrap();
                let phi = m.overstress(f - e * de, m.current_yield(eq + de));
                ((de - gdt * phi) / de).abs()
            };
            assert!(residual(&m) < 1e-13, "ε̄ {eq}, F {f}: {:e}", residual(&m));
            assert!(
                residual(&wrong) > 1e-3,
                "ε̄ {eq}, F {f}: {:e}",
                residual(&wrong)
            );
        }
    }

    #[test]
    fn softening_is_floored() {
        let m = model(1.0);
        assert_eq!(m.current_yield(0.0), 4e5);
        assert!((m.current_yield(0.01) - (4e5 - 8e4)).abs() < 1e-9);
        assert!((m.current_yield(10.0) - 4e4).abs() < 1e-9);
    }

    #[test]
    fn rejects_bad_parameters() {
        assert!(Perzyna::new(0.0, 0.0, 1.0, 1.0).is_err());
        assert!(Perzyna::new(1.0, 0.0, -1.0, 1.0).is_err());
        assert!(Perzyna::new(1.0, 0.0, 1.0, -1.0).is_err());
        assert!(Perzyna::with_floor(1.0, 0.0, 1.0, 1.0, 0.0).is_err());
    }
}
