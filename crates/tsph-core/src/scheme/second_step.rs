//! The second step: virtual → real particles (paper eq. 24), with the
//! free-face stress rate, the local return mapping, the damping and the
//! measured traction force.

use super::coefficients::Coefficients;
use super::gather::{SECOND_LANES as LANES, image, row_sums, source};
use super::sources::{below_yield, plastic_source, plastic_sources, screen};
use super::wide::{self, WIDE};
use super::workspace::{Half, chunks};
use crate::boundary::mirror::Ghosts;
use crate::numerics::{strain_rate, stress_dot};
use crate::state::{State, StressArray};
use rayon::prelude::*;
use tsph_kernels::nalgebra::{Matrix3, SMatrix, SVector, Vector3};
use tsph_kernels::{Operator, Real, Row};
use tsph_materials::Sym3;

/// What the second step reads besides the virtual values: the operator,
/// the virtual images, the real particles' state at `tⁿ`, volumes and body
/// force, and the free-face axes of each real particle.
#[derive(Clone, Copy)]
pub struct SecondInputs<'a, T, const D: usize> {
    /// The virtual → real operator.
    pub v2r: &'a Operator<T, D>,
    /// The images of the virtual particles.
    pub images: &'a Ghosts<T, D>,
    /// True when the images carry prescribed-traction offsets (their force
    /// is then measured into [`SecondOutputs::traction_force`]).
    pub has_tractions: bool,
    /// The real state at `tⁿ`.
    pub state: &'a State<T, D>,
    /// Real particle volumes (mᴰ).
    pub volumes: &'a [T],
    /// Body force density at the real particles (N/mᴰ).
    pub body: &'a [SVector<T, D>],
    /// Normal axes (bits) of the free faces each real particle lies on
    /// (empty when there are none).
    pub free_axes: &'a [u8],
}

/// What the second step writes: the next state's velocity, stress and
/// `ε̄vp`, and per real particle the dissipation, the damped energy, the
/// traction force and `Ĩ v^{n+½}`.
pub struct SecondOutputs<'a, T, const D: usize> {
    /// The state at `t^{n+1}` (its displacement is left to
    /// [`super::update_displacement`]).
    pub next: &'a mut State<T, D>,
    /// Energy the viscoplastic source removed (J per unit section/thickness).
    pub dissipation: &'a mut [T],
    /// Kinetic energy the damping removed.
    pub damped: &'a mut [T],
    /// Force density of the prescribed tractions (N/mᴰ).
    pub traction_force: &'a mut [SVector<T, D>],
    /// `Ĩ v^{n+½}` (m/s), under the midpoint displacement update.
    pub mid_velocity: &'a mut [SVector<T, D>],
}

