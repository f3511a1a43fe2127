//! A solver of any precision and dimension behind one type, built from a
//! scene: what a tool that reads a scene at run time (`tsph bench`, `tsph
//! check`, a test) drives without naming `Solver<T, D>`.
//!
//! Why it exists: an optimised build shares no generic instantiations
//! between crates, so every crate that called `build::<T, D>` and
//! `Solver::<T, D>::step` itself compiled the whole scheme again for each
//! `(T, D)` it named (`tsph-cli`'s library took 269 s of CI's 881 s build
//! on the 2-core development machine that way, its test binary 76 s, the
//! fuzzing test 119 s). Through [`SceneSolver`] the scheme is compiled
//! once, here, where [`crate::run_scene`] compiles it anyway; a caller's
//! code stays free of the scheme's generics. The methods return `f64` and
//! counts whatever the precision.

use crate::build::{Built, build, step_count};
use crate::output::{FrameCells, frame_model};
use crate::run::{RunError, prepare_solver, setup_error};
use crate::scene::{Scene, SceneError};
use std::path::Path;
use tsph_core::decomposition::{Decomposition, DomainPlan};
use tsph_core::tsph_kernels::Real;
use tsph_core::{Instability, Precision, Solver, StepTraffic};
use vtkio::model::Vtk;

