//! # perch-natnet: NatNet, the protocol of OptiTrack Motive
//!
//! A pure protocol library (no sockets, no clock, no IPC): the message types, a bounds-checked
//! decoder ([`decode`], [`decode_frame`]) and its mirror encoder ([`encode_frame`] and the
//! small messages) for NatNet 2.5 to 4.1; the command-channel client [`Session`] (CONNECT,
//! SERVERINFO, MODELDEF, KEEPALIVE, echo) as a state machine fed with datagrams and times,
//! with [`ClockSync`], the echo estimate of Motive's clock offset; and Motive's axes
//! ([`UpAxis`], [`position_to_ned`], [`quat_to_ned`]) mapped to perch's NED. perch's mocap
//! process decodes with it, the arena and `perch-natnet-sim` encode with it, and the
//! supervisor's preflight talks to Motive through [`Session`].
//!
//! ```
//! use perch_natnet::{decode_frame, encode_frame, position_to_ned, FrameOfData,
//!                    NatNetVersion, RigidBody, UpAxis};
//! // a Motive frame (Y-up) with body 2 at 1.5 m up and 0.2 m east
//! let mut frame = FrameOfData::empty(7);
//! frame.rigid_bodies.push(RigidBody {
//!     id: 2, position: [0.0, 1.5, 0.2], orientation: [0.0, 0.0, 0.0, 1.0],
//!     markers: vec![], mean_error: 0.0003, params: Some(1),
//! });
//! let datagram = encode_frame(&frame, NatNetVersion::V3_0).unwrap();
//! let decoded = decode_frame(&datagram, NatNetVersion::V3_0).unwrap();
//! assert_eq!(decoded.rigid_bodies, frame.rigid_bodies); // absent 3.0 fields come back as 0
//! let body = decoded.rigid_body(2).unwrap();
//! assert!(body.tracking_valid());
//! let ned = position_to_ned(body.position.map(f64::from), UpAxis::Y);
//! assert_eq!(ned, [0.0, 0.2f32 as f64, -1.5]);
//! ```
//!
//! ## Figures
//! Decode time per frame (`cargo bench -p perch-natnet --bench decode`, criterion, 2-core VM
//! shared with other builds, median of the 95 % interval): NatNet 3.0 Motive 2.1 fixture
//! (336 B) 618 ns; 4.1 encoder frame of two bodies (202 B) 499 ns; 2.5 Motive 1.5 fixture
//! (325 B, markers per body) 943 ns.
//!
//! ## Decisions
//! - **Our own decoder, not the `natnet` crate.** `natnet` 0.1 is young and covers NatNet
//!   3.0-4.1 only; perch's fixtures and arenas include Motive 1.x (NatNet 2.5-2.9). The decoder
//!   follows the SDK's `PacketClient.cpp` for 2.5-4.1 and is checked against real Motive
//!   packets of 2.5, 2.6, 2.7, 2.9 and 3.0 (tests/fixtures.rs); 3.1, 4.0 and 4.1 (no public
//!   capture exists) are tested by round trip against the encoder, and the encoder's 3.0, 4.0
//!   and 4.1 frames against the official SDK's Python decoder (sim/arena/tests/natnetsdk.rs).
//! - **Bounds-checked, never panics.** Every read checks its length; counts are checked against
//!   the bytes left before anything is allocated; a datagram whose header size differs from its
//!   length, or that has bytes left after the end-of-data tag (often a wrong version), is a
//!   [`DecodeError`] saying what and at which offset, counted by kind ([`DecodeError::kind`],
//!   [`Rejections`]). Random bytes and truncations of real packets are fuzzed by proptest
//!   (tests/roundtrip.rs), and mocap's tests/fuzz.rs runs a time-bounded campaign of mutations
//!   through the decoder and mocap's per-datagram path.
//!
//! ## Layout of the wire
//! The layout follows the NatNet SDK's `PacketClient.cpp` (the SDK's own reference decoder),
//! checked against real Motive packets (`fixtures/natnet/`, NatNet 2.5 to 3.0). Every
//! datagram is `u16 message id, u16 payload bytes, payload`, little-endian. What depends on the
//! NatNet version in a FRAMEOFDATA (message 7):
//!
//! | section | 2.5 | 2.6 | 2.7 | 2.9 | 3.0 / 3.1 / 4.0 | 4.1 |
//! |---|---|---|---|---|---|---|
//! | marker sets, other markers | yes | yes | yes | yes | yes | + byte size after each count |
//! | rigid body markers (pos, ids, sizes) | yes | yes | yes | yes | no | no |
//! | rigid body mean error | yes | yes | yes | yes | yes | yes |
//! | rigid body params (bit 0: tracked) | no | yes | yes | yes | yes | yes |
//! | skeletons (bones are rigid bodies) | yes | yes | yes | yes | yes | + size |
//! | assets | no | no | no | no | no | count, size (skipped) |
//! | labeled markers: params / residual | -/- | yes/- | yes/- | yes/- | yes/yes | yes/yes + size |
//! | force plates | no | no | no | yes | yes | + size |
//! | devices | no | no | no | no | yes | + size |
//! | software latency f32 | yes | yes | yes | yes | no | no |
//! | timecode, subframe | yes | yes | yes | yes | yes | yes |
//! | timestamp | none | f32 | f64 | f64 | f64 | f64 |
//! | camera mid-exposure, data received, transmit ticks (u64) | no | no | no | no | yes | yes |
//! | precision timestamp (u32 s, u32 fraction) | no | no | no | no | no | yes |
//! | frame params i16 | no | yes | yes | yes | yes | yes |
//! | end-of-data tag i32 | yes | yes | yes | yes | yes | yes |
//!
//! The 2.5 column (no timestamp and no params) is what Motive 1.5 really sent (the fixture
//! `frame-motive-1.5.0-001.bin`), whatever older SDK samples print. Skeleton bones before 3.0
//! carry markers like rigid bodies do; no fixture has a skeleton, so that part follows the SDK
//! only.

