//! What defines a run ([`Setup`]), the errors of setting it up, and the
//! two operators compiled from it.

use crate::boundary::{BoundaryError, BoundaryGroup, BoundaryPlan, PlanError};
use crate::geometry::Particles;
use crate::hourglass::Hourglass;
use crate::loads::Load;
use crate::runs::Runs;
use crate::settings::{Settings, SettingsError, show};
use tsph_kernels::nalgebra::SVector;
use tsph_kernels::{Operator, OperatorError, OperatorSettings, Real};
use tsph_materials::{Material, StressState};

/// Everything that defines a run apart from its duration and outputs.
#[derive(Clone, Debug)]
pub struct Setup<T, const D: usize> {
    /// Real and virtual particles and the boundary faces.
    pub particles: Particles<T, D>,
    /// The (homogeneous) material.
    pub material: Material<T>,
    /// The stress state; must belong to dimension `D`.
    pub stress_state: StressState,
    /// Boundary groups.
    pub boundaries: Vec<BoundaryGroup>,
    /// Loads on particle groups.
    pub loads: Vec<Load>,
    /// Numerical parameters.
    pub settings: Settings<T>,
}

/// Errors raised while setting up a solver.
#[derive(Debug, thiserror::Error)]
pub enum SetupError {
    /// The stress state does not belong to the dimension.
    #[error("stress state {state:?} is for dimension {expected}, the particles are {dim}D")]
    StressState {
        /// The state given.
        state: StressState,
        /// Its dimension.
        expected: usize,
        /// The particle dimension.
        dim: usize,
    },
    /// A parameter out of range.
    #[error("{name} = {}: {allowed}", show(*value))]
    Parameter {
        /// Its name.
        name: &'static str,
        /// Its value.
        value: f64,
        /// The allowed range.
        allowed: &'static str,
    },
    /// A setting out of range or an unsupported combination of settings.
    #[error(transparent)]
    Settings(#[from] SettingsError),
    /// Building an operator failed.
    #[error("building the {which} operator")]
    Operator {
        /// `real→virtual` or `virtual→real`.
        which: &'static str,
        /// The cause.
        source: OperatorError,
    },
    /// The boundary groups cannot be compiled.
    #[error(transparent)]
    Boundary(#[from] PlanError),
    /// A load is invalid.
    #[error(transparent)]
    Load(BoundaryError),
    /// The time step cannot be taken: the wave speed or `Δt` is not a
    /// finite positive number, or the Courant number is out of range.
    #[error("{0}")]
    TimeStep(String),
    /// A scene's Courant number is above the von Neumann limit of its
    /// operators ([`crate::stability::von_neumann_courant_limit`]).
    #[error(
        "courant = {}: above the stability limit {limit:.4} of the {dimension}D scheme at h/dx = {}, support factor {}, correction {}, kernel {} (von Neumann analysis of the periodic interior; the limits of the closures measured within 0.5 % of it, ARCHITECTURE.md \"Stability\"): take a Courant number at most {:.3}, or set discretisation.allow_unstable_courant = true (`--set discretisation.allow_unstable_courant=true`) to run it anyway",
        show(*courant),
        show(*ratio),
        show(*support),
        match correction {
            tsph_kernels::Correction::Complete => "complete",
            tsph_kernels::Correction::GradientMatrixOnly => "gradient_matrix_only",
            tsph_kernels::Correction::None => "none",
        },
        match kernel {
            tsph_kernels::KernelShape::Radial => "radial",
            tsph_kernels::KernelShape::TensorProduct => "tensor_product",
        },
        (limit * 1e3).floor() / 1e3
    )]
    CourantLimit {
        /// The spatial dimension.
        dimension: usize,
        /// The kernel's shape.
        kernel: tsph_kernels::KernelShape,
        /// The Courant number `c Δt / Δx` of the scene.
        courant: f64,
        /// The limit.
        limit: f64,
        /// `h/Δx`.
        ratio: f64,
        /// `κ`.
        support: f64,
        /// The correction.
        correction: tsph_kernels::Correction,
    },
    /// The state at t = 0, with the conditions imposed, is not finite.
    #[error("{0}")]
    InitialState(String),
}

/// The largest Courant number `c Δt / Δx` a run may take, also with an
/// explicit `time_step` (the same bound as [`Settings::courant`]'s).
pub const MAX_COURANT: f64 = 10.0;

