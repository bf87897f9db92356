//! The per-node stages over MPI ranks (cargo feature `mpi`), or over rayon's threads.
//!
//! `mpirun -n K netlyap certify …` runs K copies of the same deterministic pipeline. Every
//! rank builds the same queries and the same learners; at the per-node stages (the
//! R-updates with their retraining, and the interval proofs) [`map_balanced`] gives each
//! rank a share of the items by their measured cost (the first time, item i to rank
//! i mod K; see [`assign`]), each rank works on its items with its rayon threads, and the
//! results are gathered on every rank in item order (`MPI_Allgatherv` of the encoding
//! below), with each item's time, from which every rank records the same costs. The
//! central stages that the issue names, the Z-update and the exact LMI, run on rank 0 only
//! and are broadcast ([`root`]); the cheap stages between them (sampling, obligations,
//! rounding, measuring) run on every rank alike. Rank 0 alone prints progress and the
//! summary, self-checks and writes the certificate.
//!
//! **Why the certificate does not change.** Every item's result is a deterministic function
//! of its inputs (single-threaded per item, seeded by node and iteration; that is what makes
//! the certificate independent of the thread count), and [`Wire`] moves results between
//! processes bit for bit (f64 by its bits, rationals by their decimal digits). So each rank
//! sees, after a [`map`], exactly the vector a one-process run computes, and the rest of the
//! run is the same run. CI compares the bytes of a two-rank certificate with the
//! one-process one.
//!
//! Without the feature, or without `mpirun` (one process), [`map`] is a rayon map and
//! [`root`] a call: nothing changes. A call from inside a rayon worker (a nested map) is
//! always local: collectives are issued only by the main thread, in the same order on
//! every rank, because every rank runs the same program.

use std::sync::atomic::AtomicBool;

use nalgebra::DMatrix;
use num_rational::BigRational;
use rayon::prelude::*;

use crate::methods::learn::{NeuralStorage, RStep};
use crate::sound::interval::Interval;
use crate::sound::prover::{Entry, Method, Tree, Verdict};

/// A value that crosses between ranks: an exact, self-delimiting byte encoding.
pub trait Wire: Sized {
    /// Append the encoding.
    fn put(&self, out: &mut Vec<u8>);
    /// Read one value from the front of `inp` (advancing it).
    fn get(inp: &mut &[u8]) -> Result<Self, String>;
}

fn take<'a>(inp: &mut &'a [u8], n: usize) -> Result<&'a [u8], String> {
    if inp.len() < n {
        return Err(format!(
            "dist: truncated message ({} bytes left, {n} needed)",
            inp.len()
        ));
    }
    let (a, b) = inp.split_at(n);
    *inp = b;
    Ok(a)
}

impl Wire for u64 {
    fn put(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.to_le_bytes());
    }
    fn get(inp: &mut &[u8]) -> Result<Self, String> {
        let b = take(inp, 8)?;
        Ok(u64::from_le_bytes(b.try_into().expect("8 bytes")))
    }
}

impl Wire for usize {
    fn put(&self, out: &mut Vec<u8>) {
        (*self as u64).put(out);
    }
    fn get(inp: &mut &[u8]) -> Result<Self, String> {
        usize::try_from(u64::get(inp)?).map_err(|e| format!("dist: {e}"))
    }
}

impl Wire for u32 {
    fn put(&self, out: &mut Vec<u8>) {
        u64::from(*self).put(out);
    }
    fn get(inp: &mut &[u8]) -> Result<Self, String> {
        u32::try_from(u64::get(inp)?).map_err(|e| format!("dist: {e}"))
    }
}

impl Wire for f64 {
    fn put(&self, out: &mut Vec<u8>) {
        self.to_bits().put(out);
    }
    fn get(inp: &mut &[u8]) -> Result<Self, String> {
        Ok(f64::from_bits(u64::get(inp)?))
    }
}

impl Wire for bool {
    fn put(&self, out: &mut Vec<u8>) {
        out.push(u8::from(*self));
    }
    fn get(inp: &mut &[u8]) -> Result<Self, String> {
        match take(inp, 1)?[0] {
            0 => Ok(false),
            1 => Ok(true),
            b => Err(format!("dist: bad bool byte {b}")),
        }
    }
}

impl Wire for String {
    fn put(&self, out: &mut Vec<u8>) {
        self.len().put(out);
        out.extend_from_slice(self.as_bytes());
    }
    fn get(inp: &mut &[u8]) -> Result<Self, String> {
        let n = usize::get(inp)?;
        String::from_utf8(take(inp, n)?.to_vec()).map_err(|e| format!("dist: {e}"))
    }
}

impl<T: Wire> Wire for Vec<T> {
    fn put(&self, out: &mut Vec<u8>) {
        self.len().put(out);
        for x in self {
            x.put(out);
        }
    }
    fn get(inp: &mut &[u8]) -> Result<Self, String> {
        let n = usize::get(inp)?;
        // Each element takes at least one byte: a length beyond the message is corrupt.
        if n > inp.len() {
            return Err(format!("dist: length {n} beyond the message"));
        }
        (0..n).map(|_| T::get(inp)).collect()
    }
}

impl<T: Wire> Wire for Option<T> {
    fn put(&self, out: &mut Vec<u8>) {
        self.is_some().put(out);
        if let Some(x) = self {
            x.put(out);
        }
    }
    fn get(inp: &mut &[u8]) -> Result<Self, String> {
        Ok(if bool::get(inp)? {
            Some(T::get(inp)?)
        } else {
            None
        })
    }
}

