//! The solver: a setup compiled once (boundary plan, loads, operators,
//! time step) and the time loop that calls the stages of
//! [`crate::scheme`] in the paper's order.

use crate::boundary::BoundaryPlan;
use crate::checkpoint::{Checkpoint, RestoreError};
use crate::energy::{
    EnergyAccount, EnergyLedger, StepEnergy, face_flux, kinetic_elastic, total, traction_work,
};
use crate::geometry::Particles;
use crate::hourglass::Hourglass;
use crate::loads::LoadPlan;
use crate::scheme::{self, Coefficients, Diagnostics, Instability, InstabilityKind, Workspace};
use crate::settings::{Settings, TimeStep};
use crate::setup::{
    Setup, SetupError, build_hourglass, build_operators, check_coordinates, check_initial,
    check_support, check_time_step, operator_settings,
};
use crate::state::State;
use tsph_kernels::nalgebra::SVector;
use tsph_kernels::{Operator, OperatorSettings, Real};
use tsph_materials::{Material, StressState};

/// A Taylor-SPH solver: the setup compiled once (boundary plan, loads,
/// operators, time step), the state and every buffer the time loop needs
/// (allocated once).
#[derive(Debug)]
pub struct Solver<T, const D: usize> {
    particles: Particles<T, D>,
    material: Material<T>,
    stress_state: StressState,
    settings: Settings<T>,
    plan: BoundaryPlan<T, D>,
    loads: LoadPlan<T>,
    /// Real (and their images) → virtual: the first step.
    r2v: Operator<T, D>,
    /// Virtual (and their images) → real: the second step.
    v2r: Operator<T, D>,
    operator_settings: OperatorSettings<T>,
    time_step: TimeStep<T>,
    hourglass: Option<Hourglass<T, D>>,
    time: f64,
    steps: u64,
    state: State<T, D>,
    next: State<T, D>,
    workspace: Workspace<T, D>,
    /// The constants of every step (Δt, 1/ρ, damping, free-face columns),
    /// derived once.
    coefficients: Coefficients<T>,
    ledger: EnergyLedger,
    /// The hourglass control's stored energy at the current state, once
    /// [`Solver::energy`] has asked for it: a state function that neither
    /// the step nor its stability check needs, so a step costs no fit of
    /// it (cleared whenever the state changes).
    hourglass_energy: std::sync::OnceLock<f64>,
}

impl<T: Real, const D: usize> Solver<T, D> {
    /// Checks the setup, compiles the boundary plan and the loads, builds
    /// the two operators and allocates every buffer.
    pub fn new(setup: Setup<T, D>) -> Result<Self, SetupError> {
        let Setup {
            particles,
            material,
            stress_state,
            boundaries,
            loads,
            settings,
        } = setup;
        if stress_state.dimension() != D {
            return Err(SetupError::StressState {
                state: stress_state,
                expected: stress_state.dimension(),
                dim: D,
            });
        }
        if !(material.density > T::zero() && material.density.is_finite()) {
            return Err(SetupError::Parameter {
                name: "density",
                value: material.density.to_f64(),
                allowed: "must be > 0 and finite",
            });
        }
        settings.validate()?;
        let wave_speed = stress_state.wave_speed(&material.elastic, material.density);
        let time_step = TimeStep::new(&settings, particles.spacing, wave_speed);
        check_time_step(&time_step)?;
        check_coordinates(&particles)?;
        let os = operator_settings(&settings, &particles);
        let reach = SVector::<T, D>::from_fn(|d, _| {
            settings.support_factor * os.smoothing_length * os.stretch[d]
        });
        check_support(&settings, os.smoothing_length, &reach)?;
        if !settings.allow_unstable_courant {
            check_courant_limit::<T, D>(&time_step, &os, particles.spacing)?;
        }
        let mut plan = BoundaryPlan::compile(&boundaries, &particles, &settings, &reach)?;
        let loads = LoadPlan::compile(&loads, &particles).map_err(SetupError::Load)?;
        let (r2v, v2r) = build_operators(&particles, &plan, &os)?;
        plan.normalise_tractions(&particles, &r2v, &v2r);
        let hourglass = build_hourglass(&particles, &material, &settings, &os)?;
        let (nr, nv) = (particles.real.len(), particles.virt.len());
        let coefficients = Coefficients::new(
            time_step.dt,
            material,
            stress_state,
            &settings,
            !loads.is_empty(),
            D,
        );
        let nf = plan.constraints.functions.len();
        let has_tractions = !plan.virt.traction.is_empty();
        let workspace = Workspace::for_step(nr, nv, nf, &coefficients, has_tractions);
        let state = State::for_material(nr, material.viscoplastic.is_some());
        let mut s = Self {
            particles,
            material,
            stress_state,
            settings,
            plan,
            loads,
            r2v,
            v2r,
            operator_settings: os,
            time_step,
            hourglass,
            time: 0.0,
            steps: 0,
            next: state.clone(),
            state,
            workspace,
            coefficients,
            ledger: EnergyLedger::default(),
            hourglass_energy: std::sync::OnceLock::new(),
        };
        s.reset_energy();
        let a = s.ledger.account;
        check_initial(&s.state, &a, &s.diagnostics())?;
        Ok(s)
    }

