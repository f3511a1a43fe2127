//! `tsph bench`: the throughput of the time step at chosen sizes, against
//! the memory bandwidth measured in the same run.
//!
//! For each size it builds the problem (a shipped-like scene scaled to the
//! requested number of real particles, or the user's scene), times the
//! setup, warms the step up, and times repeated samples of steps on every
//! requested thread count (the median is reported, with the least and the
//! largest). It counts the bytes one step moves from the arrays it streams
//! ([`tsph_core::Solver::step_traffic`]) and divides them by the bandwidth
//! of a STREAM-like triad timed on the same thread count just before, so
//! that `time_over_bound` is the step's time over the least time its
//! traffic can take on this machine (1 = memory-bound).

use rayon::prelude::*;
use serde_json::{Value, json};
use std::path::{Path, PathBuf};
use std::time::Instant;
use tsph_io::SceneSolver;

/// The options of `tsph bench`.
#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    /// The dimension of the built-in problem: 1 (the paper's bar, driven
    /// at one end, fixed at the other), 2 (a plane-strain strip 2 m × 1 m
    /// pulled at both ends, free sides, h/Δx 1.2, C 0.5) or 3 (a block
    /// 1 × 2 × 1 m pulled at both ends, free sides, the tensor-product
    /// kernel at h/Δx 0.9, C 0.8).
    #[arg(long, default_value_t = 2, conflicts_with = "scene")]
    pub dimension: usize,
    /// Bench this scene instead (its lattice scaled to each size, every
    /// axis's intervals by the same factor).
    #[arg(long)]
    pub scene: Option<PathBuf>,
    /// Overrides of the scene, as for `tsph run` (`PATH=VALUE`).
    #[arg(long = "set", value_name = "PATH=VALUE")]
    pub overrides: Vec<String>,
    /// Real particle counts, comma separated (`1e4,1e5,1e6`); each is met
    /// to within the rounding of the lattice's counts.
    #[arg(long, value_delimiter = ',', default_value = "1e4,1e5")]
    pub particles: Vec<String>,
    /// The built-in problem with the shear band's viscoplastic material
    /// and discretisation (Perzyna, local return mapping, hourglass control
    /// 0.1 with the midpoint displacement), pulled hard enough to yield.
    #[arg(long, conflicts_with = "scene")]
    pub viscoplastic: bool,
    /// Thread counts to time, comma separated (default: 1 and every core).
    /// The first and the last give the speed-up.
    #[arg(long, value_delimiter = ',')]
    pub threads: Vec<usize>,
    /// The float type of the run (`f64` or `f32`).
    #[arg(long, default_value = "f64")]
    pub precision: String,
    /// Timed samples per size and thread count (3..=101; the median is
    /// reported).
    #[arg(long, default_value_t = 9)]
    pub samples: usize,
    /// The least wall time of one sample (s, 0.01..=10): a sample is as
    /// many steps as fill it.
    #[arg(long, default_value_t = 0.2)]
    pub sample_time: f64,
    /// Write the report (JSON) to this file as well as printing the table;
    /// without it the JSON goes to standard output and the table to
    /// standard error.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Replace an existing `--out` file.
    #[arg(long)]
    pub force: bool,
    /// The zlib level of the timed frame, as `tsph run --frame-compression`
    /// (0 stored … 9 smallest; default 6).
    #[arg(long, value_name = "0-9", value_parser = clap::value_parser!(u32).range(0..=9))]
    pub frame_compression: Option<u32>,
}

