//! Release-mode studies: runs too long for the debug suite, run by their
//! own CI step (`.ci/run`, "studies") with
//! `cargo nextest run --release -p tsph-validation --test studies --run-ignored only`.
//! Ignored in `scripts/test` so that it stays a few minutes, never
//! skipped in CI. Each bound is the measured value plus a margin stated
//! beside it, and each study shows that a wrong parameter fails it.

use tsph_validation::cantilever::{Level, StudyRow, study};
use tsph_validation::scene;
use tsph_validation::shear_band::run_to_end;

fn cantilever(levels: &[usize], overrides: &[&str]) -> Vec<StudyRow> {
    let levels: Vec<Level> = levels.iter().map(|&r| Level::uniform(r)).collect();
    let o: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    let rows = study(&scene("cantilever.json"), &levels, None, &o).expect("runs");
    for r in &rows {
        eprintln!(
            "{overrides:?} {} x {}: tip {:.6} m, error {:+.4}, {}",
            r.rows, r.columns, r.tip_deflection, r.relative_error, r.status
        );
    }
    rows
}

/// The cantilever's convergence study (paper Fig. 3) on the levels CI can
/// afford, run to rest: the error against Timoshenko falls monotonically
/// at about second order. Measured +0.1244 / +0.0189 at 3 × 21 / 5 × 41
/// (observed order 2.72; +0.0036 at 9 × 81, order 2.41, by
/// `tsph-validate cantilever --levels 3,5,9`, 5 minutes); with the
/// tensor-product kernel +0.0965 / +0.0127 (order 2.93). Bounds: the
/// measured errors plus 15 %, the order at least 2.3.
fn converges(kernel: &str, bounds: [f64; 2]) {
    converges_rows(kernel, &cantilever(&[3, 5], &[kernel]), bounds);
}

fn converges_rows(kernel: &str, rows: &[StudyRow], bounds: [f64; 2]) {
    let e: Vec<f64> = rows.iter().map(|r| r.relative_error).collect();
    for (r, bound) in rows.iter().zip(bounds) {
        assert_eq!(r.status, "at_rest", "{kernel}: {} x {}", r.rows, r.columns);
        assert!(r.relative_error.abs() <= bound, "{kernel}: {e:?}");
    }
    assert!(e[1].abs() < e[0].abs(), "{kernel}: {e:?}");
    // the spacing halves from 3 x 21 to 5 x 41
    let order = (e[0].abs() / e[1].abs()).log2();
    assert!(order >= 2.3, "{kernel}: observed order {order}");
}

/// The cantilever's stress field at rest (`StressField`), what converges:
/// the moment at the clamp, +15.1 % / +3.0 % at 3 × 21 / 5 × 41 (order
/// 2.3), the energy account's residual, −34.6 % / −7.2 %, and the median
/// shear-force error, 214 % / 31 % (measured). Bounds: the measured values
/// plus 15 %, the moment's order at least 2. What does not (yet): the
/// worst section's shear force and the odd/even part of σxy (README, "What
/// the stress field of a thin body tells you").
fn stress_converges(rows: &[StudyRow]) {
    let m: Vec<f64> = rows.iter().map(|r| r.stress.clamp_moment_error).collect();
    let e: Vec<f64> = rows.iter().map(|r| r.energy_residual).collect();
    let v: Vec<f64> = rows.iter().map(|r| r.stress.shear_error_median).collect();
    eprintln!("clamp moment {m:?}, energy residual {e:?}, median shear {v:?}");
    for (k, [bm, be, bv]) in [[0.174, 0.398, 2.47], [0.035, 0.083, 0.36]]
        .iter()
        .enumerate()
    {
        assert!(m[k] > 0.0 && m[k] <= *bm, "clamp moment {m:?}");
        assert!(e[k].abs() <= *be, "energy residual {e:?}");
        assert!(v[k] <= *bv, "median shear {v:?}");
    }
    let order = (m[0] / m[1]).log2();
    assert!(order >= 2.0, "clamp moment order {order}");
}

