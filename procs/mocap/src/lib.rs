//! # perch-mocap: OptiTrack Motive (NatNet) in, NED frames out
//!
//! The mocap process of perch. It receives NatNet frames from Motive (live UDP, unicast or
//! multicast) or replays them from a pcap/pcapng capture (or a perch recording), decodes them
//! (perch-natnet's decoder), picks the two rigid
//! bodies (target = carrier, follower = lander), converts them to NED and publishes one
//! [`perch_ipc::MocapFrame`] per new frame on `perch/v1/<ns>/mocap/frame` (send + notify),
//! with its figures on `perch/v1/<ns>/mocap/stats` at 1 Hz, and how it reads Motive (command
//! address, NatNet version, up axis, the bodies: [`facts`]) on `perch/v1/<ns>/mocap/facts` at
//! 1 Hz for `perch preflight`. The crate also holds
//! `perch-natnet-sim`, a NatNet 3.0 sender of two moving bodies that stands in for the arena.
//! With `server` set, mocap is a NatNet client on Motive's command channel (perch-natnet's
//! [`Session`]): SERVERINFO picks the decoder, MODELDEF maps bodies by name, KEEPALIVE holds a
//! unicast stream, and echo round trips carry Motive's clock onto CLOCK_MONOTONIC
//! ([`ClockSync`]).
//!
//! [`Session`]: perch_natnet::Session
//! [`ClockSync`]: perch_natnet::ClockSync
//!
//! ```
//! use perch_mocap::FrameMapper;
//! use perch_natnet::{decode_frame, encode_frame, FrameOfData, NatNetVersion, RigidBody, UpAxis};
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
//! ## Figures
//! The whole per-datagram path on the NatNet 3.0 Motive 2.1 fixture (decode, sequence checks,
//! NED mapping: [`Processor::process`]; `cargo bench -p perch-mocap --bench process`,
//! criterion, 2-core VM shared with other builds, median of the 95 % interval) 765 ns; the
//! decoder alone is perch-natnet's `decode` bench (618 ns of it). The mocap hop (datagram
//! received -> frame published, the `decode` figure of `mocap/stats`) is a row of
//! `./perch bench`'s table.
//!
//! ## Decisions
//! - **The NatNet codec is perch-natnet** (its decisions: our own decoder for NatNet 2.5-4.1,
//!   bounds-checked, never panics). What mocap adds: a [`DecodeError`] is counted in
//!   `malformed` and by kind ([`Rejections`]: in the run summary and the exit log), and
//!   tests/fuzz.rs is a time-bounded campaign in CI (stable, seeded: 3 s by default, 60 s
//!   with `PERCH_LONG=1`, `PERCH_FUZZ_SECS`/`PERCH_FUZZ_SEED` to override) of truncations,
//!   bit flips, overwrites, splices, insertions, deletions, oversizing, wrong ids and wrong
//!   versions of the real fixtures and 3.1/4.0/4.1 encoder frames through the decoder and the
//!   [`Processor`]: about 430 000 datagrams a second here, no panic, the rejections by kind
//!   adding up to `malformed`. cargo-fuzz was not used: it needs nightly and libFuzzer in CI;
//!   this runs in `cargo test`.
//!
//!   [`DecodeError`]: perch_natnet::DecodeError
//!   [`Rejections`]: perch_natnet::Rejections
//! - **Frames.** Motive Y-up (its default) with +X north: NED = (x, z, -y), quaternion
//!   (w, qx, qz, -qy); Z-up: (x, -y, -z), (w, qx, -qy, -qz) ([`position_to_ned`],
//!   [`quat_to_ned`], in perch-natnet). Both maps are proper rotations, so orientations stay
//!   right-handed.
//!
//!   [`position_to_ned`]: perch_natnet::position_to_ned
//!   [`quat_to_ned`]: perch_natnet::quat_to_ned
//! - **Validity.** A configured body missing from a frame, untracked (params bit 0 clear),
//!   non-finite, or with a quaternion far from unit has `valid = 0` and an all-zero pose: an old
//!   pose is never reused. NatNet 2.5 has no tracking flag: a body present is taken as tracked.
//! - **Velocity** is the finite difference between the last two consecutive valid frames of a
//!   body, unfiltered, over their mid-exposure camera ticks when the frames carry them and the
//!   clock is known (the cameras' exact spacing), else over their capture times; zero
//!   (unknown) for the first frame, after an invalid one, or across more than 0.5 s
//!   ([`FrameMapper`]). Why ticks: a capture time estimated from the receive time carries the
//!   receive jitter, and two frames received back to back after a stall (a loaded host) gave
//!   tens of m/s over a dt of microseconds (tests/udp_loopback.rs saw 27-55 m/s for a body
//!   moving at 0.03 m/s).
//! - **Receive time** (`receive_ns` of each frame): the kernel's stamp of the datagram
//!   (`SO_TIMESTAMPNS` on the data and command sockets, [`perch_common::recv_stamped`], carried
//!   from CLOCK_REALTIME onto CLOCK_MONOTONIC at the read), not the time mocap woke up to read
//!   it: a frame that waited in the socket while mocap was preempted shows its true age
//!   downstream (the capture time below, the echo's arrival, safety's staleness, `perch
//!   bench`'s `motion_to_setpoint`). The cost per datagram is a control message's parse and
//!   three vDSO clock reads; a socket that refuses the option gives the time of the read. So
//!   the `decode` figure (receive -> publish) includes mocap's wake-up.
//! - **Capture time** ([`TimeSource`], `time_source`): with `time_source = "echo"` (the
//!   default) and an echo clock offset known, capture = the frame's mid-exposure ticks on
//!   Motive's clock + the offset ([`capture_ns_echo`], [`ClockSync`]); otherwise (no command
//!   channel, no echo answered yet, Motive before 3.0, or an offset that puts the frame more
//!   than [`ECHO_SLACK_NS`] after its arrival or more than 1 s before it) capture = receive
//!   time - (transmit - mid-exposure ticks) / clock ([`capture_ns`]), which takes the network
//!   transit as zero; without ticks or clock, the receive time. `timed-echo` and
//!   `timed-latency` count which one each frame got. The clock is SERVERINFO's (3.0+), else
//!   `clock_hz`; in a replay, the capture's SERVERINFO clock wins over `clock_hz`.
//! - **Clock offset** ([`ClockSync`]): an ECHOREQUEST carries our CLOCK_MONOTONIC send time
//!   `t0`; the ECHORESPONSE returns it with Motive's clock `ts` at the request's arrival; at
//!   its arrival `t3`, `offset = (t0 + t3) / 2 - ts`. Of the last `ECHO_WINDOW` (8) round
//!   trips the one with the shortest round trip is used (NTP's minimum-delay filter); its
//!   error is at most half its round trip (`echo-bound-us` in the stats), plus the drift
//!   between the two crystals over the window (tens of ppm: < 0.5 ms over 8 s at the default
//!   1 Hz). Round trips over `MAX_ECHO_RTT_NS` (100 ms) are refused. Why echo rather than
//!   latency alone: Motive's reported latency ends at its transmit stamp, so the network and
//!   any queue after it are invisible to it; the echo sees them (tests/command.rs: a fake
//!   Motive that under-reports its latency by 3 ms is timed within 4 µs by echo).
//! - **Command channel** (perch-natnet's `Session`, `server`, `command_port`): optional (`server = ""`:
//!   mocap only listens, as before). CONNECT (resent each second until SERVERINFO),
//!   REQUEST_MODELDEF (resent until MODELDEF, and again when a frame's params say the tracked
//!   models changed), KEEPALIVE every `keepalive_ms`, ECHOREQUEST every `echo_period_ms`;
//!   nothing from Motive (frames included) for 3 s: connect again. In unicast Motive sends the
//!   frames to the socket that sent CONNECT: the live source polls that socket and `listen`
//!   (which may be `""` then) together, and only takes command-socket datagrams from the
//!   server's address, or frames from the server's IP at another port (a server that streams
//!   from its data socket, as the arena does from an ephemeral port; Motive's is 1511); others
//!   are counted and dropped. DISCONNECT is sent on exit. SERVERINFO's stream (multicast
//!   flag, group, data port) is checked against how mocap listens ([`stream_mismatch`]): a
//!   group or port not joined, or unicast while only a group is joined, is logged as a
//!   warning saying which keys to set (the arena advertises its multicast as Motive does).
//! - **Version** (`natnet_version`): a fixed version is kept even when SERVERINFO says
//!   otherwise; the mismatch is logged and counted (`version-mismatch`) and frames that do not
//!   decode under it are `malformed`: reported, never guessed. `"auto"` (needs `server`)
//!   decodes with SERVERINFO's version; frames before it, or when Motive's version is not
//!   supported, are dropped and counted (`unversioned`).
//! - **Bodies by name** (`target_body_name`, `follower_body_name`, instead of the ids; needs
//!   `server`): mapped to ids by the last MODELDEF (exact, case-sensitive names; the first of
//!   two equal names). Until then, or when the name is not in it (logged), the body has id
//!   [`UNRESOLVED_ID`] (-1) and is published invalid, never guessed.
//! - **Frame sequence.** A frame whose number is not newer than the last one published
//!   (repeated: `duplicates`; late, within 10 frames: `out-of-order`) is counted and not published, so a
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
//!   rescaled by the interface's `if_tsresol` ([`Capture`]). `source = "recording"`
//!   ([`RecordingSource`]) replays the `mocap/frame` channel of a perch recording (read by
//!   perch-mcap's `read_recording`, not a second MCAP reader) at the recorded receive
//!   times or fast, once or looped: each frame as recorded, its receive time moved to now and
//!   its capture time keeping its recorded age ([`moved_to`]), through the same
//!   frame-sequence checks ([`Processor::replayed`]), so downstream sees what it saw live.
//!   Measured here: 200 frames (2 s recorded) replay fast in 0.07-0.2 s; at the recorded pace
//!   never early, p50 65 us late (tests/recording.rs). serde_json's `float_roundtrip` is on
//!   so the recorded f64s come back bit for bit.
//! - **Stats** (`mocap/stats`): Figures `decode` (receive to publish, ns) and the counters
//!   `datagrams`, `frames`, `malformed` (also logged, at most one warning a second),
//!   `gaps`, `duplicates` (repeated frame numbers), `out-of-order` (late frames),
//!   `restarts`, `other` (valid non-frame messages), `unversioned`, `timed-echo`,
//!   `timed-latency`; with a command channel also `connects`, `version-mismatch`,
//!   `model-defs`, `echoes`, `echo-bound-us` ([`stat_counters`]; 16 is the message's limit).
//! - **perch-natnet-sim** answers CONNECT, REQUEST_MODELDEF (`target_body_name`,
//!   `follower_body_name`, default "target"/"follower"), ECHOREQUEST and KEEPALIVE on
//!   `[natnet_sim] command_listen` when set ([`SimCommand`], on its own thread so an echo is
//!   stamped on arrival) and streams to its clients too.

