//! Measuring the growth of the linear scheme: the per-step amplification of
//! its dominant mode, by power iteration.

use crate::setup::{Setup, SetupError};
use crate::solver::Solver;
use crate::state::State;
use tsph_kernels::Real;
use tsph_kernels::nalgebra::{Complex, DMatrix, Schur};
use tsph_materials::Sym3;

/// The homogeneous version of a setup: every prescribed velocity (also of
/// moving symmetry planes) and traction becomes zero and the material
/// elastic, so that one step is a linear map of the
/// state.
pub fn homogeneous<T: Real, const D: usize>(mut setup: Setup<T, D>) -> Setup<T, D> {
    setup.material.viscoplastic = None;
    for g in &mut setup.boundaries {
        for c in &mut g.conditions {
            *c = c.homogeneous();
        }
    }
    setup
}

/// The matrix of one step of the homogeneous linear scheme (see
/// [`homogeneous`]) acting on the state vector `x = (v, σ/Z)` of the real
/// particles, `Z = sqrt(ρE)` (the stress components the stress state
/// carries; particle-major order), extended by `u c/Δx` (`c` the wave
/// speed, `Δx` the spacing) when the hourglass control is on: the control's
/// force depends on the displacement, which is then part of the state.
/// Built column by column by stepping unit states, so its size is the
/// number of unknowns squared: for small lattices.
pub fn step_matrix<T: Real, const D: usize>(
    setup: Setup<T, D>,
) -> Result<DMatrix<f64>, SetupError> {
    let mut solver = Solver::new(homogeneous(setup))?;
    let n = solver.particles().real.len();
    let keep = crate::probe::carried_components(solver.stress_state());
    let m = solver.material();
    let z = T::of((m.elastic.youngs_modulus() * m.density).to_f64().sqrt());
    let with_u = solver.settings().hourglass > T::zero();
    // displacement scale: u c/Δx has velocity units
    let ul = solver.particles().spacing / solver.wave_speed();
    let ns = D + keep.len();
    let per = ns + if with_u { D } else { 0 };
    let nu = n * per;
    let mut a = DMatrix::<f64>::zeros(nu, nu);
    let unit = |k: usize| {
        let mut st = State::<T, D>::zeros(n);
        let (i, c) = (k / per, k % per);
        if c < D {
            st.velocity[i][c] = T::one();
        } else if c < ns {
            st.stress.set_component(i, keep[c - D], z);
        } else {
            st.displacement[i][c - ns] = ul;
        }
        st
    };
    for k in 0..nu {
        solver.set_state(unit(k));
        if solver.step().is_err() {
            // a unit state cannot blow up in one step unless Δt is absurd;
            // report it as an infinite column
            a.column_mut(k).fill(f64::INFINITY);
            continue;
        }
        let st = solver.state();
        for i in 0..n {
            for c in 0..per {
                a[(i * per + c, k)] = if c < D {
                    st.velocity[i][c].to_f64()
                } else if c < ns {
                    (st.stress.component(i, keep[c - D]) / z).to_f64()
                } else {
                    (st.displacement[i][c - ns] / ul).to_f64()
                };
            }
        }
    }
    Ok(a)
}

/// The size of [`step_matrix`] for the scene `solver` was built from: per
/// real particle its `D` velocity components, the stress components the
/// stress state carries and, when the hourglass control is on, its `D`
/// displacement components.
pub fn step_matrix_unknowns<T: Real, const D: usize>(solver: &Solver<T, D>) -> usize {
    let keep = crate::probe::carried_components(solver.stress_state()).len();
    let with_u = solver.settings().hourglass > T::zero();
    solver.particles().real.len() * (D + keep + if with_u { D } else { 0 })
}

/// The eigenvalues of a step matrix by the real Schur decomposition, with
/// an iteration cap (nalgebra's uncapped `complex_eigenvalues` can loop
/// forever on clustered eigenvalues, and does not converge at machine
/// epsilon; 1e-12 converges and gives the same radius as 1e-10 and 1e-13 on
/// the 2D blocks); `None` if it did not converge or the matrix is not finite.
pub fn eigenvalues(a: &DMatrix<f64>) -> Option<Vec<Complex<f64>>> {
    if a.iter().any(|x| !x.is_finite()) {
        return None;
    }
    let schur = Schur::try_new(a.clone(), 1e-12, 1000 * a.nrows().max(1))?;
    Some(schur.complex_eigenvalues().iter().copied().collect())
}