#[test]
#[ignore = "release-mode study: .ci/run runs it with the suite in its optimised `ci` profile"]
fn the_cantilever_converges_monotonically_at_second_order() {
    let rows = cantilever(&[3, 5], &["discretisation.kernel=radial"]);
    converges_rows("discretisation.kernel=radial", &rows, [0.143, 0.0217]);
    stress_converges(&rows);
}

#[test]
#[ignore = "release-mode study: .ci/run runs it with the suite in its optimised `ci` profile"]
fn the_cantilever_converges_monotonically_with_the_tensor_product_kernel() {
    converges("discretisation.kernel=tensor_product", [0.111, 0.0146]);
}

/// A tip load 5 % high is the statics the moment check reads: at the
/// paper's 3 × 21 the clamp moment against the paper's load is then
/// +20.9 % (measured; +15.1 % with the right load), above the study's
/// bound of 17.4 %. (A modulus off does not move a statically determinate
/// beam's stresses; the tip deflection catches it, below.)
#[test]
#[ignore = "release-mode study: .ci/run runs it with the suite in its optimised `ci` profile"]
fn the_cantilever_stress_check_catches_a_load_5_percent_off() {
    let rows = cantilever(
        &[3],
        &["boundaries.3.conditions.0.traction.value.constant=-42000"],
    );
    let m = rows[0].stress.clamp_moment_error;
    eprintln!("clamp moment error with the load 5 % high: {m:+.4}");
    assert!(m > 0.174, "clamp moment error with the load 5 % high: {m}");
}

/// A modulus 5 % high moves the 5 × 41 tip to −3.0 % of Timoshenko's
/// deflection for the paper's E (measured) and fails the 5 × 41 bound of
/// the study (0.0217). This is the direction nearer the bound: 5 % low
/// gives +7.3 % (measured), which the bound catches with more to spare,
/// and one run of 5 × 41 to rest is a minute of CI.
#[test]
#[ignore = "release-mode study: .ci/run runs it with the suite in its optimised `ci` profile"]
fn the_cantilever_study_catches_a_modulus_5_percent_off() {
    let rows = cantilever(&[5], &["material.elastic.youngs_modulus=8.4e9"]);
    let e = rows[0].relative_error;
    assert!(e.abs() > 0.0217, "E = 8.4e9: {e}");
}

/// The shear band at 61 × 121 (the README's finest level, the shipped
/// scene with its hourglass control): the energy account closes with a
/// positive residual below the coarser levels' (measured +1.72 / +1.79 %
/// at 21 × 41 / 41 × 81 in the debug suite, +1.09 % here) and the band is
/// sharper (p99/median of ε̄vp 66.3 against 60.3 at 41 × 81). Bounds: the
/// residual in (0, 1.3 %] (below both coarser levels), p99/median above
/// the 41 × 81 value, 60.3.
#[test]
#[ignore = "release-mode study: .ci/run runs it with the suite in its optimised `ci` profile"]
fn the_shear_band_at_61_by_121_closes_its_energy_and_sharpens() {
    let o = ["geometry.lattice.real_counts=[61, 121]".to_string()];
    let solver = run_to_end(&o).expect("runs and stays stable");
    let e = solver.energy();
    let residual = e.residual() / e.external_work;
    let l = tsph_io::run::localisation(&solver).expect("yielded");
    eprintln!(
        "shear band 61 x 121: residual {:.3} %, p99/median {:.1}",
        100.0 * residual,
        l.p99 / l.median
    );
    assert!(residual > 0.0 && residual <= 0.013, "{residual}");
    assert!(l.p99 / l.median > 60.3, "{}", l.p99 / l.median);
}

