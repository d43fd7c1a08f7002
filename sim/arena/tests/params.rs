//! The arena's PX4 parameters: the parameter protocol (read by name and index, list, set) and
//! the parameters the arena honours (EKF2_EV_CTRL, COM_RC_IN_MODE, MAV_SYS_ID), per vehicle.
#![allow(clippy::unwrap_used, clippy::float_cmp)]

mod common;
use common::*;
use mavlink::dialects::common::{
    MavMessage, MavParamType, MavResult, PARAM_REQUEST_LIST_DATA, PARAM_REQUEST_READ_DATA,
    PARAM_SET_DATA,
};
use mavlink::MavHeader;
use perch_arena::{
    decode_value, encode_value, Arena, ArenaConfig, MavVehicle, ParamType, Px4Mavlink,
    BARO_OFFSET_M, BODY_FOLLOWER, BODY_TARGET, PARAMS,
};

const GCS: MavHeader = MavHeader {
    system_id: 255,
    component_id: 190,
    sequence: 0,
};

fn values(out: &[MavMessage]) -> Vec<(String, f64, u16, u16)> {
    out.iter()
        .filter_map(|m| match m {
            MavMessage::PARAM_VALUE(v) => {
                let name = v.param_id.to_str().unwrap().to_string();
                let ty = match v.param_type {
                    MavParamType::MAV_PARAM_TYPE_INT32 => ParamType::Int32,
                    MavParamType::MAV_PARAM_TYPE_REAL32 => ParamType::Real32,
                    other => panic!("{name} sent as {other:?}"),
                };
                Some((
                    name,
                    decode_value(ty, v.param_value),
                    v.param_index,
                    v.param_count,
                ))
            }
            _ => None,
        })
        .collect()
}

fn read(mav: &mut MavVehicle, a: &mut Arena, i: usize, name: &str, index: i16) -> Vec<MavMessage> {
    let sys = a.px4(i).system_id;
    mav.handle(
        a.px4(i),
        GCS,
        &MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
            param_index: index,
            target_system: sys,
            target_component: 1,
            param_id: name.into(),
        }),
    )
}

fn arena_with(edit: &str) -> Arena {
    let text = format!(
        "{}\n{edit}",
        r#"
[[vehicle]]
name = "target"
listen = "127.0.0.1:1"
system_id = 1
body_id = 1
preset = "CARRIER-1"
start_ned = [0.0, 0.0, 0.0]
"#
    );
    let cfg: ArenaConfig = toml::from_str(&text).unwrap();
    let mut a = Arena::new(cfg.ideal(), 3).unwrap();
    a.set_vision_loopback(Some(5_000_000));
    a
}

const FOLLOWER: &str = r#"
[[vehicle]]
name = "follower"
listen = "127.0.0.1:2"
system_id = 2
body_id = 2
preset = "ANT-R"
start_ned = [0.0, 2.0, 0.0]
"#;

#[test]
fn param_request_read_by_name_and_index_and_list_answer_with_param_value() {
    let mut a = ideal_arena(1);
    let mut mav = MavVehicle::new();
    let out = values(&read(&mut mav, &mut a, BODY_FOLLOWER, "EKF2_EV_CTRL", -1));
    let n = PARAMS.len() as u16;
    let i = PARAMS
        .iter()
        .position(|(p, _)| *p == "EKF2_EV_CTRL")
        .unwrap() as u16;
    assert_eq!(out, vec![("EKF2_EV_CTRL".to_string(), 15.0, i, n)]);
    // by index: the name is ignored
    let out = values(&read(&mut mav, &mut a, BODY_FOLLOWER, "", 0));
    assert_eq!(out, vec![("MPC_XY_P".to_string(), 0.95f32 as f64, 0, n)]);
    // MAV_SYS_ID is the vehicle's system id
    let out = values(&read(&mut mav, &mut a, BODY_FOLLOWER, "MAV_SYS_ID", -1));
    assert_eq!(out[0].1, 2.0);
    // an unknown name or index: no answer, counted
    assert!(read(&mut mav, &mut a, BODY_FOLLOWER, "EKF2_AID_MASK", -1).is_empty());
    assert!(read(&mut mav, &mut a, BODY_FOLLOWER, "", n as i16).is_empty());
    assert_eq!(mav.counters.params_rejected, 2);
    // the INT32 travels bytewise: 15's float has the bits 0x0000000F
    let raw = read(&mut mav, &mut a, BODY_FOLLOWER, "COM_RC_IN_MODE", -1);
    let MavMessage::PARAM_VALUE(v) = &raw[0] else {
        panic!("{raw:?}")
    };
    assert_eq!(v.param_value.to_bits(), 4);
    // the list: every parameter once, indices 0..n
    let out = values(&mav.handle(
        a.px4(BODY_TARGET),
        GCS,
        &MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
            target_system: 1,
            target_component: 1,
        }),
    ));
    assert_eq!(out.len(), PARAMS.len());
    assert!(out
        .iter()
        .enumerate()
        .all(|(k, v)| v.2 as usize == k && v.3 == n));
    // a request for another system is not answered
    let other = mav.handle(
        a.px4(BODY_TARGET),
        GCS,
        &MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
            param_index: -1,
            target_system: 9,
            target_component: 1,
            param_id: "MAV_SYS_ID".into(),
        }),
    );
    assert!(other.is_empty());
}

