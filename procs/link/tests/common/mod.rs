//! What the link's process tests share: the repository, unique namespaces, the venv's Python
//! and children that are killed on drop.
#![allow(dead_code)]

use std::path::PathBuf;
use std::process::{Child, Command as Proc, ExitStatus, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

static COUNTER: AtomicU32 = AtomicU32::new(0);

pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

pub fn unique(prefix: &str) -> String {
    format!(
        "{prefix}{}x{}",
        std::process::id(),
        COUNTER.fetch_add(1, Ordering::SeqCst)
    )
}

/// The venv's python with pymavlink, or a failure that says how to make it.
pub fn python() -> PathBuf {
    let py = std::env::var_os("PERCH_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo().join(".venv/bin/python"));
    let ok = py.exists()
        && Proc::new(&py)
            .args(["-c", "import pymavlink"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success());
    assert!(
        ok,
        "this test needs a Python with pymavlink at {} (or set PERCH_PYTHON). Create it with:\n  \
         python3 -m venv {root}/.venv && {root}/.venv/bin/pip install -r {root}/tests/requirements.txt",
        py.display(),
        root = repo().display()
    );
    py
}

/// A child process killed on drop (a failing test leaves nothing behind).
pub struct Reaped(pub Option<Child>);

impl Reaped {
    pub fn child(&mut self) -> &mut Child {
        self.0.as_mut().expect("running")
    }
    pub fn signal(&mut self, sig: i32) {
        // SAFETY: kill(2) on the pid of a child we own and have not reaped yet.
        unsafe { libc::kill(self.child().id() as i32, sig) };
    }
    pub fn wait_for(&mut self, timeout: Duration) -> Option<ExitStatus> {
        let end = Instant::now() + timeout;
        while Instant::now() < end {
            if let Ok(Some(s)) = self.child().try_wait() {
                return Some(s);
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        None
    }
}

impl Drop for Reaped {
    fn drop(&mut self) {
        if let Some(mut c) = self.0.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}