/// The shear band's corner under refinement and the yield floor, with the
/// shipped scene's hourglass control that removes the lattice mode
/// (α = 0.1, midpoint; `tests/shear_band.rs`). Measured max ε̄vp at 21 × 41 → 41 × 81:
///
/// | floor r | at the corner | away from it (0.1 m) | p99/median away | residual |
/// | --- | --- | --- | --- | --- |
/// | 0.1 | 0.194 → 0.383 | 0.051 → 0.119 | 28.2 → 47.7 | 1.72 / 1.79 % |
/// | 0.3 | 0.178 → 0.334 | 0.048 → 0.084 | 26.5 → 35.7 | 1.03 / 0.96 % |
/// | 0.5 | 0.161 → 0.308 | 0.043 → 0.064 | 22.6 → 25.3 | 0.59 / 0.57 % |
///
/// The corner's value nearly doubles when the spacing halves at every
/// floor (× 1.97 / 1.88 / 1.91): a singularity, `∝ 1/Δx`, that the floor
/// lowers by a fifth but does not remove; it is not a converging
/// quantity. Away from the corner the band's growth under refinement
/// slows as the floor rises (max × 2.36 / 1.75 / 1.50): the softening
/// localises it. Asserted: the corner's ratio in [1.7, 2.2] at each floor,
/// and the growth away from it falling with the floor.
#[test]
#[ignore = "release-mode study: .ci/run runs it with the suite in its optimised `ci` profile"]
fn the_shear_band_corner_is_singular_at_every_yield_floor() {
    use tsph_validation::shear_band::band_without_corner;
    let corner = [0.5, 0.0];
    let max_strain = |counts: &str, floor: &str| {
        let o = [
            format!("geometry.lattice.real_counts={counts}"),
            format!("material.viscoplastic.yield_floor_ratio={floor}"),
        ];
        let s = run_to_end(&o).expect("runs and stays stable");
        (
            band_without_corner(&s, corner, 0.0).0,
            band_without_corner(&s, corner, 0.1).0,
        )
    };
    let mut growth_away = Vec::new();
    for floor in ["0.1", "0.3", "0.5"] {
        let (c1, a1) = max_strain("[21, 41]", floor);
        let (c2, a2) = max_strain("[41, 81]", floor);
        eprintln!(
            "floor {floor}: corner {c1:.4} → {c2:.4} (× {:.2}), away {a1:.4} → {a2:.4} (× {:.2})",
            c2 / c1,
            a2 / a1
        );
        assert!(
            (1.7..=2.2).contains(&(c2 / c1)),
            "floor {floor}: {}",
            c2 / c1
        );
        growth_away.push(a2 / a1);
    }
    assert!(
        growth_away[0] > growth_away[1] && growth_away[1] > growth_away[2],
        "{growth_away:?}"
    );
}

