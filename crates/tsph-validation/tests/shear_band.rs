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
