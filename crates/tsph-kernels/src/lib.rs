//! # tsph-kernels
//!
//! The spatial building blocks of Taylor-SPH, with no knowledge of materials
//! or time stepping:
//!
//! * [`Real`]: the scalar abstraction (f64 by default, f32 for measurement);
//! * [`CubicBSpline`]: the kernel of eq. (14) in 1D, 2D and 3D, and
//!   [`Kernel`] with its [`KernelShape`]: radial (the paper's) or the tensor
//!   product of the 1D B-spline;
//! * [`CellList`]: fixed-radius neighbour search over reference positions;
//! * [`Operator`]: precomputed corrected interpolation (eq. 18) and corrected
//!   gradient (eq. 19–20 on the Shepard kernel) from one particle set to
//!   another, built once for the Lagrangian kernel.
//!
//! Particle generation, boundary conditions and the time scheme live in
//! `tsph-core`. The math crate is re-exported as [`nalgebra`] so that users
//! get matching versions.

pub use nalgebra;

mod kernel;
mod neighbours;
mod operator;
mod real;

pub use kernel::{CubicBSpline, Kernel, KernelShape};
pub use neighbours::CellList;
pub use operator::{
    BUILD_BLOCK, Correction, Operator, OperatorError, OperatorSettings, PIVOT_TOLERANCE_EPSILONS,
    Row, RowInterner, invert, is_run, same_bits, snap_tolerance, snapped, try_inverse,
};
pub use real::{Machine, Real};
