//! PX4's rules as the simulated commander applies them.
#![allow(clippy::unwrap_used)]

mod common;
use common::*;
use mavlink::dialects::common::{MavFrame, MavResult};
use perch_arena::{
    landed_state, main_mode, Arena, ArenaConfig, Failsafe, Mode, Px4Mavlink, BODY_FOLLOWER,
    BODY_TARGET,
};

#[test]
fn offboard_is_refused_without_a_setpoint_stream() {
    let mut a = ideal_arena(1);
    let r = a
        .px4(BODY_FOLLOWER)
        .command_long(SET_MODE, params(1.0, main_mode::OFFBOARD as f32));
    assert_eq!(r, MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
    // a stream that stopped more than COM_OF_LOSS_T ago does not count either
    let sys = a.px4(BODY_FOLLOWER).system_id;
    stream(
        &mut a,
        BODY_FOLLOWER,
        0.5,
        |_| pos_sp(sys, [0.0, 2.0, -0.05]),
        |_, _| {},
    );
    a.run_for(1.2);
    let r = a
        .px4(BODY_FOLLOWER)
        .command_long(SET_MODE, params(1.0, main_mode::OFFBOARD as f32));
    assert_eq!(r, MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
    stream(
        &mut a,
        BODY_FOLLOWER,
        0.3,
        |_| pos_sp(sys, [0.0, 2.0, -0.05]),
        |_, _| {},
    );
    let r = a
        .px4(BODY_FOLLOWER)
        .command_long(SET_MODE, params(1.0, main_mode::OFFBOARD as f32));
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(a.px4(BODY_FOLLOWER).heartbeat().custom_mode, 6 << 16);
}

#[test]
fn arming_is_refused_without_vision() {
    let mut a = Arena::new(ArenaConfig::default().ideal(), 1).unwrap();
    a.run_for(1.0); // no vision loopback: nothing reaches the autopilots
    let px = a.px4(BODY_TARGET);
    assert!(!px.position_valid());
    assert_eq!(
        px.command_long(ARM, params(1.0, 0.0)),
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED
    );
    assert!(!px.armed());
    assert!(px
        .take_texts()
        .iter()
        .any(|(_, t)| t.contains("Arming denied")));
    // vision arrives: arming works
    a.set_vision_loopback(Some(5_000_000));
    a.run_for(0.2);
    assert_eq!(
        a.px4(BODY_TARGET).command_long(ARM, params(1.0, 0.0)),
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert_eq!(a.px4(BODY_TARGET).heartbeat().base_mode & 128, 128);
}

#[test]
fn failsafe_when_the_stream_stops_then_land_and_disarm() {
    let mut a = ideal_arena(4);
    let i = BODY_TARGET;
    let sys = a.px4(i).system_id;
    offboard_and_arm(&mut a, i);
    stream(&mut a, i, 6.0, |_| pos_sp(sys, [0.0, 0.0, -1.5]), |_, _| {});
    assert_eq!(a.px4(i).landed_state(), landed_state::IN_AIR);
    // the stream stops: hold after COM_OF_LOSS_T (1 s), land after COM_FAIL_ACT_T (5 s)
    a.run_for(0.9);
    assert_eq!(a.px4(i).mode(), Mode::Offboard);
    a.run_for(0.2);
    assert_eq!(a.px4(i).mode(), Mode::Loiter);
    assert_eq!(a.px4(i).failsafe(), Some(Failsafe::OffboardLoss));
    assert_eq!(a.px4(i).heartbeat().custom_mode, 4 << 16 | 3 << 24);
    let z_hold = a.bodies()[i].p.z;
    a.run_for(4.0);
    assert!(
        (a.bodies()[i].p.z - z_hold).abs() < 0.05,
        "holds its altitude"
    );
    a.run_for(1.2);
    assert_eq!(a.px4(i).mode(), Mode::Land);
    assert_eq!(a.px4(i).heartbeat().custom_mode, 4 << 16 | 6 << 24);
    assert_eq!(a.px4(i).landed_state(), landed_state::LANDING);
    // descends at MPC_LAND_SPEED, lands on the floor, disarms COM_DISARM_LAND (2 s) later
    let mut landed_at = None;
    let mut disarmed_at = None;
    for k in 0..8000 {
        a.step();
        let px = &a.px4s()[i];
        if landed_at.is_none() && px.landed() {
            landed_at = Some(k);
        }
        if disarmed_at.is_none() && !px.armed() {
            disarmed_at = Some(k);
            break;
        }
    }
    let (l, d) = (landed_at.expect("landed"), disarmed_at.expect("disarmed"));
    println!(
        "landed {:.2} s after the land began, disarmed {:.2} s after landing",
        l as f64 * 1e-3,
        (d - l) as f64 * 1e-3
    );
    assert!(((d - l) as f64 * 1e-3 - 2.0).abs() < 0.05);
    let floor = a.config().physics.floor_d - a.presets()[i].gear_below_m;
    assert!((a.bodies()[i].p.z - floor).abs() < 0.01, "on the floor");
}

#[test]
fn disarms_without_takeoff_after_com_disarm_prflt() {
    let mut a = ideal_arena(5);
    assert_eq!(
        a.px4(BODY_TARGET).command_long(ARM, params(1.0, 0.0)),
        MavResult::MAV_RESULT_ACCEPTED
    );
    a.run_for(9.9);
    assert!(a.px4(BODY_TARGET).armed());
    a.run_for(0.2);
    assert!(!a.px4(BODY_TARGET).armed());
}

#[test]
fn setpoints_for_another_system_or_frame_are_ignored() {
    let mut a = ideal_arena(6);
    let px = a.px4(BODY_FOLLOWER);
    let mut m = pos_sp(1, [0.0, 0.0, -1.0]);
    assert!(px.set_position_target(&m).is_err());
    m.target_system = 2;
    m.coordinate_frame = MavFrame::MAV_FRAME_BODY_FRD;
    assert!(px.set_position_target(&m).is_err());
    m.coordinate_frame = MavFrame::MAV_FRAME_LOCAL_NED;
    m.x = f32::NAN;
    assert!(px.set_position_target(&m).is_err());
    assert_eq!(px.rejected_setpoints, 3);
    assert!(px.offboard_setpoint().is_none());
    // broadcast (0) is accepted
    m.x = 0.0;
    m.target_system = 0;
    assert!(px.set_position_target(&m).is_ok());
}

#[test]
fn vision_loss_is_a_failsafe_descent() {
    let mut a = ideal_arena(7);
    let i = BODY_TARGET;
    let sys = a.px4(i).system_id;
    offboard_and_arm(&mut a, i);
    stream(&mut a, i, 5.0, |_| pos_sp(sys, [0.0, 0.0, -1.5]), |_, _| {});
    a.set_vision_loopback(None);
    stream(&mut a, i, 0.5, |_| pos_sp(sys, [0.0, 0.0, -1.5]), |_, _| {});
    assert!(!a.px4(i).position_valid());
    assert_eq!(a.px4(i).mode(), Mode::Descend);
    assert_eq!(a.px4(i).failsafe(), Some(Failsafe::PositionLoss));
    // the descent holds MPC_LAND_SPEED on the height aid all the way down, and the landing is
    // detected on the floor, not in the air (a land detector fooled by the frozen estimate
    // would cut the thrust and drop the vehicle)
    let land_speed = a.config().px4.MPC_LAND_SPEED;
    let gear = a.presets()[i].gear_below_m;
    let (mut vz_max, mut landed_at_height) = (0.0f64, None);
    for _ in 0..6000 {
        a.step();
        let b = a.bodies()[i];
        vz_max = vz_max.max(b.v.z);
        if landed_at_height.is_none() && a.px4(i).landed() {
            landed_at_height = Some(-(b.p.z + gear));
        }
    }
    assert!(
        vz_max < land_speed + 0.2,
        "descended at up to {vz_max:.2} m/s (MPC_LAND_SPEED {land_speed})"
    );
    let h = landed_at_height.expect("a landing detected");
    assert!(h < 0.02, "landing detected {h:.2} m above the floor");
    assert!(!a.px4(i).armed(), "landed and disarmed");
}

#[test]
fn same_seed_same_run() {
    let run = |seed| {
        let mut a = Arena::new(ArenaConfig::default(), seed).unwrap();
        a.set_vision_loopback(Some(5_000_000));
        a.run_for(0.3);
        offboard_and_arm(&mut a, BODY_FOLLOWER);
        stream(
            &mut a,
            BODY_FOLLOWER,
            3.0,
            |_| pos_sp(2, [0.0, 2.0, -1.0]),
            |_, _| {},
        );
        a.truth()
    };
    assert_eq!(run(9), run(9));
    assert_ne!(run(9), run(10));
}

#[test]
fn a_hostile_message_interval_is_bounded_or_refused() {
    use mavlink::dialects::common::MavCmd;
    let mut a = ideal_arena(1);
    let p = |id: f32, us: f32| [id, us, 0.0, 0.0, 0.0, 0.0, 0.0];
    let set = MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL;
    // 1e30 us overflowed the stream clock (u64 ns): bounded to 100 s
    let r = a.px4(BODY_FOLLOWER).command_long(set, p(32.0, 1e30));
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(
        a.px4(BODY_FOLLOWER).message_interval_us(32),
        Some(100_000_000)
    );
    let r = a.px4(BODY_FOLLOWER).command_long(set, p(32.0, f32::NAN));
    assert_eq!(r, MavResult::MAV_RESULT_DENIED);
    a.run_for(0.2);
}