/// Checks that a time step can be taken: the wave speed `c` (m/s) and `Δt`
/// (s) finite and positive, and `c Δt / Δx ≤` [`MAX_COURANT`].
pub(crate) fn check_time_step<T: Real>(
    ts: &crate::settings::TimeStep<T>,
) -> Result<(), SetupError> {
    let (c, dt) = (ts.wave_speed.to_f64(), ts.dt.to_f64());
    let (sc, sdt) = (show(c), show(dt));
    if !(c > 0.0 && c.is_finite()) {
        return Err(SetupError::TimeStep(format!(
            "the elastic wave speed c = {sc} m/s is not a finite number > 0: the moduli and the density give no usable wave speed (check material.density and the elastic constants)"
        )));
    }
    if !(dt > 0.0 && dt.is_finite()) {
        return Err(SetupError::TimeStep(format!(
            "the time step Δt = {sdt} s is not a finite number > 0 (c = {sc} m/s, Δx = {} m)",
            show(ts.spacing.to_f64())
        )));
    }
    let courant = ts.courant();
    if !(courant <= MAX_COURANT) {
        return Err(SetupError::TimeStep(format!(
            "the Courant number c Δt / Δx = {} exceeds {MAX_COURANT} (Δt = {sdt} s, c = {sc} m/s): the step would be unstable; lower discretisation.time_step",
            show(courant)
        )));
    }
    Ok(())
}

/// The largest coordinate magnitude a particle may have (m): distances
/// are squared in the neighbour search and the kernel, and mirror images
/// lie up to twice as far out, so coordinates beyond ±1e150 m would
/// overflow to infinity.
pub const MAX_COORDINATE: f64 = 1e150;

/// Checks that every particle lies within ±[`MAX_COORDINATE`] m.
pub(crate) fn check_coordinates<T: Real, const D: usize>(
    particles: &Particles<T, D>,
) -> Result<(), SetupError> {
    let far = particles
        .real
        .positions
        .iter()
        .chain(&particles.virt.positions)
        .flat_map(|x| x.iter())
        .map(|c| c.to_f64().abs())
        .fold(0.0, f64::max);
    if !(far <= MAX_COORDINATE) {
        return Err(SetupError::Parameter {
            name: "coordinates",
            value: far,
            allowed: "every particle coordinate must lie within ±1e150 m (distances are squared)",
        });
    }
    Ok(())
}

/// Checks that the smoothing length `h` and the support `κ h_d` along
/// every axis are normal positive numbers: a subnormal ratio or factor
/// passes the settings' `> 0` check but underflows to 0 once multiplied
/// by the spacing.
pub(crate) fn check_support<T: Real, const D: usize>(
    settings: &Settings<T>,
    h: T,
    reach: &SVector<T, D>,
) -> Result<(), SetupError> {
    let normal = |x: f64| x.is_finite() && x >= f64::MIN_POSITIVE;
    let (field, value) = if !normal(h.to_f64()) {
        match settings.smoothing_length {
            Some(l) => ("smoothing_length", l.to_f64()),
            None => ("smoothing_ratio", settings.smoothing_ratio.to_f64()),
        }
    } else if !reach.iter().all(|r| normal(r.to_f64())) {
        ("support_factor", settings.support_factor.to_f64())
    } else {
        return Ok(());
    };
    Err(SetupError::Settings(SettingsError {
        field,
        value: show(value),
        allowed: format!(
            "gives a smoothing length h = {} m and a support κh of {} m, which must be finite numbers ≥ {:e} (the smallest normal double)",
            show(h.to_f64()),
            show(
                reach
                    .iter()
                    .map(|r| r.to_f64())
                    .fold(f64::INFINITY, f64::min)
            ),
            f64::MIN_POSITIVE
        ),
    }))
}

/// The operator settings of a setup: `h` from the absolute smoothing length
/// or `h/Δx`, and a kernel stretched like the lattice when its spacings
/// differ per axis (`h_d = (h/Δx) Δx_d`, so that every axis sees the same
/// number of neighbours; an absolute smoothing length keeps it round).
pub(crate) fn operator_settings<T: Real, const D: usize>(
    settings: &Settings<T>,
    particles: &Particles<T, D>,
) -> OperatorSettings<T> {
    let h = settings
        .smoothing_length
        .unwrap_or(settings.smoothing_ratio * particles.spacing);
    let mut stretch = [T::one(); 3];
    if settings.smoothing_length.is_none() {
        for (d, s) in stretch.iter_mut().enumerate().take(D) {
            *s = particles.spacings[d] / particles.spacing;
        }
    }
    OperatorSettings {
        smoothing_length: h,
        support_factor: settings.support_factor,
        correction: settings.correction,
        stretch,
        kernel: settings.kernel,
        // the virtual lattice lies half a spacing off the real one
        snap: Some(std::array::from_fn(|d| {
            if d < D {
                particles.spacings[d] * T::of(0.5)
            } else {
                T::one()
            }
        })),
    }
}