mod axes;
mod decode;
mod encode;
mod reader;
mod session;

pub use axes::{
    position_from_ned, position_to_ned, quat_from_ned, quat_to_ned, UnknownUpAxis, UpAxis,
};
pub use decode::*;
pub use encode::*;
pub use session::{
    client_sender, ticks_ns, ClockSync, EchoRejected, EchoSample, Session, SessionConfig,
    SessionCounters, Update, ECHO_WINDOW, MAX_ECHO_RTT_NS,
};

use std::fmt;
use std::net::Ipv4Addr;

/// NatNet's data port: Motive sends its frames from it (unicast and multicast alike).
pub const NATNET_DATA_PORT: u16 = 1511;
/// NatNet's command port (CONNECT, SERVERINFO, MODELDEF, KEEPALIVE and echo travel there).
pub const NATNET_COMMAND_PORT: u16 = 1510;

/// NatNet message ids (`u16` at the start of every datagram).
pub mod message_id {
    /// A client asks to connect (unicast).
    pub const CONNECT: u16 = 0;
    /// The server's answer to CONNECT: application, versions, clock, ports.
    pub const SERVERINFO: u16 = 1;
    /// A text command.
    pub const REQUEST: u16 = 2;
    /// The answer to a REQUEST.
    pub const RESPONSE: u16 = 3;
    /// A client asks for the data descriptions.
    pub const REQUEST_MODELDEF: u16 = 4;
    /// The data descriptions (marker sets, rigid bodies, skeletons, ...).
    pub const MODELDEF: u16 = 5;
    /// A client asks for one frame.
    pub const REQUEST_FRAMEOFDATA: u16 = 6;
    /// One frame of motion-capture data.
    pub const FRAMEOFDATA: u16 = 7;
    /// A text message.
    pub const MESSAGESTRING: u16 = 8;
    /// A client disconnects.
    pub const DISCONNECT: u16 = 9;
    /// A unicast client keeps its subscription alive.
    pub const KEEPALIVE: u16 = 10;
    /// The server dropped a silent client.
    pub const DISCONNECTBYTIMEOUT: u16 = 11;
    /// A clock-synchronisation request (client stamp).
    pub const ECHOREQUEST: u16 = 12;
    /// The answer: the client's stamp and the server's receive time.
    pub const ECHORESPONSE: u16 = 13;
    /// A client looks for servers (broadcast).
    pub const DISCOVERY: u16 = 14;
    /// The server did not understand a request.
    pub const UNRECOGNIZED_REQUEST: u16 = 100;
}