    /// Replaces the state (e.g. an initial velocity field); boundary
    /// conditions at the current time are imposed on it and the energy
    /// account restarts from it.
    pub fn set_state(&mut self, mut state: State<T, D>) {
        assert_eq!(state.velocity.len(), self.particles.real.len());
        if self.material.viscoplastic.is_none() {
            assert!(
                state.eq_vp_strain.iter().all(|x| *x == T::zero()),
                "ε̄vp of an elastic material is zero"
            );
            state.eq_vp_strain = Vec::new();
        }
        self.state = state;
        self.next = self.state.clone();
        self.reset_energy();
    }

    fn reset_energy(&mut self) {
        let ws = &mut self.workspace;
        self.plan
            .constraints
            .impose(&mut ws.function_values, &mut self.state, self.time);
        let (k, e) = kinetic_elastic(&self.material, &self.particles.real.volumes, &self.state);
        // the value the next read of the account gives too
        self.hourglass_energy = std::sync::OnceLock::new();
        let hg = self.hourglass.as_ref().map_or(0.0, |h| {
            *self
                .hourglass_energy
                .get_or_init(|| h.energy(&self.state.displacement))
        });
        let power = self.face_power(&self.state);
        self.ledger = EnergyLedger::start(k, e, hg, power);
    }

    /// `∮ (σ·n)·v dA` over the faces without a prescribed traction (W per
    /// unit section/thickness).
    fn face_power(&self, st: &State<T, D>) -> f64 {
        let f = &self.particles.faces;
        face_flux(
            f,
            &self.plan.traction_faces,
            &st.stress,
            &st.stress,
            &st.velocity,
            false,
        )
    }

    /// The kinetic energy of the last step's displacement rate,
    /// `½ ρ Σ Ω |(uⁿ⁺¹ − uⁿ)/Δt|²` (J per unit thickness in 2D): the motion a
    /// rest criterion should look at. Under
    /// [`crate::DisplacementUpdate::Midpoint`] it vanishes at a loaded
    /// steady state, where the kinetic energy of the real velocities does
    /// not.
    pub fn motion_energy(&self) -> f64 {
        let (vol, rate) = (
            &self.particles.real.volumes,
            &self.workspace.displacement_rate,
        );
        crate::energy::kinetic(self.material.density, vol, rate)
    }

