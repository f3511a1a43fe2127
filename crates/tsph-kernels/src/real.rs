//! The floating-point abstraction shared by every tsph crate.

/// The scalar type of a simulation.
///
/// Every numerical crate of tsph is generic over `T: Real`; the driver
/// (`tsph-io`) takes `f64` or `f32` from the scene's
/// `discretisation.precision`, and the bar-precision study measures what
/// single precision costs and saves. The trait adds nothing to nalgebra's
/// [`nalgebra::RealField`] except the thread-safety bounds that rayon needs.
pub trait Real: nalgebra::RealField + Copy + Send + Sync + std::fmt::Debug + 'static {
    /// Converts an `f64` constant or parameter into `T` (rounding for `f32`).
    #[inline]
    fn of(x: f64) -> Self {
        nalgebra::convert::<f64, Self>(x)
    }
    /// Converts `self` into `f64` (exact for `f32` and `f64`).
    #[inline]
    fn to_f64(self) -> f64 {
        nalgebra::try_convert::<Self, f64>(self).unwrap_or(f64::NAN)
    }
    /// Converts a count or index into `T`.
    #[inline]
    fn of_usize(n: usize) -> Self {
        Self::of(n as f64)
    }
    /// The machine type the implementing type is: `Some` for `f32` and
    /// `f64`, `None` (the default) for any other type. tsph-core compiles
    /// its solver's entry points once, in its own crate, for the two
    /// machine types (and the three dimensions), and every caller of
    /// `Solver::<f64, 2>::step` calls that copy; a type with `None` takes
    /// the generic code, compiled where it is called. A type must name a
    /// machine type only if it is that type: the solver checks, and
    /// panics where one names another.
    const MACHINE: Option<Machine> = None;
}

/// The two machine floating-point types ([`Real::MACHINE`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Machine {
    /// `f32`.
    F32,
    /// `f64`.
    F64,
}

impl Real for f64 {
    const MACHINE: Option<Machine> = Some(Machine::F64);
}
impl Real for f32 {
    const MACHINE: Option<Machine> = Some(Machine::F32);
}
