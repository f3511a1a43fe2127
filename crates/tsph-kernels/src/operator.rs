//! Corrected SPH operators from a source particle set to a target set.
//!
//! Taylor-SPH evaluates fields of one particle set at the positions of the
//! other (real → virtual in the first step, virtual → real in the second).
//! With a Lagrangian kernel the neighbours and weights never change, so each
//! operator is a sparse matrix built once from the reference configuration:
//!
//! * interpolation `f_I = Σ_J w_IJ f_J` with `w_IJ = W̃_IJ Ω_J` (eq. 18),
//! * gradient `∇f_I = Σ_J g_IJ f_J` with `g_IJ = L_I ∇W̃_IJ Ω_J` (eq. 19–20
//!   applied to the Shepard kernel, see [`Correction::Complete`]).

use crate::{CellList, Kernel, KernelShape, Real};
use nalgebra::{SMatrix, SVector};
use rayon::prelude::*;

/// Which consistency corrections an operator applies.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(rename_all = "snake_case")
)]
pub enum Correction {
    /// Shepard interpolation (eq. 18) and the matrix correction of eq. (20)
    /// applied to the gradient of the Shepard kernel (Bonet & Lok 1999):
    ///
    /// ```text
    /// a_IJ = ∇W_IJ − W̃_IJ Σ_K ∇W_IK Ω_K         (= S_I ∇W̃_IJ, Σ_J a_IJ Ω_J = 0)
    /// L_I  = ( Σ_J a_IJ ⊗ (X_J − X_I) Ω_J )⁻¹
    /// g_IJ = L_I a_IJ Ω_J
    /// ```
    ///
    /// The interpolation reproduces constants and the gradient reproduces
    /// constant and linear fields exactly at every target, boundary targets
    /// included. This is the default and what `../shared/notes/method.md`
    /// asks for.
    #[default]
    Complete,
    /// Eq. (19)–(20) taken literally: Shepard interpolation and the matrix
    /// correction of the raw kernel gradient, `g_IJ = M_I⁻¹ ∇W_IJ Ω_J` with
    /// `M_I = Σ_J ∇W_IJ ⊗ (X_J − X_I) Ω_J`. Exact for linear fields only where
    /// `Σ_J ∇W_IJ Ω_J = 0`, i.e. away from boundaries. Kept to show why the
    /// complete correction is needed.
    GradientMatrixOnly,
    /// No correction: eq. (15) and the raw kernel gradient `Σ_J ∇W_IJ Ω_J f_J`.
    None,
}

/// Errors raised while building an operator.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum OperatorError {
    /// A target particle has no source particle within the support radius.
    #[error(
        "target particle {target} at {position:?} has no source particle within the support radius {radius} m; increase the smoothing length or check the particle layout"
    )]
    NoNeighbours {
        /// Index of the target particle.
        target: usize,
        /// Its reference position (m).
        position: Vec<f64>,
        /// The search radius (m).
        radius: f64,
    },
    /// The gradient correction matrix of a target is singular: its source
    /// neighbours do not span the space (too few, or collinear in 2D).
    #[error(
        "the gradient correction matrix of target particle {target} at {position:?} is singular ({neighbours} source neighbours); increase the smoothing length or check the particle layout"
    )]
    SingularCorrection {
        /// Index of the target particle.
        target: usize,
        /// Its reference position (m).
        position: Vec<f64>,
        /// Number of source neighbours found.
        neighbours: usize,
    },
    /// Source positions and volumes differ in length.
    #[error("{positions} source positions but {volumes} source volumes")]
    LengthMismatch {
        /// Number of positions.
        positions: usize,
        /// Number of volumes.
        volumes: usize,
    },
}

