//! `tsph-validate COMMAND --out DIR [--levels N,N,...]`: the paper's
//! figures and tables, each as PNG and SVG plus a Markdown report.
//!
//! * `bar`: Fig. 1, σ(x = L, t) from TSPH against eq. 25, and the bar
//!   metrics at each resolution (default 50,100,200,400 real particles);
//! * `baselines`: Fig. 2, the same bar by FEM with Newmark and by FEM with
//!   the two-step Taylor–Galerkin scheme, and the comparison table of TSPH,
//!   the two FEM baselines and classical SPH at equal numbers of unknowns
//!   (default 50,200);
//! * `cantilever`: Fig. 3, the tip deflection against the number of real
//!   particles with the analytic line, and `cantilever.csv` /
//!   `cantilever.json` with one row per level. A level is `R` (the paper's
//!   3 × 21 refined uniformly to R rows: 3 × 21, 5 × 41, 9 × 81, 17 × 161)
//!   or `RxC` (R rows by C columns); default `3,5,9`. `--set PATH=VALUE`
//!   (repeatable) overrides a value of the cantilever scene at every level,
//!   e.g. `--set discretisation.kernel=tensor_product`;
//! * `shear-band`: Fig. 5, the equivalent viscoplastic strain on the
//!   reference and on the deformed configuration, with the band statistics
//!   and the energy account;
//! * `courant-limits`: the largest stable Courant number of the 1D
//!   elastic scheme against h/Δx, the von Neumann prediction beside the
//!   bars' measured limits (`courant-limits.csv`, `fig-courant-limits`);
//!   `--quick` takes three ratios;
//! * `all`: the four figures above into one report; `--quick` takes coarse levels
//!   (bar 50,100; baselines 50; cantilever 3 rows to 0.2 s, not at rest;
//!   shear band to 12 ms), as the CI test does.
//!
//! `cargo run --release -p tsph-validation --bin tsph-validate -- all --out out/validation`

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use tsph_validation::bar::run_bar;
use tsph_validation::baselines::{BarProblem, Method};
use tsph_validation::cantilever::{Level, study};
use tsph_validation::figures::{Curve, line_plot};
use tsph_validation::{analytic::Bar, scene};

fn main() {
    // the global pool built on this thread, so that the cases' time loops
    // run inside it: no hand-off to the pool per parallel loop or step
    // (tsph_core::on_pool; `tsph` does the same)
    if let Err(e) = rayon::ThreadPoolBuilder::new()
        .use_current_thread()
        .build_global()
    {
        eprintln!("tsph-validate: error: cannot start the worker threads: {e}");
        std::process::exit(1);
    }
    if let Err(e) = run() {
        eprintln!("tsph-validate: error: {e:#}");
        std::process::exit(1);
    }
}

const USAGE: &str = "usage: tsph-validate bar|baselines|cantilever|shear-band|courant-limits|all --out DIR [--levels N,N,...] [--quick] [--set PATH=VALUE]... (cantilever levels: R or RxC, e.g. 3,5,9 or 9x21,17x21; --set: the cantilever scene), or tsph-validate study STUDY.json --out DIR [--quick] [--force] [-q]";

/// `tsph-validate study STUDY.json --out DIR [--quick] [--force] [-q]`:
/// runs a study file (`tsph_validation::study`); `--quick` takes the first
/// two values of each axis, `--force` runs again the cases `DIR/study.json`
/// already holds, `-q` hides the progress bar.
fn study_command(args: &[String]) -> anyhow::Result<()> {
    let mut file = None;
    let mut out = None;
    let mut options = tsph_validation::study::RunOptions::default();
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--out" => out = it.next().map(PathBuf::from),
            "--quick" => options.quick = true,
            "--force" => options.force = true,
            "-q" | "--quiet" => options.quiet = true,
            f if !f.starts_with('-') && file.is_none() => file = Some(PathBuf::from(f)),
            other => anyhow::bail!("study: unexpected argument `{other}` ({USAGE})"),
        }
    }
    let (Some(file), Some(out)) = (file, out) else {
        anyhow::bail!("{USAGE}");
    };
    let r = tsph_validation::study::run(&file, &out, options)?;
    let measured = r.rows.iter().filter(|r| r.error.is_some()).count();
    println!(
        "wrote {} ({} rows, {measured} measured, {} on the Pareto front)",
        out.display(),
        r.rows.len(),
        r.rows.iter().filter(|r| r.pareto).count()
    );
    Ok(())
}

