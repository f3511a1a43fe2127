//! A run interrupted (or killed after a checkpoint) and resumed writes the
//! same histories and frames, byte for byte, as one that ran through; a
//! resume with another scene, or without a checkpoint, is refused.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use tsph_io::{RunError, RunOptions, load, resume, run_scene};

fn scene(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../scenes")
        .join(name)
}

/// Runs `name` into `out`; with `stop_at`, raises the interrupt flag after
/// that step (as a signal would).
fn go(
    name: &str,
    overrides: &[String],
    out: &Path,
    opts: RunOptions,
    stop_at: Option<u64>,
) -> Result<tsph_io::Summary, RunError> {
    let path = scene(name);
    let sc = load(&path, overrides).expect("scene");
    let flag = Arc::new(AtomicBool::new(false));
    let opts = RunOptions {
        interrupt: Some(flag.clone()),
        ..opts
    };
    let mut progress = |k: u64, _: u64| {
        if stop_at == Some(k) {
            flag.store(true, Ordering::Relaxed);
        }
    };
    run_scene(&sc, &path, out, &opts, &mut progress)
}

/// Every history, frame and collection of `a` equals that of `b`.
fn same_outputs(a: &Path, b: &Path) {
    let mut names: Vec<String> = std::fs::read_dir(a)
        .expect("folder")
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter(|n| n.ends_with(".csv") || n.ends_with(".vtu") || n.ends_with(".pvd"))
        .collect();
    names.sort();
    assert!(names.iter().any(|n| n.ends_with(".vtu")), "{names:?}");
    for n in &names {
        let (x, y) = (std::fs::read(a.join(n)), std::fs::read(b.join(n)));
        assert!(x.expect("read") == y.expect("read"), "{n} differs");
    }
    let count = |d: &Path| {
        std::fs::read_dir(d)
            .expect("folder")
            .filter_map(|e| e.ok()?.file_name().into_string().ok())
            .filter(|n| n.ends_with(".vtu"))
            .count()
    };
    assert_eq!(count(a), count(b), "frame count");
    // the manifest counts the frames once, the interruption's last frame
    // (written after the checkpoint, then again by the resumed run)
    // included
    let frames = |d: &Path| {
        let m = std::fs::read_to_string(d.join("tsph-manifest.json")).expect("manifest");
        let v: serde_json::Value = serde_json::from_str(&m).expect("json");
        v["frames"].as_u64()
    };
    assert_eq!(frames(a), frames(b), "the manifest's frame count");
}

#[test]
fn an_interrupted_run_resumes_to_the_same_bytes() {
    let dir = tempfile::tempdir().expect("tmp");
    for (k, (name, overrides, stop)) in [
        ("bar-1d.json", vec![], 77),
        ("shear-band.json", vec!["time.end=0.012".to_string()], 170),
        // single precision: the checkpoint holds f32 values exactly
        (
            "bar-1d.json",
            vec!["discretisation.precision=f32".to_string()],
            77,
        ),
    ]
    .into_iter()
    .enumerate()
    {
        let whole = dir.path().join(format!("{k}-{name}-whole"));
        let parts = dir.path().join(format!("{k}-{name}-parts"));
        go(name, &overrides, &whole, RunOptions::default(), None).expect("runs");
        let cut = go(name, &overrides, &parts, RunOptions::default(), Some(stop));
        assert!(
            matches!(cut, Err(RunError::Interrupted { .. })),
            "{name}: {cut:?}"
        );
        assert!(parts.join("checkpoint.json").is_file());
        let resume = RunOptions {
            resume: true,
            ..RunOptions::default()
        };
        let s = go(name, &overrides, &parts, resume, None).expect("resumes");
        assert_eq!(s.status, "completed", "{name}");
        same_outputs(&whole, &parts);
    }
}

/// A run killed after its last checkpoint (here: stopped, then its
/// histories and frames written beyond the checkpoint left as a kill
/// leaves them) resumes from the checkpoint to the same bytes; the rows
/// written after it are cut away.
#[test]
fn a_run_resumes_from_its_last_periodic_checkpoint() {
    let dir = tempfile::tempdir().expect("tmp");
    let (whole, parts) = (dir.path().join("whole"), dir.path().join("parts"));
    go("bar-1d.json", &[], &whole, RunOptions::default(), None).expect("runs");
    let every = RunOptions {
        checkpoint_every: Some(tsph_io::resume::CheckpointEvery::Steps(40)),
        ..RunOptions::default()
    };
    // the checkpoint of step 80 (of 123); then a run interrupted at 110,
    // with the checkpoint of step 80 put back in place of its own, as if
    // killed between 80 and 110 with rows and frames written past 80
    let cut = go("bar-1d.json", &[], &parts, every.clone(), Some(80));
    assert!(matches!(cut, Err(RunError::Interrupted { .. })), "{cut:?}");
    let at_80 = std::fs::read(parts.join("checkpoint.json")).expect("checkpoint");
    std::fs::remove_dir_all(&parts).expect("clean");
    let cut = go("bar-1d.json", &[], &parts, every, Some(110));
    assert!(matches!(cut, Err(RunError::Interrupted { .. })), "{cut:?}");
    std::fs::write(parts.join("checkpoint.json"), at_80).expect("put back");
    let resume = RunOptions {
        resume: true,
        ..RunOptions::default()
    };
    go("bar-1d.json", &[], &parts, resume, None).expect("resumes");
    same_outputs(&whole, &parts);
}

