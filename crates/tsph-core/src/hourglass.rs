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
//! real particles, with a quadratic instead of a linear fit: `P_I` is the
//! weighted least-squares fit of `u_J − u_I` over the neighbours of `I` by a
//! polynomial in `X_IJ` with linear and quadratic terms and no constant, the
//! part of `u` it does not explain is `e_IJ = u_J − u_I − P_I(X_IJ)`, and
//! the stored energy
//!
//! ```text
//! Φ = ½ Σ_I Σ_J w_IJ |e_IJ|²,   w_IJ = α E Ω_I Ω_J W(X_IJ; 1.5 h) / |X_IJ|²
//! ```
//!
//! (α dimensionless, E Young's modulus, the kernel stretched like the
//! operators' and widened to 3h so that a corner particle has enough
//! neighbours for the fit) gives each particle the force
//!
//! ```text
//! f_I = −∂Φ/∂u_I = Σ_J w_IJ (e_IJ − e_JI).
//! ```
//!
//! Because `P_I` is the least-squares fit with the same weights, `∂Φ/∂P_I =
//! 0` and the force is exactly the gradient of `Φ` (tested by finite
//! differences): the control is conservative (its energy enters the account
//! as `hourglass`), it is symmetric in each pair (momentum is conserved),
//! and it vanishes for every quadratic displacement field, so rigid motions,
//! uniform strains and uniform curvatures (pure bending) are untouched. Ganzenmüller's
//! linear fit penalises a beam's curvature at the lattice
//! scale and stiffened the 21-column cantilever by ≈ 12 α (Δx/b)² (7.5 % at
//! α = 1e-3); with the quadratic fit a smooth answer changes by `O(α Δx²
//! ∂³u)` only. The checkerboard is not quadratic and is resisted with a
//! stiffness `∝ α E`.
//!
//! In 2D the control is assembled at the build into one linear operator
//! on the displacement: `Φ` is quadratic in `u` with constant weights and
//! one fit per component, so `Φ = ½ Σ_d u_dᵀ K u_d` with a scalar matrix
//! `K` whose rows reach the partners of a particle's partners, and the
//! step's force is `f_I = Σ_{K≠I} c_IK (u_K − u_I)` (`c = −K`), one
//! multiply-add per column instead of a fit and a sweep per pair. Its rows
//! are built from separations snapped to the lattice pitch, so that the
//! interior rows of a lattice are the same bits and stored once. It is the
//! pair form's force to rounding (tested); 3D keeps the pair form, whose
//! assembled rows (about 1,500 columns) would not fit in memory near the
//! sides.

use rayon::prelude::*;
use tsph_kernels::nalgebra::SVector;
use tsph_kernels::{CellList, CubicBSpline, Real, is_run, same_bits, snapped};

/// The targets the assembled control sums at a time where their rows form
/// a run ([`crate::scheme::CONTROL_LANES`]): in 256-bit vectors (the
/// portable and AVX2 copies of [`Hourglass::accelerate`]).
const NARROW: usize = crate::scheme::CONTROL_LANES;
/// The targets the AVX-512F copy of [`Hourglass::accelerate`] sums at a
/// time, in hand-written 512-bit vectors in 2D double precision
/// ([`crate::scheme::wide_control`]: the rows' sums and their `u_I` in
/// eight registers each), and in a chunk that is not one run, runs of
/// [`MIDDLE`] and then of [`NARROW`] rows. The sweep's additions (a
/// subtraction and a sum per column and row) and its loads are what
/// limit it; a wider run reads each column's value once for more rows.
const WIDE: usize = 4 * NARROW;
/// See [`WIDE`].
const MIDDLE: usize = 2 * NARROW;

/// Size of the fitted basis: `D` linear and `D(D+1)/2` quadratic terms.
const fn basis_len(d: usize) -> usize {
    d + d * (d + 1) / 2
}

/// The basis `φ(ξ)`: `ξ_a`, then `ξ_a ξ_b` for `a ≤ b` (first
/// `basis_len(D)` entries used).
fn basis<T: Real, const D: usize>(xi: &SVector<T, D>) -> [T; 9] {
    let mut out = [T::zero(); 9];
    let mut k = 0;
    for a in 0..D {
        out[k] = xi[a];
        k += 1;
    }
    for a in 0..D {
        for b in a..D {
            out[k] = xi[a] * xi[b];
            k += 1;
        }
    }
    out
}

/// `φ(ξ_IJ)` from `ξ_J` and `ξ_I`, `ξ_IJ = ξ_J − ξ_I` with `ξ = X̃ / h` the stretched reference
/// positions in units of the fit's smoothing length (`unit`): the one
/// expression of the moments' build and of the step, so that both get the
/// same bits. The positions are divided by `h` once, at the build, not per
/// pair: `(X̃_J − X̃_I) / h` per pair was `2D` divisions per pair and step
/// (the fit and the sweep each recompute the basis), most of the control's
/// time.
#[inline]
fn pair_basis<T: Real, const D: usize>(xj: &SVector<T, D>, xi: &SVector<T, D>) -> [T; 9] {
    basis::<T, D>(&(xj - xi))
}

/// The neighbour search of the control's fit: the positions divided by
/// the stretch, the kernel of smoothing length `1.5 h` (support 3h: a
/// corner particle of a lattice at h = Δx then has 8 neighbours in 2D,
/// enough for the 5 terms of the fit) and a cell list of that reach.
struct Search<T: Real, const D: usize> {
    /// The fit's smoothing length `1.5 h` (m).
    h: T,
    kernel: CubicBSpline<T, D>,
    scaled: Vec<SVector<T, D>>,
    radius: T,
    grid: CellList<T, D>,
}

impl<T: Real, const D: usize> Search<T, D> {
    fn new(positions: &[SVector<T, D>], h: T, stretch: &SVector<T, D>) -> Self {
        let h = h * T::of(1.5);
        let kernel = CubicBSpline::<T, D>::new(h);
        let scaled: Vec<SVector<T, D>> =
            positions.iter().map(|x| x.component_div(stretch)).collect();
        let radius = T::of(2.0) * h;
        let grid = CellList::new(&scaled, radius);
        Self {
            h,
            kernel,
            scaled,
            radius,
            grid,
        }
    }

    /// The particles `own` (one flag per particle) and every particle one
    /// of them pairs with.
    fn fit_of(&self, own: &[bool]) -> Vec<bool> {
        assert_eq!(own.len(), self.scaled.len(), "one flag per particle");
        let mut fit = own.to_vec();
        for i in (0..own.len()).filter(|&i| own[i]) {
            for j in self.pairs(i) {
                fit[j as usize] = true;
            }
        }
        fit
    }

    /// The particles `i` pairs with, increasing: those of non-zero weight
    /// other than itself.
    fn pairs(&self, i: usize) -> Vec<u32> {
        let (scaled, xi) = (&self.scaled, &self.scaled[i]);
        let mut nb = Vec::new();
        self.grid.within(xi, self.radius, &mut nb);
        nb.retain(|&j| {
            j as usize != i && self.kernel.value((scaled[j as usize] - xi).norm()) > T::zero()
        });
        nb
    }
}

/// What the penalty is built from: the real particles in their
/// reference configuration and the control's parameters.
#[derive(Clone, Copy, Debug)]
pub struct Body<'a, T, const D: usize> {
    /// The reference positions (m).
    pub positions: &'a [SVector<T, D>],
    /// The volumes `Ω` (m² per unit thickness in 2D, m³ in 3D).
    pub volumes: &'a [T],
    /// Young's modulus `E` (Pa).
    pub youngs_modulus: T,
    /// The strength `α` (dimensionless; the scene's
    /// `discretisation.hourglass`).
    pub alpha: T,
    /// The operators' smoothing length `h` (m); the fit's is `1.5 h`.
    pub h: T,
    /// The kernel's stretch per axis, as the operators' (dimensionless).
    pub stretch: &'a SVector<T, D>,
    /// The lattice spacing per axis (m) that the 2D assembly snaps
    /// separations to; any positive value for an irregular set (a
    /// separation then moves by no more than a few units in the last
    /// place).
    pub pitch: &'a SVector<T, D>,
}

/// The hourglass penalty on the real particles, built once from the
/// reference configuration.
#[derive(Clone, Debug)]
pub struct Hourglass<T, const D: usize> {
    /// The first particle of the window the per-particle arrays below
    /// cover: particles `base..base + pattern.len()`, the built rows and
    /// every partner they read (every particle on one rank). A rank of a
    /// distributed run builds the rows of its fit ([`Hourglass::build_for`])
    /// and keeps only their window: on slabs along a lattice's slowest
    /// axis its block and halo, instead of 160 B per particle of the whole
    /// body in 2D. Local index `k` is particle `base + k`.
    base: usize,
    /// Per particle of the window: the index of its row's pattern,
    /// `u32::MAX` for a row [`Hourglass::build_for`] did not build (all of
    /// them are built on one rank; a rank of a distributed run builds its
    /// fit's).
    pattern: Vec<u32>,
    /// Per particle of the window: its row's first (smallest) partner, a
    /// local index.
    first: Vec<u32>,
    /// Pattern `p` is entries `starts[p]..starts[p + 1]` of `relative`
    /// and `weights`, and the `q × q` entries from `p q²` of
    /// `moment_inverse`. Rows whose partners relative to the first, pair
    /// weights and moment inverses are the same bits share one pattern
    /// ([`tsph_kernels::RowInterner`]), as the operators' do: on a
    /// lattice the interior rows come out bitwise equal, and the control's
    /// rows were most of a viscoplastic run's memory (36 pairs of 12 B and
    /// a 25-float inverse per particle in 2D, 632 B of 1161 at 10⁶).
    starts: Vec<usize>,
    /// Partners relative to the row's first.
    relative: Vec<u32>,
    /// `w_IJ` (N/m per unit thickness in 2D, N/m in 3D).
    weights: Vec<T>,
    /// `(Σ_J w_IJ φ φᵀ)⁻¹` per pattern (`q × q`, row-major).
    moment_inverse: Vec<T>,
    /// The reference positions divided by the stretch per axis and by the
    /// fit's smoothing length `1.5 h` (dimensionless), from which each
    /// pair's `ξ_IJ` and `φ(ξ_IJ)` are recomputed where they are used
    /// ([`pair_basis`], with `ξ_I` read once per row): stored per pair they were `basis_len(D)` floats
    /// (40 B in 2D, 72 B in 3D) read twice a step, four fifths of the
    /// control's traffic and 1.6 GB at 10⁶ particles in 2D; recomputed from
    /// the same operands in the same order they are the same bits.
    unit: Vec<SVector<T, D>>,
    /// Per particle of the window: `g_I = Σ_J w_IJ φ(ξ_IJ)` (`q` values),
    /// from which the sweep takes its own fit's part of the force once per
    /// row, `C_Iᵀ g_I`, instead of once per pair
    /// ([`Hourglass::accelerate`]).
    /// Zero for a row not built.
    basis_sum: Vec<T>,
    /// Scratch: the fitted coefficients per particle of the window
    /// (`q × D`).
    coef: Vec<T>,
    /// Scratch of the pair form: the mid-step displacement over the window.
    mid: Vec<SVector<T, D>>,
    /// Scratch of the assembled control ([`Stencil`]): the mid-step
    /// displacement over the window, component by component (`D` values per
    /// particle), which its sweep reads as one flat run per column.
    flat: Vec<T>,
    /// In 2D the control assembled into one operator on the displacement
    /// ([`Stencil`]); the step and the stored energy then read it alone
    /// and the per-pair fit data above (weights, moment inverses, scaled
    /// positions, basis sums, coefficients) are not kept: the fit rows'
    /// partners stay for [`Hourglass::pairs_of`].
    stencil: Option<Stencil<T>>,
}

