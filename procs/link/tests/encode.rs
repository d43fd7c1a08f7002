//! Message building: type mask bits, frame, addressing, quaternion -> euler, the wire bytes.

#![allow(clippy::float_cmp, clippy::unwrap_used)] // tests: exact f64 -> f32 values are compared on purpose

use mavlink::dialects::common::{
    MavAutopilot, MavEstimatorType, MavFrame, MavMessage, MavModeFlag, MavState, MavType,
    PositionTargetTypemask,
};
use mavlink::{MavHeader, MavlinkReader, MavlinkVersion};
use perch_ipc::{BodyPose, VehicleSetpoint};
use perch_link::{
    gcs_heartbeat, hold_of, odometry_message, pose_covariance, quat_to_euler, setpoint_message,
    type_mask, vision_message, EncodeError, Target, VisionNoise, TYPE_MASK_FULL,
    TYPE_MASK_POSITION, URT_DIAGONAL,
};
use proptest::prelude::*;
use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};

type T = PositionTargetTypemask;

fn setpoint(mask: u16) -> VehicleSetpoint {
    VehicleSetpoint {
        position: [1.25, -2.5, -1.75],
        velocity: [0.1, -0.2, 0.3],
        accel: [-0.05, 0.04, 0.12],
        yaw: 0.75,
        type_mask: mask,
        valid: 1,
        _pad: [0; 5],
    }
}

/// Encodes as the link does (MAVLink 2) and decodes with rust-mavlink's reader.
fn roundtrip(msg: &MavMessage) -> (Vec<u8>, MavHeader, MavMessage) {
    let header = MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: 7,
    };
    let mut bytes = Vec::new();
    mavlink::write_v2_msg(&mut bytes, header, msg).expect("encodes");
    let mut reader = MavlinkReader::new(&bytes[..]);
    let (h, m) = reader
        .read_message::<MavMessage>(MavlinkVersion::V2)
        .expect("decodes");
    (bytes, h, m)
}

#[test]
fn position_only_mask_is_built_from_its_bits() {
    let m = type_mask(TYPE_MASK_POSITION).expect("2552 is valid");
    let expected = T::POSITION_TARGET_TYPEMASK_VX_IGNORE
        | T::POSITION_TARGET_TYPEMASK_VY_IGNORE
        | T::POSITION_TARGET_TYPEMASK_VZ_IGNORE
        | T::POSITION_TARGET_TYPEMASK_AX_IGNORE
        | T::POSITION_TARGET_TYPEMASK_AY_IGNORE
        | T::POSITION_TARGET_TYPEMASK_AZ_IGNORE
        | T::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE;
    assert_eq!(m, expected);
    assert_eq!(m.bits(), 2552);
    for kept in [
        T::POSITION_TARGET_TYPEMASK_X_IGNORE,
        T::POSITION_TARGET_TYPEMASK_Y_IGNORE,
        T::POSITION_TARGET_TYPEMASK_Z_IGNORE,
        T::POSITION_TARGET_TYPEMASK_YAW_IGNORE,
        T::POSITION_TARGET_TYPEMASK_FORCE_SET,
    ] {
        assert!(!m.intersects(kept), "2552 must not contain {kept:?}");
    }
}

#[test]
fn feed_forward_mask_ignores_only_the_yaw_rate() {
    let m = type_mask(TYPE_MASK_FULL).expect("2048 is valid");
    assert_eq!(m, T::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE);
    assert_eq!(m.bits(), 2048);
}

#[test]
fn default_mask_is_the_trap_the_link_avoids() {
    // rust-mavlink's DEFAULT is the first variant: "ignore x". The link never uses it.
    assert_eq!(T::DEFAULT.bits(), 1);
    assert_eq!(type_mask(1), Err(EncodeError::PositionIgnored(1)));
    let MavMessage::SET_POSITION_TARGET_LOCAL_NED(m) = setpoint_message(
        &setpoint(TYPE_MASK_FULL),
        Target {
            system: 2,
            component: 1,
        },
        0,
    )
    .expect("valid") else {
        panic!("wrong message")
    };
    assert_ne!(m.type_mask, T::DEFAULT);
}