/// Every shipped study (`studies/*.json`) at its `--quick` set, in release
/// mode, as `scripts/studies --quick` runs them: it reads, every case is a
/// row with a status, at least one is measured, and it writes its five
/// files. The cantilever's quick rows (3 × 21, both kernels) are the
/// convergence study's first level: +0.1244 and +0.0965 (above).
#[test]
#[ignore = "release-mode study: .ci/run runs it with the suite in its optimised `ci` profile"]
fn every_shipped_study_runs_at_its_quick_set() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut files: Vec<_> = std::fs::read_dir(tsph_validation::workspace_root().join("studies"))
        .expect("studies/")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.extension().is_some_and(|e| e == "json"))
        .collect();
    files.sort();
    assert!(files.len() >= 5, "{files:?}");
    // the 2D column's errors, which its 3D twin must reproduce
    let (mut column_2d, mut column_3d) = (Vec::new(), Vec::new());
    for f in &files {
        let name = f.file_stem().expect("stem").to_string_lossy().into_owned();
        let out = dir.path().join(&name);
        let options = tsph_validation::study::RunOptions {
            quick: true,
            force: false,
            quiet: true,
        };
        let r = tsph_validation::study::run(f, &out, options).expect("runs");
        eprintln!("{name}: {} rows", r.rows.len());
        assert!(r.rows.iter().any(|row| row.error.is_some()), "{name}");
        for file in [
            "study.json",
            "study.csv",
            "report.md",
            "pareto.png",
            "pareto.svg",
        ] {
            assert!(out.join(file).is_file(), "{name}: {file}");
        }
        if name == "bar-precision" {
            // rows: 50 f64, 50 f32, 200 f64, 200 f32. Single precision
            // changes the bar's e by 6e-6 (measured at 50 and 200
            // particles, e = 10.9 % and 4.6 %): within 1e-4 (the rounding
            // of a few hundred f32 steps, 6e-8 each, with a margin of 15)
            let e: Vec<f64> = r.rows.iter().filter_map(|row| row.error).collect();
            assert_eq!(e.len(), 4, "{name}");
            assert_eq!(r.rows[1].values[1], "f32");
            for k in [0, 2] {
                assert!((e[k] - e[k + 1]).abs() < 1e-4, "{e:?}");
            }
        }
        if name == "jitter" {
            // 50 particles, regular and jittered by 25 % (seed 1): e 10.98 %
            // and 12.51 % (seeds 1-3: +0.7 to +1.7 points); within 3 points
            let e: Vec<f64> = r.rows.iter().filter_map(|row| row.error).collect();
            assert_eq!(e.len(), 2, "{name}");
            assert!(e[1] > e[0] && e[1] - e[0] < 0.03, "{e:?}");
        }
        if name == "shear-band-precision" {
            // rows: 21 × 41 f64 (the reference), f32, 11 × 21 f64, f32.
            // Single precision adds 6.1e-6 to the probes' RMS difference at
            // 21 × 41 (557 steps of f32 rounding, 6e-8 each, through a
            // softening band) and changes the 11 × 21 error by 3e-7: within
            // 1e-4, a margin of 15 on the measured value
            let e: Vec<Option<f64>> = r.rows.iter().map(|row| row.error).collect();
            let (f32_added, coarse) = (e[1].expect("f32 row"), (e[2], e[3]));
            assert!(f32_added < 1e-4, "{e:?}");
            let (Some(c64), Some(c32)) = coarse else {
                panic!("{e:?}")
            };
            assert!((c64 - c32).abs() < 1e-4 && c64 > 0.1, "{e:?}");
        }
        if name == "cantilever-precision" {
            // rows: 3 × 21 f64, f32. Double precision comes to rest with
            // the tip 12.44 % off Timoshenko; single precision never meets
            // the rest test (kinetic energy below 1e-9 of the energy scale:
            // its rounding keeps the body moving above that) and runs to the
            // step limit, where its energy account is off by 67 % and the
            // row says `suspect` with its diagnosis: a row, not a NaN
            assert!(r.rows[0].status == "at_rest", "{:?}", r.rows[0].status);
            assert!((r.rows[0].error.expect("f64 tip") - 0.1244).abs() < 5e-4);
            let f32_row = &r.rows[1];
            assert!(
                !f32_row.status.starts_with("error")
                    && f32_row.energy_residual.is_some_and(f64::is_finite),
                "{f32_row:?}"
            );
        }
        if name == "extremes-bar" {
            // rows: 5 f64, 5 f32, 50 f64, 50 f32. The coarsest bar completes
            // with its energy account within 5 % (measured −3.56 % in both
            // precisions); its e differs between precisions (0.440 against
            // 0.540) only because f32's Δt puts a sample just inside the
            // window t0 < t < tr that f64's puts on t0: ten steps, a window
            // of two or three samples
            assert!(r.rows.iter().all(|row| row.status == "completed"), "{name}");
            for row in &r.rows[..2] {
                let residual = row.energy_residual.expect("residual");
                assert!(residual.abs() < 0.05, "{name}: {residual}");
            }
        }
        if name == "extremes-column" {
            // rows: 5 × 100 and 5 × 50, each with the tensor-product and the
            // radial kernel. Measured e: 0.0744, 0.0677 at 100 over the
            // height, 0.1010, 0.0918 at 50: each kernel converges
            let e: Vec<f64> = r.rows.iter().filter_map(|row| row.error).collect();
            assert_eq!(e.len(), 4, "{name}");
            assert!(e[0] < e[2] && e[1] < e[3], "{e:?}");
            column_2d = e;
        }
        if name == "extremes-column-3d" {
            // the same rows in 3D. With the tensor-product kernel every row
            // of the 3D operators is the 1D stencil, so the 3D column's e is
            // the 2D column's to round-off (measured 0.074416063111025 and
            // 0.101047236439378 against the 2D 0.074416063110950 and
            // 0.101047236439370: 7.6e-14 apart; a 3D operator, boundary
            // plan or elastic law that differs from the 2D one by more
            // than round-off fails the 1e-9). The radial kernel is a 3D
            // stencil (e 0.0605 and 0.0813) and converges
            let e: Vec<f64> = r.rows.iter().filter_map(|row| row.error).collect();
            assert_eq!(e.len(), 4, "{name}");
            assert!(e[1] < e[3], "{e:?}");
            column_3d = e;
        }
        if name == "cantilever" {
            let e: Vec<f64> = r.rows.iter().filter_map(|row| row.error).collect();
            assert_eq!(e.len(), 2);
            assert!(
                (e[0] - 0.1244).abs() < 5e-4 && (e[1] - 0.0965).abs() < 5e-4,
                "{e:?}"
            );
        }
    }
    assert!(column_2d.len() == 4 && column_3d.len() == 4);
    for k in [0, 2] {
        assert!(
            (column_3d[k] - column_2d[k]).abs() < 1e-9,
            "3D {column_3d:?} against 2D {column_2d:?}"
        );
    }
}

