//! A static domain decomposition: the real and the virtual particles split
//! into one slab per rank along the body's longest axis, and the halos
//! each rank reads from the others, planned once from the operators.
//!
//! The kernel is Lagrangian, so every row of both operators, every mirror
//! image and every hourglass pair is fixed for the run, and so is what a
//! rank must receive before each of the two steps: the real particles its
//! virtual rows read (through their images' parents and anchors, and the
//! hourglass fit's neighbours two pairs deep), and the virtual particles
//! its real rows read. [`DomainPlan::new`] lists them from the operators
//! themselves, so a halo that missed a source would read a value the rank
//! never received (the tests poison those and compare bits).
//!
//! Blocks are slabs along the real set's longest axis ([`slabs`]): each
//! set sorted by its coordinate on that axis (ties by index) and cut
//! into count-balanced pieces, so that the cut is a section of the body
//! whatever the lattice's index order; a block is a set of index runs
//! ([`Runs`]), one per row of the lattice axes slower than the cut axis.
//! Results do not depend on the split: every sum over a row runs over its
//! sources in their fixed order on whichever rank owns the target, and
//! every reduction is exact ([`crate::exact`]).
//!
//! The transport is the [`Exchange`] trait: one rank ([`Serial`]) and
//! ranks as threads of one process ([`Threads`], what the tests use) in
//! this crate, MPI in the command line's `mpi` feature.

use crate::exact::{ExactSum, LIMBS};
use crate::runs::Runs;
use std::ops::Range;

/// The messages a distributed run needs, implemented over a transport (MPI
/// in `tsph-cli`'s `mpi` feature, [`Serial`] for one rank). Every method is
/// collective: every rank calls it, in the same order, with the same
/// lengths.
pub trait Exchange: Send + Sync + std::fmt::Debug {
    /// This rank, `0..ranks()`.
    fn rank(&self) -> usize;
    /// The number of ranks.
    fn ranks(&self) -> usize;
    /// Sends `send[s]` to each rank `s` and receives from each rank `s`
    /// into `recv[s]` (its length is the message's; empty for none).
    fn swap(&self, send: &[Vec<f64>], recv: &mut [Vec<f64>]);
    /// The element-wise sum of `values` over the ranks, on every rank
    /// (exact: integers).
    fn sum(&self, values: &mut [i64]);
    /// The concatenation over the ranks, in rank order, of each rank's
    /// `mine` (rank `s` gives `counts[s]` values), on every rank.
    fn all_gather(&self, mine: &[f64], counts: &[usize]) -> Vec<f64>;
    /// Rank 0's `value`, on every rank (decisions a rank takes from its own
    /// clock or signals, such as a checkpoint due by wall time).
    fn agree(&self, value: bool) -> bool;
}

/// The transport of a single rank: nothing to send.
#[derive(Debug, Default, Clone, Copy)]
pub struct Serial;

impl Exchange for Serial {
    fn rank(&self) -> usize {
        0
    }
    fn ranks(&self) -> usize {
        1
    }
    fn swap(&self, _send: &[Vec<f64>], _recv: &mut [Vec<f64>]) {}
    fn sum(&self, _values: &mut [i64]) {}
    fn all_gather(&self, mine: &[f64], _counts: &[usize]) -> Vec<f64> {
        mine.to_vec()
    }
    fn agree(&self, value: bool) -> bool {
        value
    }
}

/// Ranks as threads of one process: the transport of the tests, and of a
/// decomposition checked without MPI. [`Threads::new`] gives one handle
/// per rank; each rank's solver runs in its own thread.
#[derive(Debug, Clone)]
pub struct Threads {
    rank: usize,
    shared: std::sync::Arc<Shared>,
}

#[derive(Debug)]
struct Shared {
    ranks: usize,
    barrier: Gate,
    /// `mail[from * ranks + to]`.
    mail: std::sync::Mutex<Vec<Vec<f64>>>,
    /// One slot per rank for the collectives.
    slots: std::sync::Mutex<Vec<Vec<i64>>>,
}