impl<T: Wire, E: Wire> Wire for Result<T, E> {
    fn put(&self, out: &mut Vec<u8>) {
        self.is_ok().put(out);
        match self {
            Ok(x) => x.put(out),
            Err(e) => e.put(out),
        }
    }
    fn get(inp: &mut &[u8]) -> Result<Self, String> {
        Ok(if bool::get(inp)? {
            Ok(T::get(inp)?)
        } else {
            Err(E::get(inp)?)
        })
    }
}

impl Wire for () {
    fn put(&self, _: &mut Vec<u8>) {}
    fn get(_: &mut &[u8]) -> Result<Self, String> {
        Ok(())
    }
}

impl<A: Wire, B: Wire> Wire for (A, B) {
    fn put(&self, out: &mut Vec<u8>) {
        self.0.put(out);
        self.1.put(out);
    }
    fn get(inp: &mut &[u8]) -> Result<Self, String> {
        Ok((A::get(inp)?, B::get(inp)?))
    }
}

impl<A: Wire, B: Wire, C: Wire> Wire for (A, B, C) {
    fn put(&self, out: &mut Vec<u8>) {
        self.0.put(out);
        self.1.put(out);
        self.2.put(out);
    }
    fn get(inp: &mut &[u8]) -> Result<Self, String> {
        Ok((A::get(inp)?, B::get(inp)?, C::get(inp)?))
    }
}

impl<T: Wire + Copy + Default> Wire for [T; 2] {
    fn put(&self, out: &mut Vec<u8>) {
        self[0].put(out);
        self[1].put(out);
    }
    fn get(inp: &mut &[u8]) -> Result<Self, String> {
        Ok([T::get(inp)?, T::get(inp)?])
    }
}

impl Wire for DMatrix<f64> {
    fn put(&self, out: &mut Vec<u8>) {
        self.nrows().put(out);
        self.ncols().put(out);
        for x in self.iter() {
            x.put(out);
        }
    }
    fn get(inp: &mut &[u8]) -> Result<Self, String> {
        let (r, c) = (usize::get(inp)?, usize::get(inp)?);
        let len = r
            .checked_mul(c)
            .filter(|&l| l <= inp.len() / 8)
            .ok_or_else(|| format!("dist: matrix {r} × {c} beyond the message"))?;
        let v = (0..len)
            .map(|_| f64::get(inp))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(DMatrix::from_column_slice(r, c, &v))
    }
}

impl Wire for BigRational {
    fn put(&self, out: &mut Vec<u8>) {
        self.to_string().put(out);
    }
    fn get(inp: &mut &[u8]) -> Result<Self, String> {
        let s = String::get(inp)?;
        s.parse()
            .map_err(|e| format!("dist: rational {s:?}: {e:?}"))
    }
}

impl Wire for Interval {
    fn put(&self, out: &mut Vec<u8>) {
        self.lo().put(out);
        self.hi().put(out);
    }
    fn get(inp: &mut &[u8]) -> Result<Self, String> {
        let (lo, hi) = (f64::get(inp)?, f64::get(inp)?);
        Interval::try_new(lo, hi).ok_or_else(|| format!("dist: bad interval [{lo}, {hi}]"))
    }
}

const METHODS: [Method; 7] = [
    Method::Natural,
    Method::Centered,
    Method::Taylor2,
    Method::HullTaylor2,
    Method::Outside,
    Method::TaylorBasis,
    Method::HullTaylorBasis,
];

/// A leaf method's byte: its index in [`METHODS`]. The match is exhaustive, so a new
/// method does not compile until it has a code (and a place in [`METHODS`], which the
/// round-trip test checks).
fn method_code(m: Method) -> u8 {
    match m {
        Method::Natural => 0,
        Method::Centered => 1,
        Method::Taylor2 => 2,
        Method::HullTaylor2 => 3,
        Method::Outside => 4,
        Method::TaylorBasis => 5,
        Method::HullTaylorBasis => 6,
    }
}

impl Wire for Tree {
    fn put(&self, out: &mut Vec<u8>) {
        self.entries.len().put(out);
        for e in &self.entries {
            match e {
                Entry::Split { var, at } => {
                    out.push(255);
                    var.put(out);
                    at.put(out);
                }
                Entry::Leaf(m) => out.push(method_code(*m)),
            }
        }
    }
    fn get(inp: &mut &[u8]) -> Result<Self, String> {
        let n = usize::get(inp)?;
        if n > inp.len() {
            return Err(format!("dist: tree of {n} entries beyond the message"));
        }
        let mut entries = Vec::with_capacity(n);
        for _ in 0..n {
            entries.push(match take(inp, 1)?[0] {
                255 => Entry::Split {
                    var: usize::get(inp)?,
                    at: BigRational::get(inp)?,
                },
                k => Entry::Leaf(
                    *METHODS
                        .get(k as usize)
                        .ok_or_else(|| format!("dist: bad leaf method {k}"))?,
                ),
            });
        }
        Ok(Tree { entries })
    }
}

