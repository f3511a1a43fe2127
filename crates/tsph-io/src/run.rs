//! Running a scene: the time loop with its outputs.

use crate::build::{Built, build};
use crate::output::*;
use crate::resume;
use crate::scene::{Scene, SceneError};
use serde::Serialize;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;
use tsph_core::decomposition::Exchange;
use tsph_core::tsph_kernels::Real;
use tsph_core::{BoundaryError, EnergyAccount, Instability, PlanError, Probes, SetupError, Solver};

/// What a run reports in `summary.json`.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Summary {
    /// Scene name.
    pub scene: String,
    /// Scene file.
    pub scene_file: String,
    /// `completed`, `at_rest` (stopped early by `time.stop_at_rest`),
    /// `unstable` (stopped with a diagnosis), `interrupted` (by a signal) or
    /// `suspect` (ended, but the energy account misses more than
    /// `energy_residual_limit`).
    pub status: String,
    /// The instability diagnosis, if any.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub diagnosis: Option<String>,
    /// Dimension.
    pub dimension: usize,
    /// Real particles.
    pub real_particles: usize,
    /// Virtual particles.
    pub virtual_particles: usize,
    /// Steps taken.
    pub steps: u64,
    /// Δt (s).
    pub dt: f64,
    /// Final time (s).
    pub end_time: f64,
    /// Smallest real spacing Δx (m).
    pub spacing: f64,
    /// h (m).
    pub smoothing_length: f64,
    /// C = c Δt / Δx.
    pub courant: f64,
    /// Fastest elastic wave speed c (m/s).
    pub wave_speed: f64,
    /// The viscoplastic source update: `explicit`, `implicit` or `local`.
    pub source_update: String,
    /// The stiffness of the viscoplastic source, `E γ Δt / σY` (0 if
    /// elastic): the explicit source is accurate only when it is small.
    pub source_stiffness: f64,
    /// Frames written.
    pub frames: usize,
    /// Threads used (per rank).
    pub threads: usize,
    /// MPI ranks of a distributed run (1 otherwise); the results do not
    /// depend on it.
    pub ranks: usize,
    /// Wall time of the time loop and outputs (s).
    pub wall_time_s: f64,
    /// Particle-steps per second of wall time.
    pub particle_steps_per_s: f64,
    /// The final energy account (J per unit section / thickness).
    pub energy: EnergySummary,
    /// Statistics of the equivalent viscoplastic strain at the end (absent
    /// for elastic runs).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub localisation: Option<Localisation>,
    /// Memory per real particle (bytes).
    pub bytes_per_real_particle: MemoryPerParticle,
}

/// Memory per real particle (bytes), what a scene costs to hold.
#[derive(Clone, Debug, Serialize, serde::Deserialize, PartialEq)]
pub struct MemoryPerParticle {
    /// The real particles' state as stored: velocity (`D`), stress (the
    /// components the dimension carries, `tsph_core::StressArray`: 1 in 1D,
    /// 4 in 2D, 6 in 3D), displacement (`D`) and `ε̄vp` (one, for a
    /// viscoplastic material only), in the run's float type.
    pub state: f64,
    /// Both operators as stored (`Operator::bytes`): per target a pattern
    /// index and a first source (`u32` each), and per distinct row pattern
    /// its relative sources (`u32`), weights and `D`-vector gradients in the
    /// run's float type (rows bitwise equal share one pattern). In a
    /// distributed run, rank 0's, which builds the rows of its block
    /// (`tsph_core::Solver::new_rank`), over the body's real particles.
    pub operators: f64,
    /// The hourglass control's rows as stored (`Hourglass::bytes`: per
    /// real particle a pattern index and a first partner, per distinct row
    /// its relative partners, pair weights and moment inverse); absent
    /// without the control. In a distributed run, rank 0's.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hourglass: Option<f64>,
    /// The process's peak resident memory (Linux `VmHWM`) over the real
    /// particles: everything, the program's own few megabytes included, so
    /// only large runs read as the per-particle cost; absent where it cannot
    /// be read. In a distributed run, rank 0's process.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub peak_resident: Option<f64>,
}

/// The [`MemoryPerParticle`] of `solver`.
fn memory_per_particle<T: Real, const D: usize>(solver: &Solver<T, D>) -> MemoryPerParticle {
    let n = solver.particles().real.len().max(1) as f64;
    let t = std::mem::size_of::<T>() as f64;
    let st = solver.state();
    let scalars = st.velocity.len() * D
        + st.stress.as_slice().len()
        + st.displacement.len() * D
        + st.eq_vp_strain.len();
    let ops = [solver.real_to_virtual(), solver.virtual_to_real()];
    let bytes: usize = ops.iter().map(|o| o.bytes()).sum();
    let peak = peak_resident_bytes();
    MemoryPerParticle {
        state: scalars as f64 * t / n,
        operators: bytes as f64 / n,
        hourglass: solver.hourglass().map(|h| h.bytes() as f64 / n),
        peak_resident: peak.map(|b| b / n),
    }
}

/// The process's peak resident memory (bytes; Linux `VmHWM`, since the
/// start or the last reset through `/proc/self/clear_refs`), `None` where
/// it cannot be read.
pub fn peak_resident_bytes() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024.0)
}

/// The process's resident memory now (bytes; Linux `VmRSS`), `None` where
/// it cannot be read.
pub fn resident_bytes() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmRSS:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024.0)
}

/// Resets the peak resident memory that [`peak_resident_bytes`] reads to
/// the current resident memory (Linux: `5` into `/proc/self/clear_refs`);
/// false where that is not possible.
pub fn reset_peak_resident() -> bool {
    std::fs::write("/proc/self/clear_refs", "5").is_ok()
}

/// Where and how strongly the equivalent viscoplastic strain `ε̄vp` has
/// localised (real particles, final state).
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Localisation {
    /// Median of ε̄vp.
    pub median: f64,
    /// 99th percentile of ε̄vp.
    pub p99: f64,
    /// Largest ε̄vp.
    pub max: f64,
    /// Reference position of the particle with the largest ε̄vp (m).
    pub max_at: Vec<f64>,
    /// `p99 / median` (infinite when the median is 0).
    pub p99_over_median: f64,
    /// The band: the particles with ε̄vp ≥ the 95th percentile, weighted by
    /// ε̄vp; their centroid (m).
    pub band_centroid: Vec<f64>,
    /// 2D only: inclination of the band's principal axis from the x axis
    /// (degrees, in (−90, 90]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub band_inclination_deg: Option<f64>,
    /// 2D only: ratio of the band's principal extents (long / short; large
    /// for a band, near 1 for a blob).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub band_aspect: Option<f64>,
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let k = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[k]
}

/// Whether the energy account shows energy the scheme created outright:
/// what the body holds and has dissipated (K + U + D + damped + hourglass
/// ≥ 0) is what it held at t = 0 plus the work done on it, so a negative
/// sum of the two (below round-off) cannot be physics, at any residual
/// limit.
pub fn energy_created(energy: &tsph_core::EnergyAccount) -> bool {
    let held =
        energy.kinetic + energy.elastic + energy.dissipated + energy.damped + energy.hourglass;
    let supplied = energy.initial + energy.external_work;
    supplied < -1e-6 * energy.external_work.abs().max(energy.initial).max(held)
}