mod capture;
mod config;
mod convert;
mod facts;
mod pace;
mod process;
mod recording;
mod run;
mod sim;
mod source;

pub use capture::{ticks_to_ns, Capture, CaptureError, CaptureStats, CapturedDatagram};
pub use config::{
    resolve, CommandConfig, MocapConfig, SectionError, SimConfig, SourceConfig, TimeChoice,
};
pub use convert::{
    capture_ns, capture_ns_echo, FrameMapper, TimeSource, ECHO_SLACK_NS, MAX_VELOCITY_GAP_NS,
};
pub use facts::{facts, FactsError, FactsOutlet, FACTS_PERIOD_NS};
pub use pace::{Event, Pace, POLL};
pub use process::{Counters, Outcome, Processor, RESTART_JUMP};
pub use recording::{moved_to, RecordingError, RecordingSource};
pub use run::{
    apply_session, open_source, run, stat_counters, Applied, RateLimit, RunError, RunSummary,
    PROCESS, UNRESOLVED_ID,
};
pub use sim::{
    run_sim, scene, sim_frame, ticks_at, NedPose, SimCommand, SimError, SimSummary, SIM_AGE_NS,
    SIM_CLIENT_TIMEOUT_NS,
};
pub use source::{stream_mismatch, LiveSource, ReplaySource, Source, SourceError};