/// The rows of a CSV of numbers whose header is `header`.
fn numeric_csv(path: &std::path::Path, header: &str) -> Vec<Vec<f64>> {
    let csv = std::fs::read_to_string(path).expect("csv");
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some(header), "{}", path.display());
    lines
        .map(|l| l.split(',').map(|x| x.parse().expect("number")).collect())
        .collect()
}

/// `tsph-validate courant-limits --quick`: at h/Δx = 0.9, 1.2, 1.6 the
/// bars' measured limits (step-matrix bisection, four closures) lie within
/// 0.5 % of the von Neumann prediction (measured +0.04 … +0.15 %), the
/// long runs' within 3 % above it (measured +1.1 … +1.7 %), the 2D
/// strip's as the comment below says, and the files are written.
#[test]
#[ignore = "release-mode study: .ci/run runs it with the suite in its optimised `ci` profile"]
fn the_measured_courant_limits_follow_von_neumann() {
    let dir = tempfile::tempdir().expect("tempdir");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_tsph-validate"))
        .args(["courant-limits", "--quick", "--out"])
        .arg(dir.path())
        .output()
        .expect("runs");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in [
        "fig-courant-limits.png",
        "fig-courant-limits.svg",
        "report.md",
    ] {
        assert!(dir.path().join(f).is_file(), "{f}");
    }
    let rows = numeric_csv(
        &dir.path().join("courant-limits.csv"),
        "h_over_dx,von_neumann,symmetry_symmetry,fixed_fixed,free_fixed,free_free,fixed_fixed_long_run",
    );
    assert_eq!(rows.len(), 3);
    for r in &rows {
        let vn = r[1];
        for (k, m) in r[2..6].iter().enumerate() {
            let d = m / vn - 1.0;
            assert!(
                (0.0..0.005).contains(&d),
                "h/dx {}: closure {k}: {m} vs {vn}",
                r[0]
            );
        }
        let d = r[6] / vn - 1.0;
        assert!(
            (0.0..0.03).contains(&d),
            "h/dx {}: long run {} vs {vn}",
            r[0],
            r[6]
        );
    }
    // 2D: the strip between symmetry planes within +0.5 % of the radial
    // kernel's von Neumann limit (measured +0.03 / +0.08 / +0.31 % at h/dx
    // 0.9 / 1.2 / 1.6); fixed and free/fixed ends too at 0.9 and 1.2
    // (+0.03 … +0.08 %), while at 1.6 they have a slowly growing mode at
    // every C (|λ| − 1 ≈ 3e-7 at C = 0.9, written as 0); the tensor-product
    // kernel's limit is the 1D one
    let rows2 = numeric_csv(
        &dir.path().join("courant-limits-2d.csv"),
        "h_over_dx,von_neumann_radial,von_neumann_tensor_product,strip_symmetry_symmetry,strip_fixed_fixed,strip_free_fixed",
    );
    assert_eq!(rows2.len(), 3);
    for (r, one) in rows2.iter().zip(&rows) {
        let vn = r[1];
        assert!((r[2] / one[1] - 1.0).abs() < 1e-4, "{r:?}");
        assert!(vn < 0.99 * r[2], "{r:?}");
        for (k, m) in r[3..6].iter().enumerate() {
            let d = m / vn - 1.0;
            if r[0] > 1.5 && k > 0 {
                assert_eq!(*m, 0.0, "h/dx {}: closure {k}", r[0]);
            } else {
                assert!(
                    (0.0..0.005).contains(&d),
                    "h/dx {}: closure {k}: {m} vs {vn}",
                    r[0]
                );
            }
        }
    }
    for f in ["fig-courant-limits-2d.png", "fig-courant-limits-2d.svg"] {
        assert!(dir.path().join(f).is_file(), "{f}");
    }
}

