//! Fuzzing the way in: scene text → [`tsph_io::parse`] → [`tsph_io::build`]
//! → `Solver::new` → the step count → two steps, as `tsph check` and the
//! first steps of `tsph run` take it. Every input must give a value or an
//! error, never a panic, never a hang, and never an allocation beyond the
//! memory estimate that `check` and `run` refuse a scene by.
//!
//! Three kinds of input:
//! - the six shipped scenes with one to three values replaced by edge
//!   values (0, −0, ±1e±308, the smallest subnormal, huge and tiny
//!   counts, wrong types, removed keys, emptied lists);
//! - the shipped scenes' text with characters deleted, inserted or
//!   replaced;
//! - random JSON documents and random strings.
//!
//! The allocator is [`peak_alloc::PeakAlloc`] (it counts the peak)
//! wrapped by [`cap::Cap`] (it limits): before each case the limit is set
//! to what is allocated plus the scene's memory estimate plus a fixed
//! allowance, so an allocation beyond fails the run (the process aborts
//! with "memory allocation failed") instead of filling the machine, and
//! after it the peak is checked against the same bound.
//!
//! In CI each property runs a bounded number of cases (the proptest
//! default of 256, or `PROPTEST_CASES`). For a long run, `TSPH_FUZZ_SECONDS`
//! keeps each test going that long with fresh seeds, in release mode and
//! with the nextest profile that allows an hour a test (the default one
//! ends a test after 10 minutes):
//!
//!     TSPH_FUZZ_SECONDS=600 cargo nextest run --profile fuzz --release -p tsph-io --test fuzz

use cap::Cap;
use peak_alloc::PeakAlloc;
use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

#[global_allocator]
static ALLOCATOR: Cap<PeakAlloc> = Cap::new(PeakAlloc, usize::MAX);

/// Held by each test for its whole run: the allocator's peak and limit are
/// the process's, so two tests side by side (`cargo test` runs a binary's
/// tests on threads; nextest gives each its own process) would count and
/// cap each other's allocations.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// This test's turn ([`ONE_AT_A_TIME`]); a test that failed while holding
/// it does not stop the others.
fn turn() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

/// Allowed on top of the scene's estimate: the parsed JSON, the thread
/// pool, the error messages. The largest measured over the shipped scenes
/// (parse to two steps, above their estimate) is printed by
/// `the_shipped_scenes_stay_within_their_estimate`.
const ALLOWANCE: usize = 8 << 20;

/// The longest a single case may take (a debug build of the 3D column,
/// the largest shipped scene, takes about a second).
const CASE_LIMIT: Duration = Duration::from_secs(60);

const SCENES: [&str; 6] = [
    "bar-1d.json",
    "bar-1d-elastic.json",
    "cantilever.json",
    "confined-column-2d.json",
    "confined-column-3d.json",
    "shear-band.json",
];

fn scene_path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../scenes")
        .join(name)
}

fn shipped() -> Vec<(PathBuf, String)> {
    SCENES
        .iter()
        .map(|s| {
            let p = scene_path(s);
            let t = std::fs::read_to_string(&p).expect("shipped scene");
            (p, t)
        })
        .collect()
}

/// What one case did.
struct Taken {
    /// `Ok` when accepted, `Err(message)` when refused.
    result: Result<(), String>,
    /// The most allocated at once during the case, above what was
    /// allocated before it (bytes), and the bound it must stay under.
    peak: usize,
    bound: usize,
}

/// Takes a scene text the way `tsph check` does, then two steps; a panic
/// fails the case.
fn take(text: &str, file: &Path) -> Taken {
    lift_limit_on_panic();
    let base = PeakAlloc.current_usage();
    PeakAlloc.reset_peak_usage();
    let mut bound = ALLOWANCE;
    let result = tsph_io::parse(text, file, &[])
        .map_err(|e| e.to_string())
        .and_then(|scene| {
            let estimate = tsph_io::build::memory_estimate(&scene).unwrap_or(0.0);
            bound = (estimate.min(usize::MAX as f64 / 4.0) as usize).saturating_add(ALLOWANCE);
            limited(&scene, file, ALLOCATOR.allocated().saturating_add(bound))
        });
    Taken {
        result,
        peak: PeakAlloc.peak_usage().saturating_sub(base),
        bound,
    }
}