#[test]
fn bad_masks_are_refused() {
    assert_eq!(
        type_mask(0x1000),
        Err(EncodeError::UnknownTypeMaskBits(0x1000))
    );
    assert_eq!(
        type_mask(0xffff),
        Err(EncodeError::UnknownTypeMaskBits(0xffff))
    );
    assert_eq!(type_mask(2552 | 4), Err(EncodeError::PositionIgnored(2556)));
    assert_eq!(type_mask(2048 | 512), Err(EncodeError::ForceSet(2560)));
    // yaw ignored as well is still a position setpoint
    assert!(type_mask(2552 | 1024).is_ok());
    let e = type_mask(0x1000).unwrap_err().to_string();
    assert!(e.contains("4096"), "{e}");
}

#[test]
fn setpoint_message_carries_everything_explicitly() {
    let sp = setpoint(TYPE_MASK_FULL);
    let msg = setpoint_message(
        &sp,
        Target {
            system: 2,
            component: 1,
        },
        123_456,
    )
    .expect("valid");
    let (bytes, header, back) = roundtrip(&msg);
    assert_eq!(bytes[0], 0xFD, "MAVLink 2 magic");
    assert_eq!(header.system_id, 255);
    assert_eq!(header.component_id, 190);
    assert_eq!(back, msg, "rust-mavlink decodes what it encoded");
    let MavMessage::SET_POSITION_TARGET_LOCAL_NED(m) = back else {
        panic!("wrong message")
    };
    assert_eq!(m.coordinate_frame, MavFrame::MAV_FRAME_LOCAL_NED);
    assert_eq!(m.coordinate_frame as u8, 1);
    assert_ne!(m.coordinate_frame, MavFrame::DEFAULT, "DEFAULT is GLOBAL");
    assert_eq!((m.target_system, m.target_component), (2, 1));
    assert_eq!(m.time_boot_ms, 123_456);
    assert_eq!(m.type_mask.bits(), 2048);
    assert_eq!(
        [m.x, m.y, m.z],
        [1.25, -2.5, -1.75],
        "NED position, unchanged"
    );
    assert_eq!(
        [m.vx, m.vy, m.vz],
        [0.1f64 as f32, -0.2f64 as f32, 0.3f64 as f32]
    );
    assert_eq!(
        [m.afx, m.afy, m.afz],
        [-0.05f64 as f32, 0.04f64 as f32, 0.12f64 as f32]
    );
    assert_eq!(m.yaw, 0.75);
    assert_eq!(m.yaw_rate, 0.0);
}

#[test]
fn type_mask_on_the_wire() {
    // SET_POSITION_TARGET_LOCAL_NED payload: time_boot_ms u32, 11 f32, then type_mask u16 at
    // byte 48, target_system, target_component, coordinate_frame (wire order: by size).
    // Trailing zero bytes are truncated in MAVLink 2, so use a non-zero frame (1).
    let msg = setpoint_message(
        &setpoint(TYPE_MASK_POSITION),
        Target {
            system: 1,
            component: 1,
        },
        0,
    )
    .expect("valid");
    let (bytes, _, _) = roundtrip(&msg);
    let payload = &bytes[10..bytes.len() - 2];
    assert_eq!(u16::from_le_bytes([payload[48], payload[49]]), 2552);
    assert_eq!(payload[50], 1, "target_system");
    assert_eq!(payload[51], 1, "target_component");
    assert_eq!(payload[52], 1, "MAV_FRAME_LOCAL_NED");
}