/// The control of the real particles `own` assembled into a linear
/// operator on the displacement (2D). `Φ` is quadratic in `u` with
/// constant weights and one fit per component, so `Φ = ½ Σ_d u_dᵀ K u_d`
/// with one scalar matrix `K = Σ_R L_Rᵀ S_R L_R` summed over the fit rows
/// `R`: `L_R` takes `u` to the differences `δ_J = u_J − u_R` over the
/// row's partners and `S_R = W − (W B) M⁻¹ (W B)ᵀ` (weights `W`, basis
/// rows `B`, moments `M = Bᵀ W B`) is the residual's energy, `Φ_R = ½ δᵀ
/// S_R δ`. `K` has zero row sums (a translation has no residual), so the
/// force is `f_I = −(K u)_I = Σ_{K≠I} c_IK (u_K − u_I)` with `c_IK =
/// −K_IK`, and `Φ = ¼ Σ_I Σ_K c_IK |u_K − u_I|²`; both in differences, so
/// that a rigid translation gives exactly nothing. A row reads the
/// partners of its partners (about 160 in 2D at the fit's 3h support
/// against its 36 pairs), but its one multiply-add per column replaces
/// the pair form's fit and sweep (about 40 operations per pair), and on a
/// lattice the interior rows come out the same bits
/// ([`snapped`]) and are stored once. Not used in 3D: a row there reads
/// about 1,500 columns and the rows near a side, a third of a 10⁶
/// column's, would each be stored.
#[derive(Clone, Debug)]
struct Stencil<T> {
    /// Per particle of the window: its row's pattern, `u32::MAX` for a
    /// particle that is not a target.
    pattern: Vec<u32>,
    /// Per particle of the window: its row's first (smallest) column, a
    /// local index.
    first: Vec<u32>,
    /// Pattern `p` is entries `starts[p]..starts[p + 1]` of `columns`
    /// and `values`.
    starts: Vec<usize>,
    /// Columns relative to the row's first.
    columns: Vec<u32>,
    /// `c_IK = −K_IK` (N/m per unit thickness).
    values: Vec<T>,
}

/// What the assembly ([`Hourglass::assemble`]) takes from each fit row
/// pattern, per entry `J` (aligned with the pattern's partners): `w_J φ_J`
/// and `y_J = M⁻¹ w_J φ_J` (`q` values each) and `σ_J = w_J − g · y_J`,
/// the column sums of `S_R` (`g = Σ_J w_J φ_J`). Dropped after the build.
struct Parts<T> {
    wphi: Vec<T>,
    y: Vec<T>,
    sigma: Vec<T>,
}

impl<T: Real> Parts<T> {
    /// The parts of a new pattern with weights `w`, basis values `phis`
    /// (`q` per pair), moment inverse `minv` and basis sum `g`.
    fn add(&mut self, q: usize, w: &[T], phis: &[T], minv: &[T], g: &[T; 9]) {
        for (k, &wk) in w.iter().enumerate() {
            let mut wphi = [T::zero(); 9];
            for a in 0..q {
                wphi[a] = wk * phis[k * q + a];
            }
            let mut s = wk;
            for a in 0..q {
                let mut y = T::zero();
                for b in 0..q {
                    y += minv[a * q + b] * wphi[b];
                }
                self.y.push(y);
                s -= g[a] * y;
            }
            self.wphi.extend_from_slice(&wphi[..q]);
            self.sigma.push(s);
        }
    }
}

impl<T: Real> Stencil<T> {
    /// The forces `f_I = Σ_K c_IK (u_K − u_I)` on the `B` rows of local
    /// indices `k0..k0 + B` when they form a run (one pattern, consecutive
    /// firsts; `B = 1`: any built row) at the displacement `u` over the
    /// window; `None` otherwise. Each lane sums its columns in its row's
    /// order, so a run gives each row the bits it gives alone.
    #[inline(always)]
    fn forces<const D: usize, const B: usize>(
        &self,
        u: &[T],
        k0: usize,
    ) -> Option<[SVector<T, D>; B]> {
        let (first, entries) = self.run_row::<B>(k0)?;
        let ui = &u[k0 * D..(k0 + B) * D];
        let (cols, c) = (&self.columns[entries.clone()], &self.values[entries]);
        // The `B × D` sums of a column are one flat run of components, which
        // the compiler packs into full-width vectors (summed lane by lane as
        // `SVector`s, each lane was one vector of `D` components: half the
        // width of AVX2 in 2D).
        let mut f = [[T::zero(); D]; B];
        let acc = f.as_flattened_mut();
        for (&k, &ck) in cols.iter().zip(c) {
            let k = first + k as usize;
            let uk = &u[k * D..(k + B) * D];
            for ((a, &x), &y) in acc.iter_mut().zip(uk).zip(ui) {
                *a += (x - y) * ck;
            }
        }
        Some(f.map(SVector::from))
    }

    /// The stored energies `¼ Σ_K c_IK |u_K − u_I|²` of the `B` rows of
    /// local indices `k0..k0 + B` when they form a run (as
    /// [`Self::forces`]; `B = 1`: any built row) at the displacement `u`
    /// over the window; `None` otherwise. Each lane sums its columns in
    /// its row's order, so a run gives each row the bits it gives alone;
    /// the lanes' sums are independent chains, where one row's is a chain
    /// of as many dependent additions as it has columns.
    #[inline(always)]
    fn energies<const D: usize, const B: usize>(
        &self,
        u: &[SVector<T, D>],
        k0: usize,
    ) -> Option<[T; B]> {
        let (first, entries) = self.run_row::<B>(k0)?;
        let (cols, c) = (&self.columns[entries.clone()], &self.values[entries]);
        let ui: &[SVector<T, D>; B] = u[k0..k0 + B].try_into().ok()?;
        let mut e = [T::zero(); B];
        for (&k, &ck) in cols.iter().zip(c) {
            let k = first + k as usize;
            let uk: &[SVector<T, D>; B] = u[k..k + B].try_into().ok()?;
            for ((e, x), y) in e.iter_mut().zip(uk).zip(ui) {
                *e += ck * (x - y).norm_squared();
            }
        }
        Some(e.map(|e| T::of(0.25) * e))
    }

    /// The row of the `B` rows of local indices `k0..k0 + B` where they
    /// form a run (one pattern, consecutive firsts; `B = 1`: any built
    /// row), as [`Self::row`] gives it for the first; `None` otherwise.
    #[inline(always)]
    fn run_row<const B: usize>(&self, k0: usize) -> Option<(usize, std::ops::Range<usize>)> {
        let p = self.pattern.get(k0..k0 + B)?;
        if !is_run(p, &self.first[k0..k0 + B]) {
            return None;
        }
        self.row(k0)
    }

    /// The row of the particle of local index `k`: its first column (a
    /// local index) and the range of its pattern's entries; `None` for a
    /// particle that is not a target.
    #[inline]
    fn row(&self, k: usize) -> Option<(usize, std::ops::Range<usize>)> {
        patterned_row(&self.pattern, &self.first, &self.starts, k).map(|(f, e, _)| (f, e))
    }

    /// The bytes of its rows: per particle a pattern and a first column,
    /// per pattern its start, columns and values.
    fn bytes(&self) -> usize {
        use std::mem::size_of_val;
        size_of_val(self.pattern.as_slice())
            + size_of_val(self.first.as_slice())
            + size_of_val(self.starts.as_slice())
            + size_of_val(self.columns.as_slice())
            + size_of_val(self.values.as_slice())
    }
}

/// The assembled control and the flat mid-step displacement as the
/// double-precision 2D arrays they are, for the AVX-512F copy's runs
/// ([`crate::scheme::wide_control`]).
#[derive(Clone, Copy)]
struct WideControl<'a> {
    stencil: &'a Stencil<f64>,
    u: &'a [f64],
}

impl<'a> WideControl<'a> {
    /// The views of a 2D control in double precision; `None` otherwise.
    /// `flat` is the vector, not a slice: a slice, unsized, has no
    /// [`std::any::Any`] to downcast.
    #[allow(clippy::ptr_arg)]
    fn of<T: Real, const D: usize>(
        stencil: Option<&'a Stencil<T>>,
        flat: &'a Vec<T>,
    ) -> Option<Self> {
        use std::any::Any;
        if D != 2 {
            return None;
        }
        Some(Self {
            stencil: (stencil? as &dyn Any).downcast_ref::<Stencil<f64>>()?,
            u: (flat as &dyn Any).downcast_ref::<Vec<f64>>()?,
        })
    }

