//! The study runner on the shipped studies, reduced (`--quick`): the files
//! it writes, the rows, a re-run that reuses them, `--force`, and study
//! files it refuses.

use tsph_validation::study::{RunOptions, run};
use tsph_validation::workspace_root;

fn quick() -> RunOptions {
    RunOptions {
        quick: true,
        force: false,
        quiet: true,
    }
}

/// The bar study at its first two values per axis (25 and 50 particles,
/// C = 0.4 and 0.8, h/Δx = 0.9 and 1.3, the explicit and the implicit
/// source) and the three baselines at both
/// resolutions: every row measured against eq. 25, the Taylor-SPH errors
/// those of the bar tests (e = 0.110 at 50 particles, C = 0.8, h/Δx =
/// 0.9: `tests/bar.rs`), the front non-empty, every file written and
/// readable; a second run reuses every Taylor-SPH row (same resolved
/// scene), `--force` runs them again.
#[test]
fn the_bar_study_writes_its_rows_tables_and_figure_and_reuses_its_cases() {
    let dir = tempfile::tempdir().expect("tempdir");
    let file = workspace_root().join("studies/bar.json");
    let r = run(&file, dir.path(), quick()).expect("the study runs");
    assert_eq!(r.rows.len(), 16 + 3 * 2, "{:?}", r.rows.len());
    assert!(
        r.rows
            .iter()
            .all(|row| row.error.is_some() && row.status == "completed")
    );
    let paper = r
        .rows
        .iter()
        .find(|row| {
            row.method == "tsph"
                && row.values
                    == [
                        serde_json::json!([50]),
                        serde_json::json!(0.8),
                        serde_json::json!(0.9),
                        serde_json::json!("explicit"),
                    ]
        })
        .expect("the paper's case");
    let e = paper.error.expect("measured");
    assert!((e - 0.1098).abs() < 5e-4, "e at 50 particles: {e}");
    assert!(r.rows.iter().any(|row| row.pareto));
    for m in ["FEM Newmark", "FEM Taylor-Galerkin", "classical SPH"] {
        assert_eq!(
            r.rows.iter().filter(|row| row.method == m).count(),
            2,
            "{m}"
        );
    }
    for f in [
        "study.json",
        "study.csv",
        "report.md",
        "pareto.png",
        "pareto.svg",
    ] {
        let p = dir.path().join(f);
        assert!(p.metadata().map(|m| m.len() > 100).unwrap_or(false), "{f}");
    }
    let csv = std::fs::read_to_string(dir.path().join("study.csv")).expect("csv");
    let mut lines = csv.lines();
    let head = lines.next().expect("header");
    assert!(head.starts_with("method,geometry.lattice.real_counts,discretisation.courant,"));
    assert_eq!(lines.count(), r.rows.len());
    let md = std::fs::read_to_string(dir.path().join("report.md")).expect("report");
    assert!(md.contains("## The cheapest measured settings per error level"));
    assert!(md.contains("is the cheapest"), "the plain statement");
    // a re-run reuses the Taylor-SPH rows: their wall times are the first run's
    let again = run(&file, dir.path(), quick()).expect("the study runs again");
    for (a, b) in r
        .rows
        .iter()
        .zip(&again.rows)
        .filter(|(a, _)| a.method == "tsph")
    {
        assert_eq!(a.wall_time_s, b.wall_time_s, "reused");
        assert_eq!(a, b);
    }
    let forced = run(
        &file,
        dir.path(),
        RunOptions {
            force: true,
            ..quick()
        },
    )
    .expect("forced");
    let same = r
        .rows
        .iter()
        .zip(&forced.rows)
        .filter(|(a, b)| a.method == "tsph" && a.wall_time_s == b.wall_time_s)
        .count();
    assert!(same < 16, "--force runs the cases again");
    for (a, b) in r.rows.iter().zip(&forced.rows) {
        assert_eq!(a.error, b.error, "the same errors");
    }
}

/// The shear band's quick study (6 × 11 and 11 × 21, local and implicit
/// sources) against its finest case: the finest is the reference, the
/// others measured, each with the band's inclination.
#[test]
fn a_finest_study_scores_against_its_finest_case() {
    let dir = tempfile::tempdir().expect("tempdir");
    let file = workspace_root().join("studies/shear-band.json");
    let r = run(&file, dir.path(), quick()).expect("the study runs");
    assert_eq!(r.rows.len(), 4);
    let reference: Vec<_> = r
        .rows
        .iter()
        .filter(|row| row.status.ends_with("(the reference)"))
        .collect();
    assert_eq!(reference.len(), 1);
    assert_eq!(reference[0].values[1], serde_json::json!([11, 21]));
    assert!(reference[0].error.is_none());
    assert_eq!(r.rows.iter().filter(|row| row.error.is_some()).count(), 3);
    assert!(r.rows.iter().all(|row| row.band_inclination_deg.is_some()));
}

/// A bad study file names the file and the field; a case that fails is a
/// row, not an abort.
#[test]
fn bad_studies_are_named_and_failed_cases_are_rows() {
    let dir = tempfile::tempdir().expect("tempdir");
    let scene = workspace_root().join("scenes/bar-1d.json");
    let write = |name: &str, body: String| {
        let p = dir.path().join(name);
        std::fs::write(&p, body).expect("write");
        p
    };
    let scene = scene.to_str().expect("utf8");
    for (body, field) in [
        (
            format!(
                r#"{{"name":"x","scene":"{scene}","reference":"bar","sweep":[{{"path":"a"}}]}}"#
            ),
            "sweep.0",
        ),
        (
            format!(r#"{{"name":"x","scene":"{scene}","reference":"bar","targets":[-1]}}"#),
            "targets",
        ),
        (
            format!(
                r#"{{"name":"x","scene":"{scene}","reference":"timoshenko","baselines":["fem_newmark"]}}"#
            ),
            "baselines",
        ),
        (
            format!(r#"{{"name":"x","scene":"{scene}","reference":"bar","colour":1}}"#),
            "(file)",
        ),
    ] {
        let f = write("bad.json", body);
        let e = run(&f, &dir.path().join("out"), quick()).expect_err("refused");
        let text = e.to_string();
        assert!(text.contains("bad.json") && text.contains(field), "{text}");
    }
    let f = write(
        "fails.json",
        format!(
            r#"{{"name":"x","scene":"{scene}","reference":"bar","sweep":[
                {{"path":"discretisation.courant","values":[0.8, -1, 1.9]}}]}}"#
        ),
    );
    let r = run(&f, &dir.path().join("fails"), quick()).expect("runs");
    assert_eq!(r.rows.len(), 2);
    assert_eq!(r.rows[0].status, "completed");
    assert!(
        r.rows[1].status.starts_with("error: "),
        "{}",
        r.rows[1].status
    );
    assert!(r.rows[1].status.contains("courant"), "{}", r.rows[1].status);
}