/// What a tool reads of, and does with, a [`Solver`] of a scene, whatever
/// its float type `T` and dimension `D` (every method is the solver's
/// method of that name unless it says otherwise; floats as `f64`).
pub trait SceneSolver: Send + Sync {
    /// The dimension `D` (1, 2 or 3).
    fn dimension(&self) -> usize;
    /// The real particles.
    fn real_particles(&self) -> usize;
    /// The virtual particles.
    fn virtual_particles(&self) -> usize;
    /// The time step Δt (s).
    fn dt(&self) -> f64;
    /// The time reached (s).
    fn time(&self) -> f64;
    /// The steps taken.
    fn steps(&self) -> u64;
    /// The smoothing length h (m).
    fn smoothing_length(&self) -> f64;
    /// The elastic P-wave speed (m/s).
    fn wave_speed(&self) -> f64;
    /// The Courant number of the time step.
    fn courant(&self) -> f64;
    /// The Courant limit of the scene's lattice from the von Neumann
    /// analysis ([`tsph_core::stability::scene_courant_limit`]); NaN where
    /// it has none.
    fn courant_limit(&self) -> f64;
    /// One step ([`Solver::step`]).
    fn step(&mut self) -> Result<(), Instability>;
    /// The steps to reach `end_time` (s), checked against `max_steps`
    /// ([`crate::build::step_count`]).
    fn step_count(&self, end_time: f64, max_steps: u64, file: &Path) -> Result<u64, SceneError>;
    /// The energy account at the current time ([`Solver::energy`]): what
    /// a history row reads, the hourglass control's stored energy
    /// evaluated once per state.
    fn energy(&self) -> tsph_core::EnergyAccount;
    /// Times the step's stages from now on (`true`) or stops (`false`).
    fn time_stages(&mut self, on: bool);
    /// The seconds per step of each stage since [`SceneSolver::time_stages`]
    /// turned the timing on, in the step's order (empty when it is off).
    fn stage_seconds(&self) -> Vec<(&'static str, f64)>;
    /// The bytes one step moves ([`Solver::step_traffic`]).
    fn step_traffic(&self) -> StepTraffic;
    /// The pairs of the two operators, real → virtual plus virtual → real.
    fn pairs(&self) -> usize;
    /// The row patterns of the real → virtual and virtual → real operators.
    fn row_patterns(&self) -> [usize; 2];
    /// The hourglass control's row patterns, when it acts.
    fn hourglass_patterns(&self) -> Option<usize>;
    /// True when every real particle's velocity is finite.
    fn velocity_is_finite(&self) -> bool;
    /// The VTK model of the current frame ([`crate::output::frame_model`]).
    fn frame_model(&self, title: &str, cells: FrameCells) -> Vtk;
    /// The unknowns of the step matrix of the stability analysis
    /// ([`tsph_core::stability::step_matrix_unknowns`]).
    fn stability_unknowns(&self) -> usize;
    /// The values per real and per virtual halo particle
    /// ([`Solver::halo_widths`]).
    fn halo_widths(&self) -> (usize, usize);
    /// Each rank's plan of a decomposition into `ranks` blocks
    /// ([`Solver::partition_as`]).
    fn partition_as(&self, ranks: usize, how: Decomposition) -> Vec<DomainPlan>;
    /// The axis slabs are cut along ([`Solver::cut_axis`]).
    fn cut_axis(&self) -> usize;
}

impl<T: Real, const D: usize> SceneSolver for Solver<T, D> {
    fn dimension(&self) -> usize {
        D
    }
    fn real_particles(&self) -> usize {
        self.particles().real.len()
    }
    fn virtual_particles(&self) -> usize {
        self.particles().virt.len()
    }
    fn dt(&self) -> f64 {
        Solver::dt(self).to_f64()
    }
    fn time(&self) -> f64 {
        Solver::time(self)
    }
    fn steps(&self) -> u64 {
        Solver::steps(self)
    }
    fn smoothing_length(&self) -> f64 {
        Solver::smoothing_length(self).to_f64()
    }
    fn wave_speed(&self) -> f64 {
        Solver::wave_speed(self).to_f64()
    }
    fn courant(&self) -> f64 {
        self.time_step().courant()
    }
    fn courant_limit(&self) -> f64 {
        tsph_core::stability::scene_courant_limit::<T, D>(
            &self.operator_settings(),
            self.particles().spacing,
        )
        .map_or(f64::NAN, |l| l.courant)
    }
    fn step(&mut self) -> Result<(), Instability> {
        Solver::step(self)
    }
    fn step_count(&self, end_time: f64, max_steps: u64, file: &Path) -> Result<u64, SceneError> {
        step_count(self, end_time, max_steps, file)
    }
    fn time_stages(&mut self, on: bool) {
        Solver::time_stages(self, on);
    }
    fn stage_seconds(&self) -> Vec<(&'static str, f64)> {
        self.stage_times().map(|t| t.per_step()).unwrap_or_default()
    }
    fn energy(&self) -> tsph_core::EnergyAccount {
        Solver::energy(self)
    }
    fn step_traffic(&self) -> StepTraffic {
        Solver::step_traffic(self)
    }
    fn pairs(&self) -> usize {
        self.real_to_virtual().n_pairs() + self.virtual_to_real().n_pairs()
    }
    fn row_patterns(&self) -> [usize; 2] {
        [
            self.real_to_virtual().n_patterns(),
            self.virtual_to_real().n_patterns(),
        ]
    }
    fn hourglass_patterns(&self) -> Option<usize> {
        self.hourglass().map(|h| h.n_patterns())
    }
    fn velocity_is_finite(&self) -> bool {
        self.state()
            .velocity
            .iter()
            .all(|v| v.iter().all(|x| x.is_finite()))
    }
    fn frame_model(&self, title: &str, cells: FrameCells) -> Vtk {
        frame_model(self, title, cells)
    }
    fn stability_unknowns(&self) -> usize {
        tsph_core::stability::step_matrix_unknowns(self)
    }
    fn halo_widths(&self) -> (usize, usize) {
        Solver::halo_widths(self)
    }
    fn partition_as(&self, ranks: usize, how: Decomposition) -> Vec<DomainPlan> {
        Solver::partition_as(self, ranks, how)
    }
    fn cut_axis(&self) -> usize {
        Solver::cut_axis(self)
    }
}

/// A scene's solver ([`SceneSolver`]) with what [`build`] read beside it.
pub struct BuiltSolver {
    /// The solver, its operators built ([`prepare_solver`]).
    pub solver: Box<dyn SceneSolver>,
    /// End time (s).
    pub end_time: f64,
    /// The most steps the run may take.
    pub max_steps: u64,
}

/// The solver of `scene` (read from `file`, which errors name) in the
/// float type `precision` (not necessarily the scene's
/// `discretisation.precision`: `tsph check` analyses every scene in
/// `f64`): [`build`], then [`prepare_solver`].
pub fn build_solver(
    scene: &Scene,
    file: &Path,
    precision: Precision,
) -> Result<BuiltSolver, RunError> {
    fn of<T: Real, const D: usize>(scene: &Scene, file: &Path) -> Result<BuiltSolver, RunError> {
        let Built {
            setup,
            end_time,
            max_steps,
            ..
        } = build::<T, D>(scene, file)?;
        Ok(BuiltSolver {
            solver: Box::new(prepare_solver(setup, file)?),
            end_time,
            max_steps,
        })
    }
    use Precision::{F32, F64};
    match (scene.dimension, precision) {
        (1, F64) => of::<f64, 1>(scene, file),
        (2, F64) => of::<f64, 2>(scene, file),
        (3, F64) => of::<f64, 3>(scene, file),
        (1, F32) => of::<f32, 1>(scene, file),
        (2, F32) => of::<f32, 2>(scene, file),
        (3, F32) => of::<f32, 3>(scene, file),
        (d, _) => Err(dimension_error(file, d)),
    }
}

/// The spectral radius of the step matrix of `scene`'s linear elastic
/// step in `f64` ([`tsph_core::stability::spectral_radius`]), and the
/// matrix's unknowns. The solver is built first, so that a scene it
/// refuses gives the solver's error.
pub fn spectral_radius(scene: &Scene, file: &Path) -> Result<(f64, usize), RunError> {
    fn of<const D: usize>(scene: &Scene, file: &Path) -> Result<(f64, usize), RunError> {
        let built = build::<f64, D>(scene, file)?;
        let probe = prepare_solver(built.setup.clone(), file)?;
        let m = tsph_core::stability::step_matrix_unknowns(&probe);
        let groups = group_names(&built.setup);
        let r = tsph_core::stability::spectral_radius(built.setup)
            .map_err(|e| setup_error(file, &groups, e))?;
        Ok((r, m))
    }
    match scene.dimension {
        1 => of::<1>(scene, file),
        2 => of::<2>(scene, file),
        3 => of::<3>(scene, file),
        d => Err(dimension_error(file, d)),
    }
}

/// The amplification per step of `scene`'s linear elastic step in `f64`
/// after `iterations` seeded power iterations
/// ([`tsph_core::stability::amplification`]), for each entry of
/// `iterations` in turn (each from the same setup and `seed`).
pub fn amplification(
    scene: &Scene,
    file: &Path,
    iterations: &[usize],
    seed: u64,
) -> Result<Vec<f64>, RunError> {
    fn of<const D: usize>(
        scene: &Scene,
        file: &Path,
        iterations: &[usize],
        seed: u64,
    ) -> Result<Vec<f64>, RunError> {
        let built = build::<f64, D>(scene, file)?;
        let groups = group_names(&built.setup);
        iterations
            .iter()
            .map(|&n| {
                tsph_core::stability::amplification(built.setup.clone(), n, seed)
                    .map_err(|e| setup_error(file, &groups, e))
            })
            .collect()
    }
    match scene.dimension {
        1 => of::<1>(scene, file, iterations, seed),
        2 => of::<2>(scene, file, iterations, seed),
        3 => of::<3>(scene, file, iterations, seed),
        d => Err(dimension_error(file, d)),
    }
}

/// The names of a setup's boundary groups, in order (for
/// [`setup_error`]).
fn group_names<T: Real, const D: usize>(setup: &tsph_core::Setup<T, D>) -> Vec<String> {
    setup.boundaries.iter().map(|g| g.name.clone()).collect()
}

/// The error of a scene whose `dimension` is not 1, 2 or 3.
fn dimension_error(file: &Path, d: usize) -> RunError {
    SceneError::Invalid {
        file: file.to_path_buf(),
        field: "dimension".into(),
        message: format!("{d} is not allowed: must be 1, 2 or 3"),
    }
    .into()
}