#[test]
fn non_finite_setpoints_are_refused() {
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let mut sp = setpoint(TYPE_MASK_POSITION);
        sp.position[2] = bad;
        assert_eq!(
            setpoint_message(
                &sp,
                Target {
                    system: 1,
                    component: 1
                },
                0
            ),
            Err(EncodeError::SetpointNonFinite)
        );
        let mut sp = setpoint(TYPE_MASK_POSITION);
        sp.yaw = bad;
        assert!(setpoint_message(
            &sp,
            Target {
                system: 1,
                component: 1
            },
            0
        )
        .is_err());
    }
}

#[test]
fn hold_keeps_position_and_yaw_and_drops_feed_forward() {
    let sp = setpoint(TYPE_MASK_FULL);
    let h = hold_of(&sp);
    assert_eq!(h.position, sp.position);
    assert_eq!(h.yaw, sp.yaw);
    assert_eq!(h.velocity, [0.0; 3]);
    assert_eq!(h.accel, [0.0; 3]);
    assert_eq!(h.type_mask, TYPE_MASK_POSITION);
    assert_eq!(h.valid, 1);
}

#[test]
fn gcs_heartbeat_sets_every_field() {
    let (_, _, back) = roundtrip(&gcs_heartbeat());
    let MavMessage::HEARTBEAT(h) = back else {
        panic!("wrong message")
    };
    assert_eq!(h.mavtype, MavType::MAV_TYPE_GCS);
    assert_eq!(h.autopilot, MavAutopilot::MAV_AUTOPILOT_INVALID);
    assert_eq!(
        h.base_mode.bits(),
        0,
        "no mode flags (DEFAULT would say armed)"
    );
    assert_eq!(
        MavModeFlag::DEFAULT,
        MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED
    );
    assert_eq!(h.system_status, MavState::MAV_STATE_ACTIVE);
    assert_eq!(h.custom_mode, 0);
    assert_eq!(h.mavlink_version, 3);
}

/// ZYX (yaw, pitch, roll) quaternion, written out by hand (independent of nalgebra).
fn quat_from_euler(roll: f64, pitch: f64, yaw: f64) -> [f64; 4] {
    let (sr, cr) = (roll / 2.0).sin_cos();
    let (sp, cp) = (pitch / 2.0).sin_cos();
    let (sy, cy) = (yaw / 2.0).sin_cos();
    [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]
}

/// Rotates v by q (body -> NED), by hand.
fn rotate(q: [f64; 4], v: [f64; 3]) -> [f64; 3] {
    let [w, x, y, z] = q;
    let r = [
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - w * z),
            2.0 * (x * z + w * y),
        ],
        [
            2.0 * (x * y + w * z),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - w * x),
        ],
        [
            2.0 * (x * z - w * y),
            2.0 * (y * z + w * x),
            1.0 - 2.0 * (x * x + y * y),
        ],
    ];
    [0, 1, 2].map(|i| r[i][0] * v[0] + r[i][1] * v[1] + r[i][2] * v[2])
}

fn close(a: [f64; 3], b: [f64; 3], tol: f64) -> bool {
    a.iter().zip(&b).all(|(x, y)| (x - y).abs() < tol)
}

#[test]
fn euler_of_simple_rotations() {
    assert!(close(
        quat_to_euler([1.0, 0.0, 0.0, 0.0]).unwrap(),
        [0.0; 3],
        1e-12
    ));
    // yaw 90 deg: the nose (body x) points east
    let q = quat_from_euler(0.0, 0.0, FRAC_PI_2);
    assert!(close(rotate(q, [1.0, 0.0, 0.0]), [0.0, 1.0, 0.0], 1e-12));
    assert!(close(
        quat_to_euler(q).unwrap(),
        [0.0, 0.0, FRAC_PI_2],
        1e-12
    ));
    // pitch 45 deg nose up: body x points north and up (NED z negative)
    let q = quat_from_euler(0.0, FRAC_PI_4, 0.0);
    let nose = rotate(q, [1.0, 0.0, 0.0]);
    assert!(nose[0] > 0.7 && nose[2] < -0.7, "{nose:?}");
    assert!(close(
        quat_to_euler(q).unwrap(),
        [0.0, FRAC_PI_4, 0.0],
        1e-12
    ));
    // roll 30 deg right wing down: body y points east and down
    let q = quat_from_euler(PI / 6.0, 0.0, 0.0);
    let wing = rotate(q, [0.0, 1.0, 0.0]);
    assert!(wing[1] > 0.8 && wing[2] > 0.4, "{wing:?}");
    assert!(close(
        quat_to_euler(q).unwrap(),
        [PI / 6.0, 0.0, 0.0],
        1e-12
    ));
}

