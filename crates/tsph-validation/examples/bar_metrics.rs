//! Prints the bar metrics for a scene at several resolutions:
//! `cargo run --release -p tsph-validation --example bar_metrics -- scenes/bar-1d.json 50 100 200 400 [--set k=v ...]`

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let scene = std::path::PathBuf::from(&args[0]);
    let mut sets = Vec::new();
    let mut counts = Vec::new();
    let mut it = args[1..].iter();
    while let Some(a) = it.next() {
        if a == "--set" {
            sets.push(it.next().cloned().unwrap_or_default());
        } else {
            counts.push(a.parse::<usize>()?);
        }
    }
    println!(
        "n,e,plateau_mean/2rcv0,plateau_max_dev,arrival-t0 (dx/c),overshoot,rise_time*c/dx,residual@t0"
    );
    for n in counts {
        let mut o = sets.clone();
        o.push(format!("geometry.lattice.real_counts=[{n}]"));
        let sc = tsph_io::load(&scene, &o)?;
        let bar = tsph_validation::analytic::Bar::from_scene(&sc)?;
        let r = tsph_validation::bar::run_bar(&scene, &o, "stress_at_L", bar.tr() + 1e-3)?;
        let c = bar.wave_speed();
        println!(
            "{n},{:.4},{:.5},{:.4},{:.3},{:.4},{:.2},{:.4}",
            r.error(),
            r.plateau_mean() / bar.reflected(),
            r.plateau_max_deviation(),
            (r.half_height_arrival() - bar.t0()) * c / r.spacing,
            r.overshoot(),
            r.rise_time() * c / r.spacing,
            r.max_relative_residual(0.2 * bar.t0(), bar.t0())
        );
    }
    Ok(())
}