impl Threads {
    /// One handle per rank of `ranks`.
    pub fn new(ranks: usize) -> Vec<Threads> {
        let shared = std::sync::Arc::new(Shared {
            ranks,
            barrier: Gate::default(),
            mail: std::sync::Mutex::new(vec![Vec::new(); ranks * ranks]),
            slots: std::sync::Mutex::new(vec![Vec::new(); ranks]),
        });
        (0..ranks)
            .map(|rank| Threads {
                rank,
                shared: shared.clone(),
            })
            .collect()
    }

    /// Runs `rank` on `ranks` threads, each with its own handle, and
    /// returns their results in rank order. A rank's panic is raised again
    /// here once every rank has ended (a rank that panics releases the
    /// others waiting on it, so none hangs).
    pub fn run<R: Send>(ranks: usize, rank: impl Fn(Threads) -> R + Sync) -> Vec<R> {
        let rank = &rank;
        std::thread::scope(|scope| {
            let runs: Vec<_> = Threads::new(ranks)
                .into_iter()
                .map(|h| scope.spawn(move || rank(h)))
                .collect();
            runs.into_iter()
                .map(|r| {
                    r.join()
                        .unwrap_or_else(|panic| std::panic::resume_unwind(panic))
                })
                .collect()
        })
    }

    fn slots(&self) -> std::sync::MutexGuard<'_, Vec<Vec<i64>>> {
        self.shared.slots.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Puts `mine` in this rank's slot and returns every slot, in rank
    /// order, once every rank has put its own.
    fn all(&self, mine: Vec<i64>) -> Vec<Vec<i64>> {
        self.slots()[self.rank] = mine;
        self.wait();
        let all = self.slots().clone();
        self.wait();
        all
    }

    fn wait(&self) {
        self.shared.barrier.wait(self.shared.ranks);
    }
}

/// A rank that panics (a failed assertion in a test) releases the others
/// instead of leaving them waiting: they panic too, naming the cause.
impl Drop for Threads {
    fn drop(&mut self) {
        if std::thread::panicking() {
            self.shared.barrier.kill();
        }
    }
}

/// A reusable barrier that a dying rank opens for good.
#[derive(Debug, Default)]
struct Gate {
    /// (ranks arrived, generation, a rank died)
    state: std::sync::Mutex<(usize, u64, bool)>,
    turn: std::sync::Condvar,
}

impl Gate {
    fn lock(&self) -> std::sync::MutexGuard<'_, (usize, u64, bool)> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn wait(&self, ranks: usize) {
        let mut g = self.lock();
        let generation = g.1;
        g.0 += 1;
        if g.0 == ranks {
            g.0 = 0;
            g.1 += 1;
            self.turn.notify_all();
            return;
        }
        while g.1 == generation && !g.2 {
            g = self.turn.wait(g).unwrap_or_else(|e| e.into_inner());
        }
        assert!(!g.2, "another rank stopped (it panicked)");
    }

    fn kill(&self) {
        self.lock().2 = true;
        self.turn.notify_all();
    }
}

impl Exchange for Threads {
    fn rank(&self) -> usize {
        self.rank
    }
    fn ranks(&self) -> usize {
        self.shared.ranks
    }
    fn swap(&self, send: &[Vec<f64>], recv: &mut [Vec<f64>]) {
        let n = self.shared.ranks;
        let lock = || self.shared.mail.lock().unwrap_or_else(|e| e.into_inner());
        {
            let mut mail = lock();
            for (to, m) in send.iter().enumerate() {
                mail[self.rank * n + to].clone_from(m);
            }
        }
        self.wait();
        {
            let mail = lock();
            for (from, r) in recv.iter_mut().enumerate() {
                let m = &mail[from * n + self.rank];
                assert_eq!(m.len(), r.len(), "message {from} → {}", self.rank);
                r.copy_from_slice(m);
            }
        }
        self.wait();
    }
    fn sum(&self, values: &mut [i64]) {
        let all = self.all(values.to_vec());
        for (k, v) in values.iter_mut().enumerate() {
            *v = all.iter().map(|a| a[k]).sum();
        }
    }
    fn all_gather(&self, mine: &[f64], counts: &[usize]) -> Vec<f64> {
        assert_eq!(mine.len(), counts[self.rank]);
        let bits = mine.iter().map(|x| x.to_bits() as i64).collect();
        self.all(bits)
            .into_iter()
            .flatten()
            .map(|b| f64::from_bits(b as u64))
            .collect()
    }
    fn agree(&self, value: bool) -> bool {
        self.all(vec![i64::from(value)])[0][0] != 0
    }
}

