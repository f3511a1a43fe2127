//! Scene files: the JSON description of a run.
//!
//! Every field is documented in `docs/scene-reference.md` with its unit and
//! default. Unknown fields are rejected. Errors name the file, the field (as
//! a dotted path) and what is allowed.

use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use tsph_core::{Profile, Settings};

/// A scene: geometry, material, discretisation, time, boundaries, probes.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// Name of the scene (written to the summary and the VTK titles).
    pub name: String,
    /// Free text.
    #[serde(default)]
    pub description: String,
    /// Spatial dimension: 1, 2 or 3.
    pub dimension: usize,
    /// The particle layout.
    pub geometry: Geometry,
    /// The material.
    pub material: MaterialSpec,
    /// `uniaxial_stress` (1D), `plane_strain` or `plane_stress` (2D),
    /// `three_d` (3D). Default: the first of the dimension's list.
    #[serde(default)]
    pub stress_state: Option<StressStateSpec>,
    /// Numerical parameters: the core's [`Settings`], every field
    /// defaulted (ranges and couplings: [`Settings::validate`]).
    #[serde(default)]
    pub discretisation: Settings<f64>,
    /// Duration and output cadence.
    pub time: TimeSpec,
    /// Boundary groups.
    #[serde(default)]
    pub boundaries: Vec<BoundarySpec>,
    /// Loads (body forces on particle groups).
    #[serde(default)]
    pub loads: Vec<LoadSpec>,
    /// Probes.
    #[serde(default)]
    pub probes: Vec<ProbeSpec>,
}

/// A load: a force in one direction spread over a particle group in
/// proportion to the particle volumes, integrating exactly to
/// `total · value(t)`.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct LoadSpec {
    /// Name used in messages.
    pub name: String,
    /// Which real particles (as for boundaries).
    pub select: SelectSpec,
    /// Direction: `x`, `y` or `z`.
    pub component: Axis,
    /// Total force (N per unit thickness in 2D, per unit section in 1D, N in 3D).
    pub total: f64,
    /// Multiplier as a function of time. Default: constant 1 (a suddenly
    /// applied load).
    #[serde(default)]
    pub value: Option<TimeFunctionSpec>,
}

/// The particle layout.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, rename_all = "snake_case")]
pub enum Geometry {
    /// A structured lattice on a box (real particles on the nodes, virtual
    /// particles at the cell centres).
    Lattice(LatticeSpec),
    /// Both particle sets (and the boundary faces) read from a CSV file.
    Points(PointsSpec),
}

/// Particles from a CSV file: a header line naming the columns, then one
/// particle per line. Columns: `set` (`real` or `virtual`), `x` (and `y`,
/// `z` as the dimension needs, m), `volume` (mᴰ, > 0); optional `face` (a
/// side name such as `x_min`: the real particle lies on that face; several
/// separated by `;` for a corner) and `measure` (its share of each face's
/// area, m^(D−1), separated by `;` like the faces; required with `face`).
/// Lines starting with `#` are comments.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PointsSpec {
    /// The CSV file, relative to the scene file's folder.
    pub file: String,
}

/// A box lattice.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct LatticeSpec {
    /// Lower corner (m), one entry per dimension.
    pub min: Vec<f64>,
    /// Upper corner (m), one entry per dimension.
    pub max: Vec<f64>,
    /// Real particles per axis (ends included, ≥ 2).
    pub real_counts: Vec<usize>,
    /// Irregular particles: every virtual particle and every real particle
    /// off the box's faces moved by a seeded pseudo-random offset (default
    /// none: the regular lattice). Volumes, faces, `Δx` and so `Δt` stay
    /// those of the lattice.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub jitter: Option<JitterSpec>,
}

/// A seeded perturbation of a lattice.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct JitterSpec {
    /// The largest offset along each axis as a fraction of that axis's
    /// spacing, in [0, 0.3]: each coordinate moves by `amplitude Δx_d u`,
    /// `u` uniform in [−1, 1) (so neighbours may come as close as
    /// `(1 − 2 amplitude) Δx_d`).
    pub amplitude: f64,
    /// The seed of the offsets (default 1): the same seed gives the same
    /// particles on every machine.
    #[serde(default = "default_seed")]
    pub seed: u64,
}

fn default_seed() -> u64 {
    1
}

/// Stress state names.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum StressStateSpec {
    /// 1D bar.
    UniaxialStress,
    /// 2D, ε_zz = 0.
    PlaneStrain,
    /// 2D, σ_zz = 0.
    PlaneStress,
    /// 3D.
    ThreeD,
}