/// A rigid body chosen by its Motive streaming id or by its name (mapped to an id by
/// MODELDEF: [`Session::body_id`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BodyRef {
    /// Motive's streaming id.
    Id(i32),
    /// The rigid body's name in Motive (exact match).
    Name(String),
}

/// A NatNet protocol version this decoder supports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct NatNetVersion {
    /// Major version.
    pub major: u8,
    /// Minor version.
    pub minor: u8,
}

impl NatNetVersion {
    /// NatNet 2.5 (Motive 1.5).
    pub const V2_5: Self = Self::new(2, 5);
    /// NatNet 2.6 (Motive 1.6).
    pub const V2_6: Self = Self::new(2, 6);
    /// NatNet 2.7 (Motive 1.7).
    pub const V2_7: Self = Self::new(2, 7);
    /// NatNet 2.9 (Motive 1.9).
    pub const V2_9: Self = Self::new(2, 9);
    /// NatNet 3.0 (Motive 2.0, 2.1).
    pub const V3_0: Self = Self::new(3, 0);
    /// NatNet 3.1 (Motive 2.2).
    pub const V3_1: Self = Self::new(3, 1);
    /// NatNet 4.0 (Motive 3.0).
    pub const V4_0: Self = Self::new(4, 0);
    /// NatNet 4.1 (Motive 3.1 and later).
    pub const V4_1: Self = Self::new(4, 1);
    /// Every supported version, oldest first.
    pub const SUPPORTED: [Self; 8] = [
        Self::V2_5,
        Self::V2_6,
        Self::V2_7,
        Self::V2_9,
        Self::V3_0,
        Self::V3_1,
        Self::V4_0,
        Self::V4_1,
    ];

    const fn new(major: u8, minor: u8) -> Self {
        Self { major, minor }
    }
    /// True when this version is `major.minor` or later.
    pub fn at_least(self, major: u8, minor: u8) -> bool {
        (self.major, self.minor) >= (major, minor)
    }
    /// 4.1 and later: a section byte size follows every count.
    pub fn has_section_sizes(self) -> bool {
        self.at_least(4, 1)
    }
    /// The supported version for a SERVERINFO's `NatNetVersion` bytes, if any.
    pub fn from_bytes(v: [u8; 4]) -> Option<Self> {
        Self::SUPPORTED
            .into_iter()
            .find(|s| s.major == v[0] && s.minor == v[1])
    }
}

impl fmt::Display for NatNetVersion {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}.{}", self.major, self.minor)
    }
}

/// A NatNet version string that is not one of [`NatNetVersion::SUPPORTED`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("NatNet version `{given}` is not supported: expected one of 2.5, 2.6, 2.7, 2.9, 3.0, 3.1, 4.0, 4.1")]
pub struct UnsupportedVersion {
    /// What was given.
    pub given: String,
}

impl std::str::FromStr for NatNetVersion {
    type Err = UnsupportedVersion;
    fn from_str(s: &str) -> Result<Self, UnsupportedVersion> {
        let t = s.trim();
        // accept "3.0", "3.0.0.0" and "3.0.0"
        let mut parts = t.split('.');
        let parse = |p: Option<&str>| p.and_then(|p| p.parse::<u8>().ok());
        let (major, minor) = (parse(parts.next()), parse(parts.next()));
        let rest_zero = parts.all(|p| p == "0");
        match (major, minor) {
            (Some(major), Some(minor)) if rest_zero => Self::SUPPORTED
                .into_iter()
                .find(|v| v.major == major && v.minor == minor)
                .ok_or_else(|| UnsupportedVersion { given: s.into() }),
            _ => Err(UnsupportedVersion { given: s.into() }),
        }
    }
}

