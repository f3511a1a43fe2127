//! Analytic solutions of the 1D bar (paper §4.1, `../shared/notes/validation-cases.md`).

use tsph_io::scene::{ConditionSpec, Geometry, Scene, TimeFunctionSpec};

/// The driven bar: `x = 0` pushed at `v0` for `0 ≤ t ≤ tf`, `x = L` fixed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bar {
    /// Density ρ (kg/m³).
    pub density: f64,
    /// Young's modulus E (Pa).
    pub youngs_modulus: f64,
    /// Length L (m).
    pub length: f64,
    /// Driving velocity v0 (m/s).
    pub v0: f64,
    /// Pulse duration tf (s).
    pub pulse: f64,
    /// Yield stress σY (Pa), `f64::INFINITY` if elastic.
    pub yield_stress: f64,
    /// Fluidity γ (1/s), 0 if elastic.
    pub fluidity: f64,
    /// Perzyna exponent N (eq. 25 needs N = 0).
    pub exponent: f64,
    /// Hardening (> 0) or softening (< 0) modulus H (Pa), 0 if elastic.
    pub hardening: f64,
    /// Floor of the current yield stress as a fraction of σY (the scene's
    /// `yield_floor_ratio`), 1 if elastic.
    pub floor_ratio: f64,
}

impl Bar {
    /// Reads the parameters of a 1D scene driven by a velocity step on
    /// `x_min` (the shape of `scenes/bar-1d.json`).
    pub fn from_scene(s: &Scene) -> anyhow::Result<Self> {
        anyhow::ensure!(s.dimension == 1, "not a 1D scene");
        let Geometry::Lattice(l) = &s.geometry else {
            anyhow::bail!("the bar needs a lattice geometry");
        };
        let e = s
            .material
            .elastic
            .youngs_modulus
            .ok_or_else(|| anyhow::anyhow!("needs youngs_modulus"))?;
        let (v0, pulse) = velocity_step(s)?;
        let (yield_stress, fluidity, exponent, hardening, floor_ratio) =
            match &s.material.viscoplastic {
                Some(p) => (
                    p.yield_stress,
                    p.fluidity,
                    p.exponent,
                    p.hardening_modulus,
                    p.yield_floor_ratio,
                ),
                None => (f64::INFINITY, 0.0, 0.0, 0.0, 1.0),
            };
        Ok(Self {
            density: s.material.density,
            youngs_modulus: e,
            length: l.max[0] - l.min[0],
            v0,
            pulse,
            yield_stress,
            fluidity,
            exponent,
            hardening,
            floor_ratio,
        })
    }

    /// The 1D problem a confined column reduces to (the shape of
    /// `scenes/confined-column-2d.json` and `-3d.json`: an elastic plane
    /// strain or 3D lattice between symmetry planes, its top `y_max` pushed
    /// by a velocity step, its base fixed): a bar of the constrained
    /// modulus `M = E(1−ν)/((1+ν)(1−2ν))` and of the lattice's height along
    /// `y`, whose base stress is d'Alembert's `2 ρ c_p v0` on
    /// `t0 < t < t0 + tf`, `c_p = sqrt(M/ρ)`.
    pub fn column(s: &Scene) -> anyhow::Result<Self> {
        use tsph_io::scene::StressStateSpec;
        anyhow::ensure!(matches!(s.dimension, 2 | 3), "a column is a 2D or 3D scene");
        anyhow::ensure!(
            matches!(
                s.stress_state,
                Some(StressStateSpec::PlaneStrain | StressStateSpec::ThreeD) | None
            ),
            "a column's base stress is the constrained modulus's in plane strain or 3D"
        );
        anyhow::ensure!(
            s.material.viscoplastic.is_none(),
            "the column reference is elastic (d'Alembert)"
        );
        let Geometry::Lattice(l) = &s.geometry else {
            anyhow::bail!("the column needs a lattice geometry");
        };
        let el = &s.material.elastic;
        let (Some(e), Some(nu)) = (el.youngs_modulus, el.poisson_ratio) else {
            anyhow::bail!("the column reference needs youngs_modulus and poisson_ratio");
        };
        // the top is pushed down: the speed is the step's magnitude
        let (v0, pulse) = velocity_step(s)?;
        Ok(Self {
            density: s.material.density,
            youngs_modulus: crate::column::constrained_modulus(e, nu),
            length: l.max[1] - l.min[1],
            v0: v0.abs(),
            pulse,
            yield_stress: f64::INFINITY,
            fluidity: 0.0,
            exponent: 0.0,
            hardening: 0.0,
            floor_ratio: 1.0,
        })
    }

    /// The paper's bar (§4.1, `scenes/bar-1d.json`): ρ = 2000 kg/m³,
    /// E = 8e7 Pa, L = 1 m, v0 = 1 m/s for tf = 2.5 ms, σY = 4e5 Pa,
    /// γ = 1 1/s, N = 0, H = −E/10, floor 0.1 σY.
    pub fn paper() -> Self {
        Self {
            density: 2000.0,
            youngs_modulus: 8e7,
            length: 1.0,
            v0: 1.0,
            pulse: 2.5e-3,
            yield_stress: 4e5,
            fluidity: 1.0,
            exponent: 0.0,
            hardening: -8e6,
            floor_ratio: 0.1,
        }
    }