/// The material.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct MaterialSpec {
    /// Density ρ (kg/m³, > 0).
    pub density: f64,
    /// Elastic constants: exactly one pair of (`youngs_modulus`,
    /// `poisson_ratio`), (`lame_lambda`, `shear_modulus`) or (`bulk_modulus`,
    /// `shear_modulus`).
    pub elastic: ElasticSpec,
    /// Perzyna viscoplasticity with a Von Mises yield function; absent =
    /// elastic.
    #[serde(default)]
    pub viscoplastic: Option<PerzynaSpec>,
}

/// Elastic constants (Pa, and dimensionless ν).
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ElasticSpec {
    /// E (Pa, > 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub youngs_modulus: Option<f64>,
    /// ν (in (−1, 0.5)). Default 0 when only E is given.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub poisson_ratio: Option<f64>,
    /// λ (Pa).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lame_lambda: Option<f64>,
    /// G (Pa, > 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shear_modulus: Option<f64>,
    /// K (Pa, > 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bulk_modulus: Option<f64>,
}

/// Perzyna parameters (paper eq. 3).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PerzynaSpec {
    /// Initial yield stress σY (Pa, > 0).
    pub yield_stress: f64,
    /// Hardening (> 0) or softening (< 0) modulus H (Pa). Default 0.
    #[serde(default)]
    pub hardening_modulus: f64,
    /// Fluidity γ (1/s, ≥ 0).
    pub fluidity: f64,
    /// Exponent N (≥ 0; 0 = step).
    pub exponent: f64,
    /// Floor of the current yield stress as a fraction of σY (in (0, 1]).
    /// Default 0.1.
    #[serde(default = "default_floor")]
    pub yield_floor_ratio: f64,
}

fn default_floor() -> f64 {
    0.1
}

/// Duration and output cadence.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct TimeSpec {
    /// End time (s, > 0). The run takes the fewest steps of Δt that reach it.
    pub end: f64,
    /// Number of output intervals: a VTK frame is written at t = 0 and every
    /// `end / frames` (≥ 1). Default 50.
    #[serde(default = "default_frames")]
    pub frames: usize,
    /// Probes and energies are recorded every this many steps (≥ 1).
    /// Default 1.
    #[serde(default = "one")]
    pub probe_every: usize,
    /// Stop before `end` once the body is at rest (for quasi-static results
    /// with `mass_damping`). Default: run to `end`.
    #[serde(default)]
    pub stop_at_rest: Option<RestSpec>,
    /// The most steps a run may take (≥ 1). A scene whose `end / Δt` needs
    /// more is refused before it starts, so that a mistyped time or
    /// modulus cannot run for ever. Default 100000000.
    #[serde(default = "default_max_steps")]
    pub max_steps: u64,
}

fn default_max_steps() -> u64 {
    100_000_000
}

/// The rest criterion: after `after` (s), stop when the kinetic energy is
/// below `kinetic_ratio` times the energy supplied.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RestSpec {
    /// Kinetic energy / (initial + |external work|), in (0, 1).
    pub kinetic_ratio: f64,
    /// Earliest time to stop (s, ≥ 0).
    #[serde(default)]
    pub after: f64,
}

fn default_frames() -> usize {
    50
}
fn one() -> usize {
    1
}

/// A boundary group.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct BoundarySpec {
    /// Name used in messages.
    pub name: String,
    /// Which real particles.
    pub select: SelectSpec,
    /// What is imposed on them.
    pub conditions: Vec<ConditionSpec>,
}

/// A selection: exactly one of its fields.
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SelectSpec {
    /// A side of the lattice: `x_min`, `x_max`, `y_min`, `y_max`, `z_min`,
    /// `z_max`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub side: Option<String>,
    /// A closed box `{ "min": [..], "max": [..] }` (m).
    #[serde(default, rename = "box", skip_serializing_if = "Option::is_none")]
    pub region: Option<BoxSpec>,
    /// Real particle indices.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub indices: Option<Vec<usize>>,
}

/// A closed box (m).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct BoxSpec {
    /// Lower corner.
    pub min: Vec<f64>,
    /// Upper corner.
    pub max: Vec<f64>,
}

/// Axis names.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Axis {
    /// x.
    X,
    /// y.
    Y,
    /// z.
    Z,
}

impl Axis {
    /// 0, 1, 2.
    pub fn index(self) -> usize {
        self as usize
    }
}

