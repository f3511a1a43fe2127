//! The first step: real → virtual particles (paper eq. 22).

use super::coefficients::Coefficients;
use super::gather::{image, row_sums, source};
use super::sources::screened_source;
use super::wide::{self, WIDE};
use super::workspace::{Half, chunks};
use crate::boundary::mirror::Ghosts;
use crate::numerics::{strain_rate, stress_dot};
use crate::state::{State, StressArray};
use rayon::prelude::*;
use tsph_kernels::nalgebra::{SMatrix, SVector};
use tsph_kernels::{Operator, Real, Row};
use tsph_materials::Sym3;

/// The real particles' fields the first step reads: the state at `tⁿ`, the
/// sources at `tⁿ` ([`super::real_sources`]) and the body force density.
#[derive(Clone, Copy)]
pub struct RealFields<'a, T, const D: usize> {
    /// The state at `tⁿ`.
    pub state: &'a State<T, D>,
    /// Stress source at `tⁿ` (Pa/s).
    pub source: &'a StressArray<T, D>,
    /// `ε̄̇vp` at `tⁿ` (1/s).
    pub eq_rate: &'a [T],
    /// Body force density (N/mᴰ), read when loads act.
    pub body: &'a [SVector<T, D>],
}

crate::isa::dispatched! {
    /// `U^{n+½} = Ũⁿ + Δt/2 (S̃ⁿ − ∇̃·Fⁿ)` at every virtual particle from the
    /// real particles and their images `images` through `r2v` (eq. 22):
    /// `v^{n+½} = Ĩv + Δt/(2ρ) (∇̃·σ + Ĩb)`, `σ^{n+½} = Ĩσ + Δt/2 (D:ε̇(∇̃v) + ĨS)`,
    /// and the sources at n+½ (eq. 3) that the second step interpolates back
    /// (skipped under the local return, which replaces that interpolation).
    pub fn first_step<T: Real, const D: usize>(
        c: &Coefficients<T>,
        r2v: &Operator<T, D>,
        images: &Ghosts<T, D>,
        real: RealFields<'_, T, D>,
        half: &mut Half<T, D>,
        targets: &crate::runs::Runs,
    ) {
        let nr = real.state.len();
        let nv = half.velocity.len();
        let layout = half.stress.layout();
        let st = layout.stride();
        // the virtual particle `i`'s values from the sums of its row
        let vp = (&c.material.viscoplastic, c.local_return());
        let finish = |row: &Row<'_, T, D>,
                      (v, s, l, mut div, sources): Gathered<T, D>,
                      hv: &mut SVector<T, D>,
                      hs: &mut [T],
                      hsrc: Option<&mut [T]>,
                      hr: Option<&mut T>| {
            let mut sig = s + c
                .stress_state
                .stress_rate(&c.material.elastic, &strain_rate(&l))
                * c.half_dt;
            if c.has_loads {
                // b is a vector: its images carry the velocity parity
                for k in 0..row.len() {
                    let (p, g) = image(row.source(k), nr, images);
                    let b = g.map_or(real.body[p], |g| images.vector(g, real.body));
                    div += b * row.weights[k];
                }
            }
            *hv = v + div * (c.rho_inv * c.half_dt);
            if let Some(vp) = &c.material.viscoplastic {
                let (src, eq, eqr) = sources;
                sig += src * c.half_dt;
                // the n+½ sources feed only the interpolated source of the
                // second step, which the local return replaces
                if !c.local_return()
                    && let (Some(hsrc), Some(hr)) = (hsrc, hr)
                {
                    let eqh = eq + eqr * c.half_dt;
                    let (s2, r2) = screened_source(c, vp, &sig, eqh, c.second_source_dt());
                    layout.store(hsrc, &s2);
                    *hr = r2;
                }
            }
            layout.store(hs, &sig);
        };
        // `Ĩε̄vp` and `Ĩε̄̇vp` feed only the n+½ sources, which the local
        // return does without
        let gathered = |row: &Row<'_, T, D>| match vp {
            (None, _) => gather::<T, D, false, false>(row, nr, real, images),
            (Some(_), true) => gather::<T, D, true, false>(row, nr, real, images),
            (Some(_), false) => gather::<T, D, true, true>(row, nr, real, images),
        };
        // the views of the 512-bit runs (2D plane strain in double
        // precision, on a CPU with AVX-512F)
        let wide = WideViews::of(c, r2v, real);
        // the targets of `WIDE` rows at `i0`, their slots
        let lanes = |i0: usize,
                     hv: &mut [SVector<T, D>],
                     hs: &mut [T],
                     mut hsrc: Option<&mut [T]>,
                     mut hr: Option<&mut [T]>| {
            let len = hv.len();
            if let Some(w) = &wide
                && len == WIDE
                && targets.covers(i0..i0 + WIDE)
                && w.step(i0, nr, hv, hs)
            {
                return;
            }
            for (b, hv) in hv.iter_mut().enumerate() {
                let i = i0 + b;
                if !targets.contains(i) {
                    continue;
                }
                let row = r2v.row(i);
                finish(
                    &row,
                    gathered(&row),
                    hv,
                    &mut hs[b * st..(b + 1) * st],
                    hsrc.as_deref_mut().map(|h| &mut h[b * st..(b + 1) * st]),
                    hr.as_deref_mut().map(|h| &mut h[b]),
                );
            }
        };
        let count = nv.div_ceil(GROUP);
        let span = targets.span();
        let (c0, c1) = (span.start / GROUP, span.end.div_ceil(GROUP));
        (
            half.velocity.par_chunks_mut(GROUP),
            half.stress.as_mut_slice().par_chunks_mut(GROUP * st),
            chunks(half.source.as_mut_slice(), count, GROUP * st),
            chunks(&mut half.eq_rate, count, GROUP),
        )
            .into_par_iter()
            .enumerate()
            .skip(c0)
            .take(c1.saturating_sub(c0))
            .with_min_len(128 / GROUP)
            .for_each(|(k, (hv, hs, mut hsrc, mut hr))| {
                let n = hv.len();
                for lo in (0..n).step_by(WIDE) {
                    let r = lo..n.min(lo + WIDE);
                    lanes(
                        k * GROUP + lo,
                        &mut hv[r.clone()],
                        &mut hs[r.start * st..r.end * st],
                        hsrc.as_deref_mut().map(|h| &mut h[r.start * st..r.end * st]),
                        hr.as_deref_mut().map(|h| &mut h[r.clone()]),
                    );
                }
            });
    }
}

