//! The `tsph` binary: outputs, bad input, protection of earlier results,
//! and the output read back by real VTK readers.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn tsph() -> Command {
    Command::new(env!("CARGO_BIN_EXE_tsph"))
}

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn scene(name: &str) -> PathBuf {
    root().join("scenes").join(name)
}

fn run(args: &[&str]) -> Output {
    tsph().args(args).output().expect("tsph starts")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Runs `sc` into `out` quietly with `--set` overrides and asserts that it
/// succeeded.
fn run_ok(sc: &Path, out: &Path, sets: &[&str]) {
    let o = run(&run_args(sc, out, sets));
    assert!(o.status.success(), "{}", stderr(&o));
}

/// The arguments of a quiet `tsph run` of `sc` into `out` with `--set`
/// overrides.
fn run_args<'a>(sc: &'a Path, out: &'a Path, sets: &[&'a str]) -> Vec<&'a str> {
    let mut args = vec![
        "run",
        sc.to_str().expect("utf8"),
        "--out",
        out.to_str().expect("utf8"),
        "-q",
    ];
    for s in sets {
        args.extend(["--set", s]);
    }
    args
}

/// Asserts a clean failure: non-zero exit that is not a panic (101), and a
/// message containing every one of `needles`.
fn assert_fails(o: &Output, needles: &[&str]) {
    let e = stderr(o);
    assert!(
        !o.status.success(),
        "expected failure, got success; stderr: {e}"
    );
    assert_ne!(o.status.code(), Some(101), "panicked: {e}");
    assert!(!e.contains("panicked"), "{e}");
    for n in needles {
        assert!(e.contains(n), "message lacks `{n}`: {e}");
    }
}

#[test]
fn run_writes_the_output_contract() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("bar");
    let o = run(&[
        "run",
        scene("bar-1d.json").to_str().expect("utf8"),
        "--out",
        out.to_str().expect("utf8"),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let pvds: Vec<_> = std::fs::read_dir(&out)
        .expect("out")
        .filter_map(|e| e.ok())
        .filter(|e| e.path().extension().is_some_and(|x| x == "pvd"))
        .collect();
    assert_eq!(pvds.len(), 1);
    let csv = std::fs::read_to_string(out.join("probes.csv")).expect("probes.csv");
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some("t,stress_at_L,stress_at_mid,velocity_at_mid")
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).expect("summary"))
            .expect("json");
    let steps = summary["steps"].as_u64().expect("steps");
    // the energy account: every term, and the residual is what the others
    // leave of the initial energy (the driven end moves at t = 0) plus the
    // external work
    let energy = std::fs::read_to_string(out.join("energy.csv")).expect("energy.csv");
    let mut erows = energy.lines();
    assert_eq!(
        erows.next(),
        Some("t,external_work,kinetic,elastic,dissipated,damped,hourglass,residual")
    );
    let last: Vec<f64> = erows
        .last()
        .expect("rows")
        .split(',')
        .map(|v| v.parse().expect("number"))
        .collect();
    let (w, k, e, d, m, h, r) = (
        last[1], last[2], last[3], last[4], last[5], last[6], last[7],
    );
    let initial = summary["energy"]["initial"].as_f64().expect("initial");
    assert!(initial > 0.0);
    assert!(
        (initial + w - k - e - d - m - h - r).abs() <= 1e-9 * w.abs(),
        "{last:?}"
    );
    assert_eq!(
        lines.count() as u64,
        steps + 1,
        "one row per step plus t = 0"
    );
    for k in [
        "scene",
        "real_particles",
        "virtual_particles",
        "steps",
        "dt",
        "wall_time_s",
        "energy",
    ] {
        assert!(!summary[k].is_null(), "summary lacks {k}");
    }
    assert_eq!(summary["real_particles"], 50);
    assert_eq!(summary["virtual_particles"], 49);
    for k in [
        "external_work",
        "kinetic",
        "elastic",
        "dissipated",
        "residual",
    ] {
        assert!(summary["energy"][k].is_f64(), "energy lacks {k}");
    }
    // full double precision: the values parse back to the same f64
    let row = csv.lines().nth(80).expect("row");
    for v in row.split(',') {
        let x: f64 = v.parse().expect("number");
        assert_eq!(format!("{x:e}"), v);
    }
}

#[test]
fn bad_input_gives_a_clear_error_and_no_panic() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("o");
    let o = out.to_str().expect("utf8");
    let write = |name: &str, text: &str| {
        let p = dir.path().join(name);
        std::fs::write(&p, text).expect("write");
        p
    };
    let base = std::fs::read_to_string(scene("bar-1d.json")).expect("scene");
    let missing = dir.path().join("nope.json");
    assert_fails(
        &run(&["run", missing.to_str().expect("utf8"), "--out", o]),
        &["nope.json", "cannot read"],
    );
    let bad = write("bad.json", "{ \"name\": ");
    assert_fails(
        &run(&["run", bad.to_str().expect("utf8"), "--out", o]),
        &["bad.json", "invalid JSON", "line"],
    );
    let unknown = write(
        "unknown.json",
        &base.replacen("\"density\"", "\"densty\": 1.0, \"density\"", 1),
    );
    assert_fails(
        &run(&["run", unknown.to_str().expect("utf8"), "--out", o]),
        &["unknown.json", "material", "densty"],
    );
    let sc = scene("bar-1d.json");
    let s = sc.to_str().expect("utf8");
    assert_fails(
        &run(&["run", s, "--out", o, "--set", "material.density=-2000"]),
        &["bar-1d.json", "material.density", "> 0"],
    );
    assert_fails(
        &run(&["run", s, "--out", o, "--set", "discretisation.courant=0"]),
        &["discretisation.courant", "> 0"],
    );
    assert_fails(
        &run(&["run", s, "--out", o, "--set", "discretisation.courant=-1"]),
        &["discretisation.courant"],
    );
    assert_fails(
        &run(&[
            "run",
            s,
            "--out",
            o,
            "--set",
            "material.elastic.poisson_ratio=0.5",
        ]),
        &["poisson_ratio", "(-1, 0.5)"],
    );
    assert_fails(
        &run(&[
            "run",
            s,
            "--out",
            o,
            "--set",
            "boundaries.0.select.side=x_mid",
        ]),
        &["x_mid", "allowed"],
    );
    assert_fails(
        &run(&["run", s, "--out", o, "--set", "probes.0.quantity=pressure"]),
        &["probes.0.quantity", "allowed"],
    );
    assert_fails(
        &run(&[
            "run",
            s,
            "--out",
            o,
            "--set",
            "geometry.lattice.real_counts=[1]",
        ]),
        &["real_counts"],
    );
    assert_fails(
        &run(&["run", s, "--out", o, "--set", "nonsense"]),
        &["nonsense", "PATH=VALUE"],
    );
    assert!(!out.exists(), "no output folder is created for bad input");
}

