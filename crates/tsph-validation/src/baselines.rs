//! The methods the paper compares Taylor-SPH against, on the same 1D bar
//! and with the same number of unknowns (issue: "the baselines the paper
//! compares against"; paper §4.1, Fig. 2):
//!
//! * [`Method::FemNewmark`]: linear finite elements in displacement form,
//!   consistent mass, Newmark's average-acceleration rule (β = ¼, γ = ½),
//!   the viscoplastic stress updated at the element Gauss point by the same
//!   backward-Euler Perzyna update tsph offers, and equilibrium iterated
//!   with the elastic tangent to a relative residual of 1e-10;
//! * [`Method::FemTaylorGalerkin`]: linear finite elements in
//!   velocity–stress form with the two-step Taylor–Galerkin scheme of
//!   Mabssout & Pastor (2003): a predictor at the element centres
//!   (`U^{n+½} = Ū^n − Δt/2 (∂F/∂x − S)`), a Galerkin corrector at the
//!   nodes with lumped mass; explicit Perzyna source;
//! * [`Method::ClassicalSph`]: one particle set (the real particles of the
//!   Taylor-SPH lattice), the same cubic B-spline with the complete
//!   corrections, collocated velocity and stress advanced by the
//!   staggered leapfrog (`v^{n+½}` from `σ^n`, `σ^{n+1}` from `v^{n+½}`),
//!   explicit Perzyna source.
//!
//! Every method writes `σ(L, t)` into a [`BarRun`], so that the metrics of
//! [`crate::bar`] (error `e`, overshoot, rise time) apply unchanged. Written
//! here rather than taken from a crate: no maintained Rust crate offers these
//! 1D dynamic solvers, and each is a few dozen lines on tridiagonal systems.

use crate::analytic::Bar;
use crate::bar::BarRun;
use std::path::Path;
use tsph_core::tsph_kernels::nalgebra::SVector;
use tsph_core::tsph_kernels::{Correction, Operator, OperatorSettings};
use tsph_core::tsph_materials::{Perzyna, Sym3};

/// A baseline method.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Method {
    /// FEM, linear elements, Newmark average acceleration.
    FemNewmark,
    /// FEM, linear elements, two-step Taylor–Galerkin (velocity–stress).
    FemTaylorGalerkin,
    /// SPH on one particle set with leapfrog.
    ClassicalSph,
}

impl Method {
    /// All baselines.
    pub const ALL: [Method; 3] = [
        Method::FemNewmark,
        Method::FemTaylorGalerkin,
        Method::ClassicalSph,
    ];
    /// A short label for tables and legends.
    pub fn label(self) -> &'static str {
        match self {
            Method::FemNewmark => "FEM Newmark",
            Method::FemTaylorGalerkin => "FEM Taylor-Galerkin",
            Method::ClassicalSph => "classical SPH",
        }
    }
}

/// The bar as every baseline sees it.
#[derive(Clone, Copy, Debug)]
pub struct BarProblem {
    /// Analytic description (ρ, E, L, v0, tf, …).
    pub bar: Bar,
    /// The viscoplastic law of the scene, if any.
    pub perzyna: Option<Perzyna<f64>>,
    /// Nodes / particles (the scene's real particle count, or as asked).
    pub nodes: usize,
    /// Time step (s): the Taylor-SPH scene's `Δt` at this resolution.
    pub dt: f64,
    /// Smoothing length over spacing for classical SPH.
    pub smoothing_ratio: f64,
}

impl BarProblem {
    /// The problem of a 1D bar scene with `overrides` (e.g. a particle
    /// count), with the scene's time step.
    pub fn from_scene(scene: &Path, overrides: &[String]) -> anyhow::Result<Self> {
        let sc = tsph_io::load(scene, overrides)?;
        let bar = Bar::from_scene(&sc)?;
        let built = tsph_io::build::<f64, 1>(&sc, scene)?;
        let nodes = built.setup.particles.real.len();
        let perzyna = built.setup.material.viscoplastic;
        let dx = built.setup.particles.spacing;
        let c = bar.wave_speed();
        let dt = tsph_core::TimeStep::new(&built.setup.settings, dx, c).dt;
        Ok(Self {
            bar,
            perzyna,
            nodes,
            dt,
            smoothing_ratio: 1.2,
        })
    }

    fn dx(&self) -> f64 {
        self.bar.length / (self.nodes - 1) as f64
    }

