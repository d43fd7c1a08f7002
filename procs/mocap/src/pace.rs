//! What every source yields ([`Event`]) and how replays are paced ([`Pace`], the schedule of
//! due items shared by the pcap replay and the recording replay).

use perch_common::{now_ns, sleep_until_ns};
use perch_ipc::MocapFrame;
use std::time::Duration;

/// The longest a source blocks in one call.
pub const POLL: Duration = Duration::from_millis(100);

/// What a source produced.
// a recorded frame is moved out by value, once per frame: a copy, not an allocation
#[allow(clippy::large_enum_variant)]
#[derive(Debug, PartialEq)]
pub enum Event<'a> {
    /// A datagram and when it was received (CLOCK_MONOTONIC ns).
    Datagram {
        /// Its bytes.
        bytes: &'a [u8],
        /// Its receive time.
        receive_ns: u64,
    },
    /// A frame already decoded and mapped (a perch recording), its times moved to now.
    Frame(MocapFrame),
    /// Nothing within [`POLL`] (check for shutdown, publish stats, call again).
    Idle,
    /// The source has nothing more (a replay without loop came to its end).
    End,
}

/// How a replay is paced.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pace {
    /// At the capture's own timestamps (the recorded rate and jitter).
    Recorded,
    /// As fast as the consumer takes them (no sleep).
    Fast,
}

impl std::str::FromStr for Pace {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "recorded" => Ok(Pace::Recorded),
            "fast" => Ok(Pace::Fast),
            other => Err(format!(
                "unknown replay pace `{other}`: expected `recorded` or `fast`"
            )),
        }
    }
}

/// When each item of a replay is due: at its recorded offset from the start (paced), or at
/// once (fast); once or in a loop, a loop starting one mean interval after the last item.
#[derive(Debug, Clone)]
pub(crate) struct Schedule {
    offsets: Vec<u64>,
    pace: Pace,
    looping: bool,
    next: usize,
    start_ns: Option<u64>,
    loop_period_ns: u64,
    loops: u64,
}

/// What a [`Schedule`] says now.
pub(crate) enum Due {
    /// Item `i` is due.
    Item(usize),
    /// Nothing yet (at most [`POLL`] was slept).
    Idle,
    /// No more items.
    End,
}

impl Schedule {
    /// `times_ns`: the items' recorded times in order (made monotonic: a clock that steps back
    /// does not reorder them).
    pub(crate) fn new(times_ns: impl IntoIterator<Item = u64>, pace: Pace, looping: bool) -> Self {
        let mut offsets = Vec::new();
        let (mut first, mut last) = (None, 0);
        for t in times_ns {
            let t0 = *first.get_or_insert(t);
            last = t.saturating_sub(t0).max(last);
            offsets.push(last);
        }
        let span = offsets.last().copied().unwrap_or(0);
        let mean = if offsets.len() > 1 {
            span / (offsets.len() as u64 - 1)
        } else {
            10_000_000
        };
        Self {
            offsets,
            pace,
            looping,
            next: 0,
            start_ns: None,
            loop_period_ns: span + mean.max(1),
            loops: 0,
        }
    }
    /// The span from the first to the last item, ns.
    pub(crate) fn span_ns(&self) -> u64 {
        self.offsets.last().copied().unwrap_or(0)
    }
    /// Completed passes.
    pub(crate) fn loops(&self) -> u64 {
        self.loops
    }
    /// The next item once its time has come (sleeps at most [`POLL`] per call).
    pub(crate) fn poll(&mut self) -> Due {
        if self.offsets.is_empty() {
            return Due::End;
        }
        if self.next >= self.offsets.len() {
            if !self.looping {
                return Due::End;
            }
            self.next = 0;
            self.loops += 1;
            if let Some(s) = self.start_ns.as_mut() {
                *s += self.loop_period_ns;
            }
        }
        if self.pace == Pace::Recorded {
            let start = *self.start_ns.get_or_insert_with(now_ns);
            let due = start + self.offsets[self.next];
            let now = now_ns();
            if due > now {
                let poll = POLL.as_nanos() as u64;
                if due - now > poll {
                    sleep_until_ns(now + poll);
                    return Due::Idle;
                }
                sleep_until_ns(due);
            }
        }
        self.next += 1;
        Due::Item(self.next - 1)
    }
}