/// Installs (once) a panic hook that lifts the allocation limit before
/// the panic is reported: the report allocates, and an allocation failing
/// while the report holds the backtrace lock would deadlock the process
/// instead of failing the case.
fn lift_limit_on_panic() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let report = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            let _ = ALLOCATOR.set_limit(usize::MAX);
            report(info);
        }));
    });
}

/// Builds and steps `scene` with the allocator limited to `limit` bytes.
fn limited(scene: &tsph_io::Scene, file: &Path, limit: usize) -> Result<(), String> {
    ALLOCATOR
        .set_limit(limit)
        .map_err(|_| "limit below what is allocated".to_string())?;
    let r = match scene.dimension {
        1..=3 => steps(scene, file),
        // a dimension the scene format refuses, through the 1D build
        _ => tsph_io::build::<f64, 1>(scene, file)
            .map(|_| ())
            .map_err(|e| e.to_string()),
    };
    ALLOCATOR.set_limit(usize::MAX).expect("unlimited");
    r
}

/// Builds `scene` in `f64` and takes two steps, through
/// [`tsph_io::build_solver`] (the scheme compiled once, in tsph-io, not
/// again in this test binary for each dimension).
fn steps(scene: &tsph_io::Scene, file: &Path) -> Result<(), String> {
    let built = tsph_io::build_solver(scene, file, tsph_core::Precision::F64)
        .map_err(|e| format!("{e:#}"))?;
    let mut solver = built.solver;
    solver
        .step_count(built.end_time, built.max_steps, file)
        .map_err(|e| e.to_string())?;
    for _ in 0..2 {
        // an unstable step is an answer too: the solver stops it finite
        if let Err(e) = solver.step() {
            assert!(solver.velocity_is_finite(), "non-finite after {e}");
            return Err(e.to_string());
        }
    }
    Ok(())
}

/// Runs `property` over `strategy`: once with the configured number of
/// cases, or, with `TSPH_FUZZ_SECONDS`, again and again with new seeds
/// until that many seconds have passed. Returns the cases run.
fn fuzz<S: Strategy>(
    strategy: S,
    share: f64,
    property: impl Fn(S::Value) -> Result<(), TestCaseError>,
) -> u64
where
    S::Value: std::fmt::Debug,
{
    // a test's budget is TSPH_FUZZ_SECONDS; `share` of it goes to this
    // property (a test with two properties gives each half)
    let budget = std::env::var("TSPH_FUZZ_SECONDS")
        .ok()
        .and_then(|s| s.parse::<f64>().ok())
        .map(|s| (s * share).max(0.0) as u64);
    let started = Instant::now();
    let mut cases = 0u64;
    loop {
        let config = Config {
            // the shrunk failing input is printed; no regression file
            failure_persistence: None,
            ..Config::default()
        };
        let n = u64::from(config.cases);
        let mut runner = TestRunner::new(config);
        if let Err(e) = runner.run(&strategy, &property) {
            panic!("{e}");
        }
        cases += n;
        match budget {
            Some(s) if started.elapsed() < Duration::from_secs(s) => continue,
            _ => break,
        }
    }
    let (ok, refused) = TALLY.with(|c| c.replace((0, 0)));
    eprintln!(
        "{cases} cases in {:.1} s: {ok} accepted, {refused} refused",
        started.elapsed().as_secs_f64()
    );
    cases
}

/// One case: taken within the time limit, without a panic (a panic fails
/// the case before this returns).
fn check_case(text: &str, file: &Path) -> Result<(), TestCaseError> {
    let t = Instant::now();
    let taken = take(text, file);
    prop_assert!(
        t.elapsed() < CASE_LIMIT,
        "took {:.1} s",
        t.elapsed().as_secs_f64()
    );
    prop_assert!(
        taken.peak <= taken.bound,
        "allocated {} bytes at once, above the estimate + allowance {}",
        taken.peak,
        taken.bound
    );
    TALLY.with(|c| {
        let mut c = c.borrow_mut();
        if taken.result.is_ok() {
            c.0 += 1;
        } else {
            c.1 += 1;
        }
    });
    Ok(())
}

thread_local! {
    /// Cases accepted and refused by this thread (proptest runs the cases
    /// of a property on the test's thread).
    static TALLY: std::cell::RefCell<(u64, u64)> = const { std::cell::RefCell::new((0, 0)) };
}