#[test]
fn a_resume_needs_the_same_scene_and_a_checkpoint() {
    let dir = tempfile::tempdir().expect("tmp");
    let out = dir.path().join("run");
    let resume = RunOptions {
        resume: true,
        ..RunOptions::default()
    };
    let none = go("bar-1d.json", &[], &out, resume.clone(), None);
    let msg = none.expect_err("nothing to resume").to_string();
    assert!(
        msg.contains("checkpoint.json") && msg.contains("nothing to resume"),
        "{msg}"
    );
    let _ = go("bar-1d.json", &[], &out, RunOptions::default(), Some(50));
    let other = ["material.density=2100".to_string()];
    let msg = go("bar-1d.json", &other, &out, resume, None)
        .expect_err("another scene")
        .to_string();
    assert!(msg.contains("another scene"), "{msg}");
}

/// A damaged checkpoint (its text changed after it was written), one of
/// another format version, and one cut short are refused with the file
/// named; the folder is left as it was.
#[test]
fn a_damaged_or_foreign_checkpoint_is_refused() {
    let dir = tempfile::tempdir().expect("tmp");
    let out = dir.path().join("run");
    let _ = go("bar-1d.json", &[], &out, RunOptions::default(), Some(50));
    let path = out.join("checkpoint.json");
    let good = std::fs::read_to_string(&path).expect("checkpoint");
    let resume = RunOptions {
        resume: true,
        ..RunOptions::default()
    };
    // one digit of the state changed: still JSON, no longer its CRC
    let k = good.find("\"velocity\":[[").expect("velocity") + 13;
    let digit = good[k..]
        .find(|c: char| c.is_ascii_digit() && c != '0')
        .expect("digit")
        + k;
    let mut damaged = good.clone().into_bytes();
    damaged[digit] = if damaged[digit] == b'9' {
        b'8'
    } else {
        damaged[digit] + 1
    };
    let cases = [
        (String::from_utf8(damaged).expect("utf8"), "damaged"),
        (good.replacen("\"format\":1", "\"format\":2", 1), "format 2"),
        (
            good[..good.len() / 2].to_string(),
            "not a readable checkpoint",
        ),
    ];
    for (text, needle) in cases {
        std::fs::write(&path, &text).expect("write");
        let before = std::fs::read(out.join("probes.csv")).expect("probes");
        let msg = go("bar-1d.json", &[], &out, resume.clone(), None)
            .expect_err(needle)
            .to_string();
        assert!(
            msg.contains(needle) && msg.contains("checkpoint.json"),
            "{msg}"
        );
        assert_eq!(
            std::fs::read(out.join("probes.csv")).expect("probes"),
            before
        );
    }
    std::fs::write(&path, &good).expect("write");
    go("bar-1d.json", &[], &out, resume, None).expect("the good one resumes");
}