    /// Time step `Δt` (s).
    pub fn dt(&self) -> T {
        self.time_step.dt
    }
    /// The time step with the spacing and wave speed it was derived from.
    pub fn time_step(&self) -> TimeStep<T> {
        self.time_step
    }
    /// Current time (s).
    pub fn time(&self) -> f64 {
        self.time
    }
    /// Steps taken.
    pub fn steps(&self) -> u64 {
        self.steps
    }
    /// The state of the real particles at the current time.
    pub fn state(&self) -> &State<T, D> {
        &self.state
    }
    /// The particle layout.
    pub fn particles(&self) -> &Particles<T, D> {
        &self.particles
    }
    /// The material.
    pub fn material(&self) -> &Material<T> {
        &self.material
    }
    /// The stress state.
    pub fn stress_state(&self) -> StressState {
        self.stress_state
    }
    /// The numerical settings.
    pub fn settings(&self) -> &Settings<T> {
        &self.settings
    }
    /// The smoothing length `h` (m) along the axis of the smallest spacing
    /// (along axis `d` it is `h · stretch[d]`, see
    /// [`Solver::operator_settings`]).
    pub fn smoothing_length(&self) -> T {
        self.operator_settings.smoothing_length
    }
    /// The settings both operators were built with.
    pub fn operator_settings(&self) -> OperatorSettings<T> {
        self.operator_settings
    }
    /// The fastest elastic wave speed `c` (m/s).
    pub fn wave_speed(&self) -> T {
        self.time_step.wave_speed
    }
    /// The energy account at the current time. With the hourglass control
    /// its stored energy is evaluated here, once per state, not in the step.
    pub fn energy(&self) -> EnergyAccount {
        let mut a = self.ledger.account;
        if let Some(h) = &self.hourglass {
            a.hourglass = *self
                .hourglass_energy
                .get_or_init(|| h.energy(&self.state.displacement));
        }
        a
    }
    /// The real→virtual operator (first step).
    pub fn real_to_virtual(&self) -> &Operator<T, D> {
        &self.r2v
    }
    /// The step's scratch buffers ([`Workspace::for_step`]: those the
    /// scene's step does not use are empty).
    pub fn workspace(&self) -> &Workspace<T, D> {
        &self.workspace
    }
    /// The virtual→real operator (second step).
    pub fn virtual_to_real(&self) -> &Operator<T, D> {
        &self.v2r
    }
    /// The compiled boundary plan: the constraints, the mirrored sides
    /// and the images of both particle sets.
    pub fn plan(&self) -> &BoundaryPlan<T, D> {
        &self.plan
    }
    /// The state between steps ([`Checkpoint`]): a solver built from the
    /// same setup and [`Solver::restore`]d from it continues bit-identically.
    pub fn checkpoint(&self) -> Checkpoint<T, D> {
        Checkpoint {
            time: self.time,
            steps: self.steps,
            state: self.state.clone(),
            // the account as read, its hourglass energy included
            ledger: {
                let mut l = self.ledger;
                l.account = self.energy();
                l
            },
        }
    }

    /// Puts back the state of a [`Solver::checkpoint`] taken from a solver
    /// of the same setup. Refused, leaving the solver as it was, when the
    /// fields are not one value per real particle, a value is not finite,
    /// or the time is not within one step of `steps × Δt`. For an elastic
    /// material the checkpoint's `ε̄vp` is empty, or one zero per particle
    /// (checkpoints written before the elastic state stopped carrying it).
    pub fn restore(&mut self, mut c: Checkpoint<T, D>) -> Result<(), RestoreError> {
        let n = self.state.len();
        if self.material.viscoplastic.is_none() && c.state.eq_vp_strain.len() == n {
            if c.state.eq_vp_strain.iter().any(|x| *x != T::zero()) {
                return Err(RestoreError::PlasticStrain);
            }
            c.state.eq_vp_strain = Vec::new();
        }
        let n_eq = self.state.eq_vp_strain.len();
        let st = &c.state;
        for (field, found) in [
            ("velocity", st.velocity.len()),
            ("stress", st.stress.len()),
            ("displacement", st.displacement.len()),
            ("eq_vp_strain", st.eq_vp_strain.len()),
        ] {
            let expected = if field == "eq_vp_strain" { n_eq } else { n };
            if found != expected {
                return Err(RestoreError::Particles {
                    field,
                    expected: n,
                    found,
                });
            }
        }
        let finite = |x: &T| x.is_finite();
        for (field, ok) in [
            ("velocity", st.velocity.iter().all(|v| v.iter().all(finite))),
            ("stress", st.stress.iter().all(|s| s.iter().all(finite))),
            (
                "displacement",
                st.displacement.iter().all(|u| u.iter().all(finite)),
            ),
            ("eq_vp_strain", st.eq_vp_strain.iter().all(finite)),
            ("ledger", c.ledger.is_finite()),
        ] {
            if !ok {
                return Err(RestoreError::NonFinite { field });
            }
        }
        let dt = self.coefficients.dt.to_f64();
        let expected = c.steps as f64 * dt;
        if !(c.time >= 0.0 && (c.time - expected).abs() <= dt) {
            return Err(RestoreError::Time {
                time: c.time,
                steps: c.steps,
                dt,
            });
        }
        (self.time, self.steps, self.ledger) = (c.time, c.steps, c.ledger);
        self.state = c.state;
        self.hourglass_energy = std::sync::OnceLock::new();
        Ok(())
    }

