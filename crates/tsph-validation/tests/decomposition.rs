//! A distributed run gives the same bits as one rank: every shipped scene
//! (1D, 2D, 3D; viscoplastic sources, tractions, moving planes, mass
//! damping, the hourglass control, mirrors with linear continuation) split
//! into 2, 3 and 4 ranks, the ranks threads of this process exchanging
//! their halos through [`Threads`]. Each rank's foreign particles are NaN
//! outside its halo, so a halo that missed a source would make the state
//! non-finite instead of silently stale; the states, the energy accounts
//! and the step counts are compared bit for bit after the gather.

use tsph_core::decomposition::{Decomposition, Exchange, Threads};
use tsph_core::{EnergyAccount, Solver, State};
use tsph_io::{build, load};
use tsph_validation::scene;

fn setup<const D: usize>(name: &str) -> tsph_core::Setup<f64, D> {
    setup_with::<D>(name, &[])
}

/// The setup of scene `name` with the overrides `set`.
fn setup_with<const D: usize>(name: &str, set: &[&str]) -> tsph_core::Setup<f64, D> {
    let path = scene(name);
    let set: Vec<String> = set.iter().map(|s| s.to_string()).collect();
    let sc = load(&path, &set).expect("scene");
    build::<f64, D>(&sc, &path).expect("build").setup
}

fn solver<const D: usize>(name: &str) -> Solver<f64, D> {
    Solver::new(setup::<D>(name)).expect("solver")
}

/// The state, the energy account, the steps, the motion energy, and the
/// pairs the solver stores (both operators and the hourglass control).
type Outcome<const D: usize> = (State<f64, D>, EnergyAccount, u64, f64, usize);

/// The pairs `s` stores over its operators and its hourglass control.
fn stored_pairs<const D: usize>(s: &Solver<f64, D>) -> usize {
    s.real_to_virtual().n_pairs()
        + s.virtual_to_real().n_pairs()
        + s.hourglass().map_or(0, |h| h.n_pairs())
}

fn serial<const D: usize>(name: &str, steps: usize) -> Outcome<D> {
    serial_with::<D>(name, &[], steps)
}

/// [`serial`] with the overrides `set`.
fn serial_with<const D: usize>(name: &str, set: &[&str], steps: usize) -> Outcome<D> {
    let mut s = Solver::new(setup_with::<D>(name, set)).expect("solver");
    for _ in 0..steps {
        s.step().expect("stable");
    }
    let e = s.energy();
    let pairs = stored_pairs(&s);
    (s.state().clone(), e, s.steps(), s.motion_energy(), pairs)
}

/// Every rank's outcome after `steps`, from `ranks` threads.
fn distributed<const D: usize>(name: &str, steps: usize, ranks: usize) -> Vec<Outcome<D>> {
    distributed_as::<D>(name, steps, ranks, Decomposition::Slabs)
}

/// [`distributed`] with the blocks of `how`, each rank's solver built for
/// its block ([`Solver::new_rank`], what a distributed run builds).
fn distributed_as<const D: usize>(
    name: &str,
    steps: usize,
    ranks: usize,
    how: Decomposition,
) -> Vec<Outcome<D>> {
    distributed_with::<D>(name, &[], steps, ranks, how)
}

/// [`distributed_as`] with the overrides `set`.
fn distributed_with<const D: usize>(
    name: &str,
    set: &[&str],
    steps: usize,
    ranks: usize,
    how: Decomposition,
) -> Vec<Outcome<D>> {
    Threads::run(ranks, |h| {
        let rank = h.rank();
        let mut s = Solver::new_rank(setup_with::<D>(name, set), Box::new(h), how).expect("solver");
        let plan = s.domain_plan().expect("distributed");
        assert_eq!(plan.rank, rank);
        if let Some(h) = s.hourglass() {
            // the control keeps the window of its fit and the partners
            // that fit reads, within what the rank holds: its block and
            // its halo
            let held = plan.real_blocks[rank]
                .iter()
                .chain(plan.real_recv.iter().flatten().map(|&i| i as usize));
            let (lo, hi) = held.fold((usize::MAX, 0), |(lo, hi), i| (lo.min(i), hi.max(i + 1)));
            let w = h.window();
            assert!(
                lo <= w.start && w.end <= hi,
                "{name}, rank {rank} of {ranks}: window {w:?}, held {lo}..{hi}"
            );
        }
        for _ in 0..steps {
            s.step().expect("stable");
        }
        // collectives, in the same order on every rank
        let e = s.energy();
        let m = s.motion_energy();
        s.gather();
        let pairs = stored_pairs(&s);
        (s.state().clone(), e, s.steps(), m, pairs)
    })
}