/// Exact sums reduced over the ranks in one message: each becomes the sum
/// of every rank's terms, rounded once, the same bits on every rank and
/// for any split of the terms.
pub fn reduce_sums(exchange: &dyn Exchange, sums: &[ExactSum]) -> Vec<f64> {
    if exchange.ranks() == 1 {
        return sums.iter().map(ExactSum::value).collect();
    }
    let width = LIMBS + 3;
    let mut flat = vec![0i64; width * sums.len()];
    for (s, out) in sums.iter().zip(flat.chunks_exact_mut(width)) {
        let (limbs, special) = s.parts();
        out[..LIMBS].copy_from_slice(&limbs);
        for b in 0..3 {
            out[LIMBS + b] = i64::from(special >> b & 1);
        }
    }
    exchange.sum(&mut flat);
    flat.chunks_exact(width)
        .map(|c| {
            let mut limbs = [0i64; LIMBS];
            limbs.copy_from_slice(&c[..LIMBS]);
            let special = (0..3).fold(0u8, |f, b| f | u8::from(c[LIMBS + b] > 0) << b);
            ExactSum::from_parts(limbs, special).value()
        })
        .collect()
}

/// `n` items in `ranks` contiguous blocks balanced by count (the last
/// `n mod ranks` one longer): the cuts of [`slabs`] in sorted order.
pub fn blocks(n: usize, ranks: usize) -> Vec<Range<usize>> {
    let ranks = ranks.max(1);
    (0..ranks)
        .map(|r| (r * n / ranks)..((r + 1) * n / ranks))
        .collect()
}

/// The items in `ranks` slabs balanced by count: sorted by `keys` (their
/// coordinates along the cut axis; ties by index) and cut into
/// [`blocks`] of that order. On a lattice cut along its slowest axis the
/// slabs are contiguous index blocks; along another axis each is one run
/// per row of the slower axes. O(N log N).
pub fn slabs(keys: &[f64], ranks: usize) -> Vec<Runs> {
    let ranks = ranks.max(1);
    let mut order: Vec<u32> = (0..keys.len() as u32).collect();
    order.sort_by(|&a, &b| {
        keys[a as usize]
            .total_cmp(&keys[b as usize])
            .then(a.cmp(&b))
    });
    let mut owner = vec![0u32; keys.len()];
    for (r, block) in blocks(keys.len(), ranks).into_iter().enumerate() {
        for &i in &order[block] {
            owner[i as usize] = r as u32;
        }
    }
    Runs::partition(&owner, ranks)
}

/// How a distributed run splits its particles into one block per rank.
/// Results do not depend on it (every sum runs in each target's fixed
/// order, every reduction is exact); the halos, and so the messages, do.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Decomposition {
    /// Slabs along the real set's longest axis ([`slabs`]): one cut
    /// direction, a halo of one section per cut whatever the rank count.
    #[default]
    Slabs,
    /// Recursive coordinate bisection ([`rcb`]): each block halved along
    /// its own longest axis, so that blocks stay compact and a halo
    /// shrinks with the block (the section of a block, not of the body).
    Rcb,
}

impl std::str::FromStr for Decomposition {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "slabs" => Ok(Self::Slabs),
            "rcb" => Ok(Self::Rcb),
            _ => Err(format!("`{s}`: give `slabs` or `rcb`")),
        }
    }
}

