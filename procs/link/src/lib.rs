//! # perch-link: MAVLink 2 to the two PX4 vehicles
//!
//! The link is the only process that talks to the vehicles. Per vehicle it keeps one MAVLink 2
//! connection (rust-mavlink 0.21, dialect `common`) and:
//! - sends the ground station's HEARTBEAT at 1 Hz (type GCS, autopilot INVALID, no mode flags,
//!   state ACTIVE);
//! - for every approved [`perch_ipc::Command`] (`safety/command`) sends
//!   SET_POSITION_TARGET_LOCAL_NED to each vehicle whose setpoint is valid: addressed to the
//!   vehicle's system and component, `MAV_FRAME_LOCAL_NED`, the command's type mask (2552:
//!   position only, as the paper flew; 2048: with velocity and acceleration feed-forward),
//!   `time_boot_ms` since the link started;
//! - for every [`perch_ipc::MocapFrame`] (`mocap/frame`), or every `vision_every`-th, sends the
//!   vehicle's own body as VISION_POSITION_ESTIMATE (NED position, roll/pitch/yaw from the
//!   quaternion, `usec` = capture time) or as ODOMETRY (`vision_message = "odometry"`: frame
//!   LOCAL_FRD, child BODY_FRD, estimator type VISION, quaternion), with the pose covariance
//!   from the mocap's mean marker error;
//! - signs every frame it sends with the link's MAVLink 2 key when one is configured, verifies
//!   signed frames, and with `require_signed` refuses unsigned ones (see "Signing" below);
//! - when approved commands stop for `command_timeout_ms`, repeats the last approved position
//!   with zero feed-forward (type mask 2552) at 50 Hz: a **link hold**, reported in
//!   [`perch_ipc::VehicleState::link_hold`], counted and logged once;
//! - receives in one thread per connection: HEARTBEAT (armed, custom mode, base mode, system
//!   status), EXTENDED_SYS_STATE (landed state), STATUSTEXT (logged); everything from a system id
//!   other than the vehicle's is dropped and counted;
//! - publishes [`perch_ipc::VehicleStatus`] (`link/vehicles`) at 10 Hz and on every change, and
//!   its [`perch_ipc::ProcessStats`] (`link/stats`) at 1 Hz;
//! - runs PX4's **offboard protocol** per vehicle ([`Flight`], published as
//!   [`perch_ipc::VehicleState::flight`]) on the operator's Start and Stop
//!   (`operator/request`): stream, OFFBOARD, arm, fly; disarm the follower after touchdown;
//!   land both on Stop (see the module `offboard` and the decisions below);
//! - asks each vehicle for EXTENDED_SYS_STATE and LOCAL_POSITION_NED at set rates
//!   (MAV_CMD_SET_MESSAGE_INTERVAL) once its heartbeat is seen, and again when it comes back;
//! - reads the PX4 parameters `perch preflight` checks (PARAM_REQUEST_READ after the first
//!   heartbeat, again when unanswered after 1 s or older than 10 s; PX4's bytewise integers
//!   decoded) and publishes `link/preflight` at 2 Hz with them, each vehicle's configured
//!   system id, the autopilot, heartbeats from other system ids, LOCAL_POSITION_NED and the
//!   TIMESYNC round trips (module `preflight`:
//!   the link owns the vehicles' endpoints, so the check reads through it);
//! - answers the vehicles' TIMESYNC requests and sends its own at 1 Hz: the round trip is the
//!   `timesync-rtt` figure, the offset (vehicle clock minus ours) is logged.
//!
//! ```
//! use perch_ipc::VehicleSetpoint;
//! use perch_link::{setpoint_message, hold_of, Target, TYPE_MASK_FULL, TYPE_MASK_POSITION};
//! use mavlink::dialects::common::{MavFrame, MavMessage};
//!
//! let sp = VehicleSetpoint {
//!     position: [1.0, 2.0, -1.5],
//!     velocity: [0.0, 0.0, 0.3],
//!     accel: [0.0, 0.0, 0.1],
//!     type_mask: TYPE_MASK_FULL,
//!     valid: 1,
//!     ..Default::default()
//! };
//! let msg = setpoint_message(&sp, Target { system: 2, component: 1 }, 1234).unwrap();
//! let MavMessage::SET_POSITION_TARGET_LOCAL_NED(m) = msg else { unreachable!() };
//! assert_eq!((m.target_system, m.target_component), (2, 1));
//! assert_eq!(m.coordinate_frame, MavFrame::MAV_FRAME_LOCAL_NED);
//! assert_eq!(m.type_mask.bits(), 2048);
//! // A link hold keeps the position and drops the feed-forward.
//! let hold = hold_of(&sp);
//! assert_eq!(hold.position, sp.position);
//! assert_eq!((hold.velocity, hold.type_mask), ([0.0; 3], TYPE_MASK_POSITION));
//! ```
//!
//! ## Decisions
//! - **Only what safety approved is sent.** A command's vehicle slot with `valid = 0` sends
//!   nothing and clears that vehicle's hold position (safety stopped it on purpose). A
//!   setpoint that cannot be encoded (NaN, a type mask with undefined bits, an ignored position
//!   axis or FORCE_SET) is refused, counted (`dropped-inputs`) and logged; the vehicle's hold
//!   position stays the last good one. A command older than `command_timeout_ms` on arrival
//!   (from its publish time: e.g. the history sample of a dead safety process) is not sent and
//!   does not become a hold position.
//! - **Link hold.** Checked on the 20 ms grid: it starts between `command_timeout_ms` and
//!   `command_timeout_ms + 20 ms` after the last fresh command, and repeats on each tick (50 Hz)
//!   the last approved position and yaw of each vehicle with zero velocity and acceleration and
//!   type mask 2552. A vehicle that never had an approved setpoint gets nothing. The counter
//!   `link-holds` counts hold episodes (the repeats are in `setpoints`); the warning is logged
//!   once per episode and the end of a hold once at info.
//! - **Vision.** Sent for a body only when it is tracked (`valid`), finite and its quaternion
//!   is within 10 % of unit norm (it is normalised). Frames older than `vision_max_age_ms`
//!   (optional key, 100 ms by default) on arrival are not forwarded: PX4 stamps vision on
//!   arrival without TIMESYNC, so an old pose would be fused as new.
//! - **Vision message.** VISION_POSITION_ESTIMATE by default (what the paper's PX4 fused).
//!   ODOMETRY on request, filled as PX4's `mavlink_receiver` (`handle_message_odometry`) reads
//!   it: `frame_id` MAV_FRAME_LOCAL_FRD (PX4 takes LOCAL_NED or LOCAL_FRD; the arena's and a
//!   lab's mocap frame is not aligned with true north, which is what FRD says),
//!   `child_frame_id` MAV_FRAME_BODY_FRD (the frame of the velocity), `estimator_type`
//!   MAV_ESTIMATOR_TYPE_VISION: PX4 publishes VISION, VIO, NAIVE and UNKNOWN to
//!   `vehicle_visual_odometry`, which EKF2 fuses (with EKF2_EV_CTRL set), and MOCAP to
//!   `vehicle_mocap_odometry`, which EKF2 does not fuse; GPS, LIDAR and AUTOPILOT are dropped.
//!   The velocity is unknown (NaN, so EKF2 fuses the pose only) unless `odometry_velocity =
//!   "mocap"` (the mocap's finite difference rotated into the body frame); body rates NaN,
//!   `quality` 0 (unset: EKF2_EV_QMIN 0 takes it).
//! - **Covariance from the mocap error.** Motive's mean marker error `e` (per body, metres;
//!   [`perch_ipc::BodyPose::mean_error_m`]) is the residual of the markers against the rigid
//!   body: the position sigma is `max(e, vision_sigma_floor_m)` (0.5 mm floor: Motive's
//!   sub-millimetre residuals would otherwise tell EKF2 to trust the pose beyond what the
//!   calibration gives), the attitude sigma `max(e / vision_lever_m, vision_sigma_floor_rad)`
//!   (a marker at `lever` = 0.1 m from the centre moved by `e`; floor 0.005 rad), variances on
//!   the diagonal (URT indices 0, 6, 11 and 15, 18, 20), no correlation. An error of 0 (not
//!   reported, e.g. by the simulated sender) or not finite is unknown: `covariance[0] = NaN`,
//!   and EKF2 uses EKF2_EVP_NOISE / EKF2_EVA_NOISE. The same for both messages. PX4 takes
//!   the larger of the reported variance and its parameter's (EKF2_EV_NOISE_MD = 0).
//! - **Decimation.** `vision_every = N` forwards the mocap frames whose sequence number
//!   ([`perch_ipc::MocapFrame::seq`]) is 1, N+1, 2N+1, ...: a frame lost or stale at the link
//!   does not shift the phase; a body untracked in a chosen frame is skipped, not moved on.
//!   A count, not a rate: the mocap's rate is the clock (100 Hz from the arena; PX4 documents
//!   30-50 Hz for vision, so N = 2 or 3 there).
//! - **Framing.** The link frames UDP datagrams itself ([`scan`]) and checks every frame itself
//!   ([`Wire::decode`]), because rust-mavlink's reader drops bad CRCs, bad signatures and
//!   MAVLink 1 frames silently. Per datagram, each damaged stretch (garbage, a truncated frame,
//!   a bad CRC or an unknown message id, unknown incompatibility flags) counts once in
//!   `damaged`; a CRC-valid MAVLink 1 frame in `mavlink1`; a bad enum in `undecodable`; all
//!   logged, rate-limited, never a panic (a property test feeds random bytes). Serial (and
//!   TCP) stay framed by rust-mavlink (`recv_raw`), so only their damaged bytes go uncounted;
//!   signatures, versions and enums are checked the same way there.
//! - **Signing.** Per `[[link.vehicle]]`: `signing_key_file` holds the 32-byte secret,
//!   written as `signing_key_format` = `hex` (64 digits, the default: printable and
//!   unambiguous), `raw` (exactly 32 bytes) or `passphrase` (its SHA-256, as MAVProxy's
//!   `signing setup` and QGroundControl derive a key; the trailing newline is not part of it).
//!   A missing, unreadable, short or all-zero key, or `require_signed` without a key, is a
//!   config error at start-up naming the entry. With a key, every frame sent is signed
//!   (`signing_link_id`, timestamp in 10 µs since 2015 and strictly increasing); received
//!   signed frames are verified with rust-mavlink's `SigningData` (the key, and a timestamp
//!   that goes forward per link id, system and component, so a replay fails; a new stream
//!   more than a minute old fails, and so does any frame stamped before the link started, so a
//!   restarted link does not take a replay of its previous session): a failure is
//!   `bad-signature`, also when unsigned frames
//!   are allowed. `require_signed = true` refuses unsigned frames (`unsigned`). Without a key,
//!   signed frames are taken unchecked (MAVLink's rule for a system without signing). The
//!   arena does not check signatures (a PX4 without MAV_SIGN_CFG does the same).
//! - **Incoming.** Only the configured component's HEARTBEAT and EXTENDED_SYS_STATE describe
//!   the vehicle (a camera or companion of the same system does not make it "armed").
//!   [`perch_ipc::VehicleState::rejected`] counts everything received and not used:
//!   wrong-system messages, undecodable, damaged, MAVLink 1, unsigned and badly signed frames;
//!   the stats split them into `rejected`, `undecodable`, `damaged`, `mavlink1`, `unsigned` and
//!   `bad-signature`.
//! - **Threads.** iceoryx2 ports stay in the main thread. A receiver thread per connection owns
//!   nothing but the connection's read half and updates the vehicle's [`Telemetry`] behind a
//!   mutex; the main thread reads it on every 20 ms tick, so a heartbeat change is published
//!   within 20 ms. The real-time settings (`rt`) are applied after the receiver threads start,
//!   so only the sending thread gets SCHED_FIFO and the CPU pin.
//! - **WaitSet.** [`perch_common::Inlet::next`] needs `&mut` while a WaitSet guard borrows the
//!   inlet's listener, so the two notification guards are attached around each wait, while the
//!   20 ms interval stays attached for the whole run (its grid never shifts).
//! - **Errors are never fatal once running.** A failed write is counted (`send-errors`) and
//!   logged at most once a second per vehicle; a `udpin` connection that has not heard its peer
//!   writes nothing (not an error, logged once). Only a connection that cannot be opened at
//!   start (a bad bind address, a missing serial device) ends the process, with a message.
//! - **Transports.** `udpout:`, `udpin:` (replies to the last sender, nothing before one is
//!   heard) and `udpbcast:` on the link's own socket (as rust-mavlink's own UDP connection
//!   behaves); `serial:DEVICE:BAUD` through rust-mavlink with this crate's `serial` feature (it
//!   pulls the `serialport` crate). UDP receives time out every 200 ms to see the stop flag.
//! - **Offboard protocol.** Start is taken in Idle, Done, LeftOffboard and Refused (so a new
//!   Start may take back a vehicle that left OFFBOARD; nothing else does) and ignored (logged)
//!   while a flight runs. Streaming waits for approved setpoints: the link never makes one up,
//!   so OFFBOARD is asked only after `stream_before_offboard_ms` of the approved stream (link
//!   holds count: they repeat an approved position), with no gap over 500 ms (PX4's 2 Hz),
//!   and only while the vehicle's heartbeat is fresh. A command (OFFBOARD 176 with param1 = 1,
//!   param2 = 6; arm 400 param1 = 1; disarm 400 param1 = 0, not forced; land 21) is complete
//!   when one COMMAND_ACK said ACCEPTED *and* the heartbeat shows it (custom_mode OFFBOARD,
//!   armed, disarmed, AUTO.LAND or disarmed); until then it is resent every
//!   `command_retry_ms` with `confirmation` = the number of earlier sends, up to
//!   `command_retries` resends; any other result (DENIED, TEMPORARILY_REJECTED, FAILED...) or
//!   silence is retried the same way, and when the last resend's window ends the state is
//!   Refused, logged at error with the last result. While Flying, a heartbeat whose main mode
//!   is not OFFBOARD means the vehicle left on its own (pilot, failsafe): LeftOffboard, logged
//!   at warn, never requested again; a vehicle that disarms on its own while Flying is Done.
//!   A lost heartbeat is not a mode change: the state stays, and the loss of a vehicle in
//!   RequestingOffboard, Arming, Flying or Disarming is logged once at error per loss.
//!   An approved command whose phase is Touchdown disarms the follower (Flying only).
//!   Stop sends NAV_LAND to every armed vehicle (also one that left OFFBOARD: Stop is the
//!   operator's explicit order) and waits, without resending after the ACK, for PX4's own
//!   disarm after landing (COM_DISARM_LAND) to say Done; a vehicle not armed is Done at once,
//!   one already disarming after touchdown goes on. Operator requests older than 2 s on
//!   arrival (the history sample a restarted link would replay) are not acted on, and each
//!   request id is acted on once.
//! - **Message rates.** SET_MESSAGE_INTERVAL for EXTENDED_SYS_STATE (245) and
//!   LOCAL_POSITION_NED (32) follow the same retry rule, complete on an ACCEPTED ACK; a refusal
//!   is logged at warn and the vehicle keeps its own rate. LOCAL_POSITION_NED is kept in
//!   [`Telemetry::local_position`] and logged at debug (1 Hz); it is not in the contract.
//! - **TIMESYNC.** Requests (`tc1 == 0`) are answered in the receiver thread as they arrive
//!   (`tc1` = our CLOCK_MONOTONIC ns, `ts1` echoed, addressed to the sender), so the answer
//!   is stamped closest to the arrival. Our requests carry `ts1` = our time; an answer whose
//!   `ts1` is ours from the last 5 s gives the round trip (`timesync-rtt`) and the offset
//!   `(2 tc1 - ts1 - now) / 2` (vehicle minus ours; PX4's formula), logged at info on the first
//!   and every 30th sample, at debug otherwise.
//! - **Counters.** The link publishes 14 counters (`foreign`: datagrams from another address
//!   than a vehicle's, dropped; `peer-changes`: a udpin/udpbcast peer pinned or moved) (of [`perch_ipc::STATS_COUNTERS`]);
//!   COMMAND_LONGs sent, ACKs received and TIMESYNC requests answered are in the logs (and the
//!   final "stopping" line) rather than in the stats.
//! - **Figures.** `setpoint-latency` = datagram written minus `Command::origin_ns` (the guidance
//!   tick deadline); `vision-latency` = written minus `MocapFrame::receive_ns`;
//!   `setpoint-interval` = between consecutive writes to the follower (commands and holds),
//!   period 20 ms, an interval over 30 ms misses `round(interval / 20 ms) - 1`; a run of
//!   intervals restarts when safety stops the follower's stream on purpose (`valid = 0`).

