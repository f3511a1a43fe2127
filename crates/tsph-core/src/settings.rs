//! The numerical settings of a run: one type, its option enums, every range
//! and every coupling between options in [`Settings::validate`], and the
//! time step derived from them once ([`TimeStep`]).
//!
//! With the `serde` feature the types (de)serialise as the scene file's
//! `discretisation` object (`docs/scene-reference.md`): snake_case names,
//! unknown fields rejected, every field defaulted.

use tsph_kernels::{Correction, KernelShape, Real};

/// Numerical parameters of the scheme. Defaults: [`Settings::default`].
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(deny_unknown_fields, default)
)]
pub struct Settings<T> {
    /// Smoothing length over the smallest real spacing, `h/Δx`, in (0, 10]
    /// (default 1.0). On a lattice with different spacings per axis the
    /// kernel is stretched like the lattice, `h_d = (h/Δx) Δx_d`.
    pub smoothing_ratio: T,
    /// Support radius over the smoothing length, `κ` (> 0, default 2: the
    /// support of the cubic B-spline, eq. 14).
    pub support_factor: T,
    /// Operator corrections (default [`Correction::Complete`], eqs. 18–20).
    pub correction: Correction,
    /// Kernel shape (default [`KernelShape::Radial`], eq. 14).
    pub kernel: KernelShape,
    /// Courant number `C` in `Δt = C Δx / c`, in (0, 10] (default 0.5; the
    /// stability limit depends on `h/Δx`, see ARCHITECTURE.md, "Stability").
    pub courant: T,
    /// An explicit time step (s, > 0) that overrides the Courant number.
    /// Default none.
    #[cfg_attr(feature = "serde", serde(skip_serializing_if = "Option::is_none"))]
    pub time_step: Option<T>,
    /// The run stops as unstable when the kinetic plus elastic energy exceeds
    /// this many times the energy that entered the body (initial energy plus
    /// the largest |external work| so far; in (0, 1000], default 10: a
    /// larger limit would let a run that created that much energy be
    /// reported as completed).
    pub energy_growth_limit: T,
    /// A run that ends with its energy account missing more than this
    /// fraction of the energy that entered the body (`|residual| /
    /// (initial + |external work|)`, in (0, 1], default 0.5) is reported as
    /// `suspect`, not completed: its fields are not a result.
    pub energy_residual_limit: T,
    /// How symmetry and traction-free sides close the operators (default
    /// [`BoundaryTreatment::Mirror`]).
    pub boundary_treatment: BoundaryTreatment,
    /// How the viscoplastic source is evaluated (default
    /// [`SourceUpdate::Explicit`], as published).
    pub source_update: SourceUpdate,
    /// The images across traction-free and traction sides (default
    /// [`FreeFaceImage::Parity`]).
    pub free_face_image: FreeFaceImage,
    /// How the displacement is integrated (default
    /// [`DisplacementUpdate::Trapezoid`]).
    pub displacement_update: DisplacementUpdate,
    /// Mass-proportional damping `α` (1/s, ≥ 0, default 0): each step ends
    /// with `v ← v e^{−α Δt}`. It vanishes at rest, so it does not change a
    /// static answer; the energy it removes is the account's `damped` term.
    pub mass_damping: T,
    /// Strength `α` of the hourglass control (dimensionless, ≥ 0, default 0
    /// = off, the published scheme): a conservative penalty on the part of
    /// the displacement field no quadratic field explains, which gives the
    /// zero-energy checkerboard modes of the 2D/3D lattice a stiffness
    /// `∝ α E`; see [`crate::hourglass`]. Needed for static loads in 2D
    /// (the cantilever); changes smooth answers by `O(α Δx² ∂³u)`. Requires
    /// [`DisplacementUpdate::Midpoint`].
    pub hourglass: T,
    /// An absolute smoothing length `h` (m, > 0) that overrides
    /// `smoothing_ratio` and keeps the kernel round (for lattices whose
    /// spacings differ much per axis, e.g. the paper's beam: 0.05 m along,
    /// 0.01 m across). Default none.
    #[cfg_attr(feature = "serde", serde(skip_serializing_if = "Option::is_none"))]
    pub smoothing_length: Option<T>,
    /// Run a scene whose Courant number is above the von Neumann limit of
    /// its operators (default false: such a scene is refused with the limit
    /// and the fix; [`crate::stability::von_neumann_courant_limit`]).
    /// For studies of the instability itself.
    #[cfg_attr(feature = "serde", serde(skip_serializing_if = "std::ops::Not::not"))]
    pub allow_unstable_courant: bool,
    /// The float type of the run's state, operators and arithmetic
    /// (default [`Precision::F64`]). The core is generic over it: the
    /// driver (`tsph-io`) builds `Solver<f32, D>` or `Solver<f64, D>` from
    /// this field; a `Settings<T>` does not check that `T` matches it.
    #[cfg_attr(feature = "serde", serde(skip_serializing_if = "Precision::is_f64"))]
    pub precision: Precision,
}

