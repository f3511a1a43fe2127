//! `geometry.lattice.jitter`: seeded irregular particles. The faces' real
//! particles stay, every other particle moves by at most `amplitude Δx_d`
//! per axis, the same seed gives the same set, and an amplitude out of
//! range is refused with its field.

use std::path::{Path, PathBuf};

fn scene(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../scenes")
        .join(name)
}

fn particles(sets: &[&str]) -> tsph_core::Particles<f64, 2> {
    let path = scene("shear-band.json");
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    let sc = tsph_io::load(&path, &sets).expect("scene");
    tsph_io::build::<f64, 2>(&sc, &path)
        .expect("builds")
        .setup
        .particles
}

#[test]
fn a_jittered_lattice_keeps_its_faces_and_moves_the_rest_within_the_amplitude() {
    let regular = particles(&[]);
    let a = 0.25;
    let jittered = particles(&[r#"geometry.lattice.jitter={"amplitude": 0.25, "seed": 7}"#]);
    let again = particles(&[r#"geometry.lattice.jitter={"amplitude": 0.25, "seed": 7}"#]);
    let other = particles(&[r#"geometry.lattice.jitter={"amplitude": 0.25, "seed": 8}"#]);
    assert_eq!(jittered, again, "the same seed gives the same particles");
    assert_ne!(jittered.real.positions, other.real.positions);
    let mut on_face = vec![false; regular.real.len()];
    for f in &regular.faces {
        for &i in &f.particles {
            on_face[i] = true;
        }
    }
    let (mut moved, mut largest) = (0, 0.0f64);
    for (set, (r, j)) in [
        (&regular.real, &jittered.real),
        (&regular.virt, &jittered.virt),
    ]
    .into_iter()
    .enumerate()
    {
        assert_eq!(r.volumes, j.volumes, "volumes stay the lattice's");
        for (i, (x, y)) in r.positions.iter().zip(&j.positions).enumerate() {
            for d in 0..2 {
                let off = (y[d] - x[d]) / regular.spacings[d];
                assert!(off.abs() <= a + 1e-12, "set {set}, particle {i}: {off}");
                largest = largest.max(off.abs());
            }
            if set == 0 && on_face[i] {
                assert_eq!(x, y, "face particle {i} stays");
            } else if x != y {
                moved += 1;
            }
        }
    }
    let off_faces = on_face.iter().filter(|f| !**f).count() + regular.virt.len();
    assert_eq!(moved, off_faces, "every particle off the faces moves");
    assert!(largest > 0.9 * a, "the offsets fill the range: {largest}");
    assert_eq!(jittered.spacing, regular.spacing, "Δx stays the lattice's");

    let path = scene("shear-band.json");
    let bad = tsph_io::load(
        &path,
        &[r#"geometry.lattice.jitter={"amplitude": 0.5}"#.to_string()],
    )
    .expect("parses");
    let e = tsph_io::build::<f64, 2>(&bad, &path).expect_err("refused");
    let msg = e.to_string();
    assert!(
        msg.contains("geometry.lattice.jitter.amplitude") && msg.contains("[0, 0.3]"),
        "{msg}"
    );
}