impl Wire for Verdict {
    fn put(&self, out: &mut Vec<u8>) {
        match self {
            Verdict::Certified(t) => {
                out.push(0);
                t.put(out);
            }
            Verdict::Refuted { point, value } => {
                out.push(1);
                point.put(out);
                value.put(out);
            }
            Verdict::Inconclusive { unproved, reason } => {
                out.push(2);
                unproved.put(out);
                reason.put(out);
            }
        }
    }
    fn get(inp: &mut &[u8]) -> Result<Self, String> {
        Ok(match take(inp, 1)?[0] {
            0 => Verdict::Certified(Tree::get(inp)?),
            1 => Verdict::Refuted {
                point: Vec::get(inp)?,
                value: Interval::get(inp)?,
            },
            2 => Verdict::Inconclusive {
                unproved: Vec::get(inp)?,
                reason: String::get(inp)?,
            },
            k => return Err(format!("dist: bad verdict tag {k}")),
        })
    }
}

impl Wire for NeuralStorage {
    fn put(&self, out: &mut Vec<u8>) {
        self.w1.put(out);
        self.w2.put(out);
        self.p.put(out);
    }
    fn get(inp: &mut &[u8]) -> Result<Self, String> {
        Ok(NeuralStorage {
            w1: <DMatrix<f64> as Wire>::get(inp)?,
            w2: <DMatrix<f64> as Wire>::get(inp)?,
            p: <DMatrix<f64> as Wire>::get(inp)?,
        })
    }
}

impl Wire for RStep {
    fn put(&self, out: &mut Vec<u8>) {
        self.q.put(out);
        self.r.put(out);
        self.dist.put(out);
        self.train_loss.put(out);
        self.futile.put(out);
    }
    fn get(inp: &mut &[u8]) -> Result<Self, String> {
        Ok(RStep {
            q: Vec::get(inp)?,
            r: <DMatrix<f64> as Wire>::get(inp)?,
            dist: f64::get(inp)?,
            train_loss: Option::get(inp)?,
            futile: bool::get(inp)?,
        })
    }
}

/// Encode one value.
pub fn encode<T: Wire>(x: &T) -> Vec<u8> {
    let mut out = Vec::new();
    x.put(&mut out);
    out
}

/// Decode one value that fills `bytes` exactly.
pub fn decode<T: Wire>(bytes: &[u8]) -> Result<T, String> {
    let mut inp = bytes;
    let x = T::get(&mut inp)?;
    if !inp.is_empty() {
        return Err(format!("dist: {} bytes after the value", inp.len()));
    }
    Ok(x)
}

/// This process's rank and the number of ranks ((0, 1) without MPI).
pub fn rank_size() -> (usize, usize) {
    imp::rank_size()
}

/// True on rank 0 (always without MPI): the rank that prints and writes.
pub fn is_root() -> bool {
    rank_size().0 == 0
}

/// `f` on every item, in item order: over the ranks (item i on rank i mod K) and, within a
/// rank, over rayon's threads. `f` must be a deterministic function of (i, item): then the
/// result does not depend on K or on the thread count.
pub fn map<T, R, F>(items: &[T], f: F) -> Vec<R>
where
    T: Sync,
    R: Send + Wire,
    F: Fn(usize, &T) -> R + Sync + Send,
{
    map_with(items, None::<fn(usize, &T) -> String>, None, |i, x| {
        (f(i, x), Timing::Unmeasured)
    })
}

/// Like [`map`], but the items are spread over the ranks by their cost: an item's cost is the
/// time the last balanced map took on an item of the same `key` (items of unknown key cost
/// the mean of the known ones, or 1 if none is known), and [`assign`] gives the costliest
/// first to the least loaded rank. `f` returns its result and whether its time is
/// representative of the key (false, for example, for an item that was skipped); only
/// representative times are recorded.
///
/// The assignment does not change any result: items are gathered back in item order. It must
/// be the same on every rank, so the times are gathered with the results and every rank
/// records the same times in the same order. Without MPI this is a rayon map
/// (whose work stealing already balances the threads), and nothing is recorded.
pub fn map_balanced<T, R, K, F>(items: &[T], key: K, f: F) -> Vec<R>
where
    T: Sync,
    R: Send + Wire,
    K: Fn(usize, &T) -> String,
    F: Fn(usize, &T) -> (R, bool) + Sync + Send,
{
    map_with(items, Some(key), None, |i, x| {
        let (r, representative) = f(i, x);
        let timing = if representative {
            Timing::Measured
        } else {
            Timing::Unmeasured
        };
        (r, timing)
    })
}

/// The measured cost in seconds of an item, by key (see [`map_balanced`]), the same on every
/// rank: it is written only from gathered timings, on the main thread, in item order.
struct Costs(std::sync::Mutex<std::collections::BTreeMap<String, f64>>);

static COSTS: Costs = Costs(std::sync::Mutex::new(std::collections::BTreeMap::new()));

impl Costs {
    /// The estimated costs of `keys`: the recorded ones, the mean of those for the others
    /// (1 if none is recorded).
    fn estimate(&self, keys: &[String]) -> Vec<f64> {
        let table = self.0.lock().unwrap_or_else(|e| e.into_inner());
        let known: Vec<Option<f64>> = keys.iter().map(|k| table.get(k).copied()).collect();
        let (sum, n) = known
            .iter()
            .flatten()
            .fold((0.0, 0usize), |(s, n), &c| (s + c, n + 1));
        let fill = if n == 0 { 1.0 } else { sum / n as f64 };
        known.into_iter().map(|c| c.unwrap_or(fill)).collect()
    }

    fn record(&self, key: &str, seconds: f64) {
        let mut table = self.0.lock().unwrap_or_else(|e| e.into_inner());
        table.insert(key.to_string(), seconds);
    }
}

