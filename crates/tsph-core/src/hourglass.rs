//! Control of the zero-energy (hourglass) modes of the 2D and 3D scheme.
//!
//! In 2D the virtual particles sit at the cell centres of the real lattice,
//! and a real-particle velocity field that alternates in sign like a
//! checkerboard, `v_I ∝ (−1)^{i+j}`, is invisible to them: with the
//! symmetric stencil of a centre the corrected interpolation and the
//! corrected gradient of it vanish at every virtual particle. Such a mode
//! neither strains the body nor feels its stress, so it is undamped in
//! dynamics and, in a static problem, a load with a component along it has
//! no equilibrium: a cantilever with a tip load drifts at constant speed
//! under any amount of damping (measured, ARCHITECTURE.md, "Zero-energy
//! modes"). The one-dimensional scheme has no such mode.
//!
//! The control is the penalty of Ganzenmüller (2015, "An hourglass control
//! algorithm for Lagrangian Smooth Particle Hydrodynamics", Comput. Methods
//! Appl. Mech. Engrg. 286:87–106) written for small displacements `u` of the
//! real particles: with the least-squares displacement gradient `G_I` of
//! particle `I` over its real neighbours, the part of `u` that no linear
//! field explains is `e_IJ = u_J − u_I − G_I X_IJ`, and the stored energy
//!
//! ```text
//! Φ = ½ Σ_I Σ_J w_IJ |e_IJ|²,   w_IJ = α E Ω_I Ω_J W(X_IJ) / |X_IJ|²
//! ```
//!
//! (α dimensionless, E Young's modulus) gives each particle the force
//!
//! ```text
//! f_I = −∂Φ/∂u_I = Σ_J w_IJ [ 2 (u_J − u_I) − (G_I + G_J) X_IJ ].
//! ```
//!
//! Because `G_I` is the least-squares gradient with the same weights,
//! `∂Φ/∂G_I = 0` and the force is exactly the gradient of `Φ`: the control is
//! conservative (its energy enters the account as `hourglass`), it vanishes
//! for every linear displacement field (so it does not touch rigid motions,
//! uniform strains or the order of consistency), and it is symmetric in each
//! pair, so momentum is conserved. It changes a smooth static answer by
//! `O(α (Δx/ℓ)²)` with `ℓ` the length over which the strain varies.

use rayon::prelude::*;
use tsph_kernels::nalgebra::{SMatrix, SVector};
use tsph_kernels::{CellList, CubicBSpline, Real, try_inverse};

/// The hourglass penalty on the real particles, built once from the
/// reference configuration.
#[derive(Clone, Debug)]
pub struct Hourglass<T, const D: usize> {
    offsets: Vec<usize>,
    neighbours: Vec<u32>,
    /// `w_IJ` (N/m per unit thickness in 2D, N/m in 3D).
    weights: Vec<T>,
    /// `X_J − X_I` (m).
    separations: Vec<SVector<T, D>>,
    /// `(Σ_J w_IJ X_IJ X_IJᵀ)⁻¹` per particle.
    moment_inverse: Vec<SMatrix<T, D, D>>,
    /// Scratch: the least-squares gradient `G_I` per particle.
    gradient: Vec<SMatrix<T, D, D>>,
    /// Scratch: the mid-step displacement.
    mid: Vec<SVector<T, D>>,
}

