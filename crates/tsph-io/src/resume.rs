//! Checkpoints of a run in its output folder, and resuming from one.
//!
//! A run with `--checkpoint-every N` writes [`CHECKPOINT`] atomically every
//! `N` steps, and every run writes one when it is interrupted. It holds
//! the scene the run was started with (after `--set`), the solver's state
//! between steps ([`tsph_core::Checkpoint`]), the number of history rows
//! written and the frames listed. `--resume` refuses a folder whose
//! checkpoint was taken with another scene, cuts the CSV histories back to
//! the rows of the checkpoint, lists its frames again and continues: the
//! histories and frames of a resumed run are those of an uninterrupted one,
//! byte for byte (`tests/resume.rs`). JSON with `float_roundtrip`, so
//! every value reads back to the same bits.

use crate::run::RunError;
use serde::{Deserialize, Serialize};
use std::io::Read;
use std::path::Path;
use tsph_core::Checkpoint;
use tsph_core::tsph_kernels::Real;

/// The checkpoint file in the output folder.
pub const CHECKPOINT: &str = "checkpoint.json";

/// What a resumed run needs besides the solver's state.
#[derive(Serialize, Deserialize)]
#[serde(bound(
    serialize = "T: Real + Serialize",
    deserialize = "T: Real + Deserialize<'de>"
))]
pub(crate) struct RunCheckpoint<T, const D: usize> {
    /// The scene, as the run read it.
    pub scene: serde_json::Value,
    /// History rows written (each CSV has these after its header).
    pub rows: u64,
    /// The frames listed in the collection: `(time, file)`.
    pub frames: Vec<(f64, String)>,
    /// The solver's state.
    pub solver: Checkpoint<T, D>,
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
    let path = out.join(CHECKPOINT);
    let text = serde_json::to_string(c).map_err(|e| err(&path, e.to_string()))?;
    crate::output::write_atomic(&path, text.as_bytes()).map_err(|e| err(&path, e.to_string()))
}

/// Reads the checkpoint in `out` and checks that it was taken with `scene`.
pub(crate) fn read<T: Real + for<'de> Deserialize<'de>, const D: usize>(
    out: &Path,
    scene: &serde_json::Value,
) -> Result<RunCheckpoint<T, D>, RunError> {
    let path = out.join(CHECKPOINT);
    let text = std::fs::read_to_string(&path).map_err(|e| {
        refuse(
            &path,
            format!("nothing to resume: {e} (a run writes it with --checkpoint-every or when interrupted)"),
        )
    })?;
    let c: RunCheckpoint<T, D> = serde_json::from_str(&text)
        .map_err(|e| refuse(&path, format!("not a readable checkpoint: {e}")))?;
    if &c.scene != scene {
        return Err(refuse(
            &path,
            "it was taken with another scene (its file or --set values changed): resume with the same scene, or start again with --force",
        ));
    }
    Ok(c)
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
