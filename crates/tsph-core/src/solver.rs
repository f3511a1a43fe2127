//! The Taylor-SPH time step (paper eqs. 21–24, `../shared/notes/method.md`).

use crate::TimeFunction;
use crate::boundary::{BoundaryError, BoundaryGroup, Constraints};
use crate::energy::EnergyAccount;
use crate::geometry::Particles;
use crate::mirror::{Ghosts, MirrorKind, MirrorSide};
use rayon::prelude::*;
use tsph_kernels::nalgebra::{SMatrix, SVector};
use tsph_kernels::{Correction, KernelShape, Operator, OperatorError, OperatorSettings, Real};
use tsph_materials::{Material, Perzyna, StressState, Sym3, voigt_index};

/// Numerical parameters of the scheme.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Settings<T> {
    /// Smoothing length over the smallest real spacing, `h/Δx` (default 1.0;
    /// chosen by measurement on the bar, see `docs/scene-reference.md`).
    pub smoothing_ratio: T,
    /// Support radius over the smoothing length, `κ` (default 2).
    pub support_factor: T,
    /// Operator corrections (default complete).
    pub correction: Correction,
    /// Kernel shape (default [`KernelShape::Radial`], eq. 14).
    pub kernel: KernelShape,
    /// Courant number `C` in `Δt = C Δx / c` (default 0.5).
    pub courant: T,
    /// An explicit time step (s) that overrides the Courant number.
    pub time_step: Option<T>,
    /// The run stops as unstable when the kinetic plus elastic energy exceeds
    /// this many times the energy that entered the body (initial energy plus
    /// the largest |external work| so far; default 10).
    pub energy_growth_limit: T,
    /// How symmetry and traction-free sides close the operators (default
    /// [`BoundaryTreatment::Mirror`]).
    pub boundary_treatment: BoundaryTreatment,
    /// How the viscoplastic source is evaluated (default
    /// [`SourceUpdate::Explicit`], as published).
    pub source_update: SourceUpdate,
    /// An absolute smoothing length `h` (m) that overrides
    /// `smoothing_ratio` (for lattices whose spacings differ much per axis,
    /// e.g. the paper's beam: 0.05 m along, 0.01 m across). Default none.
    pub smoothing_length: Option<T>,
    /// Mass-proportional damping `α` (1/s, default 0): each step ends with
    /// `v ← v e^{−α Δt}`. It vanishes at rest, so it does not change a static
    /// answer; the energy it removes is the account's `damped` term.
    pub mass_damping: T,
    /// The images across traction-free and traction sides (default
    /// [`FreeFaceImage::Parity`]).
    pub free_face_image: FreeFaceImage,
    /// How the displacement is integrated (default
    /// [`DisplacementUpdate::Trapezoid`]).
    pub displacement_update: DisplacementUpdate,
    /// Strength `α` of the hourglass control (dimensionless, default 0 =
    /// off, the published scheme): a conservative penalty on the part of
    /// the displacement field no quadratic field explains, which gives the
    /// zero-energy checkerboard modes of the 2D/3D lattice a stiffness
    /// `∝ α E`; see [`crate::hourglass`]. Needed for static loads in 2D
    /// (the cantilever); changes smooth answers by `O(α Δx² ∂³u)`.
    pub hourglass: T,
}

/// How the viscoplastic source `S = −D:ε̇vp` is evaluated.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum SourceUpdate {
    /// The rate of eq. (3) at the current stress (the published scheme).
    /// Stiff when `E γ Δt / σY` is not small.
    #[default]
    Explicit,
    /// The rate of a backward-Euler update of the overstress over the time
    /// the source acts (Δt/2 at the real particles for the first step, Δt
    /// at the virtual particles for the second), see
    /// [`tsph_materials::Perzyna::flow_implicit`]: bounded for any γ and N.
    Implicit,
    /// As `Implicit` for the first step; in the second, each real particle
    /// relaxes its own trial stress `σⁿ + Δt C:ε̇^{n+½}` by the backward-Euler
    /// update over Δt (a return mapping), instead of adding the source
    /// interpolated from the virtual particles (eq. 24). A real particle's
    /// stress then never stays above the yield surface it has reached, also
    /// at boundary particles, whose interpolated source is an extrapolation
    /// from one side.
    Local,
}

/// How the real particles' displacement `u` follows the scheme's velocity.
///
/// The velocity–stress scheme never needs `u`; it is an output and the
/// state of the hourglass control. At a steady state under a constant load
/// the real velocity `vⁿ` of the two-step scheme is not zero: the first
/// step's `v^{n+½} = Ĩvⁿ + Δt/(2ρ)(∇̃·σⁿ + b)` has zero strain rate, and
/// `∇̃·σⁿ + b` at the virtual particles (the real stresses' divergence) is
/// not zero, so `vⁿ = O(Δt)` and a displacement integrated from it creeps
/// linearly for ever (measured on the cantilever: 2 mm/s at the tip with
/// stresses at rest).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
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
    /// hourglass control acts on this `u` (measured on the cantilever: on
    /// the trapezoid integral instead, the `O(Δt)` steady real velocity
    /// keeps loading the control and the beam never comes to rest). With
    /// the control, the checkerboard of the real velocities is then held
    /// only where the images couple it (linear-continuation faces, see
    /// [`FreeFaceImage::Linear`]): with parity images the cantilever's end
    /// load drives it without bound (measured), so use the two together.
    Midpoint,
}

/// The images across traction-free (and traction) sides under
/// [`BoundaryTreatment::Mirror`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum FreeFaceImage {
    /// Reflected with the free face's parities (`σ_nn`, `σ_nt` odd, the rest
    /// even). Exact for fields even about the face; the even image of a
    /// field linear across the face (bending) has zero normal slope there.
    #[default]
    Parity,
    /// Every component continued odd about its face value,
    /// `f(x̃) = 2 f(x_f) − f(x)` (see [`crate::mirror`], "Linear
    /// continuation"): exact for constant and linear fields. Needs particles
    /// on lattice columns normal to the face (generated lattices). Not the
    /// default: its stability depends on the set (measured, spectral
    /// radius with the hourglass control's displacement in the state): the
    /// cantilever's sets from 21 × 3 to 81 × 5 and 41 × 9 have none above 1
    /// (to 2e-9), but a 7 × 7 block free on all four sides grows by 1.0016
    /// per step. Use it for beams, checked with the `scene_spectral_radius`
    /// example.
    Linear,
}

/// How the operators are closed at symmetry and traction-free sides.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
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
    /// traction-free edges; kept to show the difference.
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
            boundary_treatment: BoundaryTreatment::Mirror,
            source_update: SourceUpdate::Explicit,
            mass_damping: T::zero(),
            free_face_image: FreeFaceImage::Parity,
            displacement_update: DisplacementUpdate::Trapezoid,
            hourglass: T::zero(),
            smoothing_length: None,
        }
    }
}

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

