//! # tsph-cli
//!
//! The `tsph` command line, as a library so that it can be tested: `main`
//! only parses the arguments and calls [`run`].

mod bench;
#[cfg(feature = "mpi")]
pub mod distributed;

pub use bench::BenchArgs;
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;
use std::path::PathBuf;

/// Taylor-SPH solver for shock waves in elastic and viscoplastic solids.
#[derive(Debug, Parser)]
#[command(name = "tsph", version, about, long_about = None)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The options of a running scene, for `run` and `resume`.
#[derive(Debug, clap::Args)]
pub struct Running {
    /// No progress bar (it is also off when stderr is not a terminal).
    #[arg(short, long)]
    pub quiet: bool,
    /// Worker threads (default: all cores; a rank of a distributed run
    /// takes its share of its node's cores). Results do not depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Write `checkpoint.json` into the output folder every this many
    /// steps (`500`) or this much wall time (`90s`, `15min`, `2h`), keeping
    /// the one before as `checkpoint.previous.json` (an interrupted run
    /// always writes one).
    #[arg(long, value_name = "STEPS|TIME")]
    pub checkpoint_every: Option<tsph_io::resume::CheckpointEvery>,
    /// The zlib level of the VTK frames, 0 (stored) to 9 (the smallest);
    /// default 6. Level 1 writes fastest; stored frames are 10-15 times
    /// larger and slower to write. ParaView reads every level, and the
    /// data are the same.
    #[arg(long, value_name = "0-9", value_parser = clap::value_parser!(u32).range(0..=9))]
    pub frame_compression: Option<u32>,
    /// How a distributed run splits its particles among the ranks: `slabs`
    /// along the body's longest axis (the default) or `rcb`, recursive
    /// coordinate bisection (compact blocks, smaller halos on many
    /// ranks). The results are the same bits either way.
    #[arg(long, value_name = "slabs|rcb", default_value = "slabs")]
    pub decomposition: tsph_core::decomposition::Decomposition,
}

/// Subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run a scene and write its results (VTK frames + .pvd, probes.csv,
    /// energy.csv, summary.json) into an output folder.
    Run {
        /// The scene file (JSON; see docs/scene-reference.md).
        scene: PathBuf,
        /// Output folder (created if missing). It must not hold the results
        /// of an earlier run unless --force is given.
        #[arg(short, long)]
        out: PathBuf,
        /// Override a scene value before it is checked, e.g.
        /// `--set discretisation.courant=0.4` or
        /// `--set geometry.lattice.real_counts=[200]`. Repeatable. The value
        /// is JSON, or a plain string.
        #[arg(long = "set", value_name = "PATH=VALUE")]
        overrides: Vec<String>,
        /// Replace the results of an earlier run in the output folder (only
        /// files tsph writes are removed).
        #[arg(long)]
        force: bool,
        /// Progress, threads and checkpoints.
        #[command(flatten)]
        running: Running,
        /// Continue the run whose `checkpoint.json` is in the output folder
        /// (same scene and --set values): its histories and frames come out
        /// as those of an uninterrupted run.
        #[arg(long, conflicts_with = "force")]
        resume: bool,
        /// Write frames and checkpoints in pieces, one per rank of a
        /// distributed run: `frame_k_r.vtu` holds rank r's particles and
        /// cells, and `frame_k.pvtu` (what the .pvd lists) names them;
        /// `checkpoint_r.json` holds rank r's part of the state, and
        /// `checkpoint.json` the rest. No output is gathered on one rank.
        /// ParaView opens the whole body with the same points and fields;
        /// the parts resume on any rank count. A resumed run keeps the
        /// layout of the run it continues.
        #[arg(long, conflicts_with = "resume")]
        pieces: bool,
    },
    /// Continue the run whose `checkpoint.json` is in DIR, with the scene
    /// (and --set values) it was started with: the histories and frames
    /// come out as those of an uninterrupted run.
    Resume {
        /// The output folder of the run.
        dir: PathBuf,
        /// Progress, threads and checkpoints.
        #[command(flatten)]
        running: Running,
    },
    /// Check a scene without running it: parse, validate, build the
    /// operators, and print the particle counts, the time step and the von
    /// Neumann Courant limit of its operators.
    Check {
        /// The scene file.
        scene: PathBuf,
        /// Overrides, as for `run`.
        #[arg(long = "set", value_name = "PATH=VALUE")]
        overrides: Vec<String>,
        /// Also report the spectral radius of the scene's own linear
        /// elastic step (its step matrix, every closure included) when it
        /// has at most 1200 unknowns; otherwise of a lattice of the same box
        /// and closures reduced to at most 1200 unknowns (same h/Δx and C),
        /// and power-iteration estimates on the full set.
        #[arg(long)]
        stability: bool,
        /// Also report the decomposition of a distributed run on this many
        /// ranks (1..=4096): each rank's particles, halo and messages per
        /// step, as `mpirun -n RANKS tsph run` would plan them.
        #[arg(long, value_parser = clap::value_parser!(u32).range(1..=4096))]
        ranks: Option<u32>,
        /// The blocks `--ranks` reports: `slabs` (the default) or `rcb`.
        #[arg(
            long,
            value_name = "slabs|rcb",
            default_value = "slabs",
            requires = "ranks"
        )]
        decomposition: tsph_core::decomposition::Decomposition,
    },
    /// Measure the time step's throughput (real-particle-steps per second,
    /// median of repeated samples after a warm-up) at chosen sizes and
    /// thread counts, with the setup time, the bytes a step moves and the
    /// resident memory per real particle, against the bandwidth of a
    /// STREAM-like triad measured in the same run.
    Bench(BenchArgs),
}

