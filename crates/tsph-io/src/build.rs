//! Turning a [`Scene`] into a [`tsph_core::Setup`], with every value
//! checked and every error naming its field.

use crate::scene::*;
use std::path::{Path, PathBuf};
use tsph_core::tsph_kernels::Real;
use tsph_core::tsph_kernels::nalgebra::SVector;
use tsph_core::tsph_materials::{IsotropicElastic, Material, Perzyna, StressState, VOIGT_NAMES};
use tsph_core::*;

/// A scene checked and converted for dimension `D`.
#[derive(Clone, Debug)]
pub struct Built<T, const D: usize> {
    /// The solver setup.
    pub setup: Setup<T, D>,
    /// The probes.
    pub probes: Vec<Probe<T, D>>,
    /// End time (s).
    pub end_time: f64,
    /// Output intervals.
    pub frames: usize,
    /// Probe cadence (steps).
    pub probe_every: usize,
    /// The rest criterion, if any: `(kinetic ratio, earliest time)`.
    pub stop_at_rest: Option<(f64, f64)>,
    /// The most steps the run may take.
    pub max_steps: u64,
}

struct Ctx<'a> {
    file: &'a Path,
}

impl Ctx<'_> {
    fn err(&self, field: impl Into<String>, message: impl Into<String>) -> SceneError {
        SceneError::Invalid {
            file: PathBuf::from(self.file),
            field: field.into(),
            message: message.into(),
        }
    }
    fn positive(&self, field: &str, v: f64, unit: &str) -> Result<(), SceneError> {
        if v > 0.0 && v.is_finite() {
            Ok(())
        } else {
            Err(self.err(
                field,
                format!(
                    "{} is not allowed: must be a finite number > 0 ({unit})",
                    show(v)
                ),
            ))
        }
    }
    fn vector<T: Real, const D: usize>(
        &self,
        field: &str,
        v: &[f64],
    ) -> Result<SVector<T, D>, SceneError> {
        if v.len() != D {
            return Err(self.err(
                field,
                format!("has {} entries; a {D}D scene needs {D}", v.len()),
            ));
        }
        if let Some(x) = v.iter().find(|x| !x.is_finite()) {
            return Err(self.err(field, format!("{x} is not a finite coordinate")));
        }
        Ok(SVector::<T, D>::from_iterator(v.iter().map(|x| T::of(*x))))
    }
}

/// Parses a probe quantity name.
pub fn parse_quantity(name: &str, dim: usize) -> Result<Quantity, String> {
    let axes = ["x", "y", "z"];
    let allowed = || {
        let mut v: Vec<String> = Vec::new();
        for a in &axes[..dim] {
            v.push(format!("velocity_{a}"));
            v.push(format!("displacement_{a}"));
        }
        for (k, n) in VOIGT_NAMES.iter().enumerate() {
            if stress_component_allowed(k, dim) {
                v.push(format!("stress_{n}"));
            }
        }
        v.push("von_mises_stress".into());
        v.push("eq_vp_strain".into());
        format!("unknown quantity `{name}` (allowed: {})", v.join(", "))
    };
    let axis = |s: &str| axes[..dim].iter().position(|a| *a == s);
    if let Some(a) = name.strip_prefix("velocity_").and_then(axis) {
        return Ok(Quantity::Velocity(a));
    }
    if let Some(a) = name.strip_prefix("displacement_").and_then(axis) {
        return Ok(Quantity::Displacement(a));
    }
    if let Some(c) = name.strip_prefix("stress_") {
        if let Some(k) = VOIGT_NAMES.iter().position(|n| *n == c)
            && stress_component_allowed(k, dim)
        {
            return Ok(Quantity::Stress(k));
        }
        return Err(allowed());
    }
    match name {
        "von_mises_stress" => Ok(Quantity::VonMises),
        "eq_vp_strain" => Ok(Quantity::EqVpStrain),
        _ => Err(allowed()),
    }
}

fn stress_component_allowed(k: usize, dim: usize) -> bool {
    crate::output::stress_components(dim).contains(&k)
}