mod config;
mod conn;
mod encode;
mod offboard;
mod param;
mod preflight;
mod run;
mod stream;
mod telemetry;
mod wire;

pub use config::{
    vehicle_name, LinkConfig, LinkConfigError, LinkSettings, LoadError, MessageRates,
    OdometryVelocity, SigningKey, VehicleConfig, VehicleSpec, VisionMessage,
};
pub use conn::{OpenLinkError, RateLimit, RxEvent, Sent, VehicleLink};
pub use encode::{
    check_setpoint, gcs_heartbeat, hold_of, odometry_message, pose_covariance, quat_to_euler,
    setpoint_message, type_mask, vision_message, EncodeError, Target, VisionNoise, TYPE_MASK_FULL,
    TYPE_MASK_POSITION, URT_DIAGONAL,
};
pub use offboard::{
    is_offboard, Flight, FlightConfig, FlightOut, HeartbeatView, Pending, Poll, Request, RetryRule,
    Setup, SetupOut, Transition, PX4_CUSTOM_MODE_AUTO_LAND, PX4_CUSTOM_MODE_OFFBOARD,
};
pub use param::{bytewise, decode_param_value};
pub use preflight::{
    report as preflight_report, ParamReader, RoundTrips, PARAM_MAX_AGE_NS, PARAM_PERIOD_NS,
    REPORT_NS,
};
pub use run::{missed_periods, run, Counters, LinkFigures, RunError, TICK};
pub use stream::{CommandOutcome, SetpointStream, Slot, TickOutcome};
pub use telemetry::{Incoming, LocalPosition, Telemetry};
pub use wire::{
    key_from_bytes, load_key, readable_by_others, scan, signing_timestamp_now, Damage, KeyError,
    KeyFormat, Reject, Scanned, Wire,
};