/// The rank of each item when items of these costs are spread over `size` ranks: round
/// robin (item i on rank i mod `size`) unless the longest-processing-time rule lowers the
/// largest load by more than 5 %. That rule takes the costs in decreasing order (ties by
/// index), each to the rank with the least load so far (ties by the lowest rank); its
/// largest load is at most the mean load plus the largest cost (Graham's bound). Round robin
/// is kept where it is about as good because it keeps each item on the same rank from one
/// map to the next while the measured costs jitter (on mg3, without this rule, the R-updates
/// took about 5 % longer in four of five alternated pairs; that the three near-equal nodes
/// moving between the ranks is the cause is a reading, not measured). A deterministic
/// function of the costs' bits; with equal costs it is round robin.
pub fn assign(costs: &[f64], size: usize) -> Vec<usize> {
    assert!(size > 0, "assign: no ranks");
    let max_load = |owner: &[usize]| {
        let mut load = vec![0.0f64; size];
        for (i, &r) in owner.iter().enumerate() {
            load[r] += costs[i].max(0.0);
        }
        load.into_iter().fold(0.0, f64::max)
    };
    let round_robin: Vec<usize> = (0..costs.len()).map(|i| i % size).collect();
    let longest_first = longest_first(costs, size);
    if max_load(&longest_first) < 0.95 * max_load(&round_robin) {
        longest_first
    } else {
        round_robin
    }
}

/// The longest-processing-time rule of [`assign`].
fn longest_first(costs: &[f64], size: usize) -> Vec<usize> {
    let mut order: Vec<usize> = (0..costs.len()).collect();
    order.sort_by(|&a, &b| costs[b].total_cmp(&costs[a]).then(a.cmp(&b)));
    let mut load = vec![0.0f64; size];
    let mut owner = vec![0usize; costs.len()];
    for i in order {
        let r = (0..size)
            .min_by(|&a, &b| load[a].total_cmp(&load[b]).then(a.cmp(&b)))
            .expect("size > 0");
        owner[i] = r;
        load[r] += costs[i].max(0.0);
    }
    owner
}

/// What an item of a [`map_stoppable`] says about its own cost.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Timing {
    /// Its time is its cost: recorded for its key.
    Measured,
    /// Its time says nothing (skipped, or cancelled because another item stopped the map).
    Unmeasured,
    /// It hit a search limit itself (and set the stop flag): its time is the limit's, not
    /// recorded, and its key is tried first by the next stoppable map (see
    /// [`map_stoppable`]), until an item of that key is measured again.
    HitLimit,
}

impl Wire for Timing {
    fn put(&self, out: &mut Vec<u8>) {
        let b: u8 = match self {
            Timing::Measured => 0,
            Timing::Unmeasured => 1,
            Timing::HitLimit => 2,
        };
        out.push(b);
    }
    fn get(inp: &mut &[u8]) -> Result<Self, String> {
        match take(inp, 1)?[0] {
            0 => Ok(Timing::Measured),
            1 => Ok(Timing::Unmeasured),
            2 => Ok(Timing::HitLimit),
            b => Err(format!("dist: bad timing byte {b}")),
        }
    }
}

/// The keys whose last item in a stoppable map hit a search limit ([`Timing::HitLimit`]),
/// with the seconds it took to get there; written only on the main thread from gathered
/// results (the same on every rank).
static SUSPECTS: std::sync::Mutex<std::collections::BTreeMap<String, f64>> =
    std::sync::Mutex::new(std::collections::BTreeMap::new());

/// Like [`map_balanced`], for a map that may stop early: `f` reads `stop` (to skip an item,
/// or, through the prover's `cancel`, to end one early) and sets it (when an item hits a
/// search limit). Under MPI the flag is shared by all ranks: once one rank sets it, the
/// others see it set within about a millisecond (a one-byte message to each other rank,
/// received by the main thread while the items run). Which items are skipped then depends
/// on timing and on the number of ranks and threads, so a caller may rely on the results
/// only when the flag was never set (as with rayon's threads alone).
///
/// Order: items whose key hit a search limit in an earlier stoppable map go first, the one
/// that got there fastest first (a region search's next target usually fails on a piece
/// that failed before, and the sooner a failing round meets its limit, the less the rest
/// does in vain), then under MPI each rank's items costliest first; ties by index. The
/// order changes only the time: the results of a map whose flag stayed clear are every
/// item's own, whatever the order, and of a stopped one the caller uses only that it
/// stopped.
pub fn map_stoppable<T, R, K, F>(items: &[T], key: K, stop: &AtomicBool, f: F) -> Vec<R>
where
    T: Sync,
    R: Send + Wire,
    K: Fn(usize, &T) -> String,
    F: Fn(usize, &T) -> (R, Timing) + Sync + Send,
{
    map_with(items, Some(key), Some(stop), f)
}