    fn drive(&self, t: f64) -> f64 {
        if (0.0..=self.bar.pulse).contains(&t) {
            self.bar.v0
        } else {
            0.0
        }
    }

    /// Runs `method` to `end` (s) and records `σ(L, t)` every step.
    pub fn run(&self, method: Method, end: f64) -> BarRun {
        let steps = (end / self.dt - 1e-9).ceil() as usize;
        let stress = match method {
            Method::FemNewmark => self.newmark(steps),
            Method::FemTaylorGalerkin => self.taylor_galerkin(steps),
            Method::ClassicalSph => self.classical_sph(steps),
        };
        BarRun::new(self.bar, stress, Vec::new(), self.dx(), self.nodes)
    }

    /// Backward-Euler Perzyna update of a uniaxial stress: the trial stress
    /// `σ_tr` relaxes by `E Δε̄` along its sign (`flow_implicit` with
    /// `k = E`); returns `(σ, Δε̄)`.
    fn return_map(&self, trial: f64, eq: f64) -> (f64, f64) {
        let Some(p) = &self.perzyna else {
            return (trial, 0.0);
        };
        let e = self.bar.youngs_modulus;
        let s = Sym3::<f64>::from_column_slice(&[trial, 0.0, 0.0, 0.0, 0.0, 0.0]);
        let f = p.flow_implicit(&s, eq, self.dt, e);
        let de = f.equivalent_rate * self.dt;
        (trial - e * de * trial.signum(), de)
    }

    /// Explicit Perzyna rate of a uniaxial stress: `(ε̇vp, ε̄̇vp)`.
    fn rate(&self, sigma: f64, eq: f64) -> (f64, f64) {
        let Some(p) = &self.perzyna else {
            return (0.0, 0.0);
        };
        let s = Sym3::<f64>::from_column_slice(&[sigma, 0.0, 0.0, 0.0, 0.0, 0.0]);
        let f = p.flow(&s, eq);
        (f.strain_rate[0], f.equivalent_rate)
    }

    fn newmark(&self, steps: usize) -> Vec<(f64, f64)> {
        let n = self.nodes;
        let ne = n - 1;
        let (rho, e) = (self.bar.density, self.bar.youngs_modulus);
        let dx = self.dx();
        let dt = self.dt;
        // consistent mass of a linear element: ρΔx/6 [2 1; 1 2]
        let (m_d, m_o) = (rho * dx / 3.0, rho * dx / 6.0);
        let (k_d, k_o) = (e / dx, -e / dx);
        let mut u = vec![0.0; n];
        let mut v = vec![0.0; n];
        let mut a = vec![0.0; n];
        let mut sig = vec![0.0; ne];
        let mut eq = vec![0.0; ne];
        let c0 = 4.0 / (dt * dt);
        let mut out = Vec::with_capacity(steps);
        let mut drive_disp = 0.0;
        let mut t = 0.0;
        // effective tridiagonal matrix for the interior nodes 1..n-2
        let diag_eff = |i: usize| {
            let kd = if i == 0 || i == n - 1 { k_d } else { 2.0 * k_d };
            let md = if i == 0 || i == n - 1 { m_d } else { 2.0 * m_d };
            kd + c0 * md
        };
        let off_eff = k_o + c0 * m_o;
        let mut rhs = vec![0.0; n];
        let mut du = vec![0.0; n];
        let mut sig_new = vec![0.0; ne];
        let mut eq_new = vec![0.0; ne];
        for _ in 0..steps {
            let t1 = t + dt;
            // the prescribed displacement at x = 0: ∫ v0 dt (trapezoid)
            drive_disp += 0.5 * (self.drive(t) + self.drive(t1)) * dt;
            // predictor: u1 = u + Δt v + Δt²/4 a, then iterate
            let mut u1: Vec<f64> = (0..n)
                .map(|i| u[i] + dt * v[i] + 0.25 * dt * dt * a[i])
                .collect();
            u1[0] = drive_disp;
            u1[n - 1] = 0.0;
            for _iter in 0..50 {
                // stresses at the Gauss points from the strain increment
                for k in 0..ne {
                    let de = (u1[k + 1] - u1[k] - (u[k + 1] - u[k])) / dx;
                    let (s, d) = self.return_map(sig[k] + e * de, eq[k]);
                    sig_new[k] = s;
                    eq_new[k] = eq[k] + d;
                }
                // residual r = −M a1 − f_int, a1 = c0 (u1 − u − Δt v) − a
                let a1 = |i: usize, u1: &[f64]| c0 * (u1[i] - u[i] - dt * v[i]) - a[i];
                let mut norm = 0.0;
                let mut scale = 0.0;
                for i in 1..n - 1 {
                    let ma = m_o * a1(i - 1, &u1) + 2.0 * m_d * a1(i, &u1) + m_o * a1(i + 1, &u1);
                    let fint = sig_new[i - 1] - sig_new[i];
                    rhs[i] = -ma - fint;
                    norm += rhs[i] * rhs[i];
                    scale += fint * fint + ma * ma;
                }
                if norm <= 1e-20 * scale.max(1e-300) {
                    break;
                }
                // solve the interior tridiagonal system (Thomas)
                thomas(
                    &(1..n - 1).map(diag_eff).collect::<Vec<_>>(),
                    off_eff,
                    &rhs[1..n - 1],
                    &mut du[1..n - 1],
                );
                for i in 1..n - 1 {
                    u1[i] += du[i];
                }
            }
            let a_new: Vec<f64> = (0..n)
                .map(|i| c0 * (u1[i] - u[i] - dt * v[i]) - a[i])
                .collect();
            for i in 0..n {
                v[i] += 0.5 * dt * (a[i] + a_new[i]);
            }
            a = a_new;
            u = u1;
            sig.copy_from_slice(&sig_new);
            eq.copy_from_slice(&eq_new);
            t = t1;
            // the wall stress from the reaction at the fixed node:
            // R = f_int + (M a)_L = σ(L) (tension positive)
            let reaction = sig[ne - 1] + m_o * a[n - 2] + m_d * a[n - 1];
            out.push((t, reaction));
        }
        out
    }