    /// The number of steps of size `Δt` needed to reach `end_time` (s): the
    /// smallest `n` with `n Δt ≥ end_time` (up to rounding by 1e-9 Δt).
    pub fn steps_to(&self, end_time: f64) -> u64 {
        self.time_step.steps_between(self.time, end_time)
    }

    /// Advances the solution by one step `Δt`, the stages of
    /// [`crate::scheme`] in the paper's order. Allocates nothing. When the
    /// step grows the energy beyond the limit the state is left at that
    /// step, so that it can be inspected or written out; a step that makes
    /// a value non-finite is undone (state, time, step count and energy
    /// account are those before it), so that no non-finite value leaves the
    /// solver.
    pub fn step(&mut self) -> Result<(), Instability> {
        let (ledger, time, steps) = (self.ledger, self.time, self.steps);
        self.hourglass_energy = std::sync::OnceLock::new();
        let result = self.advance();
        if let Err(e) = &result
            && matches!(e.kind, InstabilityKind::NonFinite { .. })
        {
            std::mem::swap(&mut self.state, &mut self.next);
            (self.ledger, self.time, self.steps) = (ledger, time, steps);
        }
        result
    }

    /// One step, the stages in order (see [`Solver::step`]).
    fn advance(&mut self) -> Result<(), Instability> {
        let c = self.coefficients;
        let t_mid = self.time + 0.5 * c.dt.to_f64();
        let t_new = self.time + c.dt.to_f64();
        let ws = &mut self.workspace;
        self.loads.body_force(t_mid, &mut ws.body);
        self.plan.set_offsets(self.time, t_mid);
        scheme::real_sources(&c, &self.state, &mut ws.real_source, &mut ws.real_eq_rate);
        let real = scheme::RealFields {
            state: &self.state,
            source: &ws.real_source,
            eq_rate: &ws.real_eq_rate,
            body: &ws.body,
        };
        scheme::first_step(&c, &self.r2v, &self.plan.real.ghosts, real, &mut ws.half);
        let input = scheme::SecondInputs {
            v2r: &self.v2r,
            images: &self.plan.virt.ghosts,
            has_tractions: !self.plan.virt.traction.is_empty(),
            state: &self.state,
            volumes: &self.particles.real.volumes,
            body: &ws.body,
            free_axes: &self.plan.free_axes,
        };
        let out = scheme::SecondOutputs {
            next: &mut self.next,
            dissipation: &mut ws.dissipation,
            damped: &mut ws.damped,
            traction_force: &mut ws.traction_force,
            mid_velocity: &mut ws.mid_velocity,
        };
        scheme::second_step(&c, input, &ws.half, out);
        if let Some(hg) = &mut self.hourglass {
            let (st, vol) = (&self.state, &self.particles.real.volumes);
            let rho = self.material.density;
            hg.accelerate(
                &st.displacement,
                &st.velocity,
                vol,
                rho,
                c.dt,
                &mut self.next.velocity,
            );
        }
        let (f, next) = (&mut ws.function_values, &mut self.next);
        self.plan.constraints.impose(f, next, t_new);
        let (p, mid, rate) = (
            &self.plan.prescribed,
            &ws.mid_velocity,
            &mut ws.displacement_rate,
        );
        scheme::update_displacement(&c, p, mid, &self.state, &mut self.next, rate);
        let load_work = self.load_work(c.half_dt);
        std::mem::swap(&mut self.state, &mut self.next);
        self.time = t_new;
        self.steps += 1;
        self.account(&c, load_work);
        self.check()
    }

