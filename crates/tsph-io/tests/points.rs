//! Particles from a CSV file: the confined column's lattice written out as
//! points (real, virtual and faces) runs like the lattice scene, and bad
//! files are named with their line.

use std::path::{Path, PathBuf};
use tsph_core::Solver;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// Writes the lattice of `scene` as a point CSV and a copy of the scene
/// that reads it; returns the copy's path.
fn as_points(scene: &Path, dir: &Path) -> PathBuf {
    let sc = tsph_io::load(scene, &[]).expect("scene");
    let built = tsph_io::build::<f64, 2>(&sc, scene).expect("builds");
    let p = &built.setup.particles;
    let mut csv = String::from("# the confined column as points\nset,x,y,volume,face,measure\n");
    for (i, (x, v)) in p.real.positions.iter().zip(&p.real.volumes).enumerate() {
        // a particle on two faces (a corner) lists both
        let on: Vec<(&str, f64)> = p
            .faces
            .iter()
            .filter_map(|f| {
                f.particles
                    .iter()
                    .position(|&k| k == i)
                    .map(|k| (f.name.as_str(), f.measures[k]))
            })
            .collect();
        let faces: Vec<&str> = on.iter().map(|f| f.0).collect();
        let measures: Vec<String> = on.iter().map(|f| format!("{:e}", f.1)).collect();
        csv.push_str(&format!(
            "real,{:e},{:e},{:e},{},{}\n",
            x[0],
            x[1],
            v,
            faces.join(";"),
            measures.join(";")
        ));
    }
    for (x, v) in p.virt.positions.iter().zip(&p.virt.volumes) {
        csv.push_str(&format!("virtual,{:e},{:e},{:e},,\n", x[0], x[1], v));
    }
    std::fs::write(dir.join("column.csv"), csv).expect("write csv");
    let mut json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(scene).expect("read")).expect("json");
    json["geometry"] = serde_json::json!({ "points": { "file": "column.csv" } });
    let out = dir.join("column-points.json");
    std::fs::write(&out, serde_json::to_string_pretty(&json).expect("json")).expect("write");
    out
}

#[test]
fn a_lattice_written_as_points_runs_like_the_lattice() {
    let dir = tempfile::tempdir().expect("tempdir");
    let scene = root().join("scenes/confined-column-2d.json");
    let points = as_points(&scene, dir.path());
    let run = |path: &Path| {
        let sc = tsph_io::load(path, &[]).expect("scene");
        let built = tsph_io::build::<f64, 2>(&sc, path).expect("builds");
        let mut s = Solver::new(built.setup).expect("solver");
        for _ in 0..300 {
            s.step().expect("stable");
        }
        s
    };
    let a = run(&scene);
    let b = run(&points);
    assert_eq!(b.particles().real.len(), a.particles().real.len());
    assert_eq!(b.particles().virt.len(), a.particles().virt.len());
    let scale = a
        .state()
        .stress
        .iter()
        .map(|s| s.norm())
        .fold(0.0, f64::max);
    assert!(scale > 0.0);
    let mut compared = 0;
    for (i, x) in a.particles().real.positions.iter().enumerate() {
        let j = b
            .particles()
            .real
            .positions
            .iter()
            .position(|y| (y - x).norm() < 1e-12)
            .expect("every lattice particle is in the point set");
        let ds = (a.state().stress.get(i) - b.state().stress.get(j)).norm();
        assert!(ds <= 1e-9 * scale, "particle {i}: stress differs by {ds}");
        compared += 1;
    }
    assert_eq!(compared, a.particles().real.len());
}

fn error_of(csv: &str) -> String {
    let dir = tempfile::tempdir().expect("tempdir");
    std::fs::write(dir.path().join("p.csv"), csv).expect("write");
    let mut json: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(root().join("scenes/confined-column-2d.json")).expect("read"),
    )
    .expect("json");
    json["geometry"] = serde_json::json!({ "points": { "file": "p.csv" } });
    json["probes"] = serde_json::json!([]);
    json["boundaries"] = serde_json::json!([]);
    let path = dir.path().join("s.json");
    std::fs::write(&path, json.to_string()).expect("write");
    let sc = tsph_io::load(&path, &[]).expect("parses");
    match tsph_io::build::<f64, 2>(&sc, &path) {
        Ok(_) => panic!("accepted: {csv}"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn bad_point_files_are_named_with_the_line_and_the_rule() {
    let head = "set,x,y,volume,face,measure\n";
    let ok = "real,0,0,1,,\nreal,1,0,1,,\nvirtual,0.5,0.5,1,,\n";
    let e = error_of(&format!("{head}{ok}solid,0,1,1,,\n"));
    assert!(e.contains("line 5") && e.contains("set `solid`"), "{e}");
    let e = error_of(&format!("{head}{ok}real,0,abc,1,,\n"));
    assert!(
        e.contains("p.csv") && e.contains("geometry.points.file"),
        "{e}"
    );
    let e = error_of(&format!("{head}{ok}real,0,1,-1,,\n"));
    assert!(e.contains("volume -1 must be > 0"), "{e}");
    let e = error_of(&format!("{head}{ok}real,0,1,1,top,0.5\n"));
    assert!(e.contains("face `top` is not one of"), "{e}");
    let e = error_of(&format!("{head}{ok}real,0,1,1,x_min,\n"));
    assert!(e.contains("needs `measure`"), "{e}");
    let e = error_of(&format!(
        "{head}real,0,0,1,x_min,0.5\nreal,1,1,1,x_min,0.5\nvirtual,0.5,0.5,1,,\n"
    ));
    assert!(e.contains("off the plane"), "{e}");
    let e = error_of(&format!("{head}real,0,0,1,,\nreal,1,0,1,,\n"));
    assert!(e.contains("no virtual particle"), "{e}");
    let e = error_of("set,x,volume\nreal,0,1\nreal,1,1\nvirtual,0.5,1\n");
    assert!(e.contains("needs the column `y`"), "{e}");
    // a missing file
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("s.json");
    let mut json: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(root().join("scenes/confined-column-2d.json")).expect("read"),
    )
    .expect("json");
    json["geometry"] = serde_json::json!({ "points": { "file": "missing.csv" } });
    std::fs::write(&path, json.to_string()).expect("write");
    let sc = tsph_io::load(&path, &[]).expect("parses");
    let Err(e) = tsph_io::build::<f64, 2>(&sc, &path) else {
        panic!("a missing file was accepted");
    };
    let e = e.to_string();
    assert!(e.contains("missing.csv"), "{e}");
}
