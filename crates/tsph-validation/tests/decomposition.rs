//! A distributed run gives the same bits as one rank: every shipped scene
//! (1D, 2D, 3D; viscoplastic sources, tractions, moving planes, mass
//! damping, the hourglass control, mirrors with linear continuation) split
//! into 2, 3 and 4 ranks, the ranks threads of this process exchanging
//! their halos through [`Threads`]. Each rank's foreign particles are NaN
//! outside its halo, so a halo that missed a source would make the state
//! non-finite instead of silently stale; the states, the energy accounts
//! and the step counts are compared bit for bit after the gather.

use tsph_core::decomposition::{Exchange, Threads};
use tsph_core::{EnergyAccount, Solver, State};
use tsph_io::{build, load};
use tsph_validation::scene;

fn solver<const D: usize>(name: &str) -> Solver<f64, D> {
    let path = scene(name);
    let sc = load(&path, &[]).expect("scene");
    Solver::new(build::<f64, D>(&sc, &path).expect("build").setup).expect("solver")
}

type Outcome<const D: usize> = (State<f64, D>, EnergyAccount, u64, f64);

fn serial<const D: usize>(name: &str, steps: usize) -> Outcome<D> {
    let mut s = solver::<D>(name);
    for _ in 0..steps {
        s.step().expect("stable");
    }
    let e = s.energy();
    (s.state().clone(), e, s.steps(), s.motion_energy())
}

/// Every rank's outcome after `steps`, from `ranks` threads.
fn distributed<const D: usize>(name: &str, steps: usize, ranks: usize) -> Vec<Outcome<D>> {
    let handles = Threads::new(ranks);
    std::thread::scope(|scope| {
        let runs: Vec<_> = handles
            .into_iter()
            .map(|h| {
                scope.spawn(move || {
                    let mut s = solver::<D>(name);
                    let rank = h.rank();
                    s.distribute(Box::new(h));
                    let plan = s.domain_plan().expect("distributed");
                    assert_eq!(plan.rank, rank);
                    for _ in 0..steps {
                        s.step().expect("stable");
                    }
                    // collectives, in the same order on every rank
                    let e = s.energy();
                    let m = s.motion_energy();
                    s.gather();
                    (s.state().clone(), e, s.steps(), m)
                })
            })
            .collect();
        runs.into_iter().map(|r| r.join().expect("rank")).collect()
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

#[test]
fn the_three_dimensional_column_is_the_same_on_two_three_and_four_ranks() {
    same_bits::<3>("confined-column-3d.json", 30);
}

/// Each rank's (neighbours, real halo, virtual halo) for the shear band at
/// `rows` lattice rows on 4 ranks.
fn halos(rows: usize) -> Vec<(usize, usize, usize)> {
    let path = scene("shear-band.json");
    let set = format!("geometry.lattice.real_counts=[21,{rows}]");
    let sc = load(&path, &[set]).expect("scene");
    let handles = Threads::new(4);
    std::thread::scope(|scope| {
        let runs: Vec<_> = handles
            .into_iter()
            .map(|h| {
                let sc = &sc;
                let path = &path;
                scope.spawn(move || {
                    let setup = build::<f64, 2>(sc, path).expect("build").setup;
                    let mut s = Solver::new(setup).expect("solver");
                    s.distribute(Box::new(h));
                    let plan = s.domain_plan().expect("distributed");
                    let (real, virt) = plan.halo_counts();
                    (plan.neighbours(), real, virt)
                })
            })
            .collect();
        runs.into_iter().map(|r| r.join().expect("rank")).collect()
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
