//! The one clock of the pipeline and the absolute-deadline timer.

use std::time::Duration;

/// CLOCK_MONOTONIC now, in nanoseconds: the same clock in every process of the machine.
pub fn now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes into the timespec we own; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleeps until the absolute CLOCK_MONOTONIC time `deadline_ns` (returns at once if it passed).
pub fn sleep_until_ns(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: ts is a valid timespec; a null remainder is allowed with TIMER_ABSTIME.
        let r = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        if r != libc::EINTR {
            return;
        }
    }
}

/// One wake-up of a [`PeriodicTimer`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tick {
    /// The tick's index since the timer started (0, 1, ...), gaps when ticks were skipped.
    pub index: u64,
    /// The tick's absolute deadline, CLOCK_MONOTONIC ns.
    pub deadline_ns: u64,
    /// How late the wake-up was, ns.
    pub lateness_ns: u64,
    /// Ticks skipped before this one because the process was stalled for too long.
    pub skipped: u64,
}

/// A drift-free periodic timer on a grid of absolute deadlines (`start + k * period`), woken by
/// `clock_nanosleep(TIMER_ABSTIME)`. A late wake-up never shifts the grid. After a stall of more
/// than `max_catch_up` periods the timer jumps ahead and reports the skipped ticks instead of
/// running a burst of them.
#[derive(Debug)]
pub struct PeriodicTimer {
    period_ns: u64,
    start_ns: u64,
    next: u64,
    max_catch_up: u64,
    spin_lead_ns: u64,
}

impl PeriodicTimer {
    /// A timer whose first deadline is one period from now.
    pub fn new(period: Duration) -> Self {
        Self::starting_at(now_ns(), period)
    }
    /// A timer whose tick 0 is at `start_ns + period`.
    pub fn starting_at(start_ns: u64, period: Duration) -> Self {
        let period_ns = (period.as_nanos() as u64).max(1);
        Self {
            period_ns,
            start_ns: start_ns + period_ns,
            next: 0,
            max_catch_up: 10,
            spin_lead_ns: 0,
        }
    }
    /// Wakes `lead` before each deadline and spins to it (see [`crate::RtConfig::poll_lead_us`]).
    pub fn with_spin_lead(mut self, lead: Duration) -> Self {
        self.spin_lead_ns = (lead.as_nanos() as u64).min(self.period_ns / 2);
        self
    }
    /// The period, ns.
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }
    /// The deadline of the next tick.
    pub fn next_deadline_ns(&self) -> u64 {
        self.start_ns + self.next * self.period_ns
    }
    /// Moves the grid by `delta_ns` (negative: earlier) from the next tick on, as a
    /// disciplined loop slews its phase. The tick indices go on as they were (an integration on
    /// them keeps its exact dt); the next deadline never moves into the past, nor closer to
    /// the previous one than half a period.
    pub fn shift(&mut self, delta_ns: i64) {
        let next = self.next_deadline_ns();
        let floor = (next.saturating_sub(self.period_ns / 2)).max(now_ns());
        let want = next.saturating_add_signed(delta_ns).max(floor);
        let applied = want as i128 - next as i128;
        self.start_ns = (self.start_ns as i128 + applied).max(0) as u64;
    }
    /// Sleeps until the next deadline and returns the tick.
    pub fn wait(&mut self) -> Tick {
        self.wait_then(|_| ())
    }
    /// Like [`wait`](Self::wait), but runs `early(index)` for the coming tick as soon as the
    /// timer wakes, `lead` before the deadline, then spins to the deadline. Work that needs no
    /// fresh input (reading slow inputs, housekeeping) so stays off the path from the deadline
    /// to the tick's output. With no spin lead, `early` runs after the wake-up. Should `early`
    /// outlast the lead, the tick is late by the difference and says so in `lateness_ns`.
    pub fn wait_then(&mut self, early: impl FnOnce(u64)) -> Tick {
        self.wait_then_blocking(early, |deadline| {
            spin_until(|| None::<()>, deadline);
        })
    }
    /// Like [`wait_then`](Self::wait_then), but the lead's wait to the deadline is
    /// `block(deadline_ns)`, which returns when the tick may start: when its input arrived
    /// (the tick starts there, [`Tick::lateness_ns`] 0), at the deadline at the latest. A
    /// blocking wait (an event's socket) instead of a spin leaves the CPU to the input's
    /// producer. `block` runs only in the spin lead; with none the timer sleeps to the deadline.
    pub fn wait_then_blocking(&mut self, early: impl FnOnce(u64), block: impl FnOnce(u64)) -> Tick {
        let mut skipped = 0;
        let now = now_ns();
        let deadline = self.next_deadline_ns();
        if now > deadline + self.max_catch_up * self.period_ns {
            let behind = (now - deadline) / self.period_ns;
            skipped = behind;
            self.next += behind;
        }
        let deadline = self.next_deadline_ns();
        if self.spin_lead_ns > 0 {
            sleep_until_ns(deadline - self.spin_lead_ns);
            early(self.next);
            block(deadline);
        } else {
            sleep_until_ns(deadline);
            early(self.next);
        }
        let woke = now_ns();
        let tick = Tick {
            index: self.next,
            // a tick that started early (its input ready) starts there
            deadline_ns: deadline.min(woke),
            lateness_ns: woke.saturating_sub(deadline),
            skipped,
        };
        self.next += 1;
        tick
    }
}

/// Spin-polls `poll` until it returns a value or CLOCK_MONOTONIC passes `until_ns`. Yields the
/// CPU every few microseconds so that a spinning process never keeps a real-time loop off a core.
pub fn spin_until<T>(mut poll: impl FnMut() -> Option<T>, until_ns: u64) -> Option<T> {
    let mut last_yield = now_ns();
    loop {
        if let Some(v) = poll() {
            return Some(v);
        }
        let now = now_ns();
        if now >= until_ns {
            return None;
        }
        if now - last_yield > 5_000 {
            std::thread::yield_now();
            last_yield = now;
        } else {
            std::hint::spin_loop();
        }
    }
}
