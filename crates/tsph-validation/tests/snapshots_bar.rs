//! Regression snapshot of the paper's bar (`scenes/bar-1d.json`): σ(L, t)
//! sampled every 0.25 ms and the final energy account.
//!
//! Values are rounded on the physical scale, σ / (2ρcv0) to 4 decimals
//! (80 Pa) and energies to 4 significant digits, so the snapshot is the same
//! on every machine, compiler and thread count, and changes with any real
//! change of the results. Review a change with `cargo insta review` (or
//! `INSTA_UPDATE=always` and `git diff`); with `CI=true` a changed snapshot
//! fails the test instead of being written.

use tsph_validation::bar::run_bar;
use tsph_validation::scene;

fn sig4(x: f64) -> String {
    if x == 0.0 {
        "0".into()
    } else {
        format!("{:.3e}", x)
    }
}

#[test]
fn bar_1d_history_and_energy() {
    let path = scene("bar-1d.json");
    let r = run_bar(&path, &[], "stress_at_L", 0.010).expect("runs");
    let scale = r.bar.reflected();
    let at = |t: f64| {
        // linear interpolation of the recorded history
        let k = r.stress.partition_point(|(tt, _)| *tt < t);
        if k == 0 {
            return r.stress[0].1;
        }
        let (t0, s0) = r.stress[k - 1];
        let (t1, s1) = r.stress[k.min(r.stress.len() - 1)];
        if t1 == t0 {
            s1
        } else {
            s0 + (s1 - s0) * (t - t0) / (t1 - t0)
        }
    };
    let mut lines = vec![format!("e = {:.4}", r.error())];
    for k in 0..=40 {
        let t = k as f64 * 0.25e-3;
        // rounded first, then + 0.0 turns a rounded −0 into 0
        let v = (at(t) / scale * 1e4).round() / 1e4 + 0.0;
        lines.push(format!("t = {:5.2} ms  σ(L)/2ρcv0 = {v:+.4}", t * 1e3));
    }
    let (_, w, res) = *r.energy.last().expect("energy");
    lines.push(format!(
        "external work {} J, residual {} J",
        sig4(w),
        sig4(res)
    ));
    insta::assert_snapshot!(lines.join("\n"));
}
