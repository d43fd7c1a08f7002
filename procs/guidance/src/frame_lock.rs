//! The disciplined loop: guidance's 100 Hz grid locked in phase to the mocap frames' arrival.
//!
//! Guidance integrates on its own grid of absolute deadlines; Motive's frames arrive on
//! Motive's. Free-running, the frame a tick uses is 0 to one period old, drifting slowly
//! through that range (about a hundred times the whole IPC path). [`FrameLock`] measures the
//! phase of the frames' arrivals (mocap's publish time, CLOCK_MONOTONIC) against the tick
//! deadlines and slews the grid, by at most `max_slew_us` per tick, until each tick starts
//! `margin_us` after the frame it uses is expected: a phase-locked loop with a proportional
//! and a small integral term (the integral takes up the rate difference of the two clocks).
//!
//! Once locked, a tick wakes `2 margin_us` before its deadline and starts as soon as its frame
//! (seen by a spin-poll within `spin_us` of its expected arrival, by its event outside that)
//! arrives (at the deadline at the latest), so the frame it uses is microseconds old, not the
//! margin. Only the deadlines move: the tick indices, and so the integration's exact dt, go on
//! as they were. A late or missing frame never delays a tick (the tick runs with the last frame, and it
//! is counted); frames absent for `lost_after_ms`, or arriving at a rate that is not the tick
//! rate (within 2 % to lock, 5 % to stay locked), put the loop back to free-running, as without
//! the lock, and it says so.
//! No I/O: the process loop (`run`) feeds it arrivals and applies its corrections to the timer.

use serde::Deserialize;

/// `[guidance.frame_lock]`: the disciplined loop.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FrameLockConfig {
    /// Lock the grid to the frames (default true; false: free-running).
    pub enabled: bool,
    /// Each tick's deadline is this long after the frame it uses is expected, us (default
    /// 2000). A locked tick starts when its frame arrives, so the margin is not the frame's
    /// age: it is how late a frame may come and still be used. On a busy 2-core host frames
    /// come up to 1-2 ms after their expected time; with 300 us about 1.5 % of the ticks ran
    /// on the frame before, with 2000 none in the same bench.
    pub margin_us: u64,
    /// The grid moves at most this much per tick, us (default 20: from the worst phase, half a
    /// period, locked in 2.5 s).
    pub max_slew_us: u64,
    /// The proportional gain of the phase correction per frame (default 0.1).
    pub gain: f64,
    /// Locked once the phase error stayed within `locked_within_us` for this many frames
    /// (default 20).
    pub lock_after_frames: u32,
    /// The phase error within which the loop counts as locked, us (default 150).
    pub locked_within_us: u64,
    /// No frame for this long: free-running, ms (default 50).
    pub lost_after_ms: u64,
    /// How a locked tick waits for its frame, us (default 0): it spin-polls the frame's
    /// service from `spin_us` before the frame's expected arrival to `spin_us` after it (where
    /// nearly every frame comes, so it is seen within microseconds), and outside that window
    /// waits blocked on the frame's event (mocap notifies after each publish; the wake-up
    /// costs an event hop, tens of microseconds) so that a late frame is still caught up to
    /// the deadline without holding a core. 0: only the event. Measured here (`perch
    /// bench`, 20 s, two runs each): 250 us took the frame's age p50 from about 70 us to
    /// 2 us and motion->setpoint p50 from about 200 to 145 us for 2 % of a core, but the
    /// spin sits where the kernel delivers the frame and more frames came too late for their
    /// tick (58 and 4 set-points from the frame before, against 0 and 18).
    pub spin_us: u64,
}

impl Default for FrameLockConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            margin_us: 2000,
            max_slew_us: 20,
            gain: 0.1,
            lock_after_frames: 20,
            locked_within_us: 150,
            lost_after_ms: 50,
            spin_us: 0,
        }
    }
}

/// Where the loop stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LockState {
    /// On its own grid: no frames, frames at another rate, or the lock disabled.
    FreeRunning = 0,
    /// Slewing towards the frames' phase.
    Locking = 1,
    /// Each tick starts the margin after its frame.
    Locked = 2,
}

impl std::fmt::Display for LockState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            LockState::FreeRunning => "free-running",
            LockState::Locking => "locking",
            LockState::Locked => "locked",
        })
    }
}

/// Frame intervals measured before the frames' rate is trusted.
const MIN_INTERVALS: u32 = 10;

/// The phase-locked loop (see the module docs).
#[derive(Debug, Clone)]
pub struct FrameLock {
    cfg: FrameLockConfig,
    period_ns: u64,
    last_arrival_ns: Option<u64>,
    /// The frames' period, measured (EMA), ns.
    frame_period_ns: f64,
    /// Frame intervals measured so far (the rate is judged after `MIN_INTERVALS`).
    intervals: u32,
    /// A new arrival since the last correction.
    fresh: bool,
    /// The phase error at the last correction: deadline minus (arrival + margin), ns.
    error_ns: i64,
    /// The integral term, ns per tick.
    integral_ns: f64,
    within: u32,
    /// Frames in a row with the phase error beyond 4 `locked_within_us`.
    outside: u32,
    state: LockState,
    late: u64,
}

