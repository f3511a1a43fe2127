//! Functions of time for prescribed boundary values and loads.

/// A scalar function of time `f(t)` (the unit is that of the quantity it
/// prescribes; `t` in s).
#[derive(Clone, Debug, PartialEq)]
pub enum TimeFunction {
    /// `f(t) = value` for all t.
    Constant(f64),
    /// `f(t) = value` for `start ≤ t ≤ end`, 0 otherwise — the paper's
    /// `v0(t)` of §4.1 is `Step { value: 1, start: 0, end: 2.5e-3 }`.
    Step {
        /// Value inside the window.
        value: f64,
        /// Start of the window (s).
        start: f64,
        /// End of the window (s), inclusive; `f64::INFINITY` for none.
        end: f64,
    },
    /// `f(t) = value · min(t / rise, 1)` for `t ≥ 0` (0 before), then 0 after
    /// `end` (`f64::INFINITY` for never).
    Ramp {
        /// Final value.
        value: f64,
        /// Rise time (s, > 0).
        rise: f64,
        /// Time after which the value is 0 (s).
        end: f64,
    },
    /// Piecewise-linear interpolation of `(t, f)` pairs with strictly
    /// increasing `t`, constant beyond the first and last points.
    Table(Vec<(f64, f64)>),
}

impl TimeFunction {
    /// Evaluates `f(t)`.
    pub fn eval(&self, t: f64) -> f64 {
        match self {
            TimeFunction::Constant(v) => *v,
            TimeFunction::Step { value, start, end } => {
                if t >= *start && t <= *end {
                    *value
                } else {
                    0.0
                }
            }
            TimeFunction::Ramp { value, rise, end } => {
                if t < 0.0 || t > *end {
                    0.0
                } else {
                    value * (t / rise).min(1.0)
                }
            }
            TimeFunction::Table(pts) => {
                if pts.is_empty() {
                    return 0.0;
                }
                if t <= pts[0].0 {
                    return pts[0].1;
                }
                for w in pts.windows(2) {
                    let ((t0, f0), (t1, f1)) = (w[0], w[1]);
                    if t <= t1 {
                        return f0 + (f1 - f0) * (t - t0) / (t1 - t0);
                    }
                }
                pts[pts.len() - 1].1
            }
        }
    }

    /// Checks the parameters; returns a description of the first problem.
    pub fn validate(&self) -> Result<(), String> {
        let finite = |x: f64, what: &str| {
            if x.is_finite() {
                Ok(())
            } else {
                Err(format!("{what} must be finite"))
            }
        };
        match self {
            TimeFunction::Constant(v) => finite(*v, "value"),
            TimeFunction::Step { value, start, end } => {
                finite(*value, "value")?;
                finite(*start, "start")?;
                if end.is_nan() || end < start {
                    return Err("end must be >= start".into());
                }
                Ok(())
            }
            TimeFunction::Ramp { value, rise, end } => {
                finite(*value, "value")?;
                if !(rise.is_finite() && *rise > 0.0) {
                    return Err("rise must be a finite time > 0".into());
                }
                if end.is_nan() || *end < 0.0 {
                    return Err("end must be >= 0".into());
                }
                Ok(())
            }
            TimeFunction::Table(pts) => {
                if pts.is_empty() {
                    return Err("a table needs at least one [t, value] point".into());
                }
                for (t, f) in pts {
                    finite(*t, "every time")?;
                    finite(*f, "every value")?;
                }
                if pts.windows(2).any(|w| w[1].0 <= w[0].0) {
                    return Err("table times must increase strictly".into());
                }
                Ok(())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shapes() {
        let s = TimeFunction::Step {
            value: 1.0,
            start: 0.0,
            end: 2.5e-3,
        };
        assert_eq!(s.eval(0.0), 1.0);
        assert_eq!(s.eval(2.5e-3), 1.0);
        assert_eq!(s.eval(2.6e-3), 0.0);
        let r = TimeFunction::Ramp {
            value: 2.0,
            rise: 1.0,
            end: f64::INFINITY,
        };
        assert_eq!(r.eval(0.5), 1.0);
        assert_eq!(r.eval(3.0), 2.0);
        let t = TimeFunction::Table(vec![(0.0, 0.0), (1.0, 2.0), (2.0, 0.0)]);
        assert_eq!(t.eval(-1.0), 0.0);
        assert_eq!(t.eval(0.5), 1.0);
        assert_eq!(t.eval(1.5), 1.0);
        assert_eq!(t.eval(9.0), 0.0);
        assert!(
            TimeFunction::Table(vec![(1.0, 0.0), (1.0, 1.0)])
                .validate()
                .is_err()
        );
        assert!(
            TimeFunction::Ramp {
                value: 1.0,
                rise: 0.0,
                end: 1.0
            }
            .validate()
            .is_err()
        );
    }
}