crate::isa::dispatched! {
    // an elastic material's second step ran 5-7 % slower in its AVX2 copy
    // (least of five one-thread benches at 1e5, where the viscoplastic one
    // ran 1.3 times faster): it keeps the portable copy
    when(c.material.viscoplastic.is_some());
    /// `U^{n+1} = Uⁿ + Δt (S̃^{n+½} − ∇̃·F^{n+½})` at every real particle from the
    /// virtual particles and their images (eq. 24):
    /// `v^{n+1} = vⁿ + Δt/ρ (∇̃·σ^{n+½} + b)`, then `e^{−αΔt}` damping;
    /// `σ^{n+1} = σⁿ + Δt (D:ε̇(∇̃v^{n+½}) + S̃)`, with the free-face rate
    /// ([`free_face_rate`]) on traction-free faces and, under the local
    /// return, each particle's own backward-Euler relaxation instead of `S̃`.
    pub fn second_step<T: Real, const D: usize>(
        c: &Coefficients<T>,
        input: SecondInputs<'_, T, D>,
        half: &Half<T, D>,
        out: SecondOutputs<'_, T, D>,
        targets: &crate::runs::Runs,
    ) {
        let n_virt = half.velocity.len();
        let nr = out.next.velocity.len();
        let rho = c.material.density;
        let layout = out.next.stress.layout();
        let st = layout.stride();
        let gv = input.images;
        // a target's updated stress, ε̄vp and dissipation into its slots
        let put = |i: usize,
                   (sig, eq, dissipated): (Sym3<T>, T, Option<T>),
                   ns: &mut [T],
                   ne: Option<&mut T>,
                   nd: Option<&mut T>| {
            if let (Some(d), Some(nd)) = (dissipated, nd) {
                *nd = d * input.volumes[i];
            }
            layout.store(ns, &sig);
            if let Some(ne) = ne {
                *ne = eq;
            }
        };
        // a target's stress, ε̄vp and dissipation at n+1 from its trial
        // stress `sig` (`σⁿ + Δt D:ε̇`) and `sig_n`: its viscoplastic update
        // (the identity for an elastic material), into its slots
        let settle = |i: usize,
                      row: &Row<'_, T, D>,
                      sig: Sym3<T>,
                      sig_n: Sym3<T>,
                      ns: &mut [T],
                      ne: Option<&mut T>,
                      nd: Option<&mut T>| {
            // ε̄vp only for a viscoplastic material (an elastic state has none)
            let eq_n = input.state.eq_vp_strain.get(i).copied().unwrap_or(T::zero());
            put(i, viscoplastic_update(c, row, half, gv, sig, eq_n, sig_n), ns, ne, nd);
        };
        // a target's next state from the sums of its row: `∇̃v`, `∇̃·σ`
        let finish = |i: usize,
                      row: &Row<'_, T, D>,
                      (l, div): (SMatrix<T, D, D>, SVector<T, D>),
                      nv: &mut SVector<T, D>,
                      ns: &mut [T],
                      ne: Option<&mut T>,
                      nd: Option<&mut T>,
                      ndamp: Option<&mut T>,
                      ntf: Option<&mut SVector<T, D>>| {
            if input.has_tractions
                && let Some(ntf) = ntf
            {
                let mut f = SVector::<T, D>::zeros();
                for k in 0..row.len() {
                    let j = row.source(k);
                    if j >= n_virt {
                        f += stress_dot(&gv.stress_offset[j - n_virt], &row.gradients[k]);
                    }
                }
                *ntf = f;
            }
            let state = input.state;
            let mut v1 = state.velocity[i] + div * (c.rho_inv * c.dt);
            if c.has_loads {
                v1 += input.body[i] * (c.rho_inv * c.dt);
            }
            if c.decay < T::one() {
                let v2 = v1 * c.decay;
                if let Some(ndamp) = ndamp {
                    *ndamp =
                        T::of(0.5) * rho * input.volumes[i] * (v1.norm_squared() - v2.norm_squared());
                }
                v1 = v2;
            }
            *nv = v1;
            let mut rate = c
                .stress_state
                .stress_rate(&c.material.elastic, &strain_rate(&l));
            if let Some(&axes) = input.free_axes.get(i)
                && axes != 0
            {
                rate = free_face_rate(rate, axes, &c.free_columns);
            }
            let sig_n = state.stress.get(i);
            settle(i, row, sig_n + rate * c.dt, sig_n, ns, ne, nd);
        };
        // the targets of one run of `LANES` rows at `i0`, their slots
        let lanes = |i0: usize,
                     nv: &mut [SVector<T, D>],
                     ns: &mut [T],
                     mut ne: Option<&mut [T]>,
                     mut nd: Option<&mut [T]>,
                     mut ndamp: Option<&mut [T]>,
                     mut ntf: Option<&mut [SVector<T, D>]>,
                     mut nmid: Option<&mut [SVector<T, D>]>| {
            let len = nv.len();
            let mid = c.midpoint && nmid.is_some();
            let mut each = |b: usize, row: &Row<'_, T, D>, sums: Sums<T, D>| {
                let (l, div, vmid) = sums;
                // Ĩ v^{n+½} for the midpoint displacement (the trapezoid
                // update computes none)
                if mid && let Some(m) = nmid.as_deref_mut() {
                    m[b] = vmid;
                }
                finish(
                    i0 + b,
                    row,
                    (l, div),
                    &mut nv[b],
                    &mut ns[b * st..(b + 1) * st],
                    ne.as_deref_mut().map(|h| &mut h[b]),
                    nd.as_deref_mut().map(|h| &mut h[b]),
                    ndamp.as_deref_mut().map(|h| &mut h[b]),
                    ntf.as_deref_mut().map(|h| &mut h[b]),
                );
            };
            // a run of interior rows, its sources particles only
            let run = (len == LANES && targets.covers(i0..i0 + LANES))
                .then(|| input.v2r.run_row(i0, LANES))
                .flatten()
                .filter(|row| row.last() + LANES - 1 < n_virt);
            if let Some(row) = run {
                let sums = if mid {
                    interiors::<T, D, true, LANES>(&row, &half.velocity, &half.stress)
                } else {
                    interiors::<T, D, false, LANES>(&row, &half.velocity, &half.stress)
                };
                for (b, g) in sums.into_iter().enumerate() {
                    let row_b = row.shifted(b);
                    each(b, &row_b, g);
                }
                return;
            }
            for b in 0..len {
                let i = i0 + b;
                if !targets.contains(i) {
                    continue;
                }
                let row = input.v2r.row(i);
                let g = if mid {
                    gather::<T, D, true>(&row, n_virt, half, gv)
                } else {
                    gather::<T, D, false>(&row, n_virt, half, gv)
                };
                each(b, &row, g);
            }
        };
        // the views of the 512-bit runs (2D plane strain in double
        // precision, on a CPU with AVX-512F), and a run of `WIDE` targets
        // at `i0` through them: false, nothing written, where it is none
        let wide = SecondWide::of(c, input, half, layout);
        let wide_run = |i0: usize,
                        nv: &mut [SVector<T, D>],
                        ns: &mut [T],
                        ne: Option<&mut [T]>,
                        nd: Option<&mut [T]>,
                        ntf: Option<&mut [SVector<T, D>]>,
                        nmid: Option<&mut [SVector<T, D>]>| {
            let Some(w) = &wide else {
                return false;
            };
            let mid = c.midpoint && nmid.is_some();
            let free = |i: usize| input.free_axes.get(i).is_some_and(|&a| a != 0);
            if nv.len() != WIDE
                || !targets.covers(i0..i0 + WIDE)
                || (i0..i0 + WIDE).any(free)
                || !w.step(i0, n_virt, mid, nv, ns, nmid)
            {
                return false;
            }
            // no image among the run's sources: no traction force
            if let Some(ntf) = ntf {
                ntf.fill(SVector::zeros());
            }
            let (mut ne, mut nd) = (ne, nd);
            if let (Some(vp), true) = (&c.material.viscoplastic, c.local_return()) {
                // the local return of the run's trial stresses: each
                // particle's `viscoplastic_update`, its sources formed
                // side by side ([`plastic_sources`])
                let sig: [Sym3<T>; WIDE] =
                    std::array::from_fn(|b| layout.load(&ns[b * st..(b + 1) * st]));
                let eq_n: [T; WIDE] = std::array::from_fn(|b| {
                    (input.state.eq_vp_strain.get(i0 + b).copied()).unwrap_or(T::zero())
                });
                let (f, below) = screen::<T, WIDE>(vp, |b| (sig[b], eq_n[b]));
                let source = if below.iter().all(|&x| x) {
                    [(Sym3::zeros(), T::zero()); WIDE]
                } else {
                    let (m, st) = (&c.material, c.stress_state);
                    plastic_sources(vp, m, st, &sig, &eq_n, (&f, &below), c.dt)
                };
                for b in 0..WIDE {
                    let i = i0 + b;
                    let sig_n = input.state.stress.get(i);
                    put(
                        i,
                        returned(c, sig[b], eq_n[b], sig_n, below[b], source[b]),
                        &mut ns[b * st..(b + 1) * st],
                        ne.as_deref_mut().map(|h| &mut h[b]),
                        nd.as_deref_mut().map(|h| &mut h[b]),
                    );
                }
            } else if c.material.viscoplastic.is_some() {
                // the trial stress's viscoplastic update, particle by
                // particle, as `finish` makes it
                let row = input.v2r.row(i0);
                for b in 0..WIDE {
                    let i = i0 + b;
                    let row_b = row.shifted(b);
                    let slot = &mut ns[b * st..(b + 1) * st];
                    let sig = layout.load(slot);
                    settle(
                        i,
                        &row_b,
                        sig,
                        input.state.stress.get(i),
                        slot,
                        ne.as_deref_mut().map(|h| &mut h[b]),
                        nd.as_deref_mut().map(|h| &mut h[b]),
                    );
                }
            }
            true
        };
        let count = nr.div_ceil(GROUP);
        let span = targets.span();
        let (c0, c1) = (span.start / GROUP, span.end.div_ceil(GROUP));
        (
            out.next.velocity.par_chunks_mut(GROUP),
            out.next.stress.as_mut_slice().par_chunks_mut(GROUP * st),
            chunks(&mut out.next.eq_vp_strain, count, GROUP),
            chunks(out.dissipation, count, GROUP),
            chunks(out.damped, count, GROUP),
            chunks(out.traction_force, count, GROUP),
            chunks(out.mid_velocity, count, GROUP),
        )
            .into_par_iter()
            .enumerate()
            .skip(c0)
            .take(c1.saturating_sub(c0))
            .with_min_len(128 / GROUP)
            .for_each(|(k, (nv, ns, mut ne, mut nd, mut ndamp, mut ntf, mut nmid))| {
                let n = nv.len();
                let mut lo = 0;
                while lo < n {
                    let r = lo..n.min(lo + WIDE);
                    if wide_run(
                        k * GROUP + lo,
                        &mut nv[r.clone()],
                        &mut ns[r.start * st..r.end * st],
                        ne.as_deref_mut().map(|h| &mut h[r.clone()]),
                        nd.as_deref_mut().map(|h| &mut h[r.clone()]),
                        ntf.as_deref_mut().map(|h| &mut h[r.clone()]),
                        nmid.as_deref_mut().map(|h| &mut h[r.clone()]),
                    ) {
                        lo += WIDE;
                        continue;
                    }
                    let r = lo..n.min(lo + LANES);
                    lo = r.end;
                    lanes(
                        k * GROUP + r.start,
                        &mut nv[r.clone()],
                        &mut ns[r.start * st..r.end * st],
                        ne.as_deref_mut().map(|h| &mut h[r.clone()]),
                        nd.as_deref_mut().map(|h| &mut h[r.clone()]),
                        ndamp.as_deref_mut().map(|h| &mut h[r.clone()]),
                        ntf.as_deref_mut().map(|h| &mut h[r.clone()]),
                        nmid.as_deref_mut().map(|h| &mut h[r.clone()]),
                    );
                }
            });
    }
}