/// A selection: exactly one of `side`, `box`, `indices`.
fn selection(ctx: &Ctx, field: &str, s: &SelectSpec) -> Result<Selection, SceneError> {
    match (&s.side, &s.region, &s.indices) {
        (Some(side), None, None) => Ok(Selection::Side(side.clone())),
        (None, Some(bx), None) => Ok(Selection::Box {
            min: bx.min.clone(),
            max: bx.max.clone(),
        }),
        (None, None, Some(ix)) => Ok(Selection::Indices(ix.clone())),
        _ => Err(ctx.err(field, "give exactly one of `side`, `box`, `indices`")),
    }
}

fn time_function(ctx: &Ctx, field: &str, f: &TimeFunctionSpec) -> Result<TimeFunction, SceneError> {
    let tf = match f {
        TimeFunctionSpec::Constant(v) => TimeFunction::Constant(*v),
        TimeFunctionSpec::Step { value, start, end } => TimeFunction::Step {
            value: *value,
            start: *start,
            end: end.unwrap_or(f64::INFINITY),
        },
        TimeFunctionSpec::Ramp { value, rise, end } => TimeFunction::Ramp {
            value: *value,
            rise: *rise,
            end: end.unwrap_or(f64::INFINITY),
        },
        TimeFunctionSpec::Table(p) => TimeFunction::Table(p.iter().map(|a| (a[0], a[1])).collect()),
    };
    tf.validate().map_err(|m| ctx.err(field, m))?;
    Ok(tf)
}

/// Checks `scene` and converts it for dimension `D` (`scene.dimension` must
/// equal `D`). `file` is used in messages. What only the compiled setup can
/// tell (selections against the particles, settings and their couplings,
/// the operators) is checked once, by [`tsph_core::Solver::new`]; its errors
/// reach the user through [`crate::run::RunError::Setup`].
pub fn build<T: Real, const D: usize>(
    scene: &Scene,
    file: &Path,
) -> Result<Built<T, D>, SceneError> {
    let ctx = Ctx { file };
    if scene.dimension != D {
        return Err(ctx.err(
            "dimension",
            format!(
                "{} does not match the solver dimension {D}",
                scene.dimension
            ),
        ));
    }
    let particles = match &scene.geometry {
        Geometry::Lattice(lat) => lattice::<T, D>(&ctx, lat, &scene.discretisation)?,
        Geometry::Points(p) => points::<T, D>(&ctx, p)?,
    };
    let material = material::<T>(&ctx, &scene.material)?;
    let stress_state = stress_state::<D>(&ctx, scene.stress_state)?;
    let stop_at_rest = time(&ctx, &scene.time)?;
    let boundaries = scene
        .boundaries
        .iter()
        .enumerate()
        .map(|(gi, b)| boundary::<D>(&ctx, gi, b))
        .collect::<Result<Vec<_>, _>>()?;
    // a group's name is how the solver's messages point back to it
    for (gi, b) in scene.boundaries.iter().enumerate() {
        if let Some(first) = scene.boundaries[..gi].iter().position(|o| o.name == b.name) {
            return Err(ctx.err(
                format!("boundaries.{gi}.name"),
                format!(
                    "`{}` already names boundaries.{first}: group names must be unique",
                    b.name
                ),
            ));
        }
    }
    let loads = scene
        .loads
        .iter()
        .enumerate()
        .map(|(li, l)| load::<D>(&ctx, li, l))
        .collect::<Result<Vec<_>, _>>()?;
    let probes = probes(&ctx, &scene.probes, &particles)?;
    Ok(Built {
        setup: Setup {
            particles,
            material,
            stress_state,
            boundaries,
            loads,
            settings: scene.discretisation.cast::<T>(),
        },
        probes,
        end_time: scene.time.end,
        frames: scene.time.frames,
        probe_every: scene.time.probe_every,
        stop_at_rest,
        max_steps: scene.time.max_steps,
    })
}