fn run() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let cmd = args.first().map(String::as_str).unwrap_or("");
    if cmd == "study" {
        return study_command(&args[1..]);
    }
    let value = |flag: &str| -> Option<&String> {
        args.iter()
            .position(|a| a == flag)
            .and_then(|k| args.get(k + 1))
    };
    let out = PathBuf::from(value("--out").ok_or_else(|| anyhow::anyhow!("{USAGE}"))?);
    let levels_arg = value("--levels");
    let levels = || -> anyhow::Result<Option<Vec<usize>>> {
        levels_arg
            .map(|s| s.split(',').map(|x| x.trim().parse()).collect())
            .transpose()
            .map_err(|e| anyhow::anyhow!("--levels: {e} ({USAGE})"))
    };
    let cantilever_levels = || -> anyhow::Result<Vec<Level>> {
        levels_arg
            .map(|s| {
                s.split(',')
                    .map(Level::parse)
                    .collect::<Result<Vec<_>, _>>()
            })
            .transpose()
            .map_err(|e| anyhow::anyhow!("--levels: {e} ({USAGE})"))
            .map(|l| l.unwrap_or_else(|| [3, 5, 9].map(Level::uniform).to_vec()))
    };
    let quick = args.iter().any(|a| a == "--quick");
    let sets: Vec<String> = args
        .windows(2)
        .filter(|w| w[0] == "--set")
        .map(|w| w[1].clone())
        .collect();
    std::fs::create_dir_all(&out)?;
    let mut report = String::from("# tsph validation\n\n");
    match cmd {
        "bar" => bar(
            &out,
            &levels()?.unwrap_or(vec![50, 100, 200, 400]),
            &mut report,
        )?,
        "baselines" => baselines(&out, &levels()?.unwrap_or(vec![50, 200]), &mut report)?,
        "cantilever" => cantilever(
            &out,
            &cantilever_levels()?,
            quick.then_some(0.2),
            &sets,
            &mut report,
        )?,
        "shear-band" => shear_band(&out, quick, &mut report)?,
        "courant-limits" => courant_limits(&out, quick, &mut report)?,
        "all" if quick => {
            bar(&out, &[50, 100], &mut report)?;
            baselines(&out, &[50], &mut report)?;
            cantilever(&out, &[Level::uniform(3)], Some(0.2), &sets, &mut report)?;
            shear_band(&out, true, &mut report)?;
        }
        "all" => {
            bar(&out, &[50, 100, 200, 400], &mut report)?;
            baselines(&out, &[50, 200], &mut report)?;
            cantilever(
                &out,
                &[3, 5, 9].map(Level::uniform),
                None,
                &sets,
                &mut report,
            )?;
            shear_band(&out, false, &mut report)?;
        }
        _ => anyhow::bail!("{USAGE}"),
    }
    std::fs::write(out.join("report.md"), report)?;
    println!("wrote {}", out.display());
    Ok(())
}

fn blue() -> plotters::style::RGBColor {
    plotters::style::RGBColor(20, 60, 200)
}
fn red() -> plotters::style::RGBColor {
    plotters::style::RGBColor(200, 30, 30)
}

/// The analytic line of eq. 25 in the units of the figures (ms, 10⁵ Pa).
fn exact_line(bar: &Bar, end: f64) -> Vec<(f64, f64)> {
    (0..=1000)
        .map(|k| end * k as f64 / 1000.0)
        .map(|t| {
            (
                t * 1e3,
                if t <= bar.tr() {
                    bar.magnitude(t) / 1e5
                } else {
                    f64::NAN
                },
            )
        })
        .collect()
}

fn to_fig(h: &[(f64, f64)]) -> Vec<(f64, f64)> {
    h.iter().map(|(t, s)| (t * 1e3, -s / 1e5)).collect()
}

fn bar(out: &Path, levels: &[usize], report: &mut String) -> anyhow::Result<()> {
    let path = scene("bar-1d.json");
    let bar = Bar::from_scene(&tsph_io::load(&path, &[])?)?;
    let end = bar.tr() + 2e-3;
    writeln!(
        report,
        "## Fig. 1: the viscoplastic bar (paper §4.1)\n\n![Fig. 1](fig1-bar.png)\n"
    )?;
    writeln!(
        report,
        "| real particles | e | plateau max deviation | arrival − t0 (Δx/c) | overshoot / 2ρcv0 |"
    )?;
    writeln!(report, "| --- | --- | --- | --- | --- |")?;
    let mut first = None;
    for &n in levels {
        let r = run_bar(
            &path,
            &[format!("geometry.lattice.real_counts=[{n}]")],
            "stress_at_L",
            end,
        )?;
        writeln!(
            report,
            "| {n} | {:.4} | {:.4} | {:.2} | {:.4} |",
            r.error(),
            r.plateau_max_deviation(),
            (r.half_height_arrival() - bar.t0()) * bar.wave_speed() / r.spacing,
            r.overshoot()
        )?;
        first.get_or_insert(r);
    }
    let r = first.ok_or_else(|| anyhow::anyhow!("no level"))?;
    let name = format!("TSPH, {} real particles", r.real_particles);
    line_plot(
        &out.join("fig1-bar"),
        "Viscoplastic bar, N = 0, γ = 1/s: stress at x = L",
        "t (ms)",
        "−σ(L, t) (10⁵ Pa)",
        &[
            Curve {
                name: "analytic, eq. 25",
                points: &exact_line(&bar, end),
                color: red(),
            },
            Curve {
                name: &name,
                points: &to_fig(&r.stress),
                color: blue(),
            },
        ],
    )?;
    writeln!(
        report,
        "\ne: mean over t0 < t < tr of | |σ(L,t)| − σ_exact(t) | / 2ρcv0, σ_exact from eq. 25 with the scene's parameters.\n"
    )?;
    Ok(())
}