    /// The bytes one [`Solver::step`] moves, array by array, stage by stage
    /// in the order of [`Solver::step`]'s stages (see [`crate::traffic`] for
    /// what is counted). Each stage lists exactly the arrays its pass reads
    /// and writes under this scene's options: the sources only for a
    /// viscoplastic material, the n+½ sources only when they are
    /// interpolated back, the damping, traction, midpoint and load arrays
    /// only when those are on. Boundary-sized arrays (constraints, faces)
    /// are counted too. Change it with the step.
    pub fn step_traffic(&self) -> crate::StepTraffic {
        use std::mem::size_of;
        let mut t = crate::StepTraffic::default();
        let c = &self.coefficients;
        let (st, nx, ws) = (&self.state, &self.next, &self.workspace);
        let vol = &self.particles.real.volumes;
        let vp = c.material.viscoplastic.is_some();
        let interpolated_sources = vp && !c.local_return();
        let damped = c.decay < T::one();
        let tractions = !self.plan.virt.traction.is_empty();
        let (loaded, entries) = self.loads.counts();
        let vec = size_of::<SVector<T, D>>();
        // body force: the loaded particles' entries zeroed and summed
        if !self.loads.is_empty() {
            t.push("body force", "body", entries * 8, (loaded + entries) * vec);
        }
        // the sources at tⁿ (eq. 3) for the first step
        const SRC: &str = "real sources";
        if vp {
            t.read_of(SRC, "state.stress", st.stress.as_slice());
            t.read_of(SRC, "state.eq_vp_strain", st.eq_vp_strain.as_slice());
            t.write_of(SRC, "real_source", ws.real_source.as_slice());
            t.write_of(SRC, "real_eq_rate", ws.real_eq_rate.as_slice());
        }
        // the first step, real → virtual (eq. 22)
        const FIRST: &str = "first step";
        t.push(FIRST, "r2v operator", self.r2v.bytes(), 0);
        t.push(FIRST, "real images", self.plan.real.ghosts.bytes_read(), 0);
        t.read_of(FIRST, "state.velocity", st.velocity.as_slice());
        t.read_of(FIRST, "state.stress", st.stress.as_slice());
        if c.has_loads {
            t.read_of(FIRST, "body", ws.body.as_slice());
        }
        if vp {
            t.read_of(FIRST, "real_source", ws.real_source.as_slice());
            t.read_of(FIRST, "state.eq_vp_strain", st.eq_vp_strain.as_slice());
            t.read_of(FIRST, "real_eq_rate", ws.real_eq_rate.as_slice());
        }
        t.write_of(FIRST, "half.velocity", ws.half.velocity.as_slice());
        t.write_of(FIRST, "half.stress", ws.half.stress.as_slice());
        if interpolated_sources {
            t.write_of(FIRST, "half.source", ws.half.source.as_slice());
            t.write_of(FIRST, "half.eq_rate", ws.half.eq_rate.as_slice());
        }
        // the second step, virtual → real (eq. 24)
        const SECOND: &str = "second step";
        t.push(SECOND, "v2r operator", self.v2r.bytes(), 0);
        t.push(
            SECOND,
            "virtual images",
            self.plan.virt.ghosts.bytes_read(),
            0,
        );
        t.read_of(SECOND, "half.velocity", ws.half.velocity.as_slice());
        t.read_of(SECOND, "half.stress", ws.half.stress.as_slice());
        if interpolated_sources {
            t.read_of(SECOND, "half.source", ws.half.source.as_slice());
            t.read_of(SECOND, "half.eq_rate", ws.half.eq_rate.as_slice());
        }
        t.read_of(SECOND, "state.velocity", st.velocity.as_slice());
        t.read_of(SECOND, "state.stress", st.stress.as_slice());
        t.read_of(SECOND, "state.eq_vp_strain", st.eq_vp_strain.as_slice());
        if c.has_loads {
            t.read_of(SECOND, "body", ws.body.as_slice());
        }
        if damped || vp {
            t.read_of(SECOND, "volumes", vol.as_slice());
        }
        t.read_of(SECOND, "free_axes", self.plan.free_axes.as_slice());
        t.write_of(SECOND, "next.velocity", nx.velocity.as_slice());
        t.write_of(SECOND, "next.stress", nx.stress.as_slice());
        t.write_of(SECOND, "next.eq_vp_strain", nx.eq_vp_strain.as_slice());
        if vp {
            t.write_of(SECOND, "dissipation", ws.dissipation.as_slice());
        }
        if damped {
            t.write_of(SECOND, "damped", ws.damped.as_slice());
        }
        if tractions {
            t.write_of(SECOND, "traction_force", ws.traction_force.as_slice());
        }
        if c.midpoint {
            t.write_of(SECOND, "mid_velocity", ws.mid_velocity.as_slice());
        }
        // the hourglass control: its acceleration, and its energy in the
        // account
        if let Some(hg) = &self.hourglass {
            let (r, w) = hg.traffic();
            t.push("hourglass", "pairs, fits, displacement", r, w);
        }
        // the boundary conditions on the new state
        let cs = &self.plan.constraints;
        let imposed = cs.velocity.len() + cs.stress_zero.len() + cs.stress_value.len();
        t.push(
            "constraints",
            "constraint lists",
            std::mem::size_of_val(cs.velocity.as_slice())
                + std::mem::size_of_val(cs.stress_zero.as_slice())
                + std::mem::size_of_val(cs.stress_value.as_slice()),
            imposed * size_of::<T>(),
        );
        // the displacement update
        const DISP: &str = "displacement";
        t.read_of(DISP, "state.velocity", st.velocity.as_slice());
        t.read_of(DISP, "next.velocity", nx.velocity.as_slice());
        t.read_of(DISP, "state.displacement", st.displacement.as_slice());
        if c.midpoint {
            t.read_of(DISP, "mid_velocity", ws.mid_velocity.as_slice());
            t.read_of(DISP, "prescribed", self.plan.prescribed.as_slice());
        }
        t.write_of(DISP, "next.displacement", nx.displacement.as_slice());
        t.write_of(DISP, "displacement_rate", ws.displacement_rate.as_slice());
        // the energy account: the load and traction work on both velocity
        // levels, kinetic and elastic energy, the per-particle losses, the
        // faces' power (and, under the midpoint update, their work on the
        // displacement increments)
        const ACC: &str = "energy account";
        if tractions {
            t.read_of(ACC, "traction_force", ws.traction_force.as_slice());
            t.read_of(ACC, "volumes", vol.as_slice());
            t.read_of(ACC, "state.velocity", st.velocity.as_slice());
            t.read_of(ACC, "next.velocity", nx.velocity.as_slice());
        }
        if !self.loads.is_empty() {
            let passes = if c.midpoint { 2 } else { 1 };
            t.push(ACC, "loaded particles", passes * loaded * (4 + 3 * vec), 0);
        }
        t.read_of(ACC, "volumes", vol.as_slice());
        t.read_of(ACC, "new velocity", nx.velocity.as_slice());
        t.read_of(ACC, "new stress", nx.stress.as_slice());
        if vp {
            t.read_of(ACC, "dissipation", ws.dissipation.as_slice());
        }
        if damped {
            t.read_of(ACC, "damped", ws.damped.as_slice());
        }
        let on_faces: usize = self.particles.faces.iter().map(|f| f.particles.len()).sum();
        let per_face_particle =
            size_of::<usize>() + size_of::<T>() + size_of::<tsph_materials::Sym3<T>>() + vec;
        let passes = if c.midpoint { 2 } else { 1 };
        t.push(
            ACC,
            "face particles",
            passes * on_faces * per_face_particle,
            0,
        );
        t
    }