/// The spectral radius of [`step_matrix`]: the largest modulus of its
/// eigenvalues. Above 1 there is a growing mode; `f64::INFINITY` when the
/// step is not finite or the eigenvalues did not converge.
pub fn spectral_radius<T: Real, const D: usize>(setup: Setup<T, D>) -> Result<f64, SetupError> {
    let a = step_matrix(setup)?;
    Ok(eigenvalues(&a).map_or(f64::INFINITY, |ev| {
        ev.iter().map(|l| l.norm()).fold(0.0, f64::max)
    }))
}

/// Estimates the spectral radius of one step of the homogeneous linear
/// scheme (see [`homogeneous`]) by power iteration in the energy norm
/// `sqrt(kinetic + elastic)`: from a pseudo-random state (seeded, so
/// repeatable) it takes `iterations` steps, renormalising after each, and
/// returns `exp(mean log(‖x_{k+1}‖/‖x_k‖))` over the second half. A value
/// above 1 is a growing mode; for a stable, dissipative scheme it is below 1.
/// For large lattices, where [`spectral_radius`] is too expensive. The
/// estimate of a neutral mode is biased upwards by O(1/iterations) (the
/// energy norm of a rotating mode oscillates): compare runs of different
/// lengths before calling a result growth.
pub fn amplification<T: Real, const D: usize>(
    setup: Setup<T, D>,
    iterations: usize,
    seed: u64,
) -> Result<f64, SetupError> {
    let mut solver = Solver::new(homogeneous(setup))?;
    let n = solver.particles().real.len();
    let mut s = seed
        .wrapping_mul(2862933555777941757)
        .wrapping_add(3037000493);
    let mut rnd = || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        T::of(((s >> 11) as f64 / (1u64 << 53) as f64) - 0.5)
    };
    let m = solver.material();
    let scale = (m.elastic.youngs_modulus() * m.density).sqrt();
    let keep = crate::probe::carried_components(solver.stress_state());
    let mut st = State::<T, D>::zeros(n);
    for i in 0..n {
        for d in 0..D {
            st.velocity[i][d] = rnd();
        }
        let mut x = Sym3::<T>::zeros();
        for k in 0..6 {
            x[k] = rnd() * scale;
        }
        // keep only the stress components the stress state carries
        for k in 0..6 {
            if !keep.contains(&k) {
                x[k] = T::zero();
            }
        }
        st.stress.set(i, &x);
    }
    solver.set_state(st);
    let mut logs = Vec::with_capacity(iterations);
    for _ in 0..iterations {
        let e0 = solver.energy().kinetic + solver.energy().elastic;
        if solver.step().is_err() {
            return Ok(f64::INFINITY);
        }
        let e1 = solver.energy().kinetic + solver.energy().elastic;
        logs.push(0.5 * (e1 / e0).ln());
        let f = T::of((1.0 / e1).sqrt());
        let mut st = solver.state().clone();
        for v in &mut st.velocity {
            *v *= f;
        }
        for x in st.stress.slots_mut() {
            for c in x {
                *c *= f;
            }
        }
        solver.set_state(st);
    }
    let tail = &logs[iterations / 2..];
    Ok((tail.iter().sum::<f64>() / tail.len() as f64).exp())
}

