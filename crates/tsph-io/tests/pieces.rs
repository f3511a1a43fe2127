//! Frames in pieces (`RunOptions::pieces`, `tsph run --pieces`): on 1 and
//! 3 ranks (threads of this process, `tsph_core::decomposition::Threads`),
//! every frame read back through its `.pvtu` by vtkio's reader (not this
//! crate's writer) holds the points, fields and cells of the whole frame
//! of a run on one rank, each cell once; the histories are the same bytes
//! and the ranks' checkpoint parts hold the whole checkpoint's state; the
//! folder is accounted for (`--force` replaces it) and a run in pieces
//! resumes from its parts on another rank count to the same frames.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use tsph_io::{RunOptions, load, run_scene};
use vtkio::model::{Attribute, DataSet, IOBuffer, Piece, VertexNumbers, Vtk};

fn scene(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../scenes")
        .join(name)
}

/// A run of `name` (with `set`) into `out` on `ranks` thread-ranks.
fn run_on(name: &str, set: &[&str], ranks: usize, out: &Path, opts: RunOptions) {
    let path = scene(name);
    let set: Vec<String> = set.iter().map(|s| s.to_string()).collect();
    let sc = load(&path, &set).expect("scene");
    for (r, result) in tsph_io::run_on_threads(&sc, &path, out, &opts, ranks)
        .into_iter()
        .enumerate()
    {
        result.unwrap_or_else(|e| panic!("{name}, rank {r} of {ranks}: {e}"));
    }
}

fn f64s(b: &IOBuffer) -> Vec<f64> {
    match b {
        IOBuffer::F64(v) => v.clone(),
        other => panic!("not f64: {other:?}"),
    }
}

/// What a frame shows, keyed by each point's reference position (bits):
/// every field's values at the point, and the cells as lists of corner
/// positions.
#[derive(Debug, PartialEq)]
struct Shown {
    points: BTreeMap<[u64; 3], BTreeMap<String, Vec<u64>>>,
    cells: Vec<Vec<[u64; 3]>>,
}

fn add_piece(shown: &mut Shown, vtk_piece: &vtkio::model::UnstructuredGridPiece) {
    let pts = f64s(&vtk_piece.points);
    let key = |i: usize| -> [u64; 3] { std::array::from_fn(|d| pts[3 * i + d].to_bits()) };
    let n = pts.len() / 3;
    for i in 0..n {
        let mut fields = BTreeMap::new();
        for a in &vtk_piece.data.point {
            let Attribute::DataArray(d) = a else {
                panic!("a field attribute")
            };
            let v = f64s(&d.data);
            let c = v.len() / n;
            fields.insert(
                d.name.clone(),
                v[c * i..c * (i + 1)].iter().map(|x| x.to_bits()).collect(),
            );
        }
        // a point on a cut is in each piece with a cell there: the same
        // values in each
        if let Some(before) = shown.points.insert(key(i), fields.clone()) {
            assert_eq!(before, fields, "a point shared by two pieces differs");
        }
    }
    let VertexNumbers::XML {
        connectivity,
        offsets,
    } = &vtk_piece.cells.cell_verts
    else {
        panic!("legacy cells")
    };
    let mut start = 0;
    for &end in offsets {
        let end = end as usize;
        shown.cells.push(
            connectivity[start..end]
                .iter()
                .map(|&j| key(j as usize))
                .collect(),
        );
        start = end;
    }
}