/// Parameters of an operator.
#[derive(Clone, Copy, Debug)]
pub struct OperatorSettings<T> {
    /// Smoothing length `h` (m).
    pub smoothing_length: T,
    /// Neighbours are sources with `|X_J − X_I| ≤ κ h`; `κ` (dimensionless,
    /// the paper's "κ", default 2 = the full support of the B-spline).
    pub support_factor: T,
    /// Which corrections to apply.
    pub correction: Correction,
    /// Per-axis stretch of the kernel (dimensionless, default `[1, 1, 1]`;
    /// the first `D` entries are used). With stretch `a`, the kernel is
    /// evaluated on the scaled separation, `W(|A⁻¹ (X_J − X_I)|)` with
    /// `A = diag(a)`: an ellipsoidal support of semi-axes `κ h a_d`, the
    /// tensor smoothing length of adaptive SPH (Owen, Villumsen, Shapiro &
    /// Martel 1998, ApJS 116:155). A lattice whose spacings differ per axis
    /// (a beam 0.05 m along by 0.01 m across) then sees the same number of
    /// neighbours per axis. The corrections make the operators exact for
    /// linear fields for any stretch.
    pub stretch: [T; 3],
    /// The kernel's shape (default [`KernelShape::Radial`], the paper's).
    /// With [`KernelShape::TensorProduct`] the support truncated at `κh` is
    /// the box `max_d |X_J − X_I|_d ≤ κh` (stretched like the round one).
    pub kernel: KernelShape,
    /// The pitch (m, per axis; the first `D` entries are used) of a
    /// lattice the separations `X_J − X_I` are snapped to, or `None`
    /// (the default): each component within a few units in the last
    /// place of the largest coordinate of a multiple of the pitch is set
    /// to that multiple ([`snapped`]) before the kernel, the neighbour
    /// test and the moments see it. On a lattice the separations of one
    /// offset then have the same bits wherever the pair lies (computed
    /// from positions they differ in the last bits with the coordinates'
    /// magnitudes), so every interior row comes out bitwise equal: one
    /// stored pattern, and runs of consecutive targets of the same
    /// pattern that a step sums a few targets at a time. The scheme's
    /// operators snap to half the lattice spacing, the offset of the
    /// virtual lattice from the real one. A separation of an irregular
    /// set moves by no more than its own rounding.
    pub snap: Option<[T; 3]>,
}

/// The separation `s = X_J − X_I` with each component within `tol` of a
/// multiple of the pitch `pitch` (per axis) set to that multiple: on a
/// lattice the separations of the same offset then have the same bits
/// wherever they are. `tol` is a few units in the last place of the
/// largest coordinate ([`snap_tolerance`]), the positions' own rounding.
/// The one snap of the operators ([`OperatorSettings::snap`]) and of the
/// hourglass control's assembled rows.
#[inline]
pub fn snapped<T: Real, const D: usize>(
    s: SVector<T, D>,
    pitch: &SVector<T, D>,
    tol: T,
) -> SVector<T, D> {
    SVector::from_fn(|d, _| {
        let on = (s[d] / pitch[d]).round() * pitch[d];
        if (s[d] - on).abs() <= tol { on } else { s[d] }
    })
}

/// Whether rows stored by pattern (a pattern index and a first column
/// each, `pattern` and `first` of consecutive rows) form a run: one
/// pattern, row `k` reading the columns of the first row shifted by `k`.
/// The test of [`Operator::run_row`] and of the hourglass control's
/// assembled rows.
#[inline]
pub fn is_run(pattern: &[u32], first: &[u32]) -> bool {
    pattern.iter().all(|&q| q == pattern[0])
        && first
            .iter()
            .enumerate()
            .all(|(k, &f)| f as usize == first[0] as usize + k)
}

/// The tolerance of [`snapped`] for the points `sets`: 8 units in the last
/// place of their largest coordinate (in magnitude).
pub fn snap_tolerance<T: Real, const D: usize>(sets: &[&[SVector<T, D>]]) -> T {
    sets.iter()
        .flat_map(|s| s.iter())
        .flat_map(|x| x.iter().map(|c| c.abs()))
        .fold(T::zero(), |a, c| a.max(c))
        * T::default_epsilon()
        * T::of(8.0)
}

/// The snap of a build from `sources` to `targets` under `settings`
/// ([`snapped`] at its pitch and tolerance; the identity without a snap):
/// what [`Operator::build_rows`] and [`Operator::readers`] apply to every
/// separation.
fn snap_of<T: Real, const D: usize>(
    settings: &OperatorSettings<T>,
    sources: &[SVector<T, D>],
    targets: &[SVector<T, D>],
) -> impl Fn(SVector<T, D>) -> SVector<T, D> + Sync {
    let snap = settings.snap.map(|p| {
        (
            SVector::from_fn(|d, _| p[d]),
            snap_tolerance(&[sources, targets]),
        )
    });
    move |s| snap.as_ref().map_or(s, |(p, tol)| snapped(s, p, *tol))
}

impl<T: Real> OperatorSettings<T> {
    /// Isotropic settings: smoothing length `h` (m), support factor 2, the
    /// complete correction, no stretch.
    pub fn isotropic(h: T) -> Self {
        Self {
            smoothing_length: h,
            support_factor: T::of(2.0),
            correction: Correction::Complete,
            stretch: [T::one(); 3],
            kernel: KernelShape::Radial,
            snap: None,
        }
    }
}