/// Whether a run that ended is `suspect`: energy created outright
/// ([`energy_created`]) or a relative residual beyond `limit` (the scene's
/// `discretisation.energy_residual_limit`; NaN is beyond any limit).
pub fn energy_suspect(energy: &tsph_core::EnergyAccount, limit: f64) -> bool {
    energy_created(energy) || !(energy.relative_residual().abs() <= limit)
}

/// The localisation statistics of a state (`None` when nothing yielded).
pub fn localisation<T: Real, const D: usize>(solver: &Solver<T, D>) -> Option<Localisation> {
    solver.material().viscoplastic?;
    let st = solver.state();
    let pos = &solver.particles().real.positions;
    let eq: Vec<f64> = st.eq_vp_strain.iter().map(|x| x.to_f64()).collect();
    let mut sorted = eq.clone();
    sorted.sort_by(f64::total_cmp);
    let max = *sorted.last()?;
    let imax = eq.iter().position(|x| *x == max)?;
    let median = percentile(&sorted, 0.5);
    let p99 = percentile(&sorted, 0.99);
    let p95 = percentile(&sorted, 0.95);
    let band: Vec<usize> = (0..eq.len())
        .filter(|&i| eq[i] >= p95 && eq[i] > 0.0)
        .collect();
    let wsum: f64 = band.iter().map(|&i| eq[i]).sum();
    let mut c = vec![0.0; D];
    for &i in &band {
        for d in 0..D {
            c[d] += eq[i] * pos[i][d].to_f64() / wsum.max(f64::MIN_POSITIVE);
        }
    }
    let (mut inc, mut aspect) = (None, None);
    if D == 2 && band.len() >= 3 {
        let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
        for &i in &band {
            let dx = pos[i][0].to_f64() - c[0];
            let dy = pos[i][1].to_f64() - c[1];
            sxx += eq[i] * dx * dx;
            syy += eq[i] * dy * dy;
            sxy += eq[i] * dx * dy;
        }
        let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
        let tr = sxx + syy;
        let det = sxx * syy - sxy * sxy;
        let disc = (0.25 * tr * tr - det).max(0.0).sqrt();
        let (l1, l2) = (0.5 * tr + disc, (0.5 * tr - disc).max(0.0));
        let mut deg = angle.to_degrees();
        if deg <= -90.0 {
            deg += 180.0;
        }
        inc = Some(deg);
        aspect = Some(if l2 > 0.0 {
            (l1 / l2).sqrt()
        } else {
            f64::INFINITY
        });
    }
    Some(Localisation {
        median,
        p99,
        max,
        max_at: pos[imax].iter().map(|x| x.to_f64()).collect(),
        p99_over_median: if median > 0.0 {
            p99 / median
        } else {
            f64::INFINITY
        },
        band_centroid: c,
        band_inclination_deg: inc,
        band_aspect: aspect,
    })
}

/// The energy account as written to `summary.json`.
#[derive(Clone, Copy, Debug, Serialize, PartialEq)]
pub struct EnergySummary {
    /// External work (J).
    pub external_work: f64,
    /// Kinetic energy (J).
    pub kinetic: f64,
    /// Elastic energy (J).
    pub elastic: f64,
    /// Viscoplastic dissipation (J).
    pub dissipated: f64,
    /// Energy removed by mass damping (J).
    pub damped: f64,
    /// Energy stored in the hourglass control (J).
    pub hourglass: f64,
    /// Initial kinetic + elastic (+ hourglass) energy (J).
    pub initial: f64,
    /// Numerical residual = initial + external − kinetic − elastic −
    /// hourglass − dissipated − damped (J).
    pub residual: f64,
    /// Residual / (initial + |external work|).
    pub relative_residual: f64,
}

impl From<EnergyAccount> for EnergySummary {
    fn from(e: EnergyAccount) -> Self {
        Self {
            external_work: e.external_work,
            kinetic: e.kinetic,
            elastic: e.elastic,
            dissipated: e.dissipated,
            damped: e.damped,
            hourglass: e.hourglass,
            initial: e.initial,
            residual: e.residual(),
            relative_residual: e.relative_residual(),
        }
    }
}

/// Errors of a run.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The scene is invalid.
    #[error(transparent)]
    Scene(#[from] SceneError),
    /// The setup could not be built: the core's error, with the scene
    /// field it concerns.
    #[error("{file}: {field}")]
    Setup {
        /// Scene file.
        file: PathBuf,
        /// Where the error lies in the scene: `field `…``, or `fields …`.
        field: String,
        /// The cause.
        #[source]
        source: Box<SetupError>,
    },
    /// The probes could not be placed.
    #[error("{file}: field `probes`: {message}")]
    Probes {
        /// Scene file.
        file: PathBuf,
        /// What failed.
        message: String,
    },
    /// The output folder holds an earlier run.
    #[error(
        "{dir} already holds the results of a run ({first} and {count} more files); choose another --out folder or pass --force to replace them"
    )]
    OutputExists {
        /// The folder.
        dir: PathBuf,
        /// One of the files.
        first: String,
        /// How many others.
        count: usize,
    },
    /// `--force` into a folder that holds files that look like run
    /// outputs but are not in its manifest: nothing was removed.
    #[error(
        "{dir} holds files tsph did not write there ({}): --force removes only the files of the folder's manifest ({MANIFEST}); move these away or choose another --out folder",
        files.join(", ")
    )]
    Unaccounted {
        /// The folder.
        dir: PathBuf,
        /// The files it cannot account for.
        files: Vec<String>,
    },
    /// The run was interrupted (SIGINT, SIGTERM) and stopped after a step,
    /// with a last frame and its summary.
    #[error(
        "interrupted at t = {} s after {} steps; the outputs up to then, a last frame and summary.json with \"status\": \"interrupted\", are in {dir}",
        summary.end_time,
        summary.steps
    )]
    Interrupted {
        /// The output folder.
        dir: PathBuf,
        /// The summary written.
        summary: Box<Summary>,
    },
    /// Another run, still alive, writes into the folder.
    #[error(
        "{dir} is in use by a running tsph (process {pid}, lock {LOCK}); wait for it or choose another --out folder"
    )]
    Locked {
        /// The folder.
        dir: PathBuf,
        /// The process holding the lock.
        pid: u32,
    },
    /// The checkpoint to resume from is missing, unreadable, of another
    /// scene, or does not fit the solver.
    #[error("cannot resume from {path}: {message}")]
    Resume {
        /// The checkpoint file.
        path: PathBuf,
        /// The cause.
        message: String,
    },
    /// A rank of a distributed run other than 0: rank 0 could not take
    /// the output folder (it reports why).
    #[error("rank 0 could not take the output folder {path}")]
    FolderElsewhere {
        /// The output folder.
        path: PathBuf,
    },
    /// Writing an output failed.
    #[error("writing {path}: {message}")]
    Output {
        /// The file.
        path: PathBuf,
        /// The cause.
        message: String,
    },
    /// The run ended, but its energy account misses more than
    /// `energy_residual_limit` of the energy supplied: the outputs are
    /// written and the summary says `suspect`.
    #[error("{} The outputs are in {dir}, summary.json with \"status\": \"suspect\".", summary.diagnosis.as_deref().unwrap_or("suspect run."))]
    Suspect {
        /// The output folder.
        dir: PathBuf,
        /// The summary written.
        summary: Box<Summary>,
    },
    /// The run became unstable; outputs up to that point were written.
    #[error(
        "{instability} The outputs up to that step, including a last frame and summary.json, are in {dir}."
    )]
    Unstable {
        /// The diagnosis.
        instability: Box<Instability>,
        /// The output folder.
        dir: PathBuf,
        /// The summary written.
        summary: Box<Summary>,
    },
}