/// A load on a group of real particles: a body force in one direction,
/// distributed over the group in proportion to the particle volumes, so that
/// it integrates exactly to `total · function(t)`:
/// `b_i = total f(t) / Σ_group Ω` (N/mᴰ), the same on every particle of the
/// group. It enters the momentum equation as the source `b/ρ`; each step
/// uses `f(t^{n+½})` (exact for constant loads).
#[derive(Clone, Debug, PartialEq)]
pub struct Load {
    /// Name used in messages.
    pub name: String,
    /// Which particles.
    pub selection: crate::boundary::Selection,
    /// Force component (0 = x, 1 = y, 2 = z).
    pub component: usize,
    /// Total force (N per unit thickness in 2D, N per unit section in 1D, N
    /// in 3D).
    pub total: f64,
    /// Multiplier as a function of time.
    pub function: crate::TimeFunction,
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
    #[error("{name} = {value}: {allowed}")]
    Parameter {
        /// Its name.
        name: &'static str,
        /// Its value.
        value: f64,
        /// The allowed range.
        allowed: &'static str,
    },
    /// Building an operator failed.
    #[error("building the {which} operator: {source}")]
    Operator {
        /// `real→virtual` or `virtual→real`.
        which: &'static str,
        /// The cause.
        source: OperatorError,
    },
    /// A boundary condition is invalid.
    #[error(transparent)]
    Boundary(#[from] BoundaryError),
    /// A side is both a symmetry plane and a traction-free face.
    #[error("side `{0}` is given both a symmetry and a traction-free condition")]
    MirrorConflict(String),
    /// Linear-continuation images found no face value for a particle.
    #[error("{set} particles, free_face_image = \"linear\": {source}")]
    Anchor {
        /// `real` or `virtual`.
        set: &'static str,
        /// The cause.
        source: crate::mirror::AnchorError,
    },
}

/// The state carried by the real particles between steps, one array per
/// field (structure of arrays).
#[derive(Clone, Debug, PartialEq)]
pub struct State<T, const D: usize> {
    /// Velocity `v` (m/s).
    pub velocity: Vec<SVector<T, D>>,
    /// Cauchy stress `σ` (Pa, tension positive), Voigt order.
    pub stress: Vec<Sym3<T>>,
    /// Displacement `u = ∫ v dt` (m, trapezoid rule).
    pub displacement: Vec<SVector<T, D>>,
    /// Accumulated equivalent viscoplastic strain `ε̄vp`.
    pub eq_vp_strain: Vec<T>,
}

impl<T: Real, const D: usize> State<T, D> {
    /// A state at rest, unstressed, for `n` particles.
    pub fn zeros(n: usize) -> Self {
        Self {
            velocity: vec![SVector::zeros(); n],
            stress: vec![Sym3::zeros(); n],
            displacement: vec![SVector::zeros(); n],
            eq_vp_strain: vec![T::zero(); n],
        }
    }
}

/// Why a run was stopped as unstable.
#[derive(Debug, Clone, PartialEq)]
pub enum InstabilityKind {
    /// A velocity or stress became NaN or infinite.
    NonFinite {
        /// The first real particle affected.
        particle: usize,
        /// Which field.
        field: &'static str,
    },
    /// Kinetic + elastic energy grew beyond the limit.
    EnergyGrowth {
        /// Kinetic + elastic energy now (J).
        energy: f64,
        /// Energy that entered the body (J).
        supplied: f64,
    },
}

/// A diagnosis of an unstable run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}", self.describe())]
pub struct Instability {
    /// Step at which it was detected.
    pub step: u64,
    /// Time (s).
    pub time: f64,
    /// What happened.
    pub kind: InstabilityKind,
    /// The particle with the largest speed and that speed (m/s).
    pub fastest: (usize, f64),
    /// Its reference position (m).
    pub fastest_position: Vec<f64>,
    /// Courant number and `h/Δx` in use.
    pub courant: f64,
    /// `h/Δx` in use.
    pub smoothing_ratio: f64,
}

impl Instability {
    fn describe(&self) -> String {
        let what = match &self.kind {
            InstabilityKind::NonFinite { particle, field } => {
                format!("the {field} of real particle {particle} became non-finite")
            }
            InstabilityKind::EnergyGrowth { energy, supplied } => format!(
                "kinetic + elastic energy {energy:.4e} J exceeds the limit set by the energy supplied, {supplied:.4e} J"
            ),
        };
        format!(
            "the run became unstable at step {} (t = {:.6e} s): {what}; the fastest particle is {} at {:?} with |v| = {:.4e} m/s. Courant number {}, h/dx {}: reduce the Courant number, check the boundary conditions, or see the stability notes in ARCHITECTURE.md",
            self.step,
            self.time,
            self.fastest.0,
            self.fastest_position,
            self.fastest.1,
            self.courant,
            self.smoothing_ratio
        )
    }
}

/// Values at the virtual particles, rebuilt every step (no state of their
/// own between steps).
#[derive(Clone, Debug)]
struct Half<T, const D: usize> {
    velocity: Vec<SVector<T, D>>,
    stress: Vec<Sym3<T>>,
    /// Viscoplastic stress source `S = −D:ε̇vp` at n+½ (Pa/s).
    source: Vec<Sym3<T>>,
    /// `ε̄̇vp` at n+½ (1/s).
    eq_rate: Vec<T>,
}

/// A Taylor-SPH solver: the operators (built once), the state and every
/// buffer the time loop needs (allocated once).
#[derive(Debug)]
pub struct Solver<T, const D: usize> {
    particles: Particles<T, D>,
    material: Material<T>,
    stress_state: StressState,
    settings: Settings<T>,
    constraints: Constraints,
    r2v: Operator<T, D>,
    v2r: Operator<T, D>,
    /// Images of the real particles (sources of `r2v` beyond the real ones).
    ghost_real: Ghosts<T, D>,
    /// Images of the virtual particles (sources of `v2r` beyond the virtual ones).
    ghost_virt: Ghosts<T, D>,
    mirror_sides: Vec<MirrorSide<T>>,
    /// `(image, Voigt index, function index, factor)`: the prescribed-traction
    /// offsets of the real images (see [`Ghosts::stress_offset`]).
    offsets_real: Vec<(u32, u8, u16, T)>,
    /// The same for the virtual images.
    offsets_virt: Vec<(u32, u8, u16, T)>,
    /// `(image, component, function index, factor)`: the moving-plane
    /// velocity offsets of the real images (see [`Ghosts::velocity_offset`]).
    voffsets_real: Vec<(u32, u8, u16, T)>,
    /// The same for the virtual images.
    voffsets_virt: Vec<(u32, u8, u16, T)>,
    dt: T,
    wave_speed: T,
    /// Smoothing length, support factor, correction and stretch of both operators.
    operator_settings: OperatorSettings<T>,
    /// The hourglass control, when `settings.hourglass > 0`.
    hourglass: Option<crate::hourglass::Hourglass<T, D>>,
    time: f64,
    steps: u64,
    state: State<T, D>,
    next: State<T, D>,
    half: Half<T, D>,
    /// Stress source and `ε̄̇vp` at the real particles at t^n.
    real_source: Vec<Sym3<T>>,
    real_eq_rate: Vec<T>,
    /// Energy removed by the viscoplastic source in the last step, per real
    /// particle (J per unit section / thickness).
    real_dissipation: Vec<T>,
    function_values: Vec<T>,
    /// Compiled loads: particles, component, force density per unit
    /// multiplier `total / Σ Ω` (N/mᴰ), time function.
    loads: Vec<(Vec<u32>, usize, T, crate::TimeFunction)>,
    /// The real particles some load acts on, sorted, each once.
    loaded: Vec<u32>,
    /// Body force density at the real particles for the current step (N/mᴰ).
    body: Vec<SVector<T, D>>,
    /// Kinetic energy removed by damping in the last step, per real particle.
    real_damped: Vec<T>,
    /// `Ĩ v^{n+½}` at the real particles in the last second step (m/s),
    /// under [`DisplacementUpdate::Midpoint`].
    mid_velocity: Vec<SVector<T, D>>,
    /// Per real particle, the velocity components (bits) that are
    /// prescribed.
    prescribed: Vec<u8>,
    /// The displacement rate `(uⁿ⁺¹ − uⁿ)/Δt` of the last step (m/s).
    displacement_rate: Vec<SVector<T, D>>,
    /// The force density of the prescribed tractions on each real particle
    /// in the last second step (N/mᴰ): the image offsets' share of `∇·σ`.
    traction_force: Vec<SVector<T, D>>,
    /// Faces whose work is measured by `traction_force` instead of the face
    /// power (the sides with a prescribed traction).
    traction_faces: Vec<usize>,
    /// Per real particle, the normal axes (bits) of the mirrored
    /// traction-free or traction sides it lies on; empty when there are
    /// none. See [`free_face_rate`].
    free_axes: Vec<u8>,
    /// `D : (e_d ⊗ e_d)` under the stress state, per axis `d`.
    free_columns: [Sym3<T>; 3],
    energy: EnergyAccount,
    last_power: f64,
    /// The largest `|external work|` so far (J): the scale of the energy
    /// growth check, so that a load whose work swings back through zero (an
    /// undamped oscillation) does not read as growth.
    peak_work: f64,
    /// Under the midpoint update: the work measured on the real velocities
    /// as under the trapezoid one (face power, image-offset force, loads),
    /// kept for the stability check only, and its largest magnitude.
    guard_work: f64,
    peak_guard: f64,
}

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
fn strain_rate<T: Real, const D: usize>(l: &SMatrix<T, D, D>) -> Sym3<T> {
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
fn stress_dot<T: Real, const D: usize>(s: &Sym3<T>, g: &SVector<T, D>) -> SVector<T, D> {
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

/// The velocity and stress of source `j` of an operator whose first `n`
/// sources are particles and the rest the images `g` of them.
#[inline(always)]
fn source<T: Real, const D: usize>(
    j: usize,
    n: usize,
    vel: &[SVector<T, D>],
    sig: &[Sym3<T>],
    g: &Ghosts<T, D>,
) -> (SVector<T, D>, Sym3<T>) {
    if j < n {
        (vel[j], sig[j])
    } else {
        let k = j - n;
        (g.velocity(k, vel), g.stress(k, sig))
    }
}

/// The particle whose values source `j` carries, and the image index when
/// `j` is an image (the first `n` sources are particles, the rest images).
#[inline(always)]
fn image<T: Real, const D: usize>(j: usize, n: usize, g: &Ghosts<T, D>) -> (usize, Option<usize>) {
    if j < n {
        (j, None)
    } else {
        (g.parent[j - n] as usize, Some(j - n))
    }
}

/// The face a group selects by `side`, with its normal axis and which end
/// of that axis it is (0 = min, 1 = max); `None` for other selections.
fn group_side<'a, T: Real, const D: usize>(
    g: &BoundaryGroup,
    particles: &'a Particles<T, D>,
) -> Option<(&'a crate::geometry::Face<T, D>, usize, usize)> {
    let crate::boundary::Selection::Side(name) = &g.selection else {
        return None;
    };
    let face = particles.face(name)?;
    let axis = (0..D).find(|&d| face.normal[d] != T::zero())?;
    Some((face, axis, usize::from(face.normal[axis] > T::zero())))
}

/// The normal velocity function, normal axis and end (0 = min, 1 = max) of
/// a side group that is a moving symmetry plane (a `symmetry` condition
/// with a `velocity`).
fn moving_plane<'a, T: Real, const D: usize>(
    g: &'a BoundaryGroup,
    particles: &Particles<T, D>,
) -> Option<(&'a TimeFunction, usize, usize)> {
    let (_, axis, side) = group_side(g, particles)?;
    g.conditions.iter().find_map(|c| match c {
        crate::boundary::Condition::Symmetry {
            normal,
            velocity: Some(f),
        } if normal.is_none_or(|n| n == axis) => Some((f, axis, side)),
        _ => None,
    })
}

/// The offsets moving symmetry planes (see [`moving_plane`]) give the images
/// of `ghosts`: across a plane moving with normal velocity `v̄(t)` the image
/// of `v_n` is `2 v̄ − v_n`. An image reflected across further sides after
/// that one (in axis order, as [`Ghosts::build`] composes them) gets the
/// offset with their parities of `v_n` (even across symmetry and free
/// sides, odd across a no-slip wall). Entries are
/// `(image, component, function index, factor)`.
fn velocity_offsets<T: Real, const D: usize>(
    groups: &[BoundaryGroup],
    particles: &Particles<T, D>,
    constraints: &Constraints,
    sides: &[MirrorSide<T>],
    ghosts: &Ghosts<T, D>,
) -> Vec<(u32, u8, u16, T)> {
    let mut out = Vec::new();
    for g in groups {
        let Some((function, axis, side)) = moving_plane(g, particles) else {
            continue;
        };
        let Some(m) = sides.iter().position(|s| s.axis == axis && s.side == side) else {
            continue;
        };
        let Some(fi) = constraints.functions.iter().position(|f| f == function) else {
            continue;
        };
        for gi in 0..ghosts.len() {
            let bits = ghosts.crossed[gi];
            if bits & (1 << m) == 0 {
                continue;
            }
            let factor = T::of(2.0) * later_parities::<T, D>(bits, sides, axis).0[axis];
            out.push((gi as u32, axis as u8, fi as u16, factor));
        }
    }
    out
}

/// The product of the velocity and stress parities of the sides an image
/// crossed (`bits`) whose normal axis comes after `axis`: the reflections
/// [`Ghosts::build`] composes after the one across a side normal to `axis`,
/// which carry an offset added there with their signs.
fn later_parities<T: Real, const D: usize>(
    bits: u8,
    sides: &[MirrorSide<T>],
    axis: usize,
) -> (SVector<T, D>, Sym3<T>) {
    let mut v = SVector::<T, D>::repeat(T::one());
    let mut st = Sym3::<T>::repeat(T::one());
    for (si, s) in sides.iter().enumerate() {
        if bits & (1 << si) != 0 && s.axis > axis {
            let (pv, ps) = crate::mirror::parity::<T, D>(s.axis, s.kind);
            v.component_mul_assign(&pv);
            st.component_mul_assign(&ps);
        }
    }
    (v, st)
}

/// Sets the moving-plane velocity offsets of `ghosts` at time `t`.
fn set_velocity_offsets<T: Real, const D: usize>(
    ghosts: &mut Ghosts<T, D>,
    terms: &[(u32, u8, u16, T)],
    functions: &[TimeFunction],
    t: f64,
) {
    for &(g, c, f, factor) in terms {
        ghosts.velocity_offset[g as usize][c as usize] =
            factor * T::of(functions[f as usize].eval(t));
    }
}

/// The offsets prescribed tractions give the images of `ghosts`: across a
/// side where `σ_{n c}` is held at `s·f(t)` the image carries
/// `2 s f(t) − σ_{n c}`; an image reflected across further sides after that
/// one (in axis order, as [`Ghosts::build`] composes them) gets the offset
/// with their parities.
fn traction_offsets<T: Real, const D: usize>(
    groups: &[BoundaryGroup],
    particles: &Particles<T, D>,
    constraints: &Constraints,
    sides: &[MirrorSide<T>],
    ghosts: &Ghosts<T, D>,
    parents: &[SVector<T, D>],
    conditions: &mut Vec<TractionCondition<T>>,
) -> Vec<(u32, u8, u16, T)> {
    let mut out = Vec::new();
    let mut start = 0;
    for g in groups {
        let Some((face, axis, side)) = group_side(g, particles) else {
            continue;
        };
        let Some(m) = sides.iter().position(|s| s.axis == axis && s.side == side) else {
            continue;
        };
        let sign = if side == 1 { T::one() } else { -T::one() };
        let face_at = particles.real.positions[face.particles[0]][axis];
        for c in &g.conditions {
            let crate::boundary::Condition::Traction {
                component,
                function,
                profile,
            } = c
            else {
                continue;
            };
            let Some(fi) = constraints.functions.iter().position(|f| f == function) else {
                continue;
            };
            let k = voigt_index(axis, *component);
            for gi in 0..ghosts.len() {
                let bits = ghosts.crossed[gi];
                if bits & (1 << m) == 0 {
                    continue;
                }
                // the prescribed value at the foot of the image's parent
                let mut foot = parents[ghosts.parent[gi] as usize];
                foot[axis] = face_at;
                let w = crate::boundary::profile_weight(
                    *profile,
                    face,
                    &particles.real.positions,
                    &foot,
                );
                let factor = T::of(2.0 * w) * sign * later_parities::<T, D>(bits, sides, axis).1[k];
                out.push((gi as u32, k as u8, fi as u16, factor));
            }
            let area = face.measures.iter().fold(T::zero(), |a, &m| a + m);
            conditions.push(TractionCondition {
                terms: start..out.len(),
                normal: axis,
                area,
            });
            start = out.len();
        }
    }
    out
}

/// The offset terms of one prescribed traction (a range of the entries of
/// [`traction_offsets`]), the normal axis of its side and the side's area
/// (sum of the face measures, m^(D−1)).
struct TractionCondition<T> {
    terms: std::ops::Range<usize>,
    normal: usize,
    area: T,
}

/// Scales the offset terms of each prescribed traction so that the force
/// they exert through `op` (whose sources past the first `n` are the
/// images) on the targets of volumes `volumes` is the requested one,
/// `area × value` along the traction's component: `Σ_I Ω_I Σ_k o_k g_Ik,n`.
/// The image offsets are the only way the prescribed value enters the
/// momentum equation, and near a face a few particles deep their resultant
/// falls short of it (measured on the cantilever's parabolic end shear:
/// 0.69 / 0.90 / 0.97 / 0.99 of F at 3 / 5 / 9 / 17 rows), so an
/// unnormalised traction is a smaller load.
fn normalise_tractions<T: Real, const D: usize>(
    terms: &mut [(u32, u8, u16, T)],
    conditions: &[TractionCondition<T>],
    op: &Operator<T, D>,
    n: usize,
    volumes: &[T],
) {
    // per image, the offset terms that act on it (few images carry any)
    let mut by_image: Vec<Vec<(usize, usize)>> = Vec::new();
    for (ci, c) in conditions.iter().enumerate() {
        for t in c.terms.clone() {
            let gi = terms[t].0 as usize;
            if by_image.len() <= gi {
                by_image.resize(gi + 1, Vec::new());
            }
            by_image[gi].push((ci, t));
        }
    }
    let mut resultant = vec![T::zero(); conditions.len()];
    for (i, &vol) in volumes.iter().enumerate() {
        let row = op.row(i);
        for k in 0..row.sources.len() {
            let j = row.sources[k] as usize;
            if j < n || j - n >= by_image.len() {
                continue;
            }
            for &(ci, t) in &by_image[j - n] {
                resultant[ci] += vol * terms[t].3 * row.gradients[k][conditions[ci].normal];
            }
        }
    }
    for (c, r) in conditions.iter().zip(&resultant) {
        // a resultant of the wrong sign or near zero is left as it is
        let scale = if *r > c.area * T::of(1e-3) {
            c.area / *r
        } else {
            T::one()
        };
        for t in c.terms.clone() {
            terms[t].3 *= scale;
        }
    }
}

/// Sets the prescribed-traction offsets of `ghosts` at time `t`.
fn set_offsets<T: Real, const D: usize>(
    ghosts: &mut Ghosts<T, D>,
    terms: &[(u32, u8, u16, T)],
    functions: &[TimeFunction],
    t: f64,
) {
    for &(g, k, _, _) in terms {
        ghosts.stress_offset[g as usize][k as usize] = T::zero();
    }
    for &(g, k, f, factor) in terms {
        ghosts.stress_offset[g as usize][k as usize] +=
            factor * T::of(functions[f as usize].eval(t));
    }
}

/// The mirrored sides implied by the boundary groups: every `Side`
/// selection with a symmetry (fixed or moving), traction-free, traction or
/// `fixed` (no-slip wall) condition on that side's normal.
fn mirror_sides<T: Real, const D: usize>(
    groups: &[BoundaryGroup],
    particles: &Particles<T, D>,
    linear: bool,
) -> Result<Vec<MirrorSide<T>>, SetupError> {
    let mut out: Vec<(String, MirrorSide<T>)> = Vec::new();
    for g in groups {
        let Some((face, axis, side)) = group_side(g, particles) else {
            continue;
        };
        let name = &face.name;
        let at = particles.real.positions[face.particles[0]][axis];
        for c in &g.conditions {
            let kind = match c {
                crate::boundary::Condition::Symmetry { normal, .. }
                    if normal.is_none_or(|n| n == axis) =>
                {
                    MirrorKind::Symmetry
                }
                crate::boundary::Condition::TractionFree { normal }
                    if normal.is_none_or(|n| n == axis) =>
                {
                    MirrorKind::TractionFree
                }
                crate::boundary::Condition::Traction { .. } => MirrorKind::TractionFree,
                crate::boundary::Condition::Fixed => MirrorKind::NoSlip,
                _ => continue,
            };
            match out.iter().find(|(n, _)| n == name) {
                Some((_, m)) if m.kind != kind => {
                    return Err(SetupError::MirrorConflict(name.clone()));
                }
                Some(_) => {}
                None => out.push((
                    name.clone(),
                    MirrorSide {
                        axis,
                        side,
                        at,
                        kind,
                        linear: linear && kind == MirrorKind::TractionFree,
                    },
                )),
            }
        }
    }
    Ok(out.into_iter().map(|(_, m)| m).collect())
}

/// The stress rate of a particle on traction-free faces with normal axes
/// `axes` (bits): `rate = D:ε̇` plus `Σ_a c_a D:(e_a ⊗ e_a)` with the `c_a`
/// that make every `σ̇_aa` zero. The face's normal strain rate is not what
/// the operators see there (the even image of `v_n` has `∂v_n/∂n = 0` at the
/// face), it is whatever keeps `σ_nn = 0`: the face then responds with the
/// modulus of a free face (`4G(λ+G)/(λ+2G)` in plane strain instead of
/// `λ+2G`), and `σ_zz` and the tangential stresses follow. Without it the
/// face row is too stiff, without bound as ν → 0.5 (measured: a growing mode
/// on the free face of the shear-band set, 1.0077 per step at ν = 0.49).
/// `columns[d] = D:(e_d ⊗ e_d)`.
#[inline]
fn free_face_rate<T: Real>(rate: Sym3<T>, axes: u8, columns: &[Sym3<T>; 3]) -> Sym3<T> {
    // the face axes, in a fixed-size buffer (no allocation in the step)
    let mut buf = [0usize; 3];
    let mut k = 0;
    for a in 0..3 {
        if axes & (1 << a) != 0 {
            buf[k] = a;
            k += 1;
        }
    }
    let list = &buf[..k];
    let mut a = tsph_kernels::nalgebra::Matrix3::<T>::identity();
    let mut b = tsph_kernels::nalgebra::Vector3::<T>::zeros();
    for (r, &ar) in list.iter().enumerate() {
        for (c, &ac) in list.iter().enumerate() {
            a[(r, c)] = columns[ac][ar];
        }
        b[r] = -rate[ar];
    }
    let Some(c) = a.try_inverse().map(|inv| inv * b) else {
        return rate;
    };
    let mut out = rate;
    for (r, &ar) in list.iter().enumerate() {
        out += columns[ar] * c[r];
    }
    out
}

/// Viscoplastic flow at a stress point: (stress source `−D:ε̇vp`, `ε̄̇vp`).
/// With `implicit = Some(dt)` the backward-Euler rate over `dt`.
#[inline]
fn plastic_source<T: Real>(
    vp: &Perzyna<T>,
    m: &Material<T>,
    st: StressState,
    sigma: &Sym3<T>,
    eq: T,
    implicit: Option<T>,
) -> (Sym3<T>, T) {
    let fl = match implicit {
        None => vp.flow(sigma, eq),
        Some(dt) => {
            let f = tsph_materials::von_mises(sigma);
            if f <= vp.current_yield(eq) {
                return (Sym3::zeros(), T::zero());
            }
            let n = tsph_materials::deviator(sigma) * (T::of(1.5) / f);
            let k = tsph_materials::contract(&n, &st.stress_rate(&m.elastic, &n));
            vp.flow_implicit(sigma, eq, dt, k)
        }
    };
    if fl.equivalent_rate == T::zero() {
        return (Sym3::zeros(), T::zero());
    }
    (
        -st.stress_rate(&m.elastic, &fl.strain_rate),
        fl.equivalent_rate,
    )
}

impl<T: Real, const D: usize> Solver<T, D> {
    /// Checks the setup, builds the two operators and allocates every buffer.
    pub fn new(setup: Setup<T, D>) -> Result<Self, SetupError> {
        let Setup {
            particles,
            material,
            stress_state,
            boundaries,
            loads,
            settings,
        } = setup;
        if stress_state.dimension() != D {
            return Err(SetupError::StressState {
                state: stress_state,
                expected: stress_state.dimension(),
                dim: D,
            });
        }
        let positive = |name: &'static str, v: T| {
            if v > T::zero() && v.is_finite() {
                Ok(())
            } else {
                Err(SetupError::Parameter {
                    name,
                    value: v.to_f64(),
                    allowed: "must be > 0 and finite",
                })
            }
        };
        positive("density", material.density)?;
        positive("smoothing_ratio", settings.smoothing_ratio)?;
        positive("support_factor", settings.support_factor)?;
        positive("courant", settings.courant)?;
        positive("energy_growth_limit", settings.energy_growth_limit)?;
        if let Some(dt) = settings.time_step {
            positive("time_step", dt)?;
        }
        let constraints = Constraints::compile(&boundaries, &particles)?;
        if !(settings.mass_damping >= T::zero() && settings.mass_damping.is_finite()) {
            return Err(SetupError::Parameter {
                name: "mass_damping",
                value: settings.mass_damping.to_f64(),
                allowed: "must be >= 0 and finite (1/s)",
            });
        }
        let mut compiled_loads = Vec::new();
        for l in &loads {
            let (sel, _) = crate::boundary::select(&l.name, &l.selection, &particles)?;
            if l.component >= D || !l.total.is_finite() {
                return Err(SetupError::Parameter {
                    name: "load component/total",
                    value: l.component as f64,
                    allowed: "component must be an axis of the dimension and total finite",
                });
            }
            l.function.validate().map_err(|m| {
                SetupError::Boundary(BoundaryError::Function {
                    group: l.name.clone(),
                    message: m,
                })
            })?;
            let vol = sel
                .iter()
                .fold(T::zero(), |a, &i| a + particles.real.volumes[i]);
            compiled_loads.push((
                sel.iter().map(|&i| i as u32).collect::<Vec<u32>>(),
                l.component,
                T::of(l.total) / vol,
                l.function.clone(),
            ));
        }
        if let Some(h) = settings.smoothing_length {
            positive("smoothing_length", h)?;
        }
        let h = settings
            .smoothing_length
            .unwrap_or(settings.smoothing_ratio * particles.spacing);
        // A lattice with different spacings per axis gets a kernel stretched
        // like the lattice (h_d = smoothing_ratio · Δx_d), so that every axis
        // sees the same number of neighbours; an absolute smoothing length
        // keeps the kernel round.
        let mut stretch = [T::one(); 3];
        if settings.smoothing_length.is_none() {
            for (d, s) in stretch.iter_mut().enumerate().take(D) {
                *s = particles.spacings[d] / particles.spacing;
            }
        }
        let os = OperatorSettings {
            smoothing_length: h,
            support_factor: settings.support_factor,
            correction: settings.correction,
            stretch,
            kernel: settings.kernel,
        };
        let mirror_sides = match settings.boundary_treatment {
            BoundaryTreatment::Direct => Vec::new(),
            BoundaryTreatment::Mirror => mirror_sides(
                &boundaries,
                &particles,
                settings.free_face_image == FreeFaceImage::Linear,
            )?,
        };
        let reach = SVector::<T, D>::from_fn(|d, _| settings.support_factor * h * stretch[d]);
        let tol = particles.spacing * T::of(1e-9);
        let ghost_real = Ghosts::build(
            &particles.real.positions,
            &particles.real.volumes,
            &mirror_sides,
            &reach,
            tol,
        )
        .map_err(|e| SetupError::Anchor {
            set: "real",
            source: e,
        })?;
        let ghost_virt = Ghosts::build(
            &particles.virt.positions,
            &particles.virt.volumes,
            &mirror_sides,
            &reach,
            tol,
        )
        .map_err(|e| SetupError::Anchor {
            set: "virtual",
            source: e,
        })?;
        let traction_faces: Vec<usize> = if settings.boundary_treatment == BoundaryTreatment::Mirror
        {
            boundaries
                .iter()
                .filter(|g| {
                    g.conditions
                        .iter()
                        .any(|c| matches!(c, crate::boundary::Condition::Traction { .. }))
                })
                .filter_map(|g| group_side(g, &particles))
                .filter_map(|(f, _, _)| particles.faces.iter().position(|x| x.name == f.name))
                .collect()
        } else {
            Vec::new()
        };
        let mut conditions_real = Vec::new();
        let mut offsets_real = traction_offsets(
            &boundaries,
            &particles,
            &constraints,
            &mirror_sides,
            &ghost_real,
            &particles.real.positions,
            &mut conditions_real,
        );
        let mut conditions_virt = Vec::new();
        let mut offsets_virt = traction_offsets(
            &boundaries,
            &particles,
            &constraints,
            &mirror_sides,
            &ghost_virt,
            &particles.virt.positions,
            &mut conditions_virt,
        );
        let voffsets_real = velocity_offsets(
            &boundaries,
            &particles,
            &constraints,
            &mirror_sides,
            &ghost_real,
        );
        let voffsets_virt = velocity_offsets(
            &boundaries,
            &particles,
            &constraints,
            &mirror_sides,
            &ghost_virt,
        );
        // A particle on a mirrored side is its own image: in the extended
        // (mirrored) set it stands for itself and its image, so its
        // operator volume is doubled per mirrored side it lies on. This keeps
        // the extended lattice uniform across the side. The same holds for
        // an image that lies on the plane of another mirrored side (the
        // image across x of a particle on the y side): without it the
        // extended volumes are not separable at a corner of two mirrored
        // sides, and a field uniform along the x side is no longer uniform
        // in the rows next to the y side (measured: σyy varied by 3.5e-3
        // across the base row after one step; tests/mirror_corners.rs).
        let ext = |set: &crate::geometry::ParticleSet<T, D>, g: &Ghosts<T, D>| {
            let mut p = set.positions.clone();
            p.extend_from_slice(&g.positions);
            let mut v = set.volumes.clone();
            v.extend_from_slice(&g.volumes);
            for (x, vol) in p.iter().zip(v.iter_mut()) {
                for m in &mirror_sides {
                    if (x[m.axis] - m.at).abs() <= tol {
                        *vol *= T::of(2.0);
                    }
                }
            }
            (p, v)
        };
        let (rp, rv) = ext(&particles.real, &ghost_real);
        let (vp, vv) = ext(&particles.virt, &ghost_virt);
        let r2v = Operator::build(&rp, &rv, &particles.virt.positions, &os).map_err(|source| {
            SetupError::Operator {
                which: "real→virtual",
                source,
            }
        })?;
        let v2r = Operator::build(&vp, &vv, &particles.real.positions, &os).map_err(|source| {
            SetupError::Operator {
                which: "virtual→real",
                source,
            }
        })?;
        // each step's traction force made the requested one
        normalise_tractions(
            &mut offsets_real,
            &conditions_real,
            &r2v,
            particles.real.len(),
            &particles.virt.volumes,
        );
        normalise_tractions(
            &mut offsets_virt,
            &conditions_virt,
            &v2r,
            particles.virt.len(),
            &particles.real.volumes,
        );
        if !(settings.hourglass >= T::zero() && settings.hourglass.is_finite()) {
            return Err(SetupError::Parameter {
                name: "hourglass",
                value: settings.hourglass.to_f64(),
                allowed: "must be >= 0 and finite (dimensionless)",
            });
        }
        let hourglass = if settings.hourglass > T::zero() {
            Some(
                crate::hourglass::Hourglass::build(
                    &particles.real.positions,
                    &particles.real.volumes,
                    material.elastic.youngs_modulus(),
                    settings.hourglass,
                    h,
                    &SVector::from_fn(|d, _| stretch[d]),
                )
                .ok_or(SetupError::Parameter {
                    name: "hourglass",
                    value: settings.hourglass.to_f64(),
                    allowed: "needs every real particle to have neighbours spanning the space",
                })?,
            )
        } else {
            None
        };
        let wave_speed = stress_state.wave_speed(&material.elastic, material.density);
        let dt = settings
            .time_step
            .unwrap_or(settings.courant * particles.spacing / wave_speed);
        let nr = particles.real.len();
        let nv = particles.virt.len();
        let half = Half {
            velocity: vec![SVector::zeros(); nv],
            stress: vec![Sym3::zeros(); nv],
            source: vec![Sym3::zeros(); nv],
            eq_rate: vec![T::zero(); nv],
        };
        let nf = constraints.functions.len();
        // the particles on mirrored traction-free / traction sides
        let mut free_axes = Vec::new();
        for m in mirror_sides
            .iter()
            .filter(|m| m.kind == MirrorKind::TractionFree)
        {
            free_axes.resize(nr, 0u8);
            for (i, x) in particles.real.positions.iter().enumerate() {
                if (x[m.axis] - m.at).abs() <= tol {
                    free_axes[i] |= 1 << m.axis;
                }
            }
        }
        let free_columns = std::array::from_fn(|d| {
            let mut e = Sym3::<T>::zeros();
            if d < D {
                e[voigt_index(d, d)] = T::one();
            }
            stress_state.stress_rate(&material.elastic, &e)
        });
        let mut prescribed = vec![0u8; nr];
        for &(p, c, _) in &constraints.velocity {
            prescribed[p as usize] |= 1 << c;
        }
        let mut s = Self {
            particles,
            material,
            stress_state,
            settings,
            constraints,
            r2v,
            v2r,
            offsets_real,
            offsets_virt,
            voffsets_real,
            voffsets_virt,
            ghost_real,
            ghost_virt,
            mirror_sides,
            dt,
            wave_speed,
            operator_settings: os,
            hourglass,
            time: 0.0,
            steps: 0,
            state: State::zeros(nr),
            next: State::zeros(nr),
            half,
            real_source: vec![Sym3::zeros(); nr],
            real_eq_rate: vec![T::zero(); nr],
            real_dissipation: vec![T::zero(); nr],
            loaded: {
                let mut v: Vec<u32> = compiled_loads
                    .iter()
                    .flat_map(|l| l.0.iter().copied())
                    .collect();
                v.sort_unstable();
                v.dedup();
                v
            },
            loads: compiled_loads,
            body: vec![SVector::zeros(); nr],
            real_damped: vec![T::zero(); nr],
            mid_velocity: vec![SVector::zeros(); nr],
            prescribed,
            displacement_rate: vec![SVector::zeros(); nr],
            traction_force: vec![SVector::zeros(); nr],
            traction_faces,
            free_axes,
            free_columns,
            function_values: vec![T::zero(); nf],
            energy: EnergyAccount::default(),
            last_power: 0.0,
            peak_work: 0.0,
            guard_work: 0.0,
            peak_guard: 0.0,
        };
        s.reset_energy();
        Ok(s)
    }