/// The number of steps a built scene takes with `solver`: at least one, at
/// most `time.max_steps`; otherwise an error that names the fields.
pub fn step_count<T: Real, const D: usize>(
    solver: &Solver<T, D>,
    end_time: f64,
    max_steps: u64,
    file: &Path,
) -> Result<u64, SceneError> {
    let ctx = Ctx { file };
    let n = solver.steps_to(end_time);
    let dt = solver.dt().to_f64();
    if n == 0 {
        return Err(ctx.err(
            "time.end",
            format!(
                "{} s is shorter than one time step (Δt = {} s from the material, the spacing and the Courant number): the run would take no step",
                show(end_time),
                show(dt)
            ),
        ));
    }
    if n > max_steps {
        let steps = (end_time / dt).ceil();
        return Err(ctx.err(
            "time.end",
            format!(
                "{} s needs {} steps of Δt = {} s, more than time.max_steps = {max_steps}: check the time, the material and the Courant number, or raise time.max_steps",
                show(end_time),
                show(steps),
                show(dt)
            ),
        ));
    }
    Ok(n)
}

/// The elastic constants: exactly one pair.
fn elastic<T: Real>(ctx: &Ctx, el: &ElasticSpec) -> Result<IsotropicElastic<T>, SceneError> {
    let f = "material.elastic";
    match (el.youngs_modulus, el.poisson_ratio, el.lame_lambda, el.shear_modulus, el.bulk_modulus) {
        (Some(e), nu, None, None, None) => {
            ctx.positive("material.elastic.youngs_modulus", e, "Pa")?;
            let nu = nu.unwrap_or(0.0);
            if !(nu > -1.0 && nu < 0.5) {
                return Err(ctx.err(format!("{f}.poisson_ratio"), format!("{nu} is not allowed: must lie in (-1, 0.5)")));
            }
            IsotropicElastic::new(T::of(e), T::of(nu))
        }
        (None, None, Some(l), Some(g), None) => IsotropicElastic::from_lame(T::of(l), T::of(g)),
        (None, None, None, Some(g), Some(k)) => IsotropicElastic::from_bulk_shear(T::of(k), T::of(g)),
        _ => {
            return Err(ctx.err(
                f,
                "give exactly one pair: youngs_modulus (+ poisson_ratio, default 0), lame_lambda + shear_modulus, or bulk_modulus + shear_modulus",
            ));
        }
    }
    .map_err(|e| ctx.err(f, e.to_string()))
}

/// Perzyna's parameters (eq. 3).
fn perzyna<T: Real>(ctx: &Ctx, p: &PerzynaSpec) -> Result<Perzyna<T>, SceneError> {
    let f = "material.viscoplastic";
    ctx.positive(&format!("{f}.yield_stress"), p.yield_stress, "Pa")?;
    if !(p.fluidity >= 0.0 && p.fluidity.is_finite()) {
        return Err(ctx.err(
            format!("{f}.fluidity"),
            format!("{} is not allowed: must be >= 0 (1/s)", p.fluidity),
        ));
    }
    if !(p.exponent >= 0.0 && p.exponent.is_finite()) {
        return Err(ctx.err(
            format!("{f}.exponent"),
            format!("{} is not allowed: must be >= 0", p.exponent),
        ));
    }
    if !(p.yield_floor_ratio > 0.0 && p.yield_floor_ratio <= 1.0) {
        return Err(ctx.err(
            format!("{f}.yield_floor_ratio"),
            format!("{} is not allowed: must lie in (0, 1]", p.yield_floor_ratio),
        ));
    }
    if !p.hardening_modulus.is_finite() {
        return Err(ctx.err(format!("{f}.hardening_modulus"), "must be finite (Pa)"));
    }
    Perzyna::with_floor(
        T::of(p.yield_stress),
        T::of(p.hardening_modulus),
        T::of(p.fluidity),
        T::of(p.exponent),
        T::of(p.yield_floor_ratio),
    )
    .map_err(|e| ctx.err(f, e.to_string()))
}

fn material<T: Real>(ctx: &Ctx, m: &MaterialSpec) -> Result<Material<T>, SceneError> {
    ctx.positive("material.density", m.density, "kg/m³")?;
    Ok(Material {
        density: T::of(m.density),
        elastic: elastic(ctx, &m.elastic)?,
        viscoplastic: m
            .viscoplastic
            .as_ref()
            .map(|p| perzyna(ctx, p))
            .transpose()?,
    })
}

