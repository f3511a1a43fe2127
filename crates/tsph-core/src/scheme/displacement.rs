//! The displacement of the real particles (an output, and the state of the
//! hourglass control).

use super::coefficients::Coefficients;
use crate::state::State;
use rayon::prelude::*;
use tsph_kernels::Real;
use tsph_kernels::nalgebra::SVector;

/// `uⁿ⁺¹ = uⁿ + Δu` with `Δu = Δt (vⁿ + vⁿ⁺¹)/2` (trapezoid), or under the
/// midpoint update `Δu = Δt Ĩ v^{n+½}` (`mid`) except for the prescribed
/// velocity components (bits of `prescribed`), which keep the trapezoid
/// rule so that prescribed motions stay exact. Writes `Δu/Δt` to `rate`.
/// `next` must hold the velocity at `t^{n+1}` with the boundary conditions
/// imposed.
pub fn update_displacement<T: Real, const D: usize>(
    c: &Coefficients<T>,
    prescribed: &[u8],
    mid: &[SVector<T, D>],
    state: &State<T, D>,
    next: &mut State<T, D>,
    rate: &mut [SVector<T, D>],
    targets: &crate::runs::Runs,
) {
    let (v0, u0) = (&state.velocity, &state.displacement);
    let inv_dt = T::one() / c.dt;
    (
        next.displacement.par_iter_mut(),
        next.velocity.par_iter(),
        rate.par_iter_mut(),
    )
        .into_par_iter()
        .enumerate()
        .skip(targets.span().start)
        .take(targets.span().len())
        .with_min_len(512)
        .filter(|(i, _)| targets.contains(*i))
        .for_each(|(i, (u, v1, rate))| {
            let trapezoid = (v0[i] + v1) * c.half_dt;
            let du = if c.midpoint {
                let m = mid[i] * c.dt;
                SVector::from_fn(|k, _| {
                    if prescribed[i] & (1 << k) != 0 {
                        trapezoid[k]
                    } else {
                        m[k]
                    }
                })
            } else {
                trapezoid
            };
            *u = u0[i] + du;
            *rate = du * inv_dt;
        });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::settings::{DisplacementUpdate, Settings};
    use tsph_materials::{IsotropicElastic, Material, StressState};

    fn coefficients(update: DisplacementUpdate) -> Coefficients<f64> {
        let m = Material {
            density: 1.0,
            elastic: IsotropicElastic::new(1.0, 0.0).expect("elastic"),
            viscoplastic: None,
        };
        let s = Settings {
            displacement_update: update,
            ..Default::default()
        };
        Coefficients::new(0.5, m, StressState::PlaneStrain, &s, false, 2)
    }

    #[test]
    fn trapezoid_and_midpoint_rules_and_prescribed_components() {
        let mut state = State::<f64, 2>::zeros(1);
        state.velocity[0] = SVector::from([1.0, 2.0]);
        state.displacement[0] = SVector::from([10.0, 20.0]);
        let mut next = state.clone();
        next.velocity[0] = SVector::from([3.0, 4.0]);
        let mid = [SVector::from([5.0, 6.0])];
        let mut rate = [SVector::zeros()];
        update_displacement(
            &coefficients(DisplacementUpdate::Trapezoid),
            &[0],
            &mid,
            &state,
            &mut next,
            &mut rate,
            &crate::Runs::all(1),
        );
        assert_eq!(next.displacement[0], SVector::from([11.0, 21.5]));
        assert_eq!(rate[0], SVector::from([2.0, 3.0]));
        // midpoint, y prescribed: x from Ĩv^{n+½}, y by the trapezoid rule
        update_displacement(
            &coefficients(DisplacementUpdate::Midpoint),
            &[0b10],
            &mid,
            &state,
            &mut next,
            &mut rate,
            &crate::Runs::all(1),
        );
        assert_eq!(next.displacement[0], SVector::from([12.5, 21.5]));
    }
}
