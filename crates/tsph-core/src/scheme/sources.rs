//! The viscoplastic sources at the real particles (paper eq. 3).

use super::coefficients::Coefficients;
use crate::state::{State, StressArray};
use rayon::prelude::*;
use tsph_kernels::Real;
use tsph_materials::{Material, Perzyna, StressState, Sym3};

/// Viscoplastic flow at a stress point: (stress source `−D:ε̇vp`, `ε̄̇vp`),
/// eq. (3). With `implicit = Some(dt)` the rate of a backward-Euler update
/// of the overstress over `dt` ([`Perzyna::flow_implicit`]).
#[inline]
pub fn plastic_source<T: Real>(
    vp: &Perzyna<T>,
    m: &Material<T>,
    st: StressState,
    sigma: &Sym3<T>,
    eq: T,
    implicit: Option<T>,
) -> (Sym3<T>, T) {
    let fl = match implicit {
        None => vp.flow(sigma, eq),
        Some(dt) => {
            let f = tsph_materials::von_mises(sigma);
            if f <= vp.current_yield(eq) {
                return (Sym3::zeros(), T::zero());
            }
            let n = tsph_materials::deviator(sigma) * (T::of(1.5) / f);
            let k = tsph_materials::contract(&n, &st.stress_rate(&m.elastic, &n));
            vp.flow_implicit(sigma, eq, dt, k)
        }
    };
    if fl.equivalent_rate == T::zero() {
        return (Sym3::zeros(), T::zero());
    }
    (
        -st.stress_rate(&m.elastic, &fl.strain_rate),
        fl.equivalent_rate,
    )
}

/// [`plastic_source`] of the scheme's material (`c`, its viscoplastic law
/// `vp`) with the yield test ahead of the call and inlined: below the
/// yield surface (`F ≤ F0`) the source is zero in both the explicit and
/// the implicit forms, and most particles of a run are there, so the call
/// (not inlined: the implicit return and its bisection are large) is made
/// only above it. The same `F` and `F0` as the call, so the same bits.
#[inline(always)]
pub fn screened_source<T: Real>(
    c: &Coefficients<T>,
    vp: &Perzyna<T>,
    sigma: &Sym3<T>,
    eq: T,
    implicit: Option<T>,
) -> (Sym3<T>, T) {
    if below_yield(vp, sigma, eq) {
        return (Sym3::zeros(), T::zero());
    }
    plastic_source(vp, &c.material, c.stress_state, sigma, eq, implicit)
}

/// The yield test of `L` stress points (lane `b` at `σ, ε̄vp = point(b)`),
/// as [`below_yield`] makes it (the same functions on the same values),
/// with the `F` it computes: `(F, F ≤ F0)`, the screen
/// [`plastic_sources`] takes.
#[inline(always)]
pub(super) fn screen<T: Real, const L: usize>(
    vp: &Perzyna<T>,
    point: impl Fn(usize) -> (Sym3<T>, T),
) -> ([T; L], [bool; L]) {
    let mut f = [T::zero(); L];
    let mut below = [false; L];
    for b in 0..L {
        let (sigma, eq) = point(b);
        f[b] = tsph_materials::von_mises(&sigma);
        below[b] = f[b] <= vp.current_yield(eq);
    }
    (f, below)
}