fn stress_state<const D: usize>(
    ctx: &Ctx,
    given: Option<StressStateSpec>,
) -> Result<StressState, SceneError> {
    Ok(match (given, D) {
        (None, 1) | (Some(StressStateSpec::UniaxialStress), 1) => StressState::UniaxialStress,
        (None, 2) | (Some(StressStateSpec::PlaneStrain), 2) => StressState::PlaneStrain,
        (Some(StressStateSpec::PlaneStress), 2) => StressState::PlaneStress,
        (None, 3) | (Some(StressStateSpec::ThreeD), 3) => StressState::ThreeD,
        (Some(s), _) => {
            let allowed = match D {
                1 => "uniaxial_stress",
                2 => "plane_strain, plane_stress",
                _ => "three_d",
            };
            return Err(ctx.err(
                "stress_state",
                format!(
                    "{} is not a {D}D stress state (allowed: {allowed})",
                    serde_json::to_value(s).map_or_else(|_| format!("{s:?}"), |v| v.to_string())
                ),
            ));
        }
        (None, _) => unreachable!("D is 1, 2 or 3"),
    })
}

/// The time section; returns the rest criterion `(kinetic ratio, earliest
/// time)`, if any.
fn time(ctx: &Ctx, t: &TimeSpec) -> Result<Option<(f64, f64)>, SceneError> {
    ctx.positive("time.end", t.end, "s")?;
    if t.frames == 0 || t.frames > 1_000_000 {
        return Err(ctx.err(
            "time.frames",
            format!("{} is not allowed: must lie in 1..=1000000", t.frames),
        ));
    }
    if t.probe_every == 0 {
        return Err(ctx.err("time.probe_every", "0 is not allowed: must be >= 1"));
    }
    if t.max_steps == 0 {
        return Err(ctx.err("time.max_steps", "0 is not allowed: must be >= 1"));
    }
    let Some(r) = t.stop_at_rest else {
        return Ok(None);
    };
    if !(r.kinetic_ratio > 0.0 && r.kinetic_ratio < 1.0) {
        return Err(ctx.err(
            "time.stop_at_rest.kinetic_ratio",
            format!("{} is not allowed: must lie in (0, 1)", r.kinetic_ratio),
        ));
    }
    if !(r.after >= 0.0 && r.after.is_finite()) {
        return Err(ctx.err(
            "time.stop_at_rest.after",
            format!("{} is not allowed: must be >= 0 (s)", r.after),
        ));
    }
    Ok(Some((r.kinetic_ratio, r.after)))
}

/// An axis that exists in `D` dimensions.
fn axis<const D: usize>(ctx: &Ctx, a: Axis, field: &str) -> Result<usize, SceneError> {
    if a.index() < D {
        Ok(a.index())
    } else {
        Err(ctx.err(field, format!("axis {a:?} does not exist in {D}D")))
    }
}

/// Boundary group `gi` of the scene.
fn boundary<const D: usize>(
    ctx: &Ctx,
    gi: usize,
    b: &BoundarySpec,
) -> Result<BoundaryGroup, SceneError> {
    let f = format!("boundaries.{gi}");
    if b.name.trim().is_empty() {
        return Err(ctx.err(
            format!("{f}.name"),
            "must not be empty (it names the group in messages)",
        ));
    }
    if b.conditions.is_empty() {
        return Err(ctx.err(
            format!("{f}.conditions"),
            "is empty: give at least one condition (fixed, velocity, traction_free, symmetry, traction)",
        ));
    }
    let selection = selection(ctx, &format!("{f}.select"), &b.select)?;
    let mut conditions = Vec::new();
    for (ci, c) in b.conditions.iter().enumerate() {
        let cf = format!("{f}.conditions.{ci}");
        let normal = |n: &Option<Axis>, kind: &str| {
            n.map(|a| axis::<D>(ctx, a, &format!("{cf}.{kind}.normal")))
                .transpose()
        };
        conditions.push(match c {
            ConditionSpec::Fixed {} => Condition::Fixed,
            ConditionSpec::Velocity { component, value } => Condition::Velocity {
                component: axis::<D>(ctx, *component, &format!("{cf}.velocity.component"))?,
                function: time_function(ctx, &format!("{cf}.velocity.value"), value)?,
            },
            ConditionSpec::TractionFree { normal: n } => Condition::TractionFree {
                normal: normal(n, "traction_free")?,
            },
            ConditionSpec::Symmetry {
                normal: n,
                velocity,
            } => Condition::Symmetry {
                normal: normal(n, "symmetry")?,
                velocity: velocity
                    .as_ref()
                    .map(|v| time_function(ctx, &format!("{cf}.symmetry.velocity"), v))
                    .transpose()?,
            },
            ConditionSpec::Traction {
                component,
                value,
                profile,
            } => Condition::Traction {
                component: axis::<D>(ctx, *component, &format!("{cf}.traction.component"))?,
                function: time_function(ctx, &format!("{cf}.traction.value"), value)?,
                profile: *profile,
            },
        });
    }
    Ok(BoundaryGroup {
        name: b.name.clone(),
        selection,
        conditions,
    })
}