    /// [`Stencil::forces`] of a run of `B` rows from local index `k0` in
    /// 512-bit vectors, the same bits; `None` where they form no run or
    /// the CPU has no AVX-512F.
    #[inline(always)]
    fn forces<const B: usize>(&self, k0: usize) -> Option<[[f64; 2]; B]> {
        let (cols, c, first) = self.run::<B>(k0)?;
        crate::scheme::wide_control::<B>(self.u, cols, c, first, k0)
    }

    /// The columns, values and first column of the run of `B` rows from
    /// local index `k0` ([`Stencil::run_row`]).
    #[inline(always)]
    fn run<const B: usize>(&self, k0: usize) -> Option<(&'a [u32], &'a [f64], usize)> {
        let st = self.stencil;
        let (first, entries) = st.run_row::<B>(k0)?;
        Some((&st.columns[entries.clone()], &st.values[entries], first))
    }

    /// The views of a 2D control in double precision at the displacement
    /// `u` as stored (a vector: see [`Self::of`]), `u` over the window
    /// from `base`; `None` otherwise.
    #[allow(clippy::ptr_arg)]
    fn at<T: Real, const D: usize>(
        stencil: Option<&'a Stencil<T>>,
        u: &'a Vec<SVector<T, D>>,
        window: std::ops::Range<usize>,
    ) -> Option<Self> {
        use std::any::Any;
        let u = (u as &dyn Any).downcast_ref::<Vec<SVector<f64, 2>>>()?;
        let flat: &[f64] = bytemuck::cast_slice(u.get(window)?);
        Some(Self {
            stencil: (stencil? as &dyn Any).downcast_ref::<Stencil<f64>>()?,
            u: flat,
        })
    }

    /// [`Stencil::energies`] of a run of `B` rows from local index `k0`
    /// in 512-bit vectors, the same bits; `None` where they form no run
    /// or the CPU has no AVX-512F.
    #[inline(always)]
    fn energies<const B: usize>(&self, k0: usize) -> Option<[f64; B]> {
        let (cols, c, first) = self.run::<B>(k0)?;
        crate::scheme::wide_control_energy::<B>(self.u, cols, c, first, k0)
    }
}

/// Row `k` of rows stored by pattern (the fit's and the assembled ones):
/// its first partner or column, the range of its pattern's entries
/// (`starts[p]..starts[p + 1]`) and its pattern `p`; `None` for pattern
/// `u32::MAX`, a row not built.
#[inline]
fn patterned_row(
    pattern: &[u32],
    first: &[u32],
    starts: &[usize],
    k: usize,
) -> Option<(usize, std::ops::Range<usize>, usize)> {
    let p = pattern[k];
    (p != u32::MAX).then(|| {
        let p = p as usize;
        (first[k] as usize, starts[p]..starts[p + 1], p)
    })
}

impl<T: Real, const D: usize> Hourglass<T, D> {
    const Q: usize = basis_len(D);

    /// Builds the penalty of `body` ([`Body`]). `None` when a particle has
    /// too few neighbours for the quadratic fit.
    pub fn build(body: &Body<'_, T, D>) -> Option<Self> {
        Self::build_for(body, None)
    }

    /// [`Hourglass::build`] of the fit of the particles `own` only
    /// (`own[i]` for particle `i`; every particle with `None`): the rows
    /// of those particles and of every particle one of them pairs with,
    /// the rows a rank of a distributed run owning `own` reads. The other
    /// particles have no pairs and no moments, and each built row is
    /// [`Hourglass::build`]'s, bit for bit. `None` when a built row has too
    /// few neighbours for the fit. In 2D the rows of `own` are assembled
    /// (see the module docs).
    ///
    /// # Panics
    /// When `own` is not one flag per particle.
    pub fn build_for(body: &Body<'_, T, D>, own: Option<&[bool]>) -> Option<Self> {
        Self::build_with(body, own, D == 2)
    }

    /// [`Hourglass::build_for`], assembled or in pairs as `assembled` says
    /// (the tests compare the two).
    fn build_with(body: &Body<'_, T, D>, own: Option<&[bool]>, assembled: bool) -> Option<Self> {
        let Body {
            positions,
            volumes,
            youngs_modulus,
            alpha,
            h,
            stretch,
            pitch,
        } = *body;
        let q = Self::Q;
        let search = Search::new(positions, h, stretch);
        let fit = own.map(|own| search.fit_of(own));
        let (kernel, scaled) = (&search.kernel, &search.scaled);
        let h = search.h;
        // the pair form recomputes each pair's basis from these in the step
        let unit: Vec<SVector<T, D>> = if assembled {
            Vec::new()
        } else {
            scaled.iter().map(|x| x / h).collect()
        };
        // a few units in the last place of the largest coordinate
        let tol = tsph_kernels::snap_tolerance(&[positions]);
        // a pair's weight and basis values: in pairs from the positions as
        // the step recomputes them, assembled from the snapped separation
        let pair = |i: usize, j: usize| -> (T, [T; 9]) {
            let ve = alpha * youngs_modulus * volumes[i] * volumes[j];
            if assembled {
                let s = snapped(positions[j] - positions[i], pitch, tol);
                let st = s.component_div(stretch);
                let w = ve * kernel.value(st.norm()) / s.norm_squared();
                (w, basis::<T, D>(&(st / h)))
            } else {
                let x = positions[j] - positions[i];
                let w = ve * kernel.value((scaled[j] - scaled[i]).norm()) / x.norm_squared();
                // the step recomputes the same values
                (w, pair_basis(&unit[j], &unit[i]))
            }
        };
        // the first partner, the partners relative to it, weights, moment
        // inverse, basis sum, (assembled) the basis values of each pair,
        // and the row's hash, made here, on every thread, not where the
        // rows are interned one by one
        type Row<T> = (u32, Vec<u32>, Vec<T>, Vec<T>, [T; 9], Vec<T>, u64);
        let wanted = fit.as_deref();
        let row = |i: usize| -> Option<Row<T>> {
            if wanted.is_some_and(|r| !r[i]) {
                let none = [T::zero(); 9];
                return Some((0, Vec::new(), Vec::new(), Vec::new(), none, Vec::new(), 0));
            }
            let nb = search.pairs(i);
            let mut w = Vec::with_capacity(nb.len());
            let mut phis = Vec::new();
            let mut m = vec![T::zero(); q * q];
            let mut g = [T::zero(); 9];
            for &j in &nb {
                let (wij, f) = pair(i, j as usize);
                for a in 0..q {
                    for b in 0..q {
                        m[a * q + b] += wij * f[a] * f[b];
                    }
                    g[a] += wij * f[a];
                }
                w.push(wij);
                if assembled {
                    phis.extend_from_slice(&f[..q]);
                }
            }
            let mut minv = vec![T::zero(); q * q];
            tsph_kernels::invert(&mut m, &mut minv, q).then_some(())?;
            // a built row has partners: its moments were invertible
            let lo = nb.iter().copied().min().unwrap_or(0);
            let mut relative = nb;
            relative.iter_mut().for_each(|j| *j -= lo);
            let key = tsph_kernels::RowInterner::key(&relative, w.iter().chain(&minv).copied());
            Some((lo, relative, w, minv, g, phis, key))
        };
        let n = positions.len();
        let mut out = Self {
            base: 0,
            pattern: Vec::with_capacity(n),
            first: Vec::with_capacity(n),
            starts: vec![0],
            relative: Vec::new(),
            weights: Vec::new(),
            moment_inverse: Vec::new(),
            unit: Vec::new(),
            basis_sum: Vec::with_capacity(if assembled { 0 } else { n * q }),
            coef: Vec::new(),
            mid: Vec::new(),
            flat: Vec::new(),
            stencil: None,
        };
        // assembled: per pattern entry `w_J φ_J`, `y_J = M⁻¹ w_J φ_J` (q
        // each) and `σ_J = w_J − g · y_J`, the column sums of `S_R`
        let mut parts = Parts {
            wphi: Vec::new(),
            y: Vec::new(),
            sigma: Vec::new(),
        };
        let mut patterns = tsph_kernels::RowInterner::new();
        // a block of rows at a time, as the operators are built
        // (`tsph_kernels::BUILD_BLOCK`): the whole body's rows in flight
        // were the build's peak
        let block = tsph_kernels::BUILD_BLOCK;
        for b in (0..n).step_by(block) {
            let rows: Vec<Option<Row<T>>> =
                (b..n.min(b + block)).into_par_iter().map(row).collect();
            for r in rows {
                let (lo, relative, w, minv, g, phis, key) = r?;
                if !assembled {
                    out.basis_sum.extend_from_slice(&g[..q]);
                }
                if minv.is_empty() {
                    out.pattern.push(u32::MAX);
                    out.first.push(0);
                    continue;
                }
                let (starts, rel, weights, inverses) = (
                    &out.starts,
                    &out.relative,
                    &out.weights,
                    &out.moment_inverse,
                );
                let same = |p: u32| {
                    let p = p as usize;
                    let (a, b) = (starts[p], starts[p + 1]);
                    rel[a..b] == *relative
                        && same_bits(&weights[a..b], &w)
                        && same_bits(&inverses[p * q * q..(p + 1) * q * q], &minv)
                };
                let p = match patterns.find_or_add(key, same) {
                    Ok(p) => p,
                    Err(p) => {
                        if assembled {
                            parts.add(q, &w, &phis, &minv, &g);
                        }
                        out.relative.extend_from_slice(&relative);
                        out.weights.extend_from_slice(&w);
                        out.moment_inverse.extend_from_slice(&minv);
                        out.starts.push(out.relative.len());
                        p
                    }
                };
                out.pattern.push(p);
                out.first.push(lo);
            }
        }
        if assembled {
            let targets = own.map(crate::runs::Runs::from_mask);
            out.stencil = Some(out.assemble(&parts, targets.as_ref()));
            // the step reads the stencil alone: the fit's partners stay
            out.weights = Vec::new();
            out.moment_inverse = Vec::new();
        }
        // the pattern arrays grew by doubling
        out.starts.shrink_to_fit();
        out.relative.shrink_to_fit();
        out.weights.shrink_to_fit();
        out.moment_inverse.shrink_to_fit();
        // the window of the built rows and their partners: the rest of
        // the body is never read (nor by an assembled row, which reads
        // the partners of its partners)
        let (mut lo, mut hi) = (usize::MAX, 0);
        for (i, (&p, &f)) in out.pattern.iter().zip(&out.first).enumerate() {
            if p != u32::MAX {
                let last = out.starts[p as usize + 1] - 1;
                let last = f as usize + out.relative[last] as usize;
                lo = lo.min(i).min(f as usize);
                hi = hi.max(i + 1).max(last + 1);
            }
        }
        let window = if lo < hi { lo..hi } else { 0..0 };
        let len = window.len();
        // cut in place: on one rank the window is the whole body, and a
        // copy of each array would double it at the end of the build
        fn keep<V>(v: &mut Vec<V>, r: std::ops::Range<usize>) {
            v.truncate(r.end);
            v.drain(..r.start);
            v.shrink_to_fit();
        }
        // a row's pattern and first over the window, its first a local index
        let cut = |pattern: &mut Vec<u32>, first: &mut Vec<u32>| {
            keep(pattern, window.clone());
            keep(first, window.clone());
            for (f, &p) in first.iter_mut().zip(pattern.iter()) {
                *f = if p == u32::MAX { 0 } else { *f - lo as u32 };
            }
        };
        out.base = window.start;
        cut(&mut out.pattern, &mut out.first);
        if let Some(st) = &mut out.stencil {
            cut(&mut st.pattern, &mut st.first);
        } else {
            keep(&mut out.basis_sum, window.start * q..window.end * q);
            let mut unit = unit;
            keep(&mut unit, window);
            out.unit = unit;
            out.coef = vec![T::zero(); len * q * D];
        }
        if out.stencil.is_some() {
            out.flat = vec![T::zero(); len * D];
        } else {
            out.mid = vec![SVector::zeros(); len];
        }
        Some(out)
    }

