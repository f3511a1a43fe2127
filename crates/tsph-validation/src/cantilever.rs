//! The cantilever convergence study (paper §4.2, Fig. 3): the scene
//! `scenes/cantilever.json` at several lattices, each run in memory to rest
//! (the scene's mass damping and `time.stop_at_rest`), the tip deflection
//! against Timoshenko's value.

use serde::Serialize;
use std::path::Path;
use tsph_core::{Probes, Solver};

/// Length, depth, Young's modulus, Poisson's ratio, tip load of the paper's
/// beam (`../shared/notes/validation-cases.md`, case 2).
const L: f64 = 1.0;
const B: f64 = 0.02;
const E: f64 = 8e9;
const NU: f64 = 0.0;
const F0: f64 = 800.0;

/// The Timoshenko tip deflection `−(F0 L³/(3EI) + F0 L/(κ G A))` (m,
/// downwards negative), `I = b³/12`, `κ = 5/6`, `G = E/(2(1+ν))`, `A = b`:
/// −0.050012 m.
pub fn timoshenko_deflection() -> f64 {
    let i = B.powi(3) / 12.0;
    let g = E / (2.0 * (1.0 + NU));
    -(F0 * L.powi(3) / (3.0 * E * i) + F0 * L / (5.0 / 6.0 * g * B))
}

/// One lattice of the study.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Level {
    /// Real particles along the beam.
    pub columns: usize,
    /// Real particles across the depth.
    pub rows: usize,
}

impl Level {
    /// The paper's lattice refined uniformly to `rows` rows: the cell keeps
    /// the paper's shape (0.05 m by 0.01 m at 3 × 21), so the columns are
    /// `10 (rows − 1) + 1` (3 → 21, 5 → 41, 9 → 81, 17 → 161).
    pub fn uniform(rows: usize) -> Self {
        Self {
            columns: 10 * rows.saturating_sub(1) + 1,
            rows,
        }
    }

    /// Parses `R` (uniform refinement, [`Level::uniform`]) or `RxC` (rows
    /// by columns, e.g. `9x21`). Rows ≥ 2 and columns ≥ 2.
    pub fn parse(s: &str) -> Result<Self, String> {
        let num = |t: &str| {
            t.trim()
                .parse::<usize>()
                .map_err(|e| format!("`{s}`: {e} (expected R or RxC, e.g. 9 or 9x21)"))
        };
        let lv = match s.split_once(['x', 'X', '×']) {
            Some((r, c)) => Self {
                rows: num(r)?,
                columns: num(c)?,
            },
            None => Self::uniform(num(s)?),
        };
        if lv.rows < 2 || lv.columns < 2 {
            return Err(format!("`{s}`: rows and columns must be at least 2"));
        }
        Ok(lv)
    }
}

/// One row of the study table.
#[derive(Clone, Debug, Serialize)]
pub struct StudyRow {
    /// Real particles (`rows × columns`).
    pub real_particles: usize,
    /// Virtual particles.
    pub virtual_particles: usize,
    /// Rows across the depth.
    pub rows: usize,
    /// Columns along the length.
    pub columns: usize,
    /// Vertical displacement of the probe `tip_deflection` at the end (m).
    pub tip_deflection: f64,
    /// `(δ − δ_T) / |δ_T|` against [`timoshenko_deflection`] (positive: too
    /// soft).
    pub relative_error: f64,
    /// `at_rest` when the rest criterion stopped the run, `end` when it ran
    /// to the end time without reaching it.
    pub status: String,
    /// Simulated time (s).
    pub time: f64,
    /// Wall time of the run (s), this machine.
    pub wall_time_s: f64,
}

/// Runs `scene` at each level (overriding `geometry.lattice.real_counts`,
/// and `time.end` when `end` is given, s) and returns the table.
/// `overrides` (`PATH=VALUE`, as `tsph run --set`) apply to every level
/// before the level's lattice, which they cannot change.
pub fn study(
    scene: &Path,
    levels: &[Level],
    end: Option<f64>,
    overrides: &[String],
) -> anyhow::Result<Vec<StudyRow>> {
    let reference = timoshenko_deflection();
    let mut rows = Vec::new();
    for lv in levels {
        let mut ov = overrides.to_vec();
        ov.push(format!(
            "geometry.lattice.real_counts=[{},{}]",
            lv.columns, lv.rows
        ));
        if let Some(e) = end {
            ov.push(format!("time.end={e}"));
        }
        let sc = tsph_io::load(scene, &ov)?;
        let built = tsph_io::build::<f64, 2>(&sc, scene)?;
        let (end, rest) = (built.end_time, built.stop_at_rest);
        let k = built
            .probes
            .iter()
            .position(|p| p.name == "tip_deflection")
            .ok_or_else(|| anyhow::anyhow!("the scene has no probe `tip_deflection`"))?;
        let nv = built.setup.particles.virt.len();
        let nr = built.setup.particles.real.len();
        let t = std::time::Instant::now();
        let mut solver = Solver::new(built.setup)?;
        let mut probes = Probes::new(built.probes, &solver)?;
        let mut status = "end";
        for _ in 0..solver.steps_to(end) {
            solver.step()?;
            let e = solver.energy();
            if rest.is_some_and(|(ratio, after)| {
                solver.time() >= after && solver.motion_energy() <= ratio * e.rest_scale()
            }) {
                status = "at_rest";
                break;
            }
        }
        let mut out = Vec::new();
        probes.sample(&solver, &mut out);
        let d = out[k];
        rows.push(StudyRow {
            real_particles: nr,
            virtual_particles: nv,
            rows: lv.rows,
            columns: lv.columns,
            tip_deflection: d,
            relative_error: (reference - d) / reference.abs(),
            status: status.into(),
            time: solver.time(),
            wall_time_s: t.elapsed().as_secs_f64(),
        });
    }
    Ok(rows)
}

/// Writes `cantilever.csv` and `cantilever.json` into `out`.
pub fn write_tables(out: &Path, rows: &[StudyRow]) -> anyhow::Result<()> {
    let mut csv = csv::Writer::from_path(out.join("cantilever.csv"))?;
    for r in rows {
        csv.serialize(r)?;
    }
    csv.flush()?;
    std::fs::write(
        out.join("cantilever.json"),
        serde_json::to_string_pretty(&serde_json::json!({
            "reference_tip_deflection": timoshenko_deflection(),
            "levels": rows,
        }))?,
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    #[test]
    fn timoshenko_value() {
        assert!((super::timoshenko_deflection() + 0.050012).abs() < 1e-9);
    }

    use super::Level;

    #[test]
    fn levels_refine_the_paper_lattice_uniformly_or_as_given() {
        let l = |r, c| Level {
            rows: r,
            columns: c,
        };
        assert_eq!(Level::parse("3"), Ok(l(3, 21)));
        assert_eq!(Level::parse("17"), Ok(l(17, 161)));
        assert_eq!(Level::parse("9x21"), Ok(l(9, 21)));
        assert_eq!(Level::parse(" 5 × 41 "), Ok(l(5, 41)));
        for bad in ["", "x", "1", "3x1", "nine", "3x", "-3"] {
            let e = Level::parse(bad).expect_err(bad);
            assert!(e.contains(bad.trim()) || bad.is_empty(), "{e}");
        }
    }
}