#[test]
fn earlier_results_are_not_destroyed() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("o");
    let o = out.to_str().expect("utf8");
    let sc = scene("bar-1d.json");
    let s = sc.to_str().expect("utf8");
    assert!(
        run(&["run", s, "--out", o, "-q", "--set", "time.end=0.002"])
            .status
            .success()
    );
    let before = std::fs::read(out.join("summary.json")).expect("summary");
    // bad input into the same folder
    assert_fails(
        &run(&["run", s, "--out", o, "--set", "material.density=0"]),
        &["material.density"],
    );
    // a good run into it without --force
    assert_fails(
        &run(&["run", s, "--out", o, "-q"]),
        &["already holds", "--force"],
    );
    assert_eq!(
        std::fs::read(out.join("summary.json")).expect("summary"),
        before
    );
    // --force replaces it, and leaves files that are not tsph's alone
    std::fs::write(out.join("notes.txt"), "mine").expect("write");
    assert!(
        run(&["run", s, "--out", o, "-q", "--force"])
            .status
            .success()
    );
    assert_ne!(
        std::fs::read(out.join("summary.json")).expect("summary"),
        before
    );
    assert_eq!(
        std::fs::read_to_string(out.join("notes.txt")).expect("notes"),
        "mine"
    );
}

/// `tsph run` of the elastic bar into `out`, quiet, with `--set` for each
/// of `sets`.
fn run_elastic_bar(out: &Path, sets: &[&str]) -> Output {
    let sc = scene("bar-1d-elastic.json");
    let mut args = vec![
        "run",
        sc.to_str().expect("utf8"),
        "--out",
        out.to_str().expect("utf8"),
        "-q",
    ];
    for s in sets {
        args.extend(["--set", s]);
    }
    run(&args)
}

#[test]
fn a_courant_number_above_the_1d_limit_is_refused_before_anything_runs() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("o");
    let o = run_elastic_bar(&out, &["discretisation.courant=1.2"]);
    assert_fails(
        &o,
        &[
            "bar-1d-elastic.json",
            "field `discretisation.courant`",
            "stability limit 1.0535",
            "at most 1.053",
            "allow_unstable_courant",
        ],
    );
    assert!(!out.join("summary.json").exists(), "nothing ran");
}

/// `tsph check` reports the von Neumann limit of the scene's operators;
/// with `--stability` the spectral radius of its own elastic step: none
/// growing on the shipped bar and cantilever (their sets are small enough
/// for the step matrix), a growing mode on the bar forced above its limit.
#[test]
fn check_reports_the_courant_limit_and_with_stability_the_spectral_radius() {
    let check = |name: &str, sets: &[&str]| -> serde_json::Value {
        let mut c = tsph();
        c.arg("check").arg(scene(name)).arg("--stability");
        for s in sets {
            c.args(["--set", s]);
        }
        let o = c.output().expect("runs");
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        serde_json::from_slice(&o.stdout).expect("json")
    };
    let bar = check("bar-1d-elastic.json", &[]);
    assert!(
        (bar["courant_limit"].as_f64().expect("limit") - 1.0535).abs() < 1e-4,
        "{bar}"
    );
    assert_eq!(bar["stability"]["set"], "the scene's own");
    let r = bar["stability"]["spectral_radius"]
        .as_f64()
        .expect("radius");
    assert!(r <= 1.0 + 1e-7, "{bar}");
    let cantilever = check("cantilever.json", &[]);
    assert!((cantilever["courant_limit"].as_f64().expect("limit") - 1.1253).abs() < 1e-4);
    let r = cantilever["stability"]["spectral_radius"]
        .as_f64()
        .expect("radius");
    assert!(r <= 1.0 + 1e-7, "{cantilever}");
    let forced = check(
        "bar-1d-elastic.json",
        &[
            "discretisation.courant=1.2",
            "discretisation.allow_unstable_courant=true",
        ],
    );
    // measured ρ = 1.0228 (at C = 1.1, 4 % above the limit, the 50-particle
    // bar's longest waves grow by only 1.3e-8 per step)
    let r = forced["stability"]["spectral_radius"]
        .as_f64()
        .expect("radius");
    assert!(r > 1.0 + 1e-6, "{forced}");
    assert_eq!(forced["stability"]["verdict"], "a growing mode");
}

#[test]
fn an_unstable_run_stops_with_a_diagnosis() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("o");
    let o = run_elastic_bar(
        &out,
        &[
            "discretisation.courant=3",
            "discretisation.allow_unstable_courant=true",
        ],
    );
    assert_fails(&o, &["unstable", "step", "Courant"]);
    assert_eq!(o.status.code(), Some(3));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).expect("summary"))
            .expect("json");
    assert_eq!(summary["status"], "unstable");
    let csv = std::fs::read_to_string(out.join("probes.csv")).expect("csv");
    assert!(
        !csv.contains("NaN") && !csv.contains("inf"),
        "no NaN written"
    );
}

#[test]
fn help_explains_every_option() {
    let o = run(&["run", "--help"]);
    let h = String::from_utf8_lossy(&o.stdout);
    for k in ["--out", "--set", "--force", "--quiet", "--threads"] {
        assert!(h.contains(k), "{h}");
    }
}

/// The frames of a lattice scene carry the lattice's cells (VTK lines,
/// quadrilaterals, hexahedra: types 3, 9, 12), so that ParaView's Contour,
/// Surface and Plot Over Line work on them as they are; run by
/// `tests/python/contour.py` with Python's `vtk`. With vertex cells, as
/// before, the contour of the 2D column was empty and none of the line's
/// 201 samples was inside a cell.
#[test]
fn lattice_frames_can_be_contoured_and_probed_along_a_line() {
    let Some(python) = python_with_vtk() else {
        return;
    };
    let dir = tempfile::tempdir().expect("tempdir");
    let cases = [
        ("bar-1d.json", "time.end=0.004", "stress_xx", 3, [50, 1, 1]),
        (
            "confined-column-2d.json",
            "time.end=0.004",
            "stress_yy",
            9,
            [5, 100, 1],
        ),
        (
            "confined-column-3d.json",
            "time.end=0.002",
            "stress_zz",
            12,
            [5, 100, 5],
        ),
    ];
    for (file, end, array, kind, counts) in cases {
        let out = dir.path().join(file);
        run_ok(&scene(file), &out, &[end]);
        let o = Command::new(&python)
            .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/contour.py"))
            .arg(&out)
            .arg(array)
            .output()
            .expect("python starts");
        assert!(o.status.success(), "{}", stderr(&o));
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("json");
        let cells: usize = counts.iter().map(|c| c.max(&2) - 1).product();
        assert_eq!(v["points"], counts.iter().product::<usize>(), "{file}");
        assert_eq!(v["cells"], cells, "{file}");
        assert_eq!(v["cell_types"], serde_json::json!([kind]), "{file}");
        assert!(v["contour_cells"].as_u64() > Some(0), "{file}: {v}");
        assert_eq!(v["line_valid"], v["line_samples"], "{file}: {v}");
        let (lo, hi) = (
            v["range"][0].as_f64().expect("lo"),
            v["range"][1].as_f64().expect("hi"),
        );
        assert!(hi > lo, "{file}: the field varies");
        // interpolation within a cell stays within its nodes' values
        let margin = 1e-9 * (hi - lo);
        for x in v["line_values"].as_array().expect("samples") {
            let x = x.as_f64().expect("f64");
            assert!(x >= lo - margin && x <= hi + margin, "{file}: {x}");
        }
    }
}