    /// The prescribed tractions' and the loads' work in the last step on
    /// the real velocities `(vⁿ + vⁿ⁺¹)/2 Δt` (J), whose kinetic energy the
    /// account holds. Called before the state buffers are swapped.
    fn load_work(&self, half_dt: T) -> f64 {
        let (v0, v1) = (&self.state.velocity, &self.next.velocity);
        let (ws, vol) = (&self.workspace, &self.particles.real.volumes);
        let tractions = !self.plan.virt.traction.is_empty();
        let work = traction_work(tractions, vol, &ws.traction_force, v0, v1, half_dt);
        work + self
            .loads
            .work(vol, &ws.body, |p| (v0[p] + v1[p]) * half_dt)
    }

    /// Books the step just taken (state swapped: `next` holds `tⁿ`).
    fn account(&mut self, c: &Coefficients<T>, load_work: f64) {
        let ws = &self.workspace;
        let vol = &self.particles.real.volumes;
        let (kinetic, elastic) = kinetic_elastic(&self.material, vol, &self.state);
        // under the midpoint update the account books every face's and
        // load's work on the displacement increments, Σ m (σ̄·n)·Δu with σ̄
        // the mean of the two levels (damped to rest this work is F δ,
        // tested on the cantilever)
        let displacement_work = c.midpoint.then(|| {
            let (faces, rate) = (&self.particles.faces, &ws.displacement_rate);
            let (sa, sb) = (&self.next.stress, &self.state.stress);
            face_flux(faces, &self.plan.traction_faces, sa, sb, rate, true) * c.dt.to_f64()
                + self.loads.work(vol, &ws.body, |p| rate[p] * c.dt)
        });
        let step = StepEnergy {
            kinetic,
            elastic,
            dissipated: match self.material.viscoplastic {
                Some(_) => total(&ws.dissipation),
                None => 0.0,
            },
            damped: if c.decay < T::one() {
                total(&ws.damped)
            } else {
                0.0
            },
            power: self.face_power(&self.state),
            load_work,
            displacement_work,
            dt: c.dt.to_f64(),
        };
        self.ledger.close_step(step);
    }