#[test]
fn quaternions_far_from_unit_are_refused_near_unit_normalised() {
    assert!(matches!(
        quat_to_euler([0.5, 0.0, 0.0, 0.0]),
        Err(EncodeError::BadQuaternion(_))
    ));
    assert!(matches!(
        quat_to_euler([0.0; 4]),
        Err(EncodeError::BadQuaternion(_))
    ));
    assert_eq!(
        quat_to_euler([f64::NAN, 0.0, 0.0, 0.0]),
        Err(EncodeError::PoseNonFinite)
    );
    let q = quat_from_euler(0.1, -0.2, 0.3).map(|v| v * 1.05);
    assert!(close(quat_to_euler(q).unwrap(), [0.1, -0.2, 0.3], 1e-12));
}

proptest! {
    #[test]
    fn euler_roundtrip(roll in -3.1f64..3.1, pitch in -1.5f64..1.5, yaw in -3.1f64..3.1, flip: bool) {
        let mut q = quat_from_euler(roll, pitch, yaw);
        if flip {
            q = q.map(|v| -v); // -q is the same rotation
        }
        let e = quat_to_euler(q).unwrap();
        prop_assert!(close(e, [roll, pitch, yaw], 1e-9), "{:?} vs {:?}", e, [roll, pitch, yaw]);
        // the closed forms of the ZYX decomposition agree
        let [w, x, y, z] = q;
        let closed = [
            (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y)),
            (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin(),
            (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z)),
        ];
        prop_assert!(close(e, closed, 1e-9));
    }
}

#[test]
fn vision_message_of_a_body() {
    let body = BodyPose {
        position: [0.5, -0.25, -1.5],
        velocity: [0.0; 3],
        quat_wxyz: quat_from_euler(0.05, -0.1, 1.2),
        mean_error_m: 0.001,
        id: 1,
        valid: 1,
        _pad: [0; 7],
    };
    let noise = VisionNoise::default();
    let msg = vision_message(&body, 12_345_678_901, &noise).expect("valid");
    let (_, _, back) = roundtrip(&msg);
    let MavMessage::VISION_POSITION_ESTIMATE(v) = back else {
        panic!("wrong message")
    };
    assert_eq!(v.usec, 12_345_678, "capture time in us");
    assert_eq!([v.x, v.y, v.z], [0.5, -0.25, -1.5]);
    assert!((f64::from(v.roll) - 0.05).abs() < 1e-6);
    assert!((f64::from(v.pitch) + 0.1).abs() < 1e-6);
    assert!((f64::from(v.yaw) - 1.2).abs() < 1e-6);
    // 1 mm of marker error: sigma 1 mm (over the 0.5 mm floor), attitude 1 mm / 0.1 m = 0.01 rad
    let cov = v.covariance;
    for (k, i) in URT_DIAGONAL.into_iter().enumerate() {
        let want = if k < 3 { 1e-6 } else { 1e-4 };
        assert!(
            (f64::from(cov[i]) - want).abs() < want * 1e-4,
            "cov[{i}] = {}",
            cov[i]
        );
    }
    let off: Vec<f32> = (0..21)
        .filter(|i| !URT_DIAGONAL.contains(i))
        .map(|i| cov[i])
        .collect();
    assert!(off.iter().all(|&c| c == 0.0), "no correlation: {off:?}");
    assert_eq!(v.reset_counter, 0);

    // no error known: the covariance is unknown
    let mut unknown = body;
    unknown.mean_error_m = 0.0;
    let MavMessage::VISION_POSITION_ESTIMATE(u) = vision_message(&unknown, 0, &noise).unwrap()
    else {
        panic!()
    };
    assert!(u.covariance[0].is_nan(), "covariance unknown");

    let mut bad = body;
    bad.position[0] = f64::NAN;
    assert_eq!(
        vision_message(&bad, 0, &noise),
        Err(EncodeError::PoseNonFinite)
    );
}