/// Decoding a NatNet datagram failed. Offsets count from the first byte of the datagram
/// (the message id), so they match a hex dump of the packet.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// A field runs past the end of the data.
    #[error("truncated: {what} needs {need} bytes at offset {offset}, only {have} left")]
    Truncated {
        /// The field.
        what: &'static str,
        /// Where it starts.
        offset: usize,
        /// Bytes it needs.
        need: usize,
        /// Bytes left.
        have: usize,
    },
    /// A count is negative or larger than the bytes left can hold.
    #[error("bad count: {what} = {count} at offset {offset} ({reason})")]
    BadCount {
        /// The count.
        what: &'static str,
        /// Where it is.
        offset: usize,
        /// Its value.
        count: i64,
        /// Why it is refused.
        reason: &'static str,
    },
    /// A string has no terminating NUL before the end of the data.
    #[error("unterminated string: {what} at offset {offset} has no NUL in the {have} bytes left")]
    UnterminatedString {
        /// The field.
        what: &'static str,
        /// Where it starts.
        offset: usize,
        /// Bytes left.
        have: usize,
    },
    /// The datagram's length disagrees with the payload size in its header.
    #[error("length mismatch: the header at offset 2 announces {declared} payload bytes, the datagram carries {actual}")]
    LengthMismatch {
        /// The header's payload size.
        declared: usize,
        /// The datagram's payload bytes (its length - 4).
        actual: usize,
    },
    /// The datagram is not the message that was asked for.
    #[error("unexpected message: id {got} at offset 0 where {expected} was expected")]
    UnexpectedMessage {
        /// The message expected.
        expected: &'static str,
        /// The id read.
        got: u16,
    },
    /// A 4.1 section's declared byte size disagrees with its contents.
    #[error("section size: {what} at offset {offset} declares {declared} bytes, its contents take {used}")]
    SectionSize {
        /// The section.
        what: &'static str,
        /// Where the size field is.
        offset: usize,
        /// The declared size.
        declared: usize,
        /// What the contents took.
        used: usize,
    },
    /// Bytes are left after the end of the message (often: the wrong `natnet_version`).
    #[error("{extra} trailing bytes at offset {offset} after the end of the {what} (is natnet_version right?)")]
    TrailingBytes {
        /// The message.
        what: &'static str,
        /// Where the surplus starts.
        offset: usize,
        /// How many bytes.
        extra: usize,
    },
    /// A data description of a type this decoder does not know (before 4.1 it cannot be skipped).
    #[error("unknown data description type {kind} at offset {offset}")]
    UnknownDescription {
        /// The type read.
        kind: i32,
        /// Where it is.
        offset: usize,
    },
}

impl DecodeError {
    /// The kinds of rejection, in [`DecodeError::kind_index`] order (the names the stats,
    /// the exit log and the fuzz harness count them by).
    pub const KINDS: [&'static str; 8] = [
        "truncated",
        "bad-count",
        "unterminated-string",
        "length-mismatch",
        "unexpected-message",
        "section-size",
        "trailing-bytes",
        "unknown-description",
    ];

    /// The index of this error's kind in [`DecodeError::KINDS`].
    pub fn kind_index(&self) -> usize {
        match self {
            DecodeError::Truncated { .. } => 0,
            DecodeError::BadCount { .. } => 1,
            DecodeError::UnterminatedString { .. } => 2,
            DecodeError::LengthMismatch { .. } => 3,
            DecodeError::UnexpectedMessage { .. } => 4,
            DecodeError::SectionSize { .. } => 5,
            DecodeError::TrailingBytes { .. } => 6,
            DecodeError::UnknownDescription { .. } => 7,
        }
    }

    /// This error's kind, e.g. `"truncated"`.
    pub fn kind(&self) -> &'static str {
        Self::KINDS[self.kind_index()]
    }
}

/// Rejected datagrams counted by [`DecodeError::kind`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Rejections {
    counts: [u64; DecodeError::KINDS.len()],
}

