//! Stage 8: output. A certificate leaves the producer only through the independent checker
//! (the trust boundary: `netlyap-check`, the crate in `checker/`, replays it against the
//! problem file's bytes) and then an atomic write (temporary file in the same directory,
//! fsync, rename), so that no half-written certificate ever exists. The atomic writer is
//! the crate's one file writer; the tools' CSV files and figures use it too.

use std::ffi::OsString;
use std::fs::{self, File, OpenOptions};
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

/// Replay a certificate (its JSON, either kind) with the independent checker against the
/// problem file's bytes; the checker's time in seconds, or the reason it rejects it.
pub fn self_check(problem_name: &str, problem_bytes: &[u8], json: &str) -> Result<f64, String> {
    let t = Instant::now();
    let verdict =
        netlyap_check::check_bytes(problem_name, problem_bytes, "certificate", json.as_bytes());
    if verdict.exit_code() != 0 {
        return Err(format!(
            "{}{}",
            verdict.stdout().trim(),
            verdict.stderr().trim()
        ));
    }
    Ok(t.elapsed().as_secs_f64())
}

/// The path a rejected certificate is kept at: `<out>` with `.rejected.json` in place of
/// `.json` (or appended).
pub fn rejected_path(out: &Path) -> std::path::PathBuf {
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let base = name.strip_suffix(".json").unwrap_or(&name);
    out.with_file_name(format!("{base}.rejected.json"))
}

/// Self-check a certificate's JSON and write it to `out` atomically. Returns the checker's time. When the
/// checker rejects the certificate, nothing is written at `out`; the certificate is kept
/// at [`rejected_path`] for inspection, and the error names it and the checker's message.
pub fn check_and_write(
    problem_name: &str,
    problem_bytes: &[u8],
    json: &str,
    out: &Path,
) -> Result<f64, String> {
    let t = match self_check(problem_name, problem_bytes, json) {
        Ok(t) => t,
        Err(e) => {
            let rej = rejected_path(out);
            let kept = match write_atomic(&rej, json.as_bytes()) {
                Ok(()) => format!("; the rejected certificate is kept as {}", rej.display()),
                Err(w) => format!("; it could not be kept ({w})"),
            };
            return Err(format!(
                "not written: the independent checker rejects the certificate: {e}{kept}"
            ));
        }
    };
    write_atomic(out, json.as_bytes())
        .map_err(|e| format!("cannot write {}: {e}", out.display()))?;
    Ok(t)
}

static TEMP_COUNTER: AtomicU64 = AtomicU64::new(0);

/// Removes the temporary file on drop unless disarmed (also on panic in the writer).
struct TempGuard {
    path: Option<PathBuf>,
}

impl Drop for TempGuard {
    fn drop(&mut self) {
        if let Some(p) = self.path.take() {
            let _ = fs::remove_file(p);
        }
    }
}

/// Replaces `path` atomically with a file produced by `fill`.
///
/// A fresh temporary file `.<name>.tmp-<pid>-<n><suffix>` is created (exclusively) in the
/// directory of `path`; `fill` receives its path and writes it (it may truncate and rewrite
/// it); the file is then fsynced and renamed over `path`, and the directory is fsynced (best
/// effort). On any error (or panic in `fill`) the temporary file is removed and `path` is left
/// untouched. `suffix` lets writers that choose a format by extension (PNG) see the right one.
pub(crate) fn replace_atomically_with<E, W>(path: &Path, suffix: &str, fill: W) -> Result<(), E>
where
    E: From<io::Error>,
    W: FnOnce(&Path) -> Result<(), E>,
{
    let name = path.file_name().ok_or_else(|| {
        io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("{}: not a file path", path.display()),
        )
    })?;
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };

    // Reserve a unique temporary name.
    let mut attempt = 0;
    let (tmp, file) = loop {
        let n = TEMP_COUNTER.fetch_add(1, Ordering::Relaxed);
        let mut tmp_name = OsString::from(".");
        tmp_name.push(name);
        tmp_name.push(format!(".tmp-{}-{n}{suffix}", std::process::id()));
        let tmp = dir.join(tmp_name);
        match OpenOptions::new().write(true).create_new(true).open(&tmp) {
            Ok(f) => break (tmp, f),
            Err(e) if e.kind() == io::ErrorKind::AlreadyExists && attempt < 100 => attempt += 1,
            Err(e) => return Err(e.into()),
        }
    };
    drop(file);
    let mut guard = TempGuard {
        path: Some(tmp.clone()),
    };

    fill(&tmp)?;
    File::open(&tmp)?.sync_all()?;
    fs::rename(&tmp, path)?;
    guard.path = None;

    #[cfg(unix)]
    {
        // Persist the rename itself; the new file is already in place, so this is best effort.
        if let Ok(d) = File::open(&dir) {
            let _ = d.sync_all();
        }
    }
    Ok(())
}

/// Streams into a temporary file through `write`, then replaces `path` atomically.
pub(crate) fn write_atomic_streaming<W>(path: &Path, write: W) -> io::Result<()>
where
    W: FnOnce(&mut dyn Write) -> io::Result<()>,
{
    replace_atomically_with(path, "", |tmp: &Path| -> io::Result<()> {
        let f = OpenOptions::new().write(true).truncate(true).open(tmp)?;
        let mut w = BufWriter::new(f);
        write(&mut w)?;
        let f = w.into_inner().map_err(|e| e.into_error())?;
        f.sync_all()
    })
}

/// Writes `bytes` to `path` atomically: temporary file in the same directory, fsync, rename
/// over `path`. Readers see either the old file or the complete new one; on error the
/// temporary file is removed and `path` is unchanged.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> io::Result<()> {
    write_atomic_streaming(path, |w| w.write_all(bytes))
}