impl<T: Real, const D: usize> Hourglass<T, D> {
    /// Builds the penalty of strength `alpha` for particles at `positions`
    /// with `volumes` and Young's modulus `youngs_modulus` (Pa), using the
    /// cubic B-spline of smoothing length `h` (m) stretched per axis by
    /// `stretch` (as the operators are). `None` when a particle has fewer
    /// neighbours than a least-squares gradient needs.
    pub fn build(
        positions: &[SVector<T, D>],
        volumes: &[T],
        youngs_modulus: T,
        alpha: T,
        h: T,
        stretch: &SVector<T, D>,
    ) -> Option<Self> {
        let kernel = CubicBSpline::<T, D>::new(h);
        let scaled: Vec<SVector<T, D>> =
            positions.iter().map(|x| x.component_div(stretch)).collect();
        let radius = T::of(2.0) * h;
        let grid = CellList::new(&scaled, radius);
        type Row<T, const D: usize> = (Vec<u32>, Vec<T>, Vec<SVector<T, D>>, SMatrix<T, D, D>);
        let rows: Vec<Option<Row<T, D>>> = scaled
            .par_iter()
            .enumerate()
            .map(|(i, xi)| {
                let mut nb = Vec::new();
                grid.within(xi, radius, &mut nb);
                nb.retain(|&j| {
                    j as usize != i && kernel.value((scaled[j as usize] - xi).norm()) > T::zero()
                });
                let mut w = Vec::with_capacity(nb.len());
                let mut sep = Vec::with_capacity(nb.len());
                let mut m = SMatrix::<T, D, D>::zeros();
                for &j in &nb {
                    let x = positions[j as usize] - positions[i];
                    let wij = alpha
                        * youngs_modulus
                        * volumes[i]
                        * volumes[j as usize]
                        * kernel.value((scaled[j as usize] - xi).norm())
                        / x.norm_squared();
                    m += x * x.transpose() * wij;
                    w.push(wij);
                    sep.push(x);
                }
                let minv = try_inverse(&m)?;
                Some((nb, w, sep, minv))
            })
            .collect();
        let mut out = Self {
            offsets: vec![0],
            neighbours: Vec::new(),
            weights: Vec::new(),
            separations: Vec::new(),
            moment_inverse: Vec::with_capacity(positions.len()),
            gradient: vec![SMatrix::zeros(); positions.len()],
            mid: vec![SVector::zeros(); positions.len()],
        };
        for r in rows {
            let (nb, w, sep, minv) = r?;
            out.neighbours.extend_from_slice(&nb);
            out.weights.extend_from_slice(&w);
            out.separations.extend_from_slice(&sep);
            out.moment_inverse.push(minv);
            out.offsets.push(out.neighbours.len());
        }
        Some(out)
    }

    fn gradients(&mut self, u: &[SVector<T, D>]) {
        let (off, nb, w, sep, minv) = (
            &self.offsets,
            &self.neighbours,
            &self.weights,
            &self.separations,
            &self.moment_inverse,
        );
        self.gradient
            .par_iter_mut()
            .enumerate()
            .with_min_len(256)
            .for_each(|(i, g)| {
                let mut b = SMatrix::<T, D, D>::zeros();
                for k in off[i]..off[i + 1] {
                    b += (u[nb[k] as usize] - u[i]) * sep[k].transpose() * w[k];
                }
                *g = b * minv[i];
            });
    }

    /// Adds `Δt f_I / (ρ Ω_I)` to `velocity[I]` for every particle, `f` the
    /// penalty force at the mid-step displacement `u + Δt/2 v` (`u`, `v` at
    /// the start of the step; see the module docs). With the trapezoidal
    /// displacement update of the solver this is the velocity-Verlet
    /// pairing, whose amplification has unit determinant: the force at `u`
    /// alone would grow every penalty mode by `sqrt(1 + ω²Δt²/2)` per step.
    /// Allocates nothing.
    pub fn accelerate(
        &mut self,
        u: &[SVector<T, D>],
        v: &[SVector<T, D>],
        volumes: &[T],
        density: T,
        dt: T,
        velocity: &mut [SVector<T, D>],
    ) {
        let half = dt * T::of(0.5);
        let mut mid = std::mem::take(&mut self.mid);
        mid.par_iter_mut()
            .enumerate()
            .with_min_len(512)
            .for_each(|(i, m)| *m = u[i] + v[i] * half);
        self.gradients(&mid);
        let u = &mid;
        let (off, nb, w, sep, g) = (
            &self.offsets,
            &self.neighbours,
            &self.weights,
            &self.separations,
            &self.gradient,
        );
        let two = T::of(2.0);
        velocity
            .par_iter_mut()
            .enumerate()
            .with_min_len(256)
            .for_each(|(i, v)| {
                let mut f = SVector::<T, D>::zeros();
                for k in off[i]..off[i + 1] {
                    let j = nb[k] as usize;
                    f += ((u[j] - u[i]) * two - (g[i] + g[j]) * sep[k]) * w[k];
                }
                *v += f * (dt / (density * volumes[i]));
            });
        self.mid = mid;
    }

