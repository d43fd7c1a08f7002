//! # perch-common: what every perch process does the same way
//!
//! Small on purpose: the one clock ([`now_ns`]), a drift-free absolute-deadline timer
//! ([`PeriodicTimer`]), latency figures ([`Figures`]) and the stats they are published in
//! ([`StatsOutlet`]), the iceoryx2 publish+notify / subscribe pairs every process uses ([`Outlet`],
//! [`Inlet`], and [`Reader`] for a process that reads on its own clock), opt-in real-time
//! settings ([`RtConfig`]), shutdown on Ctrl-C or SIGTERM ([`Shutdown`]), the launch file's
//! sections ([`PipelineFile`]), UDP datagrams with the kernel's receive time ([`recv_stamped`]), the flags every process takes ([`ProcessArgs`]), the
//! iceoryx2 failures a process's run shares ([`IpcError`]) and logging ([`init_logging`]).
//!
//! ```
//! use perch_common::{PeriodicTimer, Figures, now_ns};
//! use std::time::Duration;
//! let mut timer = PeriodicTimer::new(Duration::from_millis(1));
//! let mut wake = Figures::new("wake", 1_000_000);
//! for _ in 0..3 {
//!     let tick = timer.wait();
//!     wake.record(tick.lateness_ns);
//!     assert!(now_ns() >= tick.deadline_ns);
//! }
//! assert_eq!(wake.count(), 3);
//! ```

mod args;
mod clock;
mod config;
mod error;
mod ipc;
mod lock;
mod logging;
mod process;
mod rt;
mod shutdown;
mod splitmix;
mod stats;
mod udp;

pub use args::*;
pub use clock::*;
pub use config::*;
pub use error::*;
pub use ipc::*;
pub use lock::*;
pub use logging::*;
pub use process::*;
pub use rt::*;
pub use shutdown::*;
pub use splitmix::*;
pub use stats::*;
pub use udp::*;