/// The threads of one rank of a distributed run when `--threads` is not
/// given: its share of its node's cores (the node's rank count from
/// OpenMPI's `OMPI_COMM_WORLD_LOCAL_SIZE` or MPICH's `MPI_LOCALNRANKS`), so
/// that the ranks of a node do not oversubscribe it. `None` for a run of
/// one rank or when the launcher does not say.
fn share_of_node() -> Option<usize> {
    if world().1 <= 1 {
        return None;
    }
    let local = ["OMPI_COMM_WORLD_LOCAL_SIZE", "MPI_LOCALNRANKS"]
        .iter()
        .find_map(|k| std::env::var(k).ok()?.parse::<usize>().ok())?;
    let cores = std::thread::available_parallelism().map_or(1, |c| c.get());
    Some((cores / local.max(1)).max(1))
}

/// Starts the global pool: `n` threads (`--threads`, else a rank's share
/// of its node, else rayon's default: `RAYON_NUM_THREADS` or every core),
/// the calling thread one of them (`use_current_thread`), so that the time
/// loop runs inside the pool and a parallel loop of the step costs no
/// hand-off to another thread (on a body of a few hundred particles the
/// hand-offs were most of a step's wall time).
fn threads(n: Option<usize>) -> anyhow::Result<()> {
    let n = n.or_else(share_of_node);
    if let Some(n) = n {
        let cores = std::thread::available_parallelism().map_or(1, |c| c.get());
        let most = (16 * cores).max(64);
        if n == 0 || n > most {
            anyhow::bail!(
                "--threads {n} is not allowed: must lie in 1..={most} (16 per core, at least 64; this machine has {cores} cores)"
            );
        }
    }
    rayon::ThreadPoolBuilder::new()
        .num_threads(n.unwrap_or(0))
        .use_current_thread()
        .build_global()
        .map_err(|e| match n {
            Some(n) => anyhow::anyhow!("cannot start {n} threads: {e}"),
            None => anyhow::anyhow!("cannot start the worker threads: {e}"),
        })?;
    Ok(())
}

/// A flag that SIGINT and SIGTERM set: the run finishes its step, writes
/// a last frame and its summary and stops as `interrupted`. A second
/// signal, once the flag is set, exits at once with status 130.
#[cfg(unix)]
fn interrupt_flag() -> anyhow::Result<std::sync::Arc<std::sync::atomic::AtomicBool>> {
    use signal_hook::consts::{SIGINT, SIGTERM};
    let flag = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    for sig in [SIGINT, SIGTERM] {
        // the shutdown first: it fires only once the flag is already set
        signal_hook::flag::register_conditional_shutdown(sig, 130, flag.clone())?;
        signal_hook::flag::register(sig, flag.clone())?;
    }
    Ok(flag)
}

/// Without Unix signals a run is not interruptible cleanly.
#[cfg(not(unix))]
fn interrupt_flag() -> anyhow::Result<std::sync::Arc<std::sync::atomic::AtomicBool>> {
    Ok(std::sync::Arc::new(std::sync::atomic::AtomicBool::new(
        false,
    )))
}