impl Rejections {
    /// Counts one rejection.
    pub fn add(&mut self, e: &DecodeError) {
        self.counts[e.kind_index()] += 1;
    }
    /// The count of one kind (0 for a name that is not a kind).
    pub fn get(&self, kind: &str) -> u64 {
        DecodeError::KINDS
            .iter()
            .position(|k| *k == kind)
            .map_or(0, |i| self.counts[i])
    }
    /// Every kind and its count, in [`DecodeError::KINDS`] order.
    pub fn iter(&self) -> impl Iterator<Item = (&'static str, u64)> + '_ {
        DecodeError::KINDS
            .iter()
            .copied()
            .zip(self.counts.iter().copied())
    }
    /// All rejections.
    pub fn total(&self) -> u64 {
        self.counts.iter().sum()
    }
    /// The kinds seen, as `kind=count` separated by spaces (for logs).
    pub fn summary(&self) -> String {
        let v: Vec<String> = self
            .iter()
            .filter(|(_, n)| *n > 0)
            .map(|(k, n)| format!("{k}={n}"))
            .collect();
        if v.is_empty() {
            "none".into()
        } else {
            v.join(" ")
        }
    }
}

/// Encoding a message failed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EncodeError {
    /// The payload does not fit the header's u16 size.
    #[error("the {what} payload is {len} bytes, more than the 65535 a NatNet header can announce")]
    TooLarge {
        /// The message.
        what: &'static str,
        /// Its payload size.
        len: usize,
    },
    /// A string holds a NUL byte, which would end it early on the wire.
    #[error("the {what} `{text}` contains a NUL byte")]
    NulInString {
        /// The field.
        what: &'static str,
        /// Its text.
        text: String,
    },
}

/// The `sSender` block of CONNECT, SERVERINFO and DISCOVERY: an application and its versions.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Sender {
    /// The application's name (256-byte NUL-padded field), e.g. `Motive`, `NatNetLib`.
    pub app_name: String,
    /// The application's version `[major, minor, build, revision]`.
    pub app_version: [u8; 4],
    /// Its NatNet version `[major, minor, build, revision]`.
    pub natnet_version: [u8; 4],
}

/// SERVERINFO (id 1): the server's identity and, from NatNet 3.0, its clock and data stream.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServerInfo {
    /// Application and versions.
    pub sender: Sender,
    /// Clock and stream (absent in the 264-byte 2.x form).
    pub stream: Option<ServerStream>,
}

/// The NatNet 3.0+ part of SERVERINFO.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServerStream {
    /// The server's high-resolution clock (camera ticks per second).
    pub clock_hz: u64,
    /// The data port.
    pub data_port: u16,
    /// True when frames are multicast.
    pub multicast: bool,
    /// The multicast group.
    pub multicast_group: Ipv4Addr,
}

/// One marker set of a frame.
#[derive(Debug, Clone, PartialEq)]
pub struct MarkerSet {
    /// Its name (`all` holds every labelled marker).
    pub name: String,
    /// Marker positions (Motive frame, metres).
    pub markers: Vec<[f32; 3]>,
}

/// A marker attached to a rigid body (NatNet before 3.0 only).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigidBodyMarker {
    /// Position (Motive frame, metres).
    pub position: [f32; 3],
    /// Marker id.
    pub id: i32,
    /// Marker size (metres).
    pub size: f32,
}

/// One rigid body of a frame, as Motive sent it (Motive's frame, not NED).
#[derive(Debug, Clone, PartialEq)]
pub struct RigidBody {
    /// The rigid-body id (Motive's streaming id).
    pub id: i32,
    /// Position (metres).
    pub position: [f32; 3],
    /// Orientation quaternion in NatNet's order `[qx, qy, qz, qw]`.
    pub orientation: [f32; 4],
    /// Its markers (NatNet before 3.0; empty from 3.0).
    pub markers: Vec<RigidBodyMarker>,
    /// Mean marker error (metres).
    pub mean_error: f32,
    /// Tracking params (NatNet 2.6+): bit 0 = tracked in this frame. `None` in 2.5.
    pub params: Option<i16>,
}

impl RigidBody {
    /// True when Motive tracked the body in this frame (params bit 0). NatNet 2.5 carries no
    /// flag: a body present in a 2.5 frame is taken as tracked.
    pub fn tracking_valid(&self) -> bool {
        self.params.is_none_or(|p| p & 0x01 != 0)
    }
}

