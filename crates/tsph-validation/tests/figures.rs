//! The reproduction command writes its figures and report (reduced levels).

fn png_ok(path: &std::path::Path) {
    let png = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(
        png.len() > 10_000 && png.starts_with(b"\x89PNG"),
        "{}: {} bytes",
        path.display(),
        png.len()
    );
}

#[test]
fn validate_bar_writes_figures_and_report() {
    let dir = tempfile::tempdir().expect("tempdir");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_tsph-validate"))
        .args(["bar", "--levels", "50,100", "--out"])
        .arg(dir.path())
        .output()
        .expect("starts");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    png_ok(&dir.path().join("fig1-bar.png"));
    let svg = std::fs::read_to_string(dir.path().join("fig1-bar.svg")).expect("svg");
    assert!(
        svg.contains("<svg") && svg.contains("eq. 25"),
        "legend text in the SVG"
    );
    let md = std::fs::read_to_string(dir.path().join("report.md")).expect("report");
    assert!(md.contains("| 50 |") && md.contains("| 100 |") && md.contains("fig1-bar.png"));
}

/// `tsph-validate all --quick`: the four figures, the comparison table, the
/// cantilever tables and the shear-band statistics, all in one report.
#[test]
fn validate_all_quick_writes_every_figure_and_table() {
    let dir = tempfile::tempdir().expect("tempdir");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_tsph-validate"))
        .args(["all", "--quick", "--out"])
        .arg(dir.path())
        .output()
        .expect("starts");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in [
        "fig1-bar.png",
        "fig2-fem.png",
        "fig3-cantilever.png",
        "fig5-shear-band.png",
    ] {
        png_ok(&dir.path().join(f));
        let svg = dir.path().join(f).with_extension("svg");
        assert!(
            std::fs::read_to_string(&svg).is_ok_and(|s| s.contains("<svg")),
            "{}",
            svg.display()
        );
    }
    let md = std::fs::read_to_string(dir.path().join("report.md")).expect("report");
    for needle in [
        "fig1-bar.png",
        "fig2-fem.png",
        "fig3-cantilever.png",
        "fig5-shear-band.png",
        "| 50 | FEM Newmark |",
        "| 50 | FEM Taylor-Galerkin |",
        "| 50 | classical SPH |",
        "| 50 | Taylor-SPH |",
        "What the paper claims, measured",
        "| 63 | 40 | 3 × 21 |",
        "band inclination",
    ] {
        assert!(md.contains(needle), "report lacks `{needle}`:\n{md}");
    }
    let csv = std::fs::read_to_string(dir.path().join("cantilever.csv")).expect("csv");
    assert!(csv.starts_with(
        "real_particles,virtual_particles,rows,columns,tip_deflection,relative_error,clamp_moment_error,moment_error,shear_error,shear_error_median,shear_odd_even,bending_odd_even,transverse_stress,energy_residual,status,time,wall_time_s\n63,40,3,21,"
    ));
    let json: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("cantilever.json")).expect("json"),
    )
    .expect("valid json");
    assert_eq!(json["levels"][0]["real_particles"], 63);
}
