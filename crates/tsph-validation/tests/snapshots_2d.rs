//! Regression snapshots of the 2D cases: the cantilever convergence table
//! (coarse levels) and the shear band (band statistics, energy account and
//! a down-sampled ε̄vp field).
//!
//! Rounding: deflections to 4 significant digits (0.01 % of the value),
//! ε̄vp to 3 significant digits, energies to 4, the inclination to 0.1°:
//! well above the last-bit differences between machines and compilers (the
//! results are bit-identical for any thread count, tested), well below any
//! real change of the results. Review a change with `cargo insta review`
//! (or `INSTA_UPDATE=always` and `git diff`); with `CI=true` a changed
//! snapshot fails.

use tsph_validation::cantilever::{Level, study};
use tsph_validation::scene;

fn sig(x: f64, digits: usize) -> String {
    if x == 0.0 {
        "0".into()
    } else {
        format!("{:.*e}", digits - 1, x)
    }
}

#[test]
fn cantilever_convergence_table() {
    let levels = [
        Level {
            columns: 21,
            rows: 3,
        },
        Level {
            columns: 21,
            rows: 5,
        },
    ];
    // to 0.3 s: the approach to rest, pinned (the full run is the study's)
    let table = study(&scene("cantilever.json"), &levels, Some(0.3), &[]).expect("runs");
    let lines: Vec<String> = table
        .iter()
        .map(|r| {
            format!(
                "{} real / {} virtual ({} x {}): tip deflection {} m, relative error {}, {}",
                r.real_particles,
                r.virtual_particles,
                r.rows,
                r.columns,
                sig(r.tip_deflection, 4),
                sig(r.relative_error, 3),
                r.status
            )
        })
        .collect();
    insta::assert_snapshot!(lines.join("\n"));
}

#[test]
fn shear_band_statistics_energy_and_field() {
    let path = scene("shear-band.json");
    let sc = tsph_io::load(&path, &[]).expect("scene");
    let built = tsph_io::build::<f64, 2>(&sc, &path).expect("builds");
    let end = built.end_time;
    let mut s = tsph_core::Solver::new(built.setup).expect("solver");
    for _ in 0..s.steps_to(end) {
        s.step().expect("stable");
    }
    let l = tsph_io::run::localisation(&s).expect("yielded");
    let e = s.energy();
    let mut lines = vec![
        format!(
            "eq_vp_strain: median {}, p99 {}, max {} at ({:.3}, {:.3})",
            sig(l.median, 3),
            sig(l.p99, 3),
            sig(l.max, 3),
            l.max_at[0],
            l.max_at[1]
        ),
        format!(
            "band: centroid ({:.3}, {:.3}), inclination {:.1} deg",
            l.band_centroid[0],
            l.band_centroid[1],
            l.band_inclination_deg.expect("2D")
        ),
        format!(
            "energy: external {}, kinetic {}, elastic {}, dissipated {}, residual {} J",
            sig(e.external_work, 4),
            sig(e.kinetic, 4),
            sig(e.elastic, 4),
            sig(e.dissipated, 4),
            sig(e.residual(), 4)
        ),
    ];
    // ε̄vp every 5th column and every 8th row of the 21 × 41 lattice
    let x = &s.particles().real.positions;
    let eq = &s.state().eq_vp_strain;
    for j in (0..41).step_by(8) {
        let row: Vec<String> = (0..21).step_by(5).map(|i| sig(eq[j * 21 + i], 3)).collect();
        lines.push(format!("y = {:.3}: {}", x[j * 21][1], row.join(" ")));
    }
    insta::assert_snapshot!(lines.join("\n"));
}
