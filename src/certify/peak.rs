//! Peak resident memory of this process over an interval (Linux): [`reset`] starts the
//! interval (writing `5` to `/proc/self/clear_refs` resets the kernel's high-water mark
//! `VmHWM` to the current resident size `VmRSS`, which it returns), and [`above`] is the
//! mark minus that start: what the interval needed beyond what was already resident
//! (memory the allocator kept from earlier work can serve it, so this is a lower bound of
//! the interval's own peak when the process has run something large before). Elsewhere,
//! or where the kernel refuses, both say nothing and the table shows "–": a figure that is
//! not measured is not printed.
//!
//! **By stage.** A run measured with [`begin_run`] is cut into intervals by [`boundary`]
//! (called by the pipeline where a stage ends: synthesis, the (C2) proofs, the other
//! proofs, the exact LMI; what lies between is "other"): each boundary reads the mark, counts
//! it for the stage that ends there, and resets it. A stage's figure is the largest
//! resident size above the run's start during any of its intervals; [`end_run`] gives
//! those and the run's own peak (the largest of all). Outside a measured run (certify,
//! the tests) a boundary does nothing: no file is touched.

use std::sync::Mutex;

/// The run being measured: its start, the largest mark read, the stages' peaks.
struct Run {
    base: f64,
    max_abs: f64,
    stages: Vec<(&'static str, f64)>,
}

static RUN: Mutex<Option<Run>> = Mutex::new(None);

fn run_lock() -> std::sync::MutexGuard<'static, Option<Run>> {
    RUN.lock().unwrap_or_else(|e| e.into_inner())
}

/// Starts a run measured by stage (as [`reset`], which it calls): the resident size in MB
/// at its start, or `None` (and nothing measured) where the kernel refuses.
pub fn begin_run() -> Option<f64> {
    let base = reset();
    *run_lock() = base.map(|base| Run {
        base,
        max_abs: base,
        stages: Vec::new(),
    });
    base
}

/// The end of an interval of stage `name` in a measured run: its mark counts for `name`,
/// and the mark is reset for the next interval. Nothing outside a measured run.
pub fn boundary(name: &'static str) {
    let mut guard = run_lock();
    let Some(run) = guard.as_mut() else {
        return;
    };
    let Some(hwm) = std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| field(&s, "VmHWM:"))
    else {
        return;
    };
    run.max_abs = run.max_abs.max(hwm);
    let above = (hwm - run.base).max(0.0);
    match run.stages.iter_mut().find(|(n, _)| *n == name) {
        Some((_, m)) => *m = m.max(above),
        None => run.stages.push((name, above)),
    }
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

/// Ends the measured run (its last interval counts as "other"): the run's peak above its
/// start and each stage's, in the order first seen; `None` when nothing was measured.
pub fn end_run() -> Option<(f64, Vec<(&'static str, f64)>)> {
    boundary("other");
    let run = run_lock().take()?;
    Some(((run.max_abs - run.base).max(0.0), run.stages))
}

/// Starts a measuring interval: the resident size in MB at its start, if the kernel
/// accepted the reset.
pub fn reset() -> Option<f64> {
    std::fs::write("/proc/self/clear_refs", "5").ok()?;
    field(
        &std::fs::read_to_string("/proc/self/status").ok()?,
        "VmRSS:",
    )
}

/// The peak resident size in MB since the [`reset`] that returned `base`, above `base`.
pub fn above(base: Option<f64>) -> Option<f64> {
    let hwm = field(
        &std::fs::read_to_string("/proc/self/status").ok()?,
        "VmHWM:",
    )?;
    Some((hwm - base?).max(0.0))
}

/// `VmHWM:   123456 kB` → MB.
pub fn field(status: &str, name: &str) -> Option<f64> {
    let line = status.lines().find(|l| l.starts_with(name))?;
    let mut f = line[name.len()..].split_whitespace();
    let kb: f64 = f.next()?.parse().ok()?;
    (f.next()? == "kB").then_some(kb / 1024.0)
}

/// For the table.
pub fn show(mb: Option<f64>) -> String {
    mb.map_or("–".into(), |m| format!("{m:.0}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The kernel's mark is one per process: the tests that reset it take turns (under
    /// `cargo test`, tests share a process; nextest gives each its own).
    static MARK: Mutex<()> = Mutex::new(());

    #[test]
    fn reads_the_status_fields() {
        let s = "Name:\tx\nVmPeak:\t  999 kB\nVmHWM:\t    2048 kB\nVmRSS:\t 1024 kB\n";
        assert_eq!(field(s, "VmHWM:"), Some(2.0));
        assert_eq!(field(s, "VmRSS:"), Some(1.0));
        assert_eq!(field("VmHWM: 12 MB\n", "VmHWM:"), None);
        assert_eq!(field("VmRSS: 12 kB\n", "VmHWM:"), None);
        assert_eq!(above(None), None);
        assert_eq!(show(None), "–");
        assert_eq!(show(Some(2.4)), "2");
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn stages_take_their_own_peaks_and_the_run_the_largest() {
        let _turn = MARK.lock().unwrap_or_else(|e| e.into_inner());
        assert!(end_run().is_none(), "no run measured yet");
        boundary("synthesis"); // outside a run: nothing
        assert!(begin_run().is_some(), "the kernel refused the reset");
        let v = vec![1u8; 96 << 20];
        drop(std::hint::black_box(v));
        boundary("synthesis");
        let w = vec![1u8; 32 << 20];
        drop(std::hint::black_box(w));
        boundary("proofs");
        boundary("synthesis");
        let (run, stages) = end_run().expect("a measured run");
        let get = |n: &str| stages.iter().find(|(s, _)| *s == n).map(|(_, m)| *m);
        let (syn, prf) = (get("synthesis").unwrap(), get("proofs").unwrap());
        assert!(syn >= 90.0, "96 MB in synthesis, {syn} MB measured");
        assert!(
            (28.0..80.0).contains(&prf),
            "32 MB in proofs, {prf} MB measured"
        );
        assert!(
            run >= syn && run < syn + 30.0,
            "run {run} MB, synthesis {syn} MB"
        );
        assert_eq!(stages[0].0, "synthesis", "stages in the order first seen");
        assert!(end_run().is_none(), "the run ended");
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn the_mark_follows_an_allocation_and_resets() {
        let _turn = MARK.lock().unwrap_or_else(|e| e.into_inner());
        let base = reset().expect("the kernel refused the reset");
        // 64 MB, touched so that it is resident.
        let v = vec![1u8; 64 << 20];
        let during = above(Some(base)).expect("VmHWM");
        assert!(during >= 60.0, "64 MB allocated, {during} MB measured");
        drop(std::hint::black_box(v));
        let base = reset().expect("reset");
        let after = above(Some(base)).expect("VmHWM");
        assert!(
            after < 30.0,
            "the reset did not lower the mark: {after} MB above the start"
        );
    }
}