fn map_with<T, R, K, F>(items: &[T], key: Option<K>, stop: Option<&AtomicBool>, f: F) -> Vec<R>
where
    T: Sync,
    R: Send + Wire,
    K: Fn(usize, &T) -> String,
    F: Fn(usize, &T) -> (R, Timing) + Sync + Send,
{
    let keys: Option<Vec<String>> =
        key.map(|k| items.iter().enumerate().map(|(i, x)| k(i, x)).collect());
    // Suspects first, fastest to their limit first, in a stoppable map only (a plain map
    // runs everything anyway): the rank of each item in that order, +∞ for the others.
    let suspect: Vec<f64> = match (&keys, stop) {
        (Some(ks), Some(_)) => {
            let set = SUSPECTS.lock().unwrap_or_else(|e| e.into_inner());
            ks.iter()
                .map(|k| set.get(k).copied().unwrap_or(f64::INFINITY))
                .collect()
        }
        _ => vec![f64::INFINITY; items.len()],
    };
    let debug = std::env::var_os("NETLYAP_TIMING").is_some();
    let t_map = std::time::Instant::now();
    let (done, lists) = match imp::active() {
        Some((rank, size)) if size > 1 => {
            let costs = match &keys {
                Some(ks) => COSTS.estimate(ks),
                None => vec![1.0; items.len()],
            };
            let owner = assign(&costs, size);
            // Each rank's items, costliest first (ties by index): an item that hits a search
            // limit is usually a costly one, and the sooner it does, the less the others
            // do in vain. Every rank computes every rank's list, to put the results back.
            let mut lists: Vec<Vec<usize>> = vec![Vec::new(); size];
            for i in 0..items.len() {
                lists[owner[i]].push(i);
            }
            if stop.is_some() {
                for l in &mut lists {
                    l.sort_by(|&a, &b| {
                        suspect[a]
                            .total_cmp(&suspect[b])
                            .then(costs[b].total_cmp(&costs[a]))
                            .then(a.cmp(&b))
                    });
                }
            }
            let mine = &lists[rank];
            let work = || {
                let local: Vec<(R, Timing, f64)> = mine
                    .par_iter()
                    .map(|&i| {
                        let t0 = std::time::Instant::now();
                        let (r, timing) = f(i, &items[i]);
                        (r, timing, t0.elapsed().as_secs_f64())
                    })
                    .collect();
                encode(&local)
            };
            let parts = match stop {
                Some(stop) => imp::gather_stoppable(stop, work),
                None => imp::all_gather(&work()),
            };
            let mut done = Vec::with_capacity(items.len());
            for (r, bytes) in parts.iter().enumerate() {
                let got = decode::<Vec<(R, Timing, f64)>>(bytes)
                    .unwrap_or_else(|e| panic!("dist: rank {r}'s results: {e}"));
                assert_eq!(
                    got.len(),
                    lists[r].len(),
                    "dist: rank {r} sent {} results for {} items",
                    got.len(),
                    lists[r].len()
                );
                done.extend(
                    lists[r]
                        .iter()
                        .zip(got)
                        .map(|(&i, (x, t, sec))| (i, x, t, sec)),
                );
            }
            // Costs are recorded only here: they spread items over ranks (rayon's work
            // stealing needs none).
            if let Some(ks) = &keys {
                for &(i, _, t, sec) in &done {
                    if t == Timing::Measured {
                        COSTS.record(&ks[i], sec);
                    }
                }
            }
            (done, lists)
        }
        _ => {
            // One process: index order, suspects first (rayon's work stealing balances the
            // threads; with one thread this is the order the items run in).
            let mut order: Vec<usize> = (0..items.len()).collect();
            order.sort_by(|&a, &b| suspect[a].total_cmp(&suspect[b]).then(a.cmp(&b)));
            let done: Vec<(usize, R, Timing, f64)> = order
                .par_iter()
                .map(|&i| {
                    let t0 = std::time::Instant::now();
                    let (r, timing) = f(i, &items[i]);
                    (i, r, timing, t0.elapsed().as_secs_f64())
                })
                .collect();
            (done, vec![order])
        }
    };
    // Back in item order.
    let mut out: Vec<Option<R>> = (0..items.len()).map(|_| None).collect();
    let mut timings = vec![Timing::Unmeasured; items.len()];
    let mut seconds = vec![0.0; items.len()];
    for (i, r, t, sec) in done {
        out[i] = Some(r);
        timings[i] = t;
        seconds[i] = sec;
    }
    let out: Vec<R> = out
        .into_iter()
        .map(|x| x.expect("every item is on one list"))
        .collect();
    if let (Some(ks), Some(_)) = (&keys, stop) {
        let mut set = SUSPECTS.lock().unwrap_or_else(|e| e.into_inner());
        for ((k, t), sec) in ks.iter().zip(&timings).zip(&seconds) {
            match t {
                Timing::HitLimit => {
                    set.insert(k.clone(), *sec);
                }
                Timing::Measured => {
                    set.remove(k);
                }
                Timing::Unmeasured => {}
            }
        }
    }
    if debug && is_root() {
        // Per rank: items, their summed time (measured or not), and the map's wall time.
        let busy: Vec<String> = lists
            .iter()
            .map(|l| {
                let s: f64 = l.iter().map(|&i| seconds[i]).sum();
                format!("{} items {s:.3} s", l.len())
            })
            .collect();
        let stopped = stop.is_some_and(|s| s.load(std::sync::atomic::Ordering::Relaxed));
        eprintln!(
            "dist: {} items in {:.3} s{}; per rank: {}",
            items.len(),
            t_map.elapsed().as_secs_f64(),
            if stopped { ", stopped" } else { "" },
            busy.join(", ")
        );
    }
    out
}

/// `f` on rank 0, its result broadcast to every rank (a plain call without MPI).
pub fn root<R: Wire>(f: impl FnOnce() -> R) -> R {
    match imp::active() {
        Some((rank, size)) if size > 1 => {
            let mine = (rank == 0).then(|| encode(&f()));
            let bytes = imp::broadcast(mine);
            decode(&bytes).unwrap_or_else(|e| panic!("dist: rank 0's result: {e}"))
        }
        _ => f(),
    }
}

