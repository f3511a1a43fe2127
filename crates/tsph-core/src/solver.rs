//! The solver: a setup compiled once (boundary plan, loads, operators,
//! time step) and the time loop that calls the stages of
//! [`crate::scheme`] in the paper's order.

use crate::boundary::BoundaryPlan;
use crate::checkpoint::{Checkpoint, RestoreError};
use crate::decomposition::{Decomposition, DomainPlan, Exchange, Reads, reduce_sums};
use crate::energy::{
    EnergyAccount, EnergyLedger, StepEnergy, face_flux_over, kinetic_elastic,
    kinetic_elastic_estimate, kinetic_elastic_over, kinetic_over, total_over, traction_work_over,
};
use crate::exact::ExactSum;
use crate::geometry::Particles;
use crate::hourglass::Hourglass;
use crate::loads::LoadPlan;
use crate::runs::Runs;
use crate::scheme::{self, Coefficients, Diagnostics, Instability, InstabilityKind, Workspace};
use crate::settings::{Settings, TimeStep};
use crate::setup::{
    Setup, SetupError, build_hourglass, build_operators, check_coordinates, check_initial,
    check_support, check_time_step, operator_settings,
};
use crate::state::{State, StressArray, StressLayout};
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
    /// The exact kinetic and elastic energy of the current state, once
    /// [`Solver::energy`] has asked for them (cleared whenever the state
    /// changes): the step books their floating-point estimate, which its
    /// stability check needs, and the exact sums are taken where the
    /// account is read.
    exact_energies: std::sync::OnceLock<(f64, f64)>,
    /// The error bound of the estimate the last step booked (J):
    /// `2 n ε Σ |terms|` over the `n` real particles
    /// ([`crate::energy::kinetic_elastic_estimate`]).
    estimate_error: f64,
    /// Whether the account of the steps to come is read after each
    /// ([`Solver::read_energy_after_steps`]; true unless told otherwise).
    energy_read: bool,
    /// The wall time per stage of the steps since [`Solver::time_stages`]
    /// switched it on (`None`: off, the step reads no clock).
    stage_times: Option<crate::StageTimes>,
    /// The rank's part of a distributed run ([`Solver::distribute`]);
    /// `None` for one rank owning every particle.
    domain: Option<Domain>,
    /// Whether every rank holds the whole body's current state (one rank
    /// always; a distributed one after [`Solver::gather`] until the next
    /// step), so that a second gather of the same state costs nothing.
    whole: bool,
    /// Every real and every virtual particle: what one rank steps.
    all: (Runs, Runs),
}

/// A rank's part of a distributed run: its blocks and halos
/// ([`DomainPlan`]), the transport, and the message buffers (allocated
/// once, reused every step).
#[derive(Debug)]
struct Domain {
    plan: DomainPlan,
    exchange: Box<dyn Exchange>,
    /// Every real particle this rank receives, increasing by owner.
    real_halo: Vec<u32>,
    send: Vec<Vec<f64>>,
    recv: Vec<Vec<f64>>,
}

/// Both particle sets of `particles` in `ranks` blocks of `how`
/// ([`Solver::blocks`]).
fn blocks_of<T: Real, const D: usize>(
    particles: &Particles<T, D>,
    ranks: usize,
    how: Decomposition,
) -> (Vec<Runs>, Vec<Runs>) {
    if how == Decomposition::Rcb {
        let points = |set: &crate::geometry::ParticleSet<T, D>| -> Vec<[f64; D]> {
            (set.positions.iter())
                .map(|p| std::array::from_fn(|d| p[d].to_f64()))
                .collect()
        };
        let (real, virt) = (points(&particles.real), points(&particles.virt));
        return crate::decomposition::rcb(&real, &virt, ranks);
    }
    let axis = cut_axis_of(particles);
    let keys = |set: &crate::geometry::ParticleSet<T, D>| -> Vec<f64> {
        set.positions.iter().map(|p| p[axis].to_f64()).collect()
    };
    (
        crate::decomposition::slabs(&keys(&particles.real), ranks),
        crate::decomposition::slabs(&keys(&particles.virt), ranks),
    )
}

/// [`Solver::cut_axis`] of `particles`.
fn cut_axis_of<T: Real, const D: usize>(particles: &Particles<T, D>) -> usize {
    let points: Vec<[f64; D]> = (particles.real.positions.iter())
        .map(|p| std::array::from_fn(|d| p[d].to_f64()))
        .collect();
    crate::decomposition::longest_axis(&points)
}

/// Whether `failed` holds on any rank (a collective: an exact sum).
fn any_failed(exchange: &dyn Exchange, failed: bool) -> bool {
    let mut n = [i64::from(failed)];
    exchange.sum(&mut n);
    n[0] > 0
}

/// The sources an operator's target reads in the other set: an image
/// source stands for its parent and its anchors.
struct OperatorReads<'a, T, const D: usize> {
    op: &'a Operator<T, D>,
    images: &'a crate::mirror::Ghosts<T, D>,
    /// Particles of the source set (image sources come after them).
    sources: usize,
    targets: usize,
}

impl<T: Real, const D: usize> Reads for OperatorReads<'_, T, D> {
    fn reads(&self, i: usize, f: &mut dyn FnMut(usize)) {
        let row = self.op.row(i);
        for k in 0..row.len() {
            let j = row.source(k);
            if j < self.sources {
                f(j);
            } else {
                let g = j - self.sources;
                f(self.images.parent[g] as usize);
                for a in self.images.anchors_of(g) {
                    f(a.index as usize);
                }
            }
        }
    }
    fn targets(&self) -> usize {
        self.targets
    }
}

impl<T: Real, const D: usize> Solver<T, D> {
    /// Checks the setup, compiles the boundary plan and the loads, builds
    /// the two operators and allocates every buffer.
    pub fn new(setup: Setup<T, D>) -> Result<Self, SetupError> {
        Self::build(setup, None)
    }

    /// [`Solver::new`] for rank `exchange.rank()` of a distributed run of
    /// `exchange.ranks()`, split into the blocks of `how`: the solver
    /// [`Solver::distribute_as`] makes, bit for bit in every result, but
    /// built for its block. It builds only the operator rows of its own
    /// targets (and of the targets reading a prescribed-traction image,
    /// whose sums normalise the tractions) and the hourglass rows of its
    /// fit, so the operators and the control, most of a solver's memory,
    /// take memory in proportion to the block; the particles, the state
    /// and the step's scratch stay one entry per particle of the body. A
    /// collective: every rank calls it with the same setup. A setup error
    /// is every rank's: when a row fails on any rank, every rank builds
    /// the whole operators to meet the error one rank meets, the first
    /// in target order.
    pub fn new_rank(
        setup: Setup<T, D>,
        exchange: Box<dyn Exchange>,
        how: Decomposition,
    ) -> Result<Self, SetupError> {
        Self::build(setup, Some((exchange, how)))
    }