/// The targets one task of the second step's parallel loop takes at a
/// time: runs of [`LANES`] rows, several to a call, so that the loop's
/// per-item work (its zipped chunks, the call) is shared by as many.
const GROUP: usize = 16 * LANES;

/// The inputs of a second step whose interior runs take 512-bit vectors
/// ([`super::wide::second`]), as the types those read.
struct SecondWide<'a> {
    v2r: &'a Operator<f64, 2>,
    /// The virtual particles' velocity and stored stress at n+½.
    hvel: &'a [[f64; 2]],
    hsig: &'a [[f64; 4]],
    /// The real particles' velocity and stored stress at `tⁿ`.
    vel: &'a [[f64; 2]],
    sig: &'a [[f64; 4]],
    k: wide::Constants,
}

impl<'a> SecondWide<'a> {
    /// The views of a step in double precision, 2D plane strain, without
    /// body forces or damping, on a CPU with AVX-512F
    /// ([`crate::isa::avx512`]); `None` for any other step.
    fn of<T: Real, const D: usize>(
        c: &Coefficients<T>,
        input: SecondInputs<'a, T, D>,
        half: &'a Half<T, D>,
        layout: crate::state::StressLayout<D>,
    ) -> Option<Self> {
        use std::any::Any;
        if !wide::applies(c) || c.decay < T::one() || layout.plane_stress() {
            return None;
        }
        let v2r = (input.v2r as &dyn Any).downcast_ref::<Operator<f64, 2>>()?;
        let half = (half as &dyn Any).downcast_ref::<Half<f64, 2>>()?;
        let state = (input.state as &dyn Any).downcast_ref::<State<f64, 2>>()?;
        if half.stress.layout().plane_stress() || state.stress.layout().plane_stress() {
            return None;
        }
        let k = wide::Constants::new(&c.material.elastic, c.rho_inv, c.dt);
        Some(Self {
            v2r,
            hvel: bytemuck::cast_slice(&half.velocity),
            hsig: half.stress.fixed::<4>(),
            vel: bytemuck::cast_slice(&state.velocity),
            sig: state.stress.fixed::<4>(),
            k,
        })
    }