/// The float type a run computes in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(rename_all = "snake_case")
)]
pub enum Precision {
    /// IEEE double precision (the default).
    #[default]
    F64,
    /// IEEE single precision: half the bytes of the state and operators;
    /// its accuracy cost is measured by the bar study (README, "Studies").
    F32,
}

impl Precision {
    /// True for the default, [`Precision::F64`].
    pub fn is_f64(&self) -> bool {
        *self == Precision::F64
    }
}

/// How the viscoplastic source `S = −D:ε̇vp` (eq. 3) is evaluated.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(rename_all = "snake_case")
)]
pub enum SourceUpdate {
    /// The rate of eq. (3) at the current stress (the published scheme).
    /// Stiff when `E γ Δt / σY` is not small.
    #[default]
    Explicit,
    /// The rate of a backward-Euler update of the overstress over the time
    /// the source acts (Δt/2 at the real particles for the first step, Δt
    /// at the virtual particles for the second), see
    /// [`tsph_materials::Perzyna::flow_implicit`]. Its limits with
    /// softening are in ARCHITECTURE.md, "Stability".
    Implicit,
    /// As `Implicit` for the first step; in the second, each real particle
    /// relaxes its own trial stress `σⁿ + Δt C:ε̇^{n+½}` by the backward-Euler
    /// update over Δt (a return mapping), instead of adding the source
    /// interpolated from the virtual particles (eq. 24). A real particle's
    /// stress then never stays above the yield surface it has reached, also
    /// at boundary particles, whose interpolated source is an extrapolation
    /// from one side. The shear-band scene uses it.
    Local,
}

impl SourceUpdate {
    /// The scene-file name: `explicit`, `implicit` or `local`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Explicit => "explicit",
            Self::Implicit => "implicit",
            Self::Local => "local",
        }
    }
}

/// How the real particles' displacement `u` follows the scheme's velocity.
///
/// The velocity–stress scheme never needs `u`; it is an output and the
/// state of the hourglass control. At a steady state under a constant load
/// the real velocity `vⁿ` of the two-step scheme is not zero: the first
/// step's `v^{n+½} = Ĩvⁿ + Δt/(2ρ)(∇̃·σⁿ + b)` has zero strain rate, and
/// `∇̃·σⁿ + b` at the virtual particles (the real stresses' divergence) is
/// not zero, so `vⁿ = O(Δt)` and a displacement integrated from it creeps
/// linearly for ever (ARCHITECTURE.md, "Zero-energy modes and the
/// cantilever").
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(rename_all = "snake_case")
)]
pub enum DisplacementUpdate {
    /// `uⁿ⁺¹ = uⁿ + Δt (vⁿ + vⁿ⁺¹)/2` (the trapezoid rule on the real
    /// velocities). The default.
    #[default]
    Trapezoid,
    /// `uⁿ⁺¹ = uⁿ + Δt Ĩ v^{n+½}`: the midpoint rule with the half-step
    /// velocity the second step's strain rate is computed from,
    /// interpolated to the real particle (eq. 24's operators). Then
    /// `∇u` accumulates the same velocity field the stress does, and `u`
    /// is at rest when the stresses are. Prescribed velocity components
    /// keep the trapezoid rule, so prescribed motions stay exact. The
    /// hourglass control acts on this `u`, so it requires this update;
    /// with free faces use it with [`FreeFaceImage::Linear`].
    Midpoint,
}