/// A sparse, precomputed, corrected SPH operator from `n_sources` source
/// particles to `n_targets` target particles: one row per target, its
/// sources in increasing index order.
///
/// A row is stored as its first source and its *pattern*: the sources
/// relative to the first, the weights and the gradients. Rows whose
/// patterns are bitwise equal share one stored pattern. On a lattice every
/// interior target sees the same neighbourhood, and rows computed from
/// the same rounded separations come out bitwise equal: the shear band's
/// 10⁶-particle operators keep about 4500 patterns per operator, so a
/// step reads 8 B per target (a pattern index and a first source) instead
/// of 28 B per pair (measured by `tsph bench`). The sharing is exact: a
/// shared row is the row that was computed, so results do not change by
/// a bit. A scattered set simply keeps one pattern per row.
#[derive(Clone, Debug)]
pub struct Operator<T, const D: usize> {
    n_sources: usize,
    /// The number of source–target pairs over all rows.
    n_pairs: usize,
    /// Per target: the index of its pattern.
    pattern: Vec<u32>,
    /// Per target: its first source.
    first: Vec<u32>,
    /// Pattern `p` is entries `starts[p]..starts[p + 1]` of the arrays
    /// below.
    starts: Vec<usize>,
    /// Sources relative to the row's first.
    relative: Vec<u32>,
    weights: Vec<T>,
    gradients: Vec<SVector<T, D>>,
}

/// One row of an [`Operator`]: the sources of one target and their weights.
/// Source `k` is `first + relative[k]` ([`Row::source`]).
#[derive(Clone, Copy, Debug)]
pub struct Row<'a, T, const D: usize> {
    /// The row's first (smallest) source index.
    pub first: u32,
    /// Source indices relative to `first`, increasing (the first is 0).
    pub relative: &'a [u32],
    /// Interpolation weights `w_IJ = W̃_IJ Ω_J` (dimensionless).
    pub weights: &'a [T],
    /// Gradient weights `g_IJ` (m⁻¹).
    pub gradients: &'a [SVector<T, D>],
}

impl<T, const D: usize> Row<'_, T, D> {
    /// The index of source `k` of the row.
    #[inline(always)]
    pub fn source(&self, k: usize) -> usize {
        (self.first + self.relative[k]) as usize
    }

    /// The largest source index of the row (sources increase; 0 for an
    /// empty row).
    #[inline(always)]
    pub fn last(&self) -> usize {
        self.relative
            .last()
            .map_or(0, |&r| (self.first + r) as usize)
    }

    /// The number of sources.
    #[inline(always)]
    pub fn len(&self) -> usize {
        self.relative.len()
    }

    /// True for a row without sources: only a row that
    /// [`Operator::build_rows`] did not build.
    #[inline(always)]
    pub fn is_empty(&self) -> bool {
        self.relative.is_empty()
    }

    /// The row of target `b` of a run whose first target's row this is
    /// ([`Operator::run_row`]): the same pattern, its sources shifted by
    /// `b`.
    #[inline(always)]
    pub fn shifted(&self, b: usize) -> Self {
        Self {
            first: self.first + b as u32,
            ..*self
        }
    }
}

/// The stretch of `settings` per axis and the isotropic settings of a
/// build on the scaled points `ξ = A⁻¹X`; `None` without a stretch.
fn unstretched<T: Real, const D: usize>(
    settings: &OperatorSettings<T>,
) -> Option<(SVector<T, D>, OperatorSettings<T>)> {
    let a: SVector<T, D> = SVector::from_fn(|d, _| settings.stretch[d]);
    // the pitch in the scaled frame
    let snap = settings.snap.map(|p| {
        let mut q = p;
        for d in 0..D {
            q[d] = p[d] / a[d];
        }
        q
    });
    let iso = OperatorSettings {
        stretch: [T::one(); 3],
        snap,
        ..*settings
    };
    a.iter().any(|&s| s != T::one()).then_some((a, iso))
}

/// Whether a source at separation `d` (source minus target) is one of
/// the target's neighbours: inside the support truncated at `κh` with a
/// non-zero weight (a source exactly at the support edge has zero
/// weight). The one test of [`Operator::build_rows`] and
/// [`Operator::readers`], so that the readers are exactly the rows.
fn is_neighbour<T: Real, const D: usize>(
    kernel: &Kernel<T, D>,
    kappa: T,
    d: &SVector<T, D>,
) -> bool {
    kernel.within(d, kappa) && kernel.value(d) > T::zero()
}