/// Edge values for a number of the scene.
fn edge() -> impl Strategy<Value = Value> {
    prop_oneof![
        Just(serde_json::json!(0.0)),
        Just(serde_json::json!(-0.0)),
        Just(serde_json::json!(0)),
        Just(serde_json::json!(1)),
        Just(serde_json::json!(2)),
        Just(serde_json::json!(-1)),
        Just(serde_json::json!(1e308)),
        Just(serde_json::json!(-1e308)),
        Just(serde_json::json!(1e-308)),
        Just(serde_json::json!(-1e-308)),
        Just(serde_json::json!(5e-324)),
        Just(serde_json::json!(1e8)),
        Just(serde_json::json!(100_000_000u64)),
        Just(serde_json::json!(4_294_967_296u64)),
        Just(serde_json::json!(u64::MAX)),
        Just(serde_json::json!(i64::MIN)),
        Just(serde_json::json!(0.5)),
        Just(serde_json::json!(1e-9)),
    ]
}

/// One edit of a JSON document.
#[derive(Clone, Debug)]
enum Edit {
    /// The k-th number (modulo their count) becomes a value.
    Number(usize, Value),
    /// The k-th value of any kind becomes a value.
    Any(usize, Value),
    /// The k-th object key is removed.
    Remove(usize),
}

fn edit() -> impl Strategy<Value = Edit> {
    let odd = prop_oneof![
        Just(Value::Null),
        Just(serde_json::json!("")),
        Just(serde_json::json!("x_min")),
        Just(serde_json::json!([])),
        Just(serde_json::json!({})),
        Just(serde_json::json!(true)),
        Just(serde_json::json!([1e308, -1e308, 0.0])),
        edge(),
    ];
    prop_oneof![
        4 => (any::<usize>(), edge()).prop_map(|(k, v)| Edit::Number(k, v)),
        2 => (any::<usize>(), odd).prop_map(|(k, v)| Edit::Any(k, v)),
        1 => any::<usize>().prop_map(Edit::Remove),
    ]
}

/// Paths of every value of `v` (`numbers_only`: of the numbers), as
/// sequences of object keys and array indices.
fn paths(v: &Value, numbers_only: bool, at: &mut Vec<String>, out: &mut Vec<Vec<String>>) {
    match v {
        Value::Object(m) => {
            for (k, x) in m {
                at.push(k.clone());
                paths(x, numbers_only, at, out);
                at.pop();
            }
        }
        Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                at.push(i.to_string());
                paths(x, numbers_only, at, out);
                at.pop();
            }
        }
        _ => {}
    }
    if !numbers_only || v.is_number() {
        out.push(at.clone());
    }
}

fn slot<'a>(v: &'a mut Value, path: &[String]) -> Option<&'a mut Value> {
    path.iter().try_fold(v, |v, seg| match v {
        Value::Object(m) => m.get_mut(seg),
        Value::Array(a) => seg.parse::<usize>().ok().and_then(|i| a.get_mut(i)),
        _ => None,
    })
}

fn apply(doc: &mut Value, e: &Edit) {
    let (k, numbers_only) = match e {
        Edit::Number(k, _) => (*k, true),
        Edit::Any(k, _) | Edit::Remove(k) => (*k, false),
    };
    let mut all = Vec::new();
    paths(doc, numbers_only, &mut Vec::new(), &mut all);
    if all.is_empty() {
        return;
    }
    let path = all[k % all.len()].clone();
    match e {
        Edit::Number(_, v) | Edit::Any(_, v) => {
            if let Some(s) = slot(doc, &path) {
                *s = v.clone();
            }
        }
        Edit::Remove(_) => {
            if let Some((last, parent)) = path.split_last()
                && let Some(Value::Object(m)) = slot(doc, parent)
            {
                m.remove(last);
            }
        }
    }
}

#[test]
fn the_shipped_scenes_stay_within_their_estimate() {
    let _turn = turn();
    for (file, text) in shipped() {
        let taken = take(&text, &file);
        assert!(
            taken.result.is_ok(),
            "{}: {:?}",
            file.display(),
            taken.result
        );
        let scene = tsph_io::parse(&text, &file, &[]).expect("scene");
        let estimate = tsph_io::build::memory_estimate(&scene).expect("a lattice");
        eprintln!(
            "{}: estimate {:.2} MB, peak {:.2} MB",
            file.display(),
            estimate / 1e6,
            taken.peak as f64 / 1e6
        );
        assert!(taken.peak <= taken.bound, "{}", file.display());
    }
}