/// A boundary condition.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, rename_all = "snake_case")]
pub enum ConditionSpec {
    /// v = 0.
    Fixed {},
    /// One velocity component prescribed (m/s).
    Velocity {
        /// `x`, `y` or `z`.
        component: Axis,
        /// The value as a function of time.
        value: TimeFunctionSpec,
    },
    /// σ_nn = σ_nt = 0.
    TractionFree {
        /// Normal axis; default: from the side.
        #[serde(default)]
        normal: Option<Axis>,
    },
    /// v_n = 0 (or `velocity`), σ_nt = 0.
    Symmetry {
        /// Normal axis; default: from the side.
        #[serde(default)]
        normal: Option<Axis>,
        /// The plane's normal velocity as a function of time (m/s, along
        /// +axis); default 0. A moving symmetry plane is a frictionless
        /// wall driven along its normal.
        #[serde(default)]
        velocity: Option<TimeFunctionSpec>,
    },
    /// A prescribed traction component on a side, `(σ·n)_component =
    /// value(t)` (Pa, n the outward normal); the other traction components
    /// of the side are zero unless prescribed too.
    Traction {
        /// `x`, `y` or `z`.
        component: Axis,
        /// The mean over the side as a function of time (Pa); the force
        /// on the side is this times its area.
        value: TimeFunctionSpec,
        /// `uniform` (default) or `parabolic` (zero at the edges of the
        /// side, like the end shear of a beam).
        #[serde(default)]
        profile: Profile,
    },
}

/// A function of time.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, rename_all = "snake_case")]
pub enum TimeFunctionSpec {
    /// A constant.
    Constant(f64),
    /// `value` on `[start, end]`, 0 elsewhere.
    Step {
        /// Value.
        value: f64,
        /// Start (s). Default 0.
        #[serde(default)]
        start: f64,
        /// End (s, inclusive). Default: never.
        #[serde(default)]
        end: Option<f64>,
    },
    /// Linear rise to `value` over `rise`, 0 after `end`.
    Ramp {
        /// Final value.
        value: f64,
        /// Rise time (s, > 0).
        rise: f64,
        /// End (s). Default: never.
        #[serde(default)]
        end: Option<f64>,
    },
    /// Piecewise-linear `[[t, value], ...]`.
    Table(Vec<[f64; 2]>),
}

/// A probe.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ProbeSpec {
    /// Column name in `probes.csv`.
    pub name: String,
    /// `velocity_x|y|z`, `displacement_x|y|z`, `stress_xx|yy|zz|yz|xz|xy`,
    /// `von_mises_stress`, `eq_vp_strain`.
    pub quantity: String,
    /// Reference position (m), one entry per dimension.
    pub position: Vec<f64>,
}

/// A scene error: the file, the field and what is wrong.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    /// The file could not be read.
    #[error("{file}: cannot read the scene file")]
    Read {
        /// The file.
        file: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The JSON is malformed or does not match the schema.
    #[error("{file}: {}{message}", if field.is_empty() || field == "." { String::new() } else { format!("field `{field}`: ") })]
    Parse {
        /// The file.
        file: PathBuf,
        /// Dotted path of the field.
        field: String,
        /// What is wrong (with line and column).
        message: String,
    },
    /// A value out of range or inconsistent.
    #[error("{file}: field `{field}`: {message}")]
    Invalid {
        /// The file.
        file: PathBuf,
        /// Dotted path of the field.
        field: String,
        /// What is wrong and what is allowed.
        message: String,
    },
    /// A `--set` override that does not apply.
    #[error("override `{0}`: {1}")]
    Override(String, String),
}

/// Reads and parses a scene file, applying `overrides` (`path=value`, see
/// [`apply_override`]) before the schema is checked.
pub fn load(path: &Path, overrides: &[String]) -> Result<Scene, SceneError> {
    let text = std::fs::read_to_string(path).map_err(|source| SceneError::Read {
        file: path.to_path_buf(),
        source,
    })?;
    parse(&text, path, overrides)
}

/// Parses scene text; `path` is used in messages only.
pub fn parse(text: &str, path: &Path, overrides: &[String]) -> Result<Scene, SceneError> {
    let perr = |field: String, message: String| SceneError::Parse {
        file: path.to_path_buf(),
        field,
        message,
    };
    let mut value = parse_json(text).map_err(|(field, message)| perr(field, message))?;
    if !value.is_object() {
        let kind = match value {
            serde_json::Value::Array(_) => "an array",
            serde_json::Value::String(_) => "a string",
            serde_json::Value::Number(_) => "a number",
            serde_json::Value::Bool(_) => "a boolean",
            _ => "null",
        };
        return Err(perr(
            String::new(),
            format!(
                "a scene is a JSON object ({{ \"name\": …, \"dimension\": …, … }}); this file holds {kind}"
            ),
        ));
    }
    for o in overrides {
        apply_override(&mut value, o)?;
    }
    let scene: Scene = serde_path_to_error::deserialize(&value).map_err(|e| {
        let field = dotted(e.path());
        perr(field, e.into_inner().to_string())
    })?;
    Ok(scene)
}