fn same_bits<const D: usize>(name: &str, steps: usize) {
    let one = serial::<D>(name, steps);
    assert!(
        one.0.velocity.iter().any(|v| v.norm() > 0.0),
        "{name}: nothing moved"
    );
    for ranks in [2, 3, 4] {
        for (rank, r) in distributed::<D>(name, steps, ranks).iter().enumerate() {
            let at = format!("{name}, rank {rank} of {ranks}");
            assert!(r.0 == one.0, "{at}: the states differ");
            assert_eq!(r.1, one.1, "{at}: the energy accounts differ");
            assert_eq!(r.2, one.2, "{at}");
            assert_eq!(r.3.to_bits(), one.3.to_bits(), "{at}: motion energy");
            // a rank stores the rows of its block, its halo's share aside
            let share = r.4 as f64 / one.4 as f64;
            eprintln!("{at}: {share:.3} of the pairs");
            assert!(share < 1.0 / ranks as f64 + 0.2, "{at}: {share}");
        }
    }
}

#[test]
fn the_bar_is_the_same_on_two_three_and_four_ranks() {
    same_bits::<1>("bar-1d.json", 200);
    same_bits::<1>("bar-1d-elastic.json", 200);
}

#[test]
fn the_two_dimensional_scenes_are_the_same_on_two_three_and_four_ranks() {
    same_bits::<2>("shear-band.json", 120);
    same_bits::<2>("cantilever.json", 150);
    same_bits::<2>("confined-column-2d.json", 100);
}

/// A rank's hourglass control stores its per-particle arrays (pattern,
/// first partner, scaled position, basis sum, coefficients, mid-step
/// displacement: 160 B per particle in 2D) over the window of its fit and
/// the partners it reads, not over the whole body: the shear band at
/// 41 × 81 in four slabs along its height (the lattice's slowest axis),
/// each rank built for its block. The window of a block of about 20 of the
/// 81 rows and its halo, six rows each side (two pairs of the control's
/// 3Δx reach), measured: 0.33 of the body at the ends, 0.40 inside. Bound:
/// 1/P + 0.2, the operators' pair share's bound above. Mutation: a window
/// of the whole body (the storage before) gives 1.0 and fails it.
#[test]
fn a_ranks_hourglass_control_keeps_only_its_window() {
    let set = ["geometry.lattice.real_counts=[41,81]"];
    let ranks = 4;
    let shares: Vec<f64> = Threads::run(ranks, |h| {
        let s = Solver::new_rank(
            setup_with::<2>("shear-band.json", &set),
            Box::new(h),
            Decomposition::Slabs,
        )
        .expect("solver");
        let n = s.particles().real.positions.len();
        s.hourglass().expect("the band's control").window().len() as f64 / n as f64
    });
    eprintln!("windows: {shares:?} of the body");
    for (rank, share) in shares.iter().enumerate() {
        assert!(*share < 1.0 / ranks as f64 + 0.2, "rank {rank}: {share}");
    }
}

/// A prescribed traction on a face the cuts cross: the cantilever loaded
/// on its top instead of its tip, in slabs along its length. A traction's
/// images are normalised by one sum over every target reading them
/// (`BoundaryPlan::normalise_tractions`); a rank built for its block
/// builds those targets' rows as well as its own, so every rank finds the
/// one-rank factor, and the bits. Mutation: building a rank's own rows
/// only gives partial sums and fails this test.
#[test]
fn a_traction_across_the_cuts_is_the_same_on_two_three_and_four_ranks() {
    let set = [
        r#"boundaries.1.conditions=[{"traction": {"component": "y", "value": {"constant": -4000.0}}}]"#,
        r#"boundaries.3.conditions=[{"traction_free": {}}]"#,
        "geometry.lattice.real_counts=[41,5]",
    ];
    let one = serial_with::<2>("cantilever.json", &set, 150);
    assert!(
        one.0.velocity.iter().any(|v| v.norm() > 0.0),
        "nothing moved"
    );
    for ranks in [2, 3, 4] {
        for (rank, r) in
            distributed_with::<2>("cantilever.json", &set, 150, ranks, Decomposition::Slabs)
                .iter()
                .enumerate()
        {
            let at = format!("top-loaded cantilever, rank {rank} of {ranks}");
            assert!(r.0 == one.0, "{at}: the states differ");
            assert_eq!(r.1, one.1, "{at}: the energy accounts differ");
        }
    }
}

#[test]
fn the_three_dimensional_column_is_the_same_on_two_three_and_four_ranks() {
    same_bits::<3>("confined-column-3d.json", 30);
}