fn baselines(out: &Path, levels: &[usize], report: &mut String) -> anyhow::Result<()> {
    let vp = scene("bar-1d.json");
    let el = scene("bar-1d-elastic.json");
    writeln!(
        report,
        "## Fig. 2 and the comparison: TSPH against FEM (Newmark, Taylor–Galerkin) and classical SPH\n\n![Fig. 2](fig2-fem.png)\n"
    )?;
    writeln!(
        report,
        "Same bar, same number of nodes/real particles, same time step (the TSPH scene's Δt). e on the viscoplastic bar (eq. 25); the peak of |σ(L)| above the analytic peak 2ρcv0 on the viscoplastic bar, and the largest excess over d'Alembert on the elastic bar (both relative to 2ρcv0); front width = 10 %–90 % rise of σ(L), in Δx; wall time of the viscoplastic run to tr on this machine (one run, noisy).\n"
    )?;
    writeln!(
        report,
        "| unknowns (nodes) | method | e (viscoplastic) | peak above the analytic peak (viscoplastic) | overshoot (elastic) | front width 10–90 %, viscoplastic (Δx) | front width, elastic (Δx) | wall time (s) |"
    )?;
    writeln!(report, "| --- | --- | --- | --- | --- | --- | --- | --- |")?;
    let mut fig = None;
    let mut verdict = Vec::new();
    for &n in levels {
        let ov = [format!("geometry.lattice.real_counts=[{n}]")];
        let pv = BarProblem::from_scene(&vp, &ov)?;
        let pe = BarProblem::from_scene(&el, &ov)?;
        let end = pv.bar.tr();
        let c = pv.bar.wave_speed();
        let t = std::time::Instant::now();
        let tv = run_bar(&vp, &ov, "stress_at_L", end)?;
        let wall = t.elapsed().as_secs_f64();
        let te = run_bar(&el, &ov, "stress_at_L", pe.bar.tr())?;
        let row = |name: &'static str,
                   v: &tsph_validation::bar::BarRun,
                   e: &tsph_validation::bar::BarRun,
                   wall: f64| {
            (
                name,
                v.error(),
                v.peak_overshoot(),
                e.overshoot(),
                v.rise_time() * c / v.spacing,
                e.rise_time() * c / e.spacing,
                wall,
            )
        };
        let mut rows = vec![row("Taylor-SPH", &tv, &te, wall)];
        for m in Method::ALL {
            let t = std::time::Instant::now();
            let rv = pv.run(m, end);
            let wall = t.elapsed().as_secs_f64();
            let re = pe.run(m, pe.bar.tr());
            rows.push(row(m.label(), &rv, &re, wall));
        }
        for r in &rows {
            writeln!(
                report,
                "| {n} | {} | {:.4} | {:+.3} | {:+.3} | {:.1} | {:.1} | {:.4} |",
                r.0, r.1, r.2, r.3, r.4, r.5, r.6
            )?;
        }
        let tsph = rows[0];
        let best_e = rows[1..].iter().map(|r| r.1).fold(f64::INFINITY, f64::min);
        let least_over = rows[1..].iter().map(|r| r.3).fold(f64::INFINITY, f64::min);
        // the baseline whose peak is nearest the analytic one, either side
        let closest_peak = rows[1..]
            .iter()
            .map(|r| r.2)
            .fold(f64::INFINITY, |a, b| if b.abs() < a.abs() { b } else { a });
        verdict.push(format!(
            "at {n} nodes TSPH is {} oscillatory than every baseline (elastic overshoot {:+.3} against {:+.3} at best) and {} accurate (e {:.4} against {:.4} at best); on the viscoplastic bar its peak is {:+.3} of 2ρcv0 from the analytic one, against {:+.3} for the closest baseline",
            if tsph.3 < least_over { "less" } else { "not less" },
            tsph.3,
            least_over,
            if tsph.1 < best_e { "more" } else { "less" },
            tsph.1,
            best_e,
            tsph.2,
            closest_peak
        ));
        if fig.is_none() {
            fig = Some(pv);
        }
    }
    writeln!(
        report,
        "\n**What the paper claims, measured:** {}.\n",
        verdict.join("; ")
    )?;
    let p = fig.ok_or_else(|| anyhow::anyhow!("no level"))?;
    let end = p.bar.tr() + 2e-3;
    let newmark = p.run(Method::FemNewmark, end);
    let tg = p.run(Method::FemTaylorGalerkin, end);
    line_plot(
        &out.join("fig2-fem"),
        &format!(
            "Viscoplastic bar by FEM, {} nodes: stress at x = L",
            p.nodes
        ),
        "t (ms)",
        "−σ(L, t) (10⁵ Pa)",
        &[
            Curve {
                name: "analytic, eq. 25",
                points: &exact_line(&p.bar, end),
                color: red(),
            },
            Curve {
                name: "FEM, Newmark (average acceleration)",
                points: &to_fig(&newmark.stress),
                color: plotters::style::RGBColor(30, 140, 30),
            },
            Curve {
                name: "FEM, two-step Taylor–Galerkin",
                points: &to_fig(&tg.stress),
                color: blue(),
            },
        ],
    )?;
    Ok(())
}

