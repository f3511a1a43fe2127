//! The bytes one time step moves through memory, counted from the arrays
//! its stages stream ([`crate::Solver::step_traffic`]).
//!
//! The count is the step's compulsory traffic: every array a stage's pass
//! reads or writes, counted once per pass at its stored size, with the
//! neighbours' values that an operator row gathers assumed to come from
//! cache (on a lattice a row's sources lie a few rows of particles apart).
//! A write is counted once, as in the STREAM benchmark (McCalpin 1995),
//! whose triad gives the bandwidth it is divided by. The time this traffic
//! takes at the triad's bandwidth is therefore a lower bound of the step's
//! time: a step that reaches it is memory-bound.

/// One array that one stage of the step streams.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Stream {
    /// The stage (`first step`, `second step`, ...).
    pub stage: &'static str,
    /// The array, as named in the code (`r2v operator`, `state.stress`, ...).
    pub array: &'static str,
    /// Bytes read.
    pub read: usize,
    /// Bytes written.
    pub written: usize,
}

/// The arrays one step streams, stage by stage.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct StepTraffic {
    /// Every array of every stage, in the step's order.
    pub streams: Vec<Stream>,
}

impl StepTraffic {
    /// Bytes read by one step.
    pub fn read(&self) -> usize {
        self.streams.iter().map(|s| s.read).sum()
    }

    /// Bytes written by one step.
    pub fn written(&self) -> usize {
        self.streams.iter().map(|s| s.written).sum()
    }

    /// Bytes moved by one step (read + written).
    pub fn total(&self) -> usize {
        self.read() + self.written()
    }

    /// Bytes moved by `stage`.
    pub fn stage(&self, stage: &str) -> usize {
        self.streams
            .iter()
            .filter(|s| s.stage == stage)
            .map(|s| s.read + s.written)
            .sum()
    }