/// The targets whose rows an operator build computes at a time
/// ([`Operator::build_rows`]; also the hourglass control's): enough work
/// per block for every thread, few enough rows in flight that they cost
/// no more than a few megabytes.
pub const BUILD_BLOCK: usize = 8192;

/// Finds a row already stored by the bits of its values: a hash of the
/// row's relative sources and of its values' bits picks the candidates,
/// which the caller compares bit for bit, so a row is shared only with a
/// row that is the same to the last bit and results cannot change. The one
/// deduplication of the operators' patterns ([`Operator`]) and of the
/// hourglass control's rows. Hand-written: the standard library's
/// `HashMap` keyed by the row itself would store every row twice, and
/// floats are not `Hash`.
#[derive(Debug, Default)]
pub struct RowInterner {
    index: std::collections::HashMap<u64, Vec<u32>>,
    len: u32,
}

impl RowInterner {
    /// An empty interner.
    pub fn new() -> Self {
        Self::default()
    }

    /// The hash of a row with sources `relative` and values `values`
    /// (their bits: `0.0` and `-0.0` differ, as they may in a result).
    pub fn key<T: Real>(relative: &[u32], values: impl IntoIterator<Item = T>) -> u64 {
        use std::hash::{Hash, Hasher};
        let mut h = std::collections::hash_map::DefaultHasher::new();
        relative.hash(&mut h);
        for x in values {
            x.to_f64().to_bits().hash(&mut h);
        }
        h.finish()
    }

    /// `Ok(p)` for the first stored row `p` of hash `key` for which
    /// `same(p)` holds; else `Err(p)`, the index (the number of rows
    /// stored so far) under which the caller must store the new row,
    /// now registered under `key`.
    pub fn find_or_add(&mut self, key: u64, same: impl Fn(u32) -> bool) -> Result<u32, u32> {
        if let Some(&p) = self
            .index
            .get(&key)
            .and_then(|c| c.iter().find(|&&p| same(p)))
        {
            return Ok(p);
        }
        let p = self.len;
        self.len += 1;
        self.index.entry(key).or_default().push(p);
        Err(p)
    }

    /// The number of distinct rows stored.
    pub fn len(&self) -> usize {
        self.len as usize
    }

    /// True before the first row.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

/// Whether `a` and `b` hold the same floats bit for bit.
pub fn same_bits<T: Real>(a: &[T], b: &[T]) -> bool {
    a.len() == b.len()
        && a.iter()
            .zip(b)
            .all(|(x, y)| x.to_f64().to_bits() == y.to_f64().to_bits())
}

/// Rows stored once per distinct pattern, in target order (see
/// [`Operator`]; the sharing is [`RowInterner`]'s).
struct Patterns<T, const D: usize> {
    index: RowInterner,
    starts: Vec<usize>,
    relative: Vec<u32>,
    weights: Vec<T>,
    gradients: Vec<SVector<T, D>>,
}

impl<T: Real, const D: usize> Patterns<T, D> {
    fn new() -> Self {
        Self {
            index: RowInterner::new(),
            starts: vec![0],
            relative: Vec::new(),
            weights: Vec::new(),
            gradients: Vec::new(),
        }
    }

    /// Frees the arrays' spare capacity (they grow by doubling).
    fn shrink(&mut self) {
        self.index = RowInterner::new();
        self.starts.shrink_to_fit();
        self.relative.shrink_to_fit();
        self.weights.shrink_to_fit();
        self.gradients.shrink_to_fit();
    }