    /// Replaces the state (e.g. an initial velocity field); boundary
    /// conditions at the current time are imposed on it and the energy
    /// account restarts from it.
    pub fn set_state(&mut self, state: State<T, D>) {
        assert_eq!(state.velocity.len(), self.particles.real.len());
        self.state = state;
        self.next = self.state.clone();
        self.reset_energy();
    }

    fn reset_energy(&mut self) {
        let t = self.time;
        self.peak_work = 0.0;
        self.guard_work = 0.0;
        self.peak_guard = 0.0;
        Self::impose(
            &self.constraints,
            &mut self.function_values,
            &mut self.state,
            t,
        );
        let (k, e) = self.kinetic_elastic(&self.state);
        let hg = self
            .hourglass
            .as_mut()
            .map_or(0.0, |h| h.energy(&self.state.displacement));
        self.energy = EnergyAccount {
            kinetic: k,
            elastic: e,
            hourglass: hg,
            initial: k + e + hg,
            ..Default::default()
        };
        self.last_power = self.external_power(&self.state);
    }

    /// The kinetic energy of the last step's displacement rate,
    /// `½ ρ Σ Ω |(uⁿ⁺¹ − uⁿ)/Δt|²` (J per unit thickness in 2D): the motion a
    /// rest criterion should look at. Under [`DisplacementUpdate::Midpoint`]
    /// it vanishes at a loaded steady state, where the kinetic energy of the
    /// real velocities does not (see [`DisplacementUpdate`]).
    pub fn motion_energy(&self) -> f64 {
        let (rho, vol, r) = (
            self.material.density,
            &self.particles.real.volumes,
            &self.displacement_rate,
        );
        det_sum(vol.len(), |i| {
            (T::of(0.5) * rho * vol[i] * r[i].norm_squared()).to_f64()
        })
    }

