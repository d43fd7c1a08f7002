//! Building the outgoing MAVLink messages: pure functions, no I/O.
//!
//! rust-mavlink's `DEFAULT` of a bitflag or enum is its *first variant*, not zero
//! (`PositionTargetTypemask::DEFAULT` ignores x, `MavModeFlag::DEFAULT` says armed,
//! `MavFrame::DEFAULT` is GLOBAL), so every field of every message is set here explicitly and
//! nothing is taken from `DEFAULT`.

use mavlink::dialects::common::{
    MavAutopilot, MavEstimatorType, MavFrame, MavMessage, MavModeFlag, MavState, MavType,
    PositionTargetTypemask, HEARTBEAT_DATA, ODOMETRY_DATA, SET_POSITION_TARGET_LOCAL_NED_DATA,
    VISION_POSITION_ESTIMATE_DATA,
};
use nalgebra::{Quaternion, UnitQuaternion};
use perch_ipc::{BodyPose, VehicleSetpoint};

/// POSITION_TARGET_TYPEMASK for position (and yaw) only: velocity, acceleration and yaw rate
/// ignored (8 + 16 + 32 + 64 + 128 + 256 + 2048). What the paper flew, and what a link hold sends.
pub const TYPE_MASK_POSITION: u16 = 2552;
/// POSITION_TARGET_TYPEMASK for position with velocity and acceleration feed-forward: only the
/// yaw rate ignored (2048).
pub const TYPE_MASK_FULL: u16 = 2048;

/// The three "ignore position" bits: perch streams position setpoints, a mask that drops the
/// position would turn a hold into a drift.
const POSITION_IGNORE: u16 = 1 | 2 | 4;
/// "afx, afy, afz are forces": perch's accelerations are m/s², never forces.
const FORCE_SET: u16 = 512;

/// Where a message goes: the vehicle's system and component id.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Target {
    /// MAVLink system id of the vehicle.
    pub system: u8,
    /// MAVLink component id of its autopilot.
    pub component: u8,
}

/// A setpoint or pose that cannot become a MAVLink message.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum EncodeError {
    /// The type mask has bits POSITION_TARGET_TYPEMASK does not define.
    #[error("type_mask {0} (0x{0:04x}) has bits POSITION_TARGET_TYPEMASK does not define (only bits 0-11 exist)")]
    UnknownTypeMaskBits(u16),
    /// The type mask ignores a position axis.
    #[error("type_mask {0} ignores the position: perch sends position setpoints only")]
    PositionIgnored(u16),
    /// The type mask says the accelerations are forces.
    #[error("type_mask {0} sets FORCE_SET: perch's accelerations are m/s², not forces")]
    ForceSet(u16),
    /// A setpoint number is NaN or infinite.
    #[error("the setpoint holds NaN or infinite values")]
    SetpointNonFinite,
    /// A pose number is NaN or infinite.
    #[error("the pose holds NaN or infinite values")]
    PoseNonFinite,
    /// The attitude quaternion is far from unit length (a corrupted pose).
    #[error("the attitude quaternion has norm {0:.3}, not 1")]
    BadQuaternion(f64),
}

/// The POSITION_TARGET_TYPEMASK of `bits`, built from the bits (never from `DEFAULT`).
/// Refuses undefined bits, an ignored position axis and FORCE_SET.
pub fn type_mask(bits: u16) -> Result<PositionTargetTypemask, EncodeError> {
    let mask =
        PositionTargetTypemask::from_bits(bits).ok_or(EncodeError::UnknownTypeMaskBits(bits))?;
    if bits & POSITION_IGNORE != 0 {
        return Err(EncodeError::PositionIgnored(bits));
    }
    if bits & FORCE_SET != 0 {
        return Err(EncodeError::ForceSet(bits));
    }
    Ok(mask)
}

/// Checks that a setpoint can be sent: finite numbers and an acceptable type mask.
pub fn check_setpoint(sp: &VehicleSetpoint) -> Result<PositionTargetTypemask, EncodeError> {
    if !sp.is_finite() {
        return Err(EncodeError::SetpointNonFinite);
    }
    type_mask(sp.type_mask)
}