fn cantilever(
    out: &Path,
    levels: &[Level],
    end: Option<f64>,
    sets: &[String],
    report: &mut String,
) -> anyhow::Result<()> {
    let table = study(&scene("cantilever.json"), levels, end, sets)?;
    let reference = tsph_validation::cantilever::timoshenko_deflection();
    writeln!(
        report,
        "## Fig. 3: the cantilever (paper §4.2)\n\n![Fig. 3](fig3-cantilever.png)\n"
    )?;
    writeln!(
        report,
        "Tip deflection at (L, 0) when the run stops (`at_rest`: the scene's `time.stop_at_rest` criterion was met; `end`: its end time, still approaching rest under the mass damping), against Timoshenko, {reference:.6} m (Euler–Bernoulli 0.05 m plus shear 1.2e-5 m). Positive error: too soft, negative: too stiff. What limits the coarse levels: ARCHITECTURE.md, \"Zero-energy modes and the cantilever\".\n"
    )?;
    if !sets.is_empty() {
        writeln!(report, "Scene overrides: `{}`.\n", sets.join("`, `"))?;
    }
    writeln!(
        report,
        "| real particles | virtual particles | rows × columns | tip deflection (m) | relative error | status | wall time (s) |"
    )?;
    writeln!(report, "| --- | --- | --- | --- | --- | --- | --- |")?;
    for r in &table {
        writeln!(
            report,
            "| {} | {} | {} × {} | {:.6} | {:+.4} | {} | {:.1} |",
            r.real_particles,
            r.virtual_particles,
            r.rows,
            r.columns,
            r.tip_deflection,
            r.relative_error,
            r.status,
            r.wall_time_s
        )?;
    }
    writeln!(
        report,
        "\nThe stress field at the end, read section by section from the real particles (`tsph_validation::cantilever::StressField`): the moment `M = −∫σxx y dy` (σxx fitted with a line in y) against −F0 (L − x), the shear force `V = ∫σxy dy` (σxy fitted with a parabola) against −F0, the odd/even part of σxy along the lattice rows against the exact peak shear 3F0/2b = 60 kPa, σyy against the peak bending stress 12 MPa, and the energy account (at rest, the body should hold half the work of the load).\n"
    )?;
    writeln!(
        report,
        "| rows × columns | M at the clamp | max M error | V error, max (median) | σxy odd/even | σxx odd/even | max σyy | energy residual |\n| --- | --- | --- | --- | --- | --- | --- | --- |"
    )?;
    for r in &table {
        let f = &r.stress;
        writeln!(
            report,
            "| {} × {} | {:+.1} % | {:.1} % | {:.0} % ({:.0} %) | {:.0} % | {:.2} % | {:.2} % | {:+.1} % |",
            r.rows,
            r.columns,
            100.0 * f.clamp_moment_error,
            100.0 * f.moment_error,
            100.0 * f.shear_error,
            100.0 * f.shear_error_median,
            100.0 * f.shear_odd_even,
            100.0 * f.bending_odd_even,
            100.0 * f.transverse_stress,
            100.0 * r.energy_residual
        )?;
    }
    // observed order between successive levels, in the row spacing (the
    // column spacing too when the refinement is uniform)
    for w in table.windows(2) {
        let (a, b) = (&w[0], &w[1]);
        // the spacing ratio of the refined axis (rows, or the columns when
        // only they changed)
        let ratio = if a.rows != b.rows {
            (a.rows - 1) as f64 / (b.rows - 1) as f64
        } else {
            (a.columns - 1) as f64 / (b.columns - 1) as f64
        };
        let p = (a.relative_error.abs() / b.relative_error.abs()).ln() / (1.0 / ratio).ln();
        let same_sign = a.relative_error.signum() == b.relative_error.signum();
        writeln!(
            report,
            "\nObserved order {} × {} → {} × {}: {p:.2} (error {:+.4} → {:+.4}{}).",
            a.rows,
            a.columns,
            b.rows,
            b.columns,
            a.relative_error,
            b.relative_error,
            if same_sign {
                ""
            } else {
                ", crossing zero: no order"
            }
        )?;
    }
    tsph_validation::cantilever::write_tables(out, &table)?;
    let pts: Vec<(f64, f64)> = table
        .iter()
        .map(|r| (r.real_particles as f64, -r.tip_deflection * 100.0))
        .collect();
    let xmax = pts.iter().map(|p| p.0).fold(0.0, f64::max);
    let exact = vec![(0.0, -reference * 100.0), (xmax * 1.05, -reference * 100.0)];
    line_plot(
        &out.join("fig3-cantilever"),
        "Cantilever, tip load 800 N: deflection at x = L",
        "real particles",
        "tip deflection (cm)",
        &[
            Curve {
                name: "Timoshenko",
                points: &exact,
                color: red(),
            },
            Curve {
                name: "TSPH",
                points: &pts,
                color: blue(),
            },
        ],
    )?;
    Ok(())
}