/// [`plastic_source`] in its implicit form over `dt` of the `L` stress
/// points `sigma` at `ε̄vp = eq` whose lane is not `below` the yield
/// surface, given their `F` (`f`): the caller's [`screen`] (a lane marked
/// below gets nothing; every lane the screen finds below must be marked).
/// Each lane makes the call's operations on the same values, so the
/// same bits, but phase by phase over the lanes: the call is one chain of
/// dependent divisions and square roots (about ten), and the lanes'
/// chains, side by side, overlap where one call at a time waits on each.
#[inline(always)]
// the tests as the call writes them, `!(a <= b)`: not `a > b`, which
// differs where a value is NaN
#[allow(clippy::nonminimal_bool)]
pub(super) fn plastic_sources<T: Real, const L: usize>(
    vp: &Perzyna<T>,
    m: &Material<T>,
    st: StressState,
    sigma: &[Sym3<T>; L],
    eq: &[T; L],
    (f, below): (&[T; L], &[bool; L]),
    dt: T,
) -> [(Sym3<T>, T); L] {
    use tsph_materials::{contract, deviator};
    let mut out = [(Sym3::zeros(), T::zero()); L];
    // the call's return below the yield surface: the screen's
    let mut live: [bool; L] = std::array::from_fn(|b| !below[b]);
    // the flow direction `n` and `k = n : D : n`
    let mut k = [T::zero(); L];
    for b in 0..L {
        if live[b] {
            let n = deviator(&sigma[b]) * (T::of(1.5) / f[b]);
            k[b] = contract(&n, &st.stress_rate(&m.elastic, &n));
        }
    }
    // `Perzyna::flow_implicit`: its screen (its yield test, the same as
    // above, already holds), then the increment
    let mut de = [T::zero(); L];
    for b in 0..L {
        live[b] =
            live[b] && !(vp.fluidity == T::zero() || !(k[b] > T::zero()) || !(dt > T::zero()));
        if live[b] {
            de[b] = vp
                .closed_form_increment(f[b], eq[b], dt, k[b])
                .unwrap_or_else(|| vp.bisected_increment(f[b], eq[b], dt, k[b]));
        }
    }
    for b in 0..L {
        if live[b] {
            let rate = de[b] / dt;
            if rate == T::zero() {
                continue;
            }
            let strain_rate = deviator(&sigma[b]) * (rate * T::of(1.5) / f[b]);
            out[b] = (-st.stress_rate(&m.elastic, &strain_rate), rate);
        }
    }
    out
}

/// `F ≤ F0(ε̄vp)`: the test by which [`plastic_source`] returns no source,
/// in both its forms (the same functions on the same values, so a screen
/// built on it gives the call's bits).
#[inline(always)]
pub(super) fn below_yield<T: Real>(vp: &Perzyna<T>, sigma: &Sym3<T>, eq: T) -> bool {
    tsph_materials::von_mises(sigma) <= vp.current_yield(eq)
}

/// The particles the real sources screen against the yield surface at a
/// time ([`real_sources`]).
const SCREEN_LANES: usize = 8;