/// SET_POSITION_TARGET_LOCAL_NED for one vehicle: the setpoint's position, velocity and
/// acceleration feed-forward and yaw, its type mask, `MAV_FRAME_LOCAL_NED`, addressed to
/// `target`, stamped `time_boot_ms` (ms since the link started). The yaw rate is 0 (always
/// ignored by both masks perch uses).
pub fn setpoint_message(
    sp: &VehicleSetpoint,
    target: Target,
    time_boot_ms: u32,
) -> Result<MavMessage, EncodeError> {
    let mask = check_setpoint(sp)?;
    let f = |v: f64| v as f32;
    Ok(MavMessage::SET_POSITION_TARGET_LOCAL_NED(
        SET_POSITION_TARGET_LOCAL_NED_DATA {
            time_boot_ms,
            x: f(sp.position[0]),
            y: f(sp.position[1]),
            z: f(sp.position[2]),
            vx: f(sp.velocity[0]),
            vy: f(sp.velocity[1]),
            vz: f(sp.velocity[2]),
            afx: f(sp.accel[0]),
            afy: f(sp.accel[1]),
            afz: f(sp.accel[2]),
            yaw: f(sp.yaw),
            yaw_rate: 0.0,
            type_mask: mask,
            target_system: target.system,
            target_component: target.component,
            coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
        },
    ))
}

/// The link hold of an approved setpoint: the same position and yaw, zero velocity and
/// acceleration feed-forward, position-only mask ([`TYPE_MASK_POSITION`]).
pub fn hold_of(sp: &VehicleSetpoint) -> VehicleSetpoint {
    VehicleSetpoint {
        position: sp.position,
        velocity: [0.0; 3],
        accel: [0.0; 3],
        yaw: sp.yaw,
        type_mask: TYPE_MASK_POSITION,
        valid: 1,
        _pad: [0; 5],
    }
}

/// Roll, pitch, yaw (radians; aerospace Z-Y-X order: yaw about down, then pitch about the new
/// east, then roll about the new north) of a `[w, x, y, z]` quaternion rotating body FRD to
/// NED, as VISION_POSITION_ESTIMATE wants them. The quaternion is normalised; one whose norm is
/// off by more than 10 % is refused as corrupt. Pitch is in [-pi/2, pi/2], roll and yaw in
/// (-pi, pi].
pub fn quat_to_euler(q_wxyz: [f64; 4]) -> Result<[f64; 3], EncodeError> {
    if q_wxyz.iter().any(|v| !v.is_finite()) {
        return Err(EncodeError::PoseNonFinite);
    }
    let q = Quaternion::new(q_wxyz[0], q_wxyz[1], q_wxyz[2], q_wxyz[3]);
    let norm = q.norm();
    if !(0.9..=1.1).contains(&norm) {
        return Err(EncodeError::BadQuaternion(norm));
    }
    let (roll, pitch, yaw) = UnitQuaternion::from_quaternion(q).euler_angles();
    Ok([roll, pitch, yaw])
}

/// How the mocap's error becomes the pose covariance (see [`pose_covariance`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VisionNoise {
    /// Position standard deviation floor, m.
    pub floor_m: f64,
    /// Attitude standard deviation floor, rad.
    pub floor_rad: f64,
    /// The markers' distance from the body's centre, m.
    pub lever_m: f64,
}

impl Default for VisionNoise {
    /// 0.5 mm, 0.005 rad, 0.1 m (the `[link]` defaults).
    fn default() -> Self {
        Self {
            floor_m: 0.0005,
            floor_rad: 0.005,
            lever_m: 0.1,
        }
    }
}

/// The indices of the diagonal of a 6x6 row-major upper-triangle covariance (x, y, z, roll,
/// pitch, yaw), as VISION_POSITION_ESTIMATE and ODOMETRY lay it out.
pub const URT_DIAGONAL: [usize; 6] = [0, 6, 11, 15, 18, 20];

/// The pose covariance of a body whose mean marker error is `mean_error_m`: position
/// sigma = max(error, floor_m), attitude sigma = max(error / lever_m, floor_rad) (a marker at
/// `lever_m` from the centre moved by the error), variances on the diagonal, no correlation.
/// An error that is not a positive finite number is unknown: `[NaN, 0, ...]`, as the messages
/// define (PX4 then uses its EKF2_EVP_NOISE / EKF2_EVA_NOISE).
pub fn pose_covariance(mean_error_m: f32, noise: &VisionNoise) -> [f32; 21] {
    let mut c = [0.0f32; 21];
    let err = f64::from(mean_error_m);
    if !(err.is_finite() && err > 0.0) {
        c[0] = f32::NAN;
        return c;
    }
    let sp = err.max(noise.floor_m);
    let sa = (err / noise.lever_m).max(noise.floor_rad);
    for (k, &i) in URT_DIAGONAL.iter().enumerate() {
        let sigma = if k < 3 { sp } else { sa };
        c[i] = (sigma * sigma) as f32;
    }
    c
}