/// Options of a run.
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// Replace the outputs of an earlier run in the output folder.
    pub force: bool,
    /// When set (e.g. by a signal handler), the run stops after the current
    /// step with a checkpoint ([`crate::resume`]), a last frame and its
    /// summary, as `interrupted`.
    pub interrupt: Option<std::sync::Arc<std::sync::atomic::AtomicBool>>,
    /// Write a checkpoint every this many steps or seconds of wall time
    /// (`None`: only when interrupted).
    pub checkpoint_every: Option<resume::CheckpointEvery>,
    /// Continue the run whose checkpoint is in the output folder instead
    /// of starting afresh (the scene must be the same).
    pub resume: bool,
    /// The zlib level of the frames (default 6; 0 stores them
    /// uncompressed, 1 writes fastest: README, "Performance"). The data
    /// read back are the same at every level; a resumed run may take
    /// another.
    pub frame_compression: crate::vtu::Level,
    /// Run as one rank of a distributed run ([`tsph_core::Solver::distribute`]):
    /// the transport this rank's solver gets. Rank 0 writes every output,
    /// the same files as a run on one rank, and the others nothing; with
    /// [`RunOptions::pieces`], every rank writes its own piece of each
    /// frame and its own part of each checkpoint.
    pub exchange: Option<ExchangeFactory>,
    /// Write each frame and each checkpoint in pieces, one per rank
    /// (`--pieces`): rank `r` writes `frame_k_r.vtu` with its own
    /// particles and cells and `checkpoint_r.json` with its own particles'
    /// state, and rank 0 `frame_k.pvtu`, which lists the pieces and which
    /// the `.pvd` lists, and the checkpoint's head (`checkpoint.json`:
    /// time, step, ledger, rows, frames), so that no output is gathered on
    /// one rank ([`crate::output::Piece`], [`crate::resume`]). ParaView
    /// reads the same points and fields as from a whole frame; the parts
    /// resume on any rank count. A resumed run keeps the layout of the run
    /// it continues, whatever this says.
    pub pieces: bool,
    /// How a distributed run splits its particles into blocks (slabs, the
    /// default, or recursive coordinate bisection): the same results,
    /// other halos ([`tsph_core::decomposition::Decomposition`]).
    pub decomposition: tsph_core::decomposition::Decomposition,
}

/// Makes the transport of a distributed run's rank (e.g. over MPI, in
/// `tsph-cli`'s `mpi` feature).
#[derive(Clone)]
pub struct ExchangeFactory(pub std::sync::Arc<dyn Fn() -> Box<dyn Exchange> + Send + Sync>);

impl std::fmt::Debug for ExchangeFactory {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("ExchangeFactory")
    }
}

/// Receives progress: `(steps done, steps in total)`.
pub type ProgressFn<'a> = dyn FnMut(u64, u64) + 'a;