/// The images across traction-free (and traction) sides under
/// [`BoundaryTreatment::Mirror`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(rename_all = "snake_case")
)]
pub enum FreeFaceImage {
    /// Reflected with the free face's parities (`σ_nn`, `σ_nt` odd, the rest
    /// even). Exact for fields even about the face; the even image of a
    /// field linear across the face (bending) has zero normal slope there.
    #[default]
    Parity,
    /// On every traction-free and traction side, every component continued
    /// odd about its face value, `f(x̃) = 2 f(x_f) − f(x)` (see
    /// [`crate::mirror`], "Linear continuation"): exact for constant and
    /// linear fields. Needs particles on lattice columns normal to the face
    /// (generated lattices). Not the default: its stability depends on the
    /// set (ARCHITECTURE.md, "Stability"); for beams, checked with the
    /// `scene_spectral_radius` example.
    Linear,
}

/// How the operators are closed at symmetry and traction-free sides.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(rename_all = "snake_case")
)]
pub enum BoundaryTreatment {
    /// Mirror particles across every side selected by a `Side` group with a
    /// symmetry (fixed or moving), traction-free, traction or `fixed`
    /// (no-slip wall) condition (see [`crate::mirror`]), plus the conditions
    /// imposed on the boundary particles, and the free-face stress rate on
    /// traction-free faces. Removes the growing modes of the direct
    /// treatment at those sides.
    #[default]
    Mirror,
    /// The scheme as published: conditions imposed on the boundary
    /// particles only. Has growing modes in 2D at symmetry and
    /// traction-free edges (tested in `tests/stability.rs`); stable in 1D
    /// and on fully held blocks.
    Direct,
}

impl<T: Real> Default for Settings<T> {
    fn default() -> Self {
        Self {
            smoothing_ratio: T::one(),
            support_factor: T::of(2.0),
            correction: Correction::Complete,
            kernel: KernelShape::Radial,
            courant: T::of(0.5),
            time_step: None,
            energy_growth_limit: T::of(10.0),
            energy_residual_limit: T::of(0.5),
            boundary_treatment: BoundaryTreatment::Mirror,
            source_update: SourceUpdate::Explicit,
            mass_damping: T::zero(),
            free_face_image: FreeFaceImage::Parity,
            displacement_update: DisplacementUpdate::Trapezoid,
            hourglass: T::zero(),
            smoothing_length: None,
            allow_unstable_courant: false,
            precision: Precision::F64,
        }
    }
}

/// A setting out of its range, or a combination of settings that is not
/// supported: the field (its name in the scene's `discretisation`), the
/// value given and what is allowed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{field} = {value}: {allowed}")]
pub struct SettingsError {
    /// The field name (`courant`, `hourglass`, ...).
    pub field: &'static str,
    /// The value given, as written in a scene.
    pub value: String,
    /// What is allowed, and why.
    pub allowed: String,
}

/// A number as the error messages print it: plain for 1e-4 ≤ |x| < 1e6
/// (and 0), in exponent notation otherwise (`1e308`, not 309 digits).
pub fn show(x: f64) -> String {
    let a = x.abs();
    if x == 0.0 || (1e-4..1e6).contains(&a) || !x.is_finite() {
        format!("{x}")
    } else {
        format!("{x:e}")
    }
}

