//! Shared helpers of the integration tests.

use std::path::{Path, PathBuf};
use std::process::Command;

/// The repository root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A path under the repository root.
pub fn repo(p: &str) -> PathBuf {
    root().join(p)
}

/// Run the `netlyap` binary; (exit code, stdout, stderr).
pub fn netlyap(args: &[&str], cwd: &Path) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_netlyap"))
        .args(args)
        .current_dir(cwd)
        .env("OPENBLAS_NUM_THREADS", "1")
        .output()
        .expect("run netlyap");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}
