//! Parameter studies: the speed–accuracy trade measured.
//!
//! A study file (JSON, `studies/*.json`) names a base scene, the fields to
//! sweep (dotted paths as `tsph run --set` takes them; the product of every
//! axis), the reference the error is measured against and, for the bar,
//! the baselines to run on the same resolution axis. [`run`] runs every
//! case in memory, one after the other (each case uses every thread; the
//! results do not depend on their number), and writes into the output
//! folder `study.json` (every row and the resolved scene of each case),
//! `study.csv` (the same rows, flat), `report.md` (the table, the Pareto
//! front of error against wall time, the cheapest measured settings per
//! error level) and `pareto.png` / `pareto.svg`.
//!
//! The runner lives here, not in `tsph-cli`, because the references do
//! (eq. 25 and the method of characteristics, Timoshenko): the layers keep
//! pointing down (ARCHITECTURE.md, "Layers").
//!
//! ```json
//! {
//!   "name": "bar",
//!   "scene": "../scenes/bar-1d.json",
//!   "reference": "bar",
//!   "sweep": [
//!     { "path": "geometry.lattice.real_counts", "values": [[50], [100], [200]] },
//!     { "path": "discretisation.courant", "range": { "from": 0.2, "to": 1.0, "steps": 5 } }
//!   ],
//!   "baselines": ["fem_newmark", "fem_taylor_galerkin", "classical_sph"]
//! }
//! ```

use crate::bar::BarRun;
use crate::baselines::{BarProblem, Method};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use tsph_core::{Probes, Solver};

/// The error levels of the "cheapest settings" table by default.
pub const DEFAULT_TARGETS: [f64; 5] = [0.2, 0.1, 0.05, 0.02, 0.01];

/// The most cases a study may have (the product of its axes): a study of
/// more is refused before anything runs.
pub const MAX_CASES: usize = 10_000;

/// A study file.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct StudyFile {
    /// Name, for the report.
    pub name: String,
    /// What the study asks (free text, for the report).
    #[serde(default)]
    pub description: String,
    /// The base scene, relative to the study file's folder.
    pub scene: PathBuf,
    /// What each case's error is measured against.
    pub reference: Reference,
    /// The axes swept; the cases are their product, the first axis
    /// slowest. Empty: one case, the scene itself.
    #[serde(default)]
    pub sweep: Vec<Axis>,
    /// The axes `--quick` runs instead (what CI runs: a few cheap cases);
    /// without it, `--quick` keeps the first two values of each axis of
    /// `sweep`. Its paths must be `sweep`'s, in the same order.
    #[serde(default)]
    pub quick: Option<Vec<Axis>>,
    /// Bar studies only: the baselines run at every value of the
    /// resolution axis (`geometry.lattice.real_counts`, or the scene's own
    /// resolution), each scored like the Taylor-SPH cases.
    #[serde(default)]
    pub baselines: Vec<Baseline>,
    /// `finest` studies: the probes scored (default: every probe of the
    /// scene). Leave out a probe at a singular point (the shear band's
    /// corner), whose value grows without bound under refinement.
    #[serde(default)]
    pub probes: Option<Vec<String>>,
    /// The error levels of the "cheapest settings" table (default 20 %,
    /// 10 %, 5 %, 2 %, 1 %).
    #[serde(default)]
    pub targets: Option<Vec<f64>>,
}

/// The reference of a study.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Reference {
    /// A 1D bar scene (probe `stress_at_L`): the error is the bar's `e`,
    /// the mean over `t0 < t < tr` of `| |σ(L,t)| − σ_exact |` over
    /// `2ρcv0`, against eq. 25 where it holds, d'Alembert for an elastic
    /// bar, else the method-of-characteristics solution
    /// ([`crate::bar::BarRun::error`]).
    Bar,
    /// A confined column (probe `stress_at_base`, an elastic plane-strain
    /// or 3D scene): the bar's `e` of the base stress against d'Alembert
    /// with the constrained modulus ([`crate::analytic::Bar::column`]).
    Column,
    /// The cantilever (probe `tip_deflection`, run to rest): the error is
    /// `|δ − δ_T| / |δ_T|` against Timoshenko
    /// ([`crate::cantilever::timoshenko_deflection`]).
    Timoshenko,
    /// Any scene: the error of each probe is the RMS, over the steps, of
    /// its difference from the same probe of the study's finest case (the
    /// most real particles; the first such case), interpolated in time,
    /// over that probe's largest magnitude; a case's error is the largest
    /// over its probes. The finest case's own error is 0 and is reported
    /// as the reference, not as a result.
    Finest,
}

impl Reference {
    fn describe(self) -> &'static str {
        match self {
            Reference::Bar => {
                "the bar's e: mean over t0 < t < tr of | |σ(L,t)| − σ_exact(t) | / 2ρcv0, σ_exact from eq. 25 where it holds, d'Alembert for an elastic bar, else the method-of-characteristics solution (tsph_validation::bar)"
            }
            Reference::Column => {
                "the bar's e of the column's base stress: mean over t0 < t < tr of | |σ_yy(base,t)| − 2ρc_p v0 | / 2ρc_p v0, d'Alembert with the constrained modulus M = E(1−ν)/((1+ν)(1−2ν)), c_p = sqrt(M/ρ) (tsph_validation::analytic::Bar::column)"
            }
            Reference::Timoshenko => {
                "|δ − δ_T| / |δ_T|, the tip deflection at rest against Timoshenko's −0.050012 m"
            }
            Reference::Finest => {
                "the RMS over time of each probe's difference from the finest case of the study (the most real particles), over that probe's largest magnitude; the largest over the probes"
            }
        }
    }
}

