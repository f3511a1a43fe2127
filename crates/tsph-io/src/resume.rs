//! Checkpoints of a run in its output folder, and resuming from one.
//!
//! A run with `--checkpoint-every N` writes [`CHECKPOINT`] atomically every
//! `N` steps (or seconds: [`CheckpointEvery`]), keeping the one before as
//! [`PREVIOUS`], and every run writes one when it is interrupted. It holds
//! the scene the run was started with (after `--set`), the solver's state
//! between steps ([`tsph_core::Checkpoint`]), the number of history rows
//! written and the frames listed. `--resume` refuses a folder whose
//! checkpoint was taken with another scene, cuts the CSV histories back to
//! the rows of the checkpoint, lists its frames again and continues: the
//! histories and frames of a resumed run are those of an uninterrupted one,
//! byte for byte (`tests/resume.rs`). JSON with `float_roundtrip`, so
//! every value reads back to the same bits, in an envelope
//! `{"format": 1, "crc32": …, "checkpoint": {…}}`: a checkpoint of another
//! format version, or one whose text no longer matches its CRC-32
//! (crc32fast) is refused, as is one written for another scene.
//!
//! A run in pieces ([`crate::RunOptions::pieces`]) writes its checkpoint
//! in parts: each rank its own particles' state ([`part_name`], keeping
//! the part before as [`part_previous`]), then, once every part is on the
//! disk, rank 0 the head, [`CHECKPOINT`], with the rest and the number of
//! parts (`pieces`). A resume reads every part at the head's step, the
//! last or the one before (a kill between the parts and the head leaves
//! them one checkpoint ahead), and assembles the whole state, so any rank
//! count resumes it. Every rank reads every part: P² reads on P ranks.

use crate::run::RunError;
use serde::{Deserialize, Serialize};
use std::io::Read;
use std::path::Path;
use tsph_core::Checkpoint;
use tsph_core::tsph_kernels::Real;

/// The checkpoint file in the output folder.
pub const CHECKPOINT: &str = "checkpoint.json";

/// The checkpoint before it: a new checkpoint first moves the last one
/// here, so the folder always holds a complete one, and `--resume` falls
/// back to this one when [`CHECKPOINT`] is missing or damaged.
pub const PREVIOUS: &str = "checkpoint.previous.json";

/// How often a run writes a checkpoint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CheckpointEvery {
    /// Every this many steps (≥ 1).
    Steps(u64),
    /// At the first step after this many seconds of wall time since the
    /// last one (> 0).
    Seconds(f64),
}

impl std::str::FromStr for CheckpointEvery {
    type Err = String;
    /// `500` (steps), or a wall time: `90s`, `15min`, `2h`.
    fn from_str(s: &str) -> Result<Self, String> {
        let s = s.trim();
        let bad = || {
            format!(
                "`{s}`: give a number of steps (`500`) or a wall time (`90s`, `15min`, `2h`), more than 0"
            )
        };
        if let Ok(n) = s.parse::<u64>() {
            return if n >= 1 {
                Ok(Self::Steps(n))
            } else {
                Err(bad())
            };
        }
        let (number, scale) = [("min", 60.0), ("s", 1.0), ("h", 3600.0)]
            .iter()
            .find_map(|(unit, scale)| s.strip_suffix(unit).map(|n| (n.trim(), *scale)))
            .ok_or_else(bad)?;
        let x: f64 = number.parse().map_err(|_| bad())?;
        let seconds = x * scale;
        if seconds > 0.0 && seconds.is_finite() {
            Ok(Self::Seconds(seconds))
        } else {
            Err(bad())
        }
    }
}

/// The version of the checkpoint format this tsph writes and reads.
pub const FORMAT: u32 = 1;

/// The file: the format version, the CRC-32 of the checkpoint's text, and
/// that text.
#[derive(Deserialize)]
struct Envelope<'a> {
    format: u32,
    crc32: u32,
    #[serde(borrow)]
    checkpoint: &'a serde_json::value::RawValue,
}

/// The part of a checkpoint that says which scene it belongs to.
#[derive(Deserialize)]
struct Head {
    scene: serde_json::Value,
    scene_file: std::path::PathBuf,
}