/// This process's rank and the number of ranks of its run: `(0, 1)`
/// unless it is one of several MPI ranks (the `mpi` feature, under
/// `mpirun`).
pub fn world() -> (usize, usize) {
    #[cfg(feature = "mpi")]
    return distributed::world();
    #[cfg(not(feature = "mpi"))]
    (0, 1)
}

/// The transport of a distributed run, if this is one.
fn exchange() -> Option<tsph_io::ExchangeFactory> {
    #[cfg(feature = "mpi")]
    return distributed::factory();
    #[cfg(not(feature = "mpi"))]
    None
}

/// Executes a parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    // a misspelt instruction set is refused, not ignored
    tsph_core::isa::requested().map_err(anyhow::Error::msg)?;
    match cli.command {
        Command::Run {
            scene,
            out,
            overrides,
            force,
            running,
            resume,
            pieces,
        } => {
            let sc = tsph_io::load(&scene, &overrides)?;
            let how = How {
                force,
                resume,
                pieces,
            };
            execute(&sc, &scene, &out, how, &running)
        }
        Command::Resume { dir, running } => {
            let (sc, scene) = tsph_io::resume::scene_of(&dir)?;
            let how = How {
                force: false,
                resume: true,
                pieces: false,
            };
            execute(&sc, &scene, &dir, how, &running)
        }
        Command::Check {
            scene,
            overrides,
            stability,
            ranks,
            decomposition,
        } => {
            let sc = tsph_io::load(&scene, &overrides)?;
            let ranks = ranks.map(|r| (r as usize, decomposition));
            let report = check(&sc, &scene, stability, ranks)?;
            println!("{}", serde_json::to_string_pretty(&report)?);
            Ok(())
        }
        Command::Bench(args) => bench::bench(&args),
    }
}

/// The frames' zlib level of `--frame-compression` (clap has checked the
/// range), the default without it.
pub(crate) fn frame_level(n: Option<u32>) -> tsph_io::vtu::Level {
    n.and_then(tsph_io::vtu::Level::new).unwrap_or_default()
}

/// How `execute` treats the output folder: `run`'s `--force`, `--resume`
/// and `--pieces` (`resume` is `run --resume`).
struct How {
    force: bool,
    resume: bool,
    pieces: bool,
}

