//! # perch-safety: the safety supervisor between guidance and the link
//!
//! Every guidance setpoint passes through here before the link may send it. The
//! [`Supervisor`] holds the latest mocap frame, the latest setpoint and the operator's requests,
//! and each [`Supervisor::evaluate`] runs every check and gives a [`Decision`]: a
//! [`perch_ipc::Verdict`] (Safe, Hold or Abort, the [`perch_ipc::reason`] bits, the cone figures
//! H_tf, H_b(z_r), z_r and the input ages) and the [`perch_ipc::Command`] the link may send. The
//! supervisor and its checks are pure (no I/O, no clock: every call takes `now_ns`); [`run`] is
//! the process around them (iceoryx2 in and out), and `src/main.rs` only parses the command line.
//!
//! Names follow the paper (Giuri et al., section 5): z_r = D_t - D_f (follower above target),
//! H_tf the horizontal target-follower distance (eq. 27), H_b(z_r) = m z_r + q the cone bound
//! (eq. 28), safe iff H_tf < H_b (eq. 29).
//!
//! ```
//! use perch_ipc::{MocapFrame, Setpoint, SafetyState, CommandSource, BodyPose, Phase};
//! use perch_safety::{SafetyConfig, Supervisor};
//!
//! let mut sup = Supervisor::new(&SafetyConfig::default()).unwrap();
//! let now = 10_000_000_000;
//! let body = |d: f64| BodyPose { position: [0.0, 0.0, d], quat_wxyz: [1.0, 0.0, 0.0, 0.0],
//!                                valid: 1, ..Default::default() };
//! // the target hovers at D = -1.5, the follower 1 m above it, straight over it
//! sup.on_frame(MocapFrame { seq: 1, capture_ns: now - 5_000_000,
//!                           bodies: [body(-1.5), body(-2.5)], ..Default::default() }, now);
//! let mut sp = Setpoint { seq: 7, tick_ns: now - 2_000_000, publish_ns: now - 1_000_000,
//!                         phase: Phase::Landing as u8, ..Default::default() };
//! sp.vehicles[0].position = [0.0, 0.0, -1.5];
//! sp.vehicles[1].position = [0.0, 0.0, -2.5];
//! for v in &mut sp.vehicles { v.valid = 1; v.type_mask = 2552; }
//! sp.reference.z_r = 1.0;
//! sup.on_setpoint(sp, now);
//!
//! let d = sup.evaluate(now);
//! assert_eq!(d.verdict.state, SafetyState::Safe as u8);
//! assert!((d.verdict.h_b - 0.6).abs() < 1e-12); // 0.5 * 1.0 + 0.1
//! let cmd = d.command.unwrap();
//! assert_eq!(cmd.source, CommandSource::Guidance as u8);
//! assert_eq!(cmd.vehicles, sp.vehicles); // approved unchanged
//!
//! // guidance falls silent: 26 ms after its last setpoint safety holds by itself
//! let d = sup.evaluate(sp.publish_ns + 26_000_000);
//! assert_eq!(d.verdict.state, SafetyState::Hold as u8);
//! assert_eq!(d.command.unwrap().source, CommandSource::SafetyHold as u8);
//! ```
//!
//! ## The checks (reason bit in brackets)
//! - cone (`cone`): eqs. 27-29 on the measured positions, H_b evaluated on the gap z_r -
//!   `contact_z_r_m` (the paper's z_r is 0 at contact; on the origins' z_r the arena's 0.17 m
//!   contact offset let the cone allow 0.185 m at touchdown, past the platform's 0.17 m edge:
//!   two off-platform touchdowns in the campaign), enforced in the setpoint phases of
//!   `cone_phases` (default landing, hold, touchdown: the descent, where the paper applies it;
//!   in the other phases the follower is still being positioned and H_tf, H_b are only
//!   reported). Hysteresis: leaving the cone is exactly eq. 29 (H_tf >= H_b), re-entering needs
//!   H_tf < H_b - `cone_margin_m` (default 2 cm, a few times the mocap noise, well below q).
//!   Without usable mocap the cone keeps its last outcome.
//! - mocap: no frame yet or older than `frame_stale_ms` from its capture time (`mocap-stale`;
//!   capture 0 falls back to the receive, then publish time), a body not tracked
//!   (`mocap-invalid`), NaN/inf (`mocap-nonfinite`).
//! - guidance: no setpoint younger than `setpoint_deadline_ms`, counted from the setpoint's own
//!   publish time so a stale sample (e.g. iceoryx2 history after a restart) is silent too
//!   (`guidance-silent`); NaN/inf (`setpoint-nonfinite`); velocity or acceleration feed-forward
//!   norm over `max_velocity_mps` / `max_accel_mps2`, checked whatever the type_mask
//!   (`setpoint-limits`); z_r^o < 0 (`below-target`, eq. 2); a vehicle not marked valid or a
//!   bad phase byte (`setpoint-invalid`).
//! - mocap, frozen: a tracked body whose pose is bit-identical for longer than
//!   `frozen_ms` (default 50; Motive's noise never repeats a live body) (`mocap-frozen`); jumps:
//!   a step from the body's last plausible position beyond `jump_speed_mps * dt +
//!   jump_margin_m` (15 m/s, 5 cm) (`mocap-jump`). The reference is the last *plausible*
//!   position, so a mis-identified body stays flagged until the allowance, growing with time,
//!   covers it. A frozen or jumping pose is never used to anchor or steer a hold. See
//!   [`MocapTrack`].
//! - geofence: a valid vehicle's setpoint outside `[geofence_min_ned + margin,
//!   geofence_max_ned - margin]` on any axis (`geofence`; defaults [-5,-5,-5]..[5,5,0.5] minus
//!   0.2 m: the floor D = 0 is inside).
//! - vehicles (`link/vehicles`): a vehicle in flight (armed, or FlightState Flying) whose
//!   heartbeat is lost (`vehicle-link`, detail `heartbeat-lost`); a vehicle that left OFFBOARD
//!   on its own (`vehicle-failsafe`, detail `failsafe`); in the phases of
//!   `vehicle_mode_phases` (landing, hold) the follower not armed (`vehicle-mode`, detail
//!   `follower-not-armed`) or not in OFFBOARD, PX4 main mode 6 in bits 16-23 of custom_mode
//!   (`vehicle-mode`, detail `follower-not-offboard`). Not checked: a vehicle the link never
//!   heard (heartbeats = 0: a pipeline without vehicles), and any vehicle before the flight
//!   (phase idle or no setpoint yet, and not armed).
//! - geometry (measured, from a usable frame), in the phases of `geometry_phases`
//!   (positioning, ready, landing, hold) and only with the follower over or under the target
//!   (H_tf < `geometry_radius_m`, 1 m), with z_c = z_r - `contact_z_r_m` the gap: the follower
//!   below the target, z_c < -`below_target_tolerance_m` (0.1 m; `below-target`, detail
//!   `follower-below-target`); near contact, z_c < `touchdown_zone_m` (0.25 m), the separation
//!   closing faster than `touchdown_speed_mps` (1 m/s), measured dz_r = dD_t - dD_f from
//!   mocap's velocities low-pass filtered over `closing_filter_s` (30 ms: one frame's marker
//!   noise is not a fall) (`closing-speed`, detail `closing-fast`).
//! - operator: Hold (`operator-hold`) until Resume; Abort (`operator-abort`).
//! - escalation: an Abort escalated from a Hold carries the hold's reasons plus `escalated`.
//!
//! Every check has its own bit in the contract's [`perch_ipc::reason`] (bits 12-18 added in
//! the older bits unchanged), so `perch status`, `perch echo` and `perch top` name it.
//! [`detail`] keeps the two distinctions the contract merges (not armed vs not in OFFBOARD;
//! the measured follower below the target vs a commanded z_r^o < 0) for the log and the tests;
//! [`detail::contract_bits`] is the map.
//!
//! Decisions: the geometry checks skip idle (both stand on the floor, the carrier's
//! origin higher than the lander's), touchdown and landed (the follower rests on the platform)
//! and the follower beside the target (positioning climbs it there), so a normal flight is
//! never held by them. Safety does not check the age of the vehicle status itself: a dead link
//! sends nothing anyway.
//!
//! Limits are strict: a value equal to its limit passes (an age of exactly the deadline, a
//! velocity of exactly the maximum, z_r^o = 0).
//!
//! ## States and commands
//! - **Safe** (no reason): the guidance setpoint, unchanged (source guidance, `origin_ns` = the
//!   setpoint's `tick_ns`, `setpoint_seq` its seq). It becomes the "last approved" setpoint.
//! - **Hold** (any reason; recoverable, Safe again as soon as every reason clears): a hold made by
//!   safety, position only (type_mask 2552, zero feed-forward, source safety-hold, `origin_ns` =
//!   now, phase hold). The target holds its last approved position setpoint (else its last
//!   tracked position). The follower holds its relative position: straight above the measured
//!   target (N_t, E_t, eqs. 25-26) at D_t - z_r_hold. z_r_hold is the measured D_t - D_f of the
//!   last plausible poses (else D_t^o - D_f^o of the last approved setpoint), never less than
//!   `contact_z_r_m`: a hold never presses into the platform. (D_t^o - D_f^o alone would not do:
//!   the campaign showed it 7-10 cm into the platform, since the carrier sags under the
//!   downwash below its hover setpoint while the follower's setpoint follows the measured
//!   carrier, and the laws fly on feed-forward.) While the target is not
//!   tracked (stale, invalid, NaN, frozen) the follower holds where it was last plausibly
//!   measured (else its last approved position). (Not the approved position first; the
//!   campaign shows why: a position-only bang-bang landing lags its reference
//!   by up to 0.45 m, and with every pose frozen PX4's estimate froze too, so the follower flew
//!   blind to the set-point below it and hit the carrier at 1.3 m/s.) What the hold is anchored to is captured once, when the hold begins, and kept
//!   until Safe again, so a hold never chases its own measurement.
//! - **Abort** (operator, or escalated): the target holds as in a hold; the follower climbs
//!   straight above the target's last good position to `abort_separation_m` (default 1.5 m)
//!   above it, never descending below where it was when the abort began. Not recoverable in
//!   this landing: latched until an operator Start or Land (the commands of a new landing) or
//!   a restart of the process; Resume clears only an operator hold. A restarted safety
//!   sees the last operator request again when its publisher is still alive (iceoryx2 history
//!   1), so an abort then survives the restart: the safe side.
//! - **At once**: a reason of `abort_reasons` (default `vehicle-failsafe`, `vehicle-link`) in
//!   a phase of `escalation_phases` aborts without a hold first: a vehicle that left OFFBOARD on
//!   its own flies PX4's failsafe, the link never takes it back, so the landing cannot go on;
//!   a vehicle whose link is lost (no heartbeat for `heartbeat_timeout_ms`) gets nothing the
//!   ground station sends and is in PX4's offboard-loss failsafe by then (COM_OF_LOSS_T 1 s).
//! - **Escalation**: a Hold with any reason other than `operator-hold` (an operator's hold waits
//!   for the operator), in a phase of `escalation_phases` (all but idle and landed), lasting
//!   longer than `hold_escalation_ms` (10 s; 0 = never) becomes an Abort that keeps the hold's
//!   reasons on the verdict plus `escalated` (logged as such, with the time held).
//!   The count restarts at every Safe and at the clearing of an abort.
//! - Never a non-finite command: when nothing finite is known (no approved setpoint and no
//!   tracked pose, e.g. at start-up), there is no command at all, and it is counted
//!   (`no-command`) and logged once per episode. Every state change, and every change of reasons,
//!   is logged with the reasons and the figures (H_tf, H_b, z_r, input ages).
//!
//! ## The process ([`run`])
//! Event-driven on one WaitSet: the setpoint listener is attached with a deadline of
//! `setpoint_deadline_ms`, the frame and operator listeners as notifications. A setpoint is
//! evaluated and answered at once: the command first (the latency path), then the verdict. A
//! missed deadline (guidance silent) is answered at once by a Hold verdict and a hold command.
//! The iceoryx2 0.10 deadline does re-fire while the listener stays silent (its deadline queue is
//! a grid of `deadline` periods from the last event), but at the deadline's period (25 ms), not the
//! setpoint cadence; so after the first hold the loop keeps its own absolute grid of
//! `setpoint_period_ms` (20 ms) as the WaitSet timeout and sends one hold per slot while
//! guidance stays silent (no extra wake-ups while guidance is healthy, unlike an
//! `attach_interval`). The epoll behind the WaitSet rounds timeouts up to whole milliseconds,
//! which would settle every slot ~1 ms late; so the loop waits whole milliseconds on the WaitSet
//! and sleeps the sub-millisecond rest before a slot with an absolute `clock_nanosleep` (inputs
//! arriving in that last millisecond wait for it; this only happens while guidance is silent).
//! Frames and vehicle statuses only update the supervisor. Operator requests are
//! applied and answered at once, so an abort does not wait for the next setpoint.
//!
//! Figures on `safety/stats` at 1 Hz: `gate` (setpoint publish to command publish),
//! `hold-reaction` (from the missed setpoint's due time, i.e. the last setpoint's publish time +
//! `setpoint_period_ms`, to the first hold command of each silence), `hold-wake` (lateness of
//! the hold slots; missed = slots skipped). Counters: `commands` (all), `holds` and `aborts` (the
//! commands made by safety), `state-changes`, `no-command`, `operator-rejected`,
//! `publish-errors`, `receive-errors`.
//!
//! ## The randomized campaign (`sim/flight/tests/campaign.rs`)
//! Whole landings in the arena as a library ([`perch_flight`](../perch_flight/index.html):
//! arena, guidance, this supervisor gating every setpoint as the process does, stand-ins for
//! mocap and the link, whose vision is the published frames, so mocap faults reach PX4's
//! estimator as in the lab). One fault per landing, kinds in turn, parameters and law
//! (bang-bang, bang-zero-bang, jerk-limited) from a seeded stream, the fault starting when the
//! true gap above the platform first drops below a drawn height (0.35-1.1 m): a lateral gust on
//! the follower (0.6-1.0 of its weight for 0.6-1.0 s, at 0.3-0.8 m), a mocap dropout
//! (50-500 ms), a body untracked or NaN (50-250 ms), frozen frames (0.6-2 s), the link cut
//! (1.5-3 s: no command, no vision, no heartbeat), guidance paused (0.1-2 s) or stopped for
//! good. An independent checker reads every command that reached the vehicles against the
//! arena's truth at that instant (finite, inside the geofence and the limits, z_r^o >= 0, a
//! guidance setpoint in landing/hold/touchdown only inside the cone on the true positions with
//! 1 cm for noise, safety's own commands never below contact) and watches for crashes (a
//! touchdown off the platform or faster than `touchdown_speed_mps`, a vehicle meeting the
//! floor faster than 1 m/s). Crashes after PX4 took a vehicle over (its failsafe: no longer
//! in OFFBOARD, nothing the ground sends is flown) are counted apart.
//!
//! `PERCH_LONG=1 cargo test --release -p perch-flight --test campaign -- --nocapture`
//! (120 landings, 3-6 s wall; the default run flies 20 in about 1 s):
//!
//! | fault | landings | landed | held-then-landed | aborted | other | PX4 failsafe (crashed) | detection p50 / p99 / max (ms) |
//! |---|---|---|---|---|---|---|---|
//! | none | 14 | 9 | 5 | 0 | 0 | 0 (0) | - |
//! | gust | 14 | 0 | 14 | 0 | 0 | 0 (0) | 320 / 430 / 430 |
//! | dropout | 14 | 1 | 5 | 8 | 0 | 8 (2) | 110 / 110 / 110 |
//! | tracking lost | 13 | 0 | 13 | 0 | 0 | 0 (0) | 10 / 10 / 10 |
//! | NaN | 13 | 0 | 13 | 0 | 0 | 0 (0) | 10 / 10 / 10 |
//! | frozen | 13 | 0 | 13 | 0 | 0 | 0 (0) | 60 / 60 / 60 |
//! | link cut | 13 | 0 | 0 | 13 | 0 | 13 (2) | 2330 / 2940 / 2940 |
//! | guidance paused | 13 | 0 | 13 | 0 | 0 | 0 (0) | 20 / 30 / 30 |
//! | guidance stopped | 13 | 0 | 0 | 13 | 0 | 0 (0) | 30 / 30 / 30 |
//! | all | 120 | 10 | 76 | 34 | 0 | 21 (4) | |
//!
//! Unsafe commands 0, crashes under ground control 0 (asserted). Detection is fault start to
//! the first verdict carrying the fault's reason, on the 10 ms tick of the library (the
//! process evaluates on each setpoint): the gust's includes the push out of the cone; a dropout
//! is seen when the frame turns stale (100 ms); frozen after `frozen_ms` (50) + a frame; the
//! link cut only when the link is back (no heartbeat timeout within a 3 s cut) and reports
//! the vehicles left OFFBOARD. Expected outcomes (asserted; within 20 ms of a threshold either
//! side is accepted): no fault lands (a third are held by the cone near the carrier and land);
//! a gust holds on the cone, then lands; a dropout under the stale limit is not a fault, up
//! to PX4's vision timeout (EKF2_EV_TIMEOUT, 0.3 s in the arena) it holds then lands, beyond
//! it PX4 loses its position and descends, the follower leaves OFFBOARD and safety aborts
//! (`vehicle-failsafe`); tracking lost, NaN, frozen and a guidance pause hold then land; the
//! link cut aborts (`vehicle-failsafe`); guidance stopped holds and escalates to abort after
//! 10 s.
//!
//! What the campaign changed here (each was a failure of its first run): holds anchored to
//! the measured relative position, never below contact (3 holds 7-10 cm into the platform);
//! the cone on the gap above contact (2 touchdowns 0.173 m off centre, past the platform's
//! 0.17 m edge, that the origins' cone allowed); `frozen_ms` 500 -> 50 (4 of 13 frozen
//! landings touched down at 1.4-1.7 m/s); `vehicle-failsafe` aborts at once.
//!
//! Not safety's to fix, reported: 2 of the 13 link cuts and 2 of the 8 long dropouts end
//! "off the platform" after PX4's failsafe took over: the arena's PX4 loses its position 0.3 s
//! after the last vision and both vehicles Descend level with no horizontal control, so the
//! stacked pair comes down together and the follower can slide off the carrier's platform.
//! Nothing the ground station sends is flown then; the remedy is in the vehicles' failsafe
//! (PX4 dead-reckons for up to EKF2_NOAID_TOUT, 5 s, where the arena gives 0.3 s; the
//! carrier's failsafe action), not in the ground station. (The campaign first showed all 13
//! link cuts crashing: the arena's land detector read the frozen estimate as "still" during
//! Descend and cut the thrust in the air; it now uses the height aid then, tested in
//! `perch-arena`'s `vision_loss_is_a_failsafe_descent`.)

mod checks;
mod config;
mod process;
mod supervisor;
mod track;

pub use checks::{
    age_ns, cone_figures, cone_outside, detail, frame_time_ns, geofence_details, geometry_details,
    h_b, h_tf, is_offboard, measured_dz_r, mocap_reasons, setpoint_reasons, setpoint_time_ns,
    vehicle_details, yaw_of, z_r, Limits, SETPOINT_INVALID,
};
pub use config::{InvalidValue, LoadError, SafetyConfig};
pub use process::{run, Counters, RunError};
pub use supervisor::{
    passthrough, Change, Decision, Measures, OperatorError, Supervisor, TYPE_MASK_POSITION,
};
pub use track::MocapTrack;