/// Load `li` of the scene.
fn load<const D: usize>(ctx: &Ctx, li: usize, l: &LoadSpec) -> Result<Load, SceneError> {
    let f = format!("loads.{li}");
    if l.name.trim().is_empty() {
        return Err(ctx.err(
            format!("{f}.name"),
            "must not be empty (it names the load in messages)",
        ));
    }
    let selection = selection(ctx, &format!("{f}.select"), &l.select)?;
    let component = axis::<D>(ctx, l.component, &format!("{f}.component"))?;
    if !l.total.is_finite() {
        return Err(ctx.err(format!("{f}.total"), "must be a finite force (N)"));
    }
    let function = match &l.value {
        None => TimeFunction::Constant(1.0),
        Some(v) => time_function(ctx, &format!("{f}.value"), v)?,
    };
    Ok(Load {
        name: l.name.clone(),
        selection,
        component,
        total: l.total,
        function,
    })
}

/// The probes, each named once and inside the body.
fn probes<T: Real, const D: usize>(
    ctx: &Ctx,
    specs: &[ProbeSpec],
    particles: &Particles<T, D>,
) -> Result<Vec<Probe<T, D>>, SceneError> {
    // the bounding box of the real particles (probes must lie in it)
    let (body_min, body_max): (Vec<f64>, Vec<f64>) = (0..D)
        .map(|d| {
            particles
                .real
                .positions
                .iter()
                .fold((f64::MAX, f64::MIN), |(a, b), x| {
                    (a.min(x[d].to_f64()), b.max(x[d].to_f64()))
                })
        })
        .unzip();
    let mut probes: Vec<Probe<T, D>> = Vec::new();
    for (pi, p) in specs.iter().enumerate() {
        let f = format!("probes.{pi}");
        if probes.iter().any(|q| q.name == p.name)
            || p.name.is_empty()
            || p.name == "t"
            || p.name.contains([',', '"'])
            || p.name.chars().any(char::is_control)
        {
            return Err(ctx.err(
                format!("{f}.name"),
                format!(
                    "{:?}: probe names must be unique, non-empty, not `t` (the time column), printable and free of commas and quotes",
                    p.name
                ),
            ));
        }
        let quantity =
            parse_quantity(&p.quantity, D).map_err(|m| ctx.err(format!("{f}.quantity"), m))?;
        let position = ctx.vector::<T, D>(&format!("{f}.position"), &p.position)?;
        for d in 0..D {
            if p.position[d] < body_min[d] - 1e-12 || p.position[d] > body_max[d] + 1e-12 {
                return Err(ctx.err(
                    format!("{f}.position"),
                    format!(
                        "{:?} lies outside the body {:?} .. {:?}",
                        p.position, body_min, body_max
                    ),
                ));
            }
        }
        probes.push(Probe {
            name: p.name.clone(),
            quantity,
            position,
        });
    }
    Ok(probes)
}