fn out_err<E: std::fmt::Display>(path: &Path) -> impl Fn(E) -> RunError + '_ {
    move |e| RunError::Output {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// Makes `dir` ready for a run and locks it for the run's life (the lock
/// is released when the returned guard is dropped). A folder that holds an
/// earlier run is refused unless `force`; with `force`, only the files its
/// manifest ([`MANIFEST`]) lists are removed, and the folder is refused
/// (nothing removed) when anything else in it looks like a run output (a
/// `.pvd`, a `frame_*.vtu`, a `.tmp`, the CSV or summary names, or a folder
/// named like one). Files with other names are left alone. A folder locked
/// by a live run is refused, `force` or not.
pub fn prepare_output(dir: &Path, force: bool) -> Result<OutputLock, RunError> {
    if dir.exists() && !dir.is_dir() {
        return Err(RunError::Output {
            path: dir.to_path_buf(),
            message: "exists and is not a folder: choose another --out".into(),
        });
    }
    if let Some(pid) = live_lock(dir) {
        return Err(RunError::Locked {
            dir: dir.to_path_buf(),
            pid,
        });
    }
    let old = existing_outputs(dir).map_err(out_err(dir))?;
    if !old.is_empty() {
        if !force {
            return Err(RunError::OutputExists {
                dir: dir.to_path_buf(),
                first: file_name(&old[0]),
                count: old.len() - 1,
            });
        }
        let manifest = read_manifest(dir).unwrap_or_default();
        let unknown: Vec<String> = old
            .iter()
            .filter(|p| p.is_dir() || !accounted(&file_name(p), &manifest))
            .map(|p| file_name(p))
            .collect();
        if !unknown.is_empty() {
            return Err(RunError::Unaccounted {
                dir: dir.to_path_buf(),
                files: unknown,
            });
        }
        for f in &old {
            std::fs::remove_file(f).map_err(out_err(f))?;
        }
    }
    std::fs::create_dir_all(dir).map_err(out_err(dir))?;
    take_lock(dir)
}

/// Locks the folder of a run to resume (nothing is removed): refused when
/// it holds no checkpoint or a live run holds it.
pub fn lock_for_resume(dir: &Path) -> Result<OutputLock, RunError> {
    let checkpoint = dir.join(resume::CHECKPOINT);
    if !checkpoint.is_file() && !dir.join(resume::PREVIOUS).is_file() {
        return Err(RunError::Resume {
            path: checkpoint,
            message: "nothing to resume: no such file (a run writes it with --checkpoint-every or when interrupted)".into(),
        });
    }
    if let Some(pid) = live_lock(dir) {
        return Err(RunError::Locked {
            dir: dir.to_path_buf(),
            pid,
        });
    }
    take_lock(dir)
}

fn take_lock(dir: &Path) -> Result<OutputLock, RunError> {
    let lock = dir.join(LOCK);
    std::fs::write(&lock, std::process::id().to_string()).map_err(out_err(&lock))?;
    Ok(OutputLock { path: lock })
}

fn file_name(p: &Path) -> String {
    p.file_name()
        .and_then(|s| s.to_str())
        .unwrap_or("?")
        .to_string()
}

/// The lock a run holds on its output folder; removed when dropped.
#[derive(Debug)]
pub struct OutputLock {
    path: PathBuf,
}

impl Drop for OutputLock {
    fn drop(&mut self) {
        // a lock that cannot be removed is stale once this process ends
        let _ = std::fs::remove_file(&self.path);
    }
}

/// Runs a parsed scene of any dimension into `out`, in the float type of
/// its `discretisation.precision`.
pub fn run_scene(
    scene: &Scene,
    file: &Path,
    out: &Path,
    opts: &RunOptions,
    progress: &mut ProgressFn,
) -> Result<Summary, RunError> {
    use tsph_core::Precision::{F32, F64};
    match (scene.dimension, scene.discretisation.precision) {
        (1, F64) => run::<f64, 1>(scene, file, out, opts, progress),
        (2, F64) => run::<f64, 2>(scene, file, out, opts, progress),
        (3, F64) => run::<f64, 3>(scene, file, out, opts, progress),
        (1, F32) => run::<f32, 1>(scene, file, out, opts, progress),
        (2, F32) => run::<f32, 2>(scene, file, out, opts, progress),
        (3, F32) => run::<f32, 3>(scene, file, out, opts, progress),
        (d, _) => Err(SceneError::Invalid {
            file: file.to_path_buf(),
            field: "dimension".into(),
            message: format!("{d} is not allowed: must be 1, 2 or 3"),
        }
        .into()),
    }
}

/// Runs a scene on `ranks` ranks that are threads of this process (the
/// [`tsph_core::decomposition::Threads`] transport): a distributed run,
/// its files and its results, checked without MPI (what the test suites
/// compare with one rank's). Each rank runs [`run_scene`] with `opts` and
/// its own transport (`opts.exchange` is replaced); returns each rank's
/// result, in rank order. With `ranks` 1, one [`run_scene`].
pub fn run_on_threads(
    scene: &Scene,
    file: &Path,
    out: &Path,
    opts: &RunOptions,
    ranks: usize,
) -> Vec<Result<Summary, RunError>> {
    if ranks <= 1 {
        return vec![run_scene(scene, file, out, opts, &mut |_, _| {})];
    }
    tsph_core::decomposition::Threads::run(ranks, |h| {
        let cell = std::sync::Mutex::new(Some(h));
        let factory = ExchangeFactory(std::sync::Arc::new(move || {
            let h = cell.lock().unwrap_or_else(|e| e.into_inner()).take();
            Box::new(h.expect("one transport per rank")) as Box<dyn Exchange>
        }));
        let o = RunOptions {
            exchange: Some(factory),
            ..opts.clone()
        };
        run_scene(scene, file, out, &o, &mut |_, _| {})
    })
}

/// Builds the solver (operators included) for a checked setup.
pub fn prepare_solver<T: Real, const D: usize>(
    setup: tsph_core::Setup<T, D>,
    file: &Path,
) -> Result<Solver<T, D>, RunError> {
    prepare_rank_solver(setup, file, None)
}

/// [`prepare_solver`], or with `rank` (the transport and the blocks) the
/// solver of one rank of a distributed run, built for its block
/// ([`Solver::new_rank`]; a collective).
pub fn prepare_rank_solver<T: Real, const D: usize>(
    setup: tsph_core::Setup<T, D>,
    file: &Path,
    rank: Option<(Box<dyn Exchange>, tsph_core::decomposition::Decomposition)>,
) -> Result<Solver<T, D>, RunError> {
    let groups: Vec<String> = setup.boundaries.iter().map(|g| g.name.clone()).collect();
    let solver = match rank {
        Some((exchange, how)) => Solver::new_rank(setup, exchange, how),
        None => Solver::new(setup),
    };
    solver.map_err(|source| setup_error(file, &groups, source))
}

/// A setup error of the scene in `file` whose boundary groups are
/// `groups`, with the scene field it concerns ([`RunError::Setup`]).
pub(crate) fn setup_error(file: &Path, groups: &[String], source: SetupError) -> RunError {
    RunError::Setup {
        file: file.to_path_buf(),
        field: setup_message(&source, groups),
        source: Box::new(source),
    }
}

/// Where a setup error lies in the scene, as the user reads it: the scene
/// field it concerns (the core's message follows as the error's source).
/// A boundary error names its group, found among `groups` (the scene's
/// boundary groups in order, their names unique).
fn setup_message(e: &SetupError, groups: &[String]) -> String {
    match e {
        SetupError::Settings(s) => format!("field `discretisation.{}`", s.field),
        SetupError::Boundary(PlanError::Boundary(b)) => {
            format!("field `{}`", boundary_field(b, groups))
        }
        SetupError::Boundary(PlanError::Anchor { .. }) => {
            "field `discretisation.free_face_image`".into()
        }
        SetupError::Boundary(_) => "field `boundaries`".into(),
        SetupError::Load(_) => "field `loads`".into(),
        SetupError::Parameter { name, .. } if *name == "density" => {
            "field `material.density`".into()
        }
        SetupError::Parameter { name, .. } if *name == "coordinates" => "field `geometry`".into(),
        SetupError::Parameter { name, .. } => format!("field `discretisation.{name}`"),
        SetupError::Operator { .. } => "fields `geometry` and `discretisation`".into(),
        SetupError::StressState { .. } => "field `stress_state`".into(),
        SetupError::TimeStep(_) => "fields `material` and `discretisation`".into(),
        SetupError::CourantLimit { .. } => "field `discretisation.courant`".into(),
        SetupError::InitialState(_) => "field `boundaries`".into(),
    }
}

/// The scene field of a boundary error: the group's entry and, where the
/// error says, the part of it that is wrong.
fn boundary_field(e: &BoundaryError, groups: &[String]) -> String {
    let at = |group: &str, part: &str| match groups.iter().position(|g| g == group) {
        Some(k) => format!("boundaries.{k}{part}"),
        None => "boundaries".to_string(),
    };
    match e {
        BoundaryError::Empty { group } => at(group, ".select"),
        BoundaryError::UnknownSide { group, .. } => at(group, ".select.side"),
        BoundaryError::Index { group, .. } => at(group, ".select.indices"),
        BoundaryError::BoxShape { group, .. } => at(group, ".select.box"),
        BoundaryError::Component { group, .. }
        | BoundaryError::NoNormal { group }
        | BoundaryError::Function { group, .. } => at(group, ".conditions"),
        BoundaryError::Conflict { second, .. } => at(second, ".conditions"),
        BoundaryError::TractionConflict { .. } => "boundaries".to_string(),
    }
}

/// Runs a scene in dimension `D` with float type `T`.
///
/// Everything is checked and the operators are built before the output
/// folder is touched, so bad input never destroys earlier results. Frames
/// and the collection are written atomically as the run goes; the CSV
/// histories are flushed at each frame. On instability a last frame and
/// the summary are written, then [`RunError::Unstable`] is returned.
pub fn run<T: Real + Serialize + for<'de> serde::Deserialize<'de>, const D: usize>(
    scene: &Scene,
    file: &Path,
    out: &Path,
    opts: &RunOptions,
    progress: &mut ProgressFn,
) -> Result<Summary, RunError> {
    let Built {
        setup,
        probes,
        end_time,
        frames,
        probe_every,
        stop_at_rest,
        max_steps,
    } = build::<T, D>(scene, file)?;
    let setup_err = |message: String| RunError::Probes {
        file: file.to_path_buf(),
        message,
    };
    // a rank of a distributed run builds the operators of its block only
    let rank = (opts.exchange.as_ref()).map(|f| ((f.0)(), opts.decomposition));
    let mut solver = prepare_rank_solver(setup, file, rank)?;
    let mut probes = Probes::new(probes, &solver).map_err(|e| setup_err(e.to_string()))?;
    let total = crate::build::step_count(&solver, end_time, max_steps, file)?;
    let scene_value = serde_json::to_value(scene).map_err(|e| setup_err(e.to_string()))?;
    // rank 0 owns the output folder; the others learn whether it could
    // take it, so that a refused folder stops every rank
    let root = solver.rank() == 0;
    let lock = root.then(|| {
        if opts.resume {
            lock_for_resume(out)
        } else {
            prepare_output(out, opts.force)
        }
    });
    let taken = lock.as_ref().is_none_or(|l| l.is_ok());
    if !solver.agree(taken) {
        return match lock {
            Some(Err(e)) => Err(e),
            _ => Err(RunError::FolderElsewhere {
                path: out.to_path_buf(),
            }),
        };
    }
    let _lock = lock.transpose()?;

    let started = Instant::now();
    let mut last_checkpoint = started;
    if !opts.resume {
        // the first row and frame
        for_output(&mut solver, None);
    }
    // the frames listed so far: `(time, file)`
    let mut listed = Vec::new();
    let mut w = if root {
        Some(Outputs::open(
            out,
            scene,
            &scene_value,
            opts.resume,
            opts.frame_compression,
            &mut solver,
            &mut probes,
        )?)
    } else {
        if opts.resume {
            listed = restore_from::<T, D>(out, &scene_value, &mut solver)?.1;
        }
        None
    };
    if let Some(w) = &w {
        listed = w.pvd.collection().entries().to_vec();
    }
    // a resumed run keeps the layout of the frames of the run it continues
    let in_pieces = match opts.resume {
        true => listed.first().is_some_and(|(_, f)| f.ends_with(".pvtu")),
        false => opts.pieces,
    };
    let mut pieces = in_pieces.then(|| {
        Pieces::new(
            &solver,
            FrameCells::of(scene),
            listed.len(),
            opts.frame_compression,
        )
    });
    if let (Some(p), Some(w)) = (&pieces, &mut w) {
        w.take_pieces(p.ranks, listed.len())?;
    }
    if !opts.resume {
        write_frame(&mut w, &mut pieces, &mut solver, out, &scene.name)?;
    }
    let probe_reads = probes.reads();
    let frame_dt = end_time / frames as f64;
    // the first frame time after t (the frames due up to t are written)
    let eps = 1e-9 * solver.dt().to_f64();
    let mut next_frame = 1usize;
    while next_frame as f64 * frame_dt <= solver.time() + eps {
        next_frame += 1;
    }
    let mut failure = None;
    let mut stopped_at_rest = false;
    let mut interrupted = false;
    // whole: the state gathered and rank 0 writing; in pieces: each rank
    // its part, then rank 0 the head naming them once every part is on
    // the disk (so that the last complete head's parts are always there,
    // this checkpoint's or the one before)
    let checkpoint =
        |w: &mut Option<Outputs>, pieces: &Option<Pieces>, solver: &mut Solver<T, D>| {
            let Some(p) = pieces else {
                for_output(solver, None);
                return match w {
                    Some(w) => {
                        w.flush()?;
                        w.checkpoint(&scene_value, file, solver, 0)
                    }
                    None => Ok(()),
                };
            };
            let own = solver.own_real();
            let part = resume::PartCheckpoint {
                rank: p.rank,
                ranks: p.ranks,
                runs: own.runs().iter().map(|r| [r.start, r.end]).collect(),
                solver: solver.checkpoint_part(&own),
            };
            resume::write_part(out, &part)?;
            solver.barrier();
            match w {
                Some(w) => {
                    w.flush()?;
                    w.checkpoint(&scene_value, file, solver, p.ranks)
                }
                None => Ok(()),
            }
        };
    let mut recorded = w.as_ref().and_then(|w| w.recorded);
    // the step of the last frame, on every rank
    let mut framed = (!opts.resume).then_some(solver.steps());
    progress(solver.steps(), total);
    for k in (solver.steps() + 1)..=total {
        // the account is read after a step that writes a history row, and
        // after every step a rest test looks at (a frame's read sums it
        // then): the other steps book an estimate for their check
        let recorded_next = k.is_multiple_of(probe_every as u64) || k == total;
        solver.read_energy_after_steps(recorded_next || stop_at_rest.is_some());
        if let Err(e) = solver.step() {
            failure = Some(e);
            break;
        }
        // the account is read only where a rest test or a record needs it
        let at_rest = stop_at_rest.is_some_and(|(ratio, after)| {
            solver.time() >= after && solver.motion_energy() <= ratio * solver.energy().rest_scale()
        });
        let last = k == total || at_rest;
        if recorded_next || at_rest {
            // the probes' particles only: a history row reads no more
            for_output(&mut solver, Some(&probe_reads));
            if let Some(w) = &mut w {
                w.record(&solver, &mut probes)?;
            }
            recorded = Some(solver.steps());
        }
        let due = solver.time() >= next_frame as f64 * frame_dt - eps;
        if due || last {
            write_frame(&mut w, &mut pieces, &mut solver, out, &scene.name)?;
            if let Some(w) = &mut w {
                w.flush()?;
            }
            framed = Some(solver.steps());
            while next_frame as f64 * frame_dt <= solver.time() + eps {
                next_frame += 1;
            }
        }
        progress(k, total);
        if at_rest {
            stopped_at_rest = true;
            break;
        }
        // a rank's own signal or clock: rank 0's decides for all
        let stop = opts.interrupt.as_ref();
        let stop = stop.is_some_and(|f| f.load(std::sync::atomic::Ordering::Relaxed));
        if solver.agree(stop) && k < total {
            interrupted = true;
            // before the extra row and frame of the interruption, which an
            // uninterrupted run does not write
            checkpoint(&mut w, &pieces, &mut solver)?;
            break;
        }
        let due = match opts.checkpoint_every {
            Some(resume::CheckpointEvery::Steps(n)) => k.is_multiple_of(n),
            Some(resume::CheckpointEvery::Seconds(s)) => {
                solver.agree(last_checkpoint.elapsed().as_secs_f64() >= s)
            }
            None => false,
        };
        if due && !last {
            checkpoint(&mut w, &pieces, &mut solver)?;
            last_checkpoint = Instant::now();
        }
    }
    if failure.is_some() || interrupted {
        // the state at the failure (the last finite one when a step went
        // non-finite), unless it was just written
        for_output(&mut solver, None);
        if recorded != Some(solver.steps())
            && let Some(w) = &mut w
        {
            w.record(&solver, &mut probes)?;
        }
        if framed != Some(solver.steps()) {
            write_frame(&mut w, &mut pieces, &mut solver, out, &scene.name)?;
        }
    }
    for_output(&mut solver, None);
    let frames = match &mut w {
        Some(w) => {
            w.flush()?;
            w.pvd.sync().map_err(out_err(&w.pvd_path))?;
            w.pvd.collection().len()
        }
        None => 0,
    };
    let ending = Ending {
        failure,
        interrupted,
        stopped_at_rest,
        frames,
        wall: started.elapsed().as_secs_f64(),
    };
    conclude(&solver, scene, file, root.then_some(out), ending)
}

/// Restores `solver` from the checkpoint in `out` (of the scene
/// `scene_value`), returning the history rows and the frames it lists.
fn restore_from<T: Real + for<'de> serde::Deserialize<'de>, const D: usize>(
    out: &Path,
    scene_value: &serde_json::Value,
    solver: &mut Solver<T, D>,
) -> Result<(u64, Vec<(f64, String)>), RunError> {
    let n = solver.particles().real.len();
    let restore = |solver: &mut Solver<T, D>, c: resume::RunCheckpoint<T, D>| {
        let r = match &c.held {
            Some(held) => solver.restore_part(c.solver, held),
            None => solver.restore(c.solver),
        };
        r.map_err(|e| RunError::Resume {
            path: out.join(resume::CHECKPOINT),
            message: e.to_string(),
        })?;
        Ok::<_, RunError>((c.rows, c.frames))
    };
    // a rank of a distributed run reads the parts of its own particles
    // and halo only (not every rank every part: P² reads on P ranks)
    let held = (solver.domain_plan().is_some()).then(|| solver.held());
    let read = resume::read::<T, D>(out, scene_value, n, held.as_ref());
    let mine = read.and_then(|c| restore(solver, c));
    // a part one rank could not read is every rank's error: each then
    // reads every part and meets the error one process meets
    if held.is_some() && solver.any(mine.is_err()) {
        let c = resume::read::<T, D>(out, scene_value, n, None)?;
        return restore(solver, c);
    }
    mine
}

/// This rank's part of the frames of a run written in pieces
/// ([`RunOptions::pieces`]).
struct Pieces {
    /// Its particles and cells.
    piece: Piece,
    /// The corners of its cells other ranks own, brought before each frame.
    fetch: tsph_core::decomposition::Fetch,
    /// The writer of its pieces (their points and cells encoded once).
    vtu: crate::vtu::FrameWriter,
    /// The frames listed so far: the next one's number.
    listed: usize,
    rank: usize,
    ranks: usize,
}

impl Pieces {
    /// The piece of `solver`'s rank, its fetch planned (a collective:
    /// every rank makes its own), after `listed` frames.
    fn new<T: Real, const D: usize>(
        solver: &Solver<T, D>,
        cells: FrameCells,
        listed: usize,
        level: crate::vtu::Level,
    ) -> Self {
        let n = solver.particles().real.len();
        let piece = Piece::of(cells, n, &solver.own_real());
        let fetch = solver.plan_fetch(&piece.extra);
        Self {
            piece,
            fetch,
            vtu: crate::vtu::FrameWriter::new(level),
            listed,
            rank: solver.rank(),
            ranks: solver.domain_plan().map_or(1, |p| p.real_blocks.len()),
        }
    }
}

/// Writes a frame of the current state on every rank of a run (a
/// collective). Whole ([`Outputs::frame`]): the state gathered and rank 0
/// writing. In pieces: the corners each rank's cells read brought from
/// their owners, rank 0 counting the frame in the manifest, every rank
/// writing its piece once it has, and rank 0 writing the `.pvtu` and
/// listing it once every piece is on the disk, so that no listed frame
/// names a missing piece and no piece is left unlisted by a kill.
fn write_frame<T: Real, const D: usize>(
    w: &mut Option<Outputs>,
    pieces: &mut Option<Pieces>,
    solver: &mut Solver<T, D>,
    out: &Path,
    title: &str,
) -> Result<(), RunError> {
    let Some(p) = pieces else {
        for_output(solver, None);
        return match w {
            Some(w) => w.frame(solver),
            None => Ok(()),
        };
    };
    solver.fetch(&p.fetch);
    if let Some(w) = w {
        w.count_frame()?;
    }
    solver.agree(true);
    let k = p.listed;
    let model = piece_model(solver, title, &p.piece);
    write_vtu(&mut p.vtu, &model, &out.join(piece_name(k, p.rank)))?;
    solver.barrier();
    if let Some(w) = w {
        let name = pvtu_name(k);
        let path = out.join(&name);
        let sources: Vec<String> = (0..p.ranks).map(|r| piece_name(k, r)).collect();
        let xml = crate::vtu::pvtu(&model, &sources).map_err(out_err(&path))?;
        write_atomic(&path, xml.as_bytes()).map_err(out_err(&path))?;
        w.list_frame(solver, name)?;
    }
    p.listed += 1;
    Ok(())
}

/// Encodes `model` with `vtu` and writes it to `path` atomically: a
/// whole frame or a rank's piece.
fn write_vtu(
    vtu: &mut crate::vtu::FrameWriter,
    model: &vtkio::model::Vtk,
    path: &Path,
) -> Result<(), RunError> {
    vtu.write_file(model, path).map_err(out_err(path))
}

/// Readies the solver for an output on every rank of a distributed run:
/// the state gathered whole (or only the real particles `only`, what a
/// history row's probes read), and the energy account (whose hourglass
/// energy is a reduction) read, so that what rank 0 then writes needs no
/// other rank. Nothing to gather on one rank.
fn for_output<T: Real, const D: usize>(solver: &mut Solver<T, D>, only: Option<&[u32]>) {
    match only {
        Some(list) => solver.gather_only(list),
        None => solver.gather(),
    }
    let _ = solver.energy();
}

/// How the time loop of a run ended.
struct Ending {
    failure: Option<Instability>,
    interrupted: bool,
    stopped_at_rest: bool,
    frames: usize,
    wall: f64,
}

/// Writes the summary of a run that ended as `ending` says and returns it,
/// or the error its status calls for.
/// `out` is `None` on the ranks of a distributed run other than 0, which
/// write nothing (they return the same summary and error).
fn conclude<T: Real, const D: usize>(
    solver: &Solver<T, D>,
    scene: &Scene,
    file: &Path,
    out: Option<&Path>,
    ending: Ending,
) -> Result<Summary, RunError> {
    let Ending {
        failure,
        interrupted,
        stopped_at_rest,
        frames,
        wall,
    } = ending;
    let energy = solver.energy();
    let limit = solver.settings().energy_residual_limit.to_f64();
    let took_out = energy_created(&energy);
    let suspect = failure.is_none() && !interrupted && energy_suspect(&energy, limit);
    let status = if failure.is_some() {
        "unstable"
    } else if interrupted {
        "interrupted"
    } else if suspect {
        "suspect"
    } else if stopped_at_rest {
        "at_rest"
    } else {
        "completed"
    };
    let mut summary = summary(solver, scene, file, status, wall);
    summary.diagnosis = failure.as_ref().map(|e| e.to_string());
    if suspect && took_out {
        summary.diagnosis = Some(format!(
            "the external work on the body ({:.4e} J) is more negative than the energy it held at t = 0 ({:.4e} J): the prescribed motions, tractions and loads took out energy the body never held, so the scheme created it: the energy account fails and the fields are not a result; check h/dx, the Courant number and the boundary closures (ARCHITECTURE.md, \"Energy account\")",
            energy.external_work, energy.initial
        ));
    } else if suspect {
        summary.diagnosis = Some(format!(
            "the energy account misses {:.1} % of the energy that entered the body (residual {:.4e} J, external work {:.4e} J), more than discretisation.energy_residual_limit = {limit}: the scheme created or lost that energy, so the fields are not a result; check h/dx, the Courant number and the boundary closures (ARCHITECTURE.md, \"Energy account\")",
            100.0 * energy.relative_residual().abs(),
            energy.residual(),
            energy.external_work
        ));
    }
    summary.frames = frames;
    if let Some(out) = out {
        let sp = out.join("summary.json");
        let text = serde_json::to_string_pretty(&summary).map_err(out_err(&sp))?;
        write_atomic(&sp, text.as_bytes()).map_err(out_err(&sp))?;
    }
    let out = out.unwrap_or(Path::new(""));
    match failure {
        Some(instability) => Err(RunError::Unstable {
            instability: Box::new(instability),
            dir: out.to_path_buf(),
            summary: Box::new(summary),
        }),
        None if interrupted => Err(RunError::Interrupted {
            dir: out.to_path_buf(),
            summary: Box::new(summary),
        }),
        None if suspect => Err(RunError::Suspect {
            dir: out.to_path_buf(),
            summary: Box::new(summary),
        }),
        None => Ok(summary),
    }
}

/// The files a run writes as it goes: the probe and energy histories, the
/// frames and the collection that lists them.
struct Outputs<'a> {
    out: &'a Path,
    scene: &'a str,
    /// The cells the frames carry (the lattice's, or vertices).
    cells: FrameCells<'a>,
    /// The frames' writer: their points and cells encoded once.
    vtu: crate::vtu::FrameWriter,
    /// Every file this run writes in `out` (its manifest).
    written: Manifest,
    pvd_path: PathBuf,
    pvd: CollectionFile,
    probe_path: PathBuf,
    energy_path: PathBuf,
    probe_csv: Pending,
    energy_csv: Pending,
    values: Vec<f64>,
    /// History rows written.
    rows: u64,
    /// The step of the last history row.
    recorded: Option<u64>,
}