    /// Time step `Δt` (s).
    pub fn dt(&self) -> T {
        self.dt
    }
    /// Current time (s).
    pub fn time(&self) -> f64 {
        self.time
    }
    /// Steps taken.
    pub fn steps(&self) -> u64 {
        self.steps
    }
    /// The state of the real particles at the current time.
    pub fn state(&self) -> &State<T, D> {
        &self.state
    }
    /// The particle layout.
    pub fn particles(&self) -> &Particles<T, D> {
        &self.particles
    }
    /// The material.
    pub fn material(&self) -> &Material<T> {
        &self.material
    }
    /// The stress state.
    pub fn stress_state(&self) -> StressState {
        self.stress_state
    }
    /// The numerical settings.
    pub fn settings(&self) -> &Settings<T> {
        &self.settings
    }
    /// The smoothing length `h` (m) along the axis of the smallest spacing
    /// (along axis `d` it is `h · stretch[d]`, see
    /// [`Solver::operator_settings`]).
    pub fn smoothing_length(&self) -> T {
        self.operator_settings.smoothing_length
    }
    /// The settings both operators were built with.
    pub fn operator_settings(&self) -> OperatorSettings<T> {
        self.operator_settings
    }
    /// The fastest elastic wave speed `c` (m/s).
    pub fn wave_speed(&self) -> T {
        self.wave_speed
    }
    /// The energy account at the current time.
    pub fn energy(&self) -> EnergyAccount {
        self.energy
    }
    /// The real→virtual operator (first step).
    pub fn real_to_virtual(&self) -> &Operator<T, D> {
        &self.r2v
    }
    /// The virtual→real operator (second step).
    pub fn virtual_to_real(&self) -> &Operator<T, D> {
        &self.v2r
    }
    /// The mirrored sides (empty with [`BoundaryTreatment::Direct`]).
    pub fn mirror_sides(&self) -> &[MirrorSide<T>] {
        &self.mirror_sides
    }
    /// The images of the real and of the virtual particles.
    pub fn ghosts(&self) -> (&Ghosts<T, D>, &Ghosts<T, D>) {
        (&self.ghost_real, &self.ghost_virt)
    }
    /// The compiled boundary conditions.
    pub fn constraints(&self) -> &Constraints {
        &self.constraints
    }