/// [`Solver::fetch`] brings a rank the current state of particles far
/// outside its halo (every fifth real particle of the body, wherever it
/// is), bit for bit that of one rank, and leaves the rest of what the
/// rank does not own unknown (NaN outside its halo); particles of its
/// halo are current between steps and are not fetched.
#[test]
fn a_fetch_brings_the_current_state_of_any_particles() {
    let steps = 40;
    let one = &serial::<2>("shear-band.json", steps).0;
    Threads::run(3, |h| {
        let mut s = solver::<2>("shear-band.json");
        s.distribute(Box::new(h));
        let n = s.particles().real.len();
        let wanted: Vec<u32> = (0..n as u32).step_by(5).collect();
        let fetch = s.plan_fetch(&wanted);
        let plan = s.domain_plan().expect("distributed").clone();
        let halo: Vec<u32> = plan.real_recv.concat();
        assert!(
            fetch.recv.iter().flatten().all(|j| !halo.contains(j)),
            "a halo particle fetched"
        );
        assert!(fetch.received() > 0, "nothing to fetch");
        for _ in 0..steps {
            s.step().expect("stable");
        }
        s.fetch(&fetch);
        let own = s.own_real();
        let st = s.state();
        let mut stale = 0;
        for j in 0..n {
            let at = format!("rank {} particle {j}", plan.rank);
            let (a, b) = (st.velocity[j], one.velocity[j]);
            let current = own.contains(j)
                || wanted.binary_search(&(j as u32)).is_ok()
                || halo.contains(&(j as u32));
            if current {
                assert!(a == b, "{at}: velocity {a:?} against {b:?}");
                assert!(st.stress.get(j) == one.stress.get(j), "{at}: stress");
                assert!(
                    st.eq_vp_strain[j].to_bits() == one.eq_vp_strain[j].to_bits(),
                    "{at}: eq_vp_strain"
                );
                assert!(st.displacement[j] == one.displacement[j], "{at}");
            } else if a[0].is_nan() {
                stale += 1;
            }
        }
        // not a whole gather: what was not wanted stays unknown
        // (but where a constraint sets it on every rank)
        assert!(stale > n / 10, "rank {}: {stale} unknown", plan.rank);
    });
}

/// Recursive coordinate bisection gives the same bits as one rank: the
/// shear band (quadrants on 4 ranks: corners where three and four blocks
/// meet, the hourglass pairs across them) and the 3D column, on 3 and 4
/// ranks.
#[test]
fn bisected_blocks_give_the_same_bits_as_one_rank() {
    let one = serial::<2>("shear-band.json", 120);
    for ranks in [3, 4] {
        for (rank, r) in distributed_as::<2>("shear-band.json", 120, ranks, Decomposition::Rcb)
            .iter()
            .enumerate()
        {
            assert!(
                r.0 == one.0,
                "shear band, rcb, rank {rank} of {ranks}: states"
            );
            assert_eq!(r.1, one.1, "shear band, rcb, rank {rank} of {ranks}");
        }
    }
    let one = serial::<3>("confined-column-3d.json", 30);
    for (rank, r) in distributed_as::<3>("confined-column-3d.json", 30, 4, Decomposition::Rcb)
        .iter()
        .enumerate()
    {
        assert!(r.0 == one.0, "3D column, rcb, rank {rank} of 4: states");
        assert_eq!(r.1, one.1, "3D column, rcb, rank {rank} of 4");
    }
}

/// Each rank's (neighbours, real halo, virtual halo) for the shear band at
/// `rows` lattice rows on 4 ranks.
fn halos(rows: usize) -> Vec<(usize, usize, usize)> {
    let path = scene("shear-band.json");
    let set = format!("geometry.lattice.real_counts=[21,{rows}]");
    let sc = load(&path, &[set]).expect("scene");
    Threads::run(4, |h| {
        let setup = build::<f64, 2>(&sc, &path).expect("build").setup;
        let mut s = Solver::new(setup).expect("solver");
        s.distribute(Box::new(h));
        let plan = s.domain_plan().expect("distributed");
        let (real, virt) = plan.halo_counts();
        (plan.neighbours(), real, virt)
    })
}

#[test]
fn a_rank_exchanges_with_its_neighbours_only_and_its_halo_does_not_grow_with_its_slab() {
    // slabs across the long axis: an end rank talks to one, an interior
    // rank to two; the halo is a few rows beside each cut, the same for a
    // slab four times as tall
    let short = halos(41);
    let tall = halos(161);
    for (rank, (s, t)) in short.iter().zip(&tall).enumerate() {
        let expected = if rank == 0 || rank == 3 { 1 } else { 2 };
        assert_eq!(s.0, expected, "rank {rank}");
        assert!(s.1 > 0 && s.2 > 0, "rank {rank}");
        assert_eq!(s, t, "rank {rank}");
    }
}