impl<'a> Outputs<'a> {
    /// Creates the CSV files with their headers, listed in the manifest
    /// first: a kill between the two then leaves no file of this run that
    /// the manifest does not name (`--force` removes only what it names,
    /// and refuses a folder holding anything else).
    fn create<T: Real, const D: usize>(
        out: &'a Path,
        scene: &'a Scene,
        probes: &Probes<T, D>,
    ) -> Result<Self, RunError> {
        let pvd = format!("{}.pvd", sanitize(&scene.name));
        let written = Manifest {
            files: vec![
                "probes.csv".to_string(),
                "energy.csv".to_string(),
                "summary.json".to_string(),
                pvd.clone(),
            ],
            frames: 0,
            pieces: 0,
        };
        write_manifest(out, &written).map_err(out_err(&out.join(MANIFEST)))?;
        let probe_path = out.join("probes.csv");
        let energy_path = out.join("energy.csv");
        let mut probe_csv =
            Pending::new(std::fs::File::create(&probe_path).map_err(out_err(&probe_path))?);
        let mut energy_csv =
            Pending::new(std::fs::File::create(&energy_path).map_err(out_err(&energy_path))?);
        let header: Vec<&str> = probes.probes().iter().map(|p| p.name.as_str()).collect();
        writeln!(
            probe_csv,
            "t{}{}",
            if header.is_empty() { "" } else { "," },
            header.join(",")
        )
        .map_err(out_err(&probe_path))?;
        writeln!(
            energy_csv,
            "t,external_work,kinetic,elastic,dissipated,damped,hourglass,residual"
        )
        .map_err(out_err(&energy_path))?;
        // the headers reach the files before the first step
        probe_csv.flush().map_err(out_err(&probe_path))?;
        energy_csv.flush().map_err(out_err(&energy_path))?;
        let pvd_path = out.join(pvd);
        let pvd =
            CollectionFile::create(&pvd_path, Collection::default()).map_err(out_err(&pvd_path))?;
        Ok(Self {
            out,
            scene: &scene.name,
            cells: FrameCells::of(scene),
            vtu: crate::vtu::FrameWriter::default(),
            written,
            pvd_path,
            pvd,
            probe_path,
            energy_path,
            probe_csv,
            energy_csv,
            values: Vec::with_capacity(header.len()),
            rows: 0,
            recorded: None,
        })
    }