    /// The rows of `K` ([`Stencil`]) of the particles `targets` (every
    /// particle with `None`) from the fit rows built (global indices, not
    /// yet cut to the window) and their `parts`. Row `I` sums, in this
    /// order, the contributions of its own fit row (`σ_K` for each partner
    /// `K`) and of the fit row of each partner `R` in increasing order
    /// (`σ_I` of that row for column `R`, `(w_I φ_I) · y_K` for each other
    /// partner `K` of `R`): a fixed order, so that the bits do not depend
    /// on threads or ranks. The sums go to a per-thread array over the
    /// body, one add per contribution (about 1,300 per row in 2D at h/Δx
    /// 1.2), and only the columns touched are read back and reset.
    /// Interior rows of a lattice are made once (see `MEMO` below): with
    /// each made, the assembly took 5 of the 10.5 µs per particle of the
    /// 10⁵ viscoplastic strip's setup; 6.5 µs in all with the memo (`tsph
    /// bench --dimension 2 --viscoplastic --particles 1e5`, one run each).
    fn assemble(&self, parts: &Parts<T>, targets: Option<&crate::runs::Runs>) -> Stencil<T> {
        let q = Self::Q;
        let n = self.pattern.len();
        let threads = rayon::current_num_threads().max(1);
        let scratch: Vec<std::sync::Mutex<(Vec<T>, Vec<bool>)>> = (0..threads)
            .map(|_| std::sync::Mutex::new((vec![T::zero(); n], vec![false; n])))
            .collect();
        // the fit rows, not yet cut to the window: global indices
        let fit = |i: usize| self.row(i).map(|(first, entries, _)| (first, entries));
        // the row of a target with inputs (below)
        let row = |i: usize| -> (u32, Vec<u32>, Vec<T>, u64) {
            let (fi, ei) = fit(i).expect("a target with inputs has a fit row");
            let slot = rayon::current_thread_index().unwrap_or(0) % threads;
            let mut guard = scratch[slot].lock().unwrap_or_else(|e| e.into_inner());
            let (acc, seen) = &mut *guard;
            let mut cols: Vec<u32> = Vec::with_capacity(256);
            let mut add = |c: usize, v: T| {
                if seen[c] {
                    acc[c] += v;
                } else {
                    seen[c] = true;
                    acc[c] = v;
                    cols.push(c as u32);
                }
            };
            for e in ei.clone() {
                add(fi + self.relative[e] as usize, parts.sigma[e]);
            }
            for e in ei {
                let r = fi + self.relative[e] as usize;
                // a partner's fit row is built: the fit holds every
                // target's partners
                let (fr, er) = fit(r).expect("a target's partner has a fit row");
                let at = (self.relative[er.clone()].binary_search(&((i - fr) as u32)))
                    .expect("the pairs are symmetric");
                let a = er.start + at;
                add(r, parts.sigma[a]);
                let wa = &parts.wphi[a * q..(a + 1) * q];
                for b in er {
                    if b != a {
                        let y = &parts.y[b * q..(b + 1) * q];
                        let mut t = T::zero();
                        for k in 0..q {
                            t += wa[k] * y[k];
                        }
                        add(fr + self.relative[b] as usize, t);
                    }
                }
            }
            cols.sort_unstable();
            let values: Vec<T> = cols.iter().map(|&c| acc[c as usize]).collect();
            for &c in &cols {
                seen[c as usize] = false;
            }
            let lo = cols[0];
            cols.iter_mut().for_each(|c| *c -= lo);
            // hashed here, on every thread
            let key = tsph_kernels::RowInterner::key(&cols, values.iter().copied());
            (lo, cols, values, key)
        };
        let mut st = Stencil {
            pattern: Vec::with_capacity(n),
            first: Vec::with_capacity(n),
            starts: vec![0],
            columns: Vec::new(),
            values: Vec::new(),
        };
        // A target's row is a function of its fit pattern and first
        // partner and of each partner's pattern and first, all relative to
        // the target (its inputs): a target whose inputs are those of a row
        // already made takes that row's pattern and is not made again (the
        // interior of a lattice: the rows were most of the build; the same
        // bits either way). At most `MEMO` inputs are kept, so that an
        // irregular set, every row its own, does not keep them all.
        const MEMO: usize = 1 << 14;
        let offset = |a: usize, b: usize| (a as i64 - b as i64) as u32;
        let inputs = |i: usize| -> Option<(Vec<u32>, u64)> {
            if targets.is_some_and(|t| !t.contains(i)) {
                return None;
            }
            let (fi, ei) = fit(i)?;
            let mut k = Vec::with_capacity(2 + 2 * ei.len());
            k.extend([self.pattern[i], offset(fi, i)]);
            for e in ei {
                let r = fi + self.relative[e] as usize;
                k.extend([self.pattern[r], offset(self.first[r] as usize, i)]);
            }
            let hash = tsph_kernels::RowInterner::key::<T>(&k, []);
            Some((k, hash))
        };
        // the inputs kept with their row's pattern and first column less
        // the target (`None` until the block's first target of those
        // inputs has made it), and the kept inputs by hash
        type Kept = Vec<(Vec<u32>, Option<(u32, i64)>)>;
        let mut memo: Kept = Vec::new();
        let mut by_hash: std::collections::HashMap<u64, Vec<usize>> = Default::default();
        let find =
            |memo: &Kept, by_hash: &std::collections::HashMap<u64, Vec<usize>>, k: &[u32], h| {
                by_hash
                    .get(&h)
                    .and_then(|c| c.iter().copied().find(|&m| memo[m].0 == k))
            };
        let mut patterns = tsph_kernels::RowInterner::new();
        let block = tsph_kernels::BUILD_BLOCK;
        for b in (0..n).step_by(block) {
            let end = n.min(b + block);
            let keys: Vec<Option<(Vec<u32>, u64)>> = (b..end).into_par_iter().map(inputs).collect();
            // the rows to make: those whose inputs are not kept; the
            // inputs are kept from their first target on, while `MEMO`
            // allows, so that a later target of the same takes its row
            let make: Vec<bool> = (keys.iter())
                .map(|key| {
                    let Some((key, h)) = key else { return false };
                    if find(&memo, &by_hash, key, *h).is_some() {
                        return false;
                    }
                    if memo.len() < MEMO {
                        by_hash.entry(*h).or_default().push(memo.len());
                        memo.push((key.clone(), None));
                    }
                    true
                })
                .collect();
            let rows: Vec<_> = (b..end)
                .into_par_iter()
                .map(|i| make[i - b].then(|| row(i)))
                .collect();
            for (k, r) in rows.into_iter().enumerate() {
                let i = b + k;
                let Some((key, h)) = &keys[k] else {
                    st.pattern.push(u32::MAX);
                    st.first.push(0);
                    continue;
                };
                let kept = find(&memo, &by_hash, key, *h);
                let (p, off) = match r {
                    None => {
                        // made by an earlier target, in order
                        let m = kept.expect("inputs not made are kept");
                        memo[m]
                            .1
                            .expect("the first target of kept inputs made their row")
                    }
                    Some((lo, cols, values, hash)) => {
                        let (starts, c, v) = (&st.starts, &st.columns, &st.values);
                        let same = |p: u32| {
                            let (a, b) = (starts[p as usize], starts[p as usize + 1]);
                            c[a..b] == *cols && same_bits(&v[a..b], &values)
                        };
                        let p = match patterns.find_or_add(hash, same) {
                            Ok(p) => p,
                            Err(p) => {
                                st.columns.extend_from_slice(&cols);
                                st.values.extend_from_slice(&values);
                                st.starts.push(st.columns.len());
                                p
                            }
                        };
                        let off = lo as i64 - i as i64;
                        if let Some(m) = kept {
                            memo[m].1 = Some((p, off));
                        }
                        (p, off)
                    }
                };
                st.pattern.push(p);
                st.first.push((i as i64 + off) as u32);
            }
        }
        st.starts.shrink_to_fit();
        st.columns.shrink_to_fit();
        st.values.shrink_to_fit();
        st
    }

    /// The local index of particle `i` (`i − base`), `None` outside the
    /// window.
    #[inline]
    fn local(&self, i: usize) -> Option<usize> {
        i.checked_sub(self.base).filter(|&k| k < self.pattern.len())
    }