/// A skeleton of a frame: its bones are rigid bodies.
#[derive(Debug, Clone, PartialEq)]
pub struct Skeleton {
    /// The skeleton id.
    pub id: i32,
    /// The bones.
    pub bones: Vec<RigidBody>,
}

/// A labeled marker of a frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LabeledMarker {
    /// Marker id (for a legacy-labelled asset marker: asset id << 16 | member id).
    pub id: i32,
    /// Position (metres).
    pub position: [f32; 3],
    /// Size (metres).
    pub size: f32,
    /// Params (2.6+): 1 occluded, 2 point-cloud solved, 4 model solved, 8 has model,
    /// 0x10 unlabeled, 0x20 active.
    pub params: Option<i16>,
    /// Residual (3.0+), metres.
    pub residual: Option<f32>,
}

impl LabeledMarker {
    /// The asset (model) id of a legacy-labelled marker id.
    pub fn model_id(&self) -> i32 {
        self.id >> 16
    }
    /// The member (marker) id.
    pub fn marker_id(&self) -> i32 {
        self.id & 0xffff
    }
}

/// A force plate or device of a frame: channels of analog samples.
#[derive(Debug, Clone, PartialEq)]
pub struct AnalogData {
    /// The plate or device id.
    pub id: i32,
    /// Per channel, the samples of this mocap frame.
    pub channels: Vec<Vec<f32>>,
}

/// The 4.1 assets section, kept as its raw bytes (this decoder does not need its contents).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RawSection {
    /// The element count.
    pub count: i32,
    /// The section's bytes.
    pub bytes: Vec<u8>,
}

/// The high-resolution camera clock stamps of a frame (NatNet 3.0+), in ticks of the clock of
/// [`ServerStream::clock_hz`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CameraTicks {
    /// Mid-exposure of the cameras.
    pub mid_exposure: u64,
    /// When the camera data reached Motive.
    pub data_received: u64,
    /// When Motive sent the frame.
    pub transmit: u64,
}

impl CameraTicks {
    /// System latency (transmit - mid-exposure) in seconds, if the clock is known and the
    /// stamps are ordered.
    pub fn latency_s(&self, clock_hz: u64) -> Option<f64> {
        if clock_hz == 0 || self.transmit < self.mid_exposure {
            return None;
        }
        Some((self.transmit - self.mid_exposure) as f64 / clock_hz as f64)
    }
}

/// The PTP-style precision timestamp of a frame (NatNet 4.1+).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PrecisionTimestamp {
    /// Seconds.
    pub secs: u32,
    /// Fractional seconds.
    pub fraction: u32,
}

/// FRAMEOFDATA (id 7): one frame of motion-capture data, everything NatNet carries.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameOfData {
    /// Motive's frame number.
    pub frame_number: i32,
    /// Marker sets.
    pub marker_sets: Vec<MarkerSet>,
    /// Legacy "other" (unlabeled) markers.
    pub other_markers: Vec<[f32; 3]>,
    /// Rigid bodies.
    pub rigid_bodies: Vec<RigidBody>,
    /// Skeletons.
    pub skeletons: Vec<Skeleton>,
    /// Assets (4.1+), raw.
    pub assets: Option<RawSection>,
    /// Labeled markers.
    pub labeled_markers: Vec<LabeledMarker>,
    /// Force plates (2.9+).
    pub force_plates: Vec<AnalogData>,
    /// Devices (3.0+).
    pub devices: Vec<AnalogData>,
    /// Software latency, seconds (before 3.0).
    pub software_latency: Option<f32>,
    /// SMPTE timecode.
    pub timecode: u32,
    /// Timecode subframe.
    pub timecode_subframe: u32,
    /// Motive's timestamp, seconds (2.6+; f32 in 2.6).
    pub timestamp: Option<f64>,
    /// Camera clock stamps (3.0+).
    pub ticks: Option<CameraTicks>,
    /// Precision timestamp (4.1+).
    pub precision_timestamp: Option<PrecisionTimestamp>,
    /// Frame params (2.6+): 1 recording, 2 tracked models changed, 4 bitstream changed.
    pub params: Option<i16>,
}