    /// Where the solver is, for a diagnosis.
    fn diagnostics(&self) -> Diagnostics<'_, T, D> {
        Diagnostics {
            step: self.steps,
            time: self.time,
            positions: &self.particles.real.positions,
            courant: self.time_step.courant(),
            smoothing_ratio: (self.operator_settings.smoothing_length / self.particles.spacing)
                .to_f64(),
        }
    }

    /// The stability check of the state just reached.
    fn check(&self) -> Result<(), Instability> {
        let a = self.ledger.account;
        let (energy, supplied) = (a.kinetic + a.elastic, self.ledger.supplied());
        let limit = self.settings.energy_growth_limit.to_f64();
        match scheme::check(&self.state, energy, supplied, limit, &self.diagnostics()) {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }
}

/// Refuses a Courant number above the von Neumann limit of the operators
/// (the kernel, `h/Δx`, `κ`, stretch and correction the run uses): such a
/// run grows without bound, often after its end time looked fine (the bar
/// at C = 1.2 reported `completed` at 10 ms and blew up at 33.7 ms)
/// ([`crate::stability::scene_courant_limit`]).
fn check_courant_limit<T: Real, const D: usize>(
    time_step: &TimeStep<T>,
    os: &OperatorSettings<T>,
    spacing: T,
) -> Result<(), SetupError> {
    // an operator that cannot be built here fails the real build next,
    // with its own message
    let Ok(vn) = crate::stability::scene_courant_limit::<T, D>(os, spacing) else {
        return Ok(());
    };
    let limit = vn.courant;
    let courant = time_step.courant();
    if limit.is_finite() && courant > limit * (1.0 + 1e-9) {
        return Err(SetupError::CourantLimit {
            dimension: D,
            kernel: os.kernel,
            courant,
            limit,
            ratio: (os.smoothing_length / spacing).to_f64(),
            support: os.support_factor.to_f64(),
            correction: os.correction,
        });
    }
    Ok(())
}
