//! `tsph-validate bar --out DIR [N ...]`: the paper's Fig. 1 (σ(x = L, t)
//! from TSPH against eq. 25) as PNG and SVG, and a Markdown report with the
//! bar metrics at each resolution (default 50 100 200 400 real particles).
//!
//! `cargo run --release -p tsph-validation --bin tsph-validate -- bar --out out/validation`

use std::fmt::Write as _;
use std::path::PathBuf;
use tsph_validation::bar::run_bar;
use tsph_validation::figures::{Curve, line_plot};
use tsph_validation::{analytic::Bar, scene};

fn main() {
    if let Err(e) = run() {
        eprintln!("tsph-validate: error: {e:#}");
        std::process::exit(1);
    }
}

fn run() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let usage = "usage: tsph-validate bar --out DIR [N ...]";
    anyhow::ensure!(args.first().map(String::as_str) == Some("bar"), "{usage}");
    let k = args
        .iter()
        .position(|a| a == "--out")
        .ok_or_else(|| anyhow::anyhow!("{usage}"))?;
    let out = PathBuf::from(args.get(k + 1).ok_or_else(|| anyhow::anyhow!("{usage}"))?);
    let mut levels: Vec<usize> = args[1..]
        .iter()
        .enumerate()
        .filter(|(i, _)| *i + 1 != k && *i + 1 != k + 1)
        .map(|(_, a)| a.parse())
        .collect::<Result<_, _>>()?;
    if levels.is_empty() {
        levels = vec![50, 100, 200, 400];
    }
    std::fs::create_dir_all(&out)?;
    let path = scene("bar-1d.json");
    let sc = tsph_io::load(&path, &[])?;
    let bar = Bar::from_scene(&sc)?;
    let end = bar.tr() + 2e-3;
    let mut report = String::from(
        "# tsph validation: the viscoplastic bar (paper §4.1)\n\n![Fig. 1](fig1-bar.png)\n\n",
    );
    writeln!(
        report,
        "| real particles | e | plateau max deviation | arrival − t0 (Δx/c) | overshoot / 2ρcv0 |"
    )?;
    writeln!(report, "| --- | --- | --- | --- | --- |")?;
    let mut first = None;
    for &n in &levels {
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
    let tsph: Vec<(f64, f64)> = r.stress.iter().map(|(t, s)| (t * 1e3, -s / 1e5)).collect();
    let exact: Vec<(f64, f64)> = (0..=1000)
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
        .collect();
    let name = format!("TSPH, {} real particles", r.real_particles);
    line_plot(
        &out.join("fig1-bar"),
        "Viscoplastic bar, N = 0, γ = 1/s: stress at x = L",
        "t (ms)",
        "−σ(L, t) (10⁵ Pa)",
        &[
            Curve {
                name: "analytic, eq. 25",
                points: &exact,
                color: plotters::style::RGBColor(200, 30, 30),
            },
            Curve {
                name: &name,
                points: &tsph,
                color: plotters::style::RGBColor(20, 60, 200),
            },
        ],
    )?;
    writeln!(
        report,
        "\ne as defined in issue 2: mean over t0 < t < tr of | |σ(L,t)| − σ_exact(t) | / 2ρcv0, σ_exact from eq. 25 with the scene's parameters."
    )?;
    std::fs::write(out.join("report.md"), report)?;
    println!("wrote {}", out.display());
    Ok(())
}
