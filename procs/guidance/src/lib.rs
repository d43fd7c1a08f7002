//! # perch-guidance: the time-optimal landing reference of the paper, at 100 Hz
//!
//! Implements sections 3-5 of Giuri et al., *Air-to-air automatic landing for multirotor UAVs*:
//! the two time-optimal laws on the relative vertical motion of the follower above the hovering
//! target, **bang-bang** (eq. 11) and **bang-zero-bang** (eqs. 13-16), integrated at `dt = 10 ms`
//! (eqs. 17-21), and the setpoints of both vehicles (eqs. 19, 22-26) published at 50 Hz.
//! Names are the paper's: `z_r = D_t - D_f >= 0`, `dz_r`, `u = ddz_r^o`, `dec < 0`, `acc > 0`,
//! `vmax`.
//!
//! - The laws ([`BangBang`], [`BangZeroBang`], [`AnyLaw`]): pure, with the switching curves derived properly (the paper's eq. 11
//!   omits the braking magnitude, eqs. 15-16 have garbled signs) and a discrete-time
//!   implementation that brakes on the integrator's own braking curve, so it never chatters and
//!   lands on `z_r^o = 0` without overshoot. The derivations are in the docs of [`Law`].
//! - [`Guidance`]: the state machine, pure and deterministic (the same frames, verdicts and ticks
//!   give bit-identical setpoints).
//! - [`run`]: the process loop (iceoryx2 in and out, the drift-free 100 Hz timer, stats), and
//!   at 1 Hz the speeds it may command and the contact geometry ([`facts`]) on
//!   `guidance/facts` for `perch preflight`.
//!
//! ## Phases ([`Guidance`])
//! `Idle` (valid setpoints holding each vehicle where it was at idle entry, so the link can
//! stream before OFFBOARD) → on an operator `Start`, once both vehicles report `armed` and
//! `FlightState::Flying`: `Positioning` (the target ramps to `target_hover_ned`; the follower
//! climbs at its own N, E to `z0_m` above the platform, then moves above the target; straight,
//! speed- and acceleration-limited ramps with feed-forward) → `Ready` (both within
//! `position_tolerance_m` / `speed_tolerance_mps` for `settle_s`) → `Land{law}` (refused with
//! [`LandRefused::NotReady`] otherwise) → `Landing` ⇄ `Hold` (a Hold verdict or an operator
//! Hold: the law's own stop, jerk-limited for the jerk-limited law; Safe / Resume resumes) →
//! `Touchdown` (mocap: the gear-to-platform gap within `contact_tolerance_m`, `|dz_r|` below
//! `contact_speed_mps`, for `contact_frames` frames; or the follower's landed state after it was
//! seen in the air; the follower is then pressed `press_m` down) → `Landed` (the follower
//! reported disarmed). `Abort` (verdict or operator) ramps the follower to
//! `abort_separation_m` above the platform and holds, latched until a `Start` or `Land`, which
//! re-position (a Land then lands once ready). `Start` after `Landed` re-positions for the next
//! law. With `autostart` (off by default; for plumbing tests and replays) a landing starts from the first frames with both
//! bodies tracked, as before. Every touchdown logs a [`LandingReport`].
//!
//! ## A carrier in motion (`[guidance.carrier]`, beyond the paper)
//! The paper's carrier hovers (eqs. 22-24) and it names the horizontal synchronisation as future
//! work. With `path = "line"` or `"circle"` ([`CarrierConfig`]) the carrier sets off along its
//! path once the pair is Ready, with the path's velocity and acceleration as feed-forward; the
//! follower keeps station over it and lands on it, its N, E set-point the carrier's measured
//! position predicted over the filter's lag, the frame's age and `predict_ms`, with the path's
//! velocity and acceleration (and each vehicle's drag) fed forward and an integral on the
//! measured offset along and across the path; the vertical law runs unchanged in the carrier's
//! frame. A Land on a line waits for a leg long enough; a hold stops the carrier on its path;
//! guidance's abort climbs up and back along it. The decisions are in `guidance/path.rs`.
//! (A guidance that restarts mid-flight takes over a landing on a moving carrier as a new
//! positioning: the path's clock is not in safety's verdict.)
//!
//! ## A guidance process that restarts mid-flight ([`Guidance::take_over`])
//! A guidance that starts (`perch up` restarting it after a crash, `perch swap`) publishes
//! nothing for up to `take_over_wait_ms` (300) while it learns safety's verdict, the vehicles'
//! status and a frame. Safety holds the vehicles meanwhile, and its verdict carries the phase and
//! law of the last setpoint it saw (`Verdict::guidance_phase`, `guidance_law`). When safety is
//! holding because guidance went silent (not aborted, no other guidance publishing) and both
//! vehicles fly in OFFBOARD, the new guidance takes over: a landing (Landing, Hold, Touchdown)
//! resumes with the interrupted landing's law from the measured `z_r`, `dz_r` (eqs. 20-21), no
//! operator request needed; positioning (Positioning, Ready) starts again and waits in Ready
//! for the operator's Land. Otherwise it starts idle and logs why ([`NoTakeOver`]). Decision:
//! the evidence is safety's verdict, not the operator service's history (the CLI that sent
//! `land` has exited and its sample with it), and a stale operator request is still never
//! acted on.
//!
//! ## Resuming after a hold
//! When a hold ends, the reference restarts from the measured gap and its filtered rate (eqs.
//! 20-21), not from where the law's own stop left it: during a hold the vehicles fly safety's
//! hold, so the follower is not where the frozen reference is (the safety campaign: a
//! jerk-limited stop from 0.8 m/s runs on 0.27 m; resuming from it stepped the follower's
//! set-point 0.37 m toward the platform while it was still off-centre after a gust).
//!
//! ## Decisions
//! - `z_r` is gear to platform: `D_t - D_f - platform_height_m - gear_offset_m`, so
//!   `z_r^o = 0` is contact and `z_r(t_0) = z0_m` is the paper's start gap.
//! - `reference_target = "measured"` by default (see [`GuidanceConfig::reference_target`]).
//! - `type_mask` 2552 stays the default for bang-bang and bang-zero-bang (the paper flew position
//!   only; bang-bang's acceleration feed-forward steps by 2.6 m/s²); the jerk-limited law sends
//!   2048 (`jerk_limited.type_mask`); the other phases send 2048 with their ramps' feed-forward.
//! - A landing from Ready starts from the follower's set-point (no jump), not from the
//!   measurement; autostart keeps eqs. 20-21 (measured).
//! - Jerk-limited defaults: J 2 m/s³, acc_down 1, acc_up 1 m/s², vmax 0.8 m/s, touchdown speed
//!   0.03 m/s: from 1.5 m at rest the reference lands in 3.14 s at -0.03 m/s (PX4's defaults allow
//!   3 m/s² down, 4 up, 1.5 m/s down: a wide tracking margin with feed-forward).
//!
//! ## Setpoints (every `setpoint_every`-th tick of the grid: tick index % N == 0)
//! - target: `target_hover_ned` (eqs. 22-24), zero feed-forward;
//! - follower: N, E = the target's measured N, E (eqs. 25-26), `D_f^o = D_t^o - z_r^o` (eq. 19,
//!   with `D_t^o` the target's set-point, as the paper), velocity feed-forward `(0, 0, -dz_r^o)` and
//!   acceleration `(0, 0, -u)` (NED, eq. 6), used or not according to `type_mask`;
//! - `tick_ns` = the tick's absolute deadline, `frame_seq` / `frame_capture_ns` of the last
//!   accepted frame, the phase, the law and the reference `(z_r, dz_r, u)`.
//!
//! ## Decisions
//! - Discrete landing: with eqs. 17-18 `z` and `dz` cannot reach 0 on the same tick (the position
//!   step uses the new speed); the last step lands `z` at 0 with a speed below `b·dt`
//!   (0.025 m/s for bang-bang, 0.001 m/s for bang-zero-bang with Table 1), reported as
//!   [`RefState::touchdown_dz_r`], and the state becomes `(0, 0, 0)`.
//! - Bang-zero-bang's speed bound applies to the closing speed (`dz_r^o >= -vmax`); a start that
//!   separates faster than `vmax` is brought down by the closing bang itself.
//! - A start closing faster than `vmax` is braked at `-dec` to `vmax` first; a start from which
//!   even a full brake cannot stop in time brakes all the way and touches down as slowly as the
//!   bounds allow (the bounds are never exceeded).
//! - Skipped ticks (a stall of more than 10 periods) are integrated too, so the reference stays on
//!   the time grid; the setpoint cadence follows the tick index, so consecutive setpoints are
//!   always a multiple of `setpoint_every` periods apart.
//! - The follower's N, E come from the last frame in which the target was tracked.
//! - A frame with NaN or infinite numbers is rejected and counted; a verdict whose state is not a
//!   [`perch_ipc::SafetyState`] too. Until a verdict arrives, guidance assumes Safe (safety gates
//!   every setpoint anyway); the last verdict stays in force if safety goes silent (the link then
//!   holds on its own).
//! - An operator's `Land` request (`perch/v1/<ns>/operator/request`) starts a landing from Idle
//!   or after an Abort, with the law it names; requests made before the process started (the
//!   service's history) are ignored. Hold, resume and abort reach guidance through safety's
//!   verdict.
//! - Eq. 19 uses the target's *set-point* `D_t^o`, as the paper: the follower's set-point carries
//!   no mocap noise, but a target that hovers off its set-point offsets the touchdown by as much.
//!
//! ## Example
//! ```
//! use perch_guidance::{BangBang, Bounds, Law, RefState};
//! let law = BangBang { bounds: Bounds { dec: -2.5, acc: 0.1 } }; // Table 1
//! let mut s = RefState::initial(1.5, 0.0); // eqs. 20-21: at rest 1.5 m above the target
//! let mut ticks = 0;
//! while !s.landed {
//!     let u = law.step(&mut s, 0.01);
//!     assert!((-0.1..=2.5).contains(&u) && s.z_r >= 0.0);
//!     ticks += 1;
//! }
//! // the continuous-time optimum is sqrt(2 z0 (a + b) / (a b)) = 5.59 s
//! assert!((ticks as f64 * 0.01 - 5.586).abs() < 0.02);
//! assert!(s.touchdown_dz_r.abs() < 2.5 * 0.01);
//! ```