impl FrameLock {
    /// A loop for a grid of period `period_ns`.
    pub fn new(cfg: &FrameLockConfig, period_ns: u64) -> Self {
        Self {
            cfg: *cfg,
            period_ns: period_ns.max(1),
            last_arrival_ns: None,
            frame_period_ns: period_ns as f64,
            intervals: 0,
            fresh: false,
            error_ns: 0,
            integral_ns: 0.0,
            within: 0,
            outside: 0,
            state: LockState::FreeRunning,
            late: 0,
        }
    }

    /// Where the loop stands.
    pub fn state(&self) -> LockState {
        self.state
    }

    /// The phase error at the last correction, ns: the tick's deadline minus the frame's
    /// expected arrival plus the margin (positive: the tick starts later than it should).
    pub fn error_ns(&self) -> i64 {
        self.error_ns
    }

    /// Ticks that ran while locked without a new frame (a late or missing frame).
    pub fn late_frames(&self) -> u64 {
        self.late
    }

    /// A new frame arrived (published by mocap) at `arrival_ns`.
    pub fn on_frame(&mut self, arrival_ns: u64) {
        if let Some(last) = self.last_arrival_ns {
            if arrival_ns <= last {
                return;
            }
            let dt = (arrival_ns - last) as f64;
            // one frame interval (a dropout's gap is not a period)
            if dt < 1.5 * self.period_ns as f64 {
                if self.intervals == 0 {
                    self.frame_period_ns = dt;
                } else {
                    self.frame_period_ns += 0.02 * (dt - self.frame_period_ns);
                }
                self.intervals = self.intervals.saturating_add(1);
            }
        }
        self.last_arrival_ns = Some(arrival_ns);
        self.fresh = true;
    }

    /// A tick ran; `new_frame`: it had a frame it had not had before.
    pub fn on_tick(&mut self, new_frame: bool) {
        if !new_frame && self.state == LockState::Locked {
            self.late += 1;
        }
    }

    /// The shift to apply to the grid before its next deadline `next_deadline_ns`, at
    /// `now_ns`, ns (negative: earlier); 0 while free-running.
    pub fn correction(&mut self, next_deadline_ns: u64, now_ns: u64) -> i64 {
        // the frames' rate against the tick's, with hysteresis: within 2 % to start locking,
        // within 5 % to stay (a loaded host delays frames and stretches the measured period by
        // a few per cent for a while; at 2 % both ways the lock flapped)
        let off_rate = (self.frame_period_ns / self.period_ns as f64 - 1.0).abs();
        let bound = if self.state == LockState::FreeRunning {
            0.02
        } else {
            0.05
        };
        let steady = self.intervals >= MIN_INTERVALS && off_rate < bound;
        let Some(arrival) = self.last_arrival_ns else {
            return 0;
        };
        let lost = now_ns.saturating_sub(arrival) > self.cfg.lost_after_ms * 1_000_000;
        if !self.cfg.enabled || lost || !steady {
            self.set(LockState::FreeRunning);
            self.integral_ns = 0.0;
            self.within = 0;
            return 0;
        }
        if self.state == LockState::FreeRunning {
            self.set(LockState::Locking);
        }
        // the phase of the deadline against the arrivals, wrapped into (-P/2, P/2]
        let p = self.period_ns as i64;
        let want = arrival as i64 + (self.cfg.margin_us * 1000) as i64;
        let mut e = (next_deadline_ns as i64 - want).rem_euclid(p);
        if e > p / 2 {
            e -= p;
        }
        self.error_ns = e;
        if !self.fresh {
            // nothing new measured: the proportional term already acted on this error
            return 0;
        }
        self.fresh = false;
        if e.unsigned_abs() <= self.cfg.locked_within_us * 1000 {
            self.within = self.within.saturating_add(1);
        } else {
            self.within = 0;
        }
        if e.unsigned_abs() > 4 * self.cfg.locked_within_us * 1000 {
            self.outside = self.outside.saturating_add(1);
        } else {
            self.outside = 0;
        }
        match self.state {
            LockState::Locking if self.within >= self.cfg.lock_after_frames => {
                self.set(LockState::Locked)
            }
            // a frame delayed by the host now and then is no lost lock: five in a row are
            LockState::Locked if self.outside >= 5 => self.set(LockState::Locking),
            _ => {}
        }
        let slew = (self.cfg.max_slew_us * 1000) as f64;
        // the integral only once locked (acquisition is the proportional term's, at the slew
        // bound), bounded to a fraction of the slew
        if self.state == LockState::Locked {
            self.integral_ns = (self.integral_ns + 0.01 * e as f64).clamp(-slew / 2.0, slew / 2.0);
        }
        let u = -(self.cfg.gain * e as f64 + self.integral_ns);
        u.clamp(-slew, slew).round() as i64
    }

    fn set(&mut self, s: LockState) {
        if s != self.state {
            tracing::info!(
                "frame lock: {} -> {s} (phase error {:.0} us, frames every {:.3} ms)",
                self.state,
                self.error_ns as f64 / 1e3,
                self.frame_period_ns / 1e6
            );
            self.state = s;
        }
    }
}