    /// The number of steps of size `Δt` needed to reach `end_time` (s): the
    /// smallest `n` with `n Δt ≥ end_time` (up to rounding by 1e-9 Δt).
    pub fn steps_to(&self, end_time: f64) -> u64 {
        let dt = self.dt.to_f64();
        let n = ((end_time - self.time) / dt - 1e-9).ceil();
        if n > 0.0 { n as u64 } else { 0 }
    }

    fn impose(c: &Constraints, values: &mut [T], st: &mut State<T, D>, t: f64) {
        for (v, f) in values.iter_mut().zip(&c.functions) {
            *v = T::of(f.eval(t));
        }
        for &(p, comp, f) in &c.velocity {
            st.velocity[p as usize][comp as usize] = values[f as usize];
        }
        for &(p, k) in &c.stress_zero {
            st.stress[p as usize][k as usize] = T::zero();
        }
        for &(p, k, f, s) in &c.stress_value {
            st.stress[p as usize][k as usize] = values[f as usize] * T::of(s);
        }
    }

    fn kinetic_elastic(&self, st: &State<T, D>) -> (f64, f64) {
        let rho = self.material.density;
        let vol = &self.particles.real.volumes;
        let el = &self.material.elastic;
        let k = det_sum(vol.len(), |i| {
            (T::of(0.5) * rho * vol[i] * st.velocity[i].norm_squared()).to_f64()
        });
        let e = det_sum(vol.len(), |i| {
            (vol[i] * el.energy_density(&st.stress[i])).to_f64()
        });
        (k, e)
    }

