//! A set of particle indices as sorted runs of consecutive indices: the
//! particles a stage steps (every one on a single rank; a rank's own block
//! in a distributed run, [`crate::decomposition`]).
//!
//! A slab of a lattice is a few long runs (one per row of the axes that
//! vary slower than the cut axis), so membership is a binary search among
//! few runs and a pass over the set visits each run's indices in order.
//! Cloning shares the runs (no allocation), so the step can hand its
//! target sets to every stage without allocating.

use rayon::prelude::*;
use std::ops::Range;
use std::sync::Arc;

/// Sorted, disjoint, non-empty, non-adjacent half-open runs of indices.
#[derive(Clone, Debug, PartialEq, Eq, Default)]
pub struct Runs(Arc<[Range<usize>]>);

impl Runs {
    /// The indices `0..n` (no run for `n = 0`).
    pub fn all(n: usize) -> Self {
        Self::from(0..n)
    }

    /// The runs of the indices `i` with `member[i]`.
    pub fn from_mask(member: &[bool]) -> Self {
        let mut runs: Vec<Range<usize>> = Vec::new();
        for (i, _) in member.iter().enumerate().filter(|(_, m)| **m) {
            match runs.last_mut() {
                Some(r) if r.end == i => r.end = i + 1,
                _ => runs.push(i..i + 1),
            }
        }
        Self(runs.into())
    }

    /// One flag per index of `0..n`, true for the members ([`Runs::from_mask`]
    /// read back).
    ///
    /// # Panics
    /// When a member is `n` or more.
    pub fn mask(&self, n: usize) -> Vec<bool> {
        let mut member = vec![false; n];
        for r in self.runs() {
            member[r.clone()].fill(true);
        }
        member
    }

    /// The set of `ranges` given in increasing order, adjacent ones
    /// merged (what [`Runs::runs`] gives, read back, e.g. from a
    /// checkpoint part); `None` when a range is empty or starts before the
    /// one before it ends.
    pub fn from_sorted(ranges: impl IntoIterator<Item = Range<usize>>) -> Option<Self> {
        let mut runs: Vec<Range<usize>> = Vec::new();
        for r in ranges {
            if r.is_empty() || runs.last().is_some_and(|l| r.start < l.end) {
                return None;
            }
            match runs.last_mut() {
                Some(l) if l.end == r.start => l.end = r.end,
                _ => runs.push(r),
            }
        }
        Some(Self(runs.into()))
    }

    /// The sets `0..parts` of a partition given by each index's part
    /// (`part[i] < parts`): O(N).
    pub fn partition(part: &[u32], parts: usize) -> Vec<Self> {
        let mut runs = vec![Vec::<Range<usize>>::new(); parts];
        for (i, &p) in part.iter().enumerate() {
            let r = &mut runs[p as usize];
            match r.last_mut() {
                Some(last) if last.end == i => last.end = i + 1,
                _ => r.push(i..i + 1),
            }
        }
        runs.into_iter().map(|r| Self(r.into())).collect()
    }

    /// The runs, increasing.
    pub fn runs(&self) -> &[Range<usize>] {
        &self.0
    }

    /// Whether `i` is in the set: O(log runs).
    #[inline]
    pub fn contains(&self, i: usize) -> bool {
        match &*self.0 {
            [] => false,
            [r] => r.contains(&i),
            runs => {
                let k = runs.partition_point(|r| r.end <= i);
                k < runs.len() && runs[k].start <= i
            }
        }
    }

    /// Whether every index of `r` (non-empty) is in the set: one run
    /// holds it. O(log runs).
    #[inline]
    pub fn covers(&self, r: Range<usize>) -> bool {
        let k = self.0.partition_point(|q| q.end <= r.start);
        k < self.0.len() && self.0[k].start <= r.start && r.end <= self.0[k].end
    }

    /// The number of indices.
    pub fn len(&self) -> usize {
        self.0.iter().map(|r| r.len()).sum()
    }

    /// Whether the set is empty.
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// The smallest range holding the set (`0..0` when empty): the span a
    /// parallel pass walks, skipping what is not in the set.
    pub fn span(&self) -> Range<usize> {
        match (self.0.first(), self.0.last()) {
            (Some(a), Some(b)) => a.start..b.end,
            _ => 0..0,
        }
    }

