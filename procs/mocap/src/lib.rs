//! # perch-mocap: OptiTrack Motive (NatNet) in, NED frames out
//!
//! The mocap process of perch. It receives NatNet frames from Motive (live UDP, unicast or
//! multicast) or replays them from a pcap/pcapng capture, decodes them, picks the two rigid
//! bodies (target = carrier, follower = lander), converts them to NED and publishes one
//! [`perch_ipc::MocapFrame`] per new frame on `perch/v1/<ns>/mocap/frame` (send + notify),
//! with its figures on `perch/v1/<ns>/mocap/stats` at 1 Hz. The crate also holds
//! `perch-natnet-sim`, a NatNet 3.0 sender of two moving bodies that stands in for the arena.
//!
//! ```
//! use perch_mocap::{decode_frame, encode_frame, FrameMapper, FrameOfData, NatNetVersion,
//!                   RigidBody, UpAxis};
//! // a Motive frame (Y-up) with the follower (id 2) 1.5 m up and 0.2 m east
//! let mut frame = FrameOfData::empty(7);
//! frame.rigid_bodies.push(RigidBody {
//!     id: 2, position: [0.0, 1.5, 0.2], orientation: [0.0, 0.0, 0.0, 1.0],
//!     markers: vec![], mean_error: 0.0003, params: Some(1),
//! });
//! let datagram = encode_frame(&frame, NatNetVersion::V3_0).unwrap();
//! let decoded = decode_frame(&datagram, NatNetVersion::V3_0).unwrap();
//! let mut mapper = FrameMapper::new(1, 2, UpAxis::Y, 0);
//! let out = mapper.map(&decoded, 1_000);
//! assert_eq!(out.bodies[perch_ipc::BODY_FOLLOWER].position, [0.0, 0.2f32 as f64, -1.5]);
//! assert!(!out.bodies[perch_ipc::BODY_TARGET].is_valid()); // body 1 is not in the frame
//! ```
//!
//! ## Decisions
//! - **Our own decoder, not the `natnet` crate.** `natnet` 0.1 is young and covers NatNet
//!   3.0-4.1 only; perch's fixtures and arenas include Motive 1.x (NatNet 2.5-2.9). The decoder
//!   here ([`decode`], [`decode_frame`]) follows the SDK's `PacketClient.cpp` for 2.5-4.1 and is
//!   checked against real Motive packets of 2.5, 2.6, 2.7, 2.9 and 3.0 (tests/fixtures.rs); 3.1,
//!   4.0 and 4.1 (no public capture exists) are tested by round trip against the encoder.
//! - **Bounds-checked, never panics.** Every read checks its length; counts are checked against
//!   the bytes left before anything is allocated; a datagram whose header size differs from its
//!   length, or that has bytes left after the end-of-data tag (often a wrong
//!   `natnet_version`), is a [`DecodeError`] saying what and at which offset. Random bytes and
//!   truncations of real packets are fuzzed by proptest.
//! - **Frames.** Motive Y-up (its default) with +X north: NED = (x, z, -y), quaternion
//!   (w, qx, qz, -qy); Z-up: (x, -y, -z), (w, qx, -qy, -qz) ([`position_to_ned`],
//!   [`quat_to_ned`]). Both maps are proper rotations, so orientations stay right-handed.
//! - **Validity.** A configured body missing from a frame, untracked (params bit 0 clear),
//!   non-finite, or with a quaternion far from unit has `valid = 0` and an all-zero pose: an old
//!   pose is never reused. NatNet 2.5 has no tracking flag: a body present is taken as tracked.
//! - **Velocity** is the finite difference between the last two consecutive valid frames of a
//!   body over their capture times, unfiltered; zero (unknown) for the first frame, after an
//!   invalid one, or across more than 0.5 s ([`FrameMapper`]).
//! - **Capture time** = receive time - (transmit - mid-exposure ticks) / `clock_hz` when
//!   `clock_hz > 0` and the frame carries ticks (NatNet 3.0+), else the receive time
//!   ([`capture_ns`]); the network transit (tens of µs on a LAN) is not subtracted. In a
//!   replay, the capture's SERVERINFO clock wins over `clock_hz`.
//! - **Frame sequence.** A frame whose number is not newer than the last one published
//!   (repeated or late, within 10 frames) is counted as a duplicate and not published, so a
//!   stale pose never overwrites a newer one on a latest-value topic. A larger backwards jump
//!   is a restart (a looped take or replay): counted, the velocity history reset, published.
//!   Missing frame numbers are counted in `gaps` (frames missing, so Motive's stream
//!   decimation counts too).
//! - **Sources** ([`Source`]): live UDP binds `listen` with address reuse, joins
//!   `multicast_group` on `multicast_interface` when set, and blocks at most 100 ms per
//!   receive so Ctrl-C is seen; replay keeps the IPv4/UDP payloads from or to port 1511 whose
//!   NatNet id is 7, from pcap or pcapng (Ethernet, VLAN, loopback, raw IP, Linux cooked;
//!   IPv4 fragments reassembled), paced at the recorded timestamps or as fast as possible, once
//!   or in a loop. `pcap-file` 2.0 misreads pcapng timestamps as nanoseconds: they are
//!   rescaled by the interface's `if_tsresol` ([`Capture`]).
//! - **Stats** (`mocap/stats`): Figures `decode` (receive to publish, ns) and the counters
//!   `datagrams`, `frames`, `malformed` (also logged, at most one warning a second),
//!   `gaps`, `duplicates`, `restarts`, `other` (valid non-frame messages).
//! - No command channel: mocap only listens (multicast, or unicast to a sender that streams to
//!   it). The Motive clock comes from the config (`clock_hz`, SERVERINFO's figure).