/// A baseline method of a bar study.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Baseline {
    /// FEM, linear elements, Newmark average acceleration.
    FemNewmark,
    /// FEM, linear elements, two-step Taylor–Galerkin.
    FemTaylorGalerkin,
    /// SPH on one particle set with leapfrog.
    ClassicalSph,
}

impl Baseline {
    fn method(self) -> Method {
        match self {
            Baseline::FemNewmark => Method::FemNewmark,
            Baseline::FemTaylorGalerkin => Method::FemTaylorGalerkin,
            Baseline::ClassicalSph => Method::ClassicalSph,
        }
    }
}

/// One swept field.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Axis {
    /// The dotted path, as `tsph run --set PATH=VALUE` takes it.
    pub path: String,
    /// The values (any JSON: numbers, strings, arrays).
    #[serde(default)]
    pub values: Option<Vec<serde_json::Value>>,
    /// Or a numeric range.
    #[serde(default)]
    pub range: Option<Range>,
}

/// `steps` numbers from `from` to `to` (both included), evenly spaced, or
/// geometrically when `log` is true.
#[derive(Clone, Copy, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Range {
    /// First value.
    pub from: f64,
    /// Last value.
    pub to: f64,
    /// Number of values, 1 to [`MAX_CASES`].
    pub steps: usize,
    /// Geometric spacing (both ends > 0).
    #[serde(default)]
    pub log: bool,
}

/// A refused study file: the file, the field and what is allowed.
#[derive(Debug, thiserror::Error)]
#[error("{file}: {field}: {message}")]
pub struct StudyError {
    /// The study file.
    pub file: PathBuf,
    /// The dotted field.
    pub field: String,
    /// What is wrong and what is allowed.
    pub message: String,
}

impl Axis {
    /// The values of the axis.
    fn values(&self, file: &Path, k: usize) -> Result<Vec<serde_json::Value>, StudyError> {
        let err = |field: &str, message: String| StudyError {
            file: file.to_path_buf(),
            field: format!("sweep.{k}{field}"),
            message,
        };
        match (&self.values, &self.range) {
            (Some(v), None) if !v.is_empty() => Ok(v.clone()),
            (Some(_), None) => Err(err(
                ".values",
                "an empty list: give at least one value".into(),
            )),
            (None, Some(r)) => {
                if !(r.from.is_finite() && r.to.is_finite()) {
                    return Err(err(".range", "from and to must be finite numbers".into()));
                }
                if r.steps == 0 || r.steps > MAX_CASES {
                    return Err(err(".range.steps", format!("must be 1 to {MAX_CASES}")));
                }
                if r.log && !(r.from > 0.0 && r.to > 0.0) {
                    return Err(err(
                        ".range",
                        "a log range needs from > 0 and to > 0".into(),
                    ));
                }
                Ok((0..r.steps)
                    .map(|i| {
                        let s = if r.steps == 1 {
                            0.0
                        } else {
                            i as f64 / (r.steps - 1) as f64
                        };
                        let v = if r.log {
                            (r.from.ln() + s * (r.to.ln() - r.from.ln())).exp()
                        } else {
                            r.from + s * (r.to - r.from)
                        };
                        // 12 significant digits: 0.30000000000000004 is 0.3
                        let v: f64 = format!("{v:.12e}").parse().unwrap_or(v);
                        serde_json::json!(v)
                    })
                    .collect())
            }
            _ => Err(err(
                "",
                "give either `values` (a list) or `range` ({from, to, steps})".into(),
            )),
        }
    }
}

/// One case: the values of each axis, as `--set` overrides.
#[derive(Clone, Debug)]
pub struct Case {
    /// `PATH=VALUE` per axis.
    pub overrides: Vec<String>,
    /// The values, per axis.
    pub values: Vec<serde_json::Value>,
}

/// Reads a study file.
pub fn read(file: &Path) -> Result<StudyFile, StudyError> {
    let err = |field: &str, message: String| StudyError {
        file: file.to_path_buf(),
        field: field.into(),
        message,
    };
    let text = std::fs::read_to_string(file).map_err(|e| err("(file)", e.to_string()))?;
    let s: StudyFile = serde_json::from_str(&text).map_err(|e| err("(file)", e.to_string()))?;
    if let Some(t) = &s.targets
        && (t.is_empty() || t.iter().any(|x| !(x.is_finite() && *x > 0.0)))
    {
        return Err(err(
            "targets",
            "a list of positive error levels, e.g. [0.1, 0.01]".into(),
        ));
    }
    if let Some(q) = &s.quick {
        let paths = |a: &[Axis]| a.iter().map(|x| x.path.clone()).collect::<Vec<_>>();
        if paths(q) != paths(&s.sweep) {
            return Err(err(
                "quick",
                format!(
                    "its paths must be the sweep's, in order: {:?}",
                    paths(&s.sweep)
                ),
            ));
        }
    }
    if s.probes.is_some() && s.reference != Reference::Finest {
        return Err(err(
            "probes",
            "the probes scored are for finest studies (reference = \"finest\")".into(),
        ));
    }
    if !s.baselines.is_empty() && s.reference != Reference::Bar {
        return Err(err(
            "baselines",
            "baselines are for bar studies (reference = \"bar\")".into(),
        ));
    }
    Ok(s)
}