/// The Python of `TSPH_PYTHON` (with `vtk`), or `None` with a loud note
/// outside CI (in CI its absence fails the test).
fn python_with_vtk() -> Option<String> {
    match std::env::var("TSPH_PYTHON") {
        Ok(p) => Some(p),
        Err(_) => {
            assert!(
                std::env::var("CI").is_err(),
                "CI must set TSPH_PYTHON to a Python with vtk (see .ci/run)"
            );
            eprintln!(
                "NOT RUN: set TSPH_PYTHON to a Python with `vtk` (scripts/test does) to read the output with VTK"
            );
            None
        }
    }
}

/// Reads an output folder with `tests/python/read_output.py` (the `.pvd`
/// parsed as XML, the last frame by `vtkXMLUnstructuredGridReader`).
fn read_with_vtk(python: &str, out: &Path) -> serde_json::Value {
    let o = Command::new(python)
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/read_output.py"))
        .arg(out)
        .output()
        .expect("python starts");
    assert!(o.status.success(), "{}", stderr(&o));
    serde_json::from_slice(&o.stdout).expect("json")
}

/// The values of a point array read by [`read_with_vtk`].
fn values(v: &serde_json::Value, name: &str) -> Vec<f64> {
    v["arrays"][name]["values"]
        .as_array()
        .unwrap_or_else(|| panic!("no array {name}"))
        .iter()
        .map(|x| x.as_f64().expect("f64"))
        .collect()
}

/// `--frame-compression` trades a frame's bytes against its writing time
/// and nothing else: VTK reads the same points, cells and arrays from the
/// frames of a shear-band run stored (level 0), at the default (6) and at
/// 9, every stored frame (the first included) is the largest and level
/// 9's the smallest; a level
/// outside 0..=9 is refused with the flag and the range named, before the
/// output folder is touched.
#[test]
fn every_frame_compression_level_reads_back_the_same_frame() {
    let Some(python) = python_with_vtk() else {
        return;
    };
    let dir = tempfile::tempdir().expect("tempdir");
    let sc = scene("shear-band.json");
    let mut reads = Vec::new();
    let mut sizes = Vec::new();
    for level in [None, Some("0"), Some("9")] {
        let out = dir
            .path()
            .join(format!("level-{}", level.unwrap_or("default")));
        let mut args = run_args(&sc, &out, &["time.end=0.002", "time.frames=2"]);
        if let Some(l) = level {
            args.extend(["--frame-compression", l]);
        }
        let o = run(&args);
        assert!(o.status.success(), "{}", stderr(&o));
        let v = read_with_vtk(&python, &out);
        // every frame's size, the first (written as the outputs open) too
        let files = v["files"].as_array().expect("files");
        let frame_sizes: Vec<u64> = files
            .iter()
            .map(|f| {
                let f = out.join(f.as_str().expect("file name"));
                std::fs::metadata(&f).expect("frame").len()
            })
            .collect();
        assert_eq!(frame_sizes.len(), 3, "t = 0 and 2 intervals");
        sizes.push(frame_sizes);
        reads.push(v);
    }
    assert!(reads[0]["points"].as_u64() > Some(800));
    assert_eq!(reads[0], reads[1], "stored frames read back the default's");
    assert_eq!(reads[0], reads[2], "level 9 reads back the default's");
    for k in 0..3 {
        let (default, stored, nine) = (sizes[0][k], sizes[1][k], sizes[2][k]);
        assert!(stored > default && default > nine, "frame {k}: {sizes:?}");
    }
    let bad = dir.path().join("bad");
    let mut args = run_args(&sc, &bad, &[]);
    args.extend(["--frame-compression", "10"]);
    let o = run(&args);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(
        e.contains("--frame-compression") && e.contains("0..=9"),
        "{e}"
    );
    assert!(!bad.exists(), "a refused option touches no folder");
}