/// A frame file (`.vtu`, or `.pvtu` with its pieces) as vtkio reads it.
fn shown(path: &Path) -> Shown {
    let mut vtk = Vtk::import(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    vtk.load_all_pieces()
        .unwrap_or_else(|e| panic!("{}: pieces: {e}", path.display()));
    let DataSet::UnstructuredGrid { pieces, .. } = &vtk.data else {
        panic!("not an unstructured grid")
    };
    let mut s = Shown {
        points: BTreeMap::new(),
        cells: Vec::new(),
    };
    for p in pieces {
        let Piece::Inline(p) = p else {
            panic!("a piece not loaded")
        };
        add_piece(&mut s, p);
    }
    s.cells.sort();
    s
}

/// The frame files the `.pvd` in `dir` lists.
fn listed(dir: &Path) -> Vec<String> {
    let pvd = std::fs::read_dir(dir)
        .expect("folder")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .find(|p| p.extension().is_some_and(|x| x == "pvd"))
        .expect("a .pvd");
    let text = std::fs::read_to_string(pvd).expect("pvd");
    text.split("file=\"")
        .skip(1)
        .map(|t| t[..t.find('"').expect("quote")].to_string())
        .collect()
}

fn bytes(dir: &Path, name: &str) -> Vec<u8> {
    std::fs::read(dir.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"))
}

/// The checkpoint in `dir` (its envelope's contents).
fn checkpoint(dir: &Path) -> serde_json::Value {
    let c: serde_json::Value =
        serde_json::from_slice(&bytes(dir, "checkpoint.json")).expect("checkpoint");
    c["checkpoint"].clone()
}

/// Rank `r`'s part of the checkpoint in `dir` (its envelope's contents).
fn checkpoint_part(dir: &Path, r: usize) -> serde_json::Value {
    let name = tsph_io::resume::part_name(r);
    let c: serde_json::Value = serde_json::from_slice(&bytes(dir, &name)).expect("part");
    c["checkpoint"].clone()
}

#[test]
fn frames_in_pieces_show_the_whole_frames_on_any_rank_count() {
    // the shear band (quadrilaterals, hourglass pairs, a viscoplastic
    // state) and the 3D column (hexahedra, slabs along its long axis)
    for (name, set, every) in [
        (
            "shear-band.json",
            vec!["time.end=0.003", "time.frames=3"],
            7,
        ),
        (
            "confined-column-3d.json",
            vec!["time.end=2e-4", "time.frames=2"],
            2,
        ),
    ] {
        let whole = tempfile::tempdir().expect("tmp");
        let opts = RunOptions {
            checkpoint_every: Some(tsph_io::resume::CheckpointEvery::Steps(every)),
            ..Default::default()
        };
        run_on(name, &set, 1, whole.path(), opts.clone());
        let frames = listed(whole.path());
        assert!(frames.len() >= 3, "{name}: {frames:?}");
        for ranks in [1, 3] {
            let dir = tempfile::tempdir().expect("tmp");
            let opts = RunOptions {
                pieces: true,
                ..opts.clone()
            };
            run_on(name, &set, ranks, dir.path(), opts);
            let parts = listed(dir.path());
            assert_eq!(parts.len(), frames.len(), "{name} on {ranks}: frames");
            for (k, (a, b)) in frames.iter().zip(&parts).enumerate() {
                assert_eq!(b, &tsph_io::output::pvtu_name(k));
                let (x, y) = (shown(&whole.path().join(a)), shown(&dir.path().join(b)));
                assert_eq!(x.points.len(), y.points.len(), "{name} {b}: points");
                assert!(x.points == y.points, "{name} on {ranks} ranks: {b}: fields");
                assert!(x.cells == y.cells, "{name} on {ranks} ranks: {b}: cells");
                for r in 0..ranks {
                    let piece = tsph_io::output::piece_name(k, r);
                    assert!(dir.path().join(&piece).is_file(), "{piece}");
                }
                let next = tsph_io::output::piece_name(k, ranks);
                assert!(!dir.path().join(&next).exists(), "{next}");
            }
            for f in ["probes.csv", "energy.csv"] {
                assert!(
                    bytes(whole.path(), f) == bytes(dir.path(), f),
                    "{name} on {ranks} ranks: {f}"
                );
            }
            // the same checkpoint but for the names of the frames it lists,
            // its state in one part per rank
            let (a, b) = (checkpoint(whole.path()), checkpoint(dir.path()));
            assert_eq!(a["rows"], b["rows"], "{name} on {ranks}: rows");
            assert_eq!(b["pieces"], ranks, "{name} on {ranks}: parts");
            for k in ["time", "steps", "ledger"] {
                assert!(a["solver"][k] == b["solver"][k], "{name} on {ranks}: {k}");
            }
            let state = &a["solver"]["state"];
            let n = state["velocity"].as_array().expect("velocity").len();
            let mut assembled = serde_json::json!({});
            for field in ["velocity", "stress", "displacement", "eq_vp_strain"] {
                let len = state[field].as_array().expect(field).len();
                assembled[field] = vec![serde_json::Value::Null; len].into();
            }
            let mut covered = 0;
            for r in 0..ranks {
                let part = checkpoint_part(dir.path(), r);
                assert!(part["solver"]["steps"] == a["solver"]["steps"]);
                let mut k = 0;
                for run in part["runs"].as_array().expect("runs") {
                    let (from, to) = (run[0].as_u64().unwrap(), run[1].as_u64().unwrap());
                    for i in from as usize..to as usize {
                        for field in ["velocity", "stress", "displacement", "eq_vp_strain"] {
                            if let Some(v) = part["solver"]["state"][field].get(k) {
                                assembled[field][i] = v.clone();
                            }
                        }
                        k += 1;
                        covered += 1;
                    }
                }
            }
            assert_eq!(covered, n, "{name} on {ranks}: every particle once");
            assert!(&assembled == state, "{name} on {ranks}: the parts' state");
            // every file is the run's: --force replaces the folder whole
            let again = RunOptions {
                force: true,
                ..Default::default()
            };
            run_on(name, &set, 1, dir.path(), again);
            let left: Vec<String> = std::fs::read_dir(dir.path())
                .expect("folder")
                .filter_map(|e| e.ok()?.file_name().into_string().ok())
                .filter(|n| {
                    n.contains("pvtu") || n.matches('_').count() > 1 || n.starts_with("checkpoint_")
                })
                .collect();
            assert!(left.is_empty(), "{name}: left by --force: {left:?}");
        }
    }
}

/// A copy of the folder `dir` with both copies of rank `r`'s checkpoint
/// part damaged (a bit flipped in the middle).
fn with_part_damaged(dir: &Path, r: usize) -> tempfile::TempDir {
    let copy = tempfile::tempdir().expect("tmp");
    for e in std::fs::read_dir(dir).expect("folder") {
        let e = e.expect("entry");
        std::fs::copy(e.path(), copy.path().join(e.file_name())).expect("copy");
    }
    for f in [
        format!("checkpoint_{r}.json"),
        format!("checkpoint_{r}.previous.json"),
    ] {
        let mut b = bytes(copy.path(), &f);
        let at = b.len() / 2;
        b[at] ^= 1;
        std::fs::write(copy.path().join(f), b).expect("damage");
    }
    copy
}

#[test]
fn a_run_in_pieces_resumes_on_another_rank_count_to_the_same_frames() {
    let set = ["time.end=0.003", "time.frames=6"];
    let opts = RunOptions {
        pieces: true,
        ..Default::default()
    };
    let through = tempfile::tempdir().expect("tmp");
    run_on("shear-band.json", &set, 2, through.path(), opts.clone());
    // the 3-rank run, with a checkpoint every 9 steps, runs to its end;
    // resumed from a checkpoint on 2 ranks, it writes again the frames
    // after it, as a run killed past that checkpoint would
    let cut = tempfile::tempdir().expect("tmp");
    let every = RunOptions {
        checkpoint_every: Some(tsph_io::resume::CheckpointEvery::Steps(9)),
        ..opts.clone()
    };
    run_on("shear-band.json", &set, 3, cut.path(), every);
    // as a kill between the ranks' parts and the head would leave it: the
    // head one checkpoint behind its parts, which kept the ones before
    let head = bytes(cut.path(), "checkpoint.previous.json");
    std::fs::write(cut.path().join("checkpoint.json"), head).expect("head");
    let resume = RunOptions {
        resume: true,
        ..Default::default()
    };
    // a part that matches neither is refused, with the file named
    let damaged = with_part_damaged(cut.path(), 1);
    let path = scene("shear-band.json");
    let sc = load(&path, &set.map(String::from)).expect("scene");
    let refused = run_scene(&sc, &path, damaged.path(), &resume, &mut |_, _| {});
    let msg = refused.expect_err("a damaged part").to_string();
    assert!(msg.contains("checkpoint_1.json"), "{msg}");
    // on 3 ranks each rank reads only the parts of its own particles and
    // halo, so the first rank does not read the last part: a last part
    // damaged is still every rank's error, the same one (a part one rank
    // cannot read makes every rank read every part)
    let last = with_part_damaged(cut.path(), 2);
    let spans = checkpoint(cut.path())["spans"].clone();
    assert_eq!(spans.as_array().map(Vec::len), Some(3), "{spans}");
    let errors: Vec<String> = tsph_io::run_on_threads(&sc, &path, last.path(), &resume, 3)
        .into_iter()
        .map(|r| r.expect_err("a damaged part").to_string())
        .collect();
    for (r, e) in errors.iter().enumerate() {
        assert!(e.contains("checkpoint_2.json"), "rank {r}: {e}");
        assert_eq!(e, &errors[0], "rank {r}");
    }
    run_on("shear-band.json", &set, 2, cut.path(), resume);
    let (a, b) = (listed(through.path()), listed(cut.path()));
    assert_eq!(a, b, "the frames listed");
    for f in &a {
        assert!(
            shown(&through.path().join(f)) == shown(&cut.path().join(f)),
            "{f}"
        );
    }
    for f in ["probes.csv", "energy.csv"] {
        assert!(bytes(through.path(), f) == bytes(cut.path(), f), "{f}");
    }
    // the frames after the checkpoint were written again on 2 ranks: no
    // piece of the third rank is left beside them
    let m = tsph_io::output::read_manifest(cut.path()).expect("manifest");
    assert_eq!(m.pieces, 3);
    let kept = checkpoint(cut.path())["frames"]
        .as_array()
        .expect("frames")
        .len();
    for k in kept..a.len() {
        let third = tsph_io::output::piece_name(k, 2);
        assert!(!cut.path().join(&third).exists(), "{third} left");
    }
}