/// Stiff and soft sources at the extremes, every source update, on the
/// paper's bar (50 particles) and a 6 × 11 shear band to 30 ms: γ = 1e-2 and
/// 1e6 s⁻¹, N = 0 and 10, H = +E/10 and −E/2 (the bar; the band keeps its
/// H = −E/10). Every run ends `completed`, or stops as `unstable` or
/// `suspect` with its diagnosis and its summary written, and nothing
/// non-finite is in its summary or histories. (Measured: the explicit
/// source is unstable on the bar from γ = 1e4 on, stopped at step 14; the
/// implicit one is suspect where stiff softening leaves its energy
/// account; the local return mapping completes every bar case;
/// `studies/sources-bar*.json` score them.)
#[test]
#[ignore = "release-mode study: .ci/run runs it with the suite in its optimised `ci` profile"]
fn every_source_ends_completed_or_diagnosed() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut cases: Vec<(&str, Vec<String>)> = Vec::new();
    for update in ["explicit", "implicit", "local"] {
        for gamma in ["0.01", "1e6"] {
            for n in ["0", "10"] {
                let base = vec![
                    format!("discretisation.source_update={update}"),
                    format!("material.viscoplastic.fluidity={gamma}"),
                    format!("material.viscoplastic.exponent={n}"),
                ];
                for h in ["8e6", "-4e7"] {
                    let mut o = base.clone();
                    o.push(format!("material.viscoplastic.hardening_modulus={h}"));
                    cases.push(("bar-1d.json", o));
                }
                let mut o = base;
                o.push("geometry.lattice.real_counts=[6, 11]".into());
                cases.push(("shear-band.json", o));
            }
        }
    }
    let mut statuses = std::collections::BTreeMap::<String, usize>::new();
    for (k, (name, overrides)) in cases.iter().enumerate() {
        let path = scene(name);
        let sc = tsph_io::load(&path, overrides).expect("scene");
        let out = dir.path().join(format!("{k}"));
        let r = tsph_io::run_scene(
            &sc,
            &path,
            &out,
            &tsph_io::RunOptions::default(),
            &mut |_, _| {},
        );
        let what = format!("{name} {overrides:?}");
        match &r {
            Ok(_) | Err(tsph_io::RunError::Unstable { .. } | tsph_io::RunError::Suspect { .. }) => {
            }
            Err(e) => panic!("{what}: {e}"),
        }
        let summary: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(out.join("summary.json")).expect("summary"),
        )
        .expect("json");
        let status = summary["status"].as_str().expect("status").to_string();
        assert!(
            ["completed", "unstable", "suspect"].contains(&status.as_str()),
            "{what}: {status}"
        );
        assert_eq!(status == "completed", r.is_ok(), "{what}");
        if status != "completed" {
            let diagnosis = summary.to_string();
            assert!(
                diagnosis.contains("step"),
                "{what}: no diagnosis in {diagnosis}"
            );
        }
        for f in ["summary.json", "probes.csv", "energy.csv"] {
            let text = std::fs::read_to_string(out.join(f))
                .expect(f)
                .to_lowercase();
            assert!(
                !text.contains("nan") && !text.contains("inf"),
                "{what}: non-finite in {f}"
            );
        }
        *statuses.entry(format!("{name} {status}")).or_default() += 1;
    }
    eprintln!("{statuses:?}");
}

