//! # perch-arena: the virtual flying arena
//!
//! What PX4 and Motive would be, on loopback: two PX4-like vehicles (the carrier CARRIER-1 and
//! the lander ANT-R) with PX4's cascaded position controller and commander rules, fed by the
//! vision poses the link forwards; the physics of two drones in close proximity (ground effect,
//! downwash, turbulence, contact); a NatNet server streaming both rigid bodies; MAVLink 2 per
//! vehicle over UDP with Wi-Fi-like impairments. Seeded and deterministic. As a library it runs
//! far faster than real time, so whole landings fly in milliseconds (perch-flight and its tests).
//!
//! ```
//! use perch_arena::{Arena, ArenaConfig, main_mode, Px4Mavlink};
//! use mavlink::dialects::common::{MavCmd, MavResult};
//! let mut arena = Arena::new(ArenaConfig::default().ideal(), 7).unwrap();
//! arena.set_vision_loopback(Some(5_000_000)); // the link's job, 5 ms late
//! arena.run_for(0.5);
//! let px4 = arena.px4(0);
//! assert_eq!(px4.command_long(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
//!            MavResult::MAV_RESULT_ACCEPTED);
//! assert!(px4.armed());
//! // OFFBOARD without a setpoint stream is refused, as PX4 does
//! assert_eq!(px4.command_long(MavCmd::MAV_CMD_DO_SET_MODE,
//!            [1.0, main_mode::OFFBOARD as f32, 0.0, 0.0, 0.0, 0.0, 0.0]),
//!            MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
//! let truth = arena.truth();
//! assert!(truth.bodies[0].position[2] < 0.0); // the carrier's origin is above the floor
//! ```
//!
//! ## Decisions (numbers and their sources; see also [`CARRIER_1`], [`ANT_R`], [`Px4Params`])
//! - **Frames and geometry.** NED, floor at `physics.floor_d` (0). `start_ned` is the rigid-body
//!   origin, lifted so the gear stands on the floor (CARRIER-1's origin is 0.25 m above it).
//!   The platform top is 0.12 m above the carrier's origin and ANT-R's gear 0.05 m below its
//!   origin, so **z_r = D_t - D_f = 0.17 m at contact** ([`contact_z_r`]): guidance must land
//!   on that, not on 0 (paper eq. 1 assumes origins that coincide at contact).
//! - **Airframe** ([`Body`]): translational rigid body; the thrust direction follows the
//!   controller's with a first-order tilt time constant, the collective thrust with a motor
//!   time constant, clamped to [0, T_max]; linear drag against the (optional) wind; semi-implicit
//!   Euler at `physics_dt_s` (1 ms).
//! - **Controller** (PX4 PositionControl, v1.14 defaults): position P (MPC_XY_P 0.95, MPC_Z_P
//!   1.0) plus velocity feed-forward, velocity limits (MPC_XY_VEL_MAX 12, MPC_Z_VEL_MAX_UP 3,
//!   MPC_Z_VEL_MAX_DN 1.5), velocity PID (1.8/0.4/0.2 horizontal, 4.0/2.0/0 vertical) plus
//!   acceleration feed-forward, acceleration to thrust with the hover thrust (the preset's true
//!   one: PX4's hover-thrust estimator taken as converged), tilt limit MPC_TILTMAX_AIR 45°,
//!   vertical priority, PX4's anti-windup (vertical clamp, horizontal tracking ARW).
//!   MPC_ACC_HOR only shapes PX4's auto/manual trajectories, never offboard setpoints, so it
//!   is kept as a parameter and not applied. The take-off logic of mc_pos_control is kept in
//!   its essence: idle thrust (MPC_THR_MIN) on the ground until a setpoint 0.2 m above (or a
//!   climb > 0.3 m/s) asks for a take-off; no MPC_TKO_RAMP_T ramp.
//!   Measured step responses (ideal arena): 1 m altitude step on ANT-R: rise 10-90 % 1.6 s,
//!   no overshoot, 5 % settling 2.3 s; 1 m horizontal step on CARRIER-1: rise 1.5 s, overshoot
//!   9 %, settling 4.1 s.
//! - **Estimator** (EKF2 with external vision, simplified): the vision pose is stamped on
//!   arrival (no TIMESYNC, as PX4 without it), compared with the estimate's history
//!   EKF2_EV_DELAY (5 ms) earlier, and fused by a complementary filter (gains 0.25 and 1.5 per
//!   measurement, about 12 rad/s, critically damped at 100 Hz) over an IMU propagation with the
//!   true acceleration. No vision for EKF2_EV_TIMEOUT (0.3 s, an estimate of EKF2's
//!   dead-reckoning) makes the local position invalid.
//! - **Commander**: boots in POSCTL, disarmed. Arming refused (TEMPORARILY_REJECTED + a
//!   STATUSTEXT) without a valid local position, and in OFFBOARD without a stream. OFFBOARD
//!   refused without a setpoint within COM_OF_LOSS_T (PX4's offboard-availability check).
//!   Offboard loss (no setpoint for COM_OF_LOSS_T, 1 s): AUTO.LOITER (hold) with a failsafe,
//!   then AUTO.LAND after COM_FAIL_ACT_T (5 s); the stream coming back does not re-enter
//!   OFFBOARD (as PX4). Position loss: Descend (reported as AUTO.LAND), level, at
//!   MPC_LAND_SPEED on the height aid (baro+IMU, taken as the true vertical speed). Auto-disarm
//!   COM_DISARM_LAND (2 s) after a landing and COM_DISARM_PRFLT (10 s) without take-off.
//!   Disarming in the air needs the force magic 21196. Setpoints count only for this system
//!   (or 0) and component (or 0), in MAV_FRAME_LOCAL_NED; FORCE_SET, non-finite values or an
//!   axis with neither position nor velocity are refused and counted.
//! - **Land detector**: landed when |vz| < LNDMC_Z_VEL_MAX (0.25 m/s), horizontal < 1.5 m/s and
//!   either the thrust is low (MPC_THR_MIN + 30 % of the way to hover) or a descent is
//!   commanded that does not happen, for LNDMC_TRIG_TIME (1 s). So a follower resting on the
//!   platform with a setpoint *at* the contact keeps hover thrust and is not "landed" (as
//!   PX4): guidance must command below the contact or disarm.
//! - **Ground effect** (Cheeseman & Bennett 1955): T_IGE/T_OGE = 1/(1-(R/4z)^2), capped at
//!   `ground_effect_max` (1.5), z the rotor plane's height over the surface; over the platform
//!   weighted by the follower's overlap with it (tapered over one equivalent rotor radius).
//!   Also over the floor for both vehicles.
//! - **Downwash** (engineering model from momentum conservation): the follower's wake carries
//!   a momentum flux equal to its thrust; a round turbulent jet with a Gaussian profile, initial
//!   radius 0.71 R_eq (the contracted slipstream, R_eq = R sqrt(rotors)) spreading at
//!   `wake_spread_deg` (12°, a free jet's); the platform intercepts 1 - exp(-a²/b²) of it
//!   ([`wake_fraction`]). At contact the carrier thus feels the follower's thrust through the
//!   air plus its weight minus thrust through the gear: its whole weight, as it should.
//! - **Turbulence**: Ornstein-Uhlenbeck force on the follower (std `turbulence_sigma` (3 %) of
//!   its weight, e-folding with the separation over 0.5 m and with the horizontal offset over
//!   1 m, correlation 0.2 s), and 10 % unsteadiness of the downwash on the carrier.
//! - **Contact**: penalty springs, critically damped (3000 N/m per kg), with Coulomb friction
//!   (0.6). Touchdown = first contact of the follower's gear with the platform: time, dz_r and
//!   horizontal offset recorded in [`ArenaTruth`]; `off_platform` if the gear footprint is not
//!   wholly on the platform then, or if the follower, having been above it, sinks past its top
//!   beside it.
//! - **External forces** ([`Arena::set_external_force`]): a constant force per body (NED, N),
//!   added to the others each step until changed, for fault injection (gusts, pushes). Measured:
//!   0.4 m g east for 0.5 s on a hovering ANT-R pushes it 0.33 m; PX4's loops bring it back.
//! - **Fault injection** ([`fault`], [`Arena::inject_fault`]): from the simulated time of the
//!   request, for its duration (1 ms to 60 s): `dropout` (no frame is sent, every body; the
//!   cameras' clock and the truth run on), `tracking-lost` (the body's tracking-valid flag off,
//!   its pose still sent, as Motive does), `nan` (its position NaN), `frozen` (its pose of the
//!   fault's first frame repeated bit for bit while the frame numbers count on), `gust` (a force
//!   on one body, at most 50 N per axis, through [`Arena::set_external_force`] on top of what a
//!   test set there), `link-cut` (every MAVLink datagram of that vehicle dropped both ways by
//!   [`MavWire`], the library's vision loopback stopped too). The process takes
//!   [`perch_ipc::ArenaFault`] requests on `arena/fault` (`perch fault`), ignores those older
//!   than itself (the service's history) and repeated ids, logs each start and end, and counts
//!   them in `arena/stats` (`faults`, `faults-active`, `faults-rejected`,
//!   `fault-frames-dropped`, `fault-bodies-altered`, `fault-datagrams-cut`). Invalid requests
//!   are refused with the reason ([`FaultError`], the contract's rules; [`InjectError`] when
//!   too many are active) and counted.
//! - **Tap**: `mavlink_tap` gets a copy of every datagram the vehicles receive, as it arrived
//!   (before the network model and any fault): what left the ground station, for the
//!   independent checker of the tests (`tests/py/checker.py`). The truth is published at every
//!   camera frame, sent or dropped.
//! - **Mocap**: frames at `rate_hz` on the simulated clock, noise per axis (0.3 mm, 1 mrad),
//!   optional dropped frames and tracking-lost intervals; camera ticks at `clock_hz` with
//!   mid-exposure = the sample's time and transmit = `mocap.latency_s` (3 ms) later, the frame
//!   sent then. NatNet 3.0 or 4.1, Motive's Y-up, frames, SERVERINFO and MODELDEF (rigid
//!   bodies, no markers) all through perch-natnet's encoder, whose output the official SDK's
//!   decoder reads (tests/natnetsdk.rs). Unicast push to `natnet_dest` (unless ""), plus,
//!   as Motive's "unicast" transmission type, any client that sent CONNECT on
//!   `natnet_command` (kept 30 s past its last KEEPALIVE). With `natnet_multicast_group` set,
//!   Motive's "multicast" type: frames to group:`natnet_multicast_port` (default 1511) out of
//!   `natnet_multicast_interface` (IP_MULTICAST_IF, TTL 1, loopback on), no per-client copies
//!   (a client would get each frame twice), and SERVERINFO says multicast, the group and that
//!   port; in unicast SERVERINFO's data port is `natnet_dest`'s and the flag is clear (the
//!   group field holds Motive's default 239.255.42.99, as Motive fills it). ECHOREQUEST is
//!   answered with the arena clock (the frames' tick clock) at its arrival, so a client's echo
//!   clock sync sees the arena's timeline.
//! - **Network** ([`DelayLine`], [`MavWire`]): per direction latency + |N(0, jitter)| (so UDP
//!   may reorder) and loss; Wi-Fi-like defaults 3 ms, 1.5 ms, 0.5 % (an estimate for an
//!   uncongested lab network). [`MavWire`] is the vehicles' MAVLink side on simulated time
//!   with the network in it: the process feeds it from its sockets, and a library user gives it
//!   a ground station's datagrams directly (`tests/wire.rs` flies the follower that way, 14 s
//!   simulated in about 20 ms). A library user who does not speak MAVLink calls the autopilots
//!   ([`Arena::px4`]) directly, in their own terms ([`Px4::command`], [`Px4::set_target`]) or
//!   in MAVLink's messages ([`Px4Mavlink`]), and [`Arena::set_vision_loopback`] stands for the
//!   link: no network then.
//! - **Process**: wakes every `tick_s` (5 ms) on an absolute-deadline timer, runs the 1 ms
//!   physics steps up to the wall clock, serves non-blocking sockets. MAVLink per vehicle is
//!   udpin-like (answers the last sender, silent before). Telemetry: HEARTBEAT 1 Hz, ATTITUDE
//!   50 Hz, LOCAL_POSITION_NED 30 Hz (while valid), EXTENDED_SYS_STATE 5 Hz, all settable by
//!   MAV_CMD_SET_MESSAGE_INTERVAL; TIMESYNC answered; STATUSTEXT for refusals and failsafes.
//!   Ground truth on `arena/truth` at the mocap rate, stats on `arena/stats` at 1 Hz.
//! - **PX4 parameters** ([`PARAMS`], [`Px4Params`]): one table of PX4's names, MAVLink types and
//!   defaults (v1.14, set up for mocap: EKF2_EV_CTRL 15, EKF2_HGT_REF 3, COM_RC_IN_MODE 4,
//!   COM_OBL_RC_ACT 5), served as PX4 does: PARAM_REQUEST_READ by name or index,
//!   PARAM_REQUEST_LIST (every parameter, in index order), PARAM_SET (checked, answered with
//!   the value); INT32 values travel **bytewise** in PARAM_VALUE's float
//!   (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE, PX4's `memcpy`), so pymavlink users unpack
//!   them with `struct`. `[arena.px4]` sets both vehicles, a vehicle's `params = { ... }` one
//!   (tests seed set-up mistakes that way). Honoured where cheap: EKF2_EV_CTRL without bit 1 =
//!   vision not fused (no local position, arming refused), without bit 2 = the height from a
//!   baro [`BARO_OFFSET_M`] (0.3 m) off the vision origin; COM_RC_IN_MODE 0-3 = arming refused
//!   (the arena has no RC transmitter: PX4's "no manual control input"); MAV_SYS_ID = the
//!   system id the vehicle speaks with (a PARAM_SET of it applies at the next boot, as PX4);
//!   COM_OF_LOSS_T, COM_DISARM_LAND, MPC_Z_VEL_MAX_DN as the commander and controller above.
//!   EKF2_HGT_REF and COM_OBL_RC_ACT are reported, not modelled.