#[test]
fn param_set_changes_the_value_and_answers_refusals_with_the_old_one() {
    let mut a = ideal_arena(1);
    let mut mav = MavVehicle::new();
    let set = |name: &str, ty: MavParamType, raw: f32| {
        MavMessage::PARAM_SET(PARAM_SET_DATA {
            param_value: raw,
            target_system: 2,
            target_component: 1,
            param_id: name.into(),
            param_type: ty,
        })
    };
    let out = values(&mav.handle(
        a.px4(BODY_FOLLOWER),
        GCS,
        &set("COM_OF_LOSS_T", MavParamType::MAV_PARAM_TYPE_REAL32, 0.5),
    ));
    assert_eq!(out[0].0, "COM_OF_LOSS_T");
    assert_eq!(out[0].1, 0.5);
    assert_eq!(a.px4s()[BODY_FOLLOWER].params().COM_OF_LOSS_T, 0.5);
    let out = values(&mav.handle(
        a.px4(BODY_FOLLOWER),
        GCS,
        &set(
            "EKF2_EV_CTRL",
            MavParamType::MAV_PARAM_TYPE_INT32,
            encode_value(ParamType::Int32, 11.0),
        ),
    ));
    assert_eq!(out[0].1, 11.0);
    // the wrong type: refused, the unchanged value comes back
    let out = values(&mav.handle(
        a.px4(BODY_FOLLOWER),
        GCS,
        &set("EKF2_EV_CTRL", MavParamType::MAV_PARAM_TYPE_REAL32, 0.0),
    ));
    assert_eq!(out[0].1, 11.0);
    assert_eq!(mav.counters.params_rejected, 1);
    // an unknown name: silent, counted
    assert!(mav
        .handle(
            a.px4(BODY_FOLLOWER),
            GCS,
            &set("NO_SUCH", MavParamType::MAV_PARAM_TYPE_REAL32, 0.0)
        )
        .is_empty());
    assert_eq!(mav.counters.params_rejected, 2);
}

#[test]
fn per_vehicle_params_override_the_shared_ones_and_unknown_names_are_errors() {
    let a = arena_with(&format!(
        "{FOLLOWER}params = {{ EKF2_EV_CTRL = 0, MAV_SYS_ID = 7 }}\n[px4]\nCOM_OF_LOSS_T = 0.5\n"
    ));
    let (t, f) = (&a.px4s()[BODY_TARGET], &a.px4s()[BODY_FOLLOWER]);
    assert_eq!(t.params().EKF2_EV_CTRL, 15.0);
    assert_eq!(f.params().EKF2_EV_CTRL, 0.0);
    assert_eq!((t.system_id, f.system_id), (1, 7));
    assert_eq!(f.params().MAV_SYS_ID, 7.0);
    assert_eq!(t.params().COM_OF_LOSS_T, 0.5);
    assert_eq!(f.params().COM_OF_LOSS_T, 0.5);
    for (bad, why) in [
        (
            "params = { EKF2_AID_MASK = 1 }",
            "vehicle[1].params.EKF2_AID_MASK",
        ),
        ("params = { EKF2_EV_CTRL = 1.5 }", "whole number"),
        ("params = { MAV_SYS_ID = 1 }", "system ids must differ"),
    ] {
        let text = format!(
            "[[vehicle]]\nname = \"target\"\nlisten = \"127.0.0.1:1\"\nsystem_id = 1\nbody_id = 1\npreset = \"CARRIER-1\"\nstart_ned = [0.0, 0.0, 0.0]\n{FOLLOWER}{bad}\n"
        );
        let cfg: ArenaConfig = toml::from_str(&text).unwrap();
        let e = cfg.validate().unwrap_err().to_string();
        assert!(e.contains(why), "{bad}: {e}");
    }
}

#[test]
fn ekf2_ev_ctrl_decides_what_vision_gives() {
    // 0: not fused, no local position, arming refused
    let mut a = arena_with(&format!("{FOLLOWER}params = {{ EKF2_EV_CTRL = 0 }}\n"));
    a.run_for(1.0);
    assert!(a.px4s()[BODY_TARGET].position_valid());
    assert!(!a.px4s()[BODY_FOLLOWER].position_valid());
    assert!(a.px4s()[BODY_FOLLOWER].unfused_vision > 50);
    assert_eq!(
        a.px4(BODY_FOLLOWER).command_long(ARM, params(1.0, 0.0)),
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED
    );
    // 13 (no vertical position): the height is the barometer's, BARO_OFFSET_M off
    let mut a = arena_with(&format!("{FOLLOWER}params = {{ EKF2_EV_CTRL = 13 }}\n"));
    a.run_for(1.0);
    let (p, _, _) = a.px4s()[BODY_FOLLOWER].estimate();
    let truth = a.bodies()[BODY_FOLLOWER].p;
    assert!(
        (p.z - (truth.z + BARO_OFFSET_M)).abs() < 1e-6,
        "{} vs {}",
        p.z,
        truth.z
    );
    assert!((p.y - truth.y).abs() < 0.01);
    let (p, _, _) = a.px4s()[BODY_TARGET].estimate();
    assert!((p.z - a.bodies()[BODY_TARGET].p.z).abs() < 0.01);
}

#[test]
fn com_rc_in_mode_with_an_rc_refuses_arming_in_the_arena_which_has_none() {
    let mut a = arena_with(&format!("{FOLLOWER}params = {{ COM_RC_IN_MODE = 1 }}\n"));
    a.run_for(0.5);
    assert_eq!(
        a.px4(BODY_FOLLOWER).command_long(ARM, params(1.0, 0.0)),
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED
    );
    let texts = a.px4(BODY_FOLLOWER).take_texts();
    assert!(
        texts.iter().any(|(_, t)| t.contains("COM_RC_IN_MODE")),
        "{texts:?}"
    );
    assert_eq!(
        a.px4(BODY_TARGET).command_long(ARM, params(1.0, 0.0)),
        MavResult::MAV_RESULT_ACCEPTED
    );
}