/// What a resumed run needs besides the solver's state: a checkpoint as
/// [`read`] reads it.
#[derive(Serialize, Deserialize)]
#[serde(bound(
    serialize = "T: Real + Serialize",
    deserialize = "T: Real + Deserialize<'de>"
))]
pub struct RunCheckpoint<T, const D: usize> {
    /// The scene, as the run read it.
    pub scene: serde_json::Value,
    /// The scene file it was read from (for messages).
    pub scene_file: std::path::PathBuf,
    /// History rows written (each CSV has these after its header).
    pub rows: u64,
    /// The frames listed in the collection: `(time, file)`.
    pub frames: Vec<(f64, String)>,
    /// The solver's state: the whole body's, or with `pieces` the time,
    /// the step count and the ledger only (no particle: each rank's part
    /// is in its own file, [`part_name`]).
    pub solver: Checkpoint<T, D>,
    /// The ranks whose parts hold the state (a run in pieces,
    /// `--pieces`); 0, and not written, for a whole checkpoint.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub pieces: usize,
    /// Per part, the `[first, last + 1)` span of its particles' runs, so
    /// that a rank reads only the parts holding the particles it needs
    /// ([`read`]); absent (every part read) in a checkpoint written
    /// without it.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub spans: Vec<[usize; 2]>,
    /// The particles whose state [`read`] read, when it read only some
    /// (the others are NaN); not part of the file.
    #[serde(skip)]
    pub held: Option<tsph_core::Runs>,
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

/// One rank's part of the checkpoint of a run in pieces: its own real
/// particles' state (the runs `runs`, in increasing order) at the step of
/// the checkpoint, in [`part_name`]`(rank)`.
#[derive(Serialize, Deserialize)]
#[serde(bound(
    serialize = "T: Real + Serialize",
    deserialize = "T: Real + Deserialize<'de>"
))]
pub(crate) struct PartCheckpoint<T, const D: usize> {
    /// The rank and the ranks of the run that wrote it.
    pub rank: usize,
    pub ranks: usize,
    /// The particles, as `[start, end)` runs.
    pub runs: Vec<[usize; 2]>,
    /// The time, step and ledger of the checkpoint, and the state of
    /// those particles.
    pub solver: Checkpoint<T, D>,
}

/// The file of rank `rank`'s part of a checkpoint in pieces.
pub fn part_name(rank: usize) -> String {
    format!("checkpoint_{rank}.json")
}

/// The part before it (kept as [`PREVIOUS`] keeps the checkpoint before).
pub fn part_previous(rank: usize) -> String {
    format!("checkpoint_{rank}.previous.json")
}

/// The rank of a checkpoint part's file name ([`part_name`] or
/// [`part_previous`]), exactly as this tsph names them.
pub fn part_of(name: &str) -> Option<usize> {
    let r = name.strip_prefix("checkpoint_")?;
    let r = r
        .strip_suffix(".previous.json")
        .or_else(|| r.strip_suffix(".json"))?;
    let rank = r.parse::<usize>().ok()?;
    (part_name(rank) == name || part_previous(rank) == name).then_some(rank)
}