    /// The pattern of a row with `relative` sources, weights `w` and
    /// gradients `g`: an existing one when bitwise equal, else a new one.
    fn insert(&mut self, relative: &[u32], w: &[T], g: &[SVector<T, D>]) -> u32 {
        let values = w.iter().chain(g.iter().flat_map(|x| x.iter())).copied();
        let key = RowInterner::key(relative, values);
        let (starts, rel, weights, gradients) =
            (&self.starts, &self.relative, &self.weights, &self.gradients);
        let same = |p: u32| {
            let (a, b) = (starts[p as usize], starts[p as usize + 1]);
            rel[a..b] == *relative
                && same_bits(&weights[a..b], w)
                && (gradients[a..b].iter().zip(g))
                    .all(|(x, y)| same_bits(x.as_slice(), y.as_slice()))
        };
        match self.index.find_or_add(key, same) {
            Ok(p) => p,
            Err(p) => {
                self.relative.extend_from_slice(relative);
                self.weights.extend_from_slice(w);
                self.gradients.extend_from_slice(g);
                self.starts.push(self.relative.len());
                p
            }
        }
    }
}

/// The relative pivot tolerance of [`invert`]: a pivot at most this many
/// machine epsilons times the largest entry of the matrix makes it
/// singular (2.2e-13 in `f64`, 1.2e-4 in `f32`).
pub const PIVOT_TOLERANCE_EPSILONS: f64 = 1e3;

/// Inverts the `q × q` matrix `a` (row-major, overwritten) into `inv`
/// (row-major, `q²` entries) by Gauss–Jordan elimination with partial
/// pivoting (the first largest pivot of each column). Returns `false` when
/// the matrix is not finite or a pivot is at most
/// [`PIVOT_TOLERANCE_EPSILONS`] `ε` times its largest entry. The one
/// inverse of the project: the operators' correction matrices
/// ([`try_inverse`]) and the hourglass control's moment matrices use it.
/// Hand-written because nalgebra's `try_inverse` on a generic `D` needs
/// `DimMin` bounds that would leak into every generic signature above this
/// crate, and its LU on a dynamic matrix would allocate per target.
pub fn invert<T: Real>(a: &mut [T], inv: &mut [T], q: usize) -> bool {
    for r in 0..q {
        for c in 0..q {
            inv[r * q + c] = if r == c { T::one() } else { T::zero() };
        }
    }
    let scale = a[..q * q].iter().fold(T::zero(), |s, x| s.max(x.abs()));
    if scale <= T::zero() || !scale.is_finite() {
        return false;
    }
    let tol = scale * T::default_epsilon() * T::of(PIVOT_TOLERANCE_EPSILONS);
    for col in 0..q {
        let mut piv = col;
        for r in col + 1..q {
            if a[r * q + col].abs() > a[piv * q + col].abs() {
                piv = r;
            }
        }
        if a[piv * q + col].abs() <= tol {
            return false;
        }
        if piv != col {
            for c in 0..q {
                a.swap(col * q + c, piv * q + c);
                inv.swap(col * q + c, piv * q + c);
            }
        }
        let p = a[col * q + col];
        for c in 0..q {
            a[col * q + c] /= p;
            inv[col * q + c] /= p;
        }
        for r in 0..q {
            if r != col {
                let f = a[r * q + col];
                if f != T::zero() {
                    for c in 0..q {
                        let (ac, ic) = (a[col * q + c], inv[col * q + c]);
                        a[r * q + c] -= f * ac;
                        inv[r * q + c] -= f * ic;
                    }
                }
            }
        }
    }
    true
}

/// The inverse of a small square matrix by [`invert`]; `None` when it is
/// singular to [`PIVOT_TOLERANCE_EPSILONS`].
pub fn try_inverse<T: Real, const D: usize>(m: &SMatrix<T, D, D>) -> Option<SMatrix<T, D, D>> {
    let mut a = [T::zero(); 9];
    let mut inv = [T::zero(); 9];
    for r in 0..D {
        for c in 0..D {
            a[r * D + c] = m[(r, c)];
        }
    }
    invert(&mut a[..D * D], &mut inv[..D * D], D)
        .then(|| SMatrix::<T, D, D>::from_fn(|r, c| inv[r * D + c]))
}

impl<T: Real, const D: usize> Operator<T, D> {
    /// Builds the operator from `sources` (reference positions, m, and
    /// volumes `Ω_J = m_J/ρ_J`, mᴰ) to `targets` (reference positions, m).
    ///
    /// Work is O((N_s + N_t) · neighbours), parallel over targets, and the
    /// result does not depend on the number of threads.
    pub fn build(
        source_positions: &[SVector<T, D>],
        source_volumes: &[T],
        target_positions: &[SVector<T, D>],
        settings: &OperatorSettings<T>,
    ) -> Result<Self, OperatorError> {
        Self::build_rows(
            source_positions,
            source_volumes,
            target_positions,
            settings,
            None,
        )
    }