    /// `∮ (σ·n)·v dA` over the faces (W per unit section/thickness).
    fn external_power(&self, st: &State<T, D>) -> f64 {
        self.face_flux(&st.stress, &st.stress, &st.velocity, false)
    }

    /// `Σ_faces Σ_p m_p ((σa_p + σb_p)/2 · n)·w_p`: the faces' power on the
    /// motion `w` (per particle), with the stress the mean of two levels;
    /// the sides with a prescribed traction only when `with_tractions`.
    fn face_flux(
        &self,
        sa: &[Sym3<T>],
        sb: &[Sym3<T>],
        w: &[SVector<T, D>],
        with_tractions: bool,
    ) -> f64 {
        let mut p = 0.0;
        for (k, f) in self.particles.faces.iter().enumerate() {
            if !with_tractions && self.traction_faces.contains(&k) {
                continue;
            }
            for (&i, &m) in f.particles.iter().zip(&f.measures) {
                let t = stress_dot(&((sa[i] + sb[i]) * T::of(0.5)), &f.normal);
                p += (m * t.dot(&w[i])).to_f64();
            }
        }
        p
    }

    /// `Σ Ω b·w` over the loaded particles, `w(p)` their motion over the
    /// step (m).
    fn body_work(&self, w: impl Fn(usize) -> SVector<T, D>) -> f64 {
        self.loaded
            .iter()
            .map(|&p| {
                let p = p as usize;
                (self.particles.real.volumes[p] * self.body[p].dot(&w(p))).to_f64()
            })
            .sum()
    }