/// `--pieces` on one process: VTK's parallel reader
/// (`vtkXMLPUnstructuredGridReader`, ParaView's) reads from the `.pvtu`
/// of the last frame, and its one piece, the points, cells and arrays of
/// the whole frame of the same run, at the same times; `--pieces` with
/// `--resume` is refused (a resumed run keeps its run's layout).
/// `scripts/mpi-test` reads frames in pieces of 1-4 MPI ranks the same
/// way.
#[test]
fn a_frame_in_pieces_reads_back_the_whole_frame() {
    let Some(python) = python_with_vtk() else {
        return;
    };
    let dir = tempfile::tempdir().expect("tempdir");
    let sc = scene("shear-band.json");
    let mut reads = Vec::new();
    for pieces in [false, true] {
        let out = dir.path().join(format!("pieces-{pieces}"));
        let mut args = run_args(&sc, &out, &["time.end=0.002", "time.frames=2"]);
        if pieces {
            args.push("--pieces");
        }
        let o = run(&args);
        assert!(o.status.success(), "{}", stderr(&o));
        reads.push(read_with_vtk(&python, &out));
    }
    let [mut whole, mut parts] = [reads[0].take(), reads[1].take()];
    assert_eq!(whole["files"][2], "frame_00002.vtu");
    assert_eq!(parts["files"][2], "frame_00002.pvtu");
    assert!(dir.path().join("pieces-true/frame_00002_0.vtu").is_file());
    whole["files"].take();
    parts["files"].take();
    assert!(whole["points"].as_u64() > Some(800));
    assert_eq!(whole, parts, "the frame in pieces reads back the whole one");
    let sc = sc.to_string_lossy();
    let o = run(&["run", &sc, "--out", "x", "--resume", "--pieces"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("--pieces"), "{}", stderr(&o));
}

/// The `.vtu` frames and the `.pvd` collection read by Python's `vtk`
/// (`vtkXMLUnstructuredGridReader`), compared with the solver's own state,
/// for the 1D bar and a 2D viscoplastic shear-band run.
/// CI sets `TSPH_PYTHON` to a virtual environment with `vtk`; elsewhere the
/// test says loudly that it did not run.
#[test]
fn vtk_reader_sees_the_solver_state() {
    let Some(python) = python_with_vtk() else {
        return;
    };
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("o");
    let sc = scene("bar-1d.json");
    let end = "time.end=0.006";
    let frames = "time.frames=10";
    run_ok(&sc, &out, &[end, frames]);
    let v = read_with_vtk(&python, &out);

    // the same scene in-process
    let scene = tsph_io::load(&sc, &[end.to_string()]).expect("scene");
    let built = tsph_io::build::<f64, 1>(&scene, &sc).expect("build");
    let end_time = built.end_time;
    let mut solver = tsph_io::run::prepare_solver(built.setup, &sc).expect("solver");
    for _ in 0..solver.steps_to(end_time) {
        solver.step().expect("stable");
    }
    let st = solver.state();
    let n = st.velocity.len();
    assert_eq!(v["points"], n);
    assert_eq!(v["cells"], n - 1, "the lattice's lines");
    let times = v["times"].as_array().expect("times");
    assert_eq!(times.len(), 11, "t = 0 and 10 intervals");
    assert_eq!(times[0].as_f64(), Some(0.0));
    assert!((times.last().and_then(|t| t.as_f64()).expect("t") - solver.time()).abs() < 1e-15);
    let arr = |name: &str| values(&v, name);
    for name in [
        "velocity",
        "displacement",
        "stress",
        "stress_xx",
        "von_mises_stress",
        "eq_vp_strain",
        "volume",
    ] {
        assert!(v["arrays"][name].is_object(), "missing {name}");
    }
    assert_eq!(v["arrays"]["stress"]["components"], 9);
    assert_eq!(v["arrays"]["velocity"]["components"], 3);
    let (vel, sxx, disp, eq) = (
        arr("velocity"),
        arr("stress_xx"),
        arr("displacement"),
        arr("eq_vp_strain"),
    );
    let coords: Vec<f64> = v["coords"]
        .as_array()
        .expect("coords")
        .iter()
        .map(|x| x.as_f64().expect("f64"))
        .collect();
    for i in 0..n {
        assert_eq!(coords[3 * i], solver.particles().real.positions[i][0]);
        assert_eq!(vel[3 * i], st.velocity[i][0]);
        assert_eq!(disp[3 * i], st.displacement[i][0]);
        assert_eq!(sxx[i], st.stress.component(i, 0));
        assert_eq!(eq[i], st.eq_vp_strain[i]);
    }
    assert!(
        eq.iter().any(|x| *x > 0.0),
        "the frame at 6 ms has yielded particles"
    );

    // a 2D viscoplastic run: every 2D field, against the solver
    let out2 = dir.path().join("band");
    let sc2 = root().join("scenes/shear-band.json");
    let end2 = "time.end=0.012";
    run_ok(&sc2, &out2, &[end2, frames]);
    let v = read_with_vtk(&python, &out2);
    let scene2 = tsph_io::load(&sc2, &[end2.to_string()]).expect("scene");
    let built = tsph_io::build::<f64, 2>(&scene2, &sc2).expect("build");
    let end_time = built.end_time;
    let mut solver = tsph_io::run::prepare_solver(built.setup, &sc2).expect("solver");
    for _ in 0..solver.steps_to(end_time) {
        solver.step().expect("stable");
    }
    let st = solver.state();
    let n = st.velocity.len();
    assert_eq!(v["points"], n);
    for name in [
        "velocity",
        "displacement",
        "stress",
        "stress_xx",
        "stress_yy",
        "stress_xy",
        "stress_zz",
        "von_mises_stress",
        "eq_vp_strain",
    ] {
        assert!(v["arrays"][name].is_object(), "2D output lacks {name}");
    }
    let (vel, disp, tensor, vm, eq) = (
        values(&v, "velocity"),
        values(&v, "displacement"),
        values(&v, "stress"),
        values(&v, "von_mises_stress"),
        values(&v, "eq_vp_strain"),
    );
    for i in 0..n {
        let s = &st.stress.get(i);
        assert_eq!(vel[3 * i + 1], st.velocity[i][1]);
        assert_eq!(disp[3 * i + 1], st.displacement[i][1]);
        // the tensor is row-major 3 × 3: yy at 4, xy at 1 and 3, zz at 8
        assert_eq!(tensor[9 * i + 4], s[1]);
        assert_eq!(tensor[9 * i + 1], s[5]);
        assert_eq!(tensor[9 * i + 3], s[5]);
        assert_eq!(tensor[9 * i + 8], s[2]);
        assert_eq!(eq[i], st.eq_vp_strain[i]);
        // Von Mises from the components, independently of the library
        let m = (s[0] + s[1] + s[2]) / 3.0;
        let j2 = 0.5 * ((s[0] - m).powi(2) + (s[1] - m).powi(2) + (s[2] - m).powi(2))
            + s[3] * s[3]
            + s[4] * s[4]
            + s[5] * s[5];
        assert!(
            (vm[i] - (3.0 * j2).sqrt()).abs() <= 1e-9 * vm[i].max(1.0),
            "particle {i}"
        );
    }
    assert!(
        eq.iter().any(|x| *x > 0.0),
        "the band has started to yield at 12 ms"
    );
}

#[test]
fn check_reports_the_setup_without_running() {
    let sc = scene("shear-band.json");
    let o = run(&["check", sc.to_str().expect("utf8")]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("json");
    assert_eq!(v["real_particles"], 861);
    assert_eq!(v["virtual_particles"], 800);
    assert!(v["dt"].as_f64().expect("dt") > 0.0);
    assert_fails(
        &run(&[
            "check",
            sc.to_str().expect("utf8"),
            "--set",
            "material.elastic.poisson_ratio=0.6",
        ]),
        &["poisson_ratio"],
    );
}

/// Inputs that would run for ever, take no step, exhaust the memory or the
/// thread table, or let garbage be called a result: each is refused before
/// the output folder is touched, with the field and the allowed range, and
/// both `check` and `run` exit with status 1.
#[test]
fn inputs_that_would_hang_or_exhaust_the_machine_are_refused() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("o");
    let o = out.to_str().expect("utf8");
    let bar = scene("bar-1d.json");
    let s = bar.to_str().expect("utf8");
    let cases: [(&[&str], &[&str]); 10] = [
        // c = inf: Δt underflows to 0
        (
            &["material.density=1e-308"],
            &["wave speed", "material.density"],
        ),
        // Δt ≈ 1e148 s: no step before time.end
        (&["material.density=1e308"], &["time.end", "no step"]),
        (
            &["discretisation.courant=1e-308"],
            &["time.end", "time.max_steps"],
        ),
        (&["time.end=1e308"], &["time.end", "time.max_steps"]),
        (&["discretisation.time_step=1e-308"], &["time.max_steps"]),
        (
            &["discretisation.time_step=1e308"],
            &["Courant number", "exceeds 10"],
        ),
        (
            &[
                "geometry.lattice.min=[-1e308]",
                "geometry.lattice.max=[1e308]",
            ],
            &["geometry.lattice.min", "±1e150 m"],
        ),
        (
            &["discretisation.energy_growth_limit=1e300"],
            &["discretisation.energy_growth_limit", "(0, 1000]"],
        ),
        (
            &["material.elastic.youngs_modulus=1e308"],
            &["time.max_steps"],
        ),
        (&["time.max_steps=0"], &["time.max_steps", ">= 1"]),
    ];
    for (sets, needles) in cases {
        for cmd in ["check", "run"] {
            let mut args = vec![cmd, s];
            if cmd == "run" {
                args.extend(["--out", o]);
            }
            for set in sets {
                args.extend(["--set", set]);
            }
            assert_fails(&run(&args), needles);
        }
    }
    let shear = scene("shear-band.json");
    let huge = [
        (shear.clone(), "geometry.lattice.real_counts=[31623,31623]"),
        (shear, "geometry.lattice.real_counts=[100000000,100000000]"),
        (
            scene("confined-column-3d.json"),
            "geometry.lattice.real_counts=[100000000,100000000,100000000]",
        ),
    ];
    for (sc, set) in &huge {
        let sc = sc.to_str().expect("utf8");
        assert_fails(
            &run(&["run", sc, "--out", o, "--set", set]),
            &["geometry.lattice.real_counts", "GB", "available"],
        );
    }
    assert_fails(
        &run(&["run", s, "--out", o, "--threads", "100000"]),
        &["--threads", "must lie in"],
    );
    assert!(!out.exists(), "no output folder is created for bad input");
}

/// Garbage is never called a result: a run whose energy account misses
/// most of the energy supplied (h/Δx = 0.3 on the bar: −98 %) ends
/// `suspect` with exit status 4; a run that goes non-finite (a drive of
/// 1e150 m/s) stops as unstable with exit status 3 and writes no
/// non-finite number; prescribed values whose energy is not finite at
/// t = 0 are refused with exit status 1.
#[test]
fn garbage_is_never_reported_as_completed_and_nothing_non_finite_is_written() {
    let dir = tempfile::tempdir().expect("tempdir");
    let sc = scene("bar-1d.json");
    let s = sc.to_str().expect("utf8");
    let out = dir.path().join("suspect");
    let o = out.to_str().expect("utf8");
    let r = run(&[
        "run",
        s,
        "--out",
        o,
        "-q",
        "--set",
        "discretisation.smoothing_ratio=0.3",
    ]);
    assert_eq!(r.status.code(), Some(4), "{}", stderr(&r));
    assert!(stderr(&r).contains("energy account"), "{}", stderr(&r));
    let summary = std::fs::read_to_string(out.join("summary.json")).expect("summary");
    assert!(summary.contains("\"status\": \"suspect\""), "{summary}");
    // its external work (−969 J) is below minus the energy it held at
    // t = 0 (10 J): suspect at any residual limit
    let out2 = dir.path().join("negative-work");
    let o2 = out2.to_str().expect("utf8");
    let r = run(&[
        "run",
        s,
        "--out",
        o2,
        "-q",
        "--set",
        "discretisation.smoothing_ratio=0.3",
        "--set",
        "discretisation.energy_residual_limit=1",
    ]);
    assert_eq!(r.status.code(), Some(4), "{}", stderr(&r));
    assert!(
        stderr(&r).contains("took out energy the body never held"),
        "{}",
        stderr(&r)
    );
    // the limit is the criterion: the shipped bar (residual 1e-3 or so) is
    // suspect under a limit of 1e-9 and completed under the default
    let out4 = dir.path().join("tight");
    let r = run(&[
        "run",
        s,
        "--out",
        out4.to_str().expect("utf8"),
        "-q",
        "--set",
        "discretisation.energy_residual_limit=1e-9",
    ]);
    assert_eq!(r.status.code(), Some(4), "{}", stderr(&r));
    assert!(stderr(&r).contains("misses"), "{}", stderr(&r));
    let out3 = dir.path().join("nonfinite");
    let o3 = out3.to_str().expect("utf8");
    let drive = "boundaries.0.conditions.0.velocity.value.step.value";
    let r = run(&[
        "run",
        s,
        "--out",
        o3,
        "-q",
        "--set",
        &format!("{drive}=1e150"),
    ]);
    assert_eq!(r.status.code(), Some(3), "{}", stderr(&r));
    for f in ["probes.csv", "energy.csv", "summary.json"] {
        let text = std::fs::read_to_string(out3.join(f))
            .expect(f)
            .to_lowercase();
        assert!(
            !text.contains("nan") && !text.contains("inf"),
            "{f}: {text}"
        );
    }
    assert!(
        std::fs::read_to_string(out3.join("summary.json"))
            .expect("summary")
            .contains("\"status\": \"unstable\"")
    );
    let out4 = dir.path().join("initial");
    let o4 = out4.to_str().expect("utf8");
    assert_fails(
        &run(&["run", s, "--out", o4, "--set", &format!("{drive}=1e200")]),
        &["boundaries", "t = 0", "non-finite"],
    );
    assert!(!out4.exists());
}

/// `--force` removes only what the folder's manifest lists: files that
/// look like outputs but that tsph did not write there (a user's `.pvd`,
/// `.tmp`, an edited frame, a folder named `x.pvd`) make it refuse, with
/// their names, before anything is removed. A folder held by a live run is
/// refused; the lock of a dead process is not. `--out` at a file is
/// refused. A finished run leaves no lock and lists every file it wrote.
#[test]
fn force_removes_only_what_tsph_wrote_and_a_live_run_locks_its_folder() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("o");
    let o = out.to_str().expect("utf8");
    let sc = scene("bar-1d.json");
    let s = sc.to_str().expect("utf8");
    let short = ["--set", "time.end=0.002", "--set", "time.frames=4"];
    let go = |extra: &[&str]| {
        let mut a = vec!["run", s, "--out", o, "-q"];
        a.extend_from_slice(&short);
        a.extend_from_slice(extra);
        run(&a)
    };
    assert!(go(&[]).status.success());
    assert!(!out.join("tsph.lock").exists(), "the lock is released");
    let manifest: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("tsph-manifest.json")).expect("manifest"),
    )
    .expect("json");
    let mut listed: Vec<String> = manifest["files"]
        .as_array()
        .expect("files")
        .iter()
        .map(|f| f.as_str().expect("name").to_string())
        .collect();
    let frames = manifest["frames"].as_u64().expect("frames");
    listed.extend((0..frames).map(|k| format!("frame_{k:05}.vtu")));
    for e in std::fs::read_dir(&out).expect("dir") {
        let name = e.expect("entry").file_name().into_string().expect("utf8");
        assert!(
            name == "tsph-manifest.json" || listed.contains(&name),
            "{name} is not in the manifest {listed:?}"
        );
    }
    let snapshot = |d: &Path| {
        let mut v: Vec<String> = std::fs::read_dir(d)
            .expect("dir")
            .map(|e| e.expect("entry").file_name().into_string().expect("utf8"))
            .collect();
        v.sort();
        v
    };
    // a user's files with output-like names: refused, nothing removed
    for f in [
        "my_combined_view.pvd",
        "thesis_draft.tmp",
        "frame_final_edited.vtu",
    ] {
        std::fs::write(out.join(f), "mine").expect("write");
    }
    let before = snapshot(&out);
    assert_fails(
        &go(&["--force"]),
        &[
            "did not write",
            "my_combined_view.pvd",
            "thesis_draft.tmp",
            "frame_final_edited.vtu",
        ],
    );
    assert_eq!(snapshot(&out), before, "nothing removed");
    for f in [
        "my_combined_view.pvd",
        "thesis_draft.tmp",
        "frame_final_edited.vtu",
    ] {
        std::fs::remove_file(out.join(f)).expect("remove");
    }
    std::fs::create_dir(out.join("x.pvd")).expect("mkdir");
    let before = snapshot(&out);
    assert_fails(&go(&["--force"]), &["x.pvd"]);
    assert_eq!(snapshot(&out), before, "nothing removed");
    std::fs::remove_dir(out.join("x.pvd")).expect("rmdir");
    // a live run's lock refuses, --force or not; a dead one's does not
    let mut child = Command::new("sleep").arg("30").spawn().expect("sleep");
    std::fs::write(out.join("tsph.lock"), child.id().to_string()).expect("lock");
    assert_fails(&go(&["--force"]), &["in use", &child.id().to_string()]);
    child.kill().expect("kill");
    child.wait().expect("wait");
    let r = go(&["--force"]);
    assert!(r.status.success(), "{}", stderr(&r));
    // --out at a file
    let file = dir.path().join("a_file");
    std::fs::write(&file, "x").expect("write");
    assert_fails(
        &run(&["run", s, "--out", file.to_str().expect("utf8"), "-q"]),
        &["not a folder"],
    );
}