    fn taylor_galerkin(&self, steps: usize) -> Vec<(f64, f64)> {
        let n = self.nodes;
        let ne = n - 1;
        let (rho, e) = (self.bar.density, self.bar.youngs_modulus);
        let dx = self.dx();
        let dt = self.dt;
        let mut v = vec![0.0; n];
        let mut s = vec![0.0; n];
        let mut eq = vec![0.0; n];
        let mut ve = vec![0.0; ne];
        let mut se = vec![0.0; ne];
        let mut rate_e = vec![0.0; ne];
        let mut eq_rate_e = vec![0.0; ne];
        let mut out = Vec::with_capacity(steps);
        let mut t = 0.0;
        v[0] = self.drive(0.0);
        for _ in 0..steps {
            // predictor at the element centres (t^{n+½})
            for k in 0..ne {
                let (r0, q0) = self.rate(s[k], eq[k]);
                let (r1, q1) = self.rate(s[k + 1], eq[k + 1]);
                let vm = 0.5 * (v[k] + v[k + 1]);
                let sm = 0.5 * (s[k] + s[k + 1]);
                let eqm = 0.5 * (eq[k] + eq[k + 1]);
                ve[k] = vm + 0.5 * dt * (s[k + 1] - s[k]) / (dx * rho);
                se[k] = sm + 0.5 * dt * (e * (v[k + 1] - v[k]) / dx - e * 0.5 * (r0 + r1));
                let (r, q) = self.rate(se[k], eqm + 0.5 * dt * 0.5 * (q0 + q1));
                rate_e[k] = r;
                eq_rate_e[k] = q;
            }
            // corrector at the nodes, lumped mass (Δx/2 at the ends)
            let t1 = t + dt;
            let vl = self.drive(t + 0.5 * dt);
            for i in 0..n {
                let (left, right) = (i.checked_sub(1), (i < ne).then_some(i));
                let m = if left.is_some() && right.is_some() {
                    dx
                } else {
                    0.5 * dx
                };
                // ∫ N_i,x F dx − [N_i F] + ∫ N_i S dx, F = (−σ/ρ, −E v)
                let mut fv = 0.0;
                let mut fs = 0.0;
                let mut src = 0.0;
                let mut eqr = 0.0;
                if let Some(k) = left {
                    fv -= se[k] / rho;
                    fs -= e * ve[k];
                    src += -e * rate_e[k] * 0.5 * dx;
                    eqr += eq_rate_e[k] * 0.5 * dx;
                }
                if let Some(k) = right {
                    fv += se[k] / rho;
                    fs += e * ve[k];
                    src += -e * rate_e[k] * 0.5 * dx;
                    eqr += eq_rate_e[k] * 0.5 * dx;
                }
                // boundary fluxes: at x = 0 the velocity is the drive, at
                // x = L zero; the stress flux uses them, the momentum flux
                // is not needed (velocities prescribed there)
                if i == 0 {
                    fs -= e * vl;
                }
                s[i] += dt * (fs + src) / m;
                eq[i] += dt * eqr / m;
                if i > 0 && i < n - 1 {
                    v[i] += dt * fv / m;
                }
            }
            t = t1;
            v[0] = self.drive(t);
            v[n - 1] = 0.0;
            out.push((t, s[n - 1]));
        }
        out
    }