fn shear_band(out: &Path, quick: bool, report: &mut String) -> anyhow::Result<()> {
    let path = scene("shear-band.json");
    let ov: Vec<String> = if quick {
        vec!["time.end=0.012".into()]
    } else {
        Vec::new()
    };
    let sc = tsph_io::load(&path, &ov)?;
    let built = tsph_io::build::<f64, 2>(&sc, &path)?;
    let end = built.end_time;
    let t = std::time::Instant::now();
    let mut solver = tsph_core::Solver::new(built.setup)?;
    for _ in 0..solver.steps_to(end) {
        solver.step()?;
    }
    let wall = t.elapsed().as_secs_f64();
    let st = solver.state();
    let x = &solver.particles().real.positions;
    let eq = &st.eq_vp_strain;
    let loc = tsph_io::run::localisation(&solver);
    // the colour scale stops at the 99th percentile: the singular corner of
    // the base and the free face (max ε̄vp about 2.6 × p99, doubling under
    // refinement) would otherwise leave the band itself dark
    let vmax = loc
        .as_ref()
        .map(|l| l.p99)
        .unwrap_or_else(|| eq.iter().copied().fold(0.0, f64::max));
    let scale = 10.0;
    let reference: Vec<(f64, f64, f64)> = (0..x.len()).map(|i| (x[i][0], x[i][1], eq[i])).collect();
    let deformed: Vec<(f64, f64, f64)> = (0..x.len())
        .map(|i| {
            (
                x[i][0] + scale * st.displacement[i][0],
                x[i][1] + scale * st.displacement[i][1],
                eq[i],
            )
        })
        .collect();
    // the lattice's lines through the particles, reference and deformed:
    // the slip shows as a kink in the deformed lines
    let lattice_lines = |moved: bool| -> Vec<Vec<(f64, f64)>> {
        let key = |v: f64| (v * 1e9).round() as i64;
        let at = |i: usize| {
            let u = if moved { scale } else { 0.0 };
            (
                x[i][0] + u * st.displacement[i][0],
                x[i][1] + u * st.displacement[i][1],
            )
        };
        let mut lines = Vec::new();
        for axis in 0..2 {
            let mut by: std::collections::BTreeMap<i64, Vec<usize>> = Default::default();
            for i in 0..x.len() {
                by.entry(key(x[i][1 - axis])).or_default().push(i);
            }
            for (_, mut ids) in by {
                ids.sort_by(|&a, &b| x[a][axis].total_cmp(&x[b][axis]));
                lines.push(ids.into_iter().map(at).collect());
            }
        }
        lines
    };
    let (ref_lines, def_lines) = (lattice_lines(false), lattice_lines(true));
    // the band's fitted axis through its centroid, clipped to the body's
    // box (the parameter range along the axis that stays inside it)
    let axis = loc.as_ref().and_then(|l| {
        let th = l.band_inclination_deg?.to_radians();
        let (c, d) = (
            [l.band_centroid[0], l.band_centroid[1]],
            [th.cos(), th.sin()],
        );
        let (mut t0, mut t1) = (f64::NEG_INFINITY, f64::INFINITY);
        for k in 0..2 {
            let lo = x.iter().map(|p| p[k]).fold(f64::INFINITY, f64::min);
            let hi = x.iter().map(|p| p[k]).fold(f64::NEG_INFINITY, f64::max);
            if d[k].abs() > 1e-12 {
                let (a, b) = ((lo - c[k]) / d[k], (hi - c[k]) / d[k]);
                t0 = t0.max(a.min(b));
                t1 = t1.min(a.max(b));
            }
        }
        (t0 < t1).then(|| {
            let at = |t: f64| (c[0] + t * d[0], c[1] + t * d[1]);
            [at(t0), at(t1)]
        })
    });
    tsph_validation::figures::particle_plot(
        &out.join("fig5-shear-band"),
        &format!(
            "Shear band, {} real particles, t = {:.1} ms: equivalent viscoplastic strain",
            x.len(),
            solver.time() * 1e3
        ),
        &[
            tsph_validation::figures::Panel {
                title: "(a) reference configuration, the band's fitted axis",
                points: &reference,
                lines: &ref_lines,
                axis,
            },
            tsph_validation::figures::Panel {
                title: "(b) deformed configuration, displacements ×10",
                points: &deformed,
                lines: &def_lines,
                axis: None,
            },
        ],
        vmax,
        "ε̄vp (to p99)",
    )?;
    let e = solver.energy();
    writeln!(
        report,
        "## Fig. 5: the shear band (paper §4.3)\n\n![Fig. 5](fig5-shear-band.png)\n"
    )?;
    writeln!(
        report,
        "`scenes/shear-band.json` to t = {:.1} ms ({} steps, {wall:.1} s on this machine).\n",
        solver.time() * 1e3,
        solver.steps()
    )?;
    if let Some(l) = loc {
        writeln!(
            report,
            "| ε̄vp median | p99 | max | max at (m) | p99/median | band centroid (m) | band inclination (°) |\n| --- | --- | --- | --- | --- | --- | --- |\n| {:.3e} | {:.3e} | {:.3e} | ({:.3}, {:.3}) | {:.1} | ({:.3}, {:.3}) | {:.1} |\n",
            l.median,
            l.p99,
            l.max,
            l.max_at[0],
            l.max_at[1],
            l.p99_over_median,
            l.band_centroid[0],
            l.band_centroid[1],
            l.band_inclination_deg.unwrap_or(f64::NAN)
        )?;
    }
    writeln!(
        report,
        "Energy account (J per m of thickness): external work {:.2}, kinetic {:.2}, elastic {:.2}, dissipated {:.2}, residual {:+.3} ({:+.2} % of the energy supplied). A negative residual is energy the scheme created (ARCHITECTURE.md, \"Energy account\"). The colour scale stops at the 99th percentile of ε̄vp: the maximum sits at the singular corner of the base and the free face and doubles under refinement (README, the shear band).\n",
        e.external_work,
        e.kinetic,
        e.elastic,
        e.dissipated,
        e.residual(),
        100.0 * e.relative_residual()
    )?;
    Ok(())
}