    /// The row of the particle of local index `k`: its first partner (a
    /// local index), the range of its pattern's entries in `relative` and
    /// `weights`, and its pattern (whose moment inverse starts at
    /// `pattern · q²`); `None` for a row not built.
    #[inline]
    fn row(&self, k: usize) -> Option<(usize, std::ops::Range<usize>, usize)> {
        patterned_row(&self.pattern, &self.first, &self.starts, k)
    }

    /// The fitted coefficients `C_I = M_I⁻¹ Σ_J w_IJ φ_IJ (u_J − u_I)ᵀ` of
    /// the built row `row` ([`Self::row`]) of local index `i` for the
    /// displacement `u` over the window (`u[k]` of the particle of local
    /// index `k`) (`q × D`, the first `q D` entries). The one fit of the
    /// step ([`Self::fit_into`]) and of the stored energy.
    #[inline]
    fn fit_row(
        &self,
        u: &[SVector<T, D>],
        i: usize,
        (first, entries, p): (usize, std::ops::Range<usize>, usize),
    ) -> [T; 27] {
        let q = Self::Q;
        let minv = &self.moment_inverse;
        let m = p * q * q;
        let (ui, xi) = (u[i], self.unit[i]);
        let mut b = [T::zero(); 27];
        // the row's partners and weights as one zipped walk (no bounds
        // check per entry), `u_I` and `ξ_I` read once
        let (rel, w) = (&self.relative[entries.clone()], &self.weights[entries]);
        for (&r, &wk) in rel.iter().zip(w) {
            let j = first + r as usize;
            let du = u[j] - ui;
            let phi = pair_basis(&self.unit[j], &xi);
            for a in 0..q {
                let f = wk * phi[a];
                for d in 0..D {
                    b[a * D + d] += f * du[d];
                }
            }
        }
        let mut c = [T::zero(); 27];
        for a in 0..q {
            for d in 0..D {
                let mut s = T::zero();
                for r in 0..q {
                    s += minv[m + a * q + r] * b[r * D + d];
                }
                c[a * D + d] = s;
            }
        }
        c
    }

    /// The fitted coefficients of `u` over the window ([`Self::fit_row`])
    /// into `coef` (`q × D` per particle of the window), for the particles
    /// `range` (global indices; the others left as they are).
    fn fit_into(&self, u: &[SVector<T, D>], coef: &mut [T], range: &crate::runs::Runs) {
        let n = Self::Q * D;
        let span = range.span();
        let from = span.start.saturating_sub(self.base);
        let to = span.end.saturating_sub(self.base).min(self.pattern.len());
        coef.par_chunks_mut(n)
            .enumerate()
            .skip(from)
            .take(to.saturating_sub(from))
            .with_min_len(256)
            .filter(|(k, _)| range.contains(self.base + *k))
            .for_each(|(k, c)| {
                if let Some(row) = self.row(k) {
                    c.copy_from_slice(&self.fit_row(u, k, row)[..n]);
                }
            });
    }

    /// The pair's part of `e_IJ − e_JI` that is not the target's own fit:
    /// `2 du + C_Jᵀ φ(−ξ_IJ)`, with `J`'s coefficients `cj`, basis values
    /// `phi` of `ξ_IJ` (at `−ξ_IJ` the linear terms change sign, the
    /// quadratic ones do not) and `du = u_J − u_I`. With `e_IJ = du − C_Iᵀ
    /// φ(ξ_IJ)` and `e_JI = −du − C_Jᵀ φ(−ξ_IJ)` ([`Self::residual_of`]),
    /// `e_IJ − e_JI` is this less `C_Iᵀ φ(ξ_IJ)`, whose weighted sum over
    /// the row is `C_Iᵀ g_I` (`basis_sum`), taken once per row.
    #[inline]
    fn pair_term(cj: &[T], phi: &[T; 9], du: SVector<T, D>) -> SVector<T, D> {
        let q = Self::Q;
        let cj = &cj[..q * D];
        let mut t = du + du;
        for a in 0..q {
            let g = if a < D { -phi[a] } else { phi[a] };
            for d in 0..D {
                t[d] += cj[a * D + d] * g;
            }
        }
        t
    }

    /// `e_IJ = du − C_Iᵀ φ(ξ_IJ)`: the residual of a particle's fit with
    /// coefficients `c` (`q × D`) for a pair with basis values `phi` (of
    /// `ξ_IJ`) and `du = u_J − u_I`, the stored energy's (the step's force
    /// takes `e_IJ − e_JI` together, [`Self::pair_difference`]).
    #[inline]
    fn residual_of(c: &[T], phi: &[T], du: SVector<T, D>) -> SVector<T, D> {
        let mut e = du;
        for a in 0..Self::Q {
            for d in 0..D {
                e[d] -= c[a * D + d] * phi[a];
            }
        }
        e
    }

    crate::isa::dispatched! {
        /// Adds `Δt f_I / (ρ Ω_I)` to `velocity[I]` for every particle, `f` the
        /// penalty force at the mid-step displacement `u + Δt/2 v` (`u`, `v` at
        /// the start of the step; see the module docs). With the trapezoidal
        /// displacement update of the solver this is the velocity-Verlet
        /// pairing, whose amplification has unit determinant: the force at `u`
        /// alone would grow every penalty mode by `sqrt(1 + ω²Δt²/2)` per step.
        /// The force of a row is summed as
        /// `f_I = Σ_J w_IJ (2 du_IJ + C_Jᵀ φ(−ξ_IJ)) − C_Iᵀ g_I` with
        /// `g_I = Σ_J w_IJ φ(ξ_IJ)` stored at the build:
        /// the target's own fit once per row instead of once per pair, a third
        /// of the sweep's arithmetic. Allocates nothing. On a CPU with
        /// AVX-512F the assembled control (2D) takes the AVX-512F copy
        /// (runs of 32, 16 and 8 rows); the pair form (3D), which it was
        /// not measured to speed up, keeps the AVX2 one.
        pub fn accelerate / accelerate_avx2 / accelerate_avx512 / accelerate_portable(
            &mut self,
            u: &[SVector<T, D>],
            v: &[SVector<T, D>],
            volumes: &[T],
            density: T,
            dt: T,
            velocity: &mut [SVector<T, D>],
            fit: &crate::runs::Runs,
            targets: &crate::runs::Runs,
        ) lanes(NARROW, WIDE) wide_when(self.stencil.is_some()) {
            let half = dt * T::of(0.5);
            let (mut mid, mut flat) = (std::mem::take(&mut self.mid), std::mem::take(&mut self.flat));
            let window = self.base..self.base + self.pattern.len();
            let (uw, vw) = (&u[window.clone()], &v[window]);
            if self.stencil.is_some() {
                flat.par_chunks_mut(D)
                    .enumerate()
                    .with_min_len(512)
                    .for_each(|(k, m)| m.copy_from_slice((uw[k] + vw[k] * half).as_slice()));
            } else {
                mid.par_iter_mut()
                    .enumerate()
                    .with_min_len(512)
                    .for_each(|(k, m)| *m = uw[k] + vw[k] * half);
                let mut coef = std::mem::take(&mut self.coef);
                self.fit_into(&mid, &mut coef, fit);
                self.coef = coef;
            }
            let this = &*self;
            let (u, uf) = (&mid, &flat);
            // the force on the particle of local index `i`, `None` without a row
            let force = |i: usize| match &this.stencil {
                Some(st) => st.forces::<D, 1>(uf, i).map(|[f]| f),
                None => this.pair_force(u, i),
            };
            // the AVX-512F copy's hand-written runs (2D, double precision)
            let wide = if LANES == WIDE { WideControl::of::<T, D>(this.stencil.as_ref(), uf) } else { None };
            let span = targets.span();
            let (c0, c1) = (span.start / LANES, span.end.div_ceil(LANES));
            velocity
                .par_chunks_mut(LANES)
                .enumerate()
                .skip(c0)
                .take(c1.saturating_sub(c0))
                .with_min_len(256 / LANES)
                .for_each(|(c, vs)| {
                    let i0 = c * LANES;
                    let run = |i0: usize, vs: &mut [SVector<T, D>], b: usize| {
                        let args = (&uf[..], volumes, density, dt, targets, i0);
                        vs.len() == b
                            && match b {
                                WIDE => this.run_into::<WIDE>(args, wide, vs),
                                MIDDLE => this.run_into::<MIDDLE>(args, wide, vs),
                                _ => this.run_into::<NARROW>(args, wide, vs),
                            }
                    };
                    if run(i0, vs, LANES) {
                        return;
                    }
                    // a wide chunk that is not one run may still hold
                    // narrower ones (a lattice row's end falls inside it)
                    for (h, vs) in vs.chunks_mut(MIDDLE).enumerate() {
                        let i0 = i0 + h * MIDDLE;
                        if LANES > MIDDLE && run(i0, vs, MIDDLE) {
                            continue;
                        }
                        for (q, vs) in vs.chunks_mut(NARROW).enumerate() {
                            let i0 = i0 + q * NARROW;
                            if LANES > NARROW && run(i0, vs, NARROW) {
                                continue;
                            }
                            for (b, vi) in vs.iter_mut().enumerate() {
                                let i = i0 + b;
                                if targets.contains(i)
                                    && let Some(f) = this.local(i).and_then(&force)
                                {
                                    *vi += f * (dt / (density * volumes[i]));
                                }
                            }
                        }
                    }
                });
            (self.mid, self.flat) = (mid, flat);
        }
    }

    /// Adds `Δt f_I / (ρ Ω_I)` to `vs[b]`, the velocity of particle
    /// `i0 + b`, for the `B` particles from `i0` when they are all targets
    /// and their assembled rows form a run ([`Stencil::forces`]) at the
    /// flat mid-step displacement `uf`; false (and `vs` untouched)
    /// otherwise. Each lane's force and update are its row's alone, so
    /// the same bits as one row at a time.
    #[inline(always)]
    fn run_into<const B: usize>(
        &self,
        (uf, volumes, density, dt, targets, i0): (&[T], &[T], T, T, &crate::runs::Runs, usize),
        wide: Option<WideControl<'_>>,
        vs: &mut [SVector<T, D>],
    ) -> bool {
        if !targets.covers(i0..i0 + B) {
            return false;
        }
        let Some(k0) = self.local(i0) else {
            return false;
        };
        let f = match wide.and_then(|w| w.forces::<B>(k0)) {
            // `T` is `f64` here, and `of` the identity
            Some(f) => std::array::from_fn(|b| SVector::<T, D>::from_fn(|d, _| T::of(f[b][d]))),
            None => match self
                .stencil
                .as_ref()
                .and_then(|st| st.forces::<D, B>(uf, k0))
            {
                Some(f) => f,
                None => return false,
            },
        };
        // the scales first and the components then in one flat run, so
        // that the update's contiguous stores ask the compiler for
        // full-width vectors as the sweep's sums do (per lane they asked
        // for `D`-wide ones, and the sums followed)
        let scale: [T; B] = std::array::from_fn(|b| dt / (density * volumes[i0 + b]));
        for b in 0..B {
            for d in 0..D {
                vs[b][d] += f[b][d] * scale[b];
            }
        }
        true
    }