/// The cases of a study: the product of its axes, the first slowest;
/// `quick` keeps the first two values of each axis (what CI runs).
pub fn cases(study: &StudyFile, file: &Path, quick: bool) -> Result<Vec<Case>, StudyError> {
    let mut out = vec![Case {
        overrides: vec![],
        values: vec![],
    }];
    let (axes, field) = match (&study.quick, quick) {
        (Some(q), true) => (q, "quick"),
        _ => (&study.sweep, "sweep"),
    };
    for (k, axis) in axes.iter().enumerate() {
        let mut values = axis.values(file, k).map_err(|mut e| {
            e.field = e.field.replacen("sweep", field, 1);
            e
        })?;
        if quick && study.quick.is_none() {
            values.truncate(2);
        }
        let n = out.len().saturating_mul(values.len());
        if n > MAX_CASES {
            return Err(StudyError {
                file: file.to_path_buf(),
                field: "sweep".into(),
                message: format!("the product of the axes has more than {MAX_CASES} cases"),
            });
        }
        let mut next = Vec::with_capacity(n);
        for c in &out {
            for v in &values {
                let mut c = c.clone();
                c.overrides.push(format!("{}={}", axis.path, v));
                c.values.push(v.clone());
                next.push(c);
            }
        }
        out = next;
    }
    Ok(out)
}

/// One row of a study: a Taylor-SPH case or a baseline.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Row {
    /// `tsph` or the baseline's label.
    pub method: String,
    /// The swept values (`null` where a baseline does not take the axis).
    pub values: Vec<serde_json::Value>,
    /// The error against the reference (NaN-free: `None` when not
    /// measured: the case failed, or it is the finest case of a `finest`
    /// study).
    pub error: Option<f64>,
    /// The energy account's residual over the work done at the end
    /// (`None` for the baselines, which keep no account).
    pub energy_residual: Option<f64>,
    /// `completed`, `at_rest` (a scene with `time.stop_at_rest`),
    /// `suspect: ` (ended, but the energy account fails as `tsph run`
    /// judges it: such a case is not scored), `unstable: ` and the
    /// diagnosis (its step, time and particle), or
    /// `error: ` and the scene's or the set-up's message; `(the reference)`
    /// is appended to the finest case of a `finest` study.
    pub status: String,
    /// Time steps run.
    pub steps: u64,
    /// Real particles (nodes for the FEM baselines).
    pub real_particles: usize,
    /// `steps × real_particles`.
    pub particle_steps: f64,
    /// Wall time of the case (s), set-up included; this machine.
    pub wall_time_s: f64,
    /// `particle_steps / wall_time_s`.
    pub particle_steps_per_s: f64,
    /// 2D runs that yielded: the inclination of the band of the largest
    /// ε̄vp from the x axis (degrees; `tsph_io::run::localisation`).
    #[serde(default)]
    pub band_inclination_deg: Option<f64>,
    /// 2D runs that yielded: p99/median of ε̄vp, how sharp the band is.
    #[serde(default)]
    pub band_p99_over_median: Option<f64>,
    /// The resident memory's peak during the case (MB; Linux `VmHWM`, reset
    /// before each case), `None` where it cannot be read.
    pub peak_resident_mb: Option<f64>,
    /// On the Pareto front of error against wall time (no measured case is
    /// both faster and more accurate).
    pub pareto: bool,
    /// The scene the case ran, every override applied (what a re-run
    /// compares to reuse the row).
    pub scene: serde_json::Value,
}

impl Row {
    /// A row of `method` run `steps` steps on `real_particles` in `wall`
    /// seconds, its throughput derived; not measured, not on the front,
    /// every optional field empty.
    fn new(
        method: String,
        values: Vec<serde_json::Value>,
        status: String,
        steps: u64,
        real_particles: usize,
        wall: f64,
    ) -> Self {
        let ps = steps as f64 * real_particles as f64;
        Self {
            method,
            values,
            error: None,
            energy_residual: None,
            status,
            steps,
            real_particles,
            particle_steps: ps,
            wall_time_s: wall,
            particle_steps_per_s: if wall > 0.0 { ps / wall } else { 0.0 },
            band_inclination_deg: None,
            band_p99_over_median: None,
            peak_resident_mb: None,
            pareto: false,
            scene: serde_json::Value::Null,
        }
    }
}

/// What a study wrote.
#[derive(Debug, Serialize, Deserialize)]
pub struct Results {
    /// The study's name.
    pub name: String,
    /// Its description.
    pub description: String,
    /// The swept paths.
    pub axes: Vec<String>,
    /// What the error is measured against.
    pub reference: String,
    /// Every row.
    pub rows: Vec<Row>,
}

/// The peak resident memory since the last reset (MB), from `VmHWM`.
fn peak_mb() -> Option<f64> {
    tsph_io::run::peak_resident_bytes().map(|b| b / (1024.0 * 1024.0))
}

/// Runs `f` and returns its result and its wall time (s): the least of
/// several runs when one takes under 50 ms (up to 10 runs, or 0.25 s in
/// all), so that a case of a millisecond is timed by more than the
/// clock's and the scheduler's noise.
fn timed<R>(mut f: impl FnMut() -> R) -> (R, f64) {
    let t = std::time::Instant::now();
    let r = f();
    let mut best = t.elapsed().as_secs_f64();
    let (mut total, mut runs) = (best, 1);
    while best < 0.05 && runs < 10 && total < 0.25 {
        let t = std::time::Instant::now();
        let _ = f();
        let w = t.elapsed().as_secs_f64();
        best = best.min(w);
        total += w;
        runs += 1;
    }
    (r, best)
}