    /// [`Operator::build`] of the rows `rows` only (`rows[i]` for target
    /// `i`; every row with `None`): the other rows are empty, and each
    /// built row is the row [`Operator::build`] computes, bit for bit (a
    /// row depends only on the positions, the volumes and the settings).
    /// What one rank of a distributed run builds: the rows of its own
    /// targets, so that its operators take memory in proportion to its
    /// block. An error is the first among the built rows.
    ///
    /// # Panics
    /// When `rows` is not one flag per target.
    pub fn build_rows(
        source_positions: &[SVector<T, D>],
        source_volumes: &[T],
        target_positions: &[SVector<T, D>],
        settings: &OperatorSettings<T>,
        rows: Option<&[bool]>,
    ) -> Result<Self, OperatorError> {
        if let Some(r) = rows {
            assert_eq!(r.len(), target_positions.len(), "one flag per target");
        }
        if source_positions.len() != source_volumes.len() {
            return Err(OperatorError::LengthMismatch {
                positions: source_positions.len(),
                volumes: source_volumes.len(),
            });
        }
        if let Some((a, iso)) = unstretched::<T, D>(settings) {
            // Build on the scaled points ξ = A⁻¹X with an isotropic kernel,
            // then map back: ∇_X = A⁻¹ ∇_ξ. Volumes scale by det A⁻¹ (this
            // cancels in the corrected operators).
            let det = a.iter().fold(T::one(), |p, &s| p * s);
            let scale = |x: &SVector<T, D>| x.component_div(&a);
            let sp: Vec<SVector<T, D>> = source_positions.iter().map(scale).collect();
            let sv: Vec<T> = source_volumes.iter().map(|&v| v / det).collect();
            let tp: Vec<SVector<T, D>> = target_positions.iter().map(scale).collect();
            let mut op = Self::build_rows(&sp, &sv, &tp, &iso, rows).map_err(|e| match e {
                OperatorError::NoNeighbours { target, radius, .. } => OperatorError::NoNeighbours {
                    target,
                    position: target_positions[target]
                        .iter()
                        .map(|v| v.to_f64())
                        .collect(),
                    radius,
                },
                OperatorError::SingularCorrection {
                    target, neighbours, ..
                } => OperatorError::SingularCorrection {
                    target,
                    position: target_positions[target]
                        .iter()
                        .map(|v| v.to_f64())
                        .collect(),
                    neighbours,
                },
                other => other,
            })?;
            for g in &mut op.gradients {
                *g = g.component_div(&a);
            }
            return Ok(op);
        }
        let kernel = Kernel::<T, D>::new(settings.kernel, settings.smoothing_length);
        let kappa = settings.support_factor;
        let radius = kernel.search_radius(kappa);
        let grid = CellList::new(source_positions, radius);
        let snap = snap_of(settings, source_positions, target_positions);
        // the separation source minus target every test and value sees
        let sep = |j: u32, x: &SVector<T, D>| snap(source_positions[j as usize] - x);
        type RowData<T, const D: usize> = (Vec<u32>, Vec<T>, Vec<SVector<T, D>>);
        let row = |i: usize, x: &SVector<T, D>| -> Result<RowData<T, D>, OperatorError> {
            if rows.is_some_and(|r| !r[i]) {
                return Ok((Vec::new(), Vec::new(), Vec::new()));
            }
            let mut nb = Vec::new();
            grid.within(x, radius, &mut nb);
            // A source exactly at the support edge has zero weight: drop it.
            nb.retain(|&j| is_neighbour(&kernel, kappa, &sep(j, x)));
            let pos = || x.iter().map(|v| v.to_f64()).collect::<Vec<_>>();
            if nb.is_empty() {
                return Err(OperatorError::NoNeighbours {
                    target: i,
                    position: pos(),
                    radius: radius.to_f64(),
                });
            }
            let w: Vec<T> = nb.iter().map(|&j| kernel.value(&sep(j, x))).collect();
            // the gradient at target minus source: `−sep`, which is
            // `x − X_J` to the bit (and snaps symmetrically)
            let dw: Vec<SVector<T, D>> = nb.iter().map(|&j| kernel.gradient(&-sep(j, x))).collect();
            let vol: Vec<T> = nb.iter().map(|&j| source_volumes[j as usize]).collect();
            let shep: T = w.iter().zip(&vol).fold(T::zero(), |s, (w, v)| s + *w * *v);
            let mut weights = Vec::with_capacity(nb.len());
            let mut grads = Vec::with_capacity(nb.len());
            match settings.correction {
                Correction::None => {
                    for k in 0..nb.len() {
                        weights.push(w[k] * vol[k]);
                        grads.push(dw[k] * vol[k]);
                    }
                }
                Correction::Complete | Correction::GradientMatrixOnly => {
                    let dsum = dw
                        .iter()
                        .zip(&vol)
                        .fold(SVector::<T, D>::zeros(), |s, (g, v)| s + g * *v);
                    let a: Vec<SVector<T, D>> = if settings.correction == Correction::Complete {
                        (0..nb.len())
                            .map(|k| dw[k] - dsum * (w[k] / shep))
                            .collect()
                    } else {
                        dw.clone()
                    };
                    let mut m = SMatrix::<T, D, D>::zeros();
                    for k in 0..nb.len() {
                        m += a[k] * sep(nb[k], x).transpose() * vol[k];
                    }
                    let l = try_inverse(&m).ok_or_else(|| OperatorError::SingularCorrection {
                        target: i,
                        position: pos(),
                        neighbours: nb.len(),
                    })?;
                    for k in 0..nb.len() {
                        weights.push(w[k] * vol[k] / shep);
                        grads.push(l * a[k] * vol[k]);
                    }
                }
            }
            Ok((nb, weights, grads))
        };
        let n = target_positions.len();
        let (mut pattern, mut first) = (Vec::with_capacity(n), Vec::with_capacity(n));
        let mut patterns = Patterns::new();
        let mut n_pairs = 0;
        let mut relative = Vec::new();
        // rows are computed in parallel a block of targets at a time and
        // stored before the next block: the rows in flight, each a few
        // hundred bytes in their own allocations, were the whole body's
        // (the build's peak, and heap the allocator kept resident after it)
        for (b, block) in target_positions.chunks(BUILD_BLOCK).enumerate() {
            let rows: Vec<Result<RowData<T, D>, OperatorError>> = (block.par_iter().enumerate())
                .map(|(k, x)| row(b * BUILD_BLOCK + k, x))
                .collect();
            for r in rows {
                let (nb, w, g) = r?;
                let lo = nb.iter().copied().min().unwrap_or(0);
                relative.clear();
                relative.extend(nb.iter().map(|&j| j - lo));
                pattern.push(patterns.insert(&relative, &w, &g));
                first.push(lo);
                n_pairs += nb.len();
            }
        }
        patterns.shrink();
        Ok(Self {
            n_sources: source_positions.len(),
            n_pairs,
            pattern,
            first,
            starts: patterns.starts,
            relative: patterns.relative,
            weights: patterns.weights,
            gradients: patterns.gradients,
        })
    }