    /// The pair form's force on the particle of local index `i` at the
    /// displacement `u` over the window, from the coefficients of the step
    /// (`coef`, fitted at `u`): `f_I = Σ_J w_IJ (2 du_IJ + C_Jᵀ φ(−ξ_IJ))
    /// − C_Iᵀ g_I`; `None` for a row not built.
    #[inline]
    fn pair_force(&self, u: &[SVector<T, D>], i: usize) -> Option<SVector<T, D>> {
        let (first, entries, _) = self.row(i)?;
        let (q, n) = (Self::Q, Self::Q * D);
        let coef = &self.coef;
        let (ui, xi) = (u[i], self.unit[i]);
        let (rel, w) = (&self.relative[entries.clone()], &self.weights[entries]);
        let mut f = SVector::<T, D>::zeros();
        for (&r, &wk) in rel.iter().zip(w) {
            let j = first + r as usize;
            let phi = pair_basis(&self.unit[j], &xi);
            let du = u[j] - ui;
            let cj = &coef[j * n..(j + 1) * n];
            f += Self::pair_term(cj, &phi, du) * wk;
        }
        // less the target's own fit, `C_Iᵀ g_I`
        let (ci, gi) = (
            &coef[i * n..(i + 1) * n],
            &self.basis_sum[i * q..(i + 1) * q],
        );
        for a in 0..q {
            for d in 0..D {
                f[d] -= ci[a * D + d] * gi[a];
            }
        }
        Some(f)
    }