/// The outcome of running one case.
struct Outcome {
    status: String,
    steps: u64,
    real_particles: usize,
    energy_residual: Option<f64>,
    /// `(inclination, p99/median)` of the band, 2D runs that yielded.
    band: Option<(f64, f64)>,
    /// What the error is computed from.
    data: CaseData,
}

enum CaseData {
    None,
    Bar(Box<BarRun>),
    Tip(f64),
    Probes(Vec<Vec<(f64, f64)>>),
}

fn run_case(
    scene: &Path,
    overrides: &[String],
    reference: Reference,
    scored: Option<&[String]>,
) -> Outcome {
    let fail = |status: String| Outcome {
        status,
        steps: 0,
        real_particles: 0,
        energy_residual: None,
        band: None,
        data: CaseData::None,
    };
    let sc = match tsph_io::load(scene, overrides) {
        Ok(s) => s,
        Err(e) => return fail(format!("error: {e}")),
    };
    use tsph_core::Precision::{F32, F64};
    match (sc.dimension, sc.discretisation.precision) {
        (1, F64) => run_in::<f64, 1>(scene, &sc, reference, scored),
        (2, F64) => run_in::<f64, 2>(scene, &sc, reference, scored),
        (3, F64) => run_in::<f64, 3>(scene, &sc, reference, scored),
        (1, F32) => run_in::<f32, 1>(scene, &sc, reference, scored),
        (2, F32) => run_in::<f32, 2>(scene, &sc, reference, scored),
        (3, F32) => run_in::<f32, 3>(scene, &sc, reference, scored),
        (d, _) => fail(format!("error: dimension {d}")),
    }
}

fn run_in<T: tsph_core::tsph_kernels::Real, const D: usize>(
    scene: &Path,
    sc: &tsph_io::Scene,
    reference: Reference,
    scored: Option<&[String]>,
) -> Outcome {
    let mut o = Outcome {
        status: String::new(),
        steps: 0,
        real_particles: 0,
        energy_residual: None,
        band: None,
        data: CaseData::None,
    };
    let built = match tsph_io::build::<T, D>(sc, scene) {
        Ok(b) => b,
        Err(e) => {
            o.status = format!("error: {e}");
            return o;
        }
    };
    o.real_particles = built.setup.particles.real.len();
    let (end, rest) = (built.end_time, built.stop_at_rest);
    let names: Vec<String> = built.probes.iter().map(|p| p.name.clone()).collect();
    let spacing = built.setup.particles.spacing.to_f64();
    let mut solver = match Solver::new(built.setup) {
        Ok(s) => s,
        Err(e) => {
            o.status = format!("error: {e}");
            return o;
        }
    };
    let mut probes = match Probes::new(built.probes, &solver) {
        Ok(p) => p,
        Err(e) => {
            o.status = format!("error: {e}");
            return o;
        }
    };
    let mut histories = vec![Vec::new(); names.len()];
    let mut energy = Vec::new();
    let mut sample = Vec::new();
    // the loop on a pool worker: no hand-off per step (tsph_core::on_pool)
    o.status = tsph_core::on_pool(|| {
        for _ in 0..solver.steps_to(end) {
            if let Err(e) = solver.step() {
                return format!("unstable: {e}");
            }
            probes.sample(&solver, &mut sample);
            for (h, v) in histories.iter_mut().zip(&sample) {
                h.push((solver.time(), *v));
            }
            let e = solver.energy();
            energy.push((solver.time(), e.external_work, e.residual()));
            if rest.is_some_and(|(ratio, after)| {
                solver.time() >= after && solver.motion_energy() <= ratio * e.rest_scale()
            }) {
                return "at_rest".into();
            }
        }
        "completed".into()
    });
    o.steps = solver.steps();
    let account = solver.energy();
    o.energy_residual = Some(account.relative_residual());
    let limit = solver.settings().energy_residual_limit.to_f64();
    if !o.status.starts_with("unstable") && tsph_io::run::energy_suspect(&account, limit) {
        // as `tsph run` says it: ended, but not a result
        o.status = format!(
            "suspect: the energy account misses {:.1} % of the energy supplied (limit {:.1} %){}",
            100.0 * account.relative_residual().abs(),
            100.0 * limit,
            if tsph_io::run::energy_created(&account) {
                ", and the work done is below minus the initial energy"
            } else {
                ""
            }
        );
    }
    if D == 2 {
        o.band = tsph_io::run::localisation(&solver)
            .and_then(|l| Some((l.band_inclination_deg?, l.p99_over_median)));
    }
    if o.status.starts_with("unstable") || o.status.starts_with("suspect") {
        return o;
    }
    let probe = |name: &str| names.iter().position(|n| n == name);
    o.data = match reference {
        Reference::Bar | Reference::Column => {
            // the bar's e of one probe against the 1D problem the scene is
            let (name, bar) = if reference == Reference::Bar {
                ("stress_at_L", crate::analytic::Bar::from_scene(sc))
            } else {
                ("stress_at_base", crate::analytic::Bar::column(sc))
            };
            match (probe(name), bar) {
                (Some(k), Ok(bar)) => CaseData::Bar(Box::new(BarRun::new(
                    bar,
                    std::mem::take(&mut histories[k]),
                    energy,
                    spacing,
                    o.real_particles,
                ))),
                (None, _) => {
                    o.status = format!("error: the scene has no probe `{name}`");
                    CaseData::None
                }
                (_, Err(e)) => {
                    o.status = format!("error: {e}");
                    CaseData::None
                }
            }
        }
        Reference::Timoshenko => match probe("tip_deflection") {
            Some(k) => CaseData::Tip(histories[k].last().map_or(f64::NAN, |p| p.1)),
            None => {
                o.status = "error: the scene has no probe `tip_deflection`".into();
                CaseData::None
            }
        },
        Reference::Finest => match scored {
            None => CaseData::Probes(histories),
            Some(want) => {
                let mut keep = Vec::new();
                for w in want {
                    match probe(w) {
                        Some(k) => keep.push(std::mem::take(&mut histories[k])),
                        None => {
                            o.status = format!(
                                "error: the scene has no probe `{w}` (study field `probes`)"
                            );
                            return o;
                        }
                    }
                }
                CaseData::Probes(keep)
            }
        },
    };
    o
}