/// The two operators of the scheme, each over its sources extended by
/// their images (see [`crate::ImagePlan::extended`]). With `own` (a
/// rank's real and virtual block) only the rows a rank reads are built
/// ([`Operator::build_rows`]): those of its own targets, and those of
/// every target reading a prescribed-traction image, which
/// [`BoundaryPlan::normalise_tractions`] sums over in target order (so its
/// sums keep their terms and their order, and their bits).
pub(crate) fn build_operators<T: Real, const D: usize>(
    particles: &Particles<T, D>,
    plan: &BoundaryPlan<T, D>,
    os: &OperatorSettings<T>,
    own: Option<(&Runs, &Runs)>,
) -> Result<(Operator<T, D>, Operator<T, D>), SetupError> {
    let (rp, rv) = plan.real.extended(&particles.real, &plan.sides, plan.tol);
    let (vp, vv) = plan.virt.extended(&particles.virt, &plan.sides, plan.tol);
    let (nr, nv) = (particles.real.len(), particles.virt.len());
    let rows = own.map(|(real, virt)| {
        (
            rank_rows(&rp, nr, &particles.virt.positions, &plan.real, virt, os),
            rank_rows(&vp, nv, &particles.real.positions, &plan.virt, real, os),
        )
    });
    let (r2v_rows, v2r_rows) = match &rows {
        Some((a, b)) => (Some(a.as_slice()), Some(b.as_slice())),
        None => (None, None),
    };
    let r2v = Operator::build_rows(&rp, &rv, &particles.virt.positions, os, r2v_rows).map_err(
        |source| SetupError::Operator {
            which: "real→virtual",
            source,
        },
    )?;
    let v2r = Operator::build_rows(&vp, &vv, &particles.real.positions, os, v2r_rows).map_err(
        |source| SetupError::Operator {
            which: "virtual→real",
            source,
        },
    )?;
    Ok((r2v, v2r))
}

/// The rows of one operator a rank builds: its own targets `block` and
/// the targets reading a prescribed-traction image of `images` (the
/// images follow the `n` particles among the `sources`).
fn rank_rows<T: Real, const D: usize>(
    sources: &[SVector<T, D>],
    n: usize,
    targets: &[SVector<T, D>],
    images: &crate::boundary::ImagePlan<T, D>,
    block: &Runs,
    os: &OperatorSettings<T>,
) -> Vec<bool> {
    let traction: Vec<usize> = (images.traction.iter())
        .map(|t| n + t.image as usize)
        .collect();
    let mut rows = Operator::readers(sources, targets, os, &traction);
    block.iter().for_each(|i| rows[i] = true);
    rows
}

/// The hourglass control of a setup, when `settings.hourglass > 0`. With
/// `own` (a rank's real block) only the rows of its fit are built: its
/// own particles and their partners ([`Hourglass::build_for`]).
pub(crate) fn build_hourglass<T: Real, const D: usize>(
    particles: &Particles<T, D>,
    material: &Material<T>,
    settings: &Settings<T>,
    os: &OperatorSettings<T>,
    own: Option<&Runs>,
) -> Result<Option<Hourglass<T, D>>, SetupError> {
    if settings.hourglass <= T::zero() {
        return Ok(None);
    }
    let (x, h) = (&particles.real.positions, os.smoothing_length);
    let stretch = SVector::from_fn(|d, _| os.stretch[d]);
    let own = own.map(|own| own.mask(x.len()));
    let body = crate::hourglass::Body {
        positions: x,
        volumes: &particles.real.volumes,
        youngs_modulus: material.elastic.youngs_modulus(),
        alpha: settings.hourglass,
        h,
        stretch: &stretch,
        pitch: &particles.spacings,
    };
    Hourglass::build_for(&body, own.as_deref())
        .map(Some)
        .ok_or(SetupError::Parameter {
            name: "hourglass",
            value: settings.hourglass.to_f64(),
            allowed: "needs every real particle to have neighbours spanning the space",
        })
}

/// Checks the state at t = 0 with the conditions imposed: the prescribed
/// values must be finite and of finite energy (`account` is the energy
/// account started from that state).
pub(crate) fn check_initial<T: Real, const D: usize>(
    state: &crate::state::State<T, D>,
    account: &crate::energy::EnergyAccount,
    at: &crate::scheme::Diagnostics<'_, T, D>,
) -> Result<(), SetupError> {
    let a = account;
    let initial = crate::scheme::check(state, a.kinetic + a.elastic, 0.0, 1.0, at);
    if let Some(crate::scheme::InstabilityKind::NonFinite { particle, field }) =
        initial.map(|i| i.kind)
    {
        let what = match field {
            "energy" => format!(
                "a non-finite energy (kinetic {:e} J, elastic {:e} J)",
                a.kinetic, a.elastic
            ),
            f => format!("real particle {particle} a non-finite {f}"),
        };
        return Err(SetupError::InitialState(format!(
            "the conditions at t = 0 give {what}: check the prescribed values"
        )));
    }
    Ok(())
}