/// Keeps MPI initialised while alive (finalises on drop); from [`init`] in `main`.
pub struct Session {
    _private: (),
}

impl Drop for Session {
    fn drop(&mut self) {
        imp::finalize();
    }
}

/// Initialise MPI if this process was started by `mpirun` (Open MPI's or a PMI launcher's
/// environment) and the `mpi` feature is built; call once, on the main thread, and keep
/// the session until the end of `main`. Errors: started by `mpirun` with more than one
/// rank but built without the feature (every rank would do the whole job and write the same
/// file).
pub fn init() -> Result<Session, String> {
    imp::init()?;
    Ok(Session { _private: () })
}

/// The number of ranks the launcher's environment announces (1 if none).
fn launcher_size() -> usize {
    ["OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMIX_SIZE"]
        .iter()
        .find_map(|k| std::env::var(k).ok()?.parse().ok())
        .unwrap_or(1)
}

#[cfg(feature = "mpi")]
mod imp {
    use std::cell::RefCell;
    use std::sync::atomic::{AtomicBool, Ordering};

    use mpi::datatype::PartitionMut;
    use mpi::environment::Universe;
    use mpi::traits::*;

    thread_local! {
        /// The universe, on the main thread only (collectives are issued from there).
        static UNIVERSE: RefCell<Option<Universe>> = const { RefCell::new(None) };
    }

    static RANK_SIZE: std::sync::OnceLock<(usize, usize)> = std::sync::OnceLock::new();

    pub fn init() -> Result<(), String> {
        if super::launcher_size() <= 1 && std::env::var_os("OMPI_COMM_WORLD_RANK").is_none() {
            return Ok(());
        }
        let u = mpi::initialize().ok_or("MPI was already initialised")?;
        let w = u.world();
        let rs = (w.rank() as usize, w.size() as usize);
        let _ = RANK_SIZE.set(rs);
        UNIVERSE.with(|c| *c.borrow_mut() = Some(u));
        Ok(())
    }

    pub fn finalize() {
        UNIVERSE.with(|c| drop(c.borrow_mut().take()));
    }

    pub fn rank_size() -> (usize, usize) {
        RANK_SIZE.get().copied().unwrap_or((0, 1))
    }

    /// (rank, size) if MPI is active and this is the main thread.
    pub fn active() -> Option<(usize, usize)> {
        UNIVERSE
            .try_with(|c| c.borrow().is_some())
            .unwrap_or(false)
            .then(rank_size)
    }

    fn with_world<R>(f: impl FnOnce(&mpi::topology::SimpleCommunicator) -> R) -> R {
        UNIVERSE.with(|c| {
            let b = c.borrow();
            let u = b.as_ref().expect("MPI active on this thread");
            f(&u.world())
        })
    }

    fn count(n: usize) -> i32 {
        i32::try_from(n).expect("dist: a message beyond 2 GiB")
    }

    /// Every rank's bytes, on every rank (MPI_Allgather of the lengths, then Allgatherv).
    pub fn all_gather(mine: &[u8]) -> Vec<Vec<u8>> {
        with_world(|w| {
            let size = w.size() as usize;
            let mut counts = vec![0i32; size];
            w.all_gather_into(&count(mine.len()), &mut counts[..]);
            let displs: Vec<i32> = counts
                .iter()
                .scan(0i32, |acc, &c| {
                    let d = *acc;
                    *acc += c;
                    Some(d)
                })
                .collect();
            let total: usize = counts.iter().map(|&c| c as usize).sum();
            let mut buf = vec![0u8; total];
            {
                let mut part = PartitionMut::new(&mut buf[..], &counts[..], &displs[..]);
                w.all_gather_varcount_into(mine, &mut part);
            }
            counts
                .iter()
                .zip(&displs)
                .map(|(&c, &d)| buf[d as usize..(d + c) as usize].to_vec())
                .collect()
        })
    }

    /// The tag of the one-byte "stop" messages of [`gather_stoppable`].
    const STOP_TAG: i32 = 0x6e6c;
    static STOP_BYTE: u8 = 1;

    /// `work` (on a thread of its own), then every rank's bytes on every rank, as
    /// [`all_gather`]; meanwhile the main thread shares `stop` with the other ranks: once it
    /// is set here it sends one byte to each other rank, and a byte received sets it here.
    /// Each rank sends at most once per call and tells, in the gathered bytes, whether it
    /// did; a byte not yet received is then received before returning, so no message of one
    /// call is left for the next (messages between two ranks do not overtake each other).
    pub fn gather_stoppable(
        stop: &AtomicBool,
        work: impl FnOnce() -> Vec<u8> + Send,
    ) -> Vec<Vec<u8>> {
        with_world(|w| {
            let (rank, size) = (w.rank() as usize, w.size() as usize);
            let mut received = vec![false; size];
            mpi::request::scope(|sc| {
                let mut sends = Vec::new();
                let mut sent = false;
                let notify = |sends: &mut Vec<_>| {
                    for r in (0..size).filter(|&r| r != rank) {
                        sends.push(
                            w.process_at_rank(r as i32)
                                .immediate_send_with_tag(sc, &STOP_BYTE, STOP_TAG),
                        );
                    }
                };
                let mut mine = std::thread::scope(|ts| {
                    let h = ts.spawn(work);
                    loop {
                        if !sent && stop.load(Ordering::Relaxed) {
                            notify(&mut sends);
                            sent = true;
                        }
                        while let Some((msg, status)) =
                            w.any_process().immediate_matched_probe_with_tag(STOP_TAG)
                        {
                            let (_byte, _): (u8, _) = msg.matched_receive();
                            received[status.source_rank() as usize] = true;
                            stop.store(true, Ordering::Relaxed);
                        }
                        if h.is_finished() {
                            break h.join().unwrap_or_else(|e| std::panic::resume_unwind(e));
                        }
                        std::thread::sleep(std::time::Duration::from_millis(1));
                    }
                });
                if !sent && stop.load(Ordering::Relaxed) {
                    notify(&mut sends);
                    sent = true;
                }
                mine.push(u8::from(sent));
                let mut parts = all_gather(&mine);
                for (s, p) in parts.iter_mut().enumerate() {
                    let theirs = p.pop() == Some(1);
                    if theirs && s != rank && !received[s] {
                        let (_byte, _): (u8, _) =
                            w.process_at_rank(s as i32).receive_with_tag(STOP_TAG);
                    }
                }
                for req in sends {
                    req.wait();
                }
                parts
            })
        })
    }

