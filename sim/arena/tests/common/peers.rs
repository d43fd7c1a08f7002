//! Helpers of the process tests: port blocks, the venv's Python, the arena binary reaped on drop.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU16, Ordering};

static PORT: AtomicU16 = AtomicU16::new(0);

pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// A block of 5 free-looking ports unique to this test run.
pub fn ports() -> u16 {
    let base = 20000 + (std::process::id() % 2000) as u16 * 10;
    base + PORT.fetch_add(5, Ordering::SeqCst)
}

/// The venv's Python with pymavlink and natnetsdk: `PERCH_PYTHON`, else `<repo>/.venv`.
pub fn python() -> PathBuf {
    let py = std::env::var_os("PERCH_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo().join(".venv/bin/python"));
    let ok = Command::new(&py)
        .args(["-c", "import pymavlink, natnetsdk"])
        .status()
        .is_ok_and(|s| s.success());
    assert!(
        ok,
        "needs a Python with pymavlink and natnetsdk at {} (pip install -r tests/requirements.txt)",
        py.display()
    );
    py
}

/// A child process killed and reaped on drop.
pub struct Reaped(pub Child);
impl Drop for Reaped {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// `perch-arena --config cfg --log-level warn`.
pub fn spawn_arena(cfg: &Path) -> Reaped {
    Reaped(
        Command::new(env!("CARGO_BIN_EXE_perch-arena"))
            .args(["--config", &cfg.to_string_lossy(), "--log-level", "warn"])
            .stdin(Stdio::null())
            .spawn()
            .expect("spawns perch-arena"),
    )
}
