//! A method-of-characteristics reference for the driven viscoplastic bar,
//! for the parameter sets where eq. 25 does not hold (an incident wave that
//! yields, hardening, `N ≠ 0`, a pulse longer than `2 t0`, softening down
//! to the floor).
//!
//! The bar of [`Bar`] obeys, in uniaxial stress with small strains,
//!
//! ```text
//! ρ ∂v/∂t = ∂σ/∂x,   ∂σ/∂t = E (∂v/∂x − ε̇vp),   ε̇vp = γ φ sign σ,   ∂ε̄/∂t = γ φ
//! φ = ⟨(|σ| − F0)/F0⟩^N,   F0(ε̄) = max(σY + H ε̄, r σY)
//! ```
//!
//! (paper eq. 1–3 in 1D; `N = 0` is the step `φ = 1` for `|σ| > F0`). With
//! `c = sqrt(E/ρ)` its Riemann invariants `a = σ − ρ c v` and
//! `b = σ + ρ c v` obey
//!
//! ```text
//! (∂/∂t + c ∂/∂x) a = −E ε̇vp,   (∂/∂t − c ∂/∂x) b = −E ε̇vp.
//! ```
//!
//! On nodes `x_i = i Δx` with `Δt = Δx / c` the advection is exact: `a`
//! moves one node right and `b` one node left per step, and the boundary
//! conditions close the ends (`a = b − 2 ρ c v0(t)` at the driven end,
//! `b = a` at the fixed end). The source is split around the advection
//! (Strang: half a step of relaxation, the shift, half a step), which is
//! the trapezoidal rule along each characteristic. The relaxation at a
//! node leaves `v` unchanged, so there `|σ| + E ε̄` is constant and it is
//! one scalar ODE `d|σ|/dt = −E γ φ`:
//!
//! - `N = 0`: integrated exactly, piecewise linear (above the floor the
//!   overstress closes at the rate `(E + H) γ`, on the floor at `E γ`);
//! - `N > 0`: backward Euler on adaptive sub-steps (step doubling against
//!   [`SUBSTEP_TOLERANCE`]), each sub-step solved by bisection (the
//!   residual is monotone for `E + H > 0`); backward Euler is L-stable, so
//!   the stiff limit (γ → ∞) is the rate-independent return onto `F0`, not
//!   an oscillation.
//!
//! Written by hand: no crate solves this hyperbolic relaxation system, and
//! an independent reference must not share code with the scheme it scores
//! (it uses neither `tsph-core` nor the material crate's Perzyna law).
//! Its accuracy is measured, not assumed: it reproduces eq. 25 where eq. 25
//! holds and converges under refinement where it does not
//! (`tests/characteristics.rs`).

use crate::analytic::Bar;
use crate::bar::History;

/// The method-of-characteristics solution of a [`Bar`] on `cells` cells.
#[derive(Clone, Debug)]
pub struct Characteristics {
    bar: Bar,
    cells: usize,
    tolerance: f64,
}

/// Errors of the reference's parameters.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum CharacteristicsError {
    /// The grid needs at least one cell.
    #[error("the characteristics grid needs at least 1 cell, got {0}")]
    Cells(usize),
    /// `E + H > 0` keeps the relaxation monotone (a softening steeper than
    /// the elastic modulus has no stable homogeneous state).
    #[error("the reference needs E + H > 0 (E = {e:e} Pa, H = {h:e} Pa)")]
    Softening {
        /// E (Pa).
        e: f64,
        /// H (Pa).
        h: f64,
    },
    /// ρ, E and L must be positive and finite.
    #[error("the reference needs positive finite ρ, E and L")]
    Parameters,
}

impl Characteristics {
    /// The reference of `bar` on `cells` equal cells (`cells + 1` nodes;
    /// `Δt = L / (cells c)`).
    pub fn new(bar: Bar, cells: usize) -> Result<Self, CharacteristicsError> {
        if cells == 0 {
            return Err(CharacteristicsError::Cells(cells));
        }
        let positive = |x: f64| x.is_finite() && x > 0.0;
        if !(positive(bar.density) && positive(bar.youngs_modulus) && positive(bar.length)) {
            return Err(CharacteristicsError::Parameters);
        }
        if bar.youngs_modulus + bar.hardening <= 0.0 {
            return Err(CharacteristicsError::Softening {
                e: bar.youngs_modulus,
                h: bar.hardening,
            });
        }
        Ok(Self {
            bar,
            cells,
            tolerance: SUBSTEP_TOLERANCE,
        })
    }