#[test]
fn covariance_follows_the_error_with_floors() {
    let noise = VisionNoise::default();
    // below the floors: 0.1 mm error -> sigma 0.5 mm, 0.005 rad
    let c = pose_covariance(0.0001, &noise);
    assert!((c[0] - 0.0005f32 * 0.0005).abs() < 1e-12);
    assert!((c[15] - 0.005f32 * 0.005).abs() < 1e-9);
    // a large error: 5 mm -> 25e-6 m^2, (0.05 rad)^2
    let c = pose_covariance(0.005, &noise);
    assert!((c[11] - 25e-6).abs() < 1e-10);
    assert!((c[20] - 0.0025).abs() < 1e-7);
    for bad in [0.0, -0.001, f32::NAN, f32::INFINITY] {
        let c = pose_covariance(bad, &noise);
        assert!(c[0].is_nan(), "error {bad}: unknown");
    }
}

#[test]
fn odometry_of_a_body() {
    let body = BodyPose {
        position: [0.5, -0.25, -1.5],
        velocity: [1.0, 0.0, -0.5],
        quat_wxyz: quat_from_euler(0.0, 0.0, FRAC_PI_2),
        mean_error_m: 0.002,
        id: 1,
        valid: 1,
        _pad: [0; 7],
    };
    let noise = VisionNoise::default();
    for with_velocity in [false, true] {
        let msg = odometry_message(&body, 9_000_001_000, &noise, with_velocity).unwrap();
        let (_, _, back) = roundtrip(&msg);
        let MavMessage::ODOMETRY(o) = back else {
            panic!("wrong message")
        };
        assert_eq!(o.time_usec, 9_000_001);
        assert_eq!(o.frame_id, MavFrame::MAV_FRAME_LOCAL_FRD);
        assert_eq!(o.child_frame_id, MavFrame::MAV_FRAME_BODY_FRD);
        assert_eq!(
            o.estimator_type,
            MavEstimatorType::MAV_ESTIMATOR_TYPE_VISION
        );
        assert_eq!([o.x, o.y, o.z], [0.5, -0.25, -1.5]);
        let q = quat_from_euler(0.0, 0.0, FRAC_PI_2);
        for k in 0..4 {
            assert!(
                (f64::from(o.q[k]) - q[k]).abs() < 1e-6,
                "q {:?} vs {q:?}",
                o.q
            );
        }
        assert!((f64::from(o.pose_covariance[0]) - 4e-6).abs() < 1e-10);
        assert!((f64::from(o.pose_covariance[18]) - 4e-4).abs() < 1e-8);
        assert!(o.velocity_covariance[0].is_nan());
        assert!(o.rollspeed.is_nan() && o.pitchspeed.is_nan() && o.yawspeed.is_nan());
        if with_velocity {
            // yawed 90 degrees right: north is the body's left (-y), down stays down
            assert!(o.vx.abs() < 1e-6, "{}", o.vx);
            assert!((o.vy + 1.0).abs() < 1e-6, "{}", o.vy);
            assert!((o.vz + 0.5).abs() < 1e-6, "{}", o.vz);
        } else {
            assert!(
                o.vx.is_nan() && o.vy.is_nan() && o.vz.is_nan(),
                "velocity unknown"
            );
        }
    }
    let mut bad = body;
    bad.quat_wxyz = [2.0, 0.0, 0.0, 0.0];
    assert!(matches!(
        odometry_message(&bad, 0, &noise, false),
        Err(EncodeError::BadQuaternion(_))
    ));
}