/// Both particle sets, `real` and `virt` (their positions), in `ranks`
/// blocks by recursive coordinate bisection: a group of `q` ranks cuts
/// its real particles along their longest axis (the first of equals)
/// into a lower part for `⌊q/2⌋` ranks and an upper part for the rest,
/// balanced by count (sorted by the coordinate, ties by index, as
/// [`slabs`]), its virtual particles along the same axis likewise, and
/// each part is cut again until one rank is left. Every rank's share of
/// each set is within one particle per level of its proportion.
/// O(N log N log P).
pub fn rcb<const D: usize>(
    real: &[[f64; D]],
    virt: &[[f64; D]],
    ranks: usize,
) -> (Vec<Runs>, Vec<Runs>) {
    let ranks = ranks.max(1);
    let mut owner_r = vec![0u32; real.len()];
    let mut owner_v = vec![0u32; virt.len()];
    let mut ir: Vec<u32> = (0..real.len() as u32).collect();
    let mut iv: Vec<u32> = (0..virt.len() as u32).collect();
    bisect(
        real,
        virt,
        &mut ir,
        &mut iv,
        0,
        ranks,
        &mut owner_r,
        &mut owner_v,
    );
    (
        Runs::partition(&owner_r, ranks),
        Runs::partition(&owner_v, ranks),
    )
}

/// One level of [`rcb`]: the items `ir` of `real` and `iv` of `virt` to
/// ranks `first..first + ranks`.
#[allow(clippy::too_many_arguments)]
fn bisect<const D: usize>(
    real: &[[f64; D]],
    virt: &[[f64; D]],
    ir: &mut [u32],
    iv: &mut [u32],
    first: usize,
    ranks: usize,
    owner_r: &mut [u32],
    owner_v: &mut [u32],
) {
    if ranks == 1 {
        ir.iter().for_each(|&i| owner_r[i as usize] = first as u32);
        iv.iter().for_each(|&i| owner_v[i as usize] = first as u32);
        return;
    }
    // the axis of the real part's extent (of the virtual part's when it
    // holds no real particle)
    let of = |points: &[[f64; D]], ids: &[u32]| -> Vec<[f64; D]> {
        ids.iter().map(|&i| points[i as usize]).collect()
    };
    let axis = if ir.is_empty() {
        longest_axis(&of(virt, iv))
    } else {
        longest_axis(&of(real, ir))
    };
    let lower = ranks / 2;
    let sort = |points: &[[f64; D]], ids: &mut [u32]| {
        ids.sort_by(|&a, &b| {
            points[a as usize][axis]
                .total_cmp(&points[b as usize][axis])
                .then(a.cmp(&b))
        });
    };
    sort(real, ir);
    sort(virt, iv);
    let (cr, cv) = (ir.len() * lower / ranks, iv.len() * lower / ranks);
    let (rl, rh) = ir.split_at_mut(cr);
    let (vl, vh) = iv.split_at_mut(cv);
    bisect(real, virt, rl, vl, first, lower, owner_r, owner_v);
    bisect(
        real,
        virt,
        rh,
        vh,
        first + lower,
        ranks - lower,
        owner_r,
        owner_v,
    );
}

/// The rank of every item of a partition into `blocks`.
pub fn owners(blocks: &[Runs], n: usize) -> Vec<u32> {
    let mut owner = vec![u32::MAX; n];
    for (r, b) in blocks.iter().enumerate() {
        b.iter().for_each(|i| owner[i] = r as u32);
    }
    owner
}

/// The axis of the largest extent of `points` (the first of equals): the
/// axis [`slabs`] cut along.
pub fn longest_axis<const D: usize>(points: &[[f64; D]]) -> usize {
    let mut lo = [f64::INFINITY; D];
    let mut hi = [f64::NEG_INFINITY; D];
    for p in points {
        for d in 0..D {
            lo[d] = lo[d].min(p[d]);
            hi[d] = hi[d].max(p[d]);
        }
    }
    (0..D).fold(0, |best, d| {
        if hi[d] - lo[d] > hi[best] - lo[best] {
            d
        } else {
            best
        }
    })
}