    /// Rank 0's bytes (`Some` there), on every rank.
    pub fn broadcast(mine: Option<Vec<u8>>) -> Vec<u8> {
        with_world(|w| {
            let root = w.process_at_rank(0);
            let mut len = mine.as_ref().map_or(0u64, |b| b.len() as u64);
            root.broadcast_into(&mut len);
            let mut buf = mine.unwrap_or_else(|| vec![0u8; len as usize]);
            root.broadcast_into(&mut buf[..]);
            buf
        })
    }
}

#[cfg(not(feature = "mpi"))]
mod imp {
    pub fn init() -> Result<(), String> {
        let k = super::launcher_size();
        if k > 1 {
            return Err(format!(
                "started by mpirun with {k} ranks, but this netlyap is built without MPI: \
                 build it with `cargo build --release --features mpi` (every rank would \
                 otherwise do the whole job and write the same file)"
            ));
        }
        Ok(())
    }

    pub fn finalize() {}

    pub fn rank_size() -> (usize, usize) {
        (0, 1)
    }

    pub fn active() -> Option<(usize, usize)> {
        None
    }

    pub fn broadcast(_: Option<Vec<u8>>) -> Vec<u8> {
        unreachable!("no MPI")
    }

    pub fn all_gather(_: &[u8]) -> Vec<Vec<u8>> {
        unreachable!("no MPI")
    }