/// The built-in problem of `dimension` (a scene document).
fn problem(dimension: usize, viscoplastic: bool) -> anyhow::Result<Value> {
    let (stress_state, min, max, counts, discretisation, boundaries): (_, Value, Value, _, _, _) =
        match dimension {
            1 => (
                "uniaxial_stress",
                json!([0.0]),
                json!([1.0]),
                vec![100usize],
                json!({"smoothing_ratio": 0.9, "courant": 0.8}),
                json!([
                    {"name": "driven", "select": {"side": "x_min"},
                     "conditions": [{"velocity": {"component": "x", "value": {"constant": 1.0}}}]},
                    {"name": "wall", "select": {"side": "x_max"}, "conditions": [{"fixed": {}}]}
                ]),
            ),
            2 => (
                "plane_strain",
                json!([0.0, 0.0]),
                json!([2.0, 1.0]),
                vec![101, 51],
                json!({"smoothing_ratio": 1.2, "courant": 0.5}),
                json!([
                    {"name": "left_grip", "select": {"side": "x_min"},
                     "conditions": [{"symmetry": {"velocity": {"constant": -1.0}}}]},
                    {"name": "right_grip", "select": {"side": "x_max"},
                     "conditions": [{"symmetry": {"velocity": {"constant": 1.0}}}]},
                    {"name": "bottom", "select": {"side": "y_min"}, "conditions": [{"traction_free": {}}]},
                    {"name": "top", "select": {"side": "y_max"}, "conditions": [{"traction_free": {}}]}
                ]),
            ),
            3 => (
                "three_d",
                json!([0.0, 0.0, 0.0]),
                json!([1.0, 2.0, 1.0]),
                vec![11, 21, 11],
                json!({"smoothing_ratio": 0.9, "courant": 0.8, "kernel": "tensor_product"}),
                json!([
                    {"name": "bottom_grip", "select": {"side": "y_min"},
                     "conditions": [{"symmetry": {"velocity": {"constant": -1.0}}}]},
                    {"name": "top_grip", "select": {"side": "y_max"},
                     "conditions": [{"symmetry": {"velocity": {"constant": 1.0}}}]},
                    {"name": "x_min", "select": {"side": "x_min"}, "conditions": [{"traction_free": {}}]},
                    {"name": "x_max", "select": {"side": "x_max"}, "conditions": [{"traction_free": {}}]},
                    {"name": "z_min", "select": {"side": "z_min"}, "conditions": [{"traction_free": {}}]},
                    {"name": "z_max", "select": {"side": "z_max"}, "conditions": [{"traction_free": {}}]}
                ]),
            ),
            d => anyhow::bail!("--dimension {d} is not allowed: must be 1, 2 or 3"),
        };
    let mut doc = json!({
        "name": format!("bench-{dimension}d-{}", if viscoplastic { "viscoplastic" } else { "elastic" }),
        "dimension": dimension,
        "geometry": {"lattice": {"min": min, "max": max, "real_counts": counts}},
        "material": {"density": 2000.0, "elastic": {"youngs_modulus": 8e7, "poisson_ratio": if dimension == 1 { 0.0 } else { 0.3 }}},
        "stress_state": stress_state,
        "discretisation": discretisation,
        "time": {"end": 1.0},
        "boundaries": boundaries,
    });
    if viscoplastic {
        doc["material"]["viscoplastic"] = if dimension == 1 {
            json!({"yield_stress": 4e5, "hardening_modulus": -8e6, "fluidity": 1.0, "exponent": 0.0})
        } else {
            json!({"yield_stress": 5e5, "hardening_modulus": -8e6, "fluidity": 25.0,
                   "exponent": 1.0, "yield_floor_ratio": 0.1})
        };
        if dimension > 1 {
            let d = &mut doc["discretisation"];
            d["source_update"] = json!("local");
            d["hourglass"] = json!(0.1);
            d["displacement_update"] = json!("midpoint");
        }
    }
    Ok(doc)
}

/// `count` parsed from `1e5`, `100000` or `100_000`.
fn parse_count(s: &str) -> anyhow::Result<usize> {
    let t = s.trim().replace('_', "");
    let v: f64 = t
        .parse()
        .map_err(|_| anyhow::anyhow!("--particles {s:?} is not a number"))?;
    if !(2.0..=1e9).contains(&v) {
        anyhow::bail!("--particles {s}: must lie in 2..=1e9");
    }
    Ok(v.round() as usize)
}