/// [`crate::characteristics::interpolate`] held at the history's ends: a
/// coarser case's last step may pass the finest case's.
fn at(h: &crate::bar::History, t: f64) -> f64 {
    match (h.first(), h.last()) {
        (Some(a), Some(b)) => crate::characteristics::interpolate(h, t.clamp(a.0, b.0)),
        _ => f64::NAN,
    }
}

/// The `finest` error of `h` (per probe) against `r`.
fn against_finest(h: &[crate::bar::History], r: &[crate::bar::History]) -> f64 {
    h.iter()
        .zip(r)
        .map(|(h, r)| {
            let scale = r.iter().fold(0.0, |m: f64, p| m.max(p.1.abs()));
            if h.is_empty() || scale <= 0.0 {
                return 0.0;
            }
            let ms = h.iter().map(|p| (p.1 - at(r, p.0)).powi(2)).sum::<f64>() / h.len() as f64;
            ms.sqrt() / scale
        })
        .fold(0.0, f64::max)
}

/// Options of [`run`].
#[derive(Clone, Copy, Debug, Default)]
pub struct RunOptions {
    /// The first two values of each axis only.
    pub quick: bool,
    /// Run every case again, even those `study.json` already holds.
    pub force: bool,
    /// No progress bar.
    pub quiet: bool,
}

fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

/// Runs the study in `file` into `out` and returns its results (also
/// written there). Cases whose resolved scene `out/study.json` already
/// holds are not run again unless `force`; a failed or unstable case is a
/// row with its status, not an abort.
pub fn run(file: &Path, out: &Path, options: RunOptions) -> anyhow::Result<Results> {
    let study = read(file)?;
    let base = file.parent().unwrap_or(Path::new(".")).join(&study.scene);
    let cases = cases(&study, file, options.quick)?;
    std::fs::create_dir_all(out)?;
    let previous: Vec<Row> = if options.force {
        Vec::new()
    } else {
        std::fs::read_to_string(out.join("study.json"))
            .ok()
            .and_then(|t| serde_json::from_str::<Results>(&t).ok())
            .map(|r| r.rows)
            .unwrap_or_default()
    };
    let resolution = study
        .sweep
        .iter()
        .position(|a| a.path == "geometry.lattice.real_counts");
    // the baselines at each value of the resolution axis
    let mut baseline_cases: Vec<(Baseline, Case)> = Vec::new();
    for b in &study.baselines {
        let mut seen = Vec::new();
        for c in &cases {
            let key = resolution.map(|k| c.values[k].clone());
            if seen.contains(&key) {
                continue;
            }
            seen.push(key.clone());
            let (overrides, values) = match resolution {
                Some(k) => (
                    vec![c.overrides[k].clone()],
                    (0..c.values.len())
                        .map(|j| {
                            if j == k {
                                c.values[j].clone()
                            } else {
                                serde_json::Value::Null
                            }
                        })
                        .collect(),
                ),
                None => (vec![], vec![]),
            };
            baseline_cases.push((*b, Case { overrides, values }));
        }
    }
    let total = cases.len() + baseline_cases.len();
    let bar = if options.quiet {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(total as u64)
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} cases, {elapsed} ({msg})")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let mut rows: Vec<Row> = Vec::new();
    let mut data: Vec<CaseData> = Vec::new();
    let resolved = |overrides: &[String]| -> serde_json::Value {
        tsph_io::load(&base, overrides)
            .ok()
            .and_then(|s| serde_json::to_value(s).ok())
            .unwrap_or(serde_json::Value::Null)
    };
    for c in &cases {
        bar.set_message(c.overrides.join(" "));
        let scene = resolved(&c.overrides);
        // a finest study scores every case against the histories of its
        // finest, which a row does not keep: it runs them all
        let reusable = if study.reference != Reference::Finest && !scene.is_null() {
            previous
                .iter()
                .find(|r| r.method == "tsph" && r.scene == scene)
        } else {
            None
        };
        if let Some(r) = reusable {
            let mut r = r.clone();
            r.values = c.values.clone();
            rows.push(r);
            data.push(CaseData::None);
            bar.inc(1);
            continue;
        }
        let peak = tsph_io::run::reset_peak_resident();
        let (o, wall) = timed(|| {
            run_case(
                &base,
                &c.overrides,
                study.reference,
                study.probes.as_deref(),
            )
        });
        rows.push(Row {
            energy_residual: o.energy_residual.and_then(finite),
            band_inclination_deg: o.band.map(|b| b.0),
            band_p99_over_median: o.band.map(|b| b.1).and_then(finite),
            peak_resident_mb: if peak { peak_mb() } else { None },
            scene,
            ..Row::new(
                "tsph".into(),
                c.values.clone(),
                o.status,
                o.steps,
                o.real_particles,
                wall,
            )
        });
        data.push(o.data);
        bar.inc(1);
    }
    // errors of the Taylor-SPH cases
    let finest = match study.reference {
        Reference::Finest => rows
            .iter()
            .enumerate()
            .filter(|(k, _)| matches!(data[*k], CaseData::Probes(_)))
            .max_by_key(|(k, r)| (r.real_particles, std::cmp::Reverse(*k)))
            .map(|(k, _)| k),
        _ => None,
    };
    for k in 0..rows.len() {
        let e = match &data[k] {
            CaseData::Bar(run) => finite(run.error()),
            CaseData::Tip(d) => {
                let r = crate::cantilever::timoshenko_deflection();
                finite(((d - r) / r).abs())
            }
            CaseData::Probes(h) if Some(k) != finest => match finest.map(|f| &data[f]) {
                Some(CaseData::Probes(r)) => finite(against_finest(h, r)),
                _ => None,
            },
            _ => None,
        };
        if e.is_some() {
            rows[k].error = e;
        }
    }
    if let Some(f) = finest {
        rows[f].status = format!("{} (the reference)", rows[f].status);
    }
    for (b, c) in &baseline_cases {
        let m = b.method();
        bar.set_message(format!("{} {}", m.label(), c.overrides.join(" ")));
        let peak = tsph_io::run::reset_peak_resident();
        let t = std::time::Instant::now();
        let row = match BarProblem::from_scene(&base, &c.overrides) {
            Ok(p) => {
                let end = tsph_io::load(&base, &c.overrides)
                    .map(|s| s.time.end)
                    .unwrap_or(0.0);
                let (run, wall) = timed(|| p.run(m, end));
                let steps = run.stress.len() as u64;
                Row {
                    error: finite(run.error()),
                    peak_resident_mb: if peak { peak_mb() } else { None },
                    ..Row::new(
                        m.label().into(),
                        c.values.clone(),
                        "completed".into(),
                        steps,
                        p.nodes,
                        wall,
                    )
                }
            }
            // no steps: the throughput is 0 whatever the wall time
            Err(e) => Row::new(
                m.label().into(),
                c.values.clone(),
                format!("error: {e}"),
                0,
                0,
                t.elapsed().as_secs_f64(),
            ),
        };
        rows.push(row);
        bar.inc(1);
    }
    bar.finish_and_clear();
    mark_pareto(&mut rows);
    let results = Results {
        name: study.name.clone(),
        description: study.description.clone(),
        axes: study.sweep.iter().map(|a| a.path.clone()).collect(),
        reference: study.reference.describe().into(),
        rows,
    };
    write(out, &study, &results)?;
    Ok(results)
}