    /// Advances the solution by one step `Δt`:
    ///
    /// 1. at the virtual particles, `U^{n+½} = Ũ^n + Δt/2 (S̃^n − ∇̃·F^n)` from
    ///    the real particles (eq. 22), and the sources `S^{n+½}` (eq. 3);
    /// 2. at the real particles, `U^{n+1} = U^n + Δt (S̃^{n+½} − ∇̃·F^{n+½})`
    ///    from the virtual particles (eq. 24), `ε̄vp` with the same rates;
    /// 3. boundary conditions at `t^{n+1}`, displacement, energy account and
    ///    a stability check.
    ///
    /// Allocates nothing. On instability the state is left at the failed
    /// step so that it can be inspected or written out.
    pub fn step(&mut self) -> Result<(), Instability> {
        let dt = self.dt;
        let half_dt = dt * T::of(0.5);
        let rho_inv = T::one() / self.material.density;
        let mat = self.material;
        let st = self.stress_state;
        let vp = mat.viscoplastic;
        let implicit = self.settings.source_update != SourceUpdate::Explicit;
        let local = self.settings.source_update == SourceUpdate::Local;
        let has_loads = !self.loads.is_empty();
        if has_loads {
            let t_mid = self.time + 0.5 * dt.to_f64();
            for &p in &self.loaded {
                self.body[p as usize] = SVector::zeros();
            }
            for (parts, comp, density, f) in &self.loads {
                let b = *density * T::of(f.eval(t_mid));
                for &p in parts {
                    self.body[p as usize][*comp] += b;
                }
            }
        }
        let decay = if self.settings.mass_damping > T::zero() {
            (-self.settings.mass_damping * dt).exp()
        } else {
            T::one()
        };
        if !self.offsets_real.is_empty() || !self.offsets_virt.is_empty() {
            let f = &self.constraints.functions;
            set_offsets(&mut self.ghost_real, &self.offsets_real, f, self.time);
            let t_mid = self.time + 0.5 * dt.to_f64();
            set_offsets(&mut self.ghost_virt, &self.offsets_virt, f, t_mid);
        }
        if !self.voffsets_real.is_empty() || !self.voffsets_virt.is_empty() {
            let f = &self.constraints.functions;
            set_velocity_offsets(&mut self.ghost_real, &self.voffsets_real, f, self.time);
            let t_mid = self.time + 0.5 * dt.to_f64();
            set_velocity_offsets(&mut self.ghost_virt, &self.voffsets_virt, f, t_mid);
        }
        let first_dt = implicit.then_some(half_dt);
        let second_dt = implicit.then_some(dt);

        // Sources at the real particles at t^n.
        if let Some(vp) = &vp {
            let state = &self.state;
            (
                self.real_source.par_iter_mut(),
                self.real_eq_rate.par_iter_mut(),
            )
                .into_par_iter()
                .enumerate()
                .with_min_len(256)
                .for_each(|(i, (s, r))| {
                    let (src, rate) = plastic_source(
                        vp,
                        &mat,
                        st,
                        &state.stress[i],
                        state.eq_vp_strain[i],
                        first_dt,
                    );
                    *s = src;
                    *r = rate;
                });
        }

        // First step: real → virtual (eq. 22).
        {
            let state = &self.state;
            let r2v = &self.r2v;
            let rs = &self.real_source;
            let rr = &self.real_eq_rate;
            let gr = &self.ghost_real;
            let nr = state.velocity.len();
            let body = &self.body;
            let h = &mut self.half;
            (
                h.velocity.par_iter_mut(),
                h.stress.par_iter_mut(),
                h.source.par_iter_mut(),
                h.eq_rate.par_iter_mut(),
            )
                .into_par_iter()
                .enumerate()
                .with_min_len(128)
                .for_each(|(i, (hv, hs, hsrc, hr))| {
                    let row = r2v.row(i);
                    let mut v = SVector::<T, D>::zeros();
                    let mut s = Sym3::<T>::zeros();
                    let mut l = SMatrix::<T, D, D>::zeros();
                    let mut div = SVector::<T, D>::zeros();
                    for k in 0..row.sources.len() {
                        let j = row.sources[k] as usize;
                        let w = row.weights[k];
                        let g = &row.gradients[k];
                        let (vj, sj) = source(j, nr, &state.velocity, &state.stress, gr);
                        v += vj * w;
                        s += sj * w;
                        l += vj * g.transpose();
                        div += stress_dot(&sj, g);
                    }
                    let mut sig = s + st.stress_rate(&mat.elastic, &strain_rate(&l)) * half_dt;
                    if has_loads {
                        // b is a vector: its images carry the velocity parity
                        for k in 0..row.sources.len() {
                            let j = row.sources[k] as usize;
                            let (p, g) = image(j, nr, gr);
                            div += g.map_or(body[p], |g| gr.vector(g, body)) * row.weights[k];
                        }
                    }
                    *hv = v + div * (rho_inv * half_dt);
                    if let Some(vp) = &vp {
                        let mut src = Sym3::<T>::zeros();
                        let mut eq = T::zero();
                        let mut eqr = T::zero();
                        for k in 0..row.sources.len() {
                            let j = row.sources[k] as usize;
                            let w = row.weights[k];
                            let (p, g) = image(j, nr, gr);
                            src += g.map_or(rs[p], |g| gr.tensor(g, rs)) * w;
                            eq += state.eq_vp_strain[p] * w;
                            eqr += rr[p] * w;
                        }
                        sig += src * half_dt;
                        // the n+½ sources feed only the interpolated source of
                        // the second step, which the local return replaces
                        if !local {
                            let eqh = eq + eqr * half_dt;
                            let (s2, r2) = plastic_source(vp, &mat, st, &sig, eqh, second_dt);
                            *hsrc = s2;
                            *hr = r2;
                        }
                    }
                    *hs = sig;
                });
        }

        // Second step: virtual → real (eq. 24).
        {
            let state = &self.state;
            let v2r = &self.v2r;
            let h = &self.half;
            let gv = &self.ghost_virt;
            let n_virt = h.velocity.len();
            let has_tractions = !self.offsets_virt.is_empty();
            let midpoint = self.settings.displacement_update == DisplacementUpdate::Midpoint;
            let plastic = vp.is_some();
            let free_axes = &self.free_axes;
            let free_columns = &self.free_columns;
            let next = &mut self.next;
            let vol = &self.particles.real.volumes;
            let body = &self.body;
            let rho = mat.density;
            (
                next.velocity.par_iter_mut(),
                next.stress.par_iter_mut(),
                next.eq_vp_strain.par_iter_mut(),
                self.real_dissipation.par_iter_mut(),
                self.real_damped.par_iter_mut(),
                self.traction_force.par_iter_mut(),
                self.mid_velocity.par_iter_mut(),
            )
                .into_par_iter()
                .enumerate()
                .with_min_len(128)
                .for_each(|(i, (nv, ns, ne, nd, ndamp, ntf, nmid))| {
                    let row = v2r.row(i);
                    let mut l = SMatrix::<T, D, D>::zeros();
                    let mut div = SVector::<T, D>::zeros();
                    for k in 0..row.sources.len() {
                        let j = row.sources[k] as usize;
                        let g = &row.gradients[k];
                        let (vj, sj) = source(j, n_virt, &h.velocity, &h.stress, gv);
                        l += vj * g.transpose();
                        div += stress_dot(&sj, g);
                    }
                    if midpoint {
                        // Ĩ v^{n+½} for the displacement (a second pass, so
                        // that the trapezoid update pays nothing for it)
                        let mut vmid = SVector::<T, D>::zeros();
                        for k in 0..row.sources.len() {
                            let j = row.sources[k] as usize;
                            let vj = if j < n_virt {
                                h.velocity[j]
                            } else {
                                gv.velocity(j - n_virt, &h.velocity)
                            };
                            vmid += vj * row.weights[k];
                        }
                        *nmid = vmid;
                    }
                    if has_tractions {
                        let mut f = SVector::<T, D>::zeros();
                        for k in 0..row.sources.len() {
                            let j = row.sources[k] as usize;
                            if j >= n_virt {
                                f += stress_dot(&gv.stress_offset[j - n_virt], &row.gradients[k]);
                            }
                        }
                        *ntf = f;
                    }
                    let mut v1 = state.velocity[i] + div * (rho_inv * dt);
                    if has_loads {
                        v1 += body[i] * (rho_inv * dt);
                    }
                    if decay < T::one() {
                        let v2 = v1 * decay;
                        *ndamp =
                            T::of(0.5) * rho * vol[i] * (v1.norm_squared() - v2.norm_squared());
                        v1 = v2;
                    }
                    *nv = v1;
                    let mut rate = st.stress_rate(&mat.elastic, &strain_rate(&l));
                    if let Some(&axes) = free_axes.get(i)
                        && axes != 0
                    {
                        rate = free_face_rate(rate, axes, free_columns);
                    }
                    let mut sig = state.stress[i] + rate * dt;
                    let mut eq = state.eq_vp_strain[i];
                    if let (true, Some(vp)) = (local, &vp) {
                        let (src, r) = plastic_source(vp, &mat, st, &sig, eq, Some(dt));
                        sig += src * dt;
                        eq += r * dt;
                        let mid = (state.stress[i] + sig) * T::of(0.5);
                        *nd = -vol[i] * mat.elastic.energy_bilinear(&mid, &(src * dt));
                    } else if plastic {
                        let mut src = Sym3::<T>::zeros();
                        let mut eqr = T::zero();
                        for k in 0..row.sources.len() {
                            let j = row.sources[k] as usize;
                            let w = row.weights[k];
                            let (p, g) = image(j, n_virt, gv);
                            src += g.map_or(h.source[p], |g| gv.tensor(g, &h.source)) * w;
                            eqr += h.eq_rate[p] * w;
                        }
                        sig += src * dt;
                        eq += eqr * dt;
                        // the energy this source removes from the particle:
                        // −Ω σ_mid : C⁻¹ : (Δt S̃), σ_mid = (σ^n + σ^{n+1})/2
                        let mid = (state.stress[i] + sig) * T::of(0.5);
                        *nd = -vol[i] * mat.elastic.energy_bilinear(&mid, &(src * dt));
                    }
                    *ns = sig;
                    *ne = eq;
                });
        }

        if let Some(hg) = &mut self.hourglass {
            hg.accelerate(
                &self.state.displacement,
                &self.state.velocity,
                &self.particles.real.volumes,
                mat.density,
                dt,
                &mut self.next.velocity,
            );
        }
        let t_new = self.time + dt.to_f64();
        Self::impose(
            &self.constraints,
            &mut self.function_values,
            &mut self.next,
            t_new,
        );
        {
            let v0 = &self.state.velocity;
            let u0 = &self.state.displacement;
            let next = &mut self.next;
            let midpoint = self.settings.displacement_update == DisplacementUpdate::Midpoint;
            let (mid, prescribed) = (&self.mid_velocity, &self.prescribed);
            let inv_dt = T::one() / dt;
            (
                next.displacement.par_iter_mut(),
                next.velocity.par_iter(),
                self.displacement_rate.par_iter_mut(),
            )
                .into_par_iter()
                .enumerate()
                .with_min_len(512)
                .for_each(|(i, (u, v1, rate))| {
                    let trapezoid = (v0[i] + v1) * half_dt;
                    let du = if midpoint {
                        let m = mid[i] * dt;
                        SVector::from_fn(|c, _| {
                            if prescribed[i] & (1 << c) != 0 {
                                trapezoid[c]
                            } else {
                                m[c]
                            }
                        })
                    } else {
                        trapezoid
                    };
                    *u = u0[i] + du;
                    *rate = du * inv_dt;
                });
        }
        // the loads' work on the real velocities, whose kinetic energy the
        // account holds (at a loaded steady state they keep an O(Δt) part,
        // see `DisplacementUpdate`, so the work drifts slowly there)
        let mut load_work = 0.0;
        if !self.offsets_virt.is_empty() {
            let (v0, v1, f, vol) = (
                &self.state.velocity,
                &self.next.velocity,
                &self.traction_force,
                &self.particles.real.volumes,
            );
            load_work += det_sum(v0.len(), |i| {
                (vol[i] * f[i].dot(&((v0[i] + v1[i]) * half_dt))).to_f64()
            });
        }
        load_work += self.body_work(|p| (self.state.velocity[p] + self.next.velocity[p]) * half_dt);
        std::mem::swap(&mut self.state, &mut self.next);
        self.time = t_new;
        self.steps += 1;

        // Energy account.
        let dissipation = if vp.is_some() {
            let d = &self.real_dissipation;
            det_sum(d.len(), |i| d[i].to_f64())
        } else {
            0.0
        };
        let power = self.external_power(&self.state);
        let (k, e) = self.kinetic_elastic(&self.state);
        self.energy.kinetic = k;
        self.energy.elastic = e;
        self.energy.dissipated += dissipation;
        if let Some(hg) = &mut self.hourglass {
            self.energy.hourglass = hg.energy(&self.state.displacement);
        }
        let real_work = 0.5 * (self.last_power + power) * dt.to_f64() + load_work;
        if self.settings.displacement_update == DisplacementUpdate::Midpoint {
            // the account: every face's work on the displacement increments,
            // Σ m (σ̄·n)·Δu with σ̄ the mean of the two levels, and the
            // loads' on Δu (at a loaded steady state the real velocities keep
            // an O(Δt) part, so work on them drifts; damped to rest this
            // work is F δ, tested on the cantilever)
            let rate = &self.displacement_rate;
            let w = self.face_flux(&self.next.stress, &self.state.stress, rate, true) * dt.to_f64()
                + self.body_work(|p| rate[p] * dt);
            self.energy.external_work += w;
            self.guard_work += real_work;
            self.peak_guard = self.peak_guard.max(self.guard_work.abs());
        } else {
            self.energy.external_work += real_work;
        }
        if decay < T::one() {
            let d = &self.real_damped;
            self.energy.damped += det_sum(d.len(), |i| d[i].to_f64());
        }
        self.last_power = power;
        self.peak_work = self.peak_work.max(self.energy.external_work.abs());
        self.check_stability()
    }