/// The elastic bar over 10⁶ steps (81.6 s, 4.4 s of wall time in release):
/// the driven end pushes at v0 = 1 m/s for t0 = 2.5 ms and is then held, so
/// the bar keeps a uniform static compression v0 t0 / L whose energy is
/// E (v0 t0 / L)² L / 2 = 250 J (unit section), and the wave energy on top
/// of it has no physical sink. Measured: the scheme's own dissipation
/// (|λ| < 1 for every non-uniform mode) takes the wave energy out, K falls
/// to 1.9e-24 J and E ends at 252.354 J (+0.94 % of the static energy: the
/// discrete pulse), K + E (sampled every 1000 steps) never exceeds its
/// first value after the pulse (744.9 J) and rises from one sample to the
/// next by at most 3.8e-4 (bound 1e-3: the discrete energy is not the
/// scheme's invariant, it wobbles while the waves decay), and over the last
/// 10⁵ steps it drifts by 5e-10 of itself (bound 1e-8). The run is
/// `suspect` by its energy account (73 % of the work is the numerical
/// dissipation, above the 50 % limit), which is what a run that loses its
/// waves must be called. Bound on E: 2 % of the static energy (measured
/// 0.94 %); a modulus 5 % off moves the static energy by 5 %.
#[test]
#[ignore = "release-mode study: .ci/run runs it with the suite in its optimised `ci` profile"]
fn a_million_elastic_steps_keep_the_static_energy_and_never_grow() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = scene("bar-1d-elastic.json");
    let run = |modulus: f64| -> Vec<Vec<f64>> {
        let sets: Vec<String> = [
            "time.end=81.632653",
            "time.frames=2",
            "time.probe_every=1000",
        ]
        .iter()
        .map(|s| s.to_string())
        .chain([format!("material.elastic.youngs_modulus={modulus}")])
        .collect();
        let sc = tsph_io::load(&path, &sets).expect("scene");
        let out = dir.path().join(format!("{modulus}"));
        let r = tsph_io::run_scene(
            &sc,
            &path,
            &out,
            &tsph_io::RunOptions::default(),
            &mut |_, _| {},
        );
        assert!(matches!(r, Err(tsph_io::RunError::Suspect { .. })), "{r:?}");
        let csv = std::fs::read_to_string(out.join("energy.csv")).expect("energy.csv");
        csv.lines()
            .skip(1)
            .map(|l| l.split(',').map(|x| x.parse().expect("number")).collect())
            .collect()
    };
    let static_energy = 8e7 * (1.0f64 * 0.0025 / 1.0).powi(2) / 2.0;
    let rows = run(8e7);
    assert!(rows.len() > 900, "{}", rows.len());
    let last = rows.last().expect("rows");
    assert!((last[0] - 81.632653).abs() < 1e-3, "{last:?}");
    let (kinetic, elastic) = (last[2], last[3]);
    assert!(kinetic < 1e-12, "{kinetic}");
    let off = elastic / static_energy - 1.0;
    assert!(
        off.abs() < 0.02,
        "static energy {elastic} J against {static_energy} J"
    );
    let after: Vec<f64> = rows
        .iter()
        .filter(|r| r[0] > 0.0025)
        .map(|r| r[2] + r[3])
        .collect();
    for (k, w) in after.windows(2).enumerate() {
        assert!(
            w[1] <= after[0] * (1.0 + 1e-9),
            "K + E above its first value after the pulse at row {k}: {}",
            w[1]
        );
        assert!(
            w[1] <= w[0] * (1.0 + 1e-3),
            "K + E rose by more than 1e-3 in 1000 steps: {} -> {}",
            w[0],
            w[1]
        );
    }
    let tail = &after[after.len() - 100..];
    let drift = (tail[tail.len() - 1] - tail[0]).abs() / tail[0];
    assert!(drift < 1e-8, "drift {drift}");
    eprintln!(
        "static energy {elastic} J ({:+.3} %), drift over the last 1e5 steps {drift:.2e}",
        100.0 * off
    );
    // the same run with the modulus 5 % high, scored against the nominal
    // static energy: 5 % off, outside the bound
    let wrong = run(8.4e7);
    let e = wrong.last().expect("rows")[3];
    assert!((e / static_energy - 1.0).abs() > 0.02, "{e}");
}