/// Marks the rows on the Pareto front of (wall time, error): measured,
/// and no other measured row is at most as slow and strictly more
/// accurate, or strictly faster and at most as inaccurate.
pub fn mark_pareto(rows: &mut [Row]) {
    let pts: Vec<Option<(f64, f64)>> = rows
        .iter()
        .map(|r| r.error.map(|e| (r.wall_time_s, e)))
        .collect();
    for (k, r) in rows.iter_mut().enumerate() {
        r.pareto = match pts[k] {
            Some((t, e)) => !pts
                .iter()
                .flatten()
                .any(|&(t2, e2)| (t2 <= t && e2 < e) || (t2 < t && e2 <= e)),
            None => false,
        };
    }
}

/// For each error level, per method, the cheapest (least wall time) row
/// that reaches it.
pub fn cheapest(rows: &[Row], targets: &[f64]) -> Vec<(f64, String, Option<usize>)> {
    let mut methods: Vec<String> = Vec::new();
    for r in rows {
        if !methods.contains(&r.method) {
            methods.push(r.method.clone());
        }
    }
    let mut out = Vec::new();
    for &t in targets {
        for m in &methods {
            let best = rows
                .iter()
                .enumerate()
                .filter(|(_, r)| &r.method == m && r.error.is_some_and(|e| e <= t))
                .min_by(|a, b| a.1.wall_time_s.total_cmp(&b.1.wall_time_s))
                .map(|(k, _)| k);
            out.push((t, m.clone(), best));
        }
    }
    out
}