    fn check_stability(&self) -> Result<(), Instability> {
        let energy = self.energy.kinetic + self.energy.elastic;
        // under the midpoint update the work on Δu lags the real velocities
        // in the first steps of a sudden load; the check takes the larger
        let supplied = self.energy.initial + self.peak_work.max(self.peak_guard);
        let mut kind = None;
        if !energy.is_finite() {
            let st = &self.state;
            let bad = (0..st.velocity.len())
                .find_map(|i| {
                    if !st.velocity[i].iter().all(|x| x.is_finite()) {
                        Some((i, "velocity"))
                    } else if !st.stress[i].iter().all(|x| x.is_finite()) {
                        Some((i, "stress"))
                    } else {
                        None
                    }
                })
                .unwrap_or((0, "energy"));
            kind = Some(InstabilityKind::NonFinite {
                particle: bad.0,
                field: bad.1,
            });
        } else if supplied > 0.0 && energy > self.settings.energy_growth_limit.to_f64() * supplied {
            kind = Some(InstabilityKind::EnergyGrowth { energy, supplied });
        }
        let Some(kind) = kind else { return Ok(()) };
        let (fi, fv) = self
            .state
            .velocity
            .iter()
            .enumerate()
            .map(|(i, v)| (i, v.norm().to_f64()))
            .fold(
                (0, f64::NEG_INFINITY),
                |a, b| if !(b.1 <= a.1) { b } else { a },
            );
        Err(Instability {
            step: self.steps,
            time: self.time,
            kind,
            fastest: (fi, fv),
            fastest_position: self.particles.real.positions[fi]
                .iter()
                .map(|x| x.to_f64())
                .collect(),
            courant: (self.dt * self.wave_speed / self.particles.spacing).to_f64(),
            smoothing_ratio: (self.operator_settings.smoothing_length / self.particles.spacing)
                .to_f64(),
        })
    }
}