    /// The outputs of a fresh run with its first row (its first frame is
    /// [`write_frame`]'s), or, with `resume`, those of the run whose
    /// checkpoint is in `out` with the solver restored from it; every
    /// frame at the zlib level `level`.
    fn open<T: Real + for<'de> serde::Deserialize<'de>, const D: usize>(
        out: &'a Path,
        scene: &'a Scene,
        scene_value: &serde_json::Value,
        resume: bool,
        level: crate::vtu::Level,
        solver: &mut Solver<T, D>,
        probes: &mut Probes<T, D>,
    ) -> Result<Self, RunError> {
        let mut w = if resume {
            let (rows, frames) = restore_from(out, scene_value, solver)?;
            Self::reopen(out, scene, rows, frames)?
        } else {
            Self::create(out, scene, probes)?
        };
        w.vtu = crate::vtu::FrameWriter::new(level);
        if !resume {
            w.record(solver, probes)?;
        }
        Ok(w)
    }

    /// Opens the outputs of a run to resume: partial (`.tmp`) files
    /// removed, the histories cut back to their header and `rows` rows and
    /// opened for appending, the collection listing `frames` again.
    fn reopen(
        out: &'a Path,
        scene: &'a Scene,
        rows: u64,
        frames: Vec<(f64, String)>,
    ) -> Result<Self, RunError> {
        // partial writes of the interrupted run (a kill inside `write_atomic`)
        for f in existing_outputs(out).map_err(out_err(out))? {
            if file_name(&f).ends_with(".tmp") {
                std::fs::remove_file(&f).map_err(out_err(&f))?;
            }
        }
        let probe_path = out.join("probes.csv");
        let energy_path = out.join("energy.csv");
        let append = |p: &Path| -> Result<Pending, RunError> {
            resume::truncate_lines(p, rows + 1)?;
            let f = std::fs::OpenOptions::new()
                .append(true)
                .open(p)
                .map_err(out_err(p))?;
            Ok(Pending::new(f))
        };
        let (probe_csv, energy_csv) = (append(&probe_path)?, append(&energy_path)?);
        let pvd = format!("{}.pvd", sanitize(&scene.name));
        let mut written = read_manifest(out).unwrap_or_default();
        for f in [
            "probes.csv",
            "energy.csv",
            "summary.json",
            pvd.as_str(),
            resume::CHECKPOINT,
            resume::PREVIOUS,
        ] {
            if !written.files.iter().any(|x| x == f) {
                written.files.push(f.to_string());
            }
        }
        // frames the interrupted run wrote after the checkpoint stay listed
        // until this run writes them again
        written.frames = written.frames.max(frames.len());
        write_manifest(out, &written).map_err(out_err(&out.join(MANIFEST)))?;
        let mut collection = Collection::default();
        for (t, f) in frames {
            collection.push(t, f);
        }
        let pvd_path = out.join(pvd);
        let pvd = CollectionFile::create(&pvd_path, collection).map_err(out_err(&pvd_path))?;
        Ok(Self {
            out,
            scene: &scene.name,
            cells: FrameCells::of(scene),
            vtu: crate::vtu::FrameWriter::default(),
            written,
            pvd_path,
            pvd,
            probe_path,
            energy_path,
            probe_csv,
            energy_csv,
            values: Vec::new(),
            rows,
            recorded: None,
        })
    }