fn err(path: &Path, message: impl Into<String>) -> RunError {
    RunError::Output {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

fn refuse(path: &Path, message: impl Into<String>) -> RunError {
    RunError::Resume {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

/// Writes the checkpoint of a run into `out`.
pub(crate) fn write<T: Real + Serialize, const D: usize>(
    out: &Path,
    c: &RunCheckpoint<T, D>,
) -> Result<(), RunError> {
    seal(&out.join(CHECKPOINT), &out.join(PREVIOUS), c)
}

/// Writes rank `c.rank`'s part of a checkpoint in pieces into `out`.
pub(crate) fn write_part<T: Real + Serialize, const D: usize>(
    out: &Path,
    c: &PartCheckpoint<T, D>,
) -> Result<(), RunError> {
    let (path, previous) = (out.join(part_name(c.rank)), out.join(part_previous(c.rank)));
    seal(&path, &previous, c)
}

/// The CRC-32 of the bytes written to it.
struct Crc(crc32fast::Hasher);

impl std::io::Write for Crc {
    fn write(&mut self, bytes: &[u8]) -> std::io::Result<usize> {
        self.0.update(bytes);
        Ok(bytes.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

/// Writes `c` to `path` in its envelope (format, CRC-32), keeping the
/// file it replaces as `previous`. The body is serialised twice, into its
/// CRC-32 and then into the file behind the envelope's head, and never
/// held as text: at 10⁶ particles the text is about 200 MB, and as a
/// string grown by doubling plus the envelope's copy it was most of a
/// run's peak memory. The bytes are those of the text written at once.
fn seal(path: &Path, previous: &Path, c: &impl Serialize) -> Result<(), RunError> {
    let mut crc = Crc(crc32fast::Hasher::new());
    serde_json::to_writer(&mut crc, c).map_err(|e| err(path, e.to_string()))?;
    let crc = crc.0.finalize();
    // the last checkpoint is kept, and moved aside only once the new one
    // is complete on the disk
    crate::output::write_atomic_keeping_with(path, previous, |file| {
        use std::io::Write;
        let mut out = std::io::BufWriter::with_capacity(1 << 20, file);
        write!(out, "{{\"format\":{FORMAT},\"crc32\":{crc},\"checkpoint\":")?;
        serde_json::to_writer(&mut out, c).map_err(std::io::Error::other)?;
        out.write_all(b"}")?;
        out.flush()
    })
    .map_err(|e| err(path, e.to_string()))
}

/// The text of the checkpoint in `out`, its envelope checked: the last
/// one, or the one before it when the last is missing or damaged (a kill
/// between moving the last one aside and renaming the new one into place,
/// or a disk that lost it). The error is the last one's when neither reads.
fn body(out: &Path) -> Result<String, RunError> {
    match body_of(&out.join(CHECKPOINT)) {
        Ok(b) => Ok(b),
        Err(last) => body_of(&out.join(PREVIOUS)).map_err(|_| last),
    }
}

/// The text of the checkpoint `path`, its envelope checked.
fn body_of(path: &Path) -> Result<String, RunError> {
    let path = path.to_path_buf();
    let text = std::fs::read_to_string(&path).map_err(|e| {
        refuse(
            &path,
            format!("nothing to resume: {e} (a run writes it with --checkpoint-every or when interrupted)"),
        )
    })?;
    let env: Envelope = serde_json::from_str(&text)
        .map_err(|e| refuse(&path, format!("not a readable checkpoint: {e}")))?;
    if env.format != FORMAT {
        return Err(refuse(
            &path,
            format!(
                "it has format {}, this tsph reads format {FORMAT}: resume with the tsph that wrote it, or start again with --force",
                env.format
            ),
        ));
    }
    let body = env.checkpoint.get();
    if crc32fast::hash(body.as_bytes()) != env.crc32 {
        return Err(refuse(
            &path,
            "it is damaged (its CRC-32 does not match its contents): start again with --force",
        ));
    }
    Ok(body.to_string())
}

/// The scene (as the run read it, `--set` values applied) and the scene
/// file of the checkpoint in `out`: what `tsph resume DIR` runs.
pub fn scene_of(out: &Path) -> Result<(crate::Scene, std::path::PathBuf), RunError> {
    let path = out.join(CHECKPOINT);
    let head: Head = serde_json::from_str(&body(out)?)
        .map_err(|e| refuse(&path, format!("not a readable checkpoint: {e}")))?;
    let scene = serde_json::from_value(head.scene)
        .map_err(|e| refuse(&path, format!("its scene does not read: {e}")))?;
    Ok((scene, head.scene_file))
}

/// Reads the checkpoint in `out` of a body of `particles` real particles
/// and checks that it was taken with `scene`. A checkpoint in pieces is
/// assembled from its parts; with `held` (a rank's own particles and
/// halo) only the parts whose spans meet it are read, the particles of
/// the others are NaN and [`RunCheckpoint::held`] says which are read.
pub fn read<T: Real + for<'de> Deserialize<'de>, const D: usize>(
    out: &Path,
    scene: &serde_json::Value,
    particles: usize,
    held: Option<&tsph_core::Runs>,
) -> Result<RunCheckpoint<T, D>, RunError> {
    let path = out.join(CHECKPOINT);
    let mut c: RunCheckpoint<T, D> = serde_json::from_str(&body(out)?)
        .map_err(|e| refuse(&path, format!("not a readable checkpoint: {e}")))?;
    if &c.scene != scene {
        return Err(refuse(
            &path,
            "it was taken with another scene (its file or --set values changed): resume with the same scene, or start again with --force",
        ));
    }
    if c.pieces > 0 {
        (c.solver.state, c.held) = parts(out, &c, particles, held)?;
    }
    Ok(c)
}

/// The state of the `n` particles of the checkpoint in pieces `head`,
/// from its ranks' parts: each rank's part at the head's step, the last
/// one or the one before it (a kill between the parts and the head, which
/// is written once every part is, leaves the parts one checkpoint ahead),
/// their runs disjoint and covering every particle, or with `held` the
/// parts whose spans meet it, covering it (the particles read, returned,
/// the others NaN). Any rank count reads it.
fn parts<T: Real + for<'de> Deserialize<'de>, const D: usize>(
    out: &Path,
    head: &RunCheckpoint<T, D>,
    n: usize,
    held: Option<&tsph_core::Runs>,
) -> Result<(tsph_core::State<T, D>, Option<tsph_core::Runs>), RunError> {
    let steps = head.solver.steps;
    // a part is read when its span meets a run of `held`
    let spans = (head.spans.len() == head.pieces).then_some(&head.spans);
    let needed = |r: usize| match (held, spans) {
        (Some(h), Some(spans)) => {
            let [a, b] = spans[r];
            (h.runs().iter()).any(|run| run.start < b && a < run.end)
        }
        _ => true,
    };
    let mut found = Vec::with_capacity(head.pieces);
    for r in (0..head.pieces).filter(|&r| needed(r)) {
        let path = out.join(part_name(r));
        let read = |p: &Path| -> Result<PartCheckpoint<T, D>, RunError> {
            let c: PartCheckpoint<T, D> = serde_json::from_str(&body_of(p)?)
                .map_err(|e| refuse(p, format!("not a readable checkpoint part: {e}")))?;
            if c.solver.steps != steps || c.rank != r || c.ranks != head.pieces {
                return Err(refuse(
                    p,
                    format!(
                        "it is part {} of {} at step {}, the checkpoint needs part {r} of {} at step {steps}",
                        c.rank, c.ranks, c.solver.steps, head.pieces
                    ),
                ));
            }
            Ok(c)
        };
        let part =
            read(&path).or_else(|last| read(&out.join(part_previous(r))).map_err(|_| last))?;
        found.push((r, part));
    }
    let vp = found
        .iter()
        .any(|(_, p)| !p.solver.state.eq_vp_strain.is_empty());
    let mut whole = tsph_core::State::for_material(n, vp, tsph_core::StressLayout::WIDEST);
    let mut covered = vec![false; n];
    for (r, p) in &found {
        let path = out.join(part_name(*r));
        let gap = |a: usize, b: usize| {
            refuse(
                &path,
                format!(
                    "its particles {a}..{b} are not its own (the parts overlap or leave a gap)"
                ),
            )
        };
        for &[a, b] in &p.runs {
            if a >= b || b > n || covered[a..b].iter().any(|&c| c) {
                return Err(gap(a, b));
            }
            covered[a..b].fill(true);
        }
        // increasing and disjoint, as a rank's runs are written
        let runs = tsph_core::Runs::from_sorted(p.runs.iter().map(|&[a, b]| a..b))
            .ok_or_else(|| gap(p.runs[0][0], p.runs[p.runs.len() - 1][1]))?;
        if p.solver.state.len() != runs.len() {
            return Err(refuse(
                &path,
                format!(
                    "it holds {} particles, its runs {}",
                    p.solver.state.len(),
                    runs.len()
                ),
            ));
        }
        whole.put_part(&runs, &p.solver.state);
    }
    let all = tsph_core::Runs::all(n);
    for run in held.unwrap_or(&all).runs() {
        if let Some(i) = run.clone().find(|&i| i >= n || !covered[i]) {
            return Err(refuse(
                &out.join(CHECKPOINT),
                format!(
                    "its parts leave real particle {i} of {n} without a state (the parts of another body, or missing)"
                ),
            ));
        }
    }
    if covered.iter().all(|&c| c) {
        return Ok((whole, None));
    }
    // what no part read is NaN, so that a read of it shows
    (0..n)
        .filter(|&i| !covered[i])
        .for_each(|i| whole.set_unknown(i));
    Ok((whole, Some(tsph_core::Runs::from_mask(&covered))))
}

/// Cuts `path` back to its first `lines` lines (the header and the rows
/// of the checkpoint); an error if it holds fewer.
pub(crate) fn truncate_lines(path: &Path, lines: u64) -> Result<(), RunError> {
    let e = |x: std::io::Error| err(path, x.to_string());
    let mut f = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .open(path)
        .map_err(e)?;
    let mut bytes = Vec::new();
    f.read_to_end(&mut bytes).map_err(e)?;
    let mut seen = 0u64;
    let mut end = None;
    for (i, b) in bytes.iter().enumerate() {
        if *b == b'\n' {
            seen += 1;
            if seen == lines {
                end = Some(i + 1);
                break;
            }
        }
    }
    let end = match (lines, end) {
        (0, _) => 0,
        (_, Some(end)) => end,
        _ => {
            return Err(err(
                path,
                format!(
                    "holds {seen} lines, the checkpoint needs {lines}: the folder was changed after the checkpoint"
                ),
            ));
        }
    };
    f.set_len(end as u64).map_err(e)
}