    pub fn gather_stoppable(
        _: &std::sync::atomic::AtomicBool,
        _: impl FnOnce() -> Vec<u8> + Send,
    ) -> Vec<Vec<u8>> {
        unreachable!("no MPI")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn round_trip<T: Wire + PartialEq + std::fmt::Debug>(x: T) {
        let b = encode(&x);
        assert_eq!(decode::<T>(&b).unwrap(), x);
        // Every strict prefix is rejected, never misread.
        for k in 0..b.len() {
            assert!(
                decode::<T>(&b[..k]).is_err(),
                "prefix of {k} bytes accepted"
            );
        }
    }

    #[test]
    fn trees_verdict_parts_and_matrices_round_trip() {
        round_trip(Tree {
            entries: vec![
                Entry::Split {
                    var: 3,
                    at: BigRational::new((-7).into(), 1024.into()),
                },
                Entry::Leaf(Method::Outside),
                Entry::Leaf(Method::HullTaylorBasis),
            ],
        });
        // Every leaf method, through its code and back.
        for (k, m) in METHODS.iter().enumerate() {
            assert_eq!(usize::from(method_code(*m)), k, "{m:?}");
            round_trip(Tree {
                entries: vec![Entry::Leaf(*m)],
            });
        }
        round_trip(DMatrix::from_row_slice(
            2,
            3,
            &[1.0, -0.0, f64::MIN_POSITIVE, 3e300, -1.5, 0.1],
        ));
        round_trip(Some(vec![(1usize, "é".to_string()), (2, String::new())]));
        round_trip::<Result<u32, String>>(Err("no".into()));
        round_trip(vec![Interval::new(-1.0, 2.5)]);
    }

    #[test]
    fn corrupt_messages_are_errors() {
        assert!(decode::<Vec<f64>>(&encode(&u64::MAX)).is_err());
        assert!(decode::<bool>(&[7]).is_err());
        assert!(decode::<Tree>(&[1, 0, 0, 0, 0, 0, 0, 0, 9]).is_err());
        assert!(decode::<u64>(&[0; 9]).is_err(), "trailing bytes");
    }

    #[test]
    fn without_mpi_map_is_an_ordered_map_and_root_a_call() {
        let xs: Vec<u64> = (0..100).collect();
        assert_eq!(
            map(&xs, |i, x| x * 3 + i as u64),
            (0..100).map(|x| x * 4).collect::<Vec<_>>()
        );
        assert_eq!(root(|| 41u64 + 1), 42);
        assert_eq!(rank_size(), (0, 1));
    }

    /// One stoppable map of 8 items on one thread where item `limit` (if any) hits a search
    /// limit; how many items ran (were not skipped), and the results in item order.
    fn stoppable_round(limit: Option<usize>) -> (usize, Vec<u64>) {
        let ran = std::sync::atomic::AtomicUsize::new(0);
        let stop = AtomicBool::new(false);
        let xs: Vec<u64> = (0..8).collect();
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let out = pool.install(|| {
            map_stoppable(
                &xs,
                |i, _| format!("dist test suspects {i}"),
                &stop,
                |i, x| {
                    if stop.load(std::sync::atomic::Ordering::Relaxed) {
                        return (0, Timing::Unmeasured);
                    }
                    ran.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    if Some(i) == limit {
                        stop.store(true, std::sync::atomic::Ordering::Relaxed);
                        (0, Timing::HitLimit)
                    } else {
                        (x + 100, Timing::Measured)
                    }
                },
            )
        });
        (ran.into_inner(), out)
    }

    #[test]
    fn a_key_that_hit_a_limit_goes_first_until_it_is_measured_again() {
        // Item 5 hits the limit: items 0..=5 ran, 6 and 7 were skipped.
        assert_eq!(stoppable_round(Some(5)).0, 6);
        // Next time item 5 goes first and stops the map at once.
        assert_eq!(stoppable_round(Some(5)).0, 1);
        // A round without limits runs everything, and its results are in item order.
        let (ran, out) = stoppable_round(None);
        assert_eq!(ran, 8);
        assert_eq!(out, (100..108).collect::<Vec<u64>>());
        // Item 5 was measured: no longer first. Item 2's limit now stops after 0, 1, 2.
        assert_eq!(stoppable_round(Some(2)).0, 3);
    }

    #[test]
    fn assign_is_round_robin_for_equal_costs_and_longest_first_otherwise() {
        assert_eq!(assign(&[1.0; 7], 2), vec![0, 1, 0, 1, 0, 1, 0]);
        assert_eq!(assign(&[1.0; 5], 3), vec![0, 1, 2, 0, 1]);
        // mg3's proof times of one call (seconds, measured): round robin would put
        // 0.213 s on rank 0 and 0.111 s on rank 1.
        let mg3 = [
            0.001, 0.030, 0.081, 0.001, 0.108, 0.037, 0.000, 0.043, 0.023,
        ];
        let owner = assign(&mg3, 2);
        let load = |r: usize| -> f64 {
            (0..mg3.len())
                .filter(|&i| owner[i] == r)
                .map(|i| mg3[i])
                .sum()
        };
        assert_eq!(owner[4], 0, "the costliest item goes first, to rank 0");
        assert_eq!(owner[2], 1, "the second costliest to the idle rank");
        assert!(load(0).max(load(1)) < 0.17, "{owner:?}");
        assert!(assign(&[], 4).is_empty());
        // mg3's three R-updates (measured): longest first is no better than round robin,
        // which keeps each node on its rank.
        assert_eq!(assign(&[0.030, 0.031, 0.025], 2), vec![0, 1, 0]);
        // Better by less than 5 % is not enough: longest first would give 2.0 against
        // round robin's 2.1.
        assert_eq!(assign(&[1.0, 1.0, 1.1, 0.9], 2), vec![0, 1, 0, 1]);
        assert_eq!(longest_first(&[1.0, 1.0, 1.1, 0.9], 2), vec![1, 1, 0, 0]);
    }

    /// A brute-force oracle: the best split of a few items over two ranks.
    fn best_two_way(costs: &[f64]) -> f64 {
        (0u32..1 << costs.len())
            .map(|m| {
                let a: f64 = (0..costs.len())
                    .filter(|i| m >> i & 1 == 1)
                    .map(|i| costs[i])
                    .sum();
                let b: f64 = costs.iter().sum::<f64>() - a;
                a.max(b)
            })
            .fold(f64::INFINITY, f64::min)
    }

    proptest! {
        /// Every item gets a rank below `size`; the largest load is within Graham's bound
        /// (mean load plus the largest cost) and, for two ranks, within 7/6 of the best split
        /// (the longest-processing-time rule's bound, (4/3 − 1/(3K)), against brute force),
        /// both widened by the 5 % by which round robin may be worse when it is kept.
        #[test]
        fn assign_balances_within_the_known_bounds(
            costs in proptest::collection::vec(0.0f64..10.0, 0..12),
            size in 1usize..5,
        ) {
            let owner = assign(&costs, size);
            prop_assert_eq!(owner.len(), costs.len());
            let mut load = vec![0.0f64; size];
            for (i, &r) in owner.iter().enumerate() {
                prop_assert!(r < size);
                load[r] += costs[i];
            }
            let max_load = load.iter().copied().fold(0.0, f64::max);
            let total: f64 = costs.iter().sum();
            let largest = costs.iter().copied().fold(0.0, f64::max);
            prop_assert!(max_load <= (total / size as f64 + largest) / 0.95 + 1e-9);
            if size == 2 {
                let best = best_two_way(&costs);
                prop_assert!(
                    max_load <= best * 7.0 / 6.0 / 0.95 + 1e-9,
                    "{} against {}",
                    max_load,
                    best
                );
            }
            // A function of the costs alone.
            prop_assert_eq!(assign(&costs, size), owner);
        }
    }

    proptest! {
        /// f64 crosses by its bits: NaN payloads, signed zeros and subnormals survive.
        #[test]
        fn f64_bits_survive(bits in any::<u64>(), r in -1e6f64..1e6) {
            let x = f64::from_bits(bits);
            let y: f64 = decode(&encode(&x)).unwrap();
            prop_assert_eq!(y.to_bits(), bits);
            let q = BigRational::from_float(r).unwrap();
            prop_assert_eq!(decode::<BigRational>(&encode(&q)).unwrap(), q);
        }
    }
}