/// The von Neumann analysis of the 1D elastic two-step scheme on a
/// uniform periodic lattice, built from the project's own operators: the
/// interior row of the real → virtual operator (corrected as `settings`
/// says, `h = settings.smoothing_length` in units of `Δx = 1`) gives the
/// symbols of the interpolation `a(θ) = Σ_J w_J cos(θ s_J)` and of the
/// gradient `i γ(θ) = Σ_J g_J e^{iθ s_J}` (`s_J` the source offsets, half
/// integers; the virtual → real rows are the same by symmetry). In the
/// variables `(v, σ/ρc)` one step of a Fourier mode of phase `θ` per `Δx`
/// is
///
/// ```text
/// M(θ) = [[1 − C²γ²/2, i C γ a], [i C γ a, 1 − C²γ²/2]],
/// |λ|² = (1 − C²γ²/2)² + C²γ²a²,
/// ```
///
/// so `|λ| ≤ 1` for every mode exactly when `C ≤ 2 √(1 − a²) / |γ|` at
/// every `θ`: the returned limit is the least of that over `samples`
/// phases in `(0, π]`, with the phase where it is reached (the
/// long waves, θ → 0, for every smoothing ratio measured: see
/// ARCHITECTURE.md, "Stability"). Below the limit every mode but the
/// uniform one is damped (`|λ| < 1` where `a < 1`). A support `κh` of more
/// than 1000 spacings (or not a positive number) is not analysed: the
/// error is [`tsph_kernels::OperatorError::NoNeighbours`].
pub fn von_neumann_courant_limit_1d(
    settings: &tsph_kernels::OperatorSettings<f64>,
    samples: usize,
) -> Result<(f64, f64), tsph_kernels::OperatorError> {
    use tsph_kernels::nalgebra::SVector;
    // a lattice long enough that its middle row does not see the ends; a
    // support wider than MAX_REACH spacings is not analysed
    const MAX_REACH: f64 = 1000.0;
    let span = settings.support_factor * settings.smoothing_length;
    if !(span > 0.0 && span <= MAX_REACH) {
        return Err(tsph_kernels::OperatorError::NoNeighbours {
            target: 0,
            position: vec![0.5],
            radius: span,
        });
    }
    let reach = span.ceil() as usize + 2;
    let n = 2 * reach + 2;
    let real: Vec<SVector<f64, 1>> = (0..n).map(|i| SVector::from([i as f64])).collect();
    let virt: Vec<SVector<f64, 1>> = (0..n - 1)
        .map(|i| SVector::from([i as f64 + 0.5]))
        .collect();
    let op = tsph_kernels::Operator::build(&real, &vec![1.0; n], &virt, settings)?;
    let mid = reach;
    let row = op.row(mid);
    let x0 = virt[mid][0];
    let mut best = (f64::INFINITY, std::f64::consts::PI);
    for k in 1..=samples.max(1) {
        let th = std::f64::consts::PI * k as f64 / samples.max(1) as f64;
        let (mut a, mut g) = (0.0, 0.0);
        for j in 0..row.len() {
            let s = real[row.source(j)][0] - x0;
            a += row.weights[j] * (th * s).cos();
            // Σ g e^{iθs} = Σ g cos + i Σ g sin: the cosine part vanishes
            // for the odd gradient weights of a symmetric row
            g += row.gradients[j][0] * (th * s).sin();
        }
        if g.abs() > 1e-14 {
            let c = 2.0 * (1.0 - a * a).max(0.0).sqrt() / g.abs();
            if c < best.0 {
                best = (c, th);
            }
        }
    }
    Ok(best)
}

/// The von Neumann limit of a scene's operators `os` on a lattice of
/// smallest spacing `spacing` (m): [`von_neumann_courant_limit`] at
/// `h/Δx`, with the scene's support factor, correction, stretch and
/// kernel, on 1000 wavenumbers in 1D, 48² in 2D and 12³ in 3D (each with
/// the ring of long waves, where the limit is reached: a few ms in debug).
/// What `Solver::new` refuses a scene above and `tsph check` prints.
pub fn scene_courant_limit<T: Real, const D: usize>(
    os: &tsph_kernels::OperatorSettings<T>,
    spacing: T,
) -> Result<CourantLimit, tsph_kernels::OperatorError> {
    let unit = tsph_kernels::OperatorSettings {
        smoothing_length: (os.smoothing_length / spacing).to_f64(),
        support_factor: os.support_factor.to_f64(),
        correction: os.correction,
        stretch: os.stretch.map(|s| s.to_f64()),
        kernel: os.kernel,
        snap: None,
    };
    von_neumann_courant_limit::<D>(&unit, [1000, 48, 12][D - 1])
}