    /// The stored energy `Φ(u)` (J per unit thickness in 2D). Uses the
    /// gradients of the last [`Hourglass::accelerate`] call if `fresh` is
    /// false; recomputes them otherwise.
    pub fn energy(&mut self, u: &[SVector<T, D>], fresh: bool) -> f64 {
        if fresh {
            self.gradients(u);
        }
        let (off, nb, w, sep, g) = (
            &self.offsets,
            &self.neighbours,
            &self.weights,
            &self.separations,
            &self.gradient,
        );
        crate::solver::det_sum(u.len(), |i| {
            let mut e = T::zero();
            for k in off[i]..off[i + 1] {
                let r = u[nb[k] as usize] - u[i] - g[i] * sep[k];
                e += w[k] * r.norm_squared();
            }
            (T::of(0.5) * e).to_f64()
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lattice(n: usize, jitter: f64) -> (Vec<SVector<f64, 2>>, Vec<f64>) {
        let dx = 1.0 / (n - 1) as f64;
        let mut p = Vec::new();
        for j in 0..n {
            for i in 0..n {
                let s = ((i * 7 + j * 13) % 11) as f64 / 11.0 - 0.5;
                p.push(SVector::<f64, 2>::new(
                    i as f64 * dx + jitter * dx * s,
                    j as f64 * dx - jitter * dx * s * 0.7,
                ));
            }
        }
        (p, vec![dx * dx; n * n])
    }

    #[test]
    fn no_force_and_no_energy_for_linear_fields() {
        let (p, vol) = lattice(9, 0.2);
        let mut hg = Hourglass::build(&p, &vol, 1e9, 0.1, 0.15, &SVector::repeat(1.0)).unwrap();
        let u: Vec<SVector<f64, 2>> = p
            .iter()
            .map(|x| {
                SVector::<f64, 2>::new(
                    1e-3 + 2e-3 * x[0] - 5e-4 * x[1],
                    -3e-4 + 7e-4 * x[0] + 1e-3 * x[1],
                )
            })
            .collect();
        let mut v = vec![SVector::<f64, 2>::zeros(); p.len()];
        hg.accelerate(
            &u,
            &vec![SVector::zeros(); u.len()],
            &vol,
            2000.0,
            1.0,
            &mut v,
        );
        let scale = 1e9 * 0.1 * 2e-3 / 2000.0;
        assert!(
            v.iter().all(|v| v.norm() < 1e-10 * scale),
            "{:?}",
            v.iter().map(|v| v.norm()).fold(0.0, f64::max)
        );
        assert!(hg.energy(&u, true).abs() < 1e-20);
    }

    #[test]
    fn force_is_minus_the_gradient_of_the_energy() {
        let (p, vol) = lattice(7, 0.25);
        let mut hg = Hourglass::build(&p, &vol, 1e9, 0.05, 0.2, &SVector::repeat(1.0)).unwrap();
        let u: Vec<SVector<f64, 2>> = p
            .iter()
            .enumerate()
            .map(|(i, x)| {
                SVector::<f64, 2>::new(
                    (3.0 * x[0] * x[1]).sin() * 1e-3,
                    if i % 2 == 0 { 1e-4 } else { -1e-4 },
                )
            })
            .collect();
        let mut v = vec![SVector::<f64, 2>::zeros(); p.len()];
        hg.accelerate(&u, &vec![SVector::zeros(); u.len()], &vol, 1.0, 1.0, &mut v);
        for m in [0usize, 10, 24, 48] {
            for c in 0..2 {
                let eps = 1e-9;
                let mut up = u.clone();
                up[m][c] += eps;
                let mut um = u.clone();
                um[m][c] -= eps;
                let d = (hg.energy(&up, true) - hg.energy(&um, true)) / (2.0 * eps);
                let f = v[m][c] * vol[m];
                assert!(
                    (f + d).abs() < 1e-5 * d.abs().max(1.0),
                    "particle {m} comp {c}: force {f} vs −dΦ/du {}",
                    -d
                );
            }
        }
    }

    #[test]
    fn the_checkerboard_is_resisted() {
        let (p, vol) = lattice(9, 0.0);
        let mut hg =
            Hourglass::build(&p, &vol, 1e9, 0.01, 1.0 / 8.0, &SVector::repeat(1.0)).unwrap();
        let u: Vec<SVector<f64, 2>> = (0..81)
            .map(|k| {
                let s = if (k % 9 + k / 9) % 2 == 0 { 1.0 } else { -1.0 };
                SVector::<f64, 2>::new(0.0, 1e-4 * s)
            })
            .collect();
        let mut v = vec![SVector::<f64, 2>::zeros(); p.len()];
        hg.accelerate(&u, &vec![SVector::zeros(); u.len()], &vol, 1.0, 1.0, &mut v);
        // an interior particle is pushed back against its displacement
        let c = 40;
        assert!(v[c][1] * u[c][1] < 0.0);
        assert!(hg.energy(&u, true) > 0.0);
    }
}