    /// The sums, the velocity and the trial stress of the [`WIDE`] real
    /// particles from `i0` into their slots (with `mid` `Ĩv^{n+½}` into
    /// `nmid`), where their rows form a run of interior rows (their
    /// sources among the first `n_virt`, virtual particles): false,
    /// nothing written, where they do not.
    #[inline]
    fn step<T: Real, const D: usize>(
        &self,
        i0: usize,
        n_virt: usize,
        mid: bool,
        nv: &mut [SVector<T, D>],
        ns: &mut [T],
        nmid: Option<&mut [SVector<T, D>]>,
    ) -> bool {
        let Some(row) = wide::run_of(self.v2r, i0, n_virt) else {
            return false;
        };
        // the slots and the targets' own state as the types `of` found
        let (Some(nv), Some(ns)) = (wide::pairs_of(nv), wide::stresses_of(ns)) else {
            return false;
        };
        let (Ok(vel), Ok(sig)) = (
            <&[[f64; 2]; WIDE]>::try_from(&self.vel[i0..i0 + WIDE]),
            <&[[f64; 4]; WIDE]>::try_from(&self.sig[i0..i0 + WIDE]),
        ) else {
            return false;
        };
        let (h, k) = (self.hvel, self.k);
        if !mid {
            let mut unused = [[0.0; 2]; WIDE];
            return wide::second::<false>(&row, h, self.hsig, (vel, sig), k, nv, ns, &mut unused);
        }
        let Some(nmid) = nmid.and_then(wide::pairs_of) else {
            return false;
        };
        wide::second::<true>(&row, h, self.hsig, (vel, sig), k, nv, ns, nmid)
    }
}

