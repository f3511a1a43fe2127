//! The corpus of bad scenes (`tests/bad-scenes/corpus.json`): each case is
//! a shipped scene with `--set` overrides or a text replacement, or a text
//! of its own, and the fragments its error message must hold — the field
//! path and what is allowed. `tsph check` and `tsph run` must both refuse
//! it with exit status 1, that message and the scene file's name, without
//! a panic and without creating the output folder.

use std::path::{Path, PathBuf};
use std::process::Command;

#[derive(serde::Deserialize)]
struct Case {
    name: String,
    #[serde(default)]
    scene: Option<String>,
    #[serde(default)]
    set: Vec<String>,
    #[serde(default)]
    replace: Option<(String, String)>,
    #[serde(default)]
    text: Option<String>,
    expect: Vec<String>,
}

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

#[test]
fn every_bad_scene_of_the_corpus_is_refused_with_its_field_and_range() {
    let corpus = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/bad-scenes/corpus.json");
    let text = std::fs::read_to_string(&corpus).expect("corpus");
    let cases: Vec<Case> = serde_json::from_str(&text).expect("corpus parses");
    assert!(cases.len() >= 40, "the corpus holds {} cases", cases.len());
    let dir = tempfile::tempdir().expect("tempdir");
    let mut failures = Vec::new();
    for (k, case) in cases.iter().enumerate() {
        let body = match (&case.text, &case.scene) {
            (Some(t), _) => t.clone(),
            (None, Some(s)) => {
                let t = std::fs::read_to_string(root().join("scenes").join(s)).expect("scene");
                match &case.replace {
                    Some((from, to)) => {
                        assert!(
                            t.contains(from.as_str()),
                            "{}: `{from}` not in {s}",
                            case.name
                        );
                        t.replacen(from.as_str(), to, 1)
                    }
                    None => t,
                }
            }
            (None, None) => panic!("{}: neither text nor scene", case.name),
        };
        let file = dir.path().join(format!("case-{k:02}.json"));
        std::fs::write(&file, body).expect("write");
        let out = dir.path().join(format!("out-{k:02}"));
        for cmd in ["check", "run"] {
            let mut c = Command::new(env!("CARGO_BIN_EXE_tsph"));
            c.arg(cmd).arg(&file);
            if cmd == "run" {
                c.arg("--out").arg(&out).arg("--quiet");
            }
            for s in &case.set {
                c.arg("--set").arg(s);
            }
            let o = c.output().expect("tsph starts");
            let e = String::from_utf8_lossy(&o.stderr);
            let mut wrong = Vec::new();
            if o.status.code() != Some(1) {
                wrong.push(format!("exit status {:?}", o.status.code()));
            }
            if e.contains("panicked") {
                wrong.push("a panic".into());
            }
            if !e.contains(&format!("case-{k:02}.json")) {
                wrong.push("no file name".into());
            }
            for f in &case.expect {
                if !e.contains(f.as_str()) {
                    wrong.push(format!("no `{f}`"));
                }
            }
            if out.exists() {
                wrong.push("an output folder".into());
            }
            if !wrong.is_empty() {
                failures.push(format!(
                    "{} ({cmd}): {}\n    {}",
                    case.name,
                    wrong.join(", "),
                    e.trim()
                ));
            }
        }
    }
    assert!(
        failures.is_empty(),
        "{} of {} cases:\n{}",
        failures.len(),
        cases.len(),
        failures.join("\n")
    );
}

/// `TSPH_ISA` (tsph_core::isa) takes `portable`, `avx2` or `avx512`: another value is
/// refused with exit status 1 and a message naming the variable and its
/// values, before any output is made; `portable` runs.
#[test]
fn a_misspelt_instruction_set_is_refused_and_portable_runs() {
    let scene = root().join("scenes/bar-1d.json");
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("out");
    let run = |isa: &str| {
        Command::new(env!("CARGO_BIN_EXE_tsph"))
            .env("TSPH_ISA", isa)
            .args(["run", "--quiet", "--set", "time.end=1e-4", "--out"])
            .arg(&out)
            .arg(&scene)
            .output()
            .expect("tsph runs")
    };
    let bad = run("sse");
    let e = String::from_utf8_lossy(&bad.stderr);
    assert_eq!(bad.status.code(), Some(1), "{e}");
    assert!(
        e.contains("TSPH_ISA=sse") && e.contains("allowed: portable, avx2"),
        "{e}"
    );
    assert!(!e.contains("panicked"), "{e}");
    assert!(!out.exists(), "no output for a refused run");
    let good = run("portable");
    assert!(
        good.status.success(),
        "{}",
        String::from_utf8_lossy(&good.stderr)
    );
    assert!(out.join("summary.json").exists());
}