    /// The same reference with the sub-step tolerance of the `N > 0`
    /// relaxation set to `tolerance` (relative, see [`SUBSTEP_TOLERANCE`]),
    /// to measure what the default costs in accuracy.
    pub fn with_tolerance(mut self, tolerance: f64) -> Self {
        self.tolerance = tolerance;
        self
    }

    /// The time step `Δt = Δx / c` (s).
    pub fn dt(&self) -> f64 {
        self.bar.length / (self.cells as f64 * self.bar.wave_speed())
    }

    /// The stress `σ(x, t)` (Pa, tension positive) at the node nearest to
    /// each of `positions` (m), every step from `Δt` to the first step at
    /// or after `end` (s).
    pub fn stress_histories(&self, positions: &[f64], end: f64) -> Vec<History> {
        let b = &self.bar;
        let m = self.cells;
        let dt = self.dt();
        let impedance = b.density * b.wave_speed();
        let nodes: Vec<usize> = positions
            .iter()
            .map(|x| ((x / b.length * m as f64).round().max(0.0) as usize).min(m))
            .collect();
        let mut a = vec![0.0; m + 1];
        let mut bb = vec![0.0; m + 1];
        let mut strain = vec![0.0; m + 1];
        let mut out = vec![History::new(); positions.len()];
        // the driven end moves from t = 0 on: the front leaves node 0 then
        a[0] = -2.0 * impedance * b.v0;
        let steps = (end / dt).ceil().max(0.0) as usize;
        for n in 0..steps {
            let t = (n + 1) as f64 * dt;
            self.relax_all(&mut a, &mut bb, &mut strain, 0.5 * dt);
            a.rotate_right(1);
            bb.rotate_left(1);
            let v0 = if t <= b.pulse { b.v0 } else { 0.0 };
            bb[m] = a[m];
            a[0] = bb[0] - 2.0 * impedance * v0;
            self.relax_all(&mut a, &mut bb, &mut strain, 0.5 * dt);
            for (h, &i) in out.iter_mut().zip(&nodes) {
                h.push((t, 0.5 * (a[i] + bb[i])));
            }
        }
        out
    }

    /// `σ(L, t)` (Pa, tension positive), every step to `end` (s).
    pub fn wall_stress(&self, end: f64) -> History {
        self.stress_histories(&[self.bar.length], end)
            .pop()
            .unwrap_or_default()
    }

    fn relax_all(&self, a: &mut [f64], b: &mut [f64], strain: &mut [f64], dt: f64) {
        for ((a, b), e) in a.iter_mut().zip(b.iter_mut()).zip(strain.iter_mut()) {
            let sigma = 0.5 * (*a + *b);
            let s = sigma.abs();
            let relaxed = self.relax(s, e, dt);
            let change = (relaxed - s) * sigma.signum();
            *a += change;
            *b += change;
        }
    }

    /// The current yield stress `F0(ε̄)` (Pa).
    fn yield_at(&self, strain: f64) -> f64 {
        let b = &self.bar;
        (b.yield_stress + b.hardening * strain).max(b.floor_ratio * b.yield_stress)
    }

    /// Relaxes `|σ| = s` for `dt` at constant velocity; updates `ε̄`.
    fn relax(&self, s: f64, strain: &mut f64, dt: f64) -> f64 {
        let b = &self.bar;
        if b.fluidity == 0.0 || s <= self.yield_at(*strain) {
            return s;
        }
        let s_new = if b.exponent == 0.0 {
            self.relax_step(s, *strain, dt)
        } else {
            self.relax_power(s, *strain, dt)
        };
        *strain += (s - s_new) / b.youngs_modulus;
        s_new
    }

    /// `N = 0`: exact piecewise-linear relaxation.
    fn relax_step(&self, mut s: f64, mut strain: f64, mut dt: f64) -> f64 {
        let b = &self.bar;
        let (e, g, h) = (b.youngs_modulus, b.fluidity, b.hardening);
        let floor = b.floor_ratio * b.yield_stress;
        // at most two phases: above the floor, then on it
        for _ in 0..2 {
            let gap = s - self.yield_at(strain);
            if gap <= 0.0 || dt <= 0.0 {
                break;
            }
            let on_floor = b.yield_stress + h * strain <= floor;
            let slope = if on_floor { 0.0 } else { h };
            // time to close the overstress, and (softening) to reach the floor
            let close = gap / ((e + slope) * g);
            let to_floor = if !on_floor && h < 0.0 {
                ((floor - b.yield_stress) / h - strain) / g
            } else {
                f64::INFINITY
            };
            let tau = dt.min(close).min(to_floor.max(0.0));
            s -= e * g * tau;
            strain += g * tau;
            dt -= tau;
            if tau == close {
                // exactly on the yield surface, free of round-off
                s = self.yield_at(strain);
                break;
            }
        }
        s
    }