fn value_text(v: &serde_json::Value) -> String {
    match v {
        serde_json::Value::Null => "–".into(),
        serde_json::Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

fn pct(x: Option<f64>) -> String {
    x.map_or("–".into(), |e| format!("{:.2} %", 100.0 * e))
}

fn write(out: &Path, study: &StudyFile, r: &Results) -> anyhow::Result<()> {
    let atomic = |name: &str, bytes: &[u8]| -> anyhow::Result<()> {
        tsph_io::output::write_atomic(&out.join(name), bytes)
            .map_err(|e| anyhow::anyhow!("{}: {e}", out.join(name).display()))
    };
    atomic("study.json", serde_json::to_string_pretty(r)?.as_bytes())?;
    let mut csv = csv::Writer::from_writer(Vec::new());
    let mut head: Vec<String> = vec!["method".into()];
    head.extend(r.axes.iter().cloned());
    head.extend(
        [
            "error",
            "energy_residual",
            "status",
            "steps",
            "real_particles",
            "particle_steps",
            "wall_time_s",
            "particle_steps_per_s",
            "band_inclination_deg",
            "band_p99_over_median",
            "peak_resident_mb",
            "pareto",
        ]
        .map(String::from),
    );
    csv.write_record(&head)?;
    let opt = |x: Option<f64>| x.map_or(String::new(), |v| v.to_string());
    for row in &r.rows {
        let mut rec = vec![row.method.clone()];
        rec.extend(row.values.iter().map(value_text));
        rec.extend([
            opt(row.error),
            opt(row.energy_residual),
            row.status.clone(),
            row.steps.to_string(),
            row.real_particles.to_string(),
            row.particle_steps.to_string(),
            row.wall_time_s.to_string(),
            row.particle_steps_per_s.to_string(),
            opt(row.band_inclination_deg),
            opt(row.band_p99_over_median),
            opt(row.peak_resident_mb),
            row.pareto.to_string(),
        ]);
        csv.write_record(&rec)?;
    }
    atomic("study.csv", &csv.into_inner()?)?;
    // the report
    let mut md = format!("# Study: {}\n\n{}\n\n", r.name, r.description);
    writeln!(md, "Error: {}.\n", r.reference)?;
    writeln!(
        md,
        "Wall times on the machine that ran the study (`study.json` holds every row); compare ratios, not seconds.\n\n![error against wall time](pareto.png)\n"
    )?;
    let targets = study.targets.clone().unwrap_or(DEFAULT_TARGETS.to_vec());
    writeln!(md, "## The cheapest measured settings per error level\n")?;
    let mut head = "| error ≤ | method |".to_string();
    let mut rule = "| --- | --- |".to_string();
    for a in &r.axes {
        head += &format!(" {a} |");
        rule += " --- |";
    }
    writeln!(md, "{head} error | wall time (s) |\n{rule} --- | --- |")?;
    for (t, m, k) in cheapest(&r.rows, &targets) {
        match k {
            Some(k) => {
                let row = &r.rows[k];
                let vals: String = row
                    .values
                    .iter()
                    .map(|v| format!(" {} |", value_text(v)))
                    .collect();
                writeln!(
                    md,
                    "| {:.0} % | {m} |{vals} {} | {:.3e} |",
                    100.0 * t,
                    pct(row.error),
                    row.wall_time_s
                )?;
            }
            None => {
                let vals: String = r.axes.iter().map(|_| " |").collect();
                writeln!(md, "| {:.0} % | {m} |{vals} not reached | |", 100.0 * t)?;
            }
        }
    }
    // the plain statement: at each level, which method is cheapest, and
    // what Taylor-SPH costs against it
    let ranked = cheapest(&r.rows, &targets);
    for &t in &targets {
        let at_t: Vec<&(f64, String, Option<usize>)> = ranked.iter().filter(|c| c.0 == t).collect();
        let best = at_t
            .iter()
            .filter_map(|c| c.2.map(|k| (&c.1, &r.rows[k])))
            .min_by(|a, b| a.1.wall_time_s.total_cmp(&b.1.wall_time_s));
        let ours = at_t
            .iter()
            .find(|c| c.1 == "tsph")
            .and_then(|c| c.2.map(|k| &r.rows[k]));
        let line = match (best, ours) {
            (None, _) => format!("- error ≤ {:.0} %: no case reaches it.", 100.0 * t),
            (Some((m, _)), Some(o)) if *m == "tsph" => {
                let second = at_t
                    .iter()
                    .filter(|c| c.1 != "tsph")
                    .filter_map(|c| c.2.map(|k| (&c.1, &r.rows[k])))
                    .min_by(|a, b| a.1.wall_time_s.total_cmp(&b.1.wall_time_s));
                match second {
                    Some((m2, s2)) => format!(
                        "- error ≤ {:.0} %: tsph is the cheapest ({:.3e} s); the next, {m2}, takes {:.1} × that.",
                        100.0 * t,
                        o.wall_time_s,
                        s2.wall_time_s / o.wall_time_s
                    ),
                    None => format!(
                        "- error ≤ {:.0} %: only tsph reaches it ({:.3e} s).",
                        100.0 * t,
                        o.wall_time_s
                    ),
                }
            }
            (Some((m, b)), Some(o)) => format!(
                "- error ≤ {:.0} %: {m} is the cheapest ({:.3e} s); tsph takes {:.1} × that.",
                100.0 * t,
                b.wall_time_s,
                o.wall_time_s / b.wall_time_s
            ),
            (Some((m, b)), None) => format!(
                "- error ≤ {:.0} %: {m} reaches it ({:.3e} s); no tsph case does.",
                100.0 * t,
                b.wall_time_s
            ),
        };
        writeln!(md, "{line}")?;
    }
    writeln!(md, "\n## Every case\n")?;
    let band = r.rows.iter().any(|row| row.band_inclination_deg.is_some());
    let mut head = "| method |".to_string();
    let mut rule = "| --- |".to_string();
    for a in &r.axes {
        head += &format!(" {a} |");
        rule += " --- |";
    }
    head += " error | energy residual | status | steps | wall time (s) | particle-steps/s | peak RSS (MB) |";
    rule += " --- | --- | --- | --- | --- | --- | --- |";
    if band {
        head += " band inclination (°) | ε̄vp p99/median |";
        rule += " --- | --- |";
    }
    writeln!(md, "{head} Pareto |\n{rule} --- |")?;
    for row in &r.rows {
        let vals: String = row
            .values
            .iter()
            .map(|v| format!(" {} |", value_text(v)))
            .collect();
        let mut line = format!(
            "| {} |{vals} {} | {} | {} | {} | {:.3e} | {:.3e} | {} |",
            row.method,
            pct(row.error),
            row.energy_residual
                .map_or("–".into(), |e| format!("{:+.2} %", 100.0 * e)),
            // the diagnosis to its first clause (study.json has it whole)
            row.status.split(';').next().unwrap_or(""),
            row.steps,
            row.wall_time_s,
            row.particle_steps_per_s,
            row.peak_resident_mb
                .map_or("–".into(), |m| format!("{m:.0}")),
        );
        if band {
            line += &format!(
                " {} | {} |",
                row.band_inclination_deg
                    .map_or("–".into(), |v| format!("{v:.1}")),
                row.band_p99_over_median
                    .map_or("–".into(), |v| format!("{v:.1}"))
            );
        }
        writeln!(md, "{line} {} |", if row.pareto { "●" } else { "" })?;
    }
    atomic("report.md", md.as_bytes())?;
    // the figure: error against wall time, one colour per method
    let mut methods: Vec<String> = Vec::new();
    for row in &r.rows {
        if !methods.contains(&row.method) {
            methods.push(row.method.clone());
        }
    }
    let series: Vec<(String, Vec<(f64, f64)>)> = methods
        .iter()
        .map(|m| {
            (
                m.clone(),
                r.rows
                    .iter()
                    .filter(|row| &row.method == m)
                    .filter_map(|row| row.error.map(|e| (row.wall_time_s, e)))
                    .filter(|p| p.0 > 0.0 && p.1 > 0.0)
                    .collect(),
            )
        })
        .collect();
    let mut front: Vec<(f64, f64)> = r
        .rows
        .iter()
        .filter(|row| row.pareto)
        .filter_map(|row| row.error.map(|e| (row.wall_time_s, e)))
        .filter(|p| p.0 > 0.0 && p.1 > 0.0)
        .collect();
    front.sort_by(|a, b| a.0.total_cmp(&b.0));
    if series.iter().any(|s| !s.1.is_empty()) {
        crate::figures::pareto_plot(
            &out.join("pareto"),
            &format!("{}: error against wall time", r.name),
            &series,
            &front,
        )?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(method: &str, t: f64, e: Option<f64>) -> Row {
        Row {
            error: e,
            ..Row::new(method.into(), vec![], "completed".into(), 1, 1, t)
        }
    }

    #[test]
    fn the_pareto_front_and_the_cheapest_rows() {
        let mut rows = vec![
            row("a", 1.0, Some(0.3)),
            row("a", 2.0, Some(0.1)),
            row("b", 1.5, Some(0.2)),
            row("b", 3.0, Some(0.15)),
            row("a", 4.0, None),
            row("b", 5.0, Some(0.01)),
        ];
        mark_pareto(&mut rows);
        let front: Vec<bool> = rows.iter().map(|r| r.pareto).collect();
        assert_eq!(front, [true, true, true, false, false, true]);
        let c = cheapest(&rows, &[0.2, 0.05]);
        assert_eq!(
            c,
            [
                (0.2, "a".to_string(), Some(1)),
                (0.2, "b".to_string(), Some(2)),
                (0.05, "a".to_string(), None),
                (0.05, "b".to_string(), Some(5)),
            ]
        );
    }

    #[test]
    fn axes_make_a_product_and_bad_axes_are_named() {
        let f = Path::new("s.json");
        let s: StudyFile = serde_json::from_str(
            r#"{"name":"t","scene":"x.json","reference":"bar","sweep":[
                {"path":"a","values":[1,2,3]},
                {"path":"b","range":{"from":0.1,"to":0.3,"steps":3}},
                {"path":"c","range":{"from":1,"to":100,"steps":3,"log":true}}]}"#,
        )
        .unwrap();
        let c = cases(&s, f, false).unwrap();
        assert_eq!(c.len(), 27);
        assert_eq!(c[0].overrides, ["a=1", "b=0.1", "c=1.0"]);
        assert_eq!(c[26].overrides, ["a=3", "b=0.3", "c=100.0"]);
        assert_eq!(c[1].overrides[2], "c=10.0");
        assert_eq!(c[3].overrides[1], "b=0.2");
        assert_eq!(cases(&s, f, true).unwrap().len(), 8);
        for (bad, field) in [
            (r#"{"path":"a","values":[]}"#, "sweep.0.values"),
            (
                r#"{"path":"a","range":{"from":1,"to":2,"steps":0}}"#,
                "sweep.0.range.steps",
            ),
            (
                r#"{"path":"a","range":{"from":0,"to":2,"steps":3,"log":true}}"#,
                "sweep.0.range",
            ),
            (r#"{"path":"a"}"#, "sweep.0"),
        ] {
            let s: StudyFile = serde_json::from_str(&format!(
                r#"{{"name":"t","scene":"x.json","reference":"bar","sweep":[{bad}]}}"#
            ))
            .unwrap();
            let e = cases(&s, f, false).unwrap_err();
            assert_eq!(e.field, field, "{e}");
            assert!(e.to_string().starts_with("s.json: "), "{e}");
        }
        let big: StudyFile = serde_json::from_str(
            r#"{"name":"t","scene":"x.json","reference":"bar","sweep":[
                {"path":"a","range":{"from":1,"to":2,"steps":1000}},
                {"path":"b","range":{"from":1,"to":2,"steps":1000}}]}"#,
        )
        .unwrap();
        assert_eq!(cases(&big, f, false).unwrap_err().field, "sweep");
    }
}
