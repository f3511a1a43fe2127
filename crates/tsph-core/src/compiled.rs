//! The solver's entry points compiled once, in this crate, for `f32` and
//! `f64` in 1, 2 and 3 dimensions.
//!
//! An optimised build shares no generic instantiation between crates:
//! rustc's `share-generics` is off above opt-level 1 and cannot be turned
//! on in a stable build. So every crate that called
//! `Solver::<f64, 2>::step` compiled the whole scheme again, its rayon
//! loops and every function they inline: the driver (`tsph-io`), the
//! validation library and each of its binaries, every test binary and
//! bench that steps a solver, some ten copies in one build of the
//! workspace, and most of its build time.
//!
//! [`Solver::new`], [`Solver::new_rank`] and [`Solver::step`] are generic
//! wrappers that, for the six `(T, D)` of [`tsph_kernels::Real::MACHINE`]
//! and `D = 1, 2, 3`, call a non-generic function of a module here
//! (`f64_2::step`, ...), compiled in this crate only and linked by every
//! caller. The choice is made in an inline `const` block, so the generic
//! body of an entry point is not even instantiated for those six: a
//! caller compiles a call, not the scheme. Any other `T` takes the generic
//! body, compiled where it is called, as before. The values pass through
//! [`std::any::Any`] downcasts, checked at run time (a type whose
//! `Real::MACHINE` names another type panics there), so no `unsafe`.
//!
//! Same code, same compiler options: the results are those of the generic
//! body, bit for bit (the shipped scenes' outputs compared byte for byte).
//!
//! tsph-core's own unit tests (`cfg(test)`) take the generic bodies: they
//! step a few solvers, and compiling the six copies into their binary
//! would cost more than it saves. The integration tests and every other
//! crate go through the copies here.

// the helpers below serve the copies, which the unit tests leave out
#![cfg_attr(test, allow(dead_code, unused_imports))]

use crate::decomposition::{Decomposition, Exchange};
use crate::scheme::Instability;
use crate::setup::{Setup, SetupError};
use crate::solver::Solver;
use std::any::{Any, type_name};
use tsph_kernels::{Machine, Real};

/// True when `(T, D)` is `(machine, d)`, the test of [`compiled`]'s
/// `const` blocks.
pub(crate) const fn is<T: Real, const D: usize>(machine: Machine, d: usize) -> bool {
    D == d && matches!(T::MACHINE, Some(m) if m as u8 == machine as u8)
}

/// `x` as the `U` it is: `T` and `U` are one type ([`compiled`] chose a
/// module by `Real::MACHINE`).
pub(crate) fn same<T: 'static, U: 'static>(x: T) -> U {
    let mut x = Some(x);
    match (&mut x as &mut dyn Any).downcast_mut::<Option<U>>() {
        Some(u) => u.take().expect("taken once"),
        None => mismatch::<T, U>(),
    }
}

/// [`same`] of a mutable reference.
pub(crate) fn same_mut<T: 'static, U: 'static>(x: &mut T) -> &mut U {
    match (x as &mut dyn Any).downcast_mut::<U>() {
        Some(u) => u,
        None => mismatch::<T, U>(),
    }
}

/// The panic of a `Real::MACHINE` that names another type.
#[cold]
fn mismatch<T, U>() -> ! {
    panic!(
        "{} is not {}: the Real::MACHINE of a solver's float type names another type",
        type_name::<T>(),
        type_name::<U>()
    )
}

/// `compiled!(T, D, |m| body)`: `body`, with `m` the module of this file
/// compiled for `(T, D)`, when `(T, D)` is one of the six; nothing
/// otherwise. `body` returns from the calling entry point, and the generic
/// code after the macro is then never instantiated for those six.
#[cfg(not(test))]
macro_rules! compiled {
    ($t:ident, $d:ident, |$m:ident| $body:expr) => {
        $crate::compiled::compiled!(@ $t, $d, F32, 1, f32_1, $m, $body);
        $crate::compiled::compiled!(@ $t, $d, F32, 2, f32_2, $m, $body);
        $crate::compiled::compiled!(@ $t, $d, F32, 3, f32_3, $m, $body);
        $crate::compiled::compiled!(@ $t, $d, F64, 1, f64_1, $m, $body);
        $crate::compiled::compiled!(@ $t, $d, F64, 2, f64_2, $m, $body);
        $crate::compiled::compiled!(@ $t, $d, F64, 3, f64_3, $m, $body);
    };
    (@ $t:ident, $d:ident, $machine:ident, $dim:literal, $module:ident, $m:ident, $body:expr) => {
        if const { $crate::compiled::is::<$t, $d>(tsph_kernels::Machine::$machine, $dim) } {
            use $crate::compiled::$module as $m;
            $body
        }
    };
}
/// In tsph-core's unit tests, nothing: the generic bodies.
#[cfg(test)]
macro_rules! compiled {
    ($t:ident, $d:ident, |$m:ident| $body:expr) => {};
}
pub(crate) use compiled;

/// The modules of the entry points for each of the six `(T, D)`.
macro_rules! instances {
    ($($module:ident: $t:ty, $d:literal;)*) => {$(
        #[doc = concat!("The entry points of `Solver<", stringify!($t), ", ", stringify!($d), ">`.")]
        #[cfg(not(test))]
        pub(crate) mod $module {
            use super::*;

            /// [`Solver::new`] and [`Solver::new_rank`].
            #[inline(never)]
            pub(crate) fn build(
                setup: Setup<$t, $d>,
                rank: Option<(Box<dyn Exchange>, Decomposition)>,
            ) -> Result<Solver<$t, $d>, SetupError> {
                Solver::build_here(setup, rank)
            }

            /// [`Solver::step`].
            #[inline(never)]
            pub(crate) fn step(s: &mut Solver<$t, $d>) -> Result<(), Instability> {
                s.step_here()
            }
        }
    )*};
}

instances! {
    f32_1: f32, 1;
    f32_2: f32, 2;
    f32_3: f32, 3;
    f64_1: f64, 1;
    f64_2: f64, 2;
    f64_3: f64, 3;
}