/// The lattice counts of `base` with every axis's intervals scaled by one
/// factor so that their product is as close to `target` as the rounding
/// allows (each axis at least 2 particles).
fn scaled_counts(base: &[usize], target: usize) -> Vec<usize> {
    let d = base.len() as f64;
    let intervals: f64 = base.iter().map(|&c| (c - 1).max(1) as f64).product();
    let counts_of = |f: f64| -> Vec<usize> {
        base.iter()
            .map(|&c| ((((c - 1).max(1)) as f64 * f).round() as usize).max(1) + 1)
            .collect()
    };
    let mut f = (target as f64 / intervals).powf(1.0 / d);
    let mut best = counts_of(f);
    // a few corrections of the factor: the product of rounded counts
    for _ in 0..50 {
        let n: usize = best.iter().product();
        if n == target {
            break;
        }
        f *= (target as f64 / n as f64).powf(1.0 / d).clamp(0.9, 1.1);
        let next = counts_of(f);
        let m: usize = next.iter().product();
        if m.abs_diff(target) < n.abs_diff(target) {
            best = next;
        }
    }
    best
}

/// A STREAM triad `a = b + s c` over arrays of `n` f64 on the current
/// thread pool: the best bandwidth of `repeats` (bytes/s, counting
/// `3 × 8 n` bytes per triad as STREAM does).
fn triad(a: &mut [f64], b: &[f64], c: &[f64], repeats: usize) -> f64 {
    const CHUNK: usize = 1 << 14;
    let s = 3.0;
    let mut best = f64::INFINITY;
    for _ in 0..repeats {
        let t = Instant::now();
        a.par_chunks_mut(CHUNK)
            .zip(b.par_chunks(CHUNK))
            .zip(c.par_chunks(CHUNK))
            .for_each(|((a, b), c)| {
                for i in 0..a.len() {
                    a[i] = b[i] + s * c[i];
                }
            });
        best = best.min(t.elapsed().as_secs_f64());
    }
    std::hint::black_box(&a[a.len() / 2]);
    (3 * 8 * a.len()) as f64 / best
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// What one size measures, apart from the per-thread timings.
struct Sized {
    solver: Box<dyn SceneSolver>,
    setup_s: f64,
    counts: Vec<usize>,
}

fn build(
    sc: &tsph_io::Scene,
    file: &Path,
    precision: tsph_core::Precision,
) -> anyhow::Result<Sized> {
    let counts = match &sc.geometry {
        tsph_io::scene::Geometry::Lattice(l) => l.real_counts.clone(),
        _ => vec![],
    };
    let t = Instant::now();
    let solver = tsph_io::build_solver(sc, file, precision)?.solver;
    Ok(Sized {
        solver,
        setup_s: t.elapsed().as_secs_f64(),
        counts,
    })
}

/// The seconds per step of each stage over a bench's samples
/// (`tsph_core::StageTimes::per_step`).
type StageSeconds = Vec<(&'static str, f64)>;

/// Times steps of `solver` on the current pool: warm-up, then `samples`
/// samples of as many steps as fill `sample_time`. Per-step seconds of
/// every sample, the steps per sample, the mean seconds per step of
/// each stage over the samples, and the median seconds of a read of the
/// energy account after a step (`samples` more steps, each read once):
/// what a run that writes a history row every step (`probe_every` 1)
/// pays besides the step, the hourglass control's stored energy.
fn time_steps(
    solver: &mut dyn SceneSolver,
    samples: usize,
    sample_time: f64,
) -> anyhow::Result<(Vec<f64>, u64, StageSeconds, f64)> {
    let step = |s: &mut dyn SceneSolver| -> anyhow::Result<()> {
        s.step().map_err(|e| {
            anyhow::anyhow!("the bench problem went unstable at step {}: {e}", s.steps())
        })
    };
    // warm-up: at least 3 steps and a tenth of a sample
    let t = Instant::now();
    let mut warm = 0u64;
    while warm < 3 || t.elapsed().as_secs_f64() < 0.1 * sample_time {
        step(solver)?;
        warm += 1;
    }
    let per = t.elapsed().as_secs_f64() / warm as f64;
    let k = ((sample_time / per).ceil() as u64).clamp(1, 1_000_000);
    let mut out = Vec::with_capacity(samples);
    solver.time_stages(true);
    for _ in 0..samples {
        let t = Instant::now();
        for _ in 0..k {
            step(solver)?;
        }
        out.push(t.elapsed().as_secs_f64() / k as f64);
    }
    let stages = solver.stage_seconds();
    solver.time_stages(false);
    let mut read = Vec::with_capacity(samples);
    for _ in 0..samples {
        step(solver)?;
        let t = Instant::now();
        std::hint::black_box(solver.energy());
        read.push(t.elapsed().as_secs_f64());
    }
    Ok((out, k, stages, median(&mut read)))
}

fn bench_size(
    sc: &tsph_io::Scene,
    file: &Path,
    precision: tsph_core::Precision,
    requested: usize,
    pools: &[(usize, rayon::ThreadPool)],
    triads: &[f64],
    args: &BenchArgs,
) -> anyhow::Result<Value> {
    let rss0 = tsph_io::run::resident_bytes();
    tsph_io::run::reset_peak_resident();
    let last = pools.len() - 1;
    let Sized {
        mut solver,
        setup_s,
        counts,
    } = pools[last].1.install(|| build(sc, file, precision))?;
    let (nr, nv) = (solver.real_particles(), solver.virtual_particles());
    let traffic = solver.step_traffic();
    let bytes = traffic.total() as f64;
    let pairs = solver.pairs();
    let mut per_thread = Vec::new();
    let mut medians = Vec::new();
    for (k, (n, pool)) in pools.iter().enumerate() {
        let (mut t, steps_per_sample, stage_s, read_s) =
            pool.install(|| time_steps(solver.as_mut(), args.samples, args.sample_time))?;
        // each stage in the step's order: its time per real particle and
        // its bytes (`Solver::step_traffic`) over that time
        let by_stage: Vec<Value> = stage_s
            .iter()
            .map(|&(name, s)| {
                let b = traffic.stage(name) as f64;
                let rate = if s > 0.0 && b > 0.0 { json!(b / s) } else { Value::Null };
                json!({"stage": name, "ns_per_real_particle": s / nr as f64 * 1e9, "bytes_per_s": rate})
            })
            .collect();
        let (lo, hi) = (
            t.iter().cloned().fold(f64::INFINITY, f64::min),
            t.iter().cloned().fold(0.0, f64::max),
        );
        let med = median(&mut t);
        medians.push(med);
        let bound = bytes / triads[k];
        per_thread.push(json!({
            "threads": n,
            "step_s": {"median": med, "min": lo, "max": hi},
            "samples": args.samples,
            "steps_per_sample": steps_per_sample,
            "real_particle_steps_per_s": nr as f64 / med,
            "triad_bytes_per_s": triads[k],
            "bandwidth_bound_s": bound,
            "time_over_bound": med / bound,
            "by_stage": by_stage,
            "account_read_ns_per_real_particle": read_s / nr as f64 * 1e9,
        }));
    }
    let level = crate::frame_level(args.frame_compression);
    let frame = pools[last]
        .1
        .install(|| time_frame(solver.as_ref(), sc, level))?;
    let rss1 = tsph_io::run::resident_bytes();
    let peak = tsph_io::run::peak_resident_bytes();
    let per = |b: Option<f64>| b.map_or(Value::Null, |b| json!(b / nr as f64));
    let stages: serde_json::Map<String, Value> = traffic
        .stages()
        .into_iter()
        .map(|s| (s.to_string(), json!(traffic.stage(s) as f64 / nr as f64)))
        .collect();
    Ok(json!({
        "requested": requested,
        "real_counts": counts,
        "real_particles": nr,
        "virtual_particles": nv,
        "pairs_per_real_particle": pairs as f64 / nr as f64,
        "dt_s": solver.dt(),
        "row_patterns": solver.row_patterns(),
        "hourglass_patterns": solver.hourglass_patterns(),
        "setup_s": setup_s,
        "setup_s_per_real_particle": setup_s / nr as f64,
        "setup_threads": pools[last].0,
        "bytes_per_step_per_real_particle": {
            "total": bytes / nr as f64,
            "read": traffic.read() as f64 / nr as f64,
            "written": traffic.written() as f64 / nr as f64,
            "by_stage": stages,
        },
        "resident_bytes_per_real_particle": per(rss0.zip(rss1).map(|(a, b)| b - a)),
        "peak_resident_bytes_per_real_particle": per(rss0.zip(peak).map(|(a, b)| b - a)),
        "threads": per_thread,
        "speedup": medians[0] / medians[last],
        "frame": frame,
    }))
}

/// Times writing frames of `solver`'s state as a run writes them (the
/// model of the point fields, then the zlib-compressed `.vtu` encoded
/// into the file an array at a time, synced to disk and renamed in the
/// system's temporary folder, then removed) with one
/// [`tsph_io::vtu::FrameWriter`], on the current pool: the first frame
/// (which encodes the points and cells) on its own, then the median of
/// each part and of the whole of three more (a run's every later frame),
/// the file's size, and the whole per real particle.
fn time_frame(
    solver: &dyn SceneSolver,
    sc: &tsph_io::Scene,
    level: tsph_io::vtu::Level,
) -> anyhow::Result<Value> {
    let path = std::env::temp_dir().join(format!("tsph-bench-frame-{}.vtu", std::process::id()));
    let (mut model, mut write, mut total) = (vec![], vec![], vec![]);
    let mut size = 0;
    let mut writer = tsph_io::vtu::FrameWriter::new(level);
    let mut first = 0.0;
    for k in 0..4 {
        let t0 = Instant::now();
        let vtk = solver.frame_model(&sc.name, tsph_io::output::FrameCells::of(sc));
        let t1 = Instant::now();
        writer.write_file(&vtk, &path)?;
        let t2 = Instant::now();
        size = std::fs::metadata(&path)?.len();
        if k == 0 {
            first = (t2 - t0).as_secs_f64();
            continue;
        }
        model.push((t1 - t0).as_secs_f64());
        write.push((t2 - t1).as_secs_f64());
        total.push((t2 - t0).as_secs_f64());
    }
    // best effort: a left-over temporary file is harmless
    let _ = std::fs::remove_file(&path);
    let nr = solver.real_particles() as f64;
    let med = median(&mut total);
    Ok(json!({
        "samples": 3,
        "zlib_level": level.get(),
        "first_s": first,
        "total_s": med,
        "model_s": median(&mut model),
        "write_s": median(&mut write),
        "bytes": size,
        "s_per_real_particle": med / nr,
    }))
}

/// The bench problem or the user's scene, with its file name for messages.
fn scene_of(args: &BenchArgs) -> anyhow::Result<(tsph_io::Scene, PathBuf)> {
    match &args.scene {
        Some(p) => Ok((tsph_io::load(p, &args.overrides)?, p.clone())),
        None => {
            let doc = problem(args.dimension, args.viscoplastic)?;
            let name = PathBuf::from(format!("<built-in {}D problem>", args.dimension));
            let text = serde_json::to_string(&doc)?;
            Ok((tsph_io::parse(&text, &name, &args.overrides)?, name))
        }
    }
}

/// Runs `tsph bench`.
pub fn bench(args: &BenchArgs) -> anyhow::Result<()> {
    if !(3..=101).contains(&args.samples) {
        anyhow::bail!("--samples {}: must lie in 3..=101", args.samples);
    }
    if !(0.01..=10.0).contains(&args.sample_time) {
        anyhow::bail!(
            "--sample-time {}: must lie in 0.01..=10 s",
            args.sample_time
        );
    }
    let precision = match args.precision.as_str() {
        "f64" => tsph_core::Precision::F64,
        "f32" => tsph_core::Precision::F32,
        p => anyhow::bail!("--precision {p:?} is not allowed: must be \"f64\" or \"f32\""),
    };
    if let Some(out) = &args.out
        && out.exists()
        && !args.force
    {
        anyhow::bail!(
            "{}: the file exists; give --force to replace it",
            out.display()
        );
    }
    let sizes = args
        .particles
        .iter()
        .map(|s| parse_count(s))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let cores = std::thread::available_parallelism().map_or(1, |c| c.get());
    let threads = if args.threads.is_empty() {
        if cores > 1 { vec![1, cores] } else { vec![1] }
    } else {
        args.threads.clone()
    };
    let most = (16 * cores).max(64);
    if let Some(&bad) = threads.iter().find(|&&n| n == 0 || n > most) {
        anyhow::bail!("--threads {bad} is not allowed: must lie in 1..={most}");
    }
    let pools = threads
        .iter()
        .map(|&n| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build()
                .map(|p| (n, p))
                .map_err(|e| anyhow::anyhow!("cannot start {n} threads: {e}"))
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let (base, file) = scene_of(args)?;
    let base_counts = match &base.geometry {
        tsph_io::scene::Geometry::Lattice(l)
            if base.discretisation.smoothing_length.is_none()
                && base.discretisation.time_step.is_none() =>
        {
            l.real_counts.clone()
        }
        _ => anyhow::bail!(
            "{}: only a lattice scene whose h and Δt follow its spacing (no `discretisation.smoothing_length` or `time_step`) can be scaled to the bench sizes",
            file.display()
        ),
    };
    // the triad: arrays of 2^24 f64 (128 MiB each, 4 × a 32 MiB cache)
    let n = 1usize << 24;
    let (mut a, b, c) = (vec![0.0; n], vec![1.0; n], vec![2.0; n]);
    let triads: Vec<f64> = pools
        .iter()
        .map(|(_, p)| p.install(|| triad(&mut a, &b, &c, 5)))
        .collect();
    drop((a, b, c));
    let mut rows = Vec::new();
    for &target in &sizes {
        let mut sc = base.clone();
        let counts = scaled_counts(&base_counts, target);
        if let tsph_io::scene::Geometry::Lattice(l) = &mut sc.geometry {
            l.real_counts = counts;
        }
        let row = bench_size(&sc, &file, precision, target, &pools, &triads, args)?;
        eprintln!("{}", table_row(&row));
        rows.push(row);
    }
    let report = json!({
        "problem": base.name,
        "scene": file.display().to_string(),
        "dimension": base.dimension,
        "precision": args.precision,
        "machine": machine(cores),
        // the copy of the hot stages the step ran (`TSPH_ISA=portable`
        // for the baseline one; tsph_core::isa)
        "isa": tsph_core::isa::isa().name(),
        "triad_bytes_per_s": pools.iter().zip(&triads).map(|((n, _), t)| json!({"threads": n, "bytes_per_s": t})).collect::<Vec<_>>(),
        "sizes": rows,
    });
    let text = serde_json::to_string_pretty(&report)? + "\n";
    match &args.out {
        Some(out) => {
            let tmp = out.with_extension("json.partial");
            std::fs::write(&tmp, &text)
                .map_err(|e| anyhow::anyhow!("{}: cannot write: {e}", tmp.display()))?;
            std::fs::rename(&tmp, out)
                .map_err(|e| anyhow::anyhow!("{}: cannot write: {e}", out.display()))?;
        }
        None => print!("{text}"),
    }
    Ok(())
}

/// What the report says of the machine: cores and the processor's name.
fn machine(cores: usize) -> Value {
    let model = std::fs::read_to_string("/proc/cpuinfo").ok().and_then(|s| {
        s.lines()
            .find(|l| l.starts_with("model name"))
            .and_then(|l| l.split(':').nth(1))
            .map(|m| m.trim().to_string())
    });
    json!({"cores": cores, "processor": model})
}

/// One line of the table printed per size.
fn table_row(row: &Value) -> String {
    let mut s = format!(
        "{:>9} real particles: setup {:.2} µs/particle, {:.0} B/particle-step, resident {:.0} B/particle",
        row["real_particles"],
        row["setup_s_per_real_particle"]
            .as_f64()
            .unwrap_or(f64::NAN)
            * 1e6,
        row["bytes_per_step_per_real_particle"]["total"]
            .as_f64()
            .unwrap_or(f64::NAN),
        row["resident_bytes_per_real_particle"]
            .as_f64()
            .unwrap_or(f64::NAN),
    );
    for t in row["threads"].as_array().into_iter().flatten() {
        s.push_str(&format!(
            "\n          {} thread(s): {:.2} M particle-steps/s, {:.2} × the bandwidth bound",
            t["threads"],
            t["real_particle_steps_per_s"].as_f64().unwrap_or(f64::NAN) / 1e6,
            t["time_over_bound"].as_f64().unwrap_or(f64::NAN),
        ));
    }
    // the stages of the last thread count, in ns per real particle
    if let Some(stages) = row["threads"]
        .as_array()
        .and_then(|t| t.last())
        .and_then(|t| t["by_stage"].as_array())
    {
        let parts: Vec<String> = stages
            .iter()
            .map(|v| {
                let ns = v["ns_per_real_particle"].as_f64().unwrap_or(f64::NAN);
                format!("{} {ns:.0}", v["stage"].as_str().unwrap_or("?"))
            })
            .collect();
        s.push_str(&format!(
            "\n          ns per particle-step: {}",
            parts.join(", ")
        ));
    }
    if let Some(t) = row["threads"].as_array().and_then(|t| t.last()) {
        s.push_str(&format!(
            "\n          the energy account read after a step: {:.1} ns per particle",
            t["account_read_ns_per_real_particle"]
                .as_f64()
                .unwrap_or(f64::NAN)
        ));
    }
    s.push_str(&format!(
        "\n          speed-up {:.2}; one frame {:.3} s ({:.1} MB, {:.2} µs/particle)",
        row["speedup"].as_f64().unwrap_or(f64::NAN),
        row["frame"]["total_s"].as_f64().unwrap_or(f64::NAN),
        row["frame"]["bytes"].as_f64().unwrap_or(f64::NAN) / 1e6,
        row["frame"]["s_per_real_particle"]
            .as_f64()
            .unwrap_or(f64::NAN)
            * 1e6,
    ));
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_counts_keep_the_aspect_and_meet_the_size() {
        let c = scaled_counts(&[101, 51], 100_000);
        let n: usize = c.iter().product();
        assert!((n as f64 / 1e5 - 1.0).abs() < 0.01, "{c:?}");
        assert!(((c[0] - 1) as f64 / (c[1] - 1) as f64 - 2.0).abs() < 0.02);
        assert_eq!(scaled_counts(&[100], 1000), vec![1000]);
        assert_eq!(parse_count("1e5").ok(), Some(100_000));
        assert!(parse_count("1").is_err() && parse_count("x").is_err());
    }

    #[test]
    fn median_of_odd_and_even() {
        assert_eq!(median(&mut [3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&mut [4.0, 1.0, 2.0, 3.0]), 2.5);
    }
}