/// VISION_POSITION_ESTIMATE of a mocap body: NED position, roll/pitch/yaw from its quaternion,
/// `usec` = the frame's capture time in µs (CLOCK_MONOTONIC), the covariance of
/// [`pose_covariance`]; `reset_counter` is 0.
pub fn vision_message(
    body: &BodyPose,
    capture_ns: u64,
    noise: &VisionNoise,
) -> Result<MavMessage, EncodeError> {
    if !body.is_finite() {
        return Err(EncodeError::PoseNonFinite);
    }
    let [roll, pitch, yaw] = quat_to_euler(body.quat_wxyz)?;
    Ok(MavMessage::VISION_POSITION_ESTIMATE(
        VISION_POSITION_ESTIMATE_DATA {
            usec: capture_ns / 1000,
            x: body.position[0] as f32,
            y: body.position[1] as f32,
            z: body.position[2] as f32,
            roll: roll as f32,
            pitch: pitch as f32,
            yaw: yaw as f32,
            covariance: pose_covariance(body.mean_error_m, noise),
            reset_counter: 0,
        },
    ))
}

/// ODOMETRY of a mocap body, as PX4 fuses external vision: `frame_id` MAV_FRAME_LOCAL_FRD (the
/// arena's frame is not aligned with true north), `child_frame_id` MAV_FRAME_BODY_FRD,
/// `estimator_type` MAV_ESTIMATOR_TYPE_VISION (PX4 routes MOCAP to a topic EKF2 does not fuse),
/// position and the normalised quaternion `[w, x, y, z]`, the covariance of
/// [`pose_covariance`]; the velocity is the mocap's (rotated into the body frame) when
/// `with_velocity`, else unknown (NaN, velocity covariance `[NaN, ...]`); body rates unknown
/// (NaN); `quality` 0 (unset); `reset_counter` 0.
pub fn odometry_message(
    body: &BodyPose,
    capture_ns: u64,
    noise: &VisionNoise,
    with_velocity: bool,
) -> Result<MavMessage, EncodeError> {
    if !body.is_finite() {
        return Err(EncodeError::PoseNonFinite);
    }
    let q = body.quat_wxyz;
    quat_to_euler(q)?; // the norm check
    let uq = UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3]));
    let mut velocity_covariance = [0.0f32; 21];
    velocity_covariance[0] = f32::NAN;
    let v = if with_velocity {
        let v = uq.inverse_transform_vector(&nalgebra::Vector3::from(body.velocity));
        [v.x as f32, v.y as f32, v.z as f32]
    } else {
        [f32::NAN; 3]
    };
    Ok(MavMessage::ODOMETRY(ODOMETRY_DATA {
        time_usec: capture_ns / 1000,
        x: body.position[0] as f32,
        y: body.position[1] as f32,
        z: body.position[2] as f32,
        q: [uq.w as f32, uq.i as f32, uq.j as f32, uq.k as f32],
        vx: v[0],
        vy: v[1],
        vz: v[2],
        rollspeed: f32::NAN,
        pitchspeed: f32::NAN,
        yawspeed: f32::NAN,
        pose_covariance: pose_covariance(body.mean_error_m, noise),
        velocity_covariance,
        frame_id: MavFrame::MAV_FRAME_LOCAL_FRD,
        child_frame_id: MavFrame::MAV_FRAME_BODY_FRD,
        reset_counter: 0,
        estimator_type: MavEstimatorType::MAV_ESTIMATOR_TYPE_VISION,
        quality: 0,
    }))
}

/// The ground station's HEARTBEAT: type GCS, autopilot INVALID, no mode flags (explicitly
/// empty, not `MavModeFlag::DEFAULT` which is SAFETY_ARMED), custom mode 0, state ACTIVE,
/// MAVLink version 3.
pub fn gcs_heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_GCS,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}