    /// Writes the checkpoint of `solver` (after the rows and frames of its
    /// step), listing it in the manifest first: the whole state, or with
    /// `pieces` ranks the head of a checkpoint in pieces, whose state is
    /// in the ranks' parts, written before it.
    fn checkpoint<T: Real + serde::Serialize, const D: usize>(
        &mut self,
        scene: &serde_json::Value,
        file: &Path,
        solver: &Solver<T, D>,
        pieces: usize,
    ) -> Result<(), RunError> {
        if !self.written.files.iter().any(|x| x == resume::CHECKPOINT) {
            self.written.files.push(resume::CHECKPOINT.to_string());
            self.written.files.push(resume::PREVIOUS.to_string());
            write_manifest(self.out, &self.written).map_err(out_err(&self.out.join(MANIFEST)))?;
        }
        // the checkpoint names the frames listed: they reach the disk first
        self.pvd.sync().map_err(out_err(&self.pvd_path))?;
        let c = resume::RunCheckpoint {
            scene: scene.clone(),
            // absolute: `tsph resume DIR` may run from another folder, and
            // a points scene reads its CSV relative to the scene file
            scene_file: std::fs::canonicalize(file).unwrap_or_else(|_| file.to_path_buf()),
            rows: self.rows,
            frames: self.pvd.collection().entries().to_vec(),
            solver: match pieces {
                0 => solver.checkpoint(),
                _ => solver.checkpoint_part(&tsph_core::Runs::default()),
            },
            pieces,
            // the particles of each part, for a resume that reads some
            spans: match (pieces, solver.domain_plan()) {
                (0, _) | (_, None) => Vec::new(),
                (_, Some(plan)) => (plan.real_blocks.iter())
                    .map(|b| [b.span().start, b.span().end])
                    .collect(),
            },
            held: None,
        };
        resume::write(self.out, &c)
    }