/// An elastic block for the Courant-limit study: `particles`, density 2000
/// kg/m³, E = 8e7 Pa, Poisson ratio `nu`, the side conditions `sides`,
/// h/Δx `h`, Courant `c` (allowed above the limit: this is the study of it).
fn limit_setup<const D: usize>(
    particles: tsph_core::Particles<f64, D>,
    stress_state: tsph_core::tsph_materials::StressState,
    nu: f64,
    sides: Vec<(&str, tsph_core::Condition)>,
    h: f64,
    c: f64,
) -> tsph_core::Setup<f64, D> {
    use tsph_core::tsph_materials::{IsotropicElastic, Material};
    tsph_core::Setup {
        particles,
        material: Material {
            density: 2000.0,
            elastic: IsotropicElastic::new(8e7, nu).expect("valid moduli"),
            viscoplastic: None,
        },
        stress_state,
        boundaries: sides
            .into_iter()
            .map(|(s, c)| tsph_core::BoundaryGroup {
                name: s.into(),
                selection: tsph_core::Selection::Side(s.into()),
                conditions: vec![c],
            })
            .collect(),
        loads: vec![],
        settings: tsph_core::Settings {
            smoothing_ratio: h,
            courant: c,
            allow_unstable_courant: true,
            ..Default::default()
        },
    }
}

/// The 40-particle elastic bar with ends `a`, `b`, h/Δx `h`, Courant `c`.
fn limit_bar(
    a: tsph_core::Condition,
    b: tsph_core::Condition,
    h: f64,
    c: f64,
) -> tsph_core::Setup<f64, 1> {
    use tsph_core::tsph_kernels::nalgebra::SVector;
    let particles = tsph_core::Particles::lattice(SVector::from([0.0]), SVector::from([1.0]), [40])
        .expect("a valid lattice");
    let sides = vec![("x_min", a), ("x_max", b)];
    limit_setup(
        particles,
        tsph_core::tsph_materials::StressState::UniaxialStress,
        0.0,
        sides,
        h,
        c,
    )
}

/// The 40 × 3 plane-strain elastic strip (spacing 1 m, ν = 0.3) with x
/// ends `a`, `b` and symmetry planes along y, h/Δx `h`, Courant `c`.
fn limit_strip(
    a: tsph_core::Condition,
    b: tsph_core::Condition,
    h: f64,
    c: f64,
) -> tsph_core::Setup<f64, 2> {
    use tsph_core::tsph_kernels::nalgebra::SVector;
    let sym = || tsph_core::Condition::Symmetry {
        normal: None,
        velocity: None,
    };
    let particles = tsph_core::Particles::lattice(
        SVector::from([0.0, 0.0]),
        SVector::from([39.0, 2.0]),
        [40, 3],
    )
    .expect("a valid lattice");
    let sides = vec![
        ("x_min", a),
        ("x_max", b),
        ("y_min", sym()),
        ("y_max", sym()),
    ];
    limit_setup(
        particles,
        tsph_core::tsph_materials::StressState::PlaneStrain,
        0.3,
        sides,
        h,
        c,
    )
}

/// The largest C in `[lo, hi]` with `stable(C)`, by bisection to 1e-4; 0
/// when `lo` is not stable. (Not from C → 0: with eigenvalues clustered at
/// 1 the Schur iteration of a tiny C's step matrix may not converge.)
fn bisect(mut stable: impl FnMut(f64) -> bool, lo: f64, hi: f64) -> f64 {
    let (mut lo, mut hi) = (lo, hi);
    if !stable(lo) {
        return 0.0;
    }
    while hi - lo > 1e-4 {
        let m = 0.5 * (lo + hi);
        if stable(m) { lo = m } else { hi = m }
    }
    lo
}

/// A closure of a bar's or strip's x ends: its name and conditions.
type Ends = (
    &'static str,
    fn() -> (tsph_core::Condition, tsph_core::Condition),
);