/// The targets one task of the first step's parallel loop takes at a
/// time, so that the loop's per-item work (its zipped chunks, the call)
/// is shared by as many.
const GROUP: usize = 32;

/// `ĨS`, `Ĩε̄vp` and `Ĩε̄̇vp` of one row (zero for an elastic material).
type Sources<T> = (Sym3<T>, T, T);

/// What [`gather`] sums over one row: `Ĩv`, `Ĩσ`, `∇̃v`, `∇̃·σ` and the
/// [`Sources`].
type Gathered<T, const D: usize> = (
    SVector<T, D>,
    Sym3<T>,
    SMatrix<T, D, D>,
    SVector<T, D>,
    Sources<T>,
);

/// `Ĩv`, `Ĩσ`, `∇̃v` and `∇̃·σ` of one row, and with `VP` (a viscoplastic
/// material) its `ĨS` and with `EQ` its `Ĩε̄vp` and `Ĩε̄̇vp` ([`Sources`],
/// zero where not asked for) in the same walk over the row: each sum adds
/// its terms in the row's order, as a second walk over the row did, so the
/// same bits, with the row's indices, weights and image tests read once.
#[inline(always)]
fn gather<T: Real, const D: usize, const VP: bool, const EQ: bool>(
    row: &Row<'_, T, D>,
    nr: usize,
    real: RealFields<'_, T, D>,
    images: &Ghosts<T, D>,
) -> Gathered<T, D> {
    let (vel, sig, src) = (&real.state.velocity, &real.state.stress, real.source);
    let (eq, eqr) = (&real.state.eq_vp_strain, real.eq_rate);
    let zero = || (Sym3::zeros(), T::zero(), T::zero());
    let at = |f: &[T], j: usize| if EQ { f[j] } else { T::zero() };
    if row.last() < nr && (!VP || src.layout() == sig.layout()) {
        // a row of particles only (the interior): no image test per source,
        // and the stress in its stored components ([`row_sums`])
        return match (D, sig.layout().plane_stress()) {
            (1, _) => interior::<T, D, 1, VP, EQ>(row, real),
            (2, true) => interior::<T, D, 3, VP, EQ>(row, real),
            (2, false) => interior::<T, D, 4, VP, EQ>(row, real),
            _ => interior::<T, D, 6, VP, EQ>(row, real),
        };
    }
    gather_with::<T, D, VP, EQ>(row, |j| {
        let (v, s) = source(j, nr, vel, sig, images);
        let sources = VP.then(|| {
            let (p, g) = image(j, nr, images);
            let sp = g.map_or_else(|| src.get(p), |g| images.tensor(g, src));
            (sp, at(eq, p), at(eqr, p))
        });
        (v, s, sources.unwrap_or_else(zero))
    })
}