/// SIGINT and SIGTERM stop a run cleanly: it finishes the step, writes a
/// last frame and the summary with `"status": "interrupted"` and exits
/// with 130; both CSVs end on the same row, the `.pvd` lists exactly the
/// frames on disk, and neither a `.tmp` nor the lock is left.
#[cfg(unix)]
#[test]
fn a_signal_stops_a_run_cleanly() {
    let dir = tempfile::tempdir().expect("tempdir");
    let sc = scene("bar-1d.json");
    for signal in ["-INT", "-TERM"] {
        let out = dir.path().join(signal.trim_start_matches('-'));
        let child = tsph()
            .args([
                "run",
                sc.to_str().expect("utf8"),
                "--out",
                out.to_str().expect("utf8"),
                "-q",
                "--set",
                "geometry.lattice.real_counts=[4000]",
                "--set",
                "time.end=1",
            ])
            .stderr(std::process::Stdio::piped())
            .spawn()
            .expect("tsph starts");
        // until the run has written its first frame
        let t0 = std::time::Instant::now();
        while !out.join("frame_00000.vtu").exists() {
            assert!(t0.elapsed().as_secs() < 60, "no first frame");
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        std::thread::sleep(std::time::Duration::from_millis(300));
        let killed = Command::new("kill")
            .args([signal, &child.id().to_string()])
            .status()
            .expect("kill");
        assert!(killed.success());
        let o = child.wait_with_output().expect("wait");
        assert_eq!(o.status.code(), Some(130), "{}", stderr(&o));
        let summary = std::fs::read_to_string(out.join("summary.json")).expect("summary");
        assert!(summary.contains("\"status\": \"interrupted\""), "{summary}");
        let rows = |f: &str| {
            std::fs::read_to_string(out.join(f))
                .expect(f)
                .lines()
                .count()
        };
        assert_eq!(rows("probes.csv"), rows("energy.csv"));
        assert!(rows("probes.csv") > 2);
        let names: Vec<String> = std::fs::read_dir(&out)
            .expect("dir")
            .map(|e| e.expect("entry").file_name().into_string().expect("utf8"))
            .collect();
        let frames = names.iter().filter(|n| n.ends_with(".vtu")).count();
        let pvd = std::fs::read_to_string(out.join("bar-1d.pvd")).expect("pvd");
        assert_eq!(pvd.matches("<DataSet").count(), frames);
        assert!(
            !names
                .iter()
                .any(|n| n.ends_with(".tmp") || n == "tsph.lock"),
            "{names:?}"
        );
    }
}

/// Names that would corrupt the outputs or the messages are refused: a
/// probe named `t` (the time column) or holding a control character, an
/// empty group or load name, a group without conditions; a side mirrored
/// two ways names both kinds.
#[test]
fn names_and_conflicts_are_checked_with_their_fields() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("o");
    let o = out.to_str().expect("utf8");
    let bar = scene("bar-1d.json");
    let s = bar.to_str().expect("utf8");
    let cases: [(&str, &[&str]); 4] = [
        ("probes.0.name=t", &["probes.0.name", "`t`"]),
        ("probes.0.name=\"a\\tb\"", &["probes.0.name", "printable"]),
        ("boundaries.0.name=\"\"", &["boundaries.0.name", "empty"]),
        (
            "boundaries.0.conditions=[]",
            &["boundaries.0.conditions", "at least one"],
        ),
    ];
    for (set, needles) in cases {
        assert_fails(&run(&["check", s, "--set", set]), needles);
    }
    assert_fails(
        &run(&["check", s, "--set", "time.end=1e400"]),
        &["time.end=1e400", "out of the range"],
    );
    assert_fails(
        &run(&[
            "check",
            s,
            "--set",
            "material.elastic={\"lame_lambda\":1e308,\"shear_modulus\":1e308}",
        ]),
        &["material.elastic", "not finite"],
    );
    let cantilever = scene("cantilever.json");
    assert_fails(
        &run(&[
            "run",
            cantilever.to_str().expect("utf8"),
            "--out",
            o,
            "--set",
            "boundaries.1.conditions=[{\"traction_free\":{}},{\"symmetry\":{}}]",
        ]),
        &["boundaries", "y_max", "traction_free", "symmetry"],
    );
    assert!(!out.exists());
}

