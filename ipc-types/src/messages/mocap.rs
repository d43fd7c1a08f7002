//! What mocap publishes: both rigid bodies of a motion-capture frame (`mocap/frame`).

use super::VEHICLES;
use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

/// One rigid body's pose as mocap saw it, in NED.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
pub struct BodyPose {
    /// Position, NED, metres.
    pub position: [f64; 3],
    /// Velocity, NED, m/s, by finite difference of consecutive frames (0 when unknown).
    pub velocity: [f64; 3],
    /// Attitude quaternion `[w, x, y, z]`, body FRD to NED.
    pub quat_wxyz: [f64; 4],
    /// Motive's mean marker error, metres.
    pub mean_error_m: f32,
    /// The Motive rigid-body id.
    pub id: i32,
    /// 1 when Motive tracked the body in this frame, 0 otherwise.
    pub valid: u8,
    /// Explicit padding, always 0.
    pub _pad: [u8; 7],
}

impl BodyPose {
    /// True when the body was tracked in this frame.
    pub fn is_valid(&self) -> bool {
        self.valid != 0
    }
    /// True when every number is finite.
    pub fn is_finite(&self) -> bool {
        self.position
            .iter()
            .chain(&self.velocity)
            .chain(&self.quat_wxyz)
            .all(|v| v.is_finite())
    }
}

/// `perch/v1/<ns>/mocap/frame`: both rigid bodies of one NatNet frame.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("perch.v1.MocapFrame")]
#[repr(C)]
pub struct MocapFrame {
    /// This publisher's sequence number (1, 2, ...).
    pub seq: u64,
    /// Motive's frame number (the input this frame was computed from).
    pub frame_number: u64,
    /// Estimated mid-exposure time of the cameras, CLOCK_MONOTONIC ns.
    pub capture_ns: u64,
    /// When the datagram was received by mocap, CLOCK_MONOTONIC ns: for a live source the
    /// kernel's receive stamp of the NatNet datagram (`SO_TIMESTAMPNS`, carried onto
    /// CLOCK_MONOTONIC), so it does not include mocap's own wake-up; the time of the read when
    /// the socket gave no stamp; for a replay, when the frame was due.
    pub receive_ns: u64,
    /// When this sample was published, CLOCK_MONOTONIC ns.
    pub publish_ns: u64,
    /// `[target, follower]`, see [`BODY_TARGET`](crate::BODY_TARGET) and [`BODY_FOLLOWER`](crate::BODY_FOLLOWER).
    pub bodies: [BodyPose; VEHICLES],
}
