//! The shear-band configuration (paper §4.3): symmetry axis, free face,
//! fixed base, driven top. Elastic, it must stay bounded for 10× the
//! scene's end time.

use tsph_core::Solver;
use tsph_io::{build, load};
use tsph_validation::scene;

#[test]
fn elastic_shear_band_configuration_stays_bounded_for_ten_end_times() {
    let path = scene("shear-band.json");
    let sc = load(&path, &["material.viscoplastic=null".to_string()]).expect("scene");
    let end = 10.0 * sc.time.end;
    let built = build::<f64, 2>(&sc, &path).expect("build");
    let mut solver = Solver::new(built.setup).expect("solver");
    let drive_end = 0.008;
    let mut after: Option<f64> = None;
    let mut max_after = 0.0f64;
    for _ in 0..solver.steps_to(end) {
        solver.step().expect("stays stable");
        let e = solver.energy();
        let k = e.kinetic + e.elastic;
        if solver.time() > drive_end + 5e-4 {
            after.get_or_insert(k);
            max_after = max_after.max(k);
        }
    }
    let first = after.expect("ran past the drive");
    let e = solver.energy();
    eprintln!(
        "elastic shear band to {end} s: K+E {first:.2} J after the drive, max {max_after:.2} J, {:.2} J at the end; external work {:.2} J",
        e.kinetic + e.elastic,
        e.external_work
    );
    // no energy growth once the drive has stopped
    assert!(max_after <= first * (1.0 + 1e-9), "{max_after} > {first}");
    assert!(e.kinetic + e.elastic <= e.initial + e.external_work);
}

/// The whole 2D state (viscoplastic, mirrored sides, 7381 particles: more
/// than one reduction chunk) and the energy account are bit-identical for
/// 1, 2 and 3 threads.
#[test]
fn the_2d_viscoplastic_state_does_not_depend_on_the_number_of_threads() {
    let go = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("pool");
        pool.install(|| {
            let path = scene("shear-band.json");
            let sc = load(
                &path,
                &["geometry.lattice.real_counts=[61, 121]".to_string()],
            )
            .expect("scene");
            let built = build::<f64, 2>(&sc, &path).expect("build");
            let mut solver = Solver::new(built.setup).expect("solver");
            for _ in 0..150 {
                solver.step().expect("stable");
            }
            let e = solver.energy();
            (
                solver.state().clone(),
                [e.kinetic, e.elastic, e.dissipated, e.external_work],
            )
        })
    };
    let (a, ea) = go(1);
    assert!(a.eq_vp_strain.iter().any(|x| *x > 0.0) || a.velocity.iter().any(|v| v.norm() > 0.0));
    for t in [2, 3] {
        let (b, eb) = go(t);
        assert!(a == b, "state differs with {t} threads");
        assert_eq!(ea, eb, "energy differs with {t} threads");
    }
}