    /// The indices, increasing.
    pub fn iter(&self) -> impl Iterator<Item = usize> + '_ {
        self.0.iter().flat_map(Clone::clone)
    }

    /// `f` over the runs in parallel, each run in `chunk`-index pieces,
    /// reduced with `merge` (a reduction whose result must not depend on
    /// the grouping, such as an exact sum).
    pub(crate) fn par_fold<A: Send, F, M, I>(&self, chunk: usize, init: I, f: F, merge: M) -> A
    where
        I: Fn() -> A + Sync + Send,
        F: Fn(&mut A, Range<usize>) + Sync + Send,
        M: Fn(A, A) -> A + Sync + Send,
    {
        self.0
            .par_iter()
            .map(|r| {
                (0..r.len().div_ceil(chunk))
                    .into_par_iter()
                    .map(|c| {
                        let mut a = init();
                        let start = r.start + c * chunk;
                        f(&mut a, start..(start + chunk).min(r.end));
                        a
                    })
                    .reduce(&init, &merge)
            })
            .reduce(&init, &merge)
    }
}

impl From<Range<usize>> for Runs {
    fn from(r: Range<usize>) -> Self {
        if r.is_empty() {
            Self(Vec::new().into())
        } else {
            Self(vec![r].into())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sorted_ranges_become_their_runs_and_others_are_refused() {
        let r = Runs::from_sorted([0..3, 3..5, 7..9]).expect("sorted");
        assert_eq!(r.runs(), &[0..5, 7..9]);
        assert_eq!(
            Runs::from_sorted(Runs::from_mask(&[true, false, true]).runs().iter().cloned()),
            Some(Runs::from_mask(&[true, false, true]))
        );
        assert_eq!(Runs::from_sorted([0..3, 2..5]), None, "overlap");
        assert_eq!(Runs::from_sorted([4..6, 0..2]), None, "order");
        assert_eq!(Runs::from_sorted([0..2, 3..3]), None, "empty");
        assert_eq!(Runs::from_sorted([]), Some(Runs::default()));
    }

    #[test]
    fn a_mask_becomes_its_runs_and_membership_matches_it() {
        let member: Vec<bool> = (0..40).map(|i| (i / 3) % 2 == 0 || i == 31).collect();
        let r = Runs::from_mask(&member);
        for w in r.runs().windows(2) {
            assert!(w[0].end < w[1].start, "{:?}", r.runs());
        }
        for (i, &m) in member.iter().enumerate() {
            assert_eq!(r.contains(i), m, "{i}");
        }
        assert!(!r.contains(40) && !r.contains(1000));
        assert_eq!(r.len(), member.iter().filter(|m| **m).count());
        let listed: Vec<usize> = r.iter().collect();
        let expected: Vec<usize> = (0..40).filter(|&i| member[i]).collect();
        assert_eq!(listed, expected);
        assert_eq!(r.span(), 0..39);
        let part: Vec<u32> = member.iter().map(|&m| u32::from(m)).collect();
        let parts = Runs::partition(&part, 3);
        assert_eq!(parts[1], r);
        assert_eq!(parts[0].len() + parts[1].len(), 40);
        assert!(parts[2].is_empty());
    }

    #[test]
    fn empty_and_whole_sets() {
        let e = Runs::from_mask(&[false; 5]);
        assert!(e.is_empty() && e.runs().is_empty() && e.span() == (0..0) && !e.contains(0));
        assert_eq!(e.len(), 0);
        assert_eq!(Runs::all(0), e);
        let a = Runs::all(7);
        assert_eq!(a.runs().len(), 1);
        assert_eq!(a.span(), 0..7);
        assert!(a.contains(0) && a.contains(6) && !a.contains(7));
    }

    #[test]
    fn par_fold_visits_every_index_once() {
        let member: Vec<bool> = (0..10_000).map(|i| i % 7 != 3 && i % 1000 < 900).collect();
        let r = Runs::from_mask(&member);
        let sum = r.par_fold(
            64,
            || 0u64,
            |a, range| *a += range.map(|i| i as u64).sum::<u64>(),
            |a, b| a + b,
        );
        assert_eq!(sum, r.iter().map(|i| i as u64).sum::<u64>());
    }
}
