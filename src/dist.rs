//! The per-node stages over MPI ranks (cargo feature `mpi`), or over rayon's threads.
//!
//! `mpirun -n K netlyap certify …` runs K copies of the same deterministic pipeline. Every
//! rank builds the same queries and the same learners; at the per-node stages (the
//! R-updates with their retraining, and the interval proofs) [`map`] gives item i to rank
//! i mod K, each rank works on its items with its rayon threads, and the results are
//! gathered on every rank in item order (`MPI_Allgatherv` of the encoding below). The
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
    }
    fn get(inp: &mut &[u8]) -> Result<Self, String> {
        Ok(RStep {
            q: Vec::get(inp)?,
            r: <DMatrix<f64> as Wire>::get(inp)?,
            dist: f64::get(inp)?,
            train_loss: Option::get(inp)?,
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
    match imp::active() {
        Some((rank, size)) if size > 1 => {
            let mine: Vec<usize> = (rank..items.len()).step_by(size).collect();
            let local: Vec<R> = mine.par_iter().map(|&i| f(i, &items[i])).collect();
            let parts = imp::all_gather(&encode(&local));
            let mut per_rank: Vec<std::vec::IntoIter<R>> = parts
                .iter()
                .enumerate()
                .map(|(r, b)| {
                    decode::<Vec<R>>(b)
                        .unwrap_or_else(|e| panic!("dist: rank {r}'s results: {e}"))
                        .into_iter()
                })
                .collect();
            (0..items.len())
                .map(|i| {
                    per_rank[i % size]
                        .next()
                        .unwrap_or_else(|| panic!("dist: rank {} sent too few results", i % size))
                })
                .collect()
        }
        _ => items.par_iter().enumerate().map(|(i, x)| f(i, x)).collect(),
    }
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

    pub fn all_gather(_: &[u8]) -> Vec<Vec<u8>> {
        unreachable!("no MPI")
    }

    pub fn broadcast(_: Option<Vec<u8>>) -> Vec<u8> {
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