    /// The targets whose rows read any of the sources `of` (one flag per
    /// target): those within the kernel's support of one of them, by the
    /// test [`Operator::build`] applies to each source–target pair, so
    /// that building these rows gives every row that reads `of`. O(|of| ·
    /// neighbours) after an O(N_t) cell list of the targets.
    pub fn readers(
        source_positions: &[SVector<T, D>],
        target_positions: &[SVector<T, D>],
        settings: &OperatorSettings<T>,
        of: &[usize],
    ) -> Vec<bool> {
        if let Some((a, iso)) = unstretched::<T, D>(settings) {
            // the scaled points of `build`
            let scale = |x: &SVector<T, D>| x.component_div(&a);
            let sp: Vec<SVector<T, D>> = source_positions.iter().map(scale).collect();
            let tp: Vec<SVector<T, D>> = target_positions.iter().map(scale).collect();
            return Self::readers(&sp, &tp, &iso, of);
        }
        let kernel = Kernel::<T, D>::new(settings.kernel, settings.smoothing_length);
        let kappa = settings.support_factor;
        let radius = kernel.search_radius(kappa);
        let grid = CellList::new(target_positions, radius);
        let snap = snap_of(settings, source_positions, target_positions);
        let mut out = vec![false; target_positions.len()];
        let mut nb = Vec::new();
        for &j in of {
            nb.clear();
            // the distance test is symmetric: |x_I − x_J|² in either order
            grid.within(&source_positions[j], radius, &mut nb);
            for &i in &nb {
                // the separation `build` tests, the same operands and order
                let d = snap(source_positions[j] - target_positions[i as usize]);
                if is_neighbour(&kernel, kappa, &d) {
                    out[i as usize] = true;
                }
            }
        }
        out
    }

    /// Number of target particles (rows).
    pub fn n_targets(&self) -> usize {
        self.pattern.len()
    }

    /// Number of distinct row patterns stored (at most
    /// [`Operator::n_targets`]; see [`Operator`]).
    pub fn n_patterns(&self) -> usize {
        self.starts.len() - 1
    }

    /// Number of source particles (columns).
    pub fn n_sources(&self) -> usize {
        self.n_sources
    }

    /// Total number of source–target pairs over all rows (shared
    /// patterns counted once per row).
    pub fn n_pairs(&self) -> usize {
        self.n_pairs
    }