/// The real fields and the operator of a first step whose interior runs
/// take 512-bit vectors ([`super::wide`]), as the types those read.
struct WideViews<'a> {
    r2v: &'a Operator<f64, 2>,
    vel: &'a [[f64; 2]],
    sig: &'a [[f64; 4]],
    /// The stress source at `tⁿ` (with `vp`).
    src: &'a [[f64; 4]],
    /// Whether `Δt/2 ĨS` is added (a viscoplastic material under the local
    /// return: the n+½ sources, and so `Ĩε̄vp` and `Ĩε̄̇vp`, are not
    /// formed).
    vp: bool,
    k: wide::Constants,
}

impl<'a> WideViews<'a> {
    /// The views of a step in double precision, 2D plane strain, without
    /// body forces, elastic or under the local return, on a CPU with
    /// AVX-512F ([`crate::isa::avx512`]); `None` for any other step, whose
    /// rows are walked one at a time.
    fn of<T: Real, const D: usize>(
        c: &Coefficients<T>,
        r2v: &'a Operator<T, D>,
        real: RealFields<'a, T, D>,
    ) -> Option<Self> {
        use std::any::Any;
        if !wide::applies(c) {
            return None;
        }
        let vp = match (&c.material.viscoplastic, c.local_return()) {
            (None, _) => false,
            (Some(_), true) => true,
            (Some(_), false) => return None,
        };
        let r2v = (r2v as &dyn Any).downcast_ref::<Operator<f64, 2>>()?;
        let state = (real.state as &dyn Any).downcast_ref::<State<f64, 2>>()?;
        let source = (real.source as &dyn Any).downcast_ref::<StressArray<f64, 2>>()?;
        let layout = state.stress.layout();
        if layout.plane_stress() || (vp && source.layout() != layout) {
            return None;
        }
        let k = wide::Constants::new(&c.material.elastic, c.rho_inv, c.half_dt);
        Some(Self {
            r2v,
            vel: bytemuck::cast_slice(&state.velocity),
            sig: state.stress.fixed::<4>(),
            src: if vp { source.fixed::<4>() } else { &[] },
            vp,
            k,
        })
    }

    /// The first step of the [`WIDE`] virtual particles from `i0`, into
    /// their slots `hv` and `hs`, where their rows form a run of interior
    /// rows (their sources among the first `nr`, particles): false,
    /// nothing written, where they do not.
    #[inline]
    fn step<T: Real, const D: usize>(
        &self,
        i0: usize,
        nr: usize,
        hv: &mut [SVector<T, D>],
        hs: &mut [T],
    ) -> bool {
        let Some(row) = wide::run_of(self.r2v, i0, nr) else {
            return false;
        };
        // the slots as the types `of` found (`T` is `f64`, `D` 2)
        let (Some(hv), Some(hs)) = (wide::pairs_of(hv), wide::stresses_of(hs)) else {
            return false;
        };
        if self.vp {
            wide::step::<true>(&row, self.vel, self.sig, self.src, self.k, hv, hs)
        } else {
            wide::step::<false>(&row, self.vel, self.sig, self.src, self.k, hv, hs)
        }
    }
}

/// [`gather`] of an interior row whose stress (and with `VP` stress
/// source) stores `S` components per particle: [`row_sums`].
#[inline(always)]
fn interior<T: Real, const D: usize, const S: usize, const VP: bool, const EQ: bool>(
    row: &Row<'_, T, D>,
    real: RealFields<'_, T, D>,
) -> Gathered<T, D> {
    let stress = &real.state.stress;
    let src = if VP { real.source.fixed::<S>() } else { &[] };
    let (eq, eqr): (&[T], &[T]) = if EQ {
        (&real.state.eq_vp_strain, real.eq_rate)
    } else {
        (&[], &[])
    };
    // one row at a time ([`super::gather::SECOND_LANES`] says why; runs of
    // eight take [`super::wide`])
    let [r] = row_sums::<T, D, S, true, true, VP, EQ, 1>(
        row,
        &real.state.velocity,
        stress.fixed::<S>(),
        src,
        eq,
        eqr,
    );
    let layout = stress.layout();
    let src = if VP {
        layout.load(&r.src)
    } else {
        Sym3::zeros()
    };
    (r.v, layout.load(&r.s), r.l, r.div, (src, r.eq, r.eqr))
}