    /// [`Solver::new`], or [`Solver::new_rank`] with `rank`: through the
    /// copy compiled in this crate for the six `(T, D)` of
    /// `crate::compiled`, else [`Solver::build_here`].
    fn build(
        setup: Setup<T, D>,
        rank: Option<(Box<dyn Exchange>, Decomposition)>,
    ) -> Result<Self, SetupError> {
        use crate::compiled::compiled;
        compiled!(T, D, |m| {
            use crate::compiled::same;
            return same(m::build(same(setup), rank));
        });
        Self::build_here(setup, rank)
    }

    /// [`Solver::build`], generic.
    pub(crate) fn build_here(
        setup: Setup<T, D>,
        rank: Option<(Box<dyn Exchange>, Decomposition)>,
    ) -> Result<Self, SetupError> {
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
        let blocks = (rank.as_ref()).map(|(e, how)| blocks_of(&particles, e.ranks(), *how));
        let own = (rank.as_ref().zip(blocks.as_ref()))
            .map(|((e, _), (real, virt))| (&real[e.rank()], &virt[e.rank()]));
        // a row that fails on one rank fails every rank, with the whole
        // build's error
        let failed = |ok: bool| rank.as_ref().is_some_and(|(e, _)| any_failed(&**e, !ok));
        let mut operators = build_operators(&particles, &plan, &os, own);
        if failed(operators.is_ok()) {
            operators = build_operators(&particles, &plan, &os, None);
        }
        let (r2v, v2r) = operators?;
        plan.normalise_tractions(&particles, &r2v, &v2r);
        let mut hourglass =
            build_hourglass(&particles, &material, &settings, &os, own.map(|o| o.0));
        if failed(hourglass.is_ok()) {
            hourglass = build_hourglass(&particles, &material, &settings, &os, None);
        }
        let hourglass = hourglass?;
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
        let layout = StressLayout::of(stress_state);
        let state = State::for_material(nr, material.viscoplastic.is_some(), layout);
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
            exact_energies: std::sync::OnceLock::new(),
            estimate_error: 0.0,
            energy_read: true,
            stage_times: None,
            domain: None,
            whole: true,
            all: (Runs::all(nr), Runs::all(nv)),
        };
        if let (Some((exchange, _)), Some(blocks)) = (rank, blocks) {
            s.attach(exchange, blocks);
        }
        // the state is whole until the foreign entries are marked
        s.reset_energy();
        let a = s.ledger.account;
        check_initial(&s.state, &a, &s.diagnostics())?;
        if s.domain.is_some() {
            s.mark_foreign();
        }
        Ok(s)
    }

    /// Replaces the state (e.g. an initial velocity field); boundary
    /// conditions at the current time are imposed on it and the energy
    /// account restarts from it. Its stress is put into the solver's layout
    /// ([`StressLayout::of`] the stress state). On a rank of a distributed
    /// run a collective (the hourglass control's energy is reduced): every
    /// rank calls it with the same whole state.
    ///
    /// # Panics
    /// When the state is not one value per real particle, carries a
    /// non-zero `ε̄vp` for an elastic material, or a non-zero component its
    /// stress state does not carry (`σ_zz` in plane stress).
    pub fn set_state(&mut self, mut state: State<T, D>) {
        assert_eq!(state.velocity.len(), self.particles.real.len());
        let layout = self.state.stress.layout();
        state.stress = std::mem::replace(&mut state.stress, StressArray::zeros(0))
            .in_layout(layout)
            .unwrap_or_else(|(i, k)| {
                panic!(
                    "particle {i}: σ_{k} is not zero, and {:?} does not carry it",
                    self.stress_state
                )
            });
        if self.material.viscoplastic.is_none() {
            assert!(
                state.eq_vp_strain.iter().all(|x| *x == T::zero()),
                "ε̄vp of an elastic material is zero"
            );
            state.eq_vp_strain = Vec::new();
        }
        self.state = state;
        self.next = self.state.clone();
        self.whole = true;
        self.reset_energy();
    }

    /// Restarts the account from the current state, which every rank holds
    /// whole here (the sums are exact, so a rank's sum over all is the
    /// distributed one).
    fn reset_energy(&mut self) {
        let ws = &mut self.workspace;
        self.plan
            .constraints
            .impose(&mut ws.function_values, &mut self.state, self.time);
        let (k, e) = kinetic_elastic(&self.material, &self.particles.real.volumes, &self.state);
        // the values the next read of the account gives too
        self.exact_energies = std::sync::OnceLock::from((k, e));
        self.estimate_error = 0.0;
        self.hourglass_energy = std::sync::OnceLock::new();
        let hg = self.stored_energy();
        let power = self.face_power(&self.state, &self.all.0).value();
        self.ledger = EnergyLedger::start(k, e, hg, power);
    }

    /// `∮ (σ·n)·v dA` over the faces without a prescribed traction (W per
    /// unit section/thickness).
    /// The terms of the face particles in `own`.
    fn face_power(&self, st: &State<T, D>, own: &Runs) -> ExactSum {
        let (f, tf) = (&self.particles.faces, &self.plan.traction_faces);
        face_flux_over(f, tf, &st.stress, &st.stress, &st.velocity, false, own)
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
        let (rho, own) = (self.material.density, self.owned());
        // the rank's part on the pool (it waits on no other rank), reduced
        let k = crate::numerics::on_pool(|| kinetic_over(rho, vol, rate, &own));
        self.reduce(&[k])[0]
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
    /// Whether the energy account ([`Solver::energy`]) will be read after
    /// each of the steps to come (true until told otherwise). Read, the
    /// step sums the kinetic and elastic energy exactly, once; not read, it
    /// books a floating-point estimate for its stability check (one pass
    /// of a floating-point add per term, about a third of the exact sums:
    /// 1,900 → 1,820 instructions per particle-step of a 2D elastic step
    /// that writes a history row every 20 steps, `scripts/instructions`),
    /// and a read sums them exactly then. A hint:
    /// the account read and the check's verdict are the same either way.
    /// `tsph run` sets it before each step from the steps it records.
    pub fn read_energy_after_steps(&mut self, read: bool) {
        self.energy_read = read;
    }

    /// The energy account at the current time. Its kinetic and elastic
    /// energies are the exact sums over the particles, and with the
    /// hourglass control its stored energy is evaluated, here, once per
    /// state, not in the step (which books a floating-point estimate of
    /// the first two for its stability check). In a distributed run the
    /// first read after a step is a collective.
    pub fn energy(&self) -> EnergyAccount {
        let mut a = self.ledger.account;
        (a.kinetic, a.elastic) = self.exact_kinetic_elastic();
        if self.hourglass.is_some() {
            a.hourglass = self.stored_energy();
        }
        a
    }

    /// The exact kinetic and elastic energy of the current state (J),
    /// summed once per state: each rank's terms over its own particles,
    /// reduced exactly (a collective in a distributed run).
    fn exact_kinetic_elastic(&self) -> (f64, f64) {
        *self.exact_energies.get_or_init(|| {
            let own = self.owned();
            let vol = &self.particles.real.volumes;
            let (k, e) = crate::numerics::on_pool(|| {
                kinetic_elastic_over(&self.material, vol, &self.state, &own)
            });
            let r = self.reduce(&[k, e]);
            (r[0], r[1])
        })
    }

    /// The hourglass control's stored energy `Φ(u)` at the current state
    /// (0 without the control), evaluated once per state: each rank's terms
    /// over its own particles, reduced exactly (a collective in a
    /// distributed run).
    fn stored_energy(&self) -> f64 {
        self.hourglass.as_ref().map_or(0.0, |h| {
            *self.hourglass_energy.get_or_init(|| {
                let u = &self.state.displacement;
                let own = self.owned();
                let part = crate::numerics::on_pool(|| h.energy_of_stored(u, &own));
                self.reduce(&[part])[0]
            })
        })
    }

    /// Makes this solver rank `exchange.rank()` of a distributed run of
    /// `exchange.ranks()`: it keeps every array of the whole body (the
    /// setup is replicated, every rank built the same one; a solver of
    /// [`Solver::new_rank`] is built for its block instead) but steps only
    /// its own block of each particle set ([`DomainPlan`]), receiving the
    /// halo it reads from the other ranks before each of the two steps,
    /// and reduces every sum exactly. The results are bit-identical to one
    /// rank's. Call it on every rank with the same state (after
    /// [`Solver::new`], [`Solver::set_state`] or [`Solver::restore`]);
    /// between steps only the rank's own particles and its halo are
    /// current until [`Solver::gather`].
    pub fn distribute(&mut self, exchange: Box<dyn Exchange>) {
        self.distribute_as(exchange, Decomposition::Slabs);
    }

    /// [`Solver::distribute`] with the blocks of `how` (slabs or
    /// recursive coordinate bisection): the same results, other halos.
    pub fn distribute_as(&mut self, exchange: Box<dyn Exchange>, how: Decomposition) {
        let blocks = self.blocks(exchange.ranks(), how);
        self.attach(exchange, blocks);
        self.mark_foreign();
    }

    /// Makes this solver the rank `exchange.rank()` of the split `blocks`:
    /// its plan from its operators' rows, linked with the other ranks' (a
    /// collective).
    fn attach(&mut self, exchange: Box<dyn Exchange>, blocks: (Vec<Runs>, Vec<Runs>)) {
        let ranks = exchange.ranks();
        let mut plan = self.plan_of(exchange.rank(), blocks);
        plan.link(exchange.as_ref());
        let real_halo = plan.real_recv.concat();
        self.domain = Some(Domain {
            plan,
            exchange,
            real_halo,
            send: vec![Vec::new(); ranks],
            recv: vec![Vec::new(); ranks],
        });
    }

    /// Sets what this rank neither owns nor receives to NaN.
    fn mark_foreign(&mut self) {
        let (nr, nv) = (self.particles.real.len(), self.particles.virt.len());
        let Some(Domain {
            plan, real_halo, ..
        }) = &self.domain
        else {
            return;
        };
        // what the rank neither owns nor receives is NaN from here on, so
        // that a read of it shows as a non-finite result (the tests compare
        // bits) instead of a silently stale value
        let mut foreign = vec![true; nr];
        plan.real().iter().for_each(|i| foreign[i] = false);
        real_halo.iter().for_each(|&j| foreign[j as usize] = false);
        for st in [&mut self.state, &mut self.next] {
            (0..nr)
                .filter(|&i| foreign[i])
                .for_each(|i| st.set_unknown(i));
        }
        let (nan, stride) = (T::of(f64::NAN), self.state.stress.stride());
        let mut foreign_virt = vec![true; nv];
        plan.virt().iter().for_each(|i| foreign_virt[i] = false);
        plan.virt_recv
            .iter()
            .flatten()
            .for_each(|&j| foreign_virt[j as usize] = false);
        let h = &mut self.workspace.half;
        for i in (0..nv).filter(|&i| foreign_virt[i]) {
            h.velocity[i].fill(nan);
            h.stress.as_mut_slice()[i * stride..(i + 1) * stride].fill(nan);
        }
        // the foreign entries are NaN: the state is whole again at a gather
        self.whole = false;
    }

    /// The receive lists of `rank` in the split `blocks` ([`DomainPlan::new`]
    /// from this solver's operators, images and hourglass pairs).
    fn plan_of(&self, rank: usize, blocks: (Vec<Runs>, Vec<Runs>)) -> DomainPlan {
        let (nr, nv) = (self.particles.real.len(), self.particles.virt.len());
        let r2v = OperatorReads {
            op: &self.r2v,
            images: &self.plan.real.ghosts,
            sources: nr,
            targets: nv,
        };
        let v2r = OperatorReads {
            op: &self.v2r,
            images: &self.plan.virt.ghosts,
            sources: nv,
            targets: nr,
        };
        let pairs = self.hourglass.as_ref().map(|h| {
            move |i: usize, f: &mut dyn FnMut(usize)| {
                for j in h.pairs_of(i) {
                    f(j)
                }
            }
        });
        let pairs_dyn = pairs
            .as_ref()
            .map(|p| p as &crate::decomposition::Pairs<'_>);
        let (real_blocks, virt_blocks) = blocks;
        DomainPlan::new(rank, real_blocks, virt_blocks, &r2v, &v2r, pairs_dyn)
    }

    /// Both particle sets in `ranks` blocks: slabs along the longest axis
    /// of the real set, each balanced by its particle count
    /// ([`crate::decomposition::slabs`]), or by recursive coordinate
    /// bisection ([`crate::decomposition::rcb`]).
    fn blocks(&self, ranks: usize, how: Decomposition) -> (Vec<Runs>, Vec<Runs>) {
        blocks_of(&self.particles, ranks, how)
    }

    /// The axis a distributed run cuts its slabs along: that of the real
    /// set's largest extent (the first of equals).
    pub fn cut_axis(&self) -> usize {
        cut_axis_of(&self.particles)
    }

    /// Every rank's plan of a run of this scene on `ranks` ranks, send
    /// lists included, computed here without running it (what
    /// `tsph check --ranks` reports): O(N) per rank.
    pub fn partition(&self, ranks: usize) -> Vec<DomainPlan> {
        self.partition_as(ranks, Decomposition::Slabs)
    }

    /// [`Solver::partition`] with the blocks of `how`.
    pub fn partition_as(&self, ranks: usize, how: Decomposition) -> Vec<DomainPlan> {
        let blocks = self.blocks(ranks, how);
        let mut plans: Vec<DomainPlan> = (0..ranks)
            .map(|r| self.plan_of(r, blocks.clone()))
            .collect();
        for r in 0..ranks {
            for s in 0..ranks {
                if r != s {
                    plans[r].real_send[s] = plans[s].real_recv[r].clone();
                    plans[r].virt_send[s] = plans[s].virt_recv[r].clone();
                }
            }
        }
        plans
    }

    /// The values per particle of the two halo messages of a step: (real
    /// state, virtual n+½ values), each sent as an 8-byte float.
    pub fn halo_widths(&self) -> (usize, usize) {
        (state_width(&self.state), half_width(&self.workspace.half))
    }

    /// This rank's plan in a distributed run (`None` for one rank).
    pub fn domain_plan(&self) -> Option<&DomainPlan> {
        self.domain.as_ref().map(|d| &d.plan)
    }

    /// This rank (0 for a run that is not distributed).
    pub fn rank(&self) -> usize {
        self.domain.as_ref().map_or(0, |d| d.exchange.rank())
    }

    /// Rank 0's `value` on every rank (`value` itself on one rank):
    /// decisions a rank takes from its own clock or signals.
    pub fn agree(&self, value: bool) -> bool {
        self.domain
            .as_ref()
            .map_or(value, |d| d.exchange.agree(value))
    }

    /// Waits until every rank has called it (a collective; nothing on one
    /// rank): what one rank writes after it may name what each wrote
    /// before it (the `.pvtu` of a frame names every rank's piece).
    pub fn barrier(&self) {
        if let Some(d) = &self.domain {
            d.exchange.sum(&mut [0]);
        }
    }

    /// Brings every rank's own particles' state to every rank (a
    /// collective), so that [`Solver::state`] is the whole body's on each:
    /// what outputs, probes and checkpoints read. Nothing to do on one rank.
    /// A second call on the same state returns at once.
    pub fn gather(&mut self) {
        let Some(d) = &self.domain else {
            return;
        };
        if self.whole {
            return;
        }
        self.whole = true;
        let width = state_width(&self.state);
        let blocks = &d.plan.real_blocks;
        let counts: Vec<usize> = blocks.iter().map(|b| b.len() * width).collect();
        let own: Vec<u32> = d.plan.real().iter().map(|j| j as u32).collect();
        let mut mine = Vec::with_capacity(own.len() * width);
        pack_state(&self.state, &own, &mut mine);
        let all = d.exchange.all_gather(&mine, &counts);
        // every rank's block in rank order, as the values arrive
        let every: Vec<u32> = blocks
            .iter()
            .flat_map(Runs::iter)
            .map(|j| j as u32)
            .collect();
        unpack_state(&mut self.state, &every, &all);
    }

    /// Brings the current state of the real particles `list` (increasing)
    /// from their owners to every rank (a collective; nothing to do on
    /// one rank or when the state is whole): what a probe history reads,
    /// a few particles instead of the body. The rest of the state is left
    /// as it is.
    pub fn gather_only(&mut self, list: &[u32]) {
        let Some(d) = &self.domain else {
            return;
        };
        if self.whole {
            return;
        }
        let width = state_width(&self.state);
        let blocks = &d.plan.real_blocks;
        // each rank's part of the list, in rank order as the values arrive
        let parts: Vec<Vec<u32>> = blocks
            .iter()
            .map(|b| {
                list.iter()
                    .copied()
                    .filter(|&j| b.contains(j as usize))
                    .collect()
            })
            .collect();
        let counts: Vec<usize> = parts.iter().map(|p| p.len() * width).collect();
        let mine = &parts[d.plan.rank];
        let mut packed = Vec::with_capacity(mine.len() * width);
        pack_state(&self.state, mine, &mut packed);
        let all = d.exchange.all_gather(&packed, &counts);
        unpack_state(&mut self.state, &parts.concat(), &all);
    }

    /// The real particles whose state this rank computes: its block of a
    /// distributed run, all of them on one rank.
    pub fn own_real(&self) -> Runs {
        self.owned()
    }

    /// Plans what [`Solver::fetch`] brings to this rank: the real
    /// particles of `wanted` (increasing) that other ranks own, by owner,
    /// and what this rank sends them of its own. The rank's real halo is
    /// received after every step, so it is current between steps and not
    /// fetched again (a piece's cell corners across a cut usually are in
    /// it). A collective in a distributed run (every rank calls it, each
    /// with its own list, once at setup); empty on one rank.
    pub fn plan_fetch(&self, wanted: &[u32]) -> crate::decomposition::Fetch {
        let Some(d) = &self.domain else {
            return crate::decomposition::Fetch::default();
        };
        let n = self.particles.real.len();
        let blocks = &d.plan.real_blocks;
        let owner = crate::decomposition::owners(blocks, n);
        let mut current = vec![false; n];
        d.real_halo.iter().for_each(|&j| current[j as usize] = true);
        let mut recv = vec![Vec::new(); blocks.len()];
        for &j in wanted.iter().filter(|&&j| !current[j as usize]) {
            let r = owner[j as usize] as usize;
            if r != d.plan.rank {
                recv[r].push(j);
            }
        }
        let [send] = crate::decomposition::send_lists(d.exchange.as_ref(), [&recv]);
        crate::decomposition::Fetch { recv, send }
    }

    /// Brings the current state of the particles `fetch` plans from their
    /// owners (point to point, a collective: every rank calls it with its
    /// own plan), so that this rank holds its own particles and those:
    /// what a rank's piece of a frame reads. Nothing to do on one rank or
    /// when the state is whole.
    pub fn fetch(&mut self, fetch: &crate::decomposition::Fetch) {
        let Some(d) = &mut self.domain else {
            return;
        };
        if self.whole {
            return;
        }
        let width = state_width(&self.state);
        swap_lists(
            d.exchange.as_ref(),
            (&mut d.send, &mut d.recv),
            (&fetch.send, &fetch.recv),
            &mut self.state,
            width,
            pack_state,
            unpack_state,
        );
    }

    /// The real particles this rank steps (all of them on one rank).
    fn owned(&self) -> Runs {
        self.domain
            .as_ref()
            .map_or(&self.all.0, |d| d.plan.real())
            .clone()
    }

    /// The virtual particles this rank steps (all of them on one rank).
    fn owned_virt(&self) -> Runs {
        self.domain
            .as_ref()
            .map_or(&self.all.1, |d| d.plan.virt())
            .clone()
    }

    /// The real particles whose hourglass fit this rank computes.
    fn fit_range(&self) -> Runs {
        self.domain
            .as_ref()
            .map_or(&self.all.0, |d| &d.plan.fit)
            .clone()
    }

    /// Exact sums reduced over the ranks (rounded on one rank).
    fn reduce(&self, sums: &[ExactSum]) -> Vec<f64> {
        match &self.domain {
            Some(d) => reduce_sums(d.exchange.as_ref(), sums),
            None => sums.iter().map(ExactSum::value).collect(),
        }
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
    /// The hourglass control (`None` without it): its rows are those of
    /// this rank's fit in a solver of [`Solver::new_rank`].
    pub fn hourglass(&self) -> Option<&Hourglass<T, D>> {
        self.hourglass.as_ref()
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
        self.checkpoint_with(self.state.clone())
    }

    /// [`Solver::checkpoint`] with the state of the real particles `part`
    /// only, in increasing order ([`State::part`]): a rank's part of the
    /// checkpoint of a distributed run, which needs only the rank's own
    /// particles to be current; with an empty `part`, the time, the step
    /// count and the energy ledger alone. Reads the energy, a collective.
    pub fn checkpoint_part(&self, part: &Runs) -> Checkpoint<T, D> {
        self.checkpoint_with(self.state.part(part))
    }

    /// The checkpoint of this solver's time, step count and ledger with
    /// `state`.
    fn checkpoint_with(&self, state: State<T, D>) -> Checkpoint<T, D> {
        Checkpoint {
            time: self.time,
            steps: self.steps,
            state,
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
    /// the stress has a non-zero component the stress state does not carry,
    /// or the time is not within one step of `steps × Δt`. For an elastic
    /// material the checkpoint's `ε̄vp` is empty, or one zero per particle
    /// (checkpoints written before the elastic state stopped carrying it).
    /// A checkpoint stores six stress components per particle whatever the
    /// layout; they are put into the solver's.
    pub fn restore(&mut self, c: Checkpoint<T, D>) -> Result<(), RestoreError> {
        self.restore_with(c, None)
    }

    /// [`Solver::restore`] from a checkpoint whose state is known for the
    /// real particles `held` only (the others NaN, unchecked): what a rank
    /// of a distributed run reads of a checkpoint in parts, its own
    /// particles and its halo ([`Solver::held`]), which is all its steps
    /// read. The state is then not whole until [`Solver::gather`].
    pub fn restore_part(&mut self, c: Checkpoint<T, D>, held: &Runs) -> Result<(), RestoreError> {
        self.restore_with(c, Some(held))
    }

    /// [`Solver::restore`], the values checked over `held` (every particle
    /// with `None`).
    fn restore_with(
        &mut self,
        mut c: Checkpoint<T, D>,
        held: Option<&Runs>,
    ) -> Result<(), RestoreError> {
        let n = self.state.len();
        let all = Runs::all(n);
        let held = held.unwrap_or(&all);
        if self.material.viscoplastic.is_none() && c.state.eq_vp_strain.len() == n {
            if held.iter().any(|i| c.state.eq_vp_strain[i] != T::zero()) {
                return Err(RestoreError::PlasticStrain);
            }
            c.state.eq_vp_strain = Vec::new();
        }
        c.state.stress = std::mem::replace(&mut c.state.stress, StressArray::zeros(0))
            .in_layout(self.state.stress.layout())
            .map_err(|(particle, component)| RestoreError::NotCarried {
                particle,
                component,
            })?;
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
        let stride = st.stress.stride();
        let stress = st.stress.as_slice();
        for (field, ok) in [
            (
                "velocity",
                held.iter().all(|i| st.velocity[i].iter().all(finite)),
            ),
            (
                "stress",
                held.iter()
                    .all(|i| stress[i * stride..(i + 1) * stride].iter().all(finite)),
            ),
            (
                "displacement",
                held.iter().all(|i| st.displacement[i].iter().all(finite)),
            ),
            (
                "eq_vp_strain",
                st.eq_vp_strain.is_empty() || held.iter().all(|i| st.eq_vp_strain[i].is_finite()),
            ),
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
        self.whole = held.len() == n;
        self.hourglass_energy = std::sync::OnceLock::new();
        self.exact_energies = std::sync::OnceLock::new();
        Ok(())
    }

    /// The real particles whose state this rank holds current between
    /// steps: its own and its real halo (every particle on one rank).
    pub fn held(&self) -> Runs {
        match &self.domain {
            Some(d) => {
                let mut held = d.plan.real().mask(self.particles.real.len());
                d.real_halo.iter().for_each(|&j| held[j as usize] = true);
                Runs::from_mask(&held)
            }
            None => self.all.0.clone(),
        }
    }

    /// Whether `value` holds on any rank (a collective: an exact sum;
    /// `value` itself on one rank).
    pub fn any(&self, value: bool) -> bool {
        self.domain
            .as_ref()
            .map_or(value, |d| any_failed(d.exchange.as_ref(), value))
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
    ///
    /// Called from outside a rayon pool, the step runs on a worker of the
    /// global pool: one hand-off per step, where each of its parallel loops
    /// would otherwise hand its work over and wait (a wake-up and a sleep
    /// per loop, most of the step's wall time on a body of a few hundred
    /// particles). Called inside a pool (`ThreadPool::install`, or a
    /// thread the pool was built on with `use_current_thread`, as `tsph`
    /// does), it runs where it is. A rank of a distributed run also steps
    /// where it is: its step waits for the other ranks' halos, and ranks
    /// that are threads of one process waiting on the workers of one pool
    /// could hold every worker.
    pub fn step(&mut self) -> Result<(), Instability> {
        use crate::compiled::compiled;
        compiled!(T, D, |m| return m::step(crate::compiled::same_mut(self)));
        self.step_here()
    }

    /// [`Solver::step`], generic: called through the copy compiled in this
    /// crate for the six `(T, D)` of `crate::compiled`.
    pub(crate) fn step_here(&mut self) -> Result<(), Instability> {
        let (ledger, time, steps) = (self.ledger, self.time, self.steps);
        // the state's energies as read so far, put back if the step is
        // undone (its check may have read the failed state's)
        let read = (
            self.estimate_error,
            std::mem::take(&mut self.hourglass_energy),
            std::mem::take(&mut self.exact_energies),
        );
        self.whole = self.domain.is_none();
        let result = if self.domain.is_some() {
            self.advance()
        } else {
            crate::numerics::on_pool(|| self.advance())
        };
        if let Err(e) = &result
            && matches!(e.kind, InstabilityKind::NonFinite { .. })
        {
            std::mem::swap(&mut self.state, &mut self.next);
            self.whole = self.domain.is_none();
            (self.ledger, self.time, self.steps) = (ledger, time, steps);
            (
                self.estimate_error,
                self.hourglass_energy,
                self.exact_energies,
            ) = read;
        }
        result
    }

    /// One step, the stages in order (see [`Solver::step`]). In a
    /// distributed run each stage covers the rank's own targets; the
    /// virtual halo is received between the two steps and the real halo
    /// after the step, so that it is current between steps.
    fn advance(&mut self) -> Result<(), Instability> {
        let c = self.coefficients;
        let t_mid = self.time + 0.5 * c.dt.to_f64();
        let t_new = self.time + c.dt.to_f64();
        let (own, fit, virt) = (self.owned(), self.fit_range(), self.owned_virt());
        let mut lap = crate::stage_times::Lap::new(self.stage_times.is_some());
        let ws = &mut self.workspace;
        self.loads.body_force(t_mid, &mut ws.body);
        self.plan.set_offsets(self.time, t_mid);
        lap.mark("body force");
        let halo = self.domain.as_ref().map_or(&[][..], |d| &d.real_halo);
        let (src, rate) = (&mut ws.real_source, &mut ws.real_eq_rate);
        scheme::real_sources(&c, &self.state, src, rate, &own, halo);
        lap.mark("real sources");
        let real = scheme::RealFields {
            state: &self.state,
            source: &ws.real_source,
            eq_rate: &ws.real_eq_rate,
            body: &ws.body,
        };
        let images = &self.plan.real.ghosts;
        scheme::first_step(&c, &self.r2v, images, real, &mut ws.half, &virt);
        lap.mark("first step");
        if let Some(d) = &mut self.domain {
            d.exchange_half(&mut ws.half);
            lap.mark("halo");
        }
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
        scheme::second_step(&c, input, &ws.half, out, &own);
        lap.mark("second step");
        if let Some(hg) = &mut self.hourglass {
            let (st, vol) = (&self.state, &self.particles.real.volumes);
            let rho = self.material.density;
            let v = &mut self.next.velocity;
            let (u, v0) = (&st.displacement, &st.velocity);
            hg.accelerate(u, v0, vol, rho, c.dt, v, &fit, &own);
            lap.mark("hourglass");
        }
        let (f, next) = (&mut ws.function_values, &mut self.next);
        self.plan.constraints.impose(f, next, t_new);
        lap.mark("constraints");
        let (p, mid, rate) = (
            &self.plan.prescribed,
            &ws.mid_velocity,
            &mut ws.displacement_rate,
        );
        let (st, next) = (&self.state, &mut self.next);
        scheme::update_displacement(&c, p, mid, st, next, rate, &own);
        lap.mark("displacement");
        let load_work = self.load_work(c.half_dt, &own);
        std::mem::swap(&mut self.state, &mut self.next);
        self.time = t_new;
        self.steps += 1;
        self.account(&c, load_work, &own);
        lap.mark("energy account");
        if let Some(d) = &mut self.domain {
            d.exchange_state(&mut self.state);
            lap.mark("halo");
        }
        let checked = self.check();
        lap.mark("check");
        if let Some(t) = &mut self.stage_times {
            t.add(&lap);
        }
        checked
    }

    /// Switches the timing of each stage of [`Solver::step`] on (from
    /// zero) or off ([`crate::StageTimes`]; what `tsph bench` reports
    /// beside each stage's bytes). It changes no result.
    pub fn time_stages(&mut self, on: bool) {
        self.stage_times = on.then(crate::StageTimes::default);
    }

    /// The stage times since [`Solver::time_stages`] switched them on.
    pub fn stage_times(&self) -> Option<&crate::StageTimes> {
        self.stage_times.as_ref()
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
    /// The rank's terms (`own`): the tractions' and the loads' work, to
    /// be reduced and added as two rounded sums.
    fn load_work(&self, half_dt: T, own: &Runs) -> [ExactSum; 2] {
        let (v0, v1) = (&self.state.velocity, &self.next.velocity);
        let (ws, vol) = (&self.workspace, &self.particles.real.volumes);
        let tractions = !self.plan.virt.traction.is_empty();
        let force = &ws.traction_force;
        let work = traction_work_over(tractions, vol, force, v0, v1, half_dt, own);
        let body = &ws.body;
        let loads = self
            .loads
            .work_over(vol, body, |p| (v0[p] + v1[p]) * half_dt, own);
        [work, loads]
    }

    /// Books the step just taken (state swapped: `next` holds `tⁿ`).
    /// Every sum of the account is the exact sum of the rank's terms
    /// reduced over the ranks, in one message; but for a step whose
    /// account is not read ([`Solver::read_energy_after_steps`]) the
    /// kinetic and elastic energies are the estimate of
    /// [`crate::energy::kinetic_elastic_estimate`] (its parts reduced
    /// exactly) with its error bound in `estimate_error`, and
    /// [`Solver::energy`] sums them exactly if asked.
    fn account(&mut self, c: &Coefficients<T>, load_work: [ExactSum; 2], own: &Runs) {
        let ws = &self.workspace;
        let vol = &self.particles.real.volumes;
        let one = |x: f64| {
            let mut s = ExactSum::new();
            s.add(x);
            s
        };
        let (kinetic, elastic, magnitude) = if self.energy_read {
            let (k, e) = kinetic_elastic_over(&self.material, vol, &self.state, own);
            (k, e, ExactSum::new())
        } else {
            let [k, e, m] = kinetic_elastic_estimate(&self.material, vol, &self.state, own);
            (one(k), one(e), one(m))
        };
        // under the midpoint update the account books every face's and
        // load's work on the displacement increments, Σ m (σ̄·n)·Δu with σ̄
        // the mean of the two levels (damped to rest this work is F δ,
        // tested on the cantilever)
        let (faces, rate) = (&self.particles.faces, &ws.displacement_rate);
        let (sa, sb) = (&self.next.stress, &self.state.stress);
        let tf = &self.plan.traction_faces;
        let (face_work, body_work) = if c.midpoint {
            (
                face_flux_over(faces, tf, sa, sb, rate, true, own),
                self.loads.work_over(vol, &ws.body, |p| rate[p] * c.dt, own),
            )
        } else {
            (ExactSum::new(), ExactSum::new())
        };
        let power = self.face_power(&self.state, own);
        let [tractions, loads] = load_work;
        let sums = [
            kinetic,
            elastic,
            total_over(&ws.dissipation, own),
            total_over(&ws.damped, own),
            power,
            tractions,
            loads,
            face_work,
            body_work,
            magnitude,
        ];
        let r = self.reduce(&sums);
        if self.energy_read {
            self.exact_energies = std::sync::OnceLock::from((r[0], r[1]));
        }
        // γ_{n−1} < 2 n ε for n ε < ½ (0 for exact sums); the reduction
        // over the ranks is exact
        let n = vol.len() as f64;
        self.estimate_error = 2.0 * n * f64::EPSILON * r[9];
        let step = StepEnergy {
            kinetic: r[0],
            elastic: r[1],
            dissipated: if self.material.viscoplastic.is_some() {
                r[2]
            } else {
                0.0
            },
            damped: if c.decay < T::one() { r[3] } else { 0.0 },
            power: r[4],
            load_work: r[5] + r[6],
            displacement_work: c.midpoint.then(|| r[7] * c.dt.to_f64() + r[8]),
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

    /// The stability check of the state just reached. Its verdict rests
    /// on the reduced energy, the same on every rank; the diagnosis of a
    /// failure reads the whole body's state, gathered first.
    ///
    /// The step booked an estimate of the kinetic + elastic energy; where
    /// the estimate, widened by its error bound, reaches the limit (or is
    /// not finite) the exact sums decide, so the verdict is the exact
    /// sums' on any thread and rank count. Every rank holds the same
    /// reduced estimate and so takes the same branch.
    fn check(&mut self) -> Result<(), Instability> {
        let a = self.ledger.account;
        let (estimate, supplied) = (a.kinetic + a.elastic, self.ledger.supplied());
        let limit = self.settings.energy_growth_limit.to_f64();
        let near = !(estimate + self.estimate_error).is_finite()
            || (supplied > 0.0 && estimate + self.estimate_error > limit * supplied);
        let energy = if near {
            // the exact sums only: the control's stored energy is not
            // part of the check
            let (k, e) = self.exact_kinetic_elastic();
            k + e
        } else {
            estimate
        };
        let fails = !energy.is_finite() || (supplied > 0.0 && energy > limit * supplied);
        if fails {
            self.gather();
        }
        match scheme::check(&self.state, energy, supplied, limit, &self.diagnostics()) {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }
}

impl Domain {
    /// Receives the virtual halo's n+½ values (velocity, stress, and the
    /// interpolated sources when the step has them) from their owners.
    fn exchange_half<T: Real, const D: usize>(&mut self, half: &mut crate::scheme::Half<T, D>) {
        let width = half_width(half);
        self.swap_halo(false, half, width, pack_half, unpack_half);
    }

    /// Receives the real halo's state (velocity, stress, `ε̄vp`,
    /// displacement) from its owners.
    fn exchange_state<T: Real, const D: usize>(&mut self, state: &mut State<T, D>) {
        let width = state_width(state);
        self.swap_halo(true, state, width, pack_state, unpack_state);
    }

    /// Sends each rank the values of `data` it reads (the plan's send
    /// lists of the real set, or of the virtual set, packed by `pack`) and
    /// unpacks what this rank reads (its receive lists, `width` values per
    /// particle) into `data`, through the message buffers.
    fn swap_halo<X>(
        &mut self,
        real: bool,
        data: &mut X,
        width: usize,
        pack: fn(&X, &[u32], &mut Vec<f64>),
        unpack: fn(&mut X, &[u32], &[f64]),
    ) {
        let p = &self.plan;
        let lists: (&[Vec<u32>], &[Vec<u32>]) = if real {
            (&p.real_send, &p.real_recv)
        } else {
            (&p.virt_send, &p.virt_recv)
        };
        swap_lists(
            self.exchange.as_ref(),
            (&mut self.send, &mut self.recv),
            lists,
            data,
            width,
            pack,
            unpack,
        );
    }
}

/// Sends each rank `s` the values of `data` at `to[s]` (packed by `pack`)
/// and unpacks those this rank receives at `from[s]` (`width` values per
/// particle) into `data`, through the message buffers `(send, recv)`.
fn swap_lists<X>(
    exchange: &dyn Exchange,
    (send, recv): (&mut [Vec<f64>], &mut [Vec<f64>]),
    (to, from): (&[Vec<u32>], &[Vec<u32>]),
    data: &mut X,
    width: usize,
    pack: fn(&X, &[u32], &mut Vec<f64>),
    unpack: fn(&mut X, &[u32], &[f64]),
) {
    for (s, list) in to.iter().enumerate() {
        pack(data, list, &mut send[s]);
    }
    for (s, list) in from.iter().enumerate() {
        recv[s].resize(list.len() * width, 0.0);
    }
    exchange.swap(send, recv);
    for (s, list) in from.iter().enumerate() {
        unpack(data, list, &recv[s]);
    }
}

/// Values per real particle in a halo message or a gather: velocity,
/// stored stress components, `ε̄vp` if carried, displacement.
fn state_width<T: Real, const D: usize>(state: &State<T, D>) -> usize {
    2 * D + state.stress.stride() + usize::from(!state.eq_vp_strain.is_empty())
}

/// Values per virtual particle in a halo message.
fn half_width<T: Real, const D: usize>(half: &crate::scheme::Half<T, D>) -> usize {
    let stride = half.stress.stride();
    D + stride
        + if half.source.is_empty() { 0 } else { stride }
        + usize::from(!half.eq_rate.is_empty())
}

/// The state of the particles `list`, particle by particle (velocity,
/// stored stress components, `ε̄vp` if carried, displacement), as `f64`
/// (exact for `f32` and `f64`).
fn pack_state<T: Real, const D: usize>(st: &State<T, D>, list: &[u32], out: &mut Vec<f64>) {
    out.clear();
    let stride = st.stress.stride();
    let sig = st.stress.as_slice();
    for &j in list {
        let j = j as usize;
        out.extend(st.velocity[j].iter().map(|x| x.to_f64()));
        out.extend(sig[j * stride..(j + 1) * stride].iter().map(|x| x.to_f64()));
        if let Some(e) = st.eq_vp_strain.get(j) {
            out.push(e.to_f64());
        }
        out.extend(st.displacement[j].iter().map(|x| x.to_f64()));
    }
}

/// The inverse of [`pack_state`].
fn unpack_state<T: Real, const D: usize>(st: &mut State<T, D>, list: &[u32], buf: &[f64]) {
    let stride = st.stress.stride();
    let vp = !st.eq_vp_strain.is_empty();
    let mut it = buf.iter().map(|&x| T::of(x));
    let mut next = || it.next().unwrap_or_else(T::zero);
    for &j in list {
        let j = j as usize;
        for d in 0..D {
            st.velocity[j][d] = next();
        }
        let sig = st.stress.as_mut_slice();
        for c in 0..stride {
            sig[j * stride + c] = next();
        }
        if vp {
            st.eq_vp_strain[j] = next();
        }
        for d in 0..D {
            st.displacement[j][d] = next();
        }
    }
}

/// The n+½ values of the virtual particles `list` (velocity, stress, and
/// the sources if the step interpolates them), as `f64`.
fn pack_half<T: Real, const D: usize>(
    h: &crate::scheme::Half<T, D>,
    list: &[u32],
    out: &mut Vec<f64>,
) {
    out.clear();
    let stride = h.stress.stride();
    let (sig, src) = (h.stress.as_slice(), h.source.as_slice());
    for &j in list {
        let j = j as usize;
        out.extend(h.velocity[j].iter().map(|x| x.to_f64()));
        out.extend(sig[j * stride..(j + 1) * stride].iter().map(|x| x.to_f64()));
        if !src.is_empty() {
            out.extend(src[j * stride..(j + 1) * stride].iter().map(|x| x.to_f64()));
        }
        if let Some(r) = h.eq_rate.get(j) {
            out.push(r.to_f64());
        }
    }
}

/// The inverse of [`pack_half`].
fn unpack_half<T: Real, const D: usize>(
    h: &mut crate::scheme::Half<T, D>,
    list: &[u32],
    buf: &[f64],
) {
    let stride = h.stress.stride();
    let (with_src, with_rate) = (!h.source.is_empty(), !h.eq_rate.is_empty());
    let mut it = buf.iter().map(|&x| T::of(x));
    let mut next = || it.next().unwrap_or_else(T::zero);
    for &j in list {
        let j = j as usize;
        for d in 0..D {
            h.velocity[j][d] = next();
        }
        let sig = h.stress.as_mut_slice();
        for c in 0..stride {
            sig[j * stride + c] = next();
        }
        if with_src {
            let src = h.source.as_mut_slice();
            for c in 0..stride {
                src[j * stride + c] = next();
            }
        }
        if with_rate {
            h.eq_rate[j] = next();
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

#[cfg(test)]
mod tests {
    use crate::energy::kinetic_elastic;
    use crate::*;
    use tsph_kernels::nalgebra::SVector;
    use tsph_materials::Material;

    /// A 20-particle elastic bar driven at 1 m/s at x = 0, after 30 steps.
    fn driven_bar() -> Solver<f64, 1> {
        let drive = Condition::Velocity {
            component: 0,
            function: TimeFunction::Constant(1.0),
        };
        let setup = Setup {
            particles: Particles::lattice(SVector::from([0.0]), SVector::from([1.0]), [20])
                .expect("lattice"),
            material: Material {
                density: 2000.0,
                elastic: tsph_materials::IsotropicElastic::new(8e7, 0.0).expect("elastic"),
                viscoplastic: None,
            },
            stress_state: tsph_materials::StressState::UniaxialStress,
            boundaries: vec![BoundaryGroup {
                name: "x_min".into(),
                selection: Selection::Side("x_min".into()),
                conditions: vec![drive],
            }],
            loads: vec![],
            settings: Settings::default(),
        };
        let mut s = Solver::new(setup).expect("solver");
        s.read_energy_after_steps(false);
        (0..30).for_each(|_| s.step().expect("stable"));
        s
    }

    /// The step books an estimate of the kinetic and elastic energy within
    /// its bound of the exact sums, which the account gives; the stability
    /// check decides on the exact sums where the estimate, widened by its
    /// bound, reaches the limit: a threshold between the estimate and the
    /// exact energy fails the step as the exact sums say (the estimate alone
    /// would pass it), and one above both passes it.
    #[test]
    fn the_stability_check_decides_on_the_exact_energy_near_its_limit() {
        let mut s = driven_bar();
        let exact = s.energy();
        let (k, e) = kinetic_elastic(&s.material, &s.particles.real.volumes, &s.state);
        assert_eq!((exact.kinetic, exact.elastic), (k, e));
        let booked = s.ledger.account;
        let gap = (booked.kinetic + booked.elastic - (k + e)).abs();
        assert!(gap <= s.estimate_error, "{gap} beyond {}", s.estimate_error);
        assert!(s.estimate_error > 0.0 && s.estimate_error < 1e-12 * (k + e));
        let supplied = s.ledger.supplied();
        assert!(supplied > 0.0);
        // an estimate just below a limit the exact energy is above
        let exact_energy = k + e;
        let limit = exact_energy * (1.0 - 1e-15) / supplied;
        s.settings.energy_growth_limit = limit;
        s.ledger.account.kinetic = limit * supplied * (1.0 - 1e-15) - booked.elastic;
        s.estimate_error = 1e-12 * exact_energy;
        let failed = s.check().expect_err("above the limit by the exact sums");
        assert!(
            matches!(failed.kind, InstabilityKind::EnergyGrowth { energy, .. } if energy == exact_energy),
            "{failed}"
        );
        // far below the limit the estimate decides, and passes
        s.settings.energy_growth_limit = 2.0 * exact_energy / supplied;
        s.estimate_error = 0.0;
        assert!(s.check().is_ok());
        // a step whose account is read books the exact sums
        s.read_energy_after_steps(true);
        s.step().expect("stable");
        let (k, e) = kinetic_elastic(&s.material, &s.particles.real.volumes, &s.state);
        let booked = s.ledger.account;
        assert_eq!(
            (booked.kinetic, booked.elastic, s.estimate_error),
            (k, e, 0.0)
        );
    }
}
