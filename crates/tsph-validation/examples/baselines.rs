//! The bar by the baselines and by Taylor-SPH: e, overshoot, rise time.
//!
//! `cargo run --release -p tsph-validation --example baselines -- scenes/bar-1d.json 50 100 200`
use std::path::PathBuf;
use tsph_validation::baselines::{BarProblem, Method};
fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let scene = PathBuf::from(args.next().unwrap_or("scenes/bar-1d.json".into()));
    let levels: Vec<usize> = args.map(|a| a.parse()).collect::<Result<_, _>>()?;
    for n in if levels.is_empty() { vec![50] } else { levels } {
        let ov = vec![format!("geometry.lattice.real_counts=[{n}]")];
        let p = BarProblem::from_scene(&scene, &ov)?;
        let end = p.bar.tr();
        for m in Method::ALL {
            let t = std::time::Instant::now();
            let r = p.run(m, end);
            println!(
                "{n:4} {:20} e {:.4}  overshoot {:+.4}  rise {:.3} dx/c  plateau {:.4}  {:.3} s",
                m.label(),
                r.error(),
                r.overshoot(),
                r.rise_time() * p.bar.wave_speed() / r.spacing,
                r.plateau_mean() / p.bar.reflected(),
                t.elapsed().as_secs_f64()
            );
        }
        let r = tsph_validation::bar::run_bar(&scene, &ov, "stress_at_L", end)?;
        println!(
            "{n:4} {:20} e {:.4}  overshoot {:+.4}  rise {:.3} dx/c  plateau {:.4}",
            "Taylor-SPH",
            r.error(),
            r.overshoot(),
            r.rise_time() * p.bar.wave_speed() / r.spacing,
            r.plateau_mean() / p.bar.reflected()
        );
    }
    Ok(())
}