mod arena;
mod config;
pub mod fault;
mod gravity;
mod mav;
mod mocap;
mod natnet;
mod net;
mod params;
mod physics;
mod preset;
mod px4;
mod run;
mod wire;

pub use arena::{Arena, ExternalForceError, ProximityForces};
pub use config::{
    ArenaConfig, ArenaConfigError, LinkImpairment, MocapNoiseConfig, NetworkConfig, PhysicsConfig,
    Px4Params, VehicleConfig,
};
pub use fault::{Faults, InjectError};
pub use gravity::G;
pub use mav::{command_of, mav_result, position_target_of, MavCounters, MavVehicle, Px4Mavlink};
pub use mocap::{MocapBody, MocapSample};
pub use natnet::{encode_sample, frame_of, model_def, server_info};
pub use net::DelayLine;
pub use params::{
    check_value, decode_value, encode_value, param_index, param_type, ParamError, ParamType,
    BARO_OFFSET_M, PARAMS,
};
pub use perch_ipc::{ArenaTruth, FaultError, FaultSpec, BODY_FOLLOWER, BODY_TARGET};
pub use physics::{
    attitude_of, cheeseman_bennett, friction, normal_force, overlap, wake_fraction, Actuation, Body,
};
pub use preset::{contact_z_r, Preset, ANT_R, CARRIER_1};
pub use px4::{
    auto_mode, landed_state, main_mode, Command, CommandResult, Failsafe, HeartbeatFields, Mode,
    OffboardSetpoint, PositionTarget, Px4, SetpointRejected, TargetFrame, DEFAULT_INTERVAL_US,
    STREAMS,
};
pub use run::{run, RunError, RunSummary, PROCESS};
pub use wire::{parse_datagram, MavWire, WireCounters};