/// The values [`edge`] draws from, for the exhaustive sweep.
fn edge_values() -> Vec<Value> {
    [
        serde_json::json!(0.0),
        serde_json::json!(-0.0),
        serde_json::json!(1),
        serde_json::json!(2),
        serde_json::json!(-1),
        serde_json::json!(1e308),
        serde_json::json!(-1e308),
        serde_json::json!(1e-308),
        serde_json::json!(5e-324),
        serde_json::json!(100_000_000u64),
        serde_json::json!(u64::MAX),
        serde_json::json!(1e-9),
    ]
    .into()
}

/// Every number of every shipped scene replaced, one at a time, by each
/// edge value (about 1900 scenes): deterministic, so that a regression is
/// found on every run, not only on the seeds that happen to reach it.
#[test]
fn every_number_of_every_shipped_scene_at_every_edge_value() {
    let _turn = turn();
    let mut cases = 0;
    for (file, text) in shipped() {
        let doc: Value = serde_json::from_str(&text).expect("json");
        let mut numbers = Vec::new();
        paths(&doc, true, &mut Vec::new(), &mut numbers);
        for path in &numbers {
            for v in edge_values() {
                let mut d = doc.clone();
                *slot(&mut d, path).expect("path") = v.clone();
                let r = check_case(&d.to_string(), &file);
                assert!(
                    r.is_ok(),
                    "{} {} = {v}: {r:?}",
                    file.display(),
                    path.join(".")
                );
                cases += 1;
            }
        }
    }
    let (ok, refused) = TALLY.with(|c| c.replace((0, 0)));
    eprintln!("{cases} scenes: {ok} accepted, {refused} refused");
}

#[test]
fn mutated_shipped_scenes_give_an_answer_or_an_error_never_a_panic() {
    let _turn = turn();
    let scenes = shipped();
    let docs: Vec<(PathBuf, Value)> = scenes
        .iter()
        .map(|(p, t)| (p.clone(), serde_json::from_str(t).expect("json")))
        .collect();
    let strategy = (0..docs.len(), prop::collection::vec(edit(), 1..=3));
    fuzz(strategy, 1.0, |(k, edits)| {
        let (file, doc) = &docs[k];
        let mut doc = doc.clone();
        for e in &edits {
            apply(&mut doc, e);
        }
        check_case(&doc.to_string(), file)
    });
}

#[test]
fn damaged_scene_text_gives_an_error_never_a_panic() {
    let _turn = turn();
    let scenes = shipped();
    let strategy = (
        0..scenes.len(),
        prop::collection::vec((any::<usize>(), 0..3u8, any::<char>()), 1..=4),
    );
    fuzz(strategy, 1.0, |(k, damage)| {
        let (file, text) = &scenes[k];
        let mut chars: Vec<char> = text.chars().collect();
        for (at, how, c) in damage {
            let i = at % chars.len().max(1);
            match how {
                0 if !chars.is_empty() => {
                    chars.remove(i);
                }
                1 => chars.insert(i, c),
                _ if !chars.is_empty() => chars[i] = c,
                _ => {}
            }
        }
        check_case(&chars.into_iter().collect::<String>(), file)
    });
}

fn json() -> impl Strategy<Value = Value> {
    let leaf = prop_oneof![
        Just(Value::Null),
        any::<bool>().prop_map(Value::Bool),
        any::<f64>().prop_map(|x| serde_json::json!(x)),
        any::<i64>().prop_map(|x| serde_json::json!(x)),
        "[a-z_]{0,12}".prop_map(Value::String),
    ];
    leaf.prop_recursive(4, 64, 8, |inner| {
        prop_oneof![
            prop::collection::vec(inner.clone(), 0..8).prop_map(Value::Array),
            prop::collection::btree_map(
                prop_oneof![
                    Just("name".to_string()),
                    Just("dimension".to_string()),
                    Just("geometry".to_string()),
                    Just("lattice".to_string()),
                    Just("material".to_string()),
                    Just("time".to_string()),
                    "[a-z_]{1,10}",
                ],
                inner,
                0..8
            )
            .prop_map(|m| Value::Object(m.into_iter().collect())),
        ]
    })
}

#[test]
fn random_json_and_random_text_give_an_error_never_a_panic() {
    let _turn = turn();
    let file = scene_path("random.json");
    fuzz(json(), 0.5, |v| check_case(&v.to_string(), &file));
    fuzz(any::<String>(), 0.5, |s| check_case(&s, &file));
}