/// `∇̃v^{n+½}` and `∇̃·σ^{n+½}` of one row, and with `MID` its
/// `Ĩ v^{n+½}` in the same walk over the row (zero without): each sum adds
/// its terms in the row's order, as a second walk over the row did, so the
/// same bits.
#[inline(always)]
fn gather<T: Real, const D: usize, const MID: bool>(
    row: &Row<'_, T, D>,
    n_virt: usize,
    half: &Half<T, D>,
    images: &Ghosts<T, D>,
) -> (SMatrix<T, D, D>, SVector<T, D>, SVector<T, D>) {
    let (vel, sig) = (&half.velocity, &half.stress);
    if row.last() < n_virt {
        // a row of particles only (the interior): no image test per source,
        // and the stress in its stored components ([`row_sums`])
        let [g] = interiors::<T, D, MID, 1>(row, vel, sig);
        return g;
    }
    gather_with::<T, D, MID>(row, |j| source(j, n_virt, vel, sig, images))
}

/// [`gather`] of the `B` interior rows of a run from `row` (the sources
/// of row `b` shifted by `b`) in the layout of the stress.
#[inline(always)]
fn interiors<T: Real, const D: usize, const MID: bool, const B: usize>(
    row: &Row<'_, T, D>,
    vel: &[SVector<T, D>],
    sig: &StressArray<T, D>,
) -> [Sums<T, D>; B] {
    match (D, sig.layout().plane_stress()) {
        (1, _) => interior::<T, D, 1, MID, B>(row, vel, sig),
        (2, true) => interior::<T, D, 3, MID, B>(row, vel, sig),
        (2, false) => interior::<T, D, 4, MID, B>(row, vel, sig),
        _ => interior::<T, D, 6, MID, B>(row, vel, sig),
    }
}

/// `∇̃v`, `∇̃·σ` and (with `MID`) `Ĩv` of a row.
type Sums<T, const D: usize> = (SMatrix<T, D, D>, SVector<T, D>, SVector<T, D>);

/// [`gather`] of the `B` interior rows of a run from `row` whose stress
/// stores `S` components per particle: [`row_sums`].
#[inline(always)]
fn interior<T: Real, const D: usize, const S: usize, const MID: bool, const B: usize>(
    row: &Row<'_, T, D>,
    vel: &[SVector<T, D>],
    sig: &StressArray<T, D>,
) -> [Sums<T, D>; B] {
    row_sums::<T, D, S, MID, false, false, false, B>(row, vel, sig.fixed::<S>(), &[], &[], &[])
        .map(|r| (r.l, r.div, r.v))
}

/// [`gather`] with each source's velocity and stress from `source_of`
/// (its index in, the values out): the one sum of the interior and the
/// boundary rows.
#[inline(always)]
fn gather_with<T: Real, const D: usize, const MID: bool>(
    row: &Row<'_, T, D>,
    source_of: impl Fn(usize) -> (SVector<T, D>, Sym3<T>),
) -> (SMatrix<T, D, D>, SVector<T, D>, SVector<T, D>) {
    let mut l = SMatrix::<T, D, D>::zeros();
    let mut div = SVector::<T, D>::zeros();
    let mut vmid = SVector::<T, D>::zeros();
    for k in 0..row.len() {
        let g = &row.gradients[k];
        let (vj, sj) = source_of(row.source(k));
        l += vj * g.transpose();
        div += stress_dot(&sj, g);
        if MID {
            vmid += vj * row.weights[k];
        }
    }
    (l, div, vmid)
}