mod capture;
mod config;
mod convert;
mod natnet;
mod process;
mod run;
mod session;
mod sim;
mod source;

pub use capture::{ticks_to_ns, Capture, CaptureError, CaptureStats, CapturedDatagram};
pub use config::{
    resolve, BodyRef, CommandConfig, MocapConfig, SectionError, SimConfig, SourceConfig, TimeChoice,
};
pub use convert::{
    capture_ns, capture_ns_echo, position_from_ned, position_to_ned, quat_from_ned, quat_to_ned,
    FrameMapper, TimeSource, UpAxis, ECHO_SLACK_NS, MAX_VELOCITY_GAP_NS,
};
pub use natnet::{
    decode, decode_frame, encode_connect, encode_echo_request, encode_echo_response, encode_empty,
    encode_frame, encode_model_def, encode_server_info, message_id, peek_message_id, split_header,
    AnalogData, CameraTicks, DataDescription, DecodeError, EncodeError, FrameOfData, LabeledMarker,
    MarkerDescription, MarkerSet, Message, NatNetVersion, PrecisionTimestamp, RawSection,
    RigidBody, RigidBodyDescription, RigidBodyMarker, Sender, ServerInfo, ServerStream, Skeleton,
    UnsupportedVersion, SENDER_BYTES, SERVER_STREAM_BYTES,
};
pub use process::{Counters, Outcome, Processor, RESTART_JUMP};
pub use run::{
    apply_session, open_source, run, stat_counters, Applied, RateLimit, RunError, RunSummary,
    PROCESS, UNRESOLVED_ID,
};
pub use session::{
    client_sender, ticks_ns, ClockSync, EchoRejected, EchoSample, Session, SessionConfig,
    SessionCounters, Update, ECHO_WINDOW, MAX_ECHO_RTT_NS,
};
pub use sim::{
    run_sim, scene, sim_frame, ticks_at, NedPose, SimCommand, SimError, SimSummary, SIM_AGE_NS,
    SIM_CLIENT_TIMEOUT_NS,
};
pub use source::{
    Event, LiveSource, Pace, ReplaySource, Source, SourceError, NATNET_COMMAND_PORT,
    NATNET_DATA_PORT, POLL,
};
