//! The step's copies of its hot stages (`tsph_core::isa`: portable, AVX2
//! with FMA, and AVX-512 with the two steps' 512-bit runs and the
//! hourglass sweep's runs of 8 to 32 rows) give the same bits on the shipped
//! scenes: 1D viscoplastic, the shear band (viscoplastic under the local
//! return, the hourglass control: plane strain, so the 512-bit runs), the
//! same band at 61 x 121 (long enough rows for the sweep's runs of 16 and
//! 32), the same band elastic (the elastic 512-bit runs), the cantilever (tractions, the hourglass control) and
//! the 3D column in single precision, each run with one copy and then the
//! others, compared through their checkpoints' JSON (which writes every
//! bit, the sign of a zero included).

use serde::Serialize;
use tsph_core::Solver;
use tsph_core::isa::{self, Isa};
use tsph_core::tsph_kernels::Real;
use tsph_io::{build, load};
use tsph_validation::scene;

/// `steps` steps of `name` with the stages on `isa`: the checkpoint as
/// JSON and the energy account (debug form).
fn run<T: Real + Serialize, const D: usize>(
    name: &str,
    set: &[String],
    steps: usize,
    on: Isa,
) -> String {
    isa::choose(on).expect("the CPU runs this copy");
    assert_eq!(isa::isa(), on, "the choice holds");
    let path = scene(name);
    let sc = load(&path, set).expect("scene");
    let mut s = Solver::new(build::<T, D>(&sc, &path).expect("build").setup).expect("solver");
    for _ in 0..steps {
        s.step().expect("stable");
    }
    assert!(
        s.state().velocity.iter().any(|v| v.norm() > T::zero()),
        "{name}: nothing moved"
    );
    let energy = s.energy();
    format!(
        "{}\n{:?}",
        serde_json::to_string(&s.checkpoint()).expect("serialises"),
        energy
    )
}

fn same_bits<T: Real + Serialize, const D: usize>(name: &str, steps: usize) {
    same_bits_with::<T, D>(name, &[], steps);
}

/// [`same_bits`] of `name` with the overrides `set`: every copy this CPU
/// runs against the portable one.
fn same_bits_with<T: Real + Serialize, const D: usize>(name: &str, set: &[String], steps: usize) {
    let portable = run::<T, D>(name, set, steps, Isa::Portable);
    for on in [Isa::Avx2, Isa::Avx512] {
        if isa::choose(on).is_err() {
            eprintln!(
                "{name}: this CPU does not run {}: not compared here",
                on.name()
            );
            continue;
        }
        let wide = run::<T, D>(name, set, steps, on);
        assert!(
            wide == portable,
            "{name}: the {} and portable stages differ",
            on.name()
        );
    }
}

#[test]
fn the_avx2_and_portable_stages_give_the_same_bits_on_the_bar() {
    same_bits::<f64, 1>("bar-1d.json", 200);
}

#[test]
fn the_avx2_and_portable_stages_give_the_same_bits_on_the_shear_band() {
    same_bits::<f64, 2>("shear-band.json", 60);
}

#[test]
fn the_avx2_and_portable_stages_give_the_same_bits_on_a_finer_shear_band() {
    // 61 x 121: lattice rows long enough for the hourglass sweep's runs
    // of 16 and 32 rows in its AVX-512F copy (the shipped 21 x 41 has
    // interiors of fewer than 16)
    same_bits_with::<f64, 2>(
        "shear-band.json",
        &["geometry.lattice.real_counts=[61,121]".to_string()],
        20,
    );
}

#[test]
fn the_avx2_and_portable_stages_give_the_same_bits_on_an_elastic_shear_band() {
    // plane strain, elastic: the first step's elastic 512-bit runs
    same_bits_with::<f64, 2>(
        "shear-band.json",
        &["material.viscoplastic=null".to_string()],
        60,
    );
}

#[test]
fn the_avx2_and_portable_stages_give_the_same_bits_on_the_cantilever() {
    same_bits::<f64, 2>("cantilever.json", 60);
}

#[test]
fn the_avx2_and_portable_stages_give_the_same_bits_on_the_3d_column_in_f32() {
    same_bits::<f32, 3>("confined-column-3d.json", 30);
}
