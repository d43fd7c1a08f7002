//! Latency and loop figures, and the stats message they are published in.

use crate::{now_ns, Outlet};
use hdrhistogram::Histogram;
use perch_ipc::{Counter, LoopFigures, Name, ProcessStats, Topic, STATS_COUNTERS, STATS_LOOPS};

/// A histogram of durations in ns (1 ns to 100 s, 3 significant digits) with a missed count.
#[derive(Debug, Clone)]
pub struct Figures {
    name: &'static str,
    period_ns: u64,
    hist: Histogram<u64>,
    missed: u64,
}

impl Figures {
    /// Figures named `name` for a loop of `period_ns` (0 for an event-driven path).
    pub fn new(name: &'static str, period_ns: u64) -> Self {
        #[allow(clippy::unwrap_used)] // constant, valid bounds
        let hist = Histogram::new_with_bounds(1, 100_000_000_000, 3).unwrap();
        Self {
            name,
            period_ns,
            hist,
            missed: 0,
        }
    }
    /// Records one duration (clamped into the histogram's range).
    pub fn record(&mut self, ns: u64) {
        self.hist.saturating_record(ns.max(1));
    }
    /// Forgets every sample and missed deadline (the figures start again from now).
    pub fn reset(&mut self) {
        self.hist.reset();
        self.missed = 0;
    }
    /// Counts missed deadlines.
    pub fn miss(&mut self, n: u64) {
        self.missed += n;
    }
    /// Samples recorded.
    pub fn count(&self) -> u64 {
        self.hist.len()
    }
    /// Missed deadlines.
    pub fn missed(&self) -> u64 {
        self.missed
    }
    /// The value at quantile `q` (0..=1), ns.
    pub fn quantile(&self, q: f64) -> u64 {
        self.hist.value_at_quantile(q)
    }
    /// The figures as they travel in [`ProcessStats`].
    pub fn to_wire(&self) -> LoopFigures {
        LoopFigures {
            name: Name::new(self.name),
            period_ns: self.period_ns,
            count: self.hist.len(),
            missed: self.missed,
            p50_ns: self.quantile(0.5),
            p99_ns: self.quantile(0.99),
            p999_ns: self.quantile(0.999),
            max_ns: self.hist.max(),
        }
    }
}

/// CPU time (user + system) of this process since it started, ns.
pub fn cpu_time_ns() -> u64 {
    // SAFETY: getrusage writes into the struct we own.
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut ru) };
    let tv = |t: libc::timeval| t.tv_sec as u64 * 1_000_000_000 + t.tv_usec as u64 * 1000;
    tv(ru.ru_utime) + tv(ru.ru_stime)
}

/// The environment variable that makes the loop figures start at a CLOCK_MONOTONIC time (ns):
/// the samples before it (a warm-up) are dropped from every [`Figures`] passed to
/// [`StatsOutlet::maybe_publish`]. `perch bench` sets it on the processes it starts so that
/// their figures cover its measured window only. Counters are not affected.
pub const FIGURES_FROM_ENV: &str = "PERCH_FIGURES_FROM_NS";

/// `FIGURES_FROM_ENV`'s value: a time in ns, none when unset, an error when not a number.
pub fn figures_from_env() -> Result<Option<u64>, String> {
    match std::env::var(FIGURES_FROM_ENV) {
        Err(std::env::VarError::NotPresent) => Ok(None),
        Err(e) => Err(format!("{FIGURES_FROM_ENV}: {e}")),
        Ok(v) => parse_figures_from(&v).map(Some),
    }
}

/// Parses a [`FIGURES_FROM_ENV`] value (a CLOCK_MONOTONIC time in ns).
pub fn parse_figures_from(value: &str) -> Result<u64, String> {
    value.trim().parse::<u64>().map_err(|e| {
        format!("{FIGURES_FROM_ENV}={value:?} is not a CLOCK_MONOTONIC time in ns: {e}")
    })
}

/// Publishes a process's [`ProcessStats`] on `perch/v1/<ns>/<process>/stats`.
#[derive(Debug)]
pub struct StatsOutlet {
    outlet: Outlet<ProcessStats>,
    process: &'static str,
    started_ns: u64,
    next_ns: u64,
    /// When the figures drop their samples so far and start again ([`FIGURES_FROM_ENV`]).
    figures_from_ns: Option<u64>,
}

impl StatsOutlet {
    /// Opens the stats service of `process`.
    pub fn new(
        node: &crate::PerchNode,
        process: &'static str,
    ) -> Result<Self, perch_ipc::OpenError> {
        let figures_from_ns = figures_from_env().unwrap_or_else(|e| {
            tracing::error!("{e}: ignored, the figures cover the whole run");
            None
        });
        Ok(Self {
            outlet: node.outlet(Topic::Stats(process))?,
            process,
            started_ns: now_ns(),
            next_ns: 0,
            figures_from_ns,
        })
    }
    /// Drops the samples recorded before `from_ns` (CLOCK_MONOTONIC): the first
    /// [`maybe_publish`](Self::maybe_publish) at or after it resets the figures passed to it.
    /// Set from [`FIGURES_FROM_ENV`] at creation.
    pub fn figures_from(&mut self, from_ns: Option<u64>) {
        self.figures_from_ns = from_ns;
    }
    /// Publishes if a second has passed since the last publication; returns true if it did.
    /// Call it once per loop iteration: it is also where a pending figures reset happens
    /// ([`figures_from`](Self::figures_from)), so its lag is one iteration.
    pub fn maybe_publish(
        &mut self,
        loops: &mut [&mut Figures],
        counters: &[(&'static str, u64)],
    ) -> bool {
        let now = now_ns();
        if self.figures_from_ns.is_some_and(|t| now >= t) {
            self.figures_from_ns = None;
            for f in loops.iter_mut() {
                f.reset();
            }
            tracing::info!("loop figures reset: they cover the samples from now on");
        }
        if now < self.next_ns {
            return false;
        }
        self.next_ns = now + 1_000_000_000;
        let loops: Vec<&Figures> = loops.iter().map(|f| &**f).collect();
        self.publish(&loops, counters);
        true
    }
    /// Publishes now.
    pub fn publish(&mut self, loops: &[&Figures], counters: &[(&'static str, u64)]) {
        let mut s = ProcessStats {
            started_ns: self.started_ns,
            cpu_ns: cpu_time_ns(),
            pid: std::process::id(),
            process: Name::new(self.process),
            n_loops: loops.len().min(STATS_LOOPS) as u32,
            n_counters: counters.len().min(STATS_COUNTERS) as u32,
            ..Default::default()
        };
        for (slot, f) in s.loops.iter_mut().zip(loops) {
            *slot = f.to_wire();
        }
        for (slot, (name, v)) in s.counters.iter_mut().zip(counters) {
            *slot = Counter {
                name: Name::new(name),
                value: *v,
            };
        }
        if let Err(e) = self.outlet.publish(|seq, now| {
            s.seq = seq;
            s.publish_ns = now;
            s
        }) {
            tracing::warn!("cannot publish stats: {e}");
        }
    }
}