fn lattice<T: Real, const D: usize>(
    ctx: &Ctx<'_>,
    lat: &LatticeSpec,
    settings: &Settings<f64>,
) -> Result<Particles<T, D>, SceneError> {
    let min = ctx.vector::<T, D>("geometry.lattice.min", &lat.min)?;
    let max = ctx.vector::<T, D>("geometry.lattice.max", &lat.max)?;
    if lat.real_counts.len() != D {
        return Err(ctx.err(
            "geometry.lattice.real_counts",
            format!(
                "has {} entries; a {D}D scene needs {D}",
                lat.real_counts.len()
            ),
        ));
    }
    let counts: [usize; D] = std::array::from_fn(|d| lat.real_counts[d]);
    if let Some(c) = counts.iter().find(|c| **c < 2 || **c > 100_000_000) {
        return Err(ctx.err(
            "geometry.lattice.real_counts",
            format!("{c} is not allowed: each count must lie in 2..=100000000"),
        ));
    }
    for d in 0..D {
        if !(lat.max[d] > lat.min[d]) {
            return Err(ctx.err(
                "geometry.lattice.max",
                format!(
                    "entry {d} ({}) must be greater than min ({})",
                    lat.max[d], lat.min[d]
                ),
            ));
        }
        for (name, x) in [("min", lat.min[d]), ("max", lat.max[d])] {
            if !(x.abs() <= tsph_core::MAX_COORDINATE) {
                return Err(ctx.err(
                    format!("geometry.lattice.{name}"),
                    format!(
                        "entry {d} ({}) must lie within ±1e150 m (distances are squared, mirror images lie twice as far out)",
                        show(x)
                    ),
                ));
            }
        }
        let extent = lat.max[d] - lat.min[d];
        let spacing = extent / (counts[d] - 1) as f64;
        if !extent.is_finite() || !(spacing > f64::MIN_POSITIVE) {
            return Err(ctx.err(
                "geometry.lattice",
                format!(
                    "axis {d}: the extent max − min = {} m with {} particles gives a spacing of {} m; both must be finite numbers > 0",
                    show(extent),
                    counts[d],
                    show(spacing)
                ),
            ));
        }
    }
    let spacings: Vec<f64> = (0..D)
        .map(|d| (lat.max[d] - lat.min[d]) / (counts[d] - 1) as f64)
        .collect();
    check_memory(ctx, &counts, &spacings, settings)?;
    let mut particles = Particles::lattice(min, max, counts)
        .map_err(|e| ctx.err("geometry.lattice", e.to_string()))?;
    if let Some(j) = &lat.jitter {
        if !(0.0..=0.3).contains(&j.amplitude) {
            return Err(ctx.err(
                "geometry.lattice.jitter.amplitude",
                format!(
                    "{} is not allowed: must lie in [0, 0.3] (a fraction of the spacing)",
                    show(j.amplitude)
                ),
            ));
        }
        jitter(&mut particles, &spacings, j);
    }
    Ok(particles)
}

/// Moves every virtual particle and every real particle off the faces by
/// `amplitude Δx_d u` per axis, `u` uniform in [−1, 1) from a SplitMix64
/// stream of `seed` (Steele, Lea & Flood 2014), one draw per coordinate in
/// particle order, real set first. Written by hand rather than taken from
/// `rand`: the offsets must stay the same across crate versions and
/// machines, which a 10-line generator with a published constant set
/// guarantees, and nothing else here needs random numbers.
fn jitter<T: Real, const D: usize>(
    p: &mut Particles<T, D>,
    spacings: &[f64],
    spec: &crate::scene::JitterSpec,
) {
    let mut state = spec.seed;
    let mut draw = move || {
        state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        2.0 * ((z >> 11) as f64 / (1u64 << 53) as f64) - 1.0
    };
    let mut on_face = vec![false; p.real.len()];
    for f in &p.faces {
        for &i in &f.particles {
            on_face[i] = true;
        }
    }
    for (i, x) in p.real.positions.iter_mut().enumerate() {
        if !on_face[i] {
            for d in 0..D {
                x[d] += T::of(spec.amplitude * spacings[d] * draw());
            }
        }
    }
    for x in &mut p.virt.positions {
        for d in 0..D {
            x[d] += T::of(spec.amplitude * spacings[d] * draw());
        }
    }
}