    /// Wave speed `c = sqrt(E/ρ)` (m/s).
    pub fn wave_speed(&self) -> f64 {
        (self.youngs_modulus / self.density).sqrt()
    }
    /// Arrival time at the fixed end `t0 = L/c` (s).
    pub fn t0(&self) -> f64 {
        self.length / self.wave_speed()
    }
    /// End of the window of eq. 25, `tr = t0 + tf` (s).
    pub fn tr(&self) -> f64 {
        self.t0() + self.pulse
    }
    /// The elastic reflected stress `2 ρ c v0` (Pa), the normalisation of
    /// the error `e`.
    pub fn reflected(&self) -> f64 {
        2.0 * self.density * self.wave_speed() * self.v0
    }
    /// True when nothing yields on `t0 < t < tr`: the reflected stress
    /// `2 ρ c v0` is at or below yield (or γ = 0), and d'Alembert's
    /// `|σ(L, t)| = 2 ρ c v0` is exact there.
    pub fn elastic(&self) -> bool {
        self.fluidity == 0.0 || self.reflected() <= self.yield_stress
    }

    /// True when eq. 25 is exact on `t0 < t < tr`. Its derivation (along a
    /// C+ characteristic `d(σ − ρ c v) = −E ε̇vp dt`, `validation-cases.md`)
    /// needs:
    /// - `N = 0`, so that the relaxation rate is `E γ` whatever the
    ///   overstress;
    /// - an elastic incident wave and a yielding reflected one,
    ///   `ρ c v0 ≤ σY < 2 ρ c v0`;
    /// - no second reflection: the C+ characteristic that reaches the wall
    ///   at `tr` leaves `x = 0` at `tf`, which must be before the reflected
    ///   front arrives there at `2 t0`: `tf < 2 t0`;
    /// - the reflected zone yielding throughout: its stress is uniform,
    ///   `2 ρ c v0 − ½ E γ (t − t0)`, and must stay above the largest
    ///   current yield stress in it, `σY` at the front when `H ≤ 0`,
    ///   `σY + H γ tf` at the wall when `H > 0`.
    ///
    /// Otherwise the reference is [`crate::characteristics::Characteristics`].
    pub fn eq25_applies(&self) -> bool {
        let inc = 0.5 * self.reflected();
        let relaxed = self.reflected() - 0.5 * self.youngs_modulus * self.fluidity * self.pulse;
        self.exponent == 0.0
            && self.fluidity > 0.0
            && inc <= self.yield_stress
            && self.yield_stress < 2.0 * inc
            && self.pulse < 2.0 * self.t0()
            && relaxed > self.yield_stress + self.hardening.max(0.0) * self.fluidity * self.pulse
    }

    /// `|σ(L, t)|` (Pa) on `t0 < t < tr` (eq. 25):
    /// `2 v0 sqrt(ρE) − ½ E γ (t − t0)` when the reflected wave yields,
    /// `2 ρ c v0` (d'Alembert) when the bar is [`Bar::elastic`]; 0 before
    /// `t0`. Outside the window, or where neither closed form is exact
    /// ([`Bar::eq25_applies`]), the value is not defined (NaN).
    pub fn magnitude(&self, t: f64) -> f64 {
        let t0 = self.t0();
        if t < t0 {
            return 0.0;
        }
        if t > self.tr() {
            return f64::NAN;
        }
        let el = 2.0 * self.v0 * (self.density * self.youngs_modulus).sqrt();
        if self.elastic() {
            el
        } else if self.eq25_applies() {
            el - 0.5 * self.youngs_modulus * self.fluidity * (t - t0)
        } else {
            f64::NAN
        }
    }
}

/// The (value, end) of the scene's velocity step, which must start at
/// `t = 0` and end.
fn velocity_step(s: &Scene) -> anyhow::Result<(f64, f64)> {
    let mut drive = None;
    for b in &s.boundaries {
        for c in &b.conditions {
            if let ConditionSpec::Velocity {
                value: TimeFunctionSpec::Step { value, start, end },
                ..
            } = c
            {
                anyhow::ensure!(*start == 0.0, "the step must start at t = 0");
                drive = Some((
                    *value,
                    end.ok_or_else(|| anyhow::anyhow!("the step needs an end"))?,
                ));
            }
        }
    }
    drive.ok_or_else(|| anyhow::anyhow!("no velocity step found"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_values() {
        let b = Bar::paper();
        assert!((b.t0() - 5e-3).abs() < 1e-15);
        assert!((b.magnitude(5e-3) - 8e5).abs() < 1e-6);
        assert!((b.magnitude(7.5e-3) - 7e5).abs() < 1e-6);
        assert!(b.eq25_applies());
    }

    /// The shipped scene is the paper's bar.
    #[test]
    fn the_shipped_scene_is_the_papers_bar() {
        let path = crate::scene("bar-1d.json");
        let s = tsph_io::load(&path, &[]).expect("scene");
        assert_eq!(Bar::from_scene(&s).expect("bar"), Bar::paper());
    }
}
