//! # tsph-validation
//!
//! Analytic solutions and reference cases for tsph, and the tests that pin
//! them: the 1D bar against eq. 25 and d'Alembert ([`analytic::Bar`],
//! [`bar::run_bar`]), and where eq. 25 does not hold against a
//! method-of-characteristics solution ([`characteristics::Characteristics`]).
//! Nothing depends on this crate.

pub mod analytic;
pub mod bar;
pub mod baselines;
pub mod cantilever;
pub mod characteristics;
pub mod column;
pub mod figures;
pub mod shear_band;
pub mod study;

/// The workspace root (for locating `scenes/`).
pub fn workspace_root() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The path of a shipped scene.
pub fn scene(name: &str) -> std::path::PathBuf {
    workspace_root().join("scenes").join(name)
}