/// The result of [`von_neumann_courant_limit`].
#[derive(Clone, Debug, PartialEq)]
pub struct CourantLimit {
    /// The largest stable Courant number `c Δt / Δx` (`c` the fastest
    /// elastic wave speed of the stress state, `Δx` the smallest spacing).
    pub courant: f64,
    /// The wavenumber (radians per smallest spacing, one entry per axis)
    /// of the mode that reaches it.
    pub wavenumber: Vec<f64>,
    /// The largest departure of the two rows' symbols from those of a
    /// centro-symmetric row (`|Im a|`, `|Re G|`) and from each other
    /// (`|G_rv − G_vr|`), over the modes: the closed form holds when it is
    /// at round-off (it is, on every uniform lattice: see the tests).
    pub asymmetry: f64,
}

/// The von Neumann analysis of the elastic two-step scheme in `D`
/// dimensions on a uniform periodic lattice (spacings `Δx · stretch_d`,
/// `Δx = 1`), built from the project's own operators: the middle rows of the
/// real → virtual and virtual → real operators of a lattice long enough
/// that they do not see its ends give the symbols of the interpolation
/// `a(k) = Σ_J w_J e^{i k·s_J}` and of the gradient
/// `G(k) = Σ_J g_J e^{i k·s_J} = i g(k)` (`s_J` the source offsets; on a
/// centro-symmetric row `a` and `g` are real, and both rows have the same
/// symbols). A mode `(v, σ) e^{i k·x}` then steps as
/// `M = I + Δt L (a I + Δt/2 L)` with `L = i A(g)`, `A(g)` the acoustic
/// operator of the stress state in the direction `g`, whose eigenvalues
/// are `±c_m |g|` for each wave speed `c_m ≤ c`. Each eigenvalue of `M` is
/// that of the 1D scheme with `γ = c_m |g| / c`,
///
/// ```text
/// |λ|² = (1 − C_m²|g|²/2)² + C_m²|g|² a²,   C_m = C c_m / c,
/// ```
///
/// so every mode is stable exactly when `C ≤ 2 √(1 − a²) / |g|` at every
/// `k` (the fastest wave binds; the material only enters through `c`).
/// Returned: the least of that over a grid of `samples` wavenumbers per
/// axis in `[0, π]ᴰ` (the symbols are even in each component on a
/// lattice symmetric about each axis) and over a ring of long waves
/// (`|k| = π/1000`, `samples` directions), where the limit of the 1D
/// scheme is reached (ARCHITECTURE.md, "Stability"). In 1D with
/// `samples = 1000` this is [`von_neumann_courant_limit_1d`]. A support of
/// more than 1000 spacings is not analysed (see there).
pub fn von_neumann_courant_limit<const D: usize>(
    settings: &tsph_kernels::OperatorSettings<f64>,
    samples: usize,
) -> Result<CourantLimit, tsph_kernels::OperatorError> {
    use std::f64::consts::PI;
    use tsph_kernels::nalgebra::SVector;
    const MAX_REACH: f64 = 1000.0;
    let samples = samples.max(1);
    let stretch: [f64; D] = std::array::from_fn(|d| settings.stretch[d]);
    let span = settings.support_factor * settings.smoothing_length;
    let widest = stretch.iter().fold(1.0f64, |m, &s| m.max(s));
    if !(span > 0.0 && span * widest <= MAX_REACH) {
        return Err(tsph_kernels::OperatorError::NoNeighbours {
            target: 0,
            position: vec![0.5; D],
            radius: span,
        });
    }
    // per axis: enough lattice points that the middle rows see no end
    // (the kernel is stretched like the lattice: `span` spacings per axis)
    let reach: [usize; D] = [span.ceil() as usize + 2; D];
    let n: [usize; D] = std::array::from_fn(|d| 2 * reach[d] + 2);
    let lattice = |shift: f64, count: [usize; D]| -> Vec<SVector<f64, D>> {
        let total: usize = count.iter().product();
        (0..total)
            .map(|mut flat| {
                SVector::<f64, D>::from_fn(|d, _| {
                    let i = flat % count[d];
                    flat /= count[d];
                    (i as f64 + shift) * stretch[d]
                })
            })
            .collect()
    };
    let real = lattice(0.0, n);
    let virt = lattice(0.5, n.map(|c| c - 1));
    let middle = |count: [usize; D]| {
        let mut flat = 0;
        for d in (0..D).rev() {
            flat = flat * count[d] + reach[d];
        }
        flat
    };
    let (vm, rm) = (middle(n.map(|c| c - 1)), middle(n));
    // (offset, weight, gradient) of each source of the middle target's row
    // (only that target is built: those near the lattice's ends may see too
    // few sources for the correction)
    type Entry<const D: usize> = (SVector<f64, D>, f64, SVector<f64, D>);
    let row_of = |target: SVector<f64, D>,
                  src: &[SVector<f64, D>]|
     -> Result<Vec<Entry<D>>, tsph_kernels::OperatorError> {
        let op = tsph_kernels::Operator::build(src, &vec![1.0; src.len()], &[target], settings)?;
        let row = op.row(0);
        Ok((0..row.len())
            .map(|j| {
                (
                    src[row.source(j)] - target,
                    row.weights[j],
                    row.gradients[j],
                )
            })
            .collect())
    };
    let rv = row_of(virt[vm], &real)?;
    let vr = row_of(real[rm], &virt)?;
    // (Re a, Im a, g = Im G, Re G) of a row at wavenumber k
    let symbol = |row: &[Entry<D>], k: &SVector<f64, D>| {
        let (mut ar, mut ai) = (0.0, 0.0);
        let (mut gi, mut gr) = (SVector::<f64, D>::zeros(), SVector::<f64, D>::zeros());
        for (s, w, g) in row {
            let (sn, cs) = k.dot(s).sin_cos();
            ar += w * cs;
            ai += w * sn;
            gr += g * cs;
            gi += g * sn;
        }
        (ar, ai, gi, gr)
    };
    let mut best = CourantLimit {
        courant: f64::INFINITY,
        wavenumber: vec![PI; D],
        asymmetry: 0.0,
    };
    let mut visit = |k: SVector<f64, D>| {
        let (a, ai, g, gr) = symbol(&rv, &k);
        let (_, _, g2, gr2) = symbol(&vr, &k);
        let asym = ai.abs().max(gr.amax()).max(gr2.amax()).max((g - g2).amax());
        best.asymmetry = best.asymmetry.max(asym);
        let gn = g.norm();
        if gn > 1e-14 {
            let c = 2.0 * (1.0 - a * a).max(0.0).sqrt() / gn;
            if c < best.courant {
                best.courant = c;
                best.wavenumber = k.iter().copied().collect();
            }
        }
    };
    // the grid over [0, π]ᴰ (per smallest spacing: π / stretch_d is the
    // Nyquist wavenumber of axis d), without k = 0
    let points = (samples + 1).pow(D as u32);
    for flat in 1..points {
        let mut f = flat;
        let k = SVector::<f64, D>::from_fn(|d, _| {
            let i = f % (samples + 1);
            f /= samples + 1;
            PI * i as f64 / (samples as f64 * stretch[d])
        });
        visit(k);
    }
    // the long waves: |k| = π/1000 in `samples` directions of the first
    // quadrant / octant (spherical angles on a grid)
    let long = PI / 1000.0;
    let dirs = if D == 1 { 1 } else { samples };
    for flat in 0..dirs.pow(D as u32 - 1) {
        let mut f = flat;
        let angles: Vec<f64> = (0..D - 1)
            .map(|_| {
                let i = f % dirs;
                f /= dirs;
                0.5 * PI * i as f64 / (dirs.max(2) - 1) as f64
            })
            .collect();
        // hyperspherical coordinates: x_0 = cos φ_0, x_1 = sin φ_0 cos φ_1, ...
        let mut dir = SVector::<f64, D>::zeros();
        let mut rest = 1.0;
        for d in 0..D {
            if d + 1 < D {
                dir[d] = rest * angles[d].cos();
                rest *= angles[d].sin();
            } else {
                dir[d] = rest;
            }
        }
        visit(dir * long);
    }
    Ok(best)
}
