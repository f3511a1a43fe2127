//! Wall time of each stage of [`crate::Solver::step`], for `tsph bench`.
//!
//! The traffic count ([`crate::traffic`]) says how many bytes a stage
//! moves; this says how long it takes, under the same stage names, so that
//! bytes over seconds shows which stage runs near the memory bandwidth and
//! which is compute- or latency-bound. Off by default: a step then reads no
//! clock. On, it reads the monotonic clock once per stage (tens of
//! nanoseconds against the milliseconds of a step of a large body). The
//! timing changes no result.

use std::time::Instant;

/// The most stages one step marks.
const MAX_STAGES: usize = 16;

/// The stages of one step as they end: the clock at the last mark and the
/// seconds since it per stage. Inert when made off.
pub(crate) struct Lap {
    last: Option<Instant>,
    marks: [(&'static str, f64); MAX_STAGES],
    n: usize,
}

impl Lap {
    /// A lap that reads the clock when `on`, else does nothing.
    pub(crate) fn new(on: bool) -> Self {
        Self {
            last: on.then(Instant::now),
            marks: [("", 0.0); MAX_STAGES],
            n: 0,
        }
    }

    /// The stage `stage` ends now: the time since the last mark is its.
    #[inline]
    pub(crate) fn mark(&mut self, stage: &'static str) {
        if let Some(t0) = self.last {
            let now = Instant::now();
            if self.n < MAX_STAGES {
                self.marks[self.n] = (stage, (now - t0).as_secs_f64());
                self.n += 1;
            }
            self.last = Some(now);
        }
    }
}

/// The wall time of each stage of [`crate::Solver::step`] summed over the
/// steps since [`crate::Solver::time_stages`] switched it on, in the order
/// the stages first ran. The stage names are those of
/// [`crate::Solver::step_traffic`], plus `halo` for the exchanges of a
/// distributed run and `check` for the step's stability check.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StageTimes {
    /// `(stage, seconds)`, summed over [`StageTimes::steps`] steps.
    pub stages: Vec<(&'static str, f64)>,
    /// The number of steps timed.
    pub steps: u64,
}

impl StageTimes {
    /// Adds one step's lap.
    pub(crate) fn add(&mut self, lap: &Lap) {
        for &(name, s) in &lap.marks[..lap.n] {
            match self.stages.iter_mut().find(|(n, _)| *n == name) {
                Some(e) => e.1 += s,
                None => self.stages.push((name, s)),
            }
        }
        self.steps += 1;
    }

    /// The mean seconds per step of each stage (empty before a step).
    pub fn per_step(&self) -> Vec<(&'static str, f64)> {
        let n = self.steps.max(1) as f64;
        self.stages.iter().map(|&(name, s)| (name, s / n)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_lap_off_marks_nothing_and_one_on_sums_by_stage() {
        let mut off = Lap::new(false);
        off.mark("first step");
        assert_eq!(off.n, 0);
        let mut times = StageTimes::default();
        for _ in 0..2 {
            let mut lap = Lap::new(true);
            lap.mark("first step");
            std::thread::sleep(std::time::Duration::from_millis(2));
            lap.mark("second step");
            lap.mark("first step");
            times.add(&lap);
        }
        assert_eq!(times.steps, 2);
        let names: Vec<_> = times.stages.iter().map(|s| s.0).collect();
        assert_eq!(names, ["first step", "second step"]);
        // the sleep is the second stage's, twice
        assert!(times.stages[1].1 >= 4e-3, "{:?}", times.stages);
        let per = times.per_step();
        assert!((per[1].1 - times.stages[1].1 / 2.0).abs() < 1e-15);
    }
}