#[test]
fn the_column_is_cut_along_its_length_so_a_halo_is_a_few_sections() {
    // 5 × 100 × 5 real particles, the lattice's slowest axis z: slabs along
    // y (the longest) cut sections of 25 real particles; contiguous index
    // blocks would cut across the 5 thin z layers, a halo of 875–1375
    let s = solver::<3>("confined-column-3d.json");
    assert_eq!(s.cut_axis(), 1);
    let plans = s.partition(4);
    let section = 5 * 5;
    for p in &plans {
        let (real, _) = p.halo_counts();
        assert_eq!(p.real().len(), 625, "rank {}", p.rank);
        // one run per z layer: the slab is 5 rows of the slower axis
        assert_eq!(p.real().runs().len(), 5, "rank {}", p.rank);
        let cuts = if p.rank == 0 || p.rank == 3 { 1 } else { 2 };
        assert_eq!(p.neighbours(), cuts, "rank {}", p.rank);
        assert!(
            real <= cuts * 2 * section,
            "rank {}: a real halo of {real}, more than two sections per cut",
            p.rank
        );
    }
}

/// The files of a run's output folder, by name (the summary aside: it
/// holds the wall time, throughput and rank count).
fn outputs(dir: &std::path::Path) -> std::collections::BTreeMap<String, Vec<u8>> {
    std::fs::read_dir(dir)
        .expect("output folder")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.file_name().is_some_and(|n| n != "summary.json"))
        .map(|p| {
            let name = p.file_name().expect("name").to_string_lossy().into_owned();
            (name, std::fs::read(&p).expect("output file"))
        })
        .collect()
}

/// A whole run of `name` (with `set` overrides) on `ranks` thread-ranks
/// into `out`, through the command line's path (`tsph_io::run_on_threads`,
/// each rank `tsph_io::run_scene`): rank 0 writes, the others only step
/// and exchange.
fn run_on(name: &str, set: &[&str], ranks: usize, out: &std::path::Path) {
    let path = scene(name);
    let set: Vec<String> = set.iter().map(|s| s.to_string()).collect();
    let sc = load(&path, &set).expect("scene");
    let opts = tsph_io::RunOptions {
        checkpoint_every: Some(tsph_io::resume::CheckpointEvery::Steps(7)),
        ..Default::default()
    };
    for result in tsph_io::run_on_threads(&sc, &path, out, &opts, ranks) {
        result.expect("rank run");
    }
}

#[test]
fn a_distributed_run_writes_the_same_files_as_one_rank() {
    // frames, probes.csv (interpolated and particle probes, read by a
    // gather of their particles only), energy.csv, checkpoints, .pvd and
    // manifest; the bar and the shear band (hourglass pairs, sources)
    for (name, set, ranks) in [
        ("bar-1d.json", vec!["time.end=0.004", "time.frames=4"], 3),
        (
            "shear-band.json",
            vec!["time.end=0.004", "time.frames=3"],
            4,
        ),
    ] {
        let (one, many) = (
            tempfile::tempdir().expect("tmp"),
            tempfile::tempdir().expect("tmp"),
        );
        run_on(name, &set, 1, one.path());
        run_on(name, &set, ranks, many.path());
        let (a, b) = (outputs(one.path()), outputs(many.path()));
        assert_eq!(
            a.keys().collect::<Vec<_>>(),
            b.keys().collect::<Vec<_>>(),
            "{name}: the files"
        );
        assert!(a.contains_key("probes.csv") && a.contains_key("checkpoint.json"));
        for (file, bytes) in &a {
            assert!(bytes == &b[file], "{name} on {ranks} ranks: {file} differs");
        }
    }
}

/// A setup that fails in a row of the operators fails every rank of a
/// distributed build with one rank's error: the shear band at a smoothing
/// length of a hundredth of its spacing, where no target finds a source.
/// One rank meets it at target 0; each rank built for its block meets it
/// first at its own first target, and then every rank builds the whole
/// operators and reports target 0. Mutation: returning a rank's own error
/// names other targets and fails this test.
#[test]
fn an_operator_that_fails_on_one_rank_fails_every_rank_alike() {
    let set = ["discretisation.smoothing_length=1e-6"];
    let one = Solver::new(setup_with::<2>("shear-band.json", &set))
        .expect_err("no neighbours")
        .to_string();
    let source = |e: &tsph_core::SetupError| {
        std::error::Error::source(e).map_or(String::new(), |s| s.to_string())
    };
    let whole = source(&Solver::new(setup_with::<2>("shear-band.json", &set)).unwrap_err());
    assert!(whole.contains("target particle 0 "), "{whole}");
    let errors: Vec<(String, String)> = Threads::run(3, |h| {
        let e = Solver::new_rank(
            setup_with::<2>("shear-band.json", &set),
            Box::new(h),
            Decomposition::Slabs,
        )
        .expect_err("no neighbours");
        (e.to_string(), source(&e))
    });
    for (rank, (e, s)) in errors.iter().enumerate() {
        assert_eq!((e, s), (&one, &whole), "rank {rank}");
    }
}
