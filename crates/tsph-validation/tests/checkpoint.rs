//! A solver restored from a checkpoint continues bit-identically, on every
//! shipped scene (1D, 2D, 3D; viscoplastic sources, tractions, moving
//! planes, mass damping, the hourglass control), through a JSON round
//! trip of the checkpoint; and a checkpoint that does not fit is refused.

use tsph_core::{Checkpoint, RestoreError, Solver};
use tsph_io::{build, load};
use tsph_validation::scene;

fn solver<const D: usize>(name: &str) -> Solver<f64, D> {
    let path = scene(name);
    let sc = load(&path, &[]).expect("scene");
    Solver::new(build::<f64, D>(&sc, &path).expect("build").setup).expect("solver")
}

/// `before` steps, a checkpoint through JSON into a fresh solver, `after`
/// more steps on both: the same bits.
fn resumes<const D: usize>(name: &str, before: usize, after: usize) {
    let mut a = solver::<D>(name);
    for _ in 0..before {
        a.step().expect("stable");
    }
    let json = serde_json::to_string(&a.checkpoint()).expect("serialises");
    let back: Checkpoint<f64, D> = serde_json::from_str(&json).expect("parses");
    assert_eq!(back, a.checkpoint(), "{name}: the JSON round trip is exact");
    let mut b = solver::<D>(name);
    b.restore(back).expect("fits");
    for _ in 0..after {
        a.step().expect("stable");
        b.step().expect("stable");
    }
    assert_eq!(a.time(), b.time(), "{name}");
    assert_eq!(a.steps(), b.steps(), "{name}");
    assert!(a.state() == b.state(), "{name}: the states differ");
    assert_eq!(a.energy(), b.energy(), "{name}");
    assert!(
        a.state().velocity.iter().any(|v| v.norm() > 0.0),
        "{name}: nothing moved"
    );
}

#[test]
fn a_restored_solver_continues_bit_identically_on_every_shipped_scene() {
    resumes::<1>("bar-1d.json", 300, 200);
    resumes::<1>("bar-1d-elastic.json", 300, 200);
    resumes::<2>("cantilever.json", 400, 300);
    resumes::<2>("shear-band.json", 300, 200);
    resumes::<2>("confined-column-2d.json", 200, 100);
    resumes::<3>("confined-column-3d.json", 60, 40);
}

#[test]
fn a_checkpoint_that_does_not_fit_is_refused_and_leaves_the_solver_alone() {
    let mut a = solver::<1>("bar-1d.json");
    for _ in 0..10 {
        a.step().expect("stable");
    }
    let good = a.checkpoint();
    let mut b = solver::<1>("bar-1d.json");
    let fresh = b.checkpoint();

    let mut short = good.clone();
    let n = short.state.stress.len();
    short.state.stress.resize(n - 1);
    assert!(matches!(
        b.restore(short),
        Err(RestoreError::Particles {
            field: "stress",
            ..
        })
    ));
    let mut nan = good.clone();
    nan.state.velocity[3][0] = f64::NAN;
    assert_eq!(
        b.restore(nan),
        Err(RestoreError::NonFinite { field: "velocity" })
    );
    let mut late = good.clone();
    late.time *= 3.0;
    assert!(matches!(b.restore(late), Err(RestoreError::Time { .. })));
    assert_eq!(
        b.checkpoint(),
        fresh,
        "a refused checkpoint changes nothing"
    );

    // a checkpoint of another discretisation (a finer bar) does not fit
    let path = scene("bar-1d.json");
    let sc = load(&path, &["geometry.lattice.real_counts=[60]".to_string()]).expect("scene");
    let mut finer = Solver::<f64, 1>::new(build(&sc, &path).expect("build").setup).expect("solver");
    assert!(finer.restore(good).is_err());
}

/// The plane-stress cantilever stores three stress components per particle
/// (its σ_zz is zero) and plane strain four; a plane-stress solver refuses
/// a checkpoint whose σ_zz is not zero (a plane-strain run's).
#[test]
fn plane_stress_stores_three_stress_components_and_refuses_a_plane_strain_state() {
    let mut a = solver::<2>("cantilever.json");
    let n = a.state().len();
    assert_eq!(a.state().stress.as_slice().len(), 3 * n);
    assert_eq!(a.workspace().half.stress.stride(), 3);
    let strain = solver::<2>("shear-band.json");
    assert_eq!(strain.state().stress.stride(), 4);
    for _ in 0..20 {
        a.step().expect("stable");
    }
    let mut other = a.checkpoint();
    other.state.stress = tsph_core::StressArray::from_tensors(&other.state.stress.to_tensors())
        .expect("widest layout");
    other.state.stress.set_component(n / 2, 2, 1e3);
    let mut b = solver::<2>("cantilever.json");
    assert_eq!(
        b.restore(other),
        Err(RestoreError::NotCarried {
            particle: n / 2,
            component: "zz"
        })
    );
    assert_eq!(b.steps(), 0, "a refused checkpoint leaves the solver alone");
}

/// An elastic scene's state carries no ε̄vp and its checkpoint none; a
/// checkpoint with one zero per particle (as written before the elastic
/// state stopped carrying it) restores to the same continuation, and one
/// with a non-zero ε̄vp (a viscoplastic run's) is refused.
#[test]
fn an_elastic_state_carries_no_plastic_strain_and_restores_older_checkpoints() {
    let mut a = solver::<2>("confined-column-2d.json");
    assert!(a.state().eq_vp_strain.is_empty());
    assert!(a.workspace().real_source.is_empty() && a.workspace().dissipation.is_empty());
    for _ in 0..50 {
        a.step().expect("stable");
    }
    let mut older = a.checkpoint();
    assert!(older.state.eq_vp_strain.is_empty());
    let n = older.state.len();
    older.state.eq_vp_strain = vec![0.0; n];
    let mut plastic = older.clone();
    plastic.state.eq_vp_strain[n / 2] = 1e-3;
    let mut b = solver::<2>("confined-column-2d.json");
    assert_eq!(b.restore(plastic), Err(RestoreError::PlasticStrain));
    assert_eq!(b.steps(), 0, "a refused checkpoint leaves the solver alone");
    b.restore(older).expect("an older elastic checkpoint fits");
    for _ in 0..50 {
        a.step().expect("stable");
        b.step().expect("stable");
    }
    assert!(a.state() == b.state());
    assert_eq!(a.energy(), b.energy());
}