/// A run killed (SIGKILL: no handler, no last write) at `moments` moments
/// from its first frames to its last resumes (`run --resume`, or `tsph
/// resume DIR`, which reads the scene from the checkpoint) from its last
/// checkpoint, or starts again with `--force` when it died before the
/// first one, and always ends with the histories, frames and collection of
/// the run that went through, byte for byte; no partial file is left.
/// Returns how many were resumed.
#[cfg(unix)]
fn killed_runs_resume(name: &str, set: &str, moments: usize, frames_apart: usize) -> usize {
    let dir = tempfile::tempdir().expect("tempdir");
    let sc = scene(name);
    let sc = sc.to_str().expect("utf8");
    let base = ["--set", set, "-q", "--checkpoint-every", "25"];
    let whole = dir.path().join("whole");
    let w = whole.to_str().expect("utf8");
    let o = tsph()
        .args(["run", sc, "--out", w])
        .args(base)
        .output()
        .expect("runs");
    assert!(o.status.success(), "{}", stderr(&o));
    let outputs = |d: &Path| {
        let mut v: Vec<(String, Vec<u8>)> = std::fs::read_dir(d)
            .expect("dir")
            .map(|e| e.expect("entry").path())
            .filter(|p| {
                let n = p.to_string_lossy();
                n.ends_with(".csv") || n.ends_with(".vtu") || n.ends_with(".pvd")
            })
            .map(|p| {
                let name = p.file_name().expect("name").to_string_lossy().into_owned();
                (name, std::fs::read(&p).expect("read"))
            })
            .collect();
        v.sort();
        v
    };
    let reference = outputs(&whole);
    let mut resumed = 0;
    for moment in 0..moments {
        let out = dir.path().join(format!("killed-{moment}"));
        let o_ = out.to_str().expect("utf8");
        let mut child = tsph()
            .args(["run", sc, "--out", o_])
            .args(base)
            .spawn()
            .expect("tsph starts");
        // the run's frames are its clock
        let frame = out.join(format!("frame_{:05}.vtu", frames_apart * moment));
        let t0 = std::time::Instant::now();
        while !frame.exists() && child.try_wait().expect("wait").is_none() {
            assert!(
                t0.elapsed().as_secs() < 120,
                "no frame {}",
                frames_apart * moment
            );
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        let _ = child.kill();
        let _ = child.wait();
        // a kill between the two renames of a checkpoint leaves only the
        // previous one, which the resume falls back to
        let again = if out.join("checkpoint.json").exists()
            || out.join("checkpoint.previous.json").exists()
        {
            resumed += 1;
            "--resume"
        } else {
            "--force"
        };
        // every other resume by `tsph resume DIR`, which reads the scene
        // from the checkpoint
        let o = if again == "--resume" && moment % 2 == 1 {
            tsph().args(["resume", o_, "-q"]).output().expect("runs")
        } else {
            tsph()
                .args(["run", sc, "--out", o_, again])
                .args(base)
                .output()
                .expect("runs")
        };
        assert!(
            o.status.success(),
            "{name}, moment {moment}, {again}: {}",
            stderr(&o)
        );
        let got = outputs(&out);
        assert_eq!(
            got.len(),
            reference.len(),
            "{name}, moment {moment}, {again}"
        );
        for ((n, a), (m, b)) in reference.iter().zip(&got) {
            assert!(
                n == m && a == b,
                "{name}, moment {moment}, {again}: {n} differs"
            );
        }
        let names: Vec<String> = std::fs::read_dir(&out)
            .expect("dir")
            .map(|e| e.expect("entry").file_name().into_string().expect("utf8"))
            .collect();
        assert!(!names.iter().any(|n| n.ends_with(".tmp")), "{names:?}");
    }
    eprintln!("{name}: killed {moments} times, {resumed} resumed");
    resumed
}

/// The long bar (400 particles, 101 frames) killed at 20 moments and the
/// shear band (12 ms, 61 frames) at 10.
#[cfg(unix)]
#[test]
fn a_run_killed_at_any_moment_resumes_to_the_same_bytes() {
    let bar = killed_runs_resume("bar-1d.json", "geometry.lattice.real_counts=[400]", 20, 5);
    assert!(bar >= 10, "the kills mostly came after a checkpoint: {bar}");
    let band = killed_runs_resume("shear-band.json", "time.end=0.012", 10, 6);
    assert!(
        band >= 5,
        "the kills mostly came after a checkpoint: {band}"
    );
}

/// `tsph bench` at two small sizes on one and two threads: every size has
/// its timings per thread count, its traffic (the stages add up to the
/// total, at least the operators' bytes), memory and setup figures; the
/// sizes are met to rounding; a user's scene is scaled the same way; bad
/// options name the option and the range; an existing report is kept
/// unless --force.
#[test]
fn bench_reports_throughput_traffic_and_memory_per_size() {
    let dir = tempfile::tempdir().expect("tmp");
    let out = dir.path().join("bench.json");
    let o = out.to_str().expect("utf8");
    let args = [
        "bench",
        "--particles",
        "400,1.6e3",
        "--threads",
        "1,2",
        "--samples",
        "3",
        "--sample-time",
        "0.01",
        "--out",
        o,
    ];
    let r = run(&args);
    assert!(r.status.success(), "{}", stderr(&r));
    assert!(stderr(&r).contains("M particle-steps/s"), "{}", stderr(&r));
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&out).expect("report")).expect("json");
    assert_eq!(report["dimension"], 2);
    let sizes = report["sizes"].as_array().expect("sizes");
    assert_eq!(sizes.len(), 2);
    for (s, n) in sizes.iter().zip([400.0, 1600.0]) {
        let real = s["real_particles"].as_f64().expect("n");
        assert!((real / n - 1.0).abs() < 0.1, "{s}");
        let b = &s["bytes_per_step_per_real_particle"];
        let total = b["total"].as_f64().expect("total");
        let stages: f64 = b["by_stage"]
            .as_object()
            .expect("stages")
            .values()
            .map(|v| v.as_f64().expect("stage"))
            .sum();
        assert!((stages / total - 1.0).abs() < 1e-9, "{b}");
        // at least the real state read and written once: velocity (2) and
        // the four stress components of plane strain, f64 (the operators
        // store shared row patterns, so the pairs give no lower bound)
        assert!(total > 2.0 * (2.0 + 4.0) * 8.0, "{s}");
        assert!(s["pairs_per_real_particle"].as_f64().expect("pairs") > 20.0);
        // the step's Δt: C Δx / c with C 0.5, Δx the smaller lattice
        // spacing of the 2 m × 1 m strip and c the plane-strain P-wave speed
        // √((λ + 2μ)/ρ) of E 80 MPa, ν 0.3, ρ 2000 kg/m³ (232.05 m/s)
        let count = |a: usize| s["real_counts"][a].as_f64().expect("count");
        let dx = (2.0 / (count(0) - 1.0)).min(1.0 / (count(1) - 1.0));
        let (e, nu, rho) = (8e7_f64, 0.3_f64, 2000.0_f64);
        let c = (e * (1.0 - nu) / ((1.0 + nu) * (1.0 - 2.0 * nu)) / rho).sqrt();
        let dt = 0.5 * dx / c;
        let got = s["dt_s"].as_f64().expect("dt_s");
        assert!(
            (got / dt - 1.0).abs() < 1e-9,
            "dt_s {got} against {dt}: {}",
            s["real_counts"]
        );
        let threads = s["threads"].as_array().expect("threads");
        assert_eq!(threads.len(), 2);
        for t in threads {
            let med = t["step_s"]["median"].as_f64().expect("median");
            assert!(med > 0.0 && med >= t["step_s"]["min"].as_f64().expect("min"));
            assert!(t["time_over_bound"].as_f64().expect("bound") > 0.0);
            // the stages in the step's order, their times most of a step
            // and no more than the slowest sample's
            let stages = t["by_stage"].as_array().expect("by_stage");
            let names: Vec<&str> = stages
                .iter()
                .map(|v| v["stage"].as_str().expect("name"))
                .collect();
            let at = |n: &str| names.iter().position(|&m| m == n).unwrap_or(usize::MAX);
            assert!(
                at("first step") < at("second step") && at("second step") < at("energy account"),
                "{names:?}"
            );
            let sum: f64 = stages
                .iter()
                .map(|v| v["ns_per_real_particle"].as_f64().expect("ns") * real * 1e-9)
                .sum();
            let (lo, hi) = (
                t["step_s"]["min"].as_f64().expect("min"),
                t["step_s"]["max"].as_f64().expect("max"),
            );
            assert!(
                sum <= hi * (1.0 + 1e-9) && sum >= 0.5 * lo,
                "stages {sum} s against a step of {lo}-{hi} s"
            );
        }
        assert!(s["speedup"].as_f64().expect("speedup") > 0.0);
        // one frame timed as a run writes it: its parts within the whole
        let f = &s["frame"];
        let whole = f["total_s"].as_f64().expect("frame time");
        assert!(
            whole > 0.0 && f["write_s"].as_f64().expect("write") <= whole,
            "{f}"
        );
        assert!(f["bytes"].as_f64().expect("bytes") > 1000.0, "{f}");
        assert!(s["setup_s_per_real_particle"].as_f64().expect("setup") > 0.0);
    }
    // the report is kept without --force
    let again = run(&args);
    assert!(!again.status.success());
    assert!(stderr(&again).contains("--force"), "{}", stderr(&again));
    assert!(std::fs::read(&out).expect("kept").len() > 100);
    // a user's scene, scaled, JSON on stdout
    let bar = scene("bar-1d.json");
    let r = run(&[
        "bench",
        "--scene",
        bar.to_str().expect("utf8"),
        "--particles",
        "300",
        "--threads",
        "1",
        "--samples",
        "3",
        "--sample-time",
        "0.01",
    ]);
    assert!(r.status.success(), "{}", stderr(&r));
    let report: serde_json::Value = serde_json::from_slice(&r.stdout).expect("json");
    assert_eq!(report["sizes"][0]["real_particles"], 300);
    assert_eq!(report["problem"], "bar-1d");
    for (bad, says) in [
        (["--particles", "1"], "--particles 1: must lie in 2..=1e9"),
        (["--samples", "2"], "--samples 2: must lie in 3..=101"),
        (["--threads", "0"], "--threads 0 is not allowed"),
        (["--precision", "f16"], "--precision \"f16\" is not allowed"),
    ] {
        let r = run(&[&["bench"][..], &bad[..]].concat());
        assert!(!r.status.success());
        assert!(stderr(&r).contains(says), "{}", stderr(&r));
    }
}