/// [`gather`] with each source's velocity, stress and (with `VP`)
/// [`Sources`] from `source_of` (its index in, the values out): the one
/// sum of the interior and the boundary rows.
#[inline(always)]
fn gather_with<T: Real, const D: usize, const VP: bool, const EQ: bool>(
    row: &Row<'_, T, D>,
    source_of: impl Fn(usize) -> (SVector<T, D>, Sym3<T>, Sources<T>),
) -> Gathered<T, D> {
    let mut v = SVector::<T, D>::zeros();
    let mut s = Sym3::<T>::zeros();
    let mut l = SMatrix::<T, D, D>::zeros();
    let mut div = SVector::<T, D>::zeros();
    let (mut src, mut eq, mut eqr) = (Sym3::<T>::zeros(), T::zero(), T::zero());
    for k in 0..row.len() {
        let (w, g) = (row.weights[k], &row.gradients[k]);
        let (vj, sj, (srcj, eqj, eqrj)) = source_of(row.source(k));
        v += vj * w;
        StressArray::<T, D>::add_scaled(&mut s, &sj, w);
        l += vj * g.transpose();
        div += stress_dot(&sj, g);
        if VP {
            StressArray::<T, D>::add_scaled(&mut src, &srcj, w);
        }
        if EQ {
            eq += eqj * w;
            eqr += eqrj * w;
        }
    }
    (v, s, l, div, (src, eq, eqr))
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::boundary::BoundaryPlan;
    use crate::geometry::Particles;
    use crate::settings::Settings;
    use crate::setup::{build_operators, operator_settings};
    use tsph_materials::{IsotropicElastic, Material, StressState, voigt_index};

    /// A 1D bar of 11 real / 10 virtual particles, its plan (no
    /// boundaries), operators and the step coefficients of an elastic
    /// material (E = 1e8 Pa, ρ = 2000 kg/m³).
    pub(crate) type Bar = (
        Particles<f64, 1>,
        BoundaryPlan<f64, 1>,
        Operator<f64, 1>,
        Operator<f64, 1>,
        Coefficients<f64>,
    );

    pub(crate) fn bar() -> Bar {
        let p = Particles::<f64, 1>::lattice(SVector::from([0.0]), SVector::from([1.0]), [11])
            .expect("lattice");
        let s = Settings::<f64>::default();
        let os = operator_settings(&s, &p);
        let reach = SVector::from([os.support_factor * os.smoothing_length]);
        let plan = BoundaryPlan::compile(&[], &p, &s, &reach).expect("plan");
        let (r2v, v2r) = build_operators(&p, &plan, &os, None).expect("operators");
        let m = Material {
            density: 2000.0,
            elastic: IsotropicElastic::new(1e8, 0.0).expect("elastic"),
            viscoplastic: None,
        };
        let c = Coefficients::new(1e-5, m, StressState::UniaxialStress, &s, false, 1);
        (p, plan, r2v, v2r, c)
    }

    /// Linear velocity and uniform stress: the corrected gradient is exact
    /// for them at every virtual particle, so eq. (22) gives
    /// `σ^{n+½} = σ₀ + Δt/2 E a` everywhere and `v^{n+½} = a x` where the
    /// support is symmetric (the Shepard interpolation reproduces constants
    /// only: near the ends it is off by O(Δx) for a linear field).
    #[test]
    fn the_first_step_is_exact_for_a_linear_velocity_and_a_uniform_stress() {
        let (p, plan, r2v, _, c) = bar();
        let (a, s0) = (3.0, -2e5);
        let mut state = State::<f64, 1>::zeros(p.real.len());
        for (i, x) in p.real.positions.iter().enumerate() {
            state.velocity[i][0] = a * x[0];
            state.stress.set_component(i, voigt_index(0, 0), s0);
        }
        let nv = p.virt.len();
        let mut half = crate::scheme::Workspace::<f64, 1>::new(p.real.len(), nv, 0).half;
        let zeros_s = StressArray::zeros(p.real.len());
        let zeros = vec![0.0; p.real.len()];
        let body = vec![SVector::zeros(); p.real.len()];
        let real = RealFields {
            state: &state,
            source: &zeros_s,
            eq_rate: &zeros,
            body: &body,
        };
        first_step(
            &c,
            &r2v,
            &plan.real.ghosts,
            real,
            &mut half,
            &crate::Runs::all(nv),
        );
        let e = 1e8;
        for (k, x) in p.virt.positions.iter().enumerate() {
            let interior = k >= 2 && k + 2 < nv;
            let dv = (half.velocity[k][0] - a * x[0]).abs();
            assert!(!interior || dv < 1e-12, "v at {k}: {dv}");
            let expect = s0 + c.half_dt * e * a;
            assert!(
                (half.stress.component(k, voigt_index(0, 0)) - expect).abs() < 1e-9 * expect.abs(),
                "σ at {k}"
            );
        }
    }
}