    /// The bytes of the stored operator (per target a pattern index and a
    /// first source; per pattern its start, relative sources, weights and
    /// gradients): what applying it once reads.
    pub fn bytes(&self) -> usize {
        use std::mem::size_of_val;
        size_of_val(self.pattern.as_slice())
            + size_of_val(self.first.as_slice())
            + size_of_val(self.starts.as_slice())
            + size_of_val(self.relative.as_slice())
            + size_of_val(self.weights.as_slice())
            + size_of_val(self.gradients.as_slice())
    }

    /// The row of target `i`.
    #[inline]
    pub fn row(&self, i: usize) -> Row<'_, T, D> {
        let p = self.pattern[i] as usize;
        let (a, b) = (self.starts[p], self.starts[p + 1]);
        Row {
            first: self.first[i],
            relative: &self.relative[a..b],
            weights: &self.weights[a..b],
            gradients: &self.gradients[a..b],
        }
    }

    /// The row of targets `i..i + n` when they form a run: one pattern,
    /// target `i + k` reading the sources of target `i` shifted by `k`
    /// (`first + k`). The row returned is target `i`'s; `None` when the
    /// targets are not such a run or `i + n` passes the last target. On a
    /// lattice in raster order with snapped separations
    /// ([`OperatorSettings::snap`]) the interior targets of a lattice row
    /// are one run, which a step sums a few targets at a time: each
    /// pattern entry is then read once for all of them, and their sources
    /// are consecutive.
    #[inline]
    pub fn run_row(&self, i: usize, n: usize) -> Option<Row<'_, T, D>> {
        let p = self.pattern.get(i..i + n)?;
        is_run(p, &self.first[i..i + n]).then(|| self.row(i))
    }

    /// Corrected interpolation of any linear quantity (scalars, vectors,
    /// tensors): `out[I] = Σ_J w_IJ f[J]`. Parallel over targets and
    /// deterministic (each target sums its sources in a fixed order).
    pub fn interpolate<V>(&self, f: &[V], zero: V, out: &mut [V])
    where
        V: Copy + Send + Sync + std::ops::Add<Output = V> + std::ops::Mul<T, Output = V>,
    {
        assert_eq!(f.len(), self.n_sources);
        assert_eq!(out.len(), self.n_targets());
        out.par_iter_mut().enumerate().for_each(|(i, o)| {
            let r = self.row(i);
            let mut s = zero;
            for k in 0..r.len() {
                s = s + f[r.source(k)] * r.weights[k];
            }
            *o = s;
        });
    }

    /// Corrected gradient of a scalar field: `out[I] = Σ_J g_IJ f[J]` (unit
    /// of `f` per m).
    pub fn gradient(&self, f: &[T], out: &mut [SVector<T, D>]) {
        assert_eq!(f.len(), self.n_sources);
        assert_eq!(out.len(), self.n_targets());
        out.par_iter_mut().enumerate().for_each(|(i, o)| {
            let r = self.row(i);
            let mut s = SVector::<T, D>::zeros();
            for k in 0..r.len() {
                s += r.gradients[k] * f[r.source(k)];
            }
            *o = s;
        });
    }

    /// The largest deviation, over all targets, of the operator from exact
    /// reproduction: returns `(max_I |Σ_J w_IJ − 1|, max_I ‖Σ_J g_IJ‖,
    /// max_I ‖Σ_J g_IJ ⊗ (X_J − X_I) − 1‖)`, i.e. the errors in interpolating
    /// a constant, differentiating a constant and differentiating a linear
    /// field (the last two scaled by the support radius to be
    /// dimensionless).
    pub fn consistency_defects(
        &self,
        source_positions: &[SVector<T, D>],
        target_positions: &[SVector<T, D>],
        support_radius: T,
    ) -> (T, T, T) {
        let mut e0 = T::zero();
        let mut e1 = T::zero();
        let mut e2 = T::zero();
        for (i, x) in target_positions.iter().enumerate() {
            let r = self.row(i);
            let mut ws = T::zero();
            let mut gs = SVector::<T, D>::zeros();
            let mut m = SMatrix::<T, D, D>::zeros();
            for k in 0..r.len() {
                let dx = source_positions[r.source(k)] - x;
                ws += r.weights[k];
                gs += r.gradients[k];
                m += r.gradients[k] * dx.transpose();
            }
            e0 = e0.max((ws - T::one()).abs());
            e1 = e1.max(gs.norm() * support_radius);
            e2 = e2.max((m - SMatrix::<T, D, D>::identity()).norm());
        }
        (e0, e1, e2)
    }
}