/// Parses JSON text; an error gives the dotted path of the field being
/// read where the text went wrong (as far as it was read), and a message
/// with the line and column that says what JSON allows where the usual
/// mistakes are made (`NaN` and `Infinity` are not JSON, a number must fit
/// a double).
fn parse_json(text: &str) -> Result<serde_json::Value, (String, String)> {
    let mut de = serde_json::Deserializer::from_str(text);
    let value: serde_json::Value = serde_path_to_error::deserialize(&mut de).map_err(|e| {
        let field = dotted(e.path());
        let inner = e.into_inner();
        (field, json_message(text, &inner))
    })?;
    de.end()
        .map_err(|e| (String::new(), json_message(text, &e)))?;
    Ok(value)
}

/// A field path as `--set` takes it: keys and array indices joined by
/// dots (`geometry.lattice.real_counts.1`); a segment serde could not name
/// (a key not yet read) is left out.
fn dotted(path: &serde_path_to_error::Path) -> String {
    use serde_path_to_error::Segment;
    let parts: Vec<String> = path
        .iter()
        .filter_map(|s| match s {
            Segment::Seq { index } => Some(index.to_string()),
            Segment::Map { key } => Some(key.clone()),
            Segment::Enum { variant } => Some(variant.clone()),
            Segment::Unknown => None,
        })
        .collect();
    parts.join(".")
}

/// What a JSON syntax error means, with its line and column.
fn json_message(text: &str, e: &serde_json::Error) -> String {
    let at = format!("line {} column {}", e.line(), e.column());
    let rest = text
        .lines()
        .nth(e.line().saturating_sub(1))
        .and_then(|l| l.get(e.column().saturating_sub(1)..))
        .unwrap_or("")
        .trim_start();
    let word = |w: &str| rest.starts_with(w) || rest.starts_with(&format!("-{w}"));
    let inner = e.to_string();
    if word("NaN") || word("Infinity") || word("inf") {
        format!(
            "invalid JSON at {at}: `NaN` and `Infinity` are not JSON numbers; every number must be finite"
        )
    } else if inner.starts_with("number out of range") {
        format!("invalid JSON at {at}: a number out of the range of a double (|x| ≤ 1.8e308)")
    } else {
        format!("invalid JSON: {inner}")
    }
}

/// Applies one override `a.b.c=value` to a JSON document: `value` is parsed as
/// JSON (`1e8`, `[100]`, `"x"`, `{...}`), or taken as a string when it is not
/// valid JSON. Numeric segments index arrays (`boundaries.0.name=top`). A
/// missing object key is created, so optional fields can be set.
pub fn apply_override(doc: &mut serde_json::Value, spec: &str) -> Result<(), SceneError> {
    let bad = |m: &str| SceneError::Override(spec.to_string(), m.to_string());
    let (path, raw) = spec
        .split_once('=')
        .ok_or_else(|| bad("expected PATH=VALUE"))?;
    let value: serde_json::Value = match serde_json::from_str(raw) {
        Ok(v) => v,
        // a number too large for a double is an error, not a string
        Err(_) if raw.trim().parse::<f64>().is_ok_and(|x| !x.is_finite()) => {
            return Err(bad(&format!(
                "`{}` is a number out of the range of a double (|x| ≤ 1.8e308)",
                raw.trim()
            )));
        }
        Err(_) => serde_json::Value::String(raw.to_string()),
    };
    let mut cur = doc;
    let segs: Vec<&str> = path.split('.').collect();
    if segs.iter().any(|s| s.is_empty()) {
        return Err(bad("empty path segment"));
    }
    for (k, seg) in segs.iter().enumerate() {
        let last = k + 1 == segs.len();
        cur = match cur {
            serde_json::Value::Object(map) => {
                if last {
                    map.insert(seg.to_string(), value);
                    return Ok(());
                }
                map.entry(seg.to_string())
                    .or_insert_with(|| serde_json::Value::Object(Default::default()))
            }
            serde_json::Value::Array(arr) => {
                let i: usize = seg
                    .parse()
                    .map_err(|_| bad(&format!("`{seg}` is not an array index")))?;
                let len = arr.len();
                let slot = arr
                    .get_mut(i)
                    .ok_or_else(|| bad(&format!("index {i} out of range (length {len})")))?;
                if last {
                    *slot = value;
                    return Ok(());
                }
                slot
            }
            _ => {
                return Err(bad(&format!(
                    "`{seg}` is inside a value that is neither an object nor an array"
                )));
            }
        };
    }
    Err(bad("empty path"))
}
