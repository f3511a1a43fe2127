//! The reproduction command writes its figures and report (reduced levels).

#[test]
fn validate_bar_writes_figures_and_report() {
    let dir = tempfile::tempdir().expect("tempdir");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_tsph-validate"))
        .args(["bar", "--out"])
        .arg(dir.path())
        .args(["50", "100"])
        .output()
        .expect("starts");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let png = std::fs::read(dir.path().join("fig1-bar.png")).expect("png");
    assert!(
        png.len() > 10_000 && png.starts_with(b"\x89PNG"),
        "{} bytes",
        png.len()
    );
    let svg = std::fs::read_to_string(dir.path().join("fig1-bar.svg")).expect("svg");
    assert!(
        svg.contains("<svg") && svg.contains("eq. 25"),
        "legend text in the SVG"
    );
    let md = std::fs::read_to_string(dir.path().join("report.md")).expect("report");
    assert!(md.contains("| 50 |") && md.contains("| 100 |") && md.contains("fig1-bar.png"));
}