/// The 2D part of `courant-limits`: the von Neumann limits of the radial
/// and tensor-product kernels against h/Δx, and the limits of the 40 × 3
/// strip's step matrix for the first three closures of its x ends.
fn courant_limits_2d(
    out: &Path,
    ratios: &[f64],
    closures: &[Ends],
    report: &mut String,
) -> anyhow::Result<()> {
    use tsph_core::stability::{spectral_radius, von_neumann_courant_limit};
    use tsph_core::tsph_kernels::{KernelShape, OperatorSettings};
    let closures = &closures[..3];
    let mut csv = String::from("h_over_dx,von_neumann_radial,von_neumann_tensor_product");
    for (n, _) in closures {
        csv += &format!(",strip_{}", n.replace('/', "_"));
    }
    csv += "\n";
    let mut rows = Vec::new();
    for &h in ratios {
        let os = OperatorSettings::isotropic(h);
        let vn = von_neumann_courant_limit::<2>(&os, 64)?.courant;
        let tp = von_neumann_courant_limit::<2>(
            &OperatorSettings {
                kernel: KernelShape::TensorProduct,
                snap: None,
                ..os
            },
            64,
        )?
        .courant;
        let hi = (1.5 * vn).min(tsph_core::MAX_COURANT);
        let measured: Vec<f64> = closures
            .iter()
            .map(|(_, ends)| {
                let (a, b) = ends();
                bisect(
                    |c| {
                        spectral_radius(limit_strip(a.clone(), b.clone(), h, c))
                            .is_ok_and(|r| r <= 1.0 + 1e-9)
                    },
                    0.5 * vn,
                    hi,
                )
            })
            .collect();
        csv += &format!("{h:.2},{vn:.5},{tp:.5}");
        for m in &measured {
            csv += &format!(",{m:.5}");
        }
        csv += "\n";
        rows.push((h, vn, tp, measured));
    }
    tsph_io::output::write_atomic(&out.join("courant-limits-2d.csv"), csv.as_bytes())?;
    writeln!(
        report,
        "\n## The 2D Courant limit against h/Δx\n\n![2D Courant limits](fig-courant-limits-2d.png)\n\nThe von Neumann limit of the periodic interior in 2D (`tsph_core::stability::von_neumann_courant_limit`: the same closed form with |g(k)| over a 64² grid of wavenumbers and a ring of long waves, reached by the long waves; C per the fastest wave speed, here the P wave of plane strain) for the paper's radial kernel and the tensor-product kernel, and the limits of a 40 × 3 plane-strain strip (ν = 0.3, symmetry planes along y) found by bisection on the spectral radius of its step matrix (≤ 1 + 1e-9), for three closures of its x ends. The tensor-product kernel keeps the 1D limit; the radial kernel's is 2–3 % lower.\n"
    )?;
    let mut head = "| h/Δx | von Neumann, radial | tensor product |".to_string();
    let mut rule = "| --- | --- | --- |".to_string();
    for (n, _) in closures {
        head += &format!(" strip, {n} |");
        rule += " --- |";
    }
    writeln!(report, "{head}\n{rule}")?;
    let mut notes = String::new();
    for (h, vn, tp, m) in &rows {
        let mut cells = String::new();
        for (x, (name, ends)) in m.iter().zip(closures) {
            if *x > 0.0 {
                cells += &format!(" {x:.4} ({:+.2} %) |", 100.0 * (x / vn - 1.0));
            } else {
                // unstable already at the lowest C tried: say by how much
                let (a, b) = ends();
                let r = spectral_radius(limit_strip(a, b, *h, 0.5 * vn)).unwrap_or(f64::NAN);
                cells += " none¹ |";
                notes += &format!(
                    "- h/Δx {h:.1}, {name}: |λ| − 1 = {:.1e} at C = {:.3}\n",
                    r - 1.0,
                    0.5 * vn
                );
            }
        }
        writeln!(report, "| {h:.1} | {vn:.4} | {tp:.4} |{cells}")?;
    }
    if !notes.is_empty() {
        writeln!(
            report,
            "\n¹ A growing mode at every C from half the von Neumann limit up (`0` in the CSV): a mode of the closure, not of the Courant number. At wide kernels (h/Δx ≥ 1.6) the strip's fixed ends have slowly growing modes at some or every C (|λ| − 1 below, 1e-9 to 1e-6 per step, so 10⁶ to 10⁹ steps to grow by e; the 1D bar's fixed ends have none), and where such a mode appears only above some C the bisection stops below it (free/fixed at 1.8):\n\n{notes}"
        )?;
    }
    let curve = |k: usize| -> Vec<(f64, f64)> {
        rows.iter()
            .map(|r| {
                (
                    r.0,
                    if k == 0 {
                        r.1
                    } else if k == 1 {
                        r.2
                    } else {
                        r.3[k - 2]
                    },
                )
            })
            .collect()
    };
    let (c0, c1, c2, c3) = (curve(0), curve(1), curve(2), curve(4));
    line_plot(
        &out.join("fig-courant-limits-2d"),
        "2D elastic scheme (plane strain): the largest stable Courant number",
        "h/Δx",
        "C_max",
        &[
            Curve {
                name: "von Neumann, radial kernel (periodic interior)",
                points: &c0,
                color: red(),
            },
            Curve {
                name: "von Neumann, tensor-product kernel",
                points: &c1,
                color: plotters::style::RGBColor(150, 60, 170),
            },
            Curve {
                name: "strip, symmetry/symmetry (step matrix)",
                points: &c2,
                color: blue(),
            },
            Curve {
                name: "strip, free/fixed (step matrix)",
                points: &c3,
                color: plotters::style::RGBColor(30, 140, 30),
            },
        ],
    )?;
    Ok(())
}