impl FrameOfData {
    /// An empty frame (no data sets), for building frames to send.
    pub fn empty(frame_number: i32) -> Self {
        Self {
            frame_number,
            marker_sets: Vec::new(),
            other_markers: Vec::new(),
            rigid_bodies: Vec::new(),
            skeletons: Vec::new(),
            assets: None,
            labeled_markers: Vec::new(),
            force_plates: Vec::new(),
            devices: Vec::new(),
            software_latency: None,
            timecode: 0,
            timecode_subframe: 0,
            timestamp: None,
            ticks: None,
            precision_timestamp: None,
            params: None,
        }
    }
    /// The rigid body with this id, if the frame has it.
    pub fn rigid_body(&self, id: i32) -> Option<&RigidBody> {
        self.rigid_bodies.iter().find(|b| b.id == id)
    }
}

/// A marker of a rigid-body description.
#[derive(Debug, Clone, PartialEq)]
pub struct MarkerDescription {
    /// Offset from the body's origin (metres).
    pub offset: [f32; 3],
    /// Active marker label (0 for passive markers).
    pub active_label: i32,
    /// Its name (4.0+).
    pub name: Option<String>,
}

/// A rigid body of MODELDEF.
#[derive(Debug, Clone, PartialEq)]
pub struct RigidBodyDescription {
    /// Its name.
    pub name: String,
    /// Its streaming id (the `id` of [`RigidBody`]).
    pub id: i32,
    /// Parent id (-1: none).
    pub parent_id: i32,
    /// Offset from the parent.
    pub offset: [f32; 3],
    /// Its markers (3.0+).
    pub markers: Vec<MarkerDescription>,
}

/// One data description of MODELDEF (id 5).
#[derive(Debug, Clone, PartialEq)]
pub enum DataDescription {
    /// Type 0: a marker set and its marker names.
    MarkerSet {
        /// Its name.
        name: String,
        /// Its markers' names.
        markers: Vec<String>,
    },
    /// Type 1: a rigid body.
    RigidBody(RigidBodyDescription),
    /// Type 2: a skeleton and its bones.
    Skeleton {
        /// Its name.
        name: String,
        /// Its id.
        id: i32,
        /// Its bones.
        bones: Vec<RigidBodyDescription>,
    },
    /// Type 3: a force plate.
    ForcePlate {
        /// Its id.
        id: i32,
        /// Its serial number.
        serial: String,
        /// Its channel names.
        channels: Vec<String>,
    },
    /// Type 4: a peripheral device.
    Device {
        /// Its id.
        id: i32,
        /// Its name.
        name: String,
        /// Its serial number.
        serial: String,
        /// Its channel names.
        channels: Vec<String>,
    },
    /// Type 5: a camera.
    Camera {
        /// Its name.
        name: String,
        /// Position.
        position: [f32; 3],
        /// Orientation `[qx, qy, qz, qw]`.
        orientation: [f32; 4],
    },
    /// A description skipped by its 4.1 byte size (assets, type 6, and unknown types).
    Skipped {
        /// Its type.
        kind: i32,
        /// Its size.
        bytes: usize,
    },
}

/// A decoded NatNet message.
#[derive(Debug, Clone, PartialEq)]
pub enum Message {
    /// CONNECT (0) from a client.
    Connect(Sender),
    /// SERVERINFO (1).
    ServerInfo(ServerInfo),
    /// REQUEST_MODELDEF (4).
    RequestModelDef,
    /// MODELDEF (5).
    ModelDef(Vec<DataDescription>),
    /// FRAMEOFDATA (7), boxed: a frame is far bigger than the other messages.
    FrameOfData(Box<FrameOfData>),
    /// ECHOREQUEST (12): the client's stamp.
    EchoRequest {
        /// The client's stamp.
        stamp: u64,
    },
    /// ECHORESPONSE (13).
    EchoResponse {
        /// The request's stamp, echoed.
        request_stamp: u64,
        /// The server's clock when the request arrived (ticks).
        received_stamp: u64,
    },
    /// DISCOVERY (14) from a client.
    Discovery(Sender),
    /// Any other message, not decoded further.
    Other {
        /// Its id.
        id: u16,
        /// Its payload size.
        payload_len: usize,
    },
}
