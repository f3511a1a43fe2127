//! The spectral radius of one homogeneous elastic step of any 2D scene
//! (prescribed velocities set to zero, plasticity and loads dropped), with
//! `--set` overrides: a growing-mode check for your own boundary set.
//!
//! `cargo run --release -p tsph-io --example scene_spectral_radius -- SCENE.json [PATH=VALUE ...]`

use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let path = PathBuf::from(args.next().ok_or("usage: SCENE.json [PATH=VALUE ...]")?);
    let overrides: Vec<String> = args.collect();
    let scene = tsph_io::load(&path, &overrides)?;
    let mut built = tsph_io::build::<f64, 2>(&scene, &path)?;
    built.setup.loads.clear();
    let rho = tsph_core::stability::spectral_radius(built.setup)?;
    println!("{}: spectral radius {rho:.10}", path.display());
    Ok(())
}
