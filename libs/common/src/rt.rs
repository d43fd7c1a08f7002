//! Opt-in real-time settings.

use serde::Deserialize;

/// Real-time settings of a process (`rt = { ... }` in its section of the launch file). All are
/// off by default; without the privilege a setting is reported once and the process runs on.
#[derive(Debug, Clone, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct RtConfig {
    /// SCHED_FIFO priority 1-99 (0: keep the normal scheduler).
    #[serde(deserialize_with = "bounded_priority")]
    pub fifo_priority: i32,
    /// Pin to this CPU (none: any); below [`CPU_SETSIZE`].
    #[serde(deserialize_with = "bounded_cpu")]
    pub cpu: Option<usize>,
    /// Lock all memory (mlockall) so no page fault stalls the loop.
    pub mlockall: bool,
    /// Timer slack in ns (0: keep the kernel's 50 us default). 1 makes wake-ups as exact as the
    /// kernel can.
    #[serde(deserialize_with = "bounded_slack")]
    pub timer_slack_ns: u64,
    /// Phase-locked polling, µs (0: off). A periodic loop wakes this long before each deadline,
    /// does there what needs no fresh input (guidance: its slow inputs, the setpoint's loan)
    /// and spins to it; an event-driven process spin-polls its periodic input from this long
    /// before the input is due. It trades a little CPU (lead / period: 0.5 % at 100 µs every
    /// 20 ms) for the event wake-up's latency (tens of µs on a VM).
    #[serde(deserialize_with = "bounded_lead")]
    pub poll_lead_us: u64,
}

/// The CPUs a `cpu_set_t` can name (glibc's CPU_SETSIZE): `rt.cpu` must be below it.
pub const CPU_SETSIZE: usize = 1024;

fn bounded<'de, D, T>(d: D, lo: T, hi: T, what: &str) -> Result<T, D::Error>
where
    D: serde::Deserializer<'de>,
    T: Deserialize<'de> + PartialOrd + std::fmt::Display + Copy,
{
    let v = T::deserialize(d)?;
    if v < lo || v > hi {
        return Err(serde::de::Error::custom(format!(
            "{v} is not in [{lo}, {hi}] ({what})"
        )));
    }
    Ok(v)
}

fn bounded_priority<'de, D: serde::Deserializer<'de>>(d: D) -> Result<i32, D::Error> {
    bounded(d, 0, 99, "SCHED_FIFO priority; 0 = the normal scheduler")
}

fn bounded_cpu<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Option<usize>, D::Error> {
    bounded(d, 0, CPU_SETSIZE - 1, "a CPU index below CPU_SETSIZE").map(Some)
}

fn bounded_slack<'de, D: serde::Deserializer<'de>>(d: D) -> Result<u64, D::Error> {
    bounded(d, 0, 1_000_000_000, "ns")
}

fn bounded_lead<'de, D: serde::Deserializer<'de>>(d: D) -> Result<u64, D::Error> {
    bounded(d, 0, 10_000, "µs, at most 10 ms")
}

/// What applying [`RtConfig`] achieved.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RtApplied {
    /// Settings that took effect.
    pub applied: Vec<String>,
    /// Settings refused, with the reason.
    pub refused: Vec<String>,
}

impl RtConfig {
    /// Applies the settings to the calling thread and process, logging the outcome once.
    pub fn apply(&self, process: &str) -> RtApplied {
        let mut out = RtApplied::default();
        let errno = || std::io::Error::last_os_error().to_string();
        if self.timer_slack_ns > 0 {
            // SAFETY: prctl(PR_SET_TIMERSLACK) takes an integer argument and touches no memory.
            let r = unsafe {
                libc::prctl(
                    libc::PR_SET_TIMERSLACK,
                    self.timer_slack_ns as libc::c_ulong,
                    0,
                    0,
                    0,
                )
            };
            push(
                &mut out,
                r == 0,
                format!("timer slack {} ns", self.timer_slack_ns),
                errno,
            );
        }
        if let Some(cpu) = self.cpu.filter(|c| *c >= CPU_SETSIZE) {
            // the config refuses it; a hand-built RtConfig must not abort in CPU_SET
            out.refused.push(format!(
                "pinned to cpu {cpu}: not below CPU_SETSIZE ({CPU_SETSIZE})"
            ));
        }
        if let Some(cpu) = self.cpu.filter(|c| *c < CPU_SETSIZE) {
            // SAFETY: cpu_set_t is plain data, initialised by CPU_ZERO before use; cpu is
            // below CPU_SETSIZE, so CPU_SET stays inside it.
            let r = unsafe {
                let mut set: libc::cpu_set_t = std::mem::zeroed();
                libc::CPU_ZERO(&mut set);
                libc::CPU_SET(cpu, &mut set);
                libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
            };
            push(&mut out, r == 0, format!("pinned to cpu {cpu}"), errno);
        }
        if self.mlockall {
            // SAFETY: mlockall takes flags only.
            let r = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
            push(&mut out, r == 0, "mlockall".into(), errno);
        }
        if self.fifo_priority > 0 {
            let p = libc::sched_param {
                sched_priority: self.fifo_priority.clamp(1, 99),
            };
            // SAFETY: p is a valid sched_param for the calling thread (pid 0).
            let r = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &p) };
            push(
                &mut out,
                r == 0,
                format!("SCHED_FIFO priority {}", p.sched_priority),
                errno,
            );
        }
        if !out.applied.is_empty() {
            tracing::info!(process, "real-time settings: {}", out.applied.join(", "));
        }
        for r in &out.refused {
            tracing::warn!(
                process,
                "real-time setting refused, running on without it: {r}"
            );
        }
        out
    }
}

fn push(out: &mut RtApplied, ok: bool, what: String, errno: impl Fn() -> String) {
    if ok {
        out.applied.push(what)
    } else {
        out.refused.push(format!("{what}: {}", errno()))
    }
}