impl<T: Real> Settings<T> {
    /// Checks every range and every coupling between options. Ranges:
    /// `smoothing_ratio` and `courant` in (0, 10]; `energy_growth_limit` in
    /// (0, 1000]; `energy_residual_limit` in (0, 1]; `support_factor`, `time_step` and `smoothing_length` > 0;
    /// `mass_damping` and `hourglass` ≥ 0; all finite. Couplings: the
    /// hourglass control needs the midpoint displacement (on the trapezoid
    /// integral the `O(Δt)` steady real velocity keeps loading the control
    /// and a loaded body never comes to rest), and linear-continuation
    /// images exist only under the mirror treatment.
    pub fn validate(&self) -> Result<(), SettingsError> {
        let bad = |field, v: T, allowed: &str| SettingsError {
            field,
            value: show(v.to_f64()),
            allowed: allowed.to_string(),
        };
        let positive = |field, v: T, unit: &str| {
            if v > T::zero() && v.is_finite() {
                Ok(())
            } else {
                Err(bad(
                    field,
                    v,
                    &format!("must be a finite number > 0 ({unit})"),
                ))
            }
        };
        let at_most_ten = |field, v: T| {
            positive(field, v, "dimensionless")?;
            if v > T::of(10.0) {
                return Err(bad(field, v, "must lie in (0, 10]"));
            }
            Ok(())
        };
        let non_negative = |field, v: T, unit: &str| {
            if v >= T::zero() && v.is_finite() {
                Ok(())
            } else {
                Err(bad(
                    field,
                    v,
                    &format!("must be a finite number >= 0 ({unit})"),
                ))
            }
        };
        at_most_ten("smoothing_ratio", self.smoothing_ratio)?;
        positive("support_factor", self.support_factor, "dimensionless")?;
        at_most_ten("courant", self.courant)?;
        if let Some(dt) = self.time_step {
            positive("time_step", dt, "s")?;
        }
        if let Some(h) = self.smoothing_length {
            positive("smoothing_length", h, "m")?;
        }
        positive(
            "energy_growth_limit",
            self.energy_growth_limit,
            "dimensionless",
        )?;
        if self.energy_growth_limit > T::of(1000.0) {
            return Err(bad(
                "energy_growth_limit",
                self.energy_growth_limit,
                "must lie in (0, 1000]: a run that creates more energy than that is not a result",
            ));
        }
        let r = self.energy_residual_limit;
        if !(r > T::zero() && r <= T::one()) {
            return Err(bad("energy_residual_limit", r, "must lie in (0, 1]"));
        }
        non_negative("mass_damping", self.mass_damping, "1/s")?;
        non_negative("hourglass", self.hourglass, "dimensionless")?;
        if self.hourglass > T::zero() && self.displacement_update != DisplacementUpdate::Midpoint {
            return Err(bad(
                "hourglass",
                self.hourglass,
                "the hourglass control needs displacement_update = \"midpoint\" (on the trapezoid displacement a loaded body never comes to rest)",
            ));
        }
        if self.free_face_image == FreeFaceImage::Linear
            && self.boundary_treatment != BoundaryTreatment::Mirror
        {
            return Err(SettingsError {
                field: "free_face_image",
                value: "\"linear\"".into(),
                allowed: "linear-continuation images need boundary_treatment = \"mirror\" (the direct treatment has no images)".into(),
            });
        }
        Ok(())
    }

    /// The same settings in another float type.
    pub fn cast<U: Real>(&self) -> Settings<U> {
        let c = |x: T| U::of(x.to_f64());
        Settings {
            smoothing_ratio: c(self.smoothing_ratio),
            support_factor: c(self.support_factor),
            correction: self.correction,
            kernel: self.kernel,
            courant: c(self.courant),
            time_step: self.time_step.map(c),
            energy_growth_limit: c(self.energy_growth_limit),
            energy_residual_limit: c(self.energy_residual_limit),
            boundary_treatment: self.boundary_treatment,
            source_update: self.source_update,
            free_face_image: self.free_face_image,
            displacement_update: self.displacement_update,
            mass_damping: c(self.mass_damping),
            hourglass: c(self.hourglass),
            smoothing_length: self.smoothing_length.map(c),
            allow_unstable_courant: self.allow_unstable_courant,
            precision: self.precision,
        }
    }
}

/// The time step of a run, derived once from the settings, the smallest
/// real spacing and the fastest elastic wave speed: `Δt = C Δx / c`
/// (Courant–Friedrichs–Lewy), or the explicit `time_step`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TimeStep<T> {
    /// `Δt` (s).
    pub dt: T,
    /// The smallest real spacing `Δx` (m).
    pub spacing: T,
    /// The fastest elastic wave speed `c` (m/s).
    pub wave_speed: T,
}

