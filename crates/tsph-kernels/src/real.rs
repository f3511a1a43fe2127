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
}

impl Real for f64 {}
impl Real for f32 {}