/// A run keeps its last two checkpoints; when the last is lost (a kill
/// between moving it aside and writing the new one) or damaged, `--resume`
/// continues from the one before, to the same bytes. Checkpoints by wall
/// time (here every nanosecond: one at every step) resume the same way.
#[test]
fn a_lost_or_damaged_checkpoint_falls_back_to_the_one_before() {
    use tsph_io::resume::CheckpointEvery;
    let dir = tempfile::tempdir().expect("tmp");
    let whole = dir.path().join("whole");
    go("bar-1d.json", &[], &whole, RunOptions::default(), None).expect("runs");
    let resume = RunOptions {
        resume: true,
        ..RunOptions::default()
    };
    let every = RunOptions {
        checkpoint_every: Some(CheckpointEvery::Steps(40)),
        ..RunOptions::default()
    };
    for damage in ["lost", "damaged"] {
        let parts = dir.path().join(damage);
        // checkpoints at 40 and 80, then the interruption's at 110
        let cut = go("bar-1d.json", &[], &parts, every.clone(), Some(110));
        assert!(matches!(cut, Err(RunError::Interrupted { .. })), "{cut:?}");
        let (last, before) = (
            parts.join("checkpoint.json"),
            parts.join("checkpoint.previous.json"),
        );
        let steps = |p: &Path| {
            let t = std::fs::read_to_string(p).expect("checkpoint");
            let v: serde_json::Value = serde_json::from_str(&t).expect("json");
            v["checkpoint"]["solver"]["steps"].as_u64().expect("steps")
        };
        assert_eq!((steps(&last), steps(&before)), (110, 80));
        if damage == "lost" {
            std::fs::remove_file(&last).expect("remove");
        } else {
            let t = std::fs::read_to_string(&last).expect("checkpoint");
            std::fs::write(&last, t.replacen("\"steps\":110", "\"steps\":111", 1)).expect("write");
        }
        let s = go("bar-1d.json", &[], &parts, resume.clone(), None).expect("resumes");
        assert_eq!(s.status, "completed", "{damage}");
        same_outputs(&whole, &parts);
    }
    let timed = dir.path().join("timed");
    let by_time = RunOptions {
        checkpoint_every: Some(CheckpointEvery::Seconds(1e-9)),
        ..RunOptions::default()
    };
    let cut = go("bar-1d.json", &[], &timed, by_time.clone(), Some(60));
    assert!(matches!(cut, Err(RunError::Interrupted { .. })), "{cut:?}");
    std::fs::remove_file(timed.join("checkpoint.json")).expect("remove");
    go("bar-1d.json", &[], &timed, resume, None).expect("resumes");
    same_outputs(&whole, &timed);
}

#[test]
fn checkpoint_intervals_are_steps_or_wall_time() {
    use tsph_io::resume::CheckpointEvery;
    let parse = |s: &str| s.parse::<CheckpointEvery>();
    assert_eq!(parse("500"), Ok(CheckpointEvery::Steps(500)));
    assert_eq!(parse("90s"), Ok(CheckpointEvery::Seconds(90.0)));
    assert_eq!(parse("15min"), Ok(CheckpointEvery::Seconds(900.0)));
    assert_eq!(parse("1.5h"), Ok(CheckpointEvery::Seconds(5400.0)));
    for bad in ["0", "-3", "0s", "-1min", "abc", "10 days", "1e400s", ""] {
        let e = parse(bad).expect_err(bad);
        assert!(
            e.contains("a number of steps") && e.contains("wall time"),
            "{e}"
        );
    }
}

/// With the particles it needs, a rank reads only the parts whose
/// spans hold them: the shear band in pieces on 3 thread-ranks, its
/// third part removed. The first ten particles are read from the
/// first part alone, bit for bit the whole read's, and every particle
/// no part read is NaN; a read of every part is refused, the missing
/// part named. Mutation: reading every part whatever `held` says
/// fails the first read.
#[test]
fn a_rank_reads_only_the_parts_that_hold_its_particles() {
    let path = scene("shear-band.json");
    let set = ["time.end=0.001", "time.frames=2"].map(String::from);
    let sc = load(&path, &set).expect("scene");
    let dir = tempfile::tempdir().expect("tmp");
    let opts = RunOptions {
        pieces: true,
        checkpoint_every: Some(resume::CheckpointEvery::Steps(5)),
        ..Default::default()
    };
    let mut n = 0;
    for r in tsph_io::run_on_threads(&sc, &path, dir.path(), &opts, 3) {
        n = r.expect("rank").real_particles;
    }
    let scene = serde_json::to_value(&sc).expect("scene value");
    let out = dir.path();
    let whole = resume::read::<f64, 2>(out, &scene, n, None).expect("every part");
    assert!(whole.held.is_none());
    assert_eq!(whole.spans.len(), 3);
    assert_eq!(whole.spans[0][0], 0);
    for f in [resume::part_name(2), resume::part_previous(2)] {
        std::fs::remove_file(out.join(f)).expect("remove");
    }
    let first = tsph_core::Runs::all(10);
    let some = resume::read::<f64, 2>(out, &scene, n, Some(&first)).expect("the first part");
    let held = some.held.expect("some parts");
    let [_, end] = whole.spans[0];
    assert_eq!(held, tsph_core::Runs::all(end));
    let (a, b) = (&whole.solver.state, &some.solver.state);
    for i in 0..n {
        let (u, v) = (a.velocity[i], b.velocity[i]);
        if i < end {
            assert_eq!(u.map(f64::to_bits), v.map(f64::to_bits), "particle {i}");
        } else {
            assert!(v.iter().all(|x| x.is_nan()), "particle {i}");
        }
    }
    let missing = resume::read::<f64, 2>(out, &scene, n, None)
        .err()
        .expect("a part missing")
        .to_string();
    assert!(missing.contains("checkpoint_2.json"), "{missing}");
}