/// The viscoplastic part of the stress update of one real particle from the
/// elastic trial `sig` and `ε̄vpⁿ = eq`: the local return mapping, or the
/// source interpolated from the virtual particles (eq. 24). Returns the
/// stress, `ε̄vp^{n+1}` and, for a viscoplastic material, the energy density
/// the source removed, `−σ_mid : C⁻¹ : (Δt S̃)` with `σ_mid` the mean of
/// `σⁿ = sig_n` and `σ^{n+1}` (J/mᴰ; times the volume it is the account's
/// dissipation).
#[inline(always)]
fn viscoplastic_update<T: Real, const D: usize>(
    c: &Coefficients<T>,
    row: &Row<'_, T, D>,
    half: &Half<T, D>,
    images: &Ghosts<T, D>,
    mut sig: Sym3<T>,
    mut eq: T,
    sig_n: Sym3<T>,
) -> (Sym3<T>, T, Option<T>) {
    let Some(vp) = &c.material.viscoplastic else {
        return (sig, eq, None);
    };
    let src = if c.local_return() {
        let below = below_yield(vp, &sig, eq);
        // above it, the call without its own screen ([`screened_source`])
        let source = if below {
            (Sym3::zeros(), T::zero())
        } else {
            plastic_source(vp, &c.material, c.stress_state, &sig, eq, Some(c.dt))
        };
        return returned(c, sig, eq, sig_n, below, source);
    } else {
        let n_virt = half.velocity.len();
        let mut src = Sym3::<T>::zeros();
        let mut eqr = T::zero();
        for k in 0..row.len() {
            let w = row.weights[k];
            let (p, g) = image(row.source(k), n_virt, images);
            let sp = g.map_or_else(|| half.source.get(p), |g| images.tensor(g, &half.source));
            StressArray::<T, D>::add_scaled(&mut src, &sp, w);
            eqr += half.eq_rate[p] * w;
        }
        sig += src * c.dt;
        eq += eqr * c.dt;
        src
    };
    let mid = (sig_n + sig) * T::of(0.5);
    let removed = -c.material.elastic.energy_bilinear(&mid, &(src * c.dt));
    (sig, eq, Some(removed))
}

/// The local return's update of the trial stress `sig` at `ε̄vp = eq`
/// (`sig_n`: the stress at tⁿ) into (σⁿ⁺¹, ε̄vpⁿ⁺¹, the energy it
/// removes), given whether the trial stress is `below` the yield surface
/// and, above it, its source `(S, ε̄̇vp)` ([`plastic_source`]).
#[inline(always)]
fn returned<T: Real>(
    c: &Coefficients<T>,
    mut sig: Sym3<T>,
    mut eq: T,
    sig_n: Sym3<T>,
    below: bool,
    (src, r): (Sym3<T>, T),
) -> (Sym3<T>, T, Option<T>) {
    if below {
        // below the yield surface the return adds a zero source and
        // removes no energy: the sums below with its zeros (a `−0`
        // component becomes `+0`), without the energy product and its
        // division (the account's exact sum skips zero terms)
        sig += Sym3::zeros() * c.dt;
        eq += T::zero() * c.dt;
        return (sig, eq, Some(T::zero()));
    }
    sig += src * c.dt;
    eq += r * c.dt;
    let mid = (sig_n + sig) * T::of(0.5);
    let removed = -c.material.elastic.energy_bilinear(&mid, &(src * c.dt));
    (sig, eq, Some(removed))
}

