//! A scene from a JSON string, checked, stepped, and its state written as a
//! VTK `.vtu` you can open in ParaView.
//!
//! `cargo run -p tsph-io --example scene_to_vtk -- OUT.vtu`

use std::path::Path;
use tsph_core::Solver;
use tsph_io::output::{FrameCells, frame_model, vtu_bytes, write_atomic};

const SCENE: &str = r#"{
  "name": "block",
  "dimension": 2,
  "geometry": { "lattice": { "min": [0, 0], "max": [1, 0.5], "real_counts": [41, 21] } },
  "material": { "density": 2000, "elastic": { "youngs_modulus": 8e7, "poisson_ratio": 0.25 } },
  "discretisation": { "smoothing_ratio": 1.2, "courant": 0.5 },
  "time": { "end": 0.002 },
  "boundaries": [
    { "name": "left", "select": { "side": "x_min" }, "conditions": [ { "velocity": { "component": "x", "value": { "constant": 1.0 } } } ] },
    { "name": "top", "select": { "side": "y_max" }, "conditions": [ { "traction_free": {} } ] },
    { "name": "bottom", "select": { "side": "y_min" }, "conditions": [ { "symmetry": {} } ] }
  ]
}"#;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "block.vtu".into());
    let scene = tsph_io::parse(SCENE, Path::new("<inline>"), &[])?;
    let built = tsph_io::build::<f64, 2>(&scene, Path::new("<inline>"))?;
    let mut solver = Solver::new(built.setup)?;
    for _ in 0..solver.steps_to(built.end_time) {
        solver.step()?;
    }
    write_atomic(
        Path::new(&out),
        &vtu_bytes(frame_model(&solver, &scene.name, FrameCells::of(&scene)))?,
    )?;
    println!(
        "t = {:.4e} s, energy {:?}; wrote {out}",
        solver.time(),
        solver.energy()
    );
    Ok(())
}