/// What one rank of a distributed run reads from the others, and sends
/// them, for both particle sets.
#[derive(Clone, Debug, PartialEq)]
pub struct DomainPlan {
    /// This rank.
    pub rank: usize,
    /// Every rank's block of real particles.
    pub real_blocks: Vec<Runs>,
    /// Every rank's block of virtual particles.
    pub virt_blocks: Vec<Runs>,
    /// The real particles of other ranks this rank reads, increasing, by
    /// owner: `real_recv[s]` from rank `s`.
    pub real_recv: Vec<Vec<u32>>,
    /// This rank's real particles each other rank reads: `real_send[s]`.
    pub real_send: Vec<Vec<u32>>,
    /// The same for the virtual particles.
    pub virt_recv: Vec<Vec<u32>>,
    /// The same for the virtual particles.
    pub virt_send: Vec<Vec<u32>>,
    /// The real particles whose hourglass fit this rank computes: its own
    /// and those its own pair with.
    pub fit: Runs,
}

/// The hourglass pairs of a real particle: `pairs(i, f)` calls `f` with
/// each neighbour of `i`.
pub type Pairs<'a> = dyn Fn(usize, &mut dyn FnMut(usize)) + 'a;

/// The reads of one target of an operator: its sources, an image source
/// standing for its parent and its anchors in the other set.
pub trait Reads {
    /// Calls `f` with every index of the source set that target `i` reads.
    fn reads(&self, i: usize, f: &mut dyn FnMut(usize));
    /// The number of targets.
    fn targets(&self) -> usize;
}

/// What each rank sends, from what every rank receives: `recv[k][s]` is
/// this rank's `k`-th receive list from rank `s`; returns, per `k`, this
/// rank's list for each rank `s` (what `s` receives from it; empty for
/// itself). A collective: every rank gives its lists to the others in two
/// all-gathers, once at setup.
pub fn send_lists<const K: usize>(
    exchange: &dyn Exchange,
    recv: [&Vec<Vec<u32>>; K],
) -> [Vec<Vec<u32>>; K] {
    let (rank, ranks) = (exchange.rank(), exchange.ranks());
    // this rank's lists: per rank s, each of the K lists as its length
    // and its indices
    let mut mine = Vec::new();
    for s in 0..ranks {
        for lists in recv {
            let list = lists.get(s).map_or(&[][..], Vec::as_slice);
            mine.push(list.len() as f64);
            mine.extend(list.iter().map(|&j| f64::from(j)));
        }
    }
    let counts = exchange.all_gather(&[mine.len() as f64], &vec![1; ranks]);
    let counts: Vec<usize> = counts.iter().map(|&c| c as usize).collect();
    let all = exchange.all_gather(&mine, &counts);
    let mut send: [Vec<Vec<u32>>; K] = std::array::from_fn(|_| vec![Vec::new(); ranks]);
    let mut at = 0;
    for (s, &n) in counts.iter().enumerate() {
        let theirs = &all[at..at + n];
        at += n;
        let mut k = 0;
        let mut take = || {
            let len = theirs[k] as usize;
            let list: Vec<u32> = theirs[k + 1..k + 1 + len]
                .iter()
                .map(|&x| x as u32)
                .collect();
            k += 1 + len;
            list
        };
        for r in 0..ranks {
            for out in send.iter_mut() {
                let list = take();
                if r == rank && s != rank {
                    out[s] = list;
                }
            }
        }
    }
    send
}

/// Real particles one rank reads from their owners outside the step's
/// halos, planned once: the corners of the lattice cells its piece of a
/// frame draws that other ranks own ([`crate::Solver::plan_fetch`],
/// [`crate::Solver::fetch`]).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Fetch {
    /// The particles this rank receives, increasing, by owner.
    pub recv: Vec<Vec<u32>>,
    /// This rank's particles each other rank receives.
    pub send: Vec<Vec<u32>>,
}

