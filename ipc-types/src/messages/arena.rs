//! What the simulated arena publishes and takes: the ground truth of both bodies
//! (`arena/truth`) and the faults to inject (`arena/fault`).

use super::VEHICLES;
use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

/// One vehicle's true state in the simulated arena.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
pub struct TrueBody {
    /// True position of the rigid-body origin, NED, metres.
    pub position: [f64; 3],
    /// True velocity, NED, m/s.
    pub velocity: [f64; 3],
    /// True acceleration, NED, m/s².
    pub accel: [f64; 3],
    /// True attitude `[w, x, y, z]`, body FRD to NED.
    pub quat_wxyz: [f64; 4],
    /// Collective thrust, newtons.
    pub thrust_n: f64,
    /// Armed (1) or not (0).
    pub armed: u8,
    /// PX4 main mode of the simulated autopilot (custom_mode >> 16 & 0xff).
    pub main_mode: u8,
    /// 1 while a failsafe (offboard loss, vision loss) is active.
    pub failsafe: u8,
    /// MAV_LANDED_STATE of the simulated land detector.
    pub landed_state: u8,
    /// Explicit padding, always 0.
    pub _pad: [u8; 4],
}

/// `perch/v1/<ns>/arena/truth`: the simulated arena's ground truth (for tests and recording;
/// the pipeline itself never reads it).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("perch.v1.ArenaTruth")]
#[repr(C)]
pub struct ArenaTruth {
    /// This publisher's sequence number.
    pub seq: u64,
    /// When this sample was published, CLOCK_MONOTONIC ns.
    pub publish_ns: u64,
    /// Simulated time since the arena started, ns.
    pub sim_ns: u64,
    /// `[target, follower]`.
    pub bodies: [TrueBody; VEHICLES],
    /// Simulated time of the latest touchdown of the follower on the platform, ns (0: none yet;
    /// a new one is recorded at each contact after the follower was 5 cm or more above it).
    pub touchdown_sim_ns: u64,
    /// Relative vertical speed at that touchdown, dz_r = dD_t - dD_f, m/s (negative when closing).
    pub touchdown_dz_r: f64,
    /// Horizontal offset of the follower from the platform centre at touchdown, metres.
    pub touchdown_offset_m: f64,
    /// 1 while the follower's gear rests on the platform.
    pub in_contact: u8,
    /// 1 if the follower touched the platform's edge or missed it (fell past it).
    pub off_platform: u8,
    /// Explicit padding, always 0.
    pub _pad: [u8; 2],
    /// The low 32 bits of the `id` of the last [`ArenaFault`] the arena read (0 when none
    /// since it started): its acknowledgement. Fills what was padding (v1's layout).
    #[serde(default)]
    pub fault_ack: u32,
}

wire_enum!(
    /// What an [`ArenaFault`] injects into the simulated arena.
    FaultKind {
        /// No mocap frames at all (every body) for the duration.
        MocapDropout = 0 => "dropout",
        /// One body's tracking-valid flag off (NatNet's `tracking_valid`), its pose still sent.
        TrackingLost = 1 => "tracking-lost",
        /// One body's position NaN in every frame.
        NanPose = 2 => "nan",
        /// One body's pose frozen: the values of the fault's first frame repeated bit for bit.
        Frozen = 3 => "frozen",
        /// An external force `force_n` (NED, N) on one body (the follower by default).
        Gust = 4 => "gust",
        /// Every MAVLink datagram to and from one vehicle dropped (both directions).
        LinkCut = 5 => "link-cut",
    }
);

/// [`ArenaFault::body`] for "every body / both vehicles".
pub const FAULT_ALL_BODIES: u8 = 255;

/// `perch/v1/<ns>/arena/fault`: a fault for the simulated arena to inject now, for
/// `duration_ms` (tests and `perch fault`). The arena applies it at its next tick, ignores
/// requests published before it started (the service's history) and repeats of an `id`.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("perch.v1.ArenaFault")]
#[repr(C)]
pub struct ArenaFault {
    /// A request id (unique per request; the publisher's clock is fine).
    pub id: u64,
    /// When it was requested, CLOCK_MONOTONIC ns.
    pub publish_ns: u64,
    /// The force of a gust, NED, newtons (other kinds: 0).
    pub force_n: [f64; 3],
    /// How long it lasts from when the arena applies it, ms (> 0).
    pub duration_ms: u32,
    /// [`FaultKind`] as u8.
    pub kind: u8,
    /// The body or vehicle: [`BODY_TARGET`](crate::BODY_TARGET), [`BODY_FOLLOWER`](crate::BODY_FOLLOWER) or [`FAULT_ALL_BODIES`]
    /// (ignored by a dropout, which takes every body).
    pub body: u8,
    /// Explicit padding, always 0.
    pub _pad: [u8; 2],
}
