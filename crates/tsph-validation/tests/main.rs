//! The validation suite, one integration-test binary: each file below is a
//! module (run one with a filter on its name, e.g.
//! `cargo nextest run -p tsph-validation -E 'test(/^bar::/)'`).

mod bar;
mod baselines;
mod cantilever;
mod characteristics;
mod checkpoint;
mod column;
mod decomposition;
mod figures;
mod isa;
mod shear_band;
mod snapshots_2d;
mod snapshots_bar;
mod static_load;
mod studies;
mod study;