/// The stress rate of a particle on traction-free faces with normal axes
/// `axes` (bits): `rate = D:ε̇` plus `Σ_a c_a D:(e_a ⊗ e_a)` with the `c_a`
/// that make every `σ̇_aa` zero. The face's normal strain rate is not what
/// the operators see there (the even image of `v_n` has `∂v_n/∂n = 0` at the
/// face), it is whatever keeps `σ_nn = 0`: the face then responds with the
/// modulus of a free face (`4G(λ+G)/(λ+2G)` in plane strain instead of
/// `λ+2G`), and `σ_zz` and the tangential stresses follow. Without it the
/// face row is too stiff, without bound as ν → 0.5 (ARCHITECTURE.md,
/// "Stability"). `columns[d] = D:(e_d ⊗ e_d)`.
///
/// The `k × k` system (`k` ≤ 3 face axes, padded to 3 × 3 with the identity)
/// is solved by nalgebra's closed-form 3 × 3 inverse, not by
/// [`tsph_kernels::invert`]: its matrix is the stress state's stiffness,
/// never near singular, and the closed form is what the shipped results
/// were computed with (another elimination order changes corner particles
/// by round-off).
#[inline]
pub fn free_face_rate<T: Real>(rate: Sym3<T>, axes: u8, columns: &[Sym3<T>; 3]) -> Sym3<T> {
    // the face axes, in a fixed-size buffer (no allocation in the step)
    let mut buf = [0usize; 3];
    let mut k = 0;
    for a in 0..3 {
        if axes & (1 << a) != 0 {
            buf[k] = a;
            k += 1;
        }
    }
    let list = &buf[..k];
    let mut a = Matrix3::<T>::identity();
    let mut b = Vector3::<T>::zeros();
    for (r, &ar) in list.iter().enumerate() {
        for (c, &ac) in list.iter().enumerate() {
            a[(r, c)] = columns[ac][ar];
        }
        b[r] = -rate[ar];
    }
    let Some(c) = a.try_inverse().map(|inv| inv * b) else {
        return rate;
    };
    let mut out = rate;
    for (r, &ar) in list.iter().enumerate() {
        out += columns[ar] * c[r];
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scheme::Workspace;
    use crate::scheme::first_step::tests::bar;
    use tsph_materials::{IsotropicElastic, Perzyna, StressState, voigt_index};

    /// One second step on the bar from `state` and the half-step values in
    /// `ws`; the next state.
    fn step(
        c: &Coefficients<f64>,
        bar: &crate::scheme::first_step::tests::Bar,
        state: &State<f64, 1>,
        ws: &mut Workspace<f64, 1>,
    ) -> State<f64, 1> {
        let (p, plan, _, v2r, _) = bar;
        let mut next = state.clone();
        let input = SecondInputs {
            v2r,
            images: &plan.virt.ghosts,
            has_tractions: false,
            state,
            volumes: &p.real.volumes,
            body: &ws.body,
            free_axes: &plan.free_axes,
        };
        let nr = next.len();
        let out = SecondOutputs {
            next: &mut next,
            dissipation: &mut ws.dissipation,
            damped: &mut ws.damped,
            traction_force: &mut ws.traction_force,
            mid_velocity: &mut ws.mid_velocity,
        };
        second_step(c, input, &ws.half, out, &crate::Runs::all(nr));
        next
    }

    /// Linear half-step velocity and stress at the virtual particles: eq.
    /// (24) gives `v^{n+1} = vⁿ + Δt/ρ ∂σ/∂x` and `σ^{n+1} = σⁿ + Δt E ∂v/∂x`
    /// exactly at every real particle, the ends included.
    #[test]
    fn the_second_step_is_exact_for_linear_half_step_fields() {
        let bar = bar();
        let (p, c) = (&bar.0, bar.4);
        let (nr, nv) = (p.real.len(), p.virt.len());
        let mut ws = Workspace::<f64, 1>::new(nr, nv, 0);
        let (b, s1, g) = (2.0, 1e5, -4e5);
        for (k, x) in p.virt.positions.iter().enumerate() {
            ws.half.velocity[k][0] = b * x[0];
            ws.half
                .stress
                .set_component(k, voigt_index(0, 0), s1 + g * x[0]);
        }
        let state = State::<f64, 1>::zeros(nr);
        let next = step(&c, &bar, &state, &mut ws);
        for i in 0..nr {
            let v = c.dt * g / c.material.density;
            assert!((next.velocity[i][0] - v).abs() < 1e-9 * v.abs(), "v at {i}");
            let s = c.dt * 1e8 * b;
            assert!(
                (next.stress.component(i, voigt_index(0, 0)) - s).abs() < 1e-9 * s.abs(),
                "σ at {i}"
            );
        }
    }

    /// The local return relaxes an overstressed real particle toward the
    /// yield surface, accumulates ε̄vp and books a positive dissipation.
    #[test]
    fn the_local_return_relaxes_the_overstress_and_dissipates() {
        let bar = bar();
        let p = &bar.0;
        let mut c = Coefficients {
            source_update: crate::settings::SourceUpdate::Local,
            ..bar.4
        };
        c.material.viscoplastic =
            Some(Perzyna::with_floor(1e5, 0.0, 10.0, 0.0, 0.1).expect("perzyna"));
        let (nr, nv) = (p.real.len(), p.virt.len());
        let mut ws = Workspace::<f64, 1>::new(nr, nv, 0);
        let mut state = State::<f64, 1>::zeros(nr);
        for i in 0..nr {
            state.stress.set_component(i, voigt_index(0, 0), 3e5);
        }
        let next = step(&c, &bar, &state, &mut ws);
        for i in 0..nr {
            let s = next.stress.component(i, voigt_index(0, 0));
            assert!(s < 3e5 && s > 1e5, "relaxed toward the yield stress: {s}");
            assert!(next.eq_vp_strain[i] > 0.0);
            assert!(ws.dissipation[i] > 0.0);
        }
    }

    /// Below the yield surface the local return gives the trial stress and
    /// `ε̄vp` plus a zero source, as the sums with the call's zeros did
    /// (a `−0` component becomes `+0`), and books no dissipation; just above
    /// it the call relaxes the stress. Mutation: returning the trial stress
    /// unchanged keeps the `−0` and fails the bits.
    #[test]
    fn below_the_yield_surface_the_local_return_adds_a_zero_source() {
        let bar = bar();
        let (p, plan, _, v2r, _) = &bar;
        let mut c = Coefficients {
            source_update: crate::settings::SourceUpdate::Local,
            ..bar.4
        };
        c.material.viscoplastic =
            Some(Perzyna::with_floor(1e5, 0.0, 10.0, 0.0, 0.1).expect("perzyna"));
        let ws = Workspace::<f64, 1>::new(p.real.len(), p.virt.len(), 0);
        let row = v2r.row(0);
        let images = &plan.virt.ghosts;
        let mut sig = Sym3::<f64>::zeros();
        sig[voigt_index(0, 0)] = 0.5e5;
        sig[voigt_index(0, 1)] = -0.0;
        let (s, eq, d) = viscoplastic_update(&c, &row, &ws.half, images, sig, 0.25, sig);
        let z = 0.0 * c.dt;
        for k in 0..6 {
            assert_eq!(s[k].to_bits(), (sig[k] + z).to_bits(), "component {k}");
        }
        assert_eq!(eq.to_bits(), (0.25 + z).to_bits());
        assert_eq!(d, Some(0.0));
        sig[voigt_index(0, 0)] = 1.01e5;
        let (s, eq, d) = viscoplastic_update(&c, &row, &ws.half, images, sig, 0.25, sig);
        assert!(s[voigt_index(0, 0)] < 1.01e5 && eq > 0.25 && d.expect("dissipation") > 0.0);
    }

    /// On a face normal to x under plane strain a strain rate along y
    /// alone gives `σ̇_xx = 0` and `σ̇_yy = 4G(λ+G)/(λ+2G) ε̇_yy`, the
    /// modulus of a free face; on a corner of two faces both normal rates
    /// vanish.
    #[test]
    fn the_free_face_rate_releases_the_normal_stress() {
        let el = IsotropicElastic::<f64>::from_lame(2e9, 1e9).expect("elastic");
        let st = StressState::PlaneStrain;
        let columns: [Sym3<f64>; 3] = std::array::from_fn(|d| {
            let mut e = Sym3::zeros();
            if d < 2 {
                e[voigt_index(d, d)] = 1.0;
            }
            st.stress_rate(&el, &e)
        });
        let mut e = Sym3::zeros();
        e[voigt_index(1, 1)] = 1.0;
        let rate = st.stress_rate(&el, &e);
        let free = free_face_rate(rate, 0b01, &columns);
        let (l, g) = (2e9, 1e9);
        assert!(free[voigt_index(0, 0)].abs() < 1e-6);
        let modulus = 4.0 * g * (l + g) / (l + 2.0 * g);
        assert!((free[voigt_index(1, 1)] - modulus).abs() < 1e-6 * modulus);
        let corner = free_face_rate(rate, 0b11, &columns);
        assert!(corner[voigt_index(0, 0)].abs() < 1e-6);
        assert!(corner[voigt_index(1, 1)].abs() < 1e-6);
        assert_eq!(free_face_rate(rate, 0, &columns), rate);
    }
}
