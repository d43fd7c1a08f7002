//! One of each per namespace: an advisory file lock (flock(2)) per role (`up`, `mocap`,
//! `guidance`, ...) of a pipeline instance, held for the life of the process and released by
//! the kernel when it exits, even on SIGKILL. The file holds the holder's pid, so a refused
//! start names who holds it.

use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, SeekFrom, Write};
use std::os::fd::AsRawFd;
use std::path::PathBuf;

/// The environment variable that moves the lock directory (default `/tmp/perch-locks`).
pub const LOCK_DIR_ENV: &str = "PERCH_LOCK_DIR";

/// A held role lock; dropping it releases the lock.
#[derive(Debug)]
pub struct RoleLock {
    _file: File,
    /// The lock file.
    pub path: PathBuf,
}

/// Taking a role lock failed.
#[derive(Debug, thiserror::Error)]
pub enum LockError {
    /// Another process holds it.
    #[error("another `{role}` already runs in namespace `{ns}` (pid {pid}, lock {path}): one of each per namespace; stop it, or give this one its own namespace (PERCH_NS)")]
    Held {
        /// The role.
        role: String,
        /// The namespace.
        ns: String,
        /// The holder's pid as it wrote it (`?` when unreadable).
        pid: String,
        /// The lock file.
        path: PathBuf,
    },
    /// The lock file could not be made or locked.
    #[error("cannot take the `{role}` lock {path}: {cause}")]
    Io {
        /// The role.
        role: String,
        /// The lock file.
        path: PathBuf,
        /// The OS's reason.
        cause: std::io::Error,
    },
}

/// The lock file of `role` in namespace `ns`.
pub fn lock_path(ns: &str, role: &str) -> PathBuf {
    let dir = std::env::var_os(LOCK_DIR_ENV)
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("/tmp/perch-locks"));
    dir.join(format!("{ns}.{role}.lock"))
}

impl RoleLock {
    /// Takes the lock of `role` in namespace `ns` without waiting, and writes this pid in it.
    pub fn acquire(ns: &str, role: &str) -> Result<Self, LockError> {
        let path = lock_path(ns, role);
        let io = |cause| LockError::Io {
            role: role.to_string(),
            path: path.clone(),
            cause,
        };
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(io)?;
        }
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(io)?;
        // SAFETY: flock(2) on a file descriptor this function owns; no memory is touched.
        let r = unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
        if r != 0 {
            let e = std::io::Error::last_os_error();
            if e.raw_os_error() == Some(libc::EWOULDBLOCK) {
                let mut pid = String::new();
                let _ = file.read_to_string(&mut pid);
                let pid = pid.trim();
                return Err(LockError::Held {
                    role: role.to_string(),
                    ns: ns.to_string(),
                    pid: if pid.is_empty() {
                        "?".into()
                    } else {
                        pid.into()
                    },
                    path,
                });
            }
            return Err(io(e));
        }
        file.set_len(0).map_err(io)?;
        file.seek(SeekFrom::Start(0)).map_err(io)?;
        writeln!(file, "{}", std::process::id()).map_err(io)?;
        Ok(Self { _file: file, path })
    }
}
