//! # tsph-io
//!
//! Scene files and outputs for Taylor-SPH:
//!
//! * [`scene`]: the JSON scene format (serde, unknown fields rejected,
//!   errors that name the file and the field), with `--set PATH=VALUE`
//!   overrides of any value;
//! * [`build()`]: checking a scene and converting it into a
//!   [`tsph_core::Setup`];
//! * [`output`]: VTK XML `.vtu` frames (vtkio), the `.pvd` collection that
//!   ParaView opens as an animation, CSV histories;
//! * [`run()`]: the time loop with its outputs and `summary.json`;
//! * [`resume`]: checkpoints in the output folder and resuming from them;
//! * [`any`]: a scene's solver whatever its precision and dimension
//!   ([`any::SceneSolver`], [`any::build_solver`]), for tools that read
//!   the scene at run time.
//!
//! The scheme itself is in `tsph-core`; the command line in `tsph-cli`.
//!
//! Tests that run a scene are integration tests (`tests/`), not unit tests:
//! a unit test that reached [`run_scene`] made the library's own test
//! binary instantiate the run loop for every dimension and precision again
//! (that binary took 165 s of a cold build in CI's profile, 4 s without
//! it). The unit tests here check the formats' private pieces.

pub mod any;
pub mod build;
pub mod output;
pub mod resume;
pub mod run;
pub mod scene;
pub mod vtu;

pub use any::{BuiltSolver, SceneSolver, build_solver};
pub use build::{Built, build, parse_quantity};
pub use run::{
    EnergySummary, ExchangeFactory, OutputLock, RunError, RunOptions, Summary, prepare_output, run,
    run_on_threads, run_scene,
};
pub use scene::{Scene, SceneError, apply_override, load, parse};