    fn classical_sph(&self, steps: usize) -> Vec<(f64, f64)> {
        let n = self.nodes;
        let (rho, e) = (self.bar.density, self.bar.youngs_modulus);
        let dx = self.dx();
        let dt = self.dt;
        let pos: Vec<SVector<f64, 1>> = (0..n)
            .map(|i| SVector::<f64, 1>::new(i as f64 * dx))
            .collect();
        let mut vol = vec![dx; n];
        vol[0] = 0.5 * dx;
        vol[n - 1] = 0.5 * dx;
        let op = Operator::build(
            &pos,
            &vol,
            &pos,
            &OperatorSettings {
                smoothing_length: self.smoothing_ratio * dx,
                support_factor: 2.0,
                correction: Correction::Complete,
                stretch: [1.0; 3],
                kernel: tsph_core::tsph_kernels::KernelShape::Radial,
                snap: None,
            },
        )
        .expect("a uniform 1D lattice always has a regular operator");
        let mut v = vec![0.0; n];
        let mut s = vec![0.0; n];
        let mut eq = vec![0.0; n];
        let mut grad = vec![SVector::<f64, 1>::zeros(); n];
        let mut out = Vec::with_capacity(steps);
        let mut t = 0.0;
        // leapfrog: v at half steps; start with v^{½} = v^0 + Δt/2 σ'(0)/ρ = 0
        v[0] = self.drive(0.5 * dt);
        for _ in 0..steps {
            // σ^{n+1} = σ^n + Δt (E ∂v^{n+½}/∂x − E ε̇vp(σ^n))
            op.gradient(&v, &mut grad);
            for i in 0..n {
                let (r, q) = self.rate(s[i], eq[i]);
                s[i] += dt * e * (grad[i][0] - r);
                eq[i] += dt * q;
            }
            t += dt;
            // v^{n+3/2} = v^{n+½} + Δt ∂σ^{n+1}/∂x / ρ
            op.gradient(&s, &mut grad);
            for i in 1..n - 1 {
                v[i] += dt * grad[i][0] / rho;
            }
            v[0] = self.drive(t + 0.5 * dt);
            v[n - 1] = 0.0;
            out.push((t, s[n - 1]));
        }
        out
    }
}

/// Solves a symmetric tridiagonal system with diagonal `d` and constant
/// off-diagonal `o` (Thomas algorithm).
fn thomas(d: &[f64], o: f64, r: &[f64], x: &mut [f64]) {
    let m = d.len();
    let mut c = vec![0.0; m];
    let mut y = vec![0.0; m];
    let mut beta = d[0];
    y[0] = r[0] / beta;
    for i in 1..m {
        c[i] = o / beta;
        beta = d[i] - o * c[i];
        y[i] = (r[i] - o * y[i - 1]) / beta;
    }
    x[m - 1] = y[m - 1];
    for i in (0..m - 1).rev() {
        x[i] = y[i] - c[i + 1] * x[i + 1];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thomas_solves_a_tridiagonal_system() {
        let d = [4.0, 4.0, 4.0, 4.0];
        let x_true = [1.0, -2.0, 0.5, 3.0];
        let o = 1.0;
        let r: Vec<f64> = (0..4)
            .map(|i| {
                d[i] * x_true[i]
                    + if i > 0 { o * x_true[i - 1] } else { 0.0 }
                    + if i < 3 { o * x_true[i + 1] } else { 0.0 }
            })
            .collect();
        let mut x = [0.0; 4];
        thomas(&d, o, &r, &mut x);
        for i in 0..4 {
            assert!((x[i] - x_true[i]).abs() < 1e-12);
        }
    }
}