    /// One row of each history.
    fn record<T: Real, const D: usize>(
        &mut self,
        solver: &Solver<T, D>,
        probes: &mut Probes<T, D>,
    ) -> Result<(), RunError> {
        probes.sample(solver, &mut self.values);
        self.recorded = Some(solver.steps());
        self.rows += 1;
        self.probe_csv
            .write_all(csv_row(solver.time(), &self.values).as_bytes())
            .map_err(out_err(&self.probe_path))?;
        let e = solver.energy();
        let row = [
            e.external_work,
            e.kinetic,
            e.elastic,
            e.dissipated,
            e.damped,
            e.hourglass,
            e.residual(),
        ];
        self.energy_csv
            .write_all(csv_row(solver.time(), &row).as_bytes())
            .map_err(out_err(&self.energy_path))?;
        // both histories reach their files together, at frames or when
        // this much is pending
        if self.probe_csv.pending() + self.energy_csv.pending() > 1 << 20 {
            self.flush()?;
        }
        Ok(())
    }

    /// A frame, written atomically, and the collection listing it.
    fn frame<T: Real, const D: usize>(&mut self, solver: &Solver<T, D>) -> Result<(), RunError> {
        let name = frame_name(self.pvd.collection().len());
        self.count_frame()?;
        let model = frame_model(solver, self.scene, self.cells);
        write_vtu(&mut self.vtu, &model, &self.out.join(&name))?;
        self.list_frame(solver, name)
    }

    /// Readies the folder for frames in pieces of `ranks` ranks after
    /// `listed` frames: the manifest accounts for the pieces of every
    /// rank count that wrote here, and the pieces of a run on more ranks
    /// than this one, of frames after the checkpoint this run continues
    /// from, are removed (this run writes those frames again, with fewer
    /// pieces, and its `.pvtu` would not name them).
    fn take_pieces(&mut self, ranks: usize, listed: usize) -> Result<(), RunError> {
        for k in listed..self.written.frames {
            for r in ranks..self.written.pieces {
                let path = self.out.join(piece_name(k, r));
                match std::fs::remove_file(&path) {
                    Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                        return Err(out_err(&path)(e));
                    }
                    _ => {}
                }
            }
        }
        self.written.pieces = self.written.pieces.max(ranks);
        write_manifest(self.out, &self.written).map_err(out_err(&self.out.join(MANIFEST)))
    }

    /// Counts the next frame in the manifest, before any of its files is
    /// written, so that a kill leaves no unlisted file; a resumed run
    /// writes again the frames its interrupted run wrote after the
    /// checkpoint, already counted.
    fn count_frame(&mut self) -> Result<(), RunError> {
        self.written.frames = self.written.frames.max(self.pvd.collection().len() + 1);
        write_manifest(self.out, &self.written).map_err(out_err(&self.out.join(MANIFEST)))
    }

    /// Lists the frame `name`, written, in the collection.
    fn list_frame<T: Real, const D: usize>(
        &mut self,
        solver: &Solver<T, D>,
        name: String,
    ) -> Result<(), RunError> {
        self.pvd
            .push(solver.time(), name)
            .map_err(out_err(&self.pvd_path))
    }

    fn flush(&mut self) -> Result<(), RunError> {
        self.probe_csv.flush().map_err(out_err(&self.probe_path))?;
        self.energy_csv.flush().map_err(out_err(&self.energy_path))
    }
}

/// A history file and the rows not yet written to it. Unlike a
/// `BufWriter`, which writes whenever its buffer fills, it writes only when
/// flushed, in one `write_all` of whole rows: the two histories are
/// flushed one after the other, so a kill leaves them on the same row
/// (except in the microseconds between the two writes).
struct Pending {
    file: std::fs::File,
    buf: Vec<u8>,
}

impl Pending {
    fn new(file: std::fs::File) -> Self {
        Self {
            file,
            buf: Vec::with_capacity(1 << 16),
        }
    }

    /// Bytes waiting to be written.
    fn pending(&self) -> usize {
        self.buf.len()
    }
}

impl Write for Pending {
    fn write(&mut self, data: &[u8]) -> std::io::Result<usize> {
        self.buf.extend_from_slice(data);
        Ok(data.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.file.write_all(&self.buf)?;
        self.buf.clear();
        Ok(())
    }
}

/// The summary of a run that ended with `status` after `wall` seconds
/// (diagnosis and frame count left for the caller).
fn summary<T: Real, const D: usize>(
    solver: &Solver<T, D>,
    scene: &Scene,
    file: &Path,
    status: &str,
    wall: f64,
) -> Summary {
    let p = solver.particles();
    Summary {
        scene: scene.name.clone(),
        scene_file: file.display().to_string(),
        status: status.into(),
        diagnosis: None,
        dimension: D,
        real_particles: p.real.len(),
        virtual_particles: p.virt.len(),
        steps: solver.steps(),
        dt: solver.dt().to_f64(),
        end_time: solver.time(),
        spacing: p.spacing.to_f64(),
        smoothing_length: solver.smoothing_length().to_f64(),
        courant: solver.time_step().courant(),
        wave_speed: solver.wave_speed().to_f64(),
        source_update: solver.settings().source_update.name().to_string(),
        source_stiffness: solver.material().viscoplastic.map_or(0.0, |vp| {
            (solver.material().elastic.youngs_modulus() * vp.fluidity * solver.dt()
                / vp.yield_stress)
                .to_f64()
        }),
        frames: 0,
        threads: rayon::current_num_threads(),
        ranks: solver.domain_plan().map_or(1, |p| p.real_blocks.len()),
        wall_time_s: wall,
        particle_steps_per_s: if wall > 0.0 {
            p.real.len() as f64 * solver.steps() as f64 / wall
        } else {
            0.0
        },
        energy: solver.energy().into(),
        localisation: localisation(solver),
        bytes_per_real_particle: memory_per_particle(solver),
    }
}

fn sanitize(name: &str) -> String {
    let s: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect();
    if s.is_empty() { "run".into() } else { s }
}
