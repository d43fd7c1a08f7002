//! Shutdown on Ctrl-C (SIGINT) or SIGTERM.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// A flag set when the process is asked to stop. iceoryx2's own signal handling is disabled in
/// perch's nodes and waitsets (see [`crate::node`]), so this is the one handler.
#[derive(Debug, Clone)]
pub struct Shutdown(Arc<AtomicBool>);

impl Shutdown {
    /// Installs the handler for SIGINT and SIGTERM. Only the first call installs; later calls
    /// (or a second library in the process) get an unconnected flag and a warning in the log.
    pub fn install() -> Self {
        let flag = Arc::new(AtomicBool::new(false));
        let f = flag.clone();
        if let Err(e) = ctrlc::set_handler(move || f.store(true, Ordering::SeqCst)) {
            tracing::warn!("cannot install the SIGINT/SIGTERM handler: {e}");
        }
        Self(flag)
    }
    /// A flag no signal sets (for tests and libraries).
    pub fn manual() -> Self {
        Self(Arc::new(AtomicBool::new(false)))
    }
    /// True once a stop was requested.
    pub fn requested(&self) -> bool {
        self.0.load(Ordering::SeqCst)
    }
    /// Requests a stop.
    pub fn request(&self) {
        self.0.store(true, Ordering::SeqCst)
    }
}