impl Fetch {
    /// The particles this rank receives.
    pub fn received(&self) -> usize {
        self.recv.iter().map(Vec::len).sum()
    }
}

impl DomainPlan {
    /// What `rank` receives in a run split into `real_blocks` and
    /// `virt_blocks` (one per rank, e.g. [`slabs`]): `r2v` gives the real
    /// particles each virtual target reads, `v2r` the virtual particles
    /// each real target reads, and `pairs(i, f)` calls `f` with the
    /// hourglass neighbours of real particle `i` (none without the
    /// control). The send lists are empty until [`DomainPlan::link`]. O(N)
    /// per rank.
    pub fn new(
        rank: usize,
        real_blocks: Vec<Runs>,
        virt_blocks: Vec<Runs>,
        r2v: &dyn Reads,
        v2r: &dyn Reads,
        pairs: Option<&Pairs<'_>>,
    ) -> Self {
        let ranks = real_blocks.len();
        let (nr, nv) = (v2r.targets(), r2v.targets());
        let own = real_blocks[rank].clone();
        let mut need = vec![false; nr];
        for i in virt_blocks[rank].iter() {
            r2v.reads(i, &mut |j| need[j] = true);
        }
        let mut fitted = own.mask(nr);
        if let Some(pairs) = pairs {
            // the fit of a particle and of each of its partners, and the
            // neighbours of every fitted particle
            for i in own.iter() {
                pairs(i, &mut |j| fitted[j] = true);
            }
            for i in (0..nr).filter(|&i| fitted[i]) {
                need[i] = true;
                pairs(i, &mut |j| need[j] = true);
            }
        }
        let by_owner = |need: &[bool], own: &Runs, blocks: &[Runs]| {
            let owner = owners(blocks, need.len());
            let mut out = vec![Vec::new(); ranks];
            for (j, _) in need
                .iter()
                .enumerate()
                .filter(|(j, n)| **n && !own.contains(*j))
            {
                out[owner[j] as usize].push(j as u32);
            }
            out
        };
        let real_recv = by_owner(&need, &own, &real_blocks);
        let mut need_virt = vec![false; nv];
        for i in own.iter() {
            v2r.reads(i, &mut |j| need_virt[j] = true);
        }
        let virt_recv = by_owner(&need_virt, &virt_blocks[rank], &virt_blocks);
        Self {
            rank,
            real_blocks,
            virt_blocks,
            real_recv,
            real_send: vec![Vec::new(); ranks],
            virt_recv,
            virt_send: vec![Vec::new(); ranks],
            fit: Runs::from_mask(&fitted),
        }
    }

    /// Fills the send lists from every rank's receive lists, which each
    /// rank gives the others (a collective: every rank calls it).
    pub fn link(&mut self, exchange: &dyn Exchange) {
        let [real, virt] = send_lists(exchange, [&self.real_recv, &self.virt_recv]);
        (self.real_send, self.virt_send) = (real, virt);
    }

