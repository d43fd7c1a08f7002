//! What every process publishes about itself at 1 Hz: its loop figures and counters
//! (`<process>/stats`).

use super::Name;
use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

/// Figures of one loop or latency path, from a histogram kept since the process started.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
pub struct LoopFigures {
    /// What is measured, e.g. `wake`, `setpoint-latency`.
    pub name: Name,
    /// Nominal period, ns (0 for event-driven paths).
    pub period_ns: u64,
    /// Samples recorded.
    pub count: u64,
    /// Deadlines missed (a whole period late or more, or a deadline passed without input).
    pub missed: u64,
    /// Median, ns.
    pub p50_ns: u64,
    /// 99th percentile, ns.
    pub p99_ns: u64,
    /// 99.9th percentile, ns.
    pub p999_ns: u64,
    /// Maximum, ns.
    pub max_ns: u64,
}

/// A named counter (malformed datagrams, rejections, holds, ...).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
pub struct Counter {
    /// What is counted.
    pub name: Name,
    /// Its value since the process started.
    pub value: u64,
}

/// The number of [`LoopFigures`] a stats message can carry.
pub const STATS_LOOPS: usize = 6;

/// The number of [`Counter`]s a stats message can carry.
pub const STATS_COUNTERS: usize = 24;

/// `perch/v1/<ns>/<process>/stats`: a process's figures at 1 Hz.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("perch.v1.ProcessStats")]
#[repr(C)]
pub struct ProcessStats {
    /// This publisher's sequence number.
    pub seq: u64,
    /// When this sample was published, CLOCK_MONOTONIC ns.
    pub publish_ns: u64,
    /// When the process started, CLOCK_MONOTONIC ns.
    pub started_ns: u64,
    /// CPU time used (user + system) since the process started, ns.
    pub cpu_ns: u64,
    /// The process id.
    pub pid: u32,
    /// Loops in use in `loops`.
    pub n_loops: u32,
    /// Counters in use in `counters`.
    pub n_counters: u32,
    /// Explicit padding, always 0.
    pub _pad: u32,
    /// The process's name.
    pub process: Name,
    /// Its loops and latency paths.
    pub loops: [LoopFigures; STATS_LOOPS],
    /// Its counters.
    pub counters: [Counter; STATS_COUNTERS],
}

impl ProcessStats {
    /// The loops in use.
    pub fn loops(&self) -> &[LoopFigures] {
        &self.loops[..(self.n_loops as usize).min(STATS_LOOPS)]
    }
    /// The counters in use.
    pub fn counters(&self) -> &[Counter] {
        &self.counters[..(self.n_counters as usize).min(STATS_COUNTERS)]
    }
    /// A loop by name.
    pub fn find_loop(&self, name: &str) -> Option<&LoopFigures> {
        self.loops().iter().find(|l| l.name.as_str() == name)
    }
    /// A counter by name.
    pub fn counter(&self, name: &str) -> Option<u64> {
        self.counters()
            .iter()
            .find(|c| c.name.as_str() == name)
            .map(|c| c.value)
    }
}