/// Runs a scene into `out` (or resumes the run there) with a progress
/// bar, and prints the one-line report.
fn execute(
    sc: &tsph_io::Scene,
    scene: &std::path::Path,
    out: &std::path::Path,
    how: How,
    running: &Running,
) -> anyhow::Result<()> {
    threads(running.threads)?;
    let opts = &tsph_io::RunOptions {
        force: how.force,
        interrupt: Some(interrupt_flag()?),
        checkpoint_every: running.checkpoint_every,
        resume: how.resume,
        exchange: exchange(),
        frame_compression: frame_level(running.frame_compression),
        pieces: how.pieces,
        decomposition: running.decomposition,
    };
    // rank 0 of a distributed run reports for all
    let quiet = running.quiet || world().0 > 0;
    let bar = if quiet || !std::io::stderr().is_terminal() {
        ProgressBar::hidden()
    } else {
        let b = ProgressBar::with_draw_target(Some(0), ProgressDrawTarget::stderr());
        b.set_style(
            ProgressStyle::with_template(
                "{spinner} {msg} [{bar:40}] {pos}/{len} steps, {per_sec}, eta {eta}",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        b.set_message(sc.name.clone());
        b
    };
    let mut progress = |k: u64, total: u64| {
        if bar.length() != Some(total) {
            // the first call: step 0, or the checkpoint's on --resume
            bar.set_length(total);
        }
        if k.is_multiple_of(64) || k == total {
            bar.set_position(k);
        }
    };
    let res = tsph_io::run_scene(sc, scene, out, opts, &mut progress);
    bar.finish_and_clear();
    let summary = res?;
    if !quiet {
        eprintln!(
            "{}: {} real / {} virtual particles, {} steps of {:.4e} s in {:.2} s; energy residual {:.3e} of the energy supplied. Results in {}",
            summary.scene,
            summary.real_particles,
            summary.virtual_particles,
            summary.steps,
            summary.dt,
            summary.wall_time_s,
            summary.energy.relative_residual,
            out.display()
        );
    }
    Ok(())
}

/// The most unknowns whose step matrix `tsph check --stability` builds and
/// decomposes (about 5 s in release on the 2-core development machine; the
/// cost grows as the cube).
const STABILITY_UNKNOWNS: usize = 1200;

/// `tsph check --stability`: the spectral radius of the scene's own linear
/// elastic step, or of a reduced lattice of it, and a power-iteration
/// estimate on the full set when that is too large.
fn stability(
    sc: &tsph_io::Scene,
    file: &std::path::Path,
    solver: &dyn tsph_io::SceneSolver,
) -> anyhow::Result<serde_json::Value> {
    let n = solver.stability_unknowns();
    let radius = |s: &tsph_io::Scene| tsph_io::any::spectral_radius(s, file);
    let verdict = |r: f64| {
        if !r.is_finite() {
            "not measured (the eigenvalues did not converge)"
        } else if r <= 1.0 + 1e-7 {
            "no growing mode (|λ| ≤ 1 + 1e-7)"
        } else {
            "a growing mode"
        }
    };
    if n <= STABILITY_UNKNOWNS {
        let (r, _) = radius(sc)?;
        return Ok(serde_json::json!({
            "set": "the scene's own",
            "unknowns": n,
            "spectral_radius": r,
            "verdict": verdict(r),
        }));
    }
    // the full set by power iteration (seeded): the estimate of a neutral
    // mode is biased up by O(1/steps), so a growing mode is one whose
    // excess does not fall by half from 1000 to 2000 steps
    let [e1, e2] = tsph_io::any::amplification(sc, file, &[1000, 2000], 1)?[..] else {
        unreachable!("two iteration counts, two estimates")
    };
    let mut out = serde_json::json!({
        "set": "the scene's own",
        "unknowns": n,
        "power_iteration": {
            "steps_1000": e1,
            "steps_2000": e2,
            "verdict": if !e2.is_finite() {
                "a growing mode (the step is not finite)"
            } else if e2 <= 1.0 + 1e-6 || e2 - 1.0 <= 0.75 * (e1 - 1.0) {
                "no growing mode seen (an excess over 1 that halves with twice the steps is the estimate's bias)"
            } else {
                "inconclusive: a growing mode, or a neutral mode slower than the window (whose estimate does not halve); see the reduced set"
            },
        },
    });
    // a lattice of the same box and closures with fewer particles: the same
    // h/Δx and C unless the scene fixes h or Δt in metres or seconds
    match &sc.geometry {
        tsph_io::scene::Geometry::Lattice(l)
            if sc.discretisation.smoothing_length.is_none()
                && sc.discretisation.time_step.is_none() =>
        {
            // every axis's intervals scaled by the same factor (at least 2
            // intervals), so the spacings keep their ratios to rounding
            let per = n / solver.real_particles();
            let mut f = 1.0;
            let mut counts = l.real_counts.clone();
            while counts.iter().product::<usize>() * per > STABILITY_UNKNOWNS && f > 1e-3 {
                f *= 0.97;
                counts = l
                    .real_counts
                    .iter()
                    .map(|&c| (((c - 1) as f64 * f).round() as usize).max(2).min(c - 1) + 1)
                    .collect();
            }
            let mut reduced = sc.clone();
            if let tsph_io::scene::Geometry::Lattice(r) = &mut reduced.geometry {
                r.real_counts = counts.clone();
            }
            let (r, m) = radius(&reduced)?;
            out["reduced"] = serde_json::json!({
                "real_counts": counts,
                "unknowns": m,
                "spectral_radius": r,
                "verdict": verdict(r),
            });
        }
        _ => {
            out["reduced"] = serde_json::json!(
                "not built: the geometry is a point set, or h or Δt is given in metres or seconds"
            );
        }
    }
    Ok(out)
}

/// `tsph check`: the scene's discretisation in `f64` (whatever its
/// precision), with `--stability` and `--ranks`.
fn check(
    sc: &tsph_io::Scene,
    file: &std::path::Path,
    with_stability: bool,
    ranks: Option<(usize, tsph_core::decomposition::Decomposition)>,
) -> anyhow::Result<serde_json::Value> {
    let built = tsph_io::build_solver(sc, file, tsph_core::Precision::F64)?;
    let solver = built.solver.as_ref();
    let steps = solver.step_count(built.end_time, built.max_steps, file)?;
    let mut report = serde_json::json!({
        "scene": sc.name,
        "real_particles": solver.real_particles(),
        "virtual_particles": solver.virtual_particles(),
        "dt": solver.dt(),
        "steps": steps,
        "smoothing_length": solver.smoothing_length(),
        "wave_speed": solver.wave_speed(),
        "courant": solver.courant(),
        "courant_limit": solver.courant_limit(),
        "pairs": solver.pairs(),
    });
    if with_stability {
        report["stability"] = stability(sc, file, solver)?;
    }
    if let Some((ranks, how)) = ranks {
        report["decomposition"] = decomposition(solver, ranks, how);
    }
    Ok(report)
}

/// `tsph check --ranks N [--decomposition slabs|rcb]`: each rank's block, halo and the bytes of its
/// two halo messages per step (8-byte values), as a distributed run plans
/// them ([`tsph_core::Solver::partition`]).
fn decomposition(
    solver: &dyn tsph_io::SceneSolver,
    ranks: usize,
    how: tsph_core::decomposition::Decomposition,
) -> serde_json::Value {
    let (wr, wv) = solver.halo_widths();
    let plans = solver.partition_as(ranks, how);
    let per_rank: Vec<serde_json::Value> = plans
        .iter()
        .map(|p| {
            let (hr, hv) = p.halo_counts();
            let sent: usize = p.real_send.iter().map(Vec::len).sum::<usize>() * wr
                + p.virt_send.iter().map(Vec::len).sum::<usize>() * wv;
            serde_json::json!({
                "rank": p.rank,
                "real_particles": p.real().len(),
                "real_runs": p.real().runs().len(),
                "virtual_particles": p.virt().len(),
                "real_halo": hr,
                "virtual_halo": hv,
                "neighbours": p.neighbours(),
                "bytes_received_per_step": 8 * (hr * wr + hv * wv),
                "bytes_sent_per_step": 8 * sent,
            })
        })
        .collect();
    serde_json::json!({
        "ranks": ranks,
        "blocks": match how {
            tsph_core::decomposition::Decomposition::Slabs => format!(
                "slabs along {} (the longest axis), each set balanced by particle count",
                ["x", "y", "z"][solver.cut_axis()]
            ),
            tsph_core::decomposition::Decomposition::Rcb => "recursive coordinate bisection (each block halved along its longest axis), each set balanced by particle count".to_string(),
        },
        "values_per_real_halo_particle": wr,
        "values_per_virtual_halo_particle": wv,
        "per_rank": per_rank,
    })
}

/// Prints an error as one paragraph and returns the exit code: 3 for an
/// unstable run, 4 for a suspect one (energy account failed), 130 for an
/// interrupted one, 1 otherwise.
pub fn report(e: &anyhow::Error) -> i32 {
    let mut msg = e.to_string();
    for cause in e.chain().skip(1) {
        msg.push_str(": ");
        msg.push_str(&cause.to_string());
    }
    // the ranks of a distributed run meet the same errors: rank 0 tells,
    // and a rank whose own write failed tells its own
    if world().0 == 0 || !met_by_every_rank(e) {
        eprintln!("tsph: error: {msg}");
    }
    match e.downcast_ref::<tsph_io::RunError>() {
        Some(tsph_io::RunError::Unstable { .. }) => 3,
        Some(tsph_io::RunError::Suspect { .. }) => 4,
        Some(tsph_io::RunError::Interrupted { .. }) => 130,
        _ => 1,
    }
}

/// Whether every rank of a distributed run meets error `e` at the same
/// point, so that each can finalise MPI and exit with its code: the scene
/// and setup errors (every rank reads the same scene), a refused output
/// folder (agreed), an instability, a suspect account, an interruption
/// (decided on reduced or agreed values). A write that failed is one
/// rank's alone (rank 0 writes every output but the pieces of frames in
/// pieces, which each rank writes): the others, waiting in the next
/// exchange, are stopped with `MPI_Abort` instead.
pub fn met_by_every_rank(e: &anyhow::Error) -> bool {
    !matches!(
        e.downcast_ref::<tsph_io::RunError>(),
        Some(tsph_io::RunError::Output { .. })
    )
}