    /// `N > 0`: backward Euler on adaptive sub-steps. A sub-step `h` is
    /// accepted when one step of `h` and two of `h/2` agree to the
    /// tolerance ([`SUBSTEP_TOLERANCE`]) times the change the sub-step makes
    /// (plus 1e-9 of the floor stress); the two half steps are kept, and
    /// the sub-step then doubles, else it halves. The first try is
    /// the whole step: in the stiff limit both land on the yield surface
    /// (backward Euler is L-stable) and agree at once.
    fn relax_power(&self, s0: f64, strain0: f64, dt: f64) -> f64 {
        let b = &self.bar;
        let floor = b.floor_ratio * b.yield_stress;
        let (mut s, mut left, mut h) = (s0, dt, dt);
        while left > 0.0 {
            h = h.min(left);
            let whole = self.backward_euler(s0, strain0, s, h);
            let half = self.backward_euler(s0, strain0, s, 0.5 * h);
            let two = self.backward_euler(s0, strain0, half, 0.5 * h);
            let allowed = self.tolerance * (s - two).abs() + 1e-9 * floor;
            if (whole - two).abs() <= allowed || h <= dt * 1e-12 {
                s = two;
                left -= h;
                h *= 2.0;
            } else {
                h *= 0.5;
            }
        }
        s
    }

    /// One backward-Euler step of `d|σ|/dt = −E γ φ` from `|σ| = start`
    /// over `h`, with `ε̄` tied to `|σ|` by `|σ| + E ε̄ = s0 + E ε̄0`.
    fn backward_euler(&self, s0: f64, strain0: f64, start: f64, h: f64) -> f64 {
        let b = &self.bar;
        let (e, n) = (b.youngs_modulus, b.exponent);
        let k = h * e * b.fluidity;
        // G(x) = x − start + k φ(x) and G'(x), with F0 and its slope in x
        let g = |x: f64| {
            let strain = strain0 + (s0 - x) / e;
            let f0 = self.yield_at(strain);
            if x <= f0 {
                return (x - start, 1.0);
            }
            let slope = if b.yield_stress + b.hardening * strain > b.floor_ratio * b.yield_stress {
                -b.hardening / e
            } else {
                0.0
            };
            let over = x / f0 - 1.0;
            let dover = (f0 - x * slope) / (f0 * f0);
            let phi = over.powf(n);
            let dphi = n * over.powf(n - 1.0) * dover;
            (x - start + k * phi, 1.0 + k * dphi)
        };
        // G is increasing (E + H > 0) with G(0) < 0 ≤ G(start): Newton
        // from `start`, kept inside the bracket by bisection, to 1e-14
        let (mut lo, mut hi, mut x) = (0.0, start, start);
        for _ in 0..200 {
            let (gx, dg) = g(x);
            if gx > 0.0 {
                hi = x;
            } else {
                lo = x;
            }
            let newton = x - gx / dg;
            let next = if newton > lo && newton < hi {
                newton
            } else {
                0.5 * (lo + hi)
            };
            if (next - x).abs() <= 1e-14 * start || hi - lo <= 1e-14 * start {
                return next;
            }
            x = next;
        }
        x
    }
}

/// The local error a sub-step of the `N > 0` relaxation may make, as a
/// fraction of the change of `|σ|` over the sub-step. Measured: a
/// tolerance 100 times smaller changes the bar's wall stress by 2.5e-4 of
/// `2 ρ c v0` at 100 cells with N = 1, γ = 25, a hundredth of what
/// halving the cells changes (`tests/characteristics.rs`).
pub const SUBSTEP_TOLERANCE: f64 = 1e-3;

/// Linear interpolation of a history at `t` (NaN outside it).
pub fn interpolate(h: &History, t: f64) -> f64 {
    let k = h.partition_point(|p| p.0 < t);
    match (k.checked_sub(1).and_then(|j| h.get(j)), h.get(k)) {
        (_, Some(&(tk, vk))) if tk == t => vk,
        (Some(&(ta, va)), Some(&(tb, vb))) => va + (vb - va) * (t - ta) / (tb - ta),
        _ => f64::NAN,
    }
}