    /// This rank's real particles.
    pub fn real(&self) -> &Runs {
        &self.real_blocks[self.rank]
    }
    /// This rank's virtual particles.
    pub fn virt(&self) -> &Runs {
        &self.virt_blocks[self.rank]
    }
    /// Halo particles received per step (real, virtual).
    pub fn halo_counts(&self) -> (usize, usize) {
        let n = |v: &[Vec<u32>]| v.iter().map(Vec::len).sum();
        (n(&self.real_recv), n(&self.virt_recv))
    }
    /// The ranks this rank exchanges with (either direction).
    pub fn neighbours(&self) -> usize {
        (0..self.real_blocks.len())
            .filter(|&s| {
                !(self.real_recv[s].is_empty()
                    && self.real_send[s].is_empty()
                    && self.virt_recv[s].is_empty()
                    && self.virt_send[s].is_empty())
            })
            .count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `n` targets, each reading the sources within `reach` of its index
    /// among `sources`.
    struct Band {
        n: usize,
        sources: usize,
        reach: usize,
    }
    impl Reads for Band {
        fn reads(&self, i: usize, f: &mut dyn FnMut(usize)) {
            for j in i.saturating_sub(self.reach)..(i + self.reach + 1).min(self.sources) {
                f(j);
            }
        }
        fn targets(&self) -> usize {
            self.n
        }
    }

    fn band(n: usize, sources: usize, reach: usize) -> Band {
        Band { n, sources, reach }
    }

    #[test]
    fn blocks_cover_every_index_once_balanced() {
        for n in [0, 1, 5, 50, 1001] {
            for ranks in 1..6 {
                let b = blocks(n, ranks);
                assert_eq!(b.len(), ranks);
                assert_eq!(b[0].start, 0);
                assert_eq!(b[ranks - 1].end, n);
                for w in b.windows(2) {
                    assert_eq!(w[0].end, w[1].start);
                }
                let (lo, hi) = (
                    b.iter().map(|r| r.len()).min().unwrap_or(0),
                    b.iter().map(|r| r.len()).max().unwrap_or(0),
                );
                assert!(hi - lo <= 1);
            }
        }
    }

    fn split(n: usize, ranks: usize) -> Vec<Runs> {
        blocks(n, ranks).into_iter().map(Runs::from).collect()
    }

    /// A `nx × ny` lattice, x fastest: its x and y coordinates.
    fn lattice(nx: usize, ny: usize) -> (Vec<f64>, Vec<f64>) {
        let idx = 0..nx * ny;
        (
            idx.clone().map(|i| (i % nx) as f64).collect(),
            idx.map(|i| (i / nx) as f64).collect(),
        )
    }

    #[test]
    fn slabs_are_balanced_cuts_along_the_key() {
        // along the slow axis: the contiguous blocks
        let (x, y) = lattice(4, 10);
        assert_eq!(slabs(&y, 3), split(40, 3));
        assert_eq!(
            longest_axis(&x.iter().zip(&y).map(|(a, b)| [*a, *b]).collect::<Vec<_>>()),
            1
        );
        // along the fast axis of a long lattice: one run per row
        let (x, y) = lattice(12, 3);
        assert_eq!(
            longest_axis(&x.iter().zip(&y).map(|(a, b)| [*a, *b]).collect::<Vec<_>>()),
            0
        );
        let s = slabs(&x, 4);
        for (r, b) in s.iter().enumerate() {
            assert_eq!(b.len(), 9, "rank {r}");
            assert_eq!(b.runs().len(), 3, "rank {r}: one run per row");
            for i in b.iter() {
                assert_eq!(x[i] as usize / 3, r, "particle {i} in rank {r}'s slab");
            }
        }
        // ties split by index, and the sizes stay balanced
        let s = slabs(&[0.0; 7], 3);
        assert_eq!(s, split(7, 3));
        let owner = owners(&s, 7);
        assert!(owner.iter().all(|&o| o < 3));
    }

    /// Recursive bisection gives each rank its share of each set (within
    /// one particle per level), every particle once, and compact blocks:
    /// on a square lattice 4 ranks get its quadrants, where slabs would
    /// give strips.
    #[test]
    fn bisection_gives_balanced_compact_blocks() {
        let grid = |n: usize, off: f64| -> Vec<[f64; 2]> {
            (0..n * n)
                .map(|i| [(i % n) as f64 + off, (i / n) as f64 + off])
                .collect()
        };
        let (real, virt) = (grid(40, 0.0), grid(41, -0.5));
        for ranks in [1, 2, 3, 4, 5, 7, 8, 16] {
            let (br, bv) = rcb(&real, &virt, ranks);
            for (blocks, n) in [(&br, real.len()), (&bv, virt.len())] {
                assert_eq!(blocks.len(), ranks);
                let owner = owners(blocks, n);
                assert!(
                    owner.iter().all(|&o| (o as usize) < ranks),
                    "{ranks}: every one"
                );
                let levels = (ranks as f64).log2().ceil() as usize;
                for b in blocks.iter() {
                    let share = n as f64 / ranks as f64;
                    assert!(
                        (b.len() as f64 - share).abs() <= levels as f64 + 1.0,
                        "{ranks} ranks: {} of {n}",
                        b.len()
                    );
                }
            }
        }
        let (br, _) = rcb(&real, &virt, 4);
        for b in &br {
            let (mut lo, mut hi) = ([f64::MAX; 2], [f64::MIN; 2]);
            for i in b.iter() {
                for d in 0..2 {
                    lo[d] = lo[d].min(real[i][d]);
                    hi[d] = hi[d].max(real[i][d]);
                }
            }
            assert_eq!((hi[0] - lo[0], hi[1] - lo[1]), (19.0, 19.0), "a quadrant");
        }
    }

    #[test]
    fn halos_are_what_the_rows_read_and_sends_mirror_receives() {
        let (r2v, v2r) = (band(40, 41, 2), band(41, 40, 2));
        let ranks = 3;
        let plans = Threads::run(ranks, |h| {
            let (rb, vb) = (split(41, ranks), split(40, ranks));
            let mut p = DomainPlan::new(h.rank(), rb, vb, &r2v, &v2r, None);
            p.link(&h);
            p
        });
        for p in &plans {
            for s in 0..ranks {
                assert_eq!(p.real_send[s], plans[s].real_recv[p.rank]);
                assert_eq!(p.virt_send[s], plans[s].virt_recv[p.rank]);
            }
            // a band of reach 2: what the rank's virtual block reads beyond
            // its real block, and the converse
            let (v, r) = (p.virt().span(), p.real().span());
            let real: Vec<u32> = (v.start.saturating_sub(2)..(v.end + 2).min(41))
                .filter(|j| !r.contains(j))
                .map(|j| j as u32)
                .collect();
            let virt: Vec<u32> = (r.start.saturating_sub(2)..(r.end + 2).min(40))
                .filter(|j| !v.contains(j))
                .map(|j| j as u32)
                .collect();
            assert_eq!(p.real_recv.concat(), real, "rank {}", p.rank);
            assert_eq!(p.virt_recv.concat(), virt, "rank {}", p.rank);
        }
        let one = DomainPlan::new(0, split(41, 1), split(40, 1), &r2v, &v2r, None);
        assert_eq!(one.halo_counts(), (0, 0));
    }

    #[test]
    fn the_hourglass_halo_is_two_pairs_deep() {
        let (r2v, v2r) = (band(30, 30, 0), band(30, 30, 0));
        let pairs = |i: usize, f: &mut dyn FnMut(usize)| {
            if i > 0 {
                f(i - 1);
            }
            if i + 1 < 30 {
                f(i + 1);
            }
        };
        let p = DomainPlan::new(1, split(30, 3), split(30, 3), &r2v, &v2r, Some(&pairs));
        assert_eq!(p.real(), &Runs::from(10..20));
        assert_eq!(p.fit, Runs::from(9..21));
        assert_eq!(p.real_recv[0], vec![8, 9]);
        assert_eq!(p.real_recv[2], vec![20, 21]);
    }

    #[test]
    fn a_rank_that_panics_releases_the_others() {
        let r = std::thread::scope(|scope| {
            let runs: Vec<_> = Threads::new(3)
                .into_iter()
                .map(|h| {
                    scope.spawn(move || {
                        assert!(h.rank() != 1, "rank 1 fails");
                        h.agree(true)
                    })
                })
                .collect();
            runs.into_iter()
                .map(|r| r.join().is_ok())
                .collect::<Vec<_>>()
        });
        assert_eq!(r, vec![false, false, false]);
    }

    #[test]
    fn reduced_sums_are_exact() {
        let mut a = ExactSum::new();
        a.add(1e16);
        a.add(1.0);
        let mut b = ExactSum::new();
        b.add(-1e16);
        assert_eq!(reduce_sums(&Serial, &[a.clone()]), vec![1e16 + 1.0]);
        a.merge(&b);
        assert_eq!(reduce_sums(&Serial, &[a]), vec![1.0]);
    }
}