crate::isa::dispatched! {
    /// The sources `Sⁿ` and `ε̄̇vpⁿ` at the real particles at `tⁿ`, which the
    /// first step interpolates to the virtual particles (eq. 22). Nothing to do
    /// for an elastic material.
    pub fn real_sources<T: Real, const D: usize>(
        c: &Coefficients<T>,
        state: &State<T, D>,
        source: &mut StressArray<T, D>,
        eq_rate: &mut [T],
        targets: &crate::runs::Runs,
        halo: &[u32],
    ) {
        let Some(vp) = &c.material.viscoplastic else {
            return;
        };
        let first_dt = c.first_source_dt();
        let layout = source.layout();
        let at = |i: usize, s: &mut [T], r: &mut T| {
            let (src, rate) = plastic_source(
                vp,
                &c.material,
                c.stress_state,
                &state.stress.get(i),
                state.eq_vp_strain[i],
                first_dt,
            );
            layout.store(s, &src);
            *r = rate;
        };
        // Screened `SCREEN_LANES` particles at a time: below the yield
        // surface the source is zero, and a block of particles all below it
        // is written as zeros without a call per particle. The screen's `F`
        // and `F0` are those `plastic_source` computes (the same functions
        // on the same values), so the bits are those of the call: zero when
        // `F ≤ F0` in both the explicit and the implicit forms. The screen's
        // independent square roots and divisions overlap, where the calls'
        // dependent ones did not (the pass is latency-bound). A block with
        // particles above it takes, in the implicit form, their sources side
        // by side ([`plastic_sources`], each lane the call's bits).
        const B: usize = SCREEN_LANES;
        let stride = layout.stride();
        let span = targets.span();
        let (c0, c1) = (span.start / B, span.end.div_ceil(B));
        (
            source.as_mut_slice().par_chunks_mut(B * stride),
            eq_rate.par_chunks_mut(B),
        )
            .into_par_iter()
            .enumerate()
            .skip(c0)
            .take(c1.saturating_sub(c0))
            .with_min_len(256 / B)
            .for_each(|(k, (s, r))| {
                let i0 = k * B;
                if r.len() == B && targets.covers(i0..i0 + B) {
                    let point = |b: usize| (state.stress.get(i0 + b), state.eq_vp_strain[i0 + b]);
                    let (f, below) = screen::<T, B>(vp, point);
                    if below.iter().all(|&x| x) {
                        s.fill(T::zero());
                        r.fill(T::zero());
                        return;
                    }
                    if let Some(dt) = first_dt {
                        let sig = std::array::from_fn(|b| state.stress.get(i0 + b));
                        let eq = std::array::from_fn(|b| state.eq_vp_strain[i0 + b]);
                        let (m, st) = (&c.material, c.stress_state);
                        let out = plastic_sources(vp, m, st, &sig, &eq, (&f, &below), dt);
                        for ((s, r), (src, rate)) in s.chunks_exact_mut(stride).zip(r).zip(out) {
                            layout.store(s, &src);
                            *r = rate;
                        }
                        return;
                    }
                }
                for (b, (s, r)) in s.chunks_exact_mut(stride).zip(r).enumerate() {
                    if targets.contains(i0 + b) {
                        at(i0 + b, s, r);
                    }
                }
            });
        // the halo's sources, which the first step reads with the rank's own
        let slots = source.as_mut_slice();
        for &j in halo {
            let j = j as usize;
            at(j, &mut slots[j * stride..(j + 1) * stride], &mut eq_rate[j]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Runs;
    use crate::settings::{Settings, SourceUpdate};
    use tsph_materials::{IsotropicElastic, voigt_index};

    fn material() -> Material<f64> {
        Material {
            density: 2000.0,
            elastic: IsotropicElastic::new(1e8, 0.0).expect("elastic"),
            viscoplastic: Some(Perzyna::with_floor(1e5, -1e7, 1.0, 0.0, 0.1).expect("perzyna")),
        }
    }

    /// [`plastic_sources`] gives each lane the bits of its own call of
    /// [`plastic_source`] (implicit), and nothing to a lane marked below
    /// the surface: stress points from 0.3 to 3 `σY` in spread directions
    /// and plastic strains up to past the floor, for the closed forms
    /// (N = 1 softening and hardening, N = 0) and the bisection (N = 2),
    /// in plane strain and in a bar, over three steps. Mutation: the rate's
    /// `rate × 1.5 / F` as `rate × (1.5 / F)` fails the bits.
    #[test]
    fn the_batched_sources_are_each_points_own_call() {
        let perzyna = [
            Perzyna::with_floor(1e5, -1e7, 25.0, 1.0, 0.1),
            Perzyna::with_floor(1e5, 2e6, 25.0, 1.0, 0.1),
            Perzyna::with_floor(1e5, -1e7, 1.0, 0.0, 0.1),
            Perzyna::with_floor(1e5, -1e7, 25.0, 2.0, 0.1),
        ];
        let mut above = 0;
        for vp in perzyna.map(|p| p.expect("perzyna")) {
            let m = Material {
                density: 2000.0,
                elastic: IsotropicElastic::new(1e8, 0.3).expect("elastic"),
                viscoplastic: Some(vp),
            };
            for st in [StressState::PlaneStrain, StressState::UniaxialStress] {
                for dt in [1e-5, 1e-3, 1e-1] {
                    for block in 0..8 {
                        let sig: [Sym3<f64>; 8] = std::array::from_fn(|b| {
                            let i = (block * 8 + b) as f64;
                            let a = i * 0.7;
                            let mut s = Sym3::from_row_slice(&[
                                a.cos(),
                                (a + 2.1).cos(),
                                (a + 4.2).cos(),
                                0.2 * a.cos(),
                                0.0,
                                0.3 * a.sin(),
                            ]);
                            let scale = 0.3 + 2.7 * (i * 0.37).fract();
                            s *= scale * 1e5 / tsph_materials::von_mises(&s);
                            s[0] -= 1e4 * (i % 3.0);
                            s
                        });
                        let eq: [f64; 8] = std::array::from_fn(|b| 2e-3 * ((block + b) % 6) as f64);
                        // the screen, and one lane marked below whatever it is
                        let (f, screened) = screen::<f64, 8>(&vp, |b| (sig[b], eq[b]));
                        let below: [bool; 8] = std::array::from_fn(|b| {
                            assert_eq!(screened[b], below_yield(&vp, &sig[b], eq[b]));
                            b == block % 8 || screened[b]
                        });
                        let out = plastic_sources(&vp, &m, st, &sig, &eq, (&f, &below), dt);
                        for b in 0..8 {
                            let want = if below[b] {
                                (Sym3::zeros(), 0.0)
                            } else {
                                above += 1;
                                plastic_source(&vp, &m, st, &sig[b], eq[b], Some(dt))
                            };
                            let bits =
                                |(s, r): (Sym3<f64>, f64)| (s.map(f64::to_bits), r.to_bits());
                            assert_eq!(bits(out[b]), bits(want), "{vp:?} {st:?} dt {dt} lane {b}");
                        }
                    }
                }
            }
        }
        assert!(above > 500, "{above} lanes above the yield surface");
    }

    #[test]
    fn below_yield_there_is_no_source_and_above_it_relaxes_the_stress() {
        let m = material();
        let vp = m.viscoplastic.expect("viscoplastic");
        let st = StressState::UniaxialStress;
        let mut s = Sym3::<f64>::zeros();
        s[voigt_index(0, 0)] = 0.5e5;
        assert_eq!(plastic_source(&vp, &m, st, &s, 0.0, None).1, 0.0);
        s[voigt_index(0, 0)] = 2e5;
        let (src, rate) = plastic_source(&vp, &m, st, &s, 0.0, None);
        assert!(rate > 0.0 && src[voigt_index(0, 0)] < 0.0);
        // N = 0: ε̄̇vp = γ, the source −E γ in 1D
        assert!((src[voigt_index(0, 0)] + 1e8).abs() < 1e-6);
        // the backward-Euler rate of the step law is the explicit one while
        // the step does not reach the yield surface (γ Δt = 1e-3 against
        // the return's (F − σY)/(E + H) = 1.11e-3)
        let (src_be, _) = plastic_source(&vp, &m, st, &s, 0.0, Some(1e-3));
        assert!((src_be[voigt_index(0, 0)] - src[voigt_index(0, 0)]).abs() < 1e-9 * 1e8);
        // and smaller where it would cross it: the stress stops on the
        // softened surface, F − E Δε̄ = σY + H Δε̄
        let dt = 1e-2;
        let (src_be, rate) = plastic_source(&vp, &m, st, &s, 0.0, Some(dt));
        assert!(src_be[voigt_index(0, 0)].abs() < src[voigt_index(0, 0)].abs());
        let de = rate * dt;
        assert!((2e5 - 1e8 * de - (1e5 - 1e7 * de)).abs() < 1e-6, "{de}");
    }

    /// The screened pass gives each target the bits of [`plastic_source`]
    /// called alone, and leaves the other particles as they were: blocks all
    /// below the yield surface (written as zeros at once), blocks that mix
    /// particles below and above it, blocks cut by a gap in the targets and
    /// the last, short block, in the explicit and the implicit forms, with
    /// softening (each particle's `F0` its own) and halo particles; in the
    /// implicit form a whole mixed block takes [`plastic_sources`].
    /// Mutations: a screen that writes a block as zeros when one of its
    /// particles is above the yield surface (`any` for `all`), and a mixed
    /// block's sources stored one lane off, each fail the bits.
    #[test]
    fn the_screened_sources_are_each_particles_own_bits() {
        let m = material();
        let vp = m.viscoplastic.expect("viscoplastic");
        let n = 45;
        let mut state = State::<f64, 2>::for_material(
            n,
            true,
            crate::state::StressLayout::of(StressState::PlaneStrain),
        );
        // the first two blocks below yield (`F` up to 0.9 `σY`), the rest from
        // 0.5 to 1.5 `σY`; a deterministic spread of directions
        for i in 0..n {
            let scale = if i < 16 {
                0.9
            } else {
                0.5 + (i as f64 * 0.37).fract()
            };
            let a = i as f64 * 0.7;
            let dev = [
                a.cos(),
                (a + 2.1).cos(),
                (a + 4.2).cos(),
                0.0,
                0.0,
                0.3 * a.sin(),
            ];
            let mut sig = Sym3::from_row_slice(&dev);
            sig *= scale * 1e5 / tsph_materials::von_mises(&sig);
            for k in 0..3 {
                sig[k] -= 2e4 * (i % 3) as f64;
            }
            state.stress.set(i, &sig);
            state.eq_vp_strain[i] = 1e-4 * (i % 5) as f64;
        }
        let mask: Vec<bool> = (0..n).map(|i| i % 13 != 5).collect();
        let (targets, halo) = (Runs::from_mask(&mask), vec![5_u32, 18]);
        for update in [SourceUpdate::Explicit, SourceUpdate::Implicit] {
            let settings = Settings::<f64> {
                source_update: update,
                ..Default::default()
            };
            let c = Coefficients::new(1e-6, m, StressState::PlaneStrain, &settings, false, 1);
            let mut src = StressArray::<f64, 2>::zeros_in(n, state.stress.layout());
            for i in 0..n {
                src.set(i, &Sym3::repeat(7.0));
            }
            let mut rate = vec![7.0; n];
            real_sources(&c, &state, &mut src, &mut rate, &targets, &halo);
            let mut yielding = 0;
            for i in 0..n {
                let (s, r) = if mask[i] || halo.contains(&(i as u32)) {
                    let sig = state.stress.get(i);
                    let eq = state.eq_vp_strain[i];
                    plastic_source(&vp, &m, c.stress_state, &sig, eq, c.first_source_dt())
                } else {
                    (Sym3::repeat(7.0), 7.0)
                };
                yielding += usize::from(r > 0.0);
                assert_eq!(rate[i].to_bits(), r.to_bits(), "{update:?}, particle {i}");
                let got = src.get(i);
                for k in src.layout().stored() {
                    assert_eq!(
                        got[*k].to_bits(),
                        s[*k].to_bits(),
                        "{update:?}, particle {i}"
                    );
                }
            }
            assert!(yielding > 8 && yielding < n - 16, "{yielding} yielding");
        }
    }

    #[test]
    fn real_sources_fill_every_particle_and_skip_elastic_materials() {
        let m = material();
        let mut state = State::<f64, 1>::zeros(3);
        state.stress.set_component(1, voigt_index(0, 0), 2e5);
        let settings = Settings::<f64> {
            source_update: SourceUpdate::Explicit,
            ..Default::default()
        };
        let c = Coefficients::new(1e-6, m, StressState::UniaxialStress, &settings, false, 1);
        let (mut src, mut rate) = (StressArray::zeros(3), vec![0.0; 3]);
        real_sources(&c, &state, &mut src, &mut rate, &crate::Runs::all(3), &[]);
        assert_eq!(rate[0], 0.0);
        assert!(rate[1] > 0.0);
        let elastic = Coefficients::new(
            1e-6,
            Material {
                viscoplastic: None,
                ..m
            },
            StressState::UniaxialStress,
            &settings,
            false,
            1,
        );
        let mut rate2 = vec![7.0; 3];
        real_sources(
            &elastic,
            &state,
            &mut src,
            &mut rate2,
            &crate::Runs::all(3),
            &[],
        );
        assert_eq!(rate2, vec![7.0; 3], "elastic: untouched");
    }
}