mod any_law;
mod carrier;
mod config;
mod facts;
mod frame_lock;
mod guidance;
mod jerk;
mod laws;
mod run;

pub use any_law::AnyLaw;
pub use carrier::{CarrierConfig, PathKind, PathPoint};
pub use config::{
    BangBangConfig, BangZeroBangConfig, DampingConfig, GuidanceConfig, InvalidConfig,
    JerkLimitedConfig, LoadConfigError, PositioningConfig, ReferenceTarget, TerminalConfig,
    TouchdownConfig, WakeConfig, SECTION,
};
pub use facts::{facts, FactsOutlet, FACTS_PERIOD_NS};
pub use frame_lock::{FrameLock, FrameLockConfig, LockState};
pub use guidance::{Guidance, GuidanceCounters, LandRefused, LandingReport, NoTakeOver, TakeOver};
pub use jerk::{integrate, velocity_change, JerkLimited, JerkLimits, Phase as JerkPhase, Profile};
pub use laws::{
    bang_bang_continuous, bang_bang_peak_speed, bang_zero_bang_continuous, curve_velocity,
    discrete_stopping_distance, predicted_rest_position, stopping_distance, BangBang, BangZeroBang,
    Bounds, Law, RefState, TOUCHDOWN_EPS,
};
pub use run::{run, RunError, RunSummary, PROCESS};