/// Lattice nodes within a particle's support `κ h` on a lattice of
/// spacings `Δx_d` (m): the support's volume in lattice cells,
/// `ω_D Π_d (κ h_d / Δx_d)` for the round kernel (`ω` = 2, π, 4π/3) and
/// `Π_d (2 κ h_d / Δx_d)` for the tensor-product kernel's box, at least 1
/// and at most `particles` (all of them).
fn neighbours_per_particle(settings: &Settings<f64>, spacings: &[f64], particles: f64) -> f64 {
    let omega = match settings.kernel {
        tsph_core::tsph_kernels::KernelShape::TensorProduct => 2f64.powi(spacings.len() as i32),
        tsph_core::tsph_kernels::KernelShape::Radial => {
            [2.0, std::f64::consts::PI, 4.0 / 3.0 * std::f64::consts::PI]
                [spacings.len().clamp(1, 3) - 1]
        }
    };
    let reach: f64 = spacings
        .iter()
        .map(|&dx| {
            let ratio = settings
                .smoothing_length
                .map_or(settings.smoothing_ratio, |h| h / dx);
            (settings.support_factor * ratio).max(0.0)
        })
        .product();
    (omega * reach).clamp(1.0, particles.max(1.0))
}

/// An upper estimate of the memory a run needs per real particle (bytes)
/// with `neighbours` lattice nodes in its support: the state and the
/// workspace (1000 B, real and virtual together), and per node an index,
/// a weight and a gradient (`8 (D + 2)` B) in each direction (real →
/// virtual, virtual → real), three times over for the mirror images and
/// the operators' build. Measured on the shipped scenes (allocation peak
/// of parse to two steps, test `the_shipped_scenes_stay_within_their_estimate`):
/// the 3D column (tensor-product box) 21.6 MB against 30.5 MB estimated;
/// in 2D the estimate is 4.5 KB per real particle at h/Δx 1.2, against
/// 2.2–2.6 KB of resident memory measured.
fn bytes_per_particle(dim: usize, neighbours: f64) -> f64 {
    1000.0 + 6.0 * 8.0 * (dim as f64 + 2.0) * neighbours
}

/// The memory of a run on a lattice of `counts` nodes per axis (bytes).
fn lattice_bytes(counts: &[usize], spacings: &[f64], settings: &Settings<f64>) -> f64 {
    let real: f64 = counts.iter().map(|&c| c as f64).product();
    let neighbours = neighbours_per_particle(settings, spacings, 2.0 * real);
    real * bytes_per_particle(counts.len(), neighbours)
}

/// The memory this machine has available (bytes), from `/proc/meminfo`;
/// `None` where it cannot be read.
fn available_memory() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024.0)
}

/// The memory a scene's run is estimated to need (bytes), from its
/// lattice's particle count and the lattice nodes its support `κ h` holds
/// (`1000 + 48 (D + 2) × nodes` bytes per real particle): the figure run
/// and check refuse a lattice by. `None` for a point set (its size is the
/// file's).
pub fn memory_estimate(scene: &Scene) -> Option<f64> {
    match &scene.geometry {
        Geometry::Lattice(l) => {
            let spacings: Vec<f64> = (0..l.real_counts.len())
                .map(|d| {
                    let (a, b) = (l.min.get(d)?, l.max.get(d)?);
                    Some((b - a) / (l.real_counts[d].max(2) - 1) as f64)
                })
                .collect::<Option<_>>()?;
            Some(lattice_bytes(
                &l.real_counts,
                &spacings,
                &scene.discretisation,
            ))
        }
        Geometry::Points(_) => None,
    }
}

/// Bytes as GB with three significant digits (`24.8`, `3.6e10`).
fn gigabytes(bytes: f64) -> String {
    let gb = bytes / 1e9;
    if gb < 1e4 {
        format!("{gb:.1}")
    } else {
        format!("{gb:.2e}")
    }
}