fn courant_limits(out: &Path, quick: bool, report: &mut String) -> anyhow::Result<()> {
    use tsph_core::Condition;
    use tsph_core::stability::{amplification, spectral_radius, von_neumann_courant_limit_1d};
    let ratios: Vec<f64> = if quick {
        vec![0.9, 1.2, 1.6]
    } else {
        (0..=14).map(|k| 0.6 + 0.1 * k as f64).collect()
    };
    let closures: [Ends; 4] = [
        ("symmetry/symmetry", || {
            let s = Condition::Symmetry {
                normal: None,
                velocity: None,
            };
            (s.clone(), s)
        }),
        ("fixed/fixed", || (Condition::Fixed, Condition::Fixed)),
        ("free/fixed", || {
            (Condition::TractionFree { normal: None }, Condition::Fixed)
        }),
        ("free/free", || {
            let f = Condition::TractionFree { normal: None };
            (f.clone(), f)
        }),
    ];
    let mut csv = String::from("h_over_dx,von_neumann");
    for (n, _) in &closures {
        csv += &format!(",{}", n.replace('/', "_"));
    }
    csv += ",fixed_fixed_long_run\n";
    let mut rows = Vec::new();
    for &h in &ratios {
        let (vn, _) = von_neumann_courant_limit_1d(
            &tsph_core::tsph_kernels::OperatorSettings::isotropic(h),
            4000,
        )?;
        let hi = (1.5 * vn).min(tsph_core::MAX_COURANT);
        let stable = |a: &Condition, b: &Condition, c: f64| {
            let s = limit_bar(a.clone(), b.clone(), h, c);
            match spectral_radius(s.clone()) {
                Ok(r) if r.is_finite() => r <= 1.0 + 1e-9,
                // the eigenvalues did not converge: the power iteration
                _ => amplification(s, 4000, 3).is_ok_and(|r| r <= 1.0 + 1e-5),
            }
        };
        let measured: Vec<f64> = closures
            .iter()
            .map(|(_, ends)| {
                let (a, b) = ends();
                bisect(|c| stable(&a, &b, c), 0.5 * vn, hi)
            })
            .collect();
        let long = bisect(
            |c| {
                amplification(
                    limit_bar(Condition::Fixed, Condition::Fixed, h, c),
                    10_000,
                    7,
                )
                .is_ok_and(|r| r <= 1.0 + 1e-5)
            },
            0.5 * vn,
            hi,
        );
        csv += &format!("{h:.2},{vn:.5}");
        for m in &measured {
            csv += &format!(",{m:.5}");
        }
        csv += &format!(",{long:.5}\n");
        rows.push((h, vn, measured, long));
    }
    tsph_io::output::write_atomic(&out.join("courant-limits.csv"), csv.as_bytes())?;
    writeln!(
        report,
        "## The 1D Courant limit against h/Δx\n\n![Courant limits](fig-courant-limits.png)\n\nThe von Neumann limit of the periodic interior (`tsph_core::stability::von_neumann_courant_limit_1d`, from the project's operators: C ≤ 2√(1 − a²)/|γ| over the phases, reached by the long waves) and the limits of a 40-particle elastic bar found by bisection on the spectral radius of its step matrix (≤ 1 + 1e-9), for each closure of its ends, and on 10⁴ steps from a random state (growth of K + E by more than 1e-5 per step). The long runs find a higher limit: just above it the long waves grow by less than 1e-5 per step.\n"
    )?;
    let mut head = "| h/Δx | von Neumann |".to_string();
    let mut rule = "| --- | --- |".to_string();
    for (n, _) in &closures {
        head += &format!(" {n} |");
        rule += " --- |";
    }
    writeln!(report, "{head} fixed/fixed, 10⁴ steps |\n{rule} --- |")?;
    for (h, vn, m, long) in &rows {
        let cells: String = m
            .iter()
            .map(|x| format!(" {x:.4} ({:+.2} %) |", 100.0 * (x / vn - 1.0)))
            .collect();
        writeln!(
            report,
            "| {h:.1} | {vn:.4} |{cells} {long:.4} ({:+.2} %) |",
            100.0 * (long / vn - 1.0)
        )?;
    }
    courant_limits_2d(out, &ratios, &closures, report)?;
    let vn: Vec<(f64, f64)> = rows.iter().map(|r| (r.0, r.1)).collect();
    let fixed: Vec<(f64, f64)> = rows.iter().map(|r| (r.0, r.2[1])).collect();
    let free: Vec<(f64, f64)> = rows.iter().map(|r| (r.0, r.2[2])).collect();
    let long: Vec<(f64, f64)> = rows.iter().map(|r| (r.0, r.3)).collect();
    line_plot(
        &out.join("fig-courant-limits"),
        "1D elastic scheme: the largest stable Courant number",
        "h/Δx",
        "C_max",
        &[
            Curve {
                name: "von Neumann (periodic interior)",
                points: &vn,
                color: red(),
            },
            Curve {
                name: "bar, fixed/fixed (step matrix)",
                points: &fixed,
                color: blue(),
            },
            Curve {
                name: "bar, free/fixed (step matrix)",
                points: &free,
                color: plotters::style::RGBColor(30, 140, 30),
            },
            Curve {
                name: "bar, fixed/fixed (10⁴ steps)",
                points: &long,
                color: plotters::style::RGBColor(150, 60, 170),
            },
        ],
    )?;
    Ok(())
}