    /// The stages in the step's order, each once.
    pub fn stages(&self) -> Vec<&'static str> {
        let mut out: Vec<&'static str> = Vec::new();
        for s in &self.streams {
            if !out.contains(&s.stage) {
                out.push(s.stage);
            }
        }
        out
    }

    pub(crate) fn read_of<A: ?Sized>(&mut self, stage: &'static str, array: &'static str, a: &A) {
        self.push(stage, array, std::mem::size_of_val(a), 0);
    }

    pub(crate) fn write_of<A: ?Sized>(&mut self, stage: &'static str, array: &'static str, a: &A) {
        self.push(stage, array, 0, std::mem::size_of_val(a));
    }

    pub(crate) fn push(
        &mut self,
        stage: &'static str,
        array: &'static str,
        read: usize,
        written: usize,
    ) {
        if read + written > 0 {
            self.streams.push(Stream {
                stage,
                array,
                read,
                written,
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_totals_add_the_streams_and_empty_streams_are_dropped() {
        let mut t = StepTraffic::default();
        t.read_of("a", "x", &[0.0f64; 4][..]);
        t.write_of("a", "y", &[0.0f32; 2][..]);
        t.push("b", "z", 0, 0);
        t.push("b", "w", 3, 5);
        assert_eq!((t.read(), t.written(), t.total()), (35, 13, 48));
        assert_eq!(t.stages(), vec!["a", "b"]);
        assert_eq!((t.stage("a"), t.stage("b")), (40, 8));
        assert_eq!(t.streams.len(), 3);
    }

    use crate::{BoundaryGroup, Condition, Particles, Selection, Settings, Setup, Solver};
    use crate::{SourceUpdate, TimeFunction};
    use tsph_kernels::nalgebra::SVector;
    use tsph_materials::{IsotropicElastic, Material, Perzyna, StressState};

    /// A plane-strain block of `nx × ny` particles, pushed at the top,
    /// fixed at the bottom, in `T`.
    fn block<T: tsph_kernels::Real>(
        nx: usize,
        ny: usize,
        plastic: Option<SourceUpdate>,
    ) -> Solver<T, 2> {
        let p = Particles::lattice(
            SVector::from([T::zero(), T::zero()]),
            SVector::from([T::of(0.5), T::one()]),
            [nx, ny],
        )
        .expect("lattice");
        let side = |name: &str, c: Condition| BoundaryGroup {
            name: name.into(),
            selection: Selection::Side(name.into()),
            conditions: vec![c],
        };
        let setup = Setup {
            particles: p,
            material: Material {
                density: T::of(2000.0),
                elastic: IsotropicElastic::new(T::of(8e7), T::of(0.3)).expect("elastic"),
                viscoplastic: plastic.map(|_| {
                    Perzyna::new(T::of(5e5), T::of(-8e6), T::of(25.0), T::one()).expect("vp")
                }),
            },
            stress_state: StressState::PlaneStrain,
            boundaries: vec![
                side("y_min", Condition::Fixed),
                side(
                    "y_max",
                    Condition::Velocity {
                        component: 1,
                        function: TimeFunction::Constant(-1.0),
                    },
                ),
            ],
            loads: vec![],
            settings: Settings {
                smoothing_ratio: T::of(1.2),
                courant: T::of(0.3),
                source_update: plastic.unwrap_or_default(),
                ..Default::default()
            },
        };
        Solver::new(setup).expect("solver")
    }

    /// The count follows the scene: an elastic block streams no source,
    /// an interpolated source streams the n+½ sources and the local return
    /// does not; the operators are counted at their stored size (shared
    /// row patterns once); `f32` halves every float array; per particle a
    /// larger block moves no more, and at least its state.
    #[test]
    fn the_step_traffic_lists_what_the_scene_streams() {
        let elastic = block::<f64>(11, 21, None);
        let t = elastic.step_traffic();
        assert!(!t.stages().contains(&"real sources"), "{:?}", t.stages());
        assert!(
            t.streams
                .iter()
                .all(|s| !s.array.starts_with("half.source"))
        );
        let op = elastic.real_to_virtual();
        let listed = t.streams.iter().find(|s| s.array == "r2v operator");
        assert_eq!(listed.map(|s| s.read), Some(op.bytes()));
        // per target a pattern index and a first source, and the patterns:
        // fewer bytes than a u32, a weight and a gradient per pair
        assert!(op.bytes() >= op.n_targets() * 8);
        assert!(op.bytes() < op.n_pairs() * (4 + 3 * 8), "{}", op.bytes());
        // the state: v, σ at n read twice (both steps), written once each
        let nr = 11 * 21;
        let first = t.stage("first step");
        assert!(first >= op.bytes() + nr * (2 + 6) * 8, "{first}");

        let explicit = block::<f64>(11, 21, Some(SourceUpdate::Explicit)).step_traffic();
        assert!(explicit.stages().contains(&"real sources"));
        assert!(explicit.streams.iter().any(|s| s.array == "half.source"));
        assert!(explicit.total() > t.total());
        let local = block::<f64>(11, 21, Some(SourceUpdate::Local)).step_traffic();
        assert!(local.stages().contains(&"real sources"));
        assert!(local.streams.iter().all(|s| s.array != "half.source"));
        assert!(local.total() < explicit.total());

        let single = block::<f32>(11, 21, None).step_traffic();
        let float = |t: &StepTraffic, a: &str| {
            t.streams
                .iter()
                .filter(|s| s.array == a)
                .map(|s| s.read + s.written)
                .sum::<usize>()
        };
        for a in ["state.stress", "half.velocity", "next.velocity"] {
            assert_eq!(2 * float(&single, a), float(&t, a), "{a}");
        }
        // per real particle the larger block moves no more (its interior
        // rows share patterns) and at least its state: v and σ read by both
        // steps and written once
        let larger = block::<f64>(21, 41, None).step_traffic();
        let (small, large) = (
            t.total() as f64 / nr as f64,
            larger.total() as f64 / (21.0 * 41.0),
        );
        assert!(
            large <= small && large >= (2.0 + 6.0) * 8.0 * 3.0,
            "{large} vs {small}"
        );
    }
}