/// Refuses a lattice whose estimated memory exceeds what the machine has
/// available (or 2⁴⁸ bytes where that cannot be read), before anything is
/// allocated.
fn check_memory(
    ctx: &Ctx,
    counts: &[usize],
    spacings: &[f64],
    settings: &Settings<f64>,
) -> Result<(), SceneError> {
    let real: f64 = counts.iter().map(|&c| c as f64).product();
    let need = lattice_bytes(counts, spacings, settings);
    let have = available_memory().unwrap_or(2f64.powi(48));
    if !(need <= have) {
        let neighbours = neighbours_per_particle(settings, spacings, 2.0 * real);
        return Err(ctx.err(
            "geometry.lattice.real_counts",
            format!(
                "{counts:?} is {} real particles with about {} neighbours each (discretisation.smoothing_ratio, smoothing_length and support_factor set the support), which need about {} GB; this machine has {:.1} GB available",
                show(real),
                show(neighbours.round()),
                gigabytes(need),
                have / 1e9
            ),
        ));
    }
    Ok(())
}

/// One line of a point-set CSV file.
#[derive(serde::Deserialize)]
struct PointRow {
    set: String,
    x: f64,
    #[serde(default)]
    y: Option<f64>,
    #[serde(default)]
    z: Option<f64>,
    volume: f64,
    #[serde(default)]
    face: Option<String>,
    #[serde(default)]
    measure: Option<String>,
}

fn points<T: Real, const D: usize>(
    ctx: &Ctx<'_>,
    spec: &PointsSpec,
) -> Result<Particles<T, D>, SceneError> {
    let field = "geometry.points.file";
    let path = ctx
        .file
        .parent()
        .unwrap_or_else(|| Path::new("."))
        .join(&spec.file);
    let shown = path.display().to_string();
    let mut reader = csv::ReaderBuilder::new()
        .comment(Some(b'#'))
        .trim(csv::Trim::All)
        .from_path(&path)
        .map_err(|e| ctx.err(field, format!("{shown}: {e}")))?;
    let mut real = ParticleSet {
        positions: Vec::new(),
        volumes: Vec::new(),
    };
    let mut virt = real.clone();
    let mut faces: Vec<(String, Vec<usize>, Vec<T>)> = Vec::new();
    for (k, row) in reader.deserialize::<PointRow>().enumerate() {
        let row = row.map_err(|e| ctx.err(field, format!("{shown}: {e}")))?;
        let line = k + 2;
        let coords = [Some(row.x), row.y, row.z];
        let mut x = SVector::<T, D>::zeros();
        for d in 0..D {
            x[d] = T::of(coords[d].ok_or_else(|| {
                ctx.err(
                    field,
                    format!(
                        "{shown} line {line}: a {D}D scene needs the column `{}`",
                        ["x", "y", "z"][d]
                    ),
                )
            })?);
        }
        let set = match row.set.as_str() {
            "real" => &mut real,
            "virtual" => &mut virt,
            other => {
                return Err(ctx.err(
                    field,
                    format!("{shown} line {line}: set `{other}` is not allowed (real or virtual)"),
                ));
            }
        };
        set.positions.push(x);
        set.volumes.push(T::of(row.volume));
        if let Some(face) = row.face.filter(|f| !f.is_empty()) {
            if row.set != "real" {
                return Err(ctx.err(
                    field,
                    format!("{shown} line {line}: only real particles can lie on a face"),
                ));
            }
            let needs = || {
                ctx.err(
                    field,
                    format!(
                        "{shown} line {line}: `face` needs `measure` (m^(D-1)), one value per face, separated by `;` like the faces"
                    ),
                )
            };
            let ms = row.measure.filter(|m| !m.is_empty()).ok_or_else(needs)?;
            let names: Vec<&str> = face.split(';').map(str::trim).collect();
            let values: Vec<&str> = ms.split(';').map(str::trim).collect();
            if names.len() != values.len() {
                return Err(needs());
            }
            let i = real.positions.len() - 1;
            for (name, value) in names.into_iter().zip(values) {
                let m: f64 = value.parse().map_err(|_| {
                    ctx.err(
                        field,
                        format!("{shown} line {line}: measure `{value}` is not a number"),
                    )
                })?;
                match faces.iter_mut().find(|f| f.0 == name) {
                    Some(f) => {
                        f.1.push(i);
                        f.2.push(T::of(m));
                    }
                    None => faces.push((name.to_string(), vec![i], vec![T::of(m)])),
                }
            }
        }
    }
    Particles::from_points(real, virt, faces).map_err(|e| ctx.err(field, format!("{shown}: {e}")))
}