impl<T: Real> TimeStep<T> {
    /// `Δt = time_step`, or `C Δx / c` when none is given.
    pub fn new(settings: &Settings<T>, spacing: T, wave_speed: T) -> Self {
        Self {
            dt: settings
                .time_step
                .unwrap_or(settings.courant * spacing / wave_speed),
            spacing,
            wave_speed,
        }
    }

    /// The Courant number in force, `c Δt / Δx` (also when `Δt` was given).
    pub fn courant(&self) -> f64 {
        (self.dt * self.wave_speed / self.spacing).to_f64()
    }

    /// The number of steps of size `Δt` from `start` to `end` (s): the
    /// smallest `n` with `n Δt ≥ end − start` (up to rounding by 1e-9 Δt).
    pub fn steps_between(&self, start: f64, end: f64) -> u64 {
        let dt = self.dt.to_f64();
        let n = ((end - start) / dt - 1e-9).ceil();
        if n > 0.0 { n as u64 } else { 0 }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_every_range_is_checked() {
        Settings::<f64>::default().validate().expect("defaults");
        type Edit = fn(&mut Settings<f64>);
        let cases: [(&str, Edit); 12] = [
            ("energy_residual_limit", |s| s.energy_residual_limit = 1.5),
            ("energy_growth_limit", |s| s.energy_growth_limit = 1e300),
            ("smoothing_ratio", |s| s.smoothing_ratio = 0.0),
            ("smoothing_ratio", |s| s.smoothing_ratio = 10.5),
            ("support_factor", |s| s.support_factor = f64::NAN),
            ("courant", |s| s.courant = -1.0),
            ("courant", |s| s.courant = 11.0),
            ("time_step", |s| s.time_step = Some(0.0)),
            ("smoothing_length", |s| {
                s.smoothing_length = Some(f64::INFINITY)
            }),
            ("energy_growth_limit", |s| s.energy_growth_limit = 0.0),
            ("mass_damping", |s| s.mass_damping = -1.0),
            ("hourglass", |s| s.hourglass = f64::NAN),
        ];
        for (field, set) in cases {
            let mut s = Settings::<f64>::default();
            set(&mut s);
            let e = s.validate().expect_err(field);
            assert_eq!(e.field, field);
        }
    }

    #[test]
    fn unsupported_couplings_are_errors_with_the_reason() {
        let mut s = Settings::<f64> {
            hourglass: 1e-2,
            ..Default::default()
        };
        let e = s.validate().expect_err("hourglass on the trapezoid rule");
        assert!(e.allowed.contains("midpoint"), "{e}");
        s.displacement_update = DisplacementUpdate::Midpoint;
        s.validate().expect("hourglass with midpoint");
        s.free_face_image = FreeFaceImage::Linear;
        s.boundary_treatment = BoundaryTreatment::Direct;
        let e = s.validate().expect_err("linear images without mirrors");
        assert_eq!(e.field, "free_face_image");
    }

    #[test]
    fn the_time_step_and_its_courant_number_round_trip() {
        let s = Settings::<f64> {
            courant: 0.8,
            ..Default::default()
        };
        let ts = TimeStep::new(&s, 0.02, 5000.0);
        assert_eq!(ts.dt, 0.8 * 0.02 / 5000.0);
        assert!((ts.courant() - 0.8).abs() < 1e-15);
        assert_eq!(ts.steps_between(0.0, 100.0 * ts.dt), 100);
        assert_eq!(ts.steps_between(0.0, 0.0), 0);
        let fixed = TimeStep::new(
            &Settings {
                time_step: Some(1e-6),
                ..s
            },
            0.02,
            5000.0,
        );
        assert_eq!(fixed.dt, 1e-6);
        assert_eq!(show(0.01), "0.01");
        assert_eq!(show(1e308), "1e308");
        assert_eq!(show(-2.5e-7), "-2.5e-7");
        assert!((fixed.courant() - 0.25).abs() < 1e-12);
    }
}