    /// The particles `i` pairs with (its fit's neighbours), increasing;
    /// none for a row [`Hourglass::build_for`] did not build.
    pub fn pairs_of(&self, i: usize) -> impl Iterator<Item = usize> + '_ {
        let row = self.local(i).and_then(|k| self.row(k));
        let (first, entries, _) = row.unwrap_or((0, 0..0, 0));
        let first = self.base + first;
        self.relative[entries]
            .iter()
            .map(move |&r| first + r as usize)
    }

    /// The particles whose per-particle arrays the control stores: its
    /// built rows and every partner they read (every particle when every
    /// row is built; a rank's fit and its partners under
    /// [`Hourglass::build_for`]).
    pub fn window(&self) -> std::ops::Range<usize> {
        self.base..self.base + self.pattern.len()
    }

    /// The pairs of all built rows (each pair once per row; a row's pairs
    /// counted once per row that shares its pattern).
    pub fn n_pairs(&self) -> usize {
        (0..self.pattern.len())
            .filter_map(|i| self.row(i))
            .map(|(_, entries, _)| entries.len())
            .sum()
    }

    /// The number of distinct rows stored (at most one per particle): the
    /// assembled rows in 2D, the fit rows in 3D.
    pub fn n_patterns(&self) -> usize {
        match &self.stencil {
            Some(st) => st.starts.len() - 1,
            None => self.starts.len() - 1,
        }
    }

    /// Whether the control is assembled into one operator on the
    /// displacement (in 2D) rather than fitted and swept pair by pair in
    /// the step.
    pub fn is_assembled(&self) -> bool {
        self.stencil.is_some()
    }

    /// The bytes the control stores for its rows: per particle a pattern
    /// index and a first partner, per pattern its start, its relative
    /// partners, weights and moment inverse, and per particle its basis
    /// sum `g_I` (the scaled positions and the step's scratch are not
    /// counted); assembled, its assembled rows and the fit's partners.
    pub fn bytes(&self) -> usize {
        if let Some(st) = &self.stencil {
            return st.bytes() + self.row_bytes();
        }
        self.row_bytes()
            + std::mem::size_of_val(self.moment_inverse.as_slice())
            + std::mem::size_of_val(self.basis_sum.as_slice())
    }

    /// [`Hourglass::bytes`] less the moment inverses: what a sweep over
    /// the pairs reads of the rows.
    fn row_bytes(&self) -> usize {
        use std::mem::size_of_val;
        size_of_val(self.pattern.as_slice())
            + size_of_val(self.first.as_slice())
            + size_of_val(self.starts.as_slice())
            + size_of_val(self.relative.as_slice())
            + size_of_val(self.weights.as_slice())
    }

    /// The bytes (read, written) of one [`Hourglass::accelerate`]: it fits
    /// the coefficients (its rows and their patterns' moment inverses, the
    /// displacement and the
    /// scaled positions the basis is recomputed from; coefficients written)
    /// and sweeps the pairs again (with the basis sums); it also writes the
    /// mid-step displacement from `u` and `v` and updates the velocity in
    /// place, reading the volumes. ([`Hourglass::energy`] is not part of the step.)
    /// Assembled it reads its rows once and the mid-step displacement.
    pub fn traffic(&self) -> (usize, usize) {
        use std::mem::size_of_val;
        if let Some(st) = &self.stencil {
            let field = size_of_val(self.flat.as_slice());
            let n = self.flat.len() / D;
            return (
                2 * field + st.bytes() + field + field + n * std::mem::size_of::<T>(),
                field + field,
            );
        }
        let pairs = self.row_bytes() + size_of_val(self.unit.as_slice());
        let field = size_of_val(self.mid.as_slice());
        let coef = size_of_val(self.coef.as_slice());
        let n = self.mid.len();
        let fit_read = pairs + size_of_val(self.moment_inverse.as_slice()) + field;
        let sweep_read = pairs + coef + field + size_of_val(self.basis_sum.as_slice());
        (
            2 * field + fit_read + sweep_read + field + n * std::mem::size_of::<T>(),
            field + coef + field,
        )
    }

    /// The stored energy `Φ(u)` (J per unit thickness in 2D). Not part of
    /// the step: the solver evaluates it when its energy account is read.
    pub fn energy(&self, u: &[SVector<T, D>]) -> f64 {
        self.energy_of(u, &crate::runs::Runs::all(u.len())).value()
    }

    /// The terms of [`Hourglass::energy`] of the particles `targets`: a
    /// rank's part of the stored energy. Each target's fit (the step's,
    /// at `u`) is made where its terms are summed, so nothing
    /// is stored or allocated (the step's own coefficients are at the
    /// mid-step displacement, not at `u`).
    pub fn energy_of(
        &self,
        u: &[SVector<T, D>],
        targets: &crate::runs::Runs,
    ) -> crate::exact::ExactSum {
        self.energy_in(u, None, targets)
    }

    /// [`Hourglass::energy_of`] of the displacement as the state stores
    /// it (a vector), which in 2D double precision on a CPU with AVX-512F
    /// the assembled control's runs of 16 and 8 rows sum in 512-bit
    /// vectors ([`crate::scheme::wide_control_energy`]): the same bits.
    #[allow(clippy::ptr_arg)]
    pub(crate) fn energy_of_stored(
        &self,
        u: &Vec<SVector<T, D>>,
        targets: &crate::runs::Runs,
    ) -> crate::exact::ExactSum {
        let window = self.base..self.base + self.pattern.len();
        let wide =
            WideControl::at(self.stencil.as_ref(), u, window).filter(|_| crate::isa::avx512());
        self.energy_in(u, wide, targets)
    }

    /// [`Hourglass::energy_of`], the runs through `wide` where it is given.
    fn energy_in(
        &self,
        u: &[SVector<T, D>],
        wide: Option<WideControl<'_>>,
        targets: &crate::runs::Runs,
    ) -> crate::exact::ExactSum {
        // `u` over the window, indexed as the rows' local partners are
        let u = &u[self.base..self.base + self.pattern.len()];
        if let Some(st) = &self.stencil {
            // `¼ Σ_K c_IK |u_K − u_I|²` per target ([`Stencil::energies`]):
            // runs of 16 and 8 rows in the 512-bit kernel, or of 8 in the
            // compiled walk, then single rows
            return crate::numerics::exact_fold(targets, |s, range| {
                let mut i = range.start;
                while i < range.end {
                    let (k, left) = (self.local(i), range.end - i);
                    let run = |b: usize| k.filter(|_| left >= b);
                    let mut add = |e: &[f64]| {
                        e.iter().for_each(|&e| s.add(e));
                        e.len()
                    };
                    let taken = match &wide {
                        Some(w) => run(MIDDLE)
                            .and_then(|k| w.energies::<MIDDLE>(k))
                            .map(|e| add(&e))
                            .or_else(|| {
                                run(NARROW)
                                    .and_then(|k| w.energies::<NARROW>(k))
                                    .map(|e| add(&e))
                            }),
                        None => run(NARROW)
                            .and_then(|k| st.energies::<D, NARROW>(u, k))
                            .map(|e| add(&e.map(T::to_f64))),
                    };
                    i += taken.unwrap_or_else(|| {
                        if let Some([e]) = k.and_then(|k| st.energies::<D, 1>(u, k)) {
                            add(&[e.to_f64()]);
                        }
                        1
                    });
                }
            });
        }
        crate::numerics::exact_over(targets, |i| {
            let Some(row) = self.local(i).and_then(|k| self.row(k)) else {
                return 0.0;
            };
            let i = i - self.base;
            let (first, entries) = (row.0, row.1.clone());
            let c = self.fit_row(u, i, row);
            // the row walked as the step's sweep walks it ([`Self::fit_row`])
            let (ui, xi) = (u[i], self.unit[i]);
            let (rel, w) = (&self.relative[entries.clone()], &self.weights[entries]);
            let mut e = T::zero();
            for (&r, &wk) in rel.iter().zip(w) {
                let j = first + r as usize;
                let phi = pair_basis(&self.unit[j], &xi);
                let r = Self::residual_of(&c, &phi, u[j] - ui);
                e += wk * r.norm_squared();
            }
            (T::of(0.5) * e).to_f64()
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runs::Runs;

    fn all(n: usize) -> Runs {
        Runs::all(n)
    }

    /// The penalty of `p` with volumes `vol`, `E` = 1 GPa.
    fn penalty<'a>(
        p: &'a [SVector<f64, 2>],
        vol: &'a [f64],
        alpha: f64,
        h: f64,
        stretch: &'a SVector<f64, 2>,
        pitch: &'a SVector<f64, 2>,
    ) -> Body<'a, f64, 2> {
        Body {
            positions: p,
            volumes: vol,
            youngs_modulus: 1e9,
            alpha,
            h,
            stretch,
            pitch,
        }
    }

    /// The pitch of [`lattice`]`(n, _)`.
    fn pitch(n: usize) -> SVector<f64, 2> {
        SVector::repeat(1.0 / (n - 1) as f64)
    }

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

    /// The stored energy of a field the fit reproduces, at rounding: the
    /// assembled `Φ = ¼ Σ c_IK |u_K − u_I|²` sums terms of both signs, so
    /// it is zero to about `ε` of the field's scale `α E |∇u|² A` (0.1 ×
    /// 1e9 × (2e-3)² × 1 m² = 400 J in [`response`]): 1e-15 of it
    /// (measured −9e-15 J linear, −5e-15 J quadratic).
    const ENERGY_ROUNDING: f64 = 1e-15 * 400.0;

    /// The largest acceleration and the energy the penalty gives the
    /// displacement field `u(x)` on a jittered 9 × 9 lattice, and the scale
    /// `α E |∇u| / ρ` they are compared with.
    fn response(u: impl Fn(&SVector<f64, 2>) -> SVector<f64, 2>) -> (f64, f64, f64) {
        let (p, vol) = lattice(9, 0.2);
        let one = SVector::repeat(1.0);
        let mut hg = Hourglass::build(&penalty(&p, &vol, 0.1, 0.15, &one, &pitch(9))).unwrap();
        let u: Vec<SVector<f64, 2>> = p.iter().map(u).collect();
        let mut v = vec![SVector::<f64, 2>::zeros(); p.len()];
        let rest = vec![SVector::zeros(); u.len()];
        hg.accelerate(
            &u,
            &rest,
            &vol,
            2000.0,
            1.0,
            &mut v,
            &all(u.len()),
            &all(u.len()),
        );
        let worst = v.iter().map(|v| v.norm()).fold(0.0, f64::max);
        (worst, hg.energy(&u), 1e9 * 0.1 * 2e-3 / 2000.0)
    }

    /// One acceleration of every particle from rest (unit density and Δt).
    fn at_rest(
        hg: &mut Hourglass<f64, 2>,
        u: &[SVector<f64, 2>],
        vol: &[f64],
        v: &mut [SVector<f64, 2>],
    ) {
        let rest = vec![SVector::zeros(); u.len()];
        hg.accelerate(u, &rest, vol, 1.0, 1.0, v, &all(u.len()), &all(u.len()));
    }

    #[test]
    fn no_force_and_no_energy_for_linear_fields() {
        let (worst, energy, scale) = response(|x| {
            SVector::<f64, 2>::new(
                1e-3 + 2e-3 * x[0] - 5e-4 * x[1],
                -3e-4 + 7e-4 * x[0] + 1e-3 * x[1],
            )
        });
        assert!(worst < 1e-10 * scale, "{worst}");
        assert!(energy.abs() < ENERGY_ROUNDING, "{energy:e}");
    }

    #[test]
    fn no_force_and_no_energy_for_quadratic_fields() {
        let (worst, energy, scale) = response(|x| {
            SVector::<f64, 2>::new(
                -2e-3 * x[0] * x[1] + 1e-4 * x[1] * x[1],
                1e-3 * x[0] * x[0] - 3e-4 * x[0] * x[1] + 2e-4,
            )
        });
        assert!(worst < 1e-9 * scale, "{worst}");
        assert!(energy.abs() < ENERGY_ROUNDING, "{energy:e}");
    }

    #[test]
    fn force_is_minus_the_gradient_of_the_energy() {
        let (p, vol) = lattice(7, 0.25);
        let one = SVector::repeat(1.0);
        let mut hg = Hourglass::build(&penalty(&p, &vol, 0.05, 0.2, &one, &pitch(7))).unwrap();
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
        at_rest(&mut hg, &u, &vol, &mut v);
        for m in [0usize, 10, 24, 48] {
            for c in 0..2 {
                let eps = 1e-9;
                let mut up = u.clone();
                up[m][c] += eps;
                let mut um = u.clone();
                um[m][c] -= eps;
                let d = (hg.energy(&up) - hg.energy(&um)) / (2.0 * eps);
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
    fn a_lattices_rows_share_patterns_and_keep_their_partners() {
        // a 48 × 48 lattice in [1, 2]², where every coordinate has one
        // exponent, as most of a large body's have
        let n = 48;
        let dx = 1.0 / (n - 1) as f64;
        let p: Vec<SVector<f64, 2>> = (0..n * n)
            .map(|k| SVector::<f64, 2>::new(1.0 + (k % n) as f64 * dx, 1.0 + (k / n) as f64 * dx))
            .collect();
        let vol = vec![dx * dx; p.len()];
        let (h, stretch) = (1.2 * dx, SVector::repeat(1.0));
        let hg =
            Hourglass::build(&penalty(&p, &vol, 0.1, h, &stretch, &SVector::repeat(dx))).unwrap();
        let search = Search::new(&p, h, &stretch);
        let mut pairs = 0;
        for i in 0..p.len() {
            let want: Vec<usize> = search.pairs(i).iter().map(|&j| j as usize).collect();
            assert_eq!(hg.pairs_of(i).collect::<Vec<_>>(), want, "particle {i}");
            pairs += want.len();
        }
        assert_eq!(hg.n_pairs(), pairs);
        // interior rows computed from the same rounded separations are
        // bitwise equal and stored once: 1296 patterns for 2304 rows
        // (the 540 rows near a side are each their own); a build that
        // shares nothing keeps 2304
        assert!(
            hg.n_patterns() < p.len() * 3 / 4,
            "{} of {}",
            hg.n_patterns(),
            p.len()
        );
        // a jittered lattice keeps about one pattern per row, with the
        // same partners
        let (p, vol) = lattice(24, 0.2);
        let h = 1.2 / 23.0;
        let hg = Hourglass::build(&penalty(&p, &vol, 0.1, h, &stretch, &pitch(24))).unwrap();
        let search = Search::new(&p, h, &stretch);
        assert!(hg.n_patterns() > p.len() * 9 / 10, "{}", hg.n_patterns());
        for i in 0..p.len() {
            let want: Vec<usize> = search.pairs(i).iter().map(|&j| j as usize).collect();
            assert_eq!(hg.pairs_of(i).collect::<Vec<_>>(), want, "particle {i}");
        }
    }

    #[test]
    fn the_checkerboard_is_resisted() {
        let (p, vol) = lattice(9, 0.0);
        let one = SVector::repeat(1.0);
        let mut hg =
            Hourglass::build(&penalty(&p, &vol, 0.01, 1.0 / 8.0, &one, &pitch(9))).unwrap();
        let u: Vec<SVector<f64, 2>> = (0..81)
            .map(|k| {
                let s = if (k % 9 + k / 9) % 2 == 0 { 1.0 } else { -1.0 };
                SVector::<f64, 2>::new(0.0, 1e-4 * s)
            })
            .collect();
        let mut v = vec![SVector::<f64, 2>::zeros(); p.len()];
        at_rest(&mut hg, &u, &vol, &mut v);
        // an interior particle is pushed back against its displacement
        let c = 40;
        assert!(v[c][1] * u[c][1] < 0.0);
        assert!(hg.energy(&u) > 0.0);
    }

    /// The 2D control assembled into one operator ([`Stencil`]) gives the
    /// pair form's force and stored energy, an independent evaluation of
    /// the same `Φ` (fit and sweep per pair): on a jittered and on a
    /// regular lattice, for a smooth field with a checkerboard on it, the
    /// accelerations agree to 1e-12 of the largest and the energies to
    /// 1e-12 (the sum's order differs). Mutation: a partner's first `σ`
    /// taken for its `σ_I` fails it (and the tests above).
    #[test]
    fn the_assembled_operator_is_the_pair_form() {
        // the regular lattice has interior rows, which take the first
        // one's pattern without being made again
        for (n, jitter) in [(11, 0.2), (24, 0.0)] {
            let (p, vol) = lattice(n, jitter);
            let one = SVector::repeat(1.0);
            let build = |assembled| {
                let h = 1.2 / (n - 1) as f64;
                Hourglass::build_with(&penalty(&p, &vol, 0.1, h, &one, &pitch(n)), None, assembled)
                    .expect("a fit per row")
            };
            let (mut a, mut b) = (build(true), build(false));
            assert!(a.is_assembled() && !b.is_assembled());
            let u: Vec<SVector<f64, 2>> = p
                .iter()
                .enumerate()
                .map(|(k, x)| {
                    let s = if (k % n + k / n) % 2 == 0 { 1.0 } else { -1.0 };
                    SVector::<f64, 2>::new(
                        (2.0 * x[0] + x[1]).sin() * 1e-3 + 1e-5 * s,
                        (x[0] * x[1]).cos() * 1e-3 - 2e-5 * s,
                    )
                })
                .collect();
            let v: Vec<SVector<f64, 2>> = u.iter().map(|u| u * 50.0).collect();
            let accelerate = |hg: &mut Hourglass<f64, 2>| {
                let mut out = vec![SVector::<f64, 2>::zeros(); p.len()];
                let all = all(p.len());
                hg.accelerate(&u, &v, &vol, 2000.0, 1e-4, &mut out, &all, &all);
                out
            };
            let (fa, fb) = (accelerate(&mut a), accelerate(&mut b));
            let big = fb.iter().map(|f| f.norm()).fold(0.0, f64::max);
            assert!(big > 0.0);
            for (k, (x, y)) in fa.iter().zip(&fb).enumerate() {
                assert!((x - y).norm() < 1e-12 * big, "particle {k}: {x} vs {y}");
            }
            let (ea, eb) = (a.energy(&u), b.energy(&u));
            assert!((ea - eb).abs() < 1e-12 * eb, "{ea} vs {eb}");
        }
    }

    /// On a lattice whose coordinates have many exponents (the unit
    /// square from 0), the assembled rows away from the sides are one
    /// pattern because the separations are snapped to the pitch
    /// ([`snapped`]): at most the rows within 8 pitches of a side plus
    /// one. Mutation: a pitch that is not the lattice's (snapping nothing)
    /// stores most rows apart and fails it.
    #[test]
    fn snapped_separations_make_the_interior_one_assembled_row() {
        let n = 40;
        let (p, vol) = lattice(n, 0.0);
        let (one, dx) = (SVector::repeat(1.0), 1.0 / (n - 1) as f64);
        let patterns = |pitch: f64| {
            Hourglass::build(&penalty(
                &p,
                &vol,
                0.1,
                1.2 * dx,
                &one,
                &SVector::repeat(pitch),
            ))
            .expect("a fit per row")
            .n_patterns()
        };
        let near_a_side = n * n - (n - 16) * (n - 16);
        let shared = patterns(dx);
        assert!(
            shared <= near_a_side + 1,
            "{shared} patterns, {near_a_side} rows near a side"
        );
        let apart = patterns(dx * 1.37);
        assert!(apart > near_a_side + (n - 16) * (n - 16) / 2, "{apart}");
    }

    /// The stored energy of a run of assembled rows, summed [`MIDDLE`] or
    /// [`NARROW`] rows at a time (the 512-bit kernel on a CPU with
    /// AVX-512F, the compiled walk of [`Stencil::energies`] on any), is
    /// each row's own, bit for bit; and the account's sum of the stored
    /// displacement ([`Hourglass::energy_of_stored`]) is the generic one's
    /// on the lattice and on its even and odd particles (no run). Also
    /// that the lattice's interior forms runs of both widths. Mutations:
    /// the kernel's product and sum fused into an FMA, or `|d|²` formed
    /// as `2 d_x²`, fail the bits.
    #[test]
    fn runs_of_assembled_rows_store_each_rows_own_energy() {
        let n = 80;
        let (p, vol) = lattice(n, 0.0);
        let (one, dx) = (SVector::repeat(1.0), 1.0 / (n - 1) as f64);
        let hg =
            Hourglass::build(&penalty(&p, &vol, 0.1, 1.2 * dx, &one, &pitch(n))).expect("built");
        let st = hg.stencil.as_ref().expect("assembled in 2D");
        let u: Vec<SVector<f64, 2>> = p
            .iter()
            .map(|x| {
                SVector::<f64, 2>::new(
                    f64::sin(7.0 * x[0] + 0.3) * 1e-3,
                    f64::cos(5.0 * x[1] * x[0]) * 1e-3,
                )
            })
            .collect();
        let alone = |k: usize| st.energies::<2, 1>(&u, k).map(|[e]| e.to_bits());
        let mut runs = 0;
        for k0 in 0..p.len() {
            if let Some(e) = st.energies::<2, NARROW>(&u, k0) {
                runs += 1;
                for (b, e) in e.iter().enumerate() {
                    assert_eq!(
                        Some(e.to_bits()),
                        alone(k0 + b),
                        "run of {NARROW} at {k0}, row {b}"
                    );
                }
            }
        }
        assert!(runs > p.len() / 2, "{runs} runs of {NARROW}");
        let parity = |k: usize| {
            let mask: Vec<bool> = (0..p.len()).map(|i| i % 2 == k).collect();
            Runs::from_mask(&mask)
        };
        let all = Runs::all(p.len());
        let generic = hg.energy_of(&u, &all).value();
        assert!(generic > 0.0);
        // the kernel on this CPU, if it has AVX-512F (the choice is the
        // process's: the sweep's test, which changes it too, waits)
        let _one = ISA
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        let before = crate::isa::isa();
        if crate::isa::choose(crate::isa::Isa::Avx512).is_ok() {
            let w = WideControl::at(hg.stencil.as_ref(), &u, 0..p.len()).expect("2D f64");
            let mut kernel = [0; 2];
            for k0 in 0..p.len() {
                if let Some(e) = w.energies::<MIDDLE>(k0) {
                    kernel[0] += 1;
                    for (b, e) in e.iter().enumerate() {
                        assert_eq!(
                            Some(e.to_bits()),
                            alone(k0 + b),
                            "kernel's {MIDDLE} at {k0}, {b}"
                        );
                    }
                }
                if let Some(e) = w.energies::<NARROW>(k0) {
                    kernel[1] += 1;
                    for (b, e) in e.iter().enumerate() {
                        assert_eq!(
                            Some(e.to_bits()),
                            alone(k0 + b),
                            "kernel's {NARROW} at {k0}, {b}"
                        );
                    }
                }
            }
            assert!(
                kernel[0] > p.len() / 2 && kernel[1] == runs,
                "{kernel:?} {runs}"
            );
        }
        for on in [crate::isa::Isa::Portable, crate::isa::Isa::Avx512] {
            if crate::isa::choose(on).is_err() {
                continue;
            }
            let stored = hg.energy_of_stored(&u, &all).value();
            assert_eq!(stored.to_bits(), generic.to_bits(), "{on:?}");
            let mut split = hg.energy_of_stored(&u, &parity(0));
            split.merge(&hg.energy_of_stored(&u, &parity(1)));
            assert_eq!(split.value().to_bits(), generic.to_bits(), "{on:?}");
        }
        crate::isa::choose(before).expect("the choice this process had");
    }

    /// The tests that change the process's choice of copies
    /// ([`crate::isa::choose`]) and count on it hold this.
    static ISA: std::sync::Mutex<()> = std::sync::Mutex::new(());

    /// A run of assembled rows swept [`NARROW`], [`MIDDLE`] or [`WIDE`] at
    /// a time gives each target the velocity its row alone gives, bit for
    /// bit:
    /// the whole lattice in one sweep (its interior in runs) against two
    /// sweeps over the even and the odd particles (no run: one row at a
    /// time), with every copy of the sweep this CPU runs
    /// ([`crate::isa`]: the AVX-512F copy takes runs of [`WIDE`], and of
    /// [`MIDDLE`] and [`NARROW`] in a chunk that is not one run, in its
    /// hand-written kernel), and the copies against each other. Also that a lattice's interior does form runs
    /// of both widths, so that the comparison tests them. Mutation: a lane
    /// summing its columns in another order (or adding another lane's
    /// `u_I`) fails the bits.
    #[test]
    fn runs_of_assembled_rows_are_swept_as_one_row_at_a_time() {
        use crate::isa::{self, Isa};
        let _one = ISA
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        let before = isa::isa();
        let n = 80;
        let (p, vol) = lattice(n, 0.0);
        let (one, dx) = (SVector::repeat(1.0), 1.0 / (n - 1) as f64);
        let mut hg =
            Hourglass::build(&penalty(&p, &vol, 0.1, 1.2 * dx, &one, &pitch(n))).expect("built");
        let st = hg.stencil.as_ref().expect("assembled in 2D");
        let runs = |lanes: usize| {
            (0..p.len() / lanes)
                .filter(|c| {
                    let r = c * lanes..(c + 1) * lanes;
                    is_run(&st.pattern[r.clone()], &st.first[r])
                })
                .count()
        };
        for lanes in [NARROW, MIDDLE, WIDE] {
            let r = runs(lanes);
            eprintln!("{r} runs of {lanes}: {} of {} rows", r * lanes, p.len());
            assert!(r * lanes > p.len() / 4, "{r} runs of {lanes}");
        }
        let u: Vec<SVector<f64, 2>> = p
            .iter()
            .map(|x| {
                SVector::<f64, 2>::new(
                    f64::sin(7.0 * x[0]) * 1e-3,
                    f64::cos(5.0 * x[1] * x[0]) * 1e-3,
                )
            })
            .collect();
        let v0: Vec<SVector<f64, 2>> = p
            .iter()
            .map(|x| SVector::<f64, 2>::new(x[1], -x[0]))
            .collect();
        // volumes that differ from lane to lane, so that a lane scaled by
        // another's fails the bits
        let vol: Vec<f64> = (vol.iter().enumerate())
            .map(|(i, v)| v * (1.0 + (i % 7) as f64 * 0.01))
            .collect();
        let sweep = |hg: &mut Hourglass<f64, 2>, targets: &Runs| {
            let mut v = v0.clone();
            hg.accelerate(&u, &v0, &vol, 2000.0, 1e-4, &mut v, &all(p.len()), targets);
            v
        };
        let parity = |k: usize| {
            let mask: Vec<bool> = (0..p.len()).map(|i| i % 2 == k).collect();
            Runs::from_mask(&mask)
        };
        let bits = |v: &[SVector<f64, 2>]| -> Vec<[u64; 2]> {
            v.iter().map(|x| [x[0].to_bits(), x[1].to_bits()]).collect()
        };
        let mut first: Option<Vec<[u64; 2]>> = None;
        for on in [Isa::Portable, Isa::Avx2, Isa::Avx512] {
            if isa::choose(on).is_err() {
                continue;
            }
            let whole = sweep(&mut hg, &all(p.len()));
            let (even, odd) = (sweep(&mut hg, &parity(0)), sweep(&mut hg, &parity(1)));
            for i in 0..p.len() {
                let alone = if i % 2 == 0 { even[i] } else { odd[i] };
                assert_eq!(
                    whole[i][0].to_bits(),
                    alone[0].to_bits(),
                    "{on:?}: particle {i}"
                );
                assert_eq!(
                    whole[i][1].to_bits(),
                    alone[1].to_bits(),
                    "{on:?}: particle {i}"
                );
            }
            match &first {
                None => first = Some(bits(&whole)),
                Some(b) => assert!(*b == bits(&whole), "{on:?} differs from the portable sweep"),
            }
        }
        isa::choose(before).expect("the choice this process had");
    }
}