/// `tsph check --ranks N [--decomposition slabs|rcb]`: every rank's block
/// of both sets, together the whole body once; bisection cuts the shear
/// band (21 × 41) into quadrants, so an interior corner rank has three
/// neighbours where a slab has at most two, and a smaller largest halo;
/// another name is refused with the choices named, and the flag needs
/// `--ranks`.
#[test]
fn check_reports_the_blocks_of_either_decomposition() {
    let sc = scene("shear-band.json");
    let sc = sc.to_str().expect("utf8");
    let report = |how: &str| -> serde_json::Value {
        let o = tsph()
            .args(["check", sc, "--ranks", "4", "--decomposition", how])
            .output()
            .expect("tsph");
        assert!(o.status.success(), "{}", stderr(&o));
        serde_json::from_slice(&o.stdout).expect("json")
    };
    let (slabs, rcb) = (report("slabs"), report("rcb"));
    for r in [&slabs, &rcb] {
        let per: &Vec<serde_json::Value> =
            r["decomposition"]["per_rank"].as_array().expect("ranks");
        let sum = |k: &str| per.iter().map(|p| p[k].as_u64().expect(k)).sum::<u64>();
        assert_eq!(Some(sum("real_particles")), r["real_particles"].as_u64());
        assert_eq!(
            Some(sum("virtual_particles")),
            r["virtual_particles"].as_u64()
        );
    }
    let most = |r: &serde_json::Value, k: &str| {
        (r["decomposition"]["per_rank"]
            .as_array()
            .expect("ranks")
            .iter())
        .map(|p| p[k].as_u64().expect(k))
        .max()
    };
    assert_eq!(most(&slabs, "neighbours"), Some(2));
    assert_eq!(most(&rcb, "neighbours"), Some(3));
    assert!(most(&rcb, "real_halo") < most(&slabs, "real_halo"));
    assert!(
        rcb["decomposition"]["blocks"]
            .as_str()
            .is_some_and(|b| b.contains("bisection"))
    );
    let o = tsph()
        .args(["check", sc, "--ranks", "4", "--decomposition", "strips"])
        .output()
        .expect("tsph");
    assert!(!o.status.success());
    assert!(stderr(&o).contains("`slabs` or `rcb`"), "{}", stderr(&o));
    let o = tsph()
        .args(["check", sc, "--decomposition", "rcb"])
        .output()
        .expect("tsph");
    assert!(!o.status.success(), "--decomposition without --ranks");
}
