//! Helpers shared by the per-concern tests (exact binary values, as in checks.rs).
#![allow(dead_code)]

use perch_ipc::{
    BodyPose, FlightState, MocapFrame, OperatorOp, OperatorRequest, Phase, SafetyState, Setpoint,
    VehicleState, VehicleStatus, BODY_FOLLOWER, BODY_TARGET,
};
use perch_safety::*;

pub const MS: u64 = 1_000_000;
pub const T0: u64 = 1_000_000_000_000;
pub const OFFBOARD: u32 = 6 << 16;

pub const TGT: [f64; 3] = [1.0, 2.0, -1.5];
pub const FOL: [f64; 3] = [1.0, 2.0, -2.5];

pub fn cfg() -> SafetyConfig {
    SafetyConfig::default()
}

pub fn pose(p: [f64; 3]) -> BodyPose {
    BodyPose {
        position: p,
        quat_wxyz: [1.0, 0.0, 0.0, 0.0],
        valid: 1,
        ..Default::default()
    }
}

pub fn frame(seq: u64, capture_ns: u64, t: [f64; 3], f: [f64; 3]) -> MocapFrame {
    MocapFrame {
        seq,
        frame_number: seq,
        capture_ns,
        receive_ns: capture_ns + MS,
        publish_ns: capture_ns + MS,
        bodies: [pose(t), pose(f)],
    }
}

/// A frame whose poses differ from any other seq by a sub-millimetre dither (never frozen).
pub fn noisy(seq: u64, capture_ns: u64, t: [f64; 3], f: [f64; 3]) -> MocapFrame {
    let e = (seq % 7) as f64 * 1e-4;
    frame(
        seq,
        capture_ns,
        [t[0] + e, t[1], t[2]],
        [f[0], f[1] + e, f[2]],
    )
}

pub fn setpoint(seq: u64, pub_ns: u64, phase: Phase, t: [f64; 3], f: [f64; 3]) -> Setpoint {
    let mut s = Setpoint {
        seq,
        tick: seq * 2,
        tick_ns: pub_ns - MS / 2,
        publish_ns: pub_ns,
        phase: phase as u8,
        law: 1,
        ..Default::default()
    };
    s.vehicles[BODY_TARGET].position = t;
    s.vehicles[BODY_FOLLOWER].position = f;
    for v in &mut s.vehicles {
        v.valid = 1;
        v.type_mask = 2552;
    }
    s.reference.z_r = t[2] - f[2];
    s
}

pub fn vehicle(link_ok: u8, armed: u8, custom_mode: u32, flight: FlightState) -> VehicleState {
    VehicleState {
        last_heartbeat_ns: T0,
        heartbeats: 10,
        link_ok,
        armed,
        custom_mode,
        flight: flight as u8,
        ..Default::default()
    }
}

pub fn status(t: VehicleState, f: VehicleState) -> VehicleStatus {
    VehicleStatus {
        seq: 1,
        publish_ns: T0,
        vehicles: [t, f],
        ..Default::default()
    }
}

/// Both vehicles armed, in OFFBOARD, flying, link up.
pub fn flying() -> VehicleStatus {
    let v = vehicle(1, 1, OFFBOARD, FlightState::Flying);
    status(v, v)
}

pub fn state(d: &Decision) -> SafetyState {
    SafetyState::try_from(d.verdict.state).expect("state")
}

pub fn op(op: OperatorOp) -> OperatorRequest {
    OperatorRequest {
        id: 1,
        publish_ns: T0,
        op: op as u8,
        law: 0,
        feed_forward: 0,
        _pad: [0; 5],
    }
}

pub fn limits(c: &SafetyConfig) -> Limits {
    Limits::from_config(c).expect("valid config")
}
