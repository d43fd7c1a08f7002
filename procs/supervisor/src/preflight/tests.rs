//! The checks on made-up observations: each parameter rule, the up axis and the geometry on
//! resting bodies, vision against mocap, and what a process that published nothing leaves.

#![allow(clippy::unwrap_used)]

use super::natnet::{BodyRef, NatNetVersion, UpAxis};
use super::vehicle::AUTOPILOT_PX4;
use super::*;
use perch_ipc::{BodyPose, GuidanceFacts, LinkPreflight, MocapFrame, VehicleState, VehicleStatus};

fn expected() -> Expected {
    Expected {
        cfg: PreflightConfig::default(),
        server: None,
        mocap: Ok(MocapExpected {
            natnet_version: Some(NatNetVersion::V3_0),
            up_axis: UpAxis::Z,
            bodies: [BodyRef::Id(1), BodyRef::Id(2)],
        }),
        system_ids: [Some(1), Some(2)],
        guidance: Ok(GuidanceFacts {
            descent_mps: 1.0,
            climb_mps: 0.5,
            horizontal_mps: 0.5,
            contact_z_r_m: 0.17,
            ..GuidanceFacts::default()
        }),
    }
}

fn pose(id: i32, p: [f64; 3]) -> BodyPose {
    BodyPose {
        position: p,
        quat_wxyz: [1.0, 0.0, 0.0, 0.0],
        mean_error_m: 0.0002,
        id,
        valid: 1,
        ..BodyPose::default()
    }
}

fn frames(t: [f64; 3], f: [f64; 3], n: u64) -> Vec<MocapFrame> {
    (0..n)
        .map(|k| {
            let mut fr = MocapFrame {
                seq: k + 1,
                receive_ns: 1_000_000_000 + k * 10_000_000,
                ..MocapFrame::default()
            };
            fr.capture_ns = fr.receive_ns - 4_000_000;
            fr.publish_ns = fr.receive_ns;
            fr.bodies = [pose(1, t), pose(2, f)];
            fr
        })
        .collect()
}

#[test]
fn each_parameter_is_judged_with_its_reason() {
    let e = expected();
    let st = |name: &str, v: f64| check_param(&e, BODY_FOLLOWER, name, v, Some(8.0)).0;
    assert_eq!(st("MAV_SYS_ID", 2.0), Status::Pass);
    assert_eq!(st("MAV_SYS_ID", 1.0), Status::Fail);
    assert_eq!(st("EKF2_EV_CTRL", 15.0), Status::Pass);
    assert_eq!(st("EKF2_EV_CTRL", 3.0), Status::Warn, "no yaw");
    assert_eq!(st("EKF2_EV_CTRL", 0.0), Status::Fail);
    assert_eq!(st("EKF2_EV_CTRL", 13.0), Status::Fail, "no vertical");
    assert_eq!(st("EKF2_HGT_REF", 3.0), Status::Pass);
    assert_eq!(st("EKF2_HGT_REF", 0.0), Status::Warn);
    assert_eq!(st("EKF2_EV_DELAY", 5.0), Status::Pass);
    assert_eq!(st("EKF2_EV_DELAY", 80.0), Status::Warn);
    assert_eq!(st("COM_OF_LOSS_T", 0.5), Status::Pass);
    assert_eq!(st("COM_OF_LOSS_T", 5.0), Status::Fail);
    assert_eq!(st("COM_OF_LOSS_T", 0.05), Status::Warn);
    for (v, s) in [
        (0.0, Status::Pass),
        (4.0, Status::Pass),
        (5.0, Status::Pass),
    ] {
        assert_eq!(st("COM_OBL_RC_ACT", v), s);
    }
    for v in [1.0, 2.0, 3.0, 6.0, 7.0] {
        assert_eq!(st("COM_OBL_RC_ACT", v), Status::Fail, "{v}");
    }
    assert_eq!(st("COM_RC_IN_MODE", 4.0), Status::Pass);
    assert_eq!(st("COM_RC_IN_MODE", 0.0), Status::Warn);
    assert_eq!(st("COM_RC_IN_MODE", 1.0), Status::Fail);
    assert_eq!(st("COM_DISARM_LAND", 2.0), Status::Pass);
    assert_eq!(st("COM_DISARM_LAND", -1.0), Status::Warn);
    assert_eq!(st("COM_DISARM_PRFLT", 2.0), Status::Warn);
    assert_eq!(st("MPC_Z_VEL_MAX_DN", 1.5), Status::Pass);
    assert_eq!(
        st("MPC_Z_VEL_MAX_DN", 0.8),
        Status::Fail,
        "below the laws' 1.0 m/s"
    );
    assert_eq!(st("MPC_Z_VEL_MAX_UP", 0.3), Status::Fail);
    assert_eq!(st("MPC_XY_VEL_MAX", 0.3), Status::Fail);
    assert_eq!(st("MPC_LAND_SPEED", 1.5), Status::Warn);
    let (_, need, why) = check_param(&e, BODY_FOLLOWER, "MPC_Z_VEL_MAX_DN", 0.8, None);
    assert_eq!(need, ">= 1.00 m/s");
    assert!(why.contains("clamps the descent to 0.80 m/s"), "{why}");
}

#[test]
fn resting_bodies_show_the_up_axis_and_the_geometry_step_runs_only_on_the_platform() {
    let e = expected();
    // correct: both on the floor, 2 m apart
    let obs = Observed {
        seconds: 4.0,
        frames: frames([0.0, 0.0, -0.25], [0.0, 2.0, -0.05], 300),
        ..Observed::default()
    };
    let items = evaluate(&e, &obs);
    let get = |items: &[Item], s: &str, c: &str| {
        items
            .iter()
            .find(|i| i.subject == s && i.check == c)
            .cloned()
            .unwrap()
    };
    assert_eq!(get(&items, "follower", "up axis").status, Status::Pass);
    assert_eq!(get(&items, "frames", "data rate").status, Status::Pass);
    assert_eq!(
        get(&items, "follower", "on the platform").status,
        Status::Skip
    );
    // without the link, every vehicle fails and says why
    let hb = get(&items, "target", "heartbeat");
    assert_eq!(hb.status, Status::Fail);
    assert!(hb.advice.contains("perch up"));
    // a Y-up stream read as Z-up: the follower 2 m up
    let obs = Observed {
        seconds: 4.0,
        frames: frames([0.0, -0.25, 0.0], [0.0, -0.05, -2.0], 300),
        ..Observed::default()
    };
    let up = get(&evaluate(&e, &obs), "follower", "up axis");
    assert_eq!(up.status, Status::Fail);
    assert!(up.figure.contains("2.00 m above"), "{}", up.figure);
    // the follower resting on the platform 0.20 m above the carrier's origin: 3 cm off
    let obs = Observed {
        seconds: 4.0,
        frames: frames([0.0, 0.0, -0.25], [0.0, 0.0, -0.45], 300),
        ..Observed::default()
    };
    let g = get(&evaluate(&e, &obs), "follower", "on the platform");
    assert_eq!(g.status, Status::Fail);
    assert!(g.advice.contains("0.200"), "{}", g.advice);
}

#[test]
fn vision_follows_mocap_or_fails_naming_the_axis() {
    let e = expected();
    let fr = frames([0.0, 0.0, -0.25], [0.0, 2.0, -0.05], 300);
    let mut st = VehicleStatus::default();
    for v in st.vehicles.iter_mut() {
        *v = VehicleState {
            heartbeats: 5,
            link_ok: 1,
            ..VehicleState::default()
        };
    }
    let reports: Vec<LinkPreflight> = (0..8u64)
        .map(|k| {
            let mut r = LinkPreflight::default();
            let t = 1_000_000_000 + k * 400_000_000;
            r.vehicles[0].local_position = [0.0, 0.0, -0.25];
            r.vehicles[0].local_position_ns = t;
            r.vehicles[1].local_position = [0.0, 2.0, -0.05 + 0.3];
            r.vehicles[1].local_position_ns = t;
            for v in r.vehicles.iter_mut() {
                v.autopilot = AUTOPILOT_PX4;
            }
            r
        })
        .collect();
    let obs = Observed {
        seconds: 4.0,
        frames: fr,
        status: Some(st),
        reports,
        ..Observed::default()
    };
    let items = evaluate(&e, &obs);
    let fused = |s: &str| {
        items
            .iter()
            .find(|i| i.group == "vision" && i.subject == s)
            .cloned()
            .unwrap()
    };
    assert_eq!(fused("target").status, Status::Pass);
    let f = fused("follower");
    assert_eq!(f.status, Status::Fail);
    assert!(f.advice.contains("height"), "{}", f.advice);
    // parameters not read: each fails, with the requests counted
    let p = items
        .iter()
        .find(|i| i.group == "params" && i.check == "EKF2_EV_CTRL")
        .unwrap();
    assert_eq!(p.status, Status::Fail);
    assert!(p.figure.contains("not read"));
}

fn find(items: &[Item], group: &str, subject: &str, check: &str) -> Item {
    items
        .iter()
        .find(|i| i.group == group && i.subject == subject && i.check == check)
        .cloned()
        .unwrap_or_else(|| panic!("no item {group}/{subject}/{check} in {items:#?}"))
}

#[test]
fn a_process_that_published_no_facts_fails_its_facts_item_and_skips_what_needs_them() {
    // the follower resting on the platform, both tracked: every item that needs a fact runs
    let mut obs = Observed {
        seconds: 4.0,
        frames: frames([0.0, 0.0, -0.25], [0.0, 0.0, -0.45], 300),
        ..Observed::default()
    };
    let mut report = LinkPreflight::default();
    for (k, v) in report.vehicles.iter_mut().enumerate() {
        v.system_id = k as u8 + 1;
        v.autopilot = AUTOPILOT_PX4;
    }
    obs.reports = vec![report];
    let mut st = VehicleStatus::default();
    for v in st.vehicles.iter_mut() {
        v.heartbeats = 5;
        v.link_ok = 1;
    }
    obs.status = Some(st);
    let e = Expected::new(PreflightConfig::default(), &obs);
    assert_eq!(
        e.mocap,
        Err(FactError::NotPublished {
            process: "mocap",
            topic: "mocap/facts",
            seconds: 4.0
        })
    );
    assert!(e.guidance.is_err());
    assert_eq!(e.server, None, "no address without mocap's facts");
    assert_eq!(e.system_ids, [Some(1), Some(2)], "from the link's report");
    let items = evaluate(&e, &obs);
    for p in ["mocap", "guidance"] {
        let f = find(&items, "facts", p, "published");
        assert_eq!(f.status, Status::Fail, "{f:?}");
        assert!(
            f.figure
                .contains(&format!("{p} published nothing on `{p}/facts` in 4 s")),
            "{}",
            f.figure
        );
        assert!(f.advice.contains("perch up"), "{}", f.advice);
    }
    for v in ["target", "follower"] {
        let up = find(&items, "motive", v, "up axis");
        assert_eq!(up.status, Status::Skip);
        assert!(
            up.figure.contains("mocap published no facts"),
            "{}",
            up.figure
        );
    }
    let dn = check_param(&e, BODY_FOLLOWER, "MPC_Z_VEL_MAX_DN", 1.5, None);
    assert_eq!(dn.0, Status::Skip);
    assert!(dn.2.contains("guidance published no facts"), "{}", dn.2);
    // the link's system ids still judge MAV_SYS_ID
    assert_eq!(
        check_param(&e, BODY_FOLLOWER, "MAV_SYS_ID", 2.0, None).0,
        Status::Pass
    );
    let g = find(&items, "geometry", "follower", "on the platform");
    assert_eq!(g.status, Status::Skip);
    assert!(
        g.figure.contains("guidance published no facts"),
        "{}",
        g.figure
    );
}

#[test]
fn the_expected_values_are_the_published_facts() {
    let mut m = perch_ipc::MocapFacts {
        natnet_version: [3, 0],
        up_axis: perch_ipc::UP_AXIS_Z,
        live: 1,
        ..Default::default()
    };
    m.set_command_server("10.1.2.3:1510".parse().unwrap());
    m.bodies[0].id = 4;
    m.bodies[1].by_name = 1;
    m.bodies[1].name = perch_ipc::FactText::new("ant-r").unwrap();
    let g = GuidanceFacts {
        descent_mps: 0.8,
        climb_mps: 0.5,
        horizontal_mps: 0.4,
        contact_z_r_m: 0.17,
        ..GuidanceFacts::default()
    };
    let obs = Observed {
        seconds: 4.0,
        mocap: Some(m),
        guidance: Some(g),
        ..Observed::default()
    };
    let e = Expected::new(PreflightConfig::default(), &obs);
    assert_eq!(
        e.mocap,
        Ok(MocapExpected {
            natnet_version: Some(NatNetVersion::V3_0),
            up_axis: UpAxis::Z,
            bodies: [BodyRef::Id(4), BodyRef::Name("ant-r".into())],
        })
    );
    assert_eq!(e.server, Some("10.1.2.3:1510".parse().unwrap()));
    assert_eq!(e.guidance, Ok(g));
    assert_eq!(e.system_ids, [None, None], "no report from the link");
    assert_eq!(
        check_param(&e, BODY_FOLLOWER, "MPC_XY_VEL_MAX", 0.45, None).0,
        Status::Pass
    );
    // [preflight] natnet_server wins over mocap's address
    let cfg = PreflightConfig {
        natnet_server: "192.168.0.9:1510".into(),
        ..PreflightConfig::default()
    };
    assert_eq!(
        Expected::new(cfg, &obs).server,
        Some("192.168.0.9:1510".parse().unwrap())
    );
    // undecodable facts say what is wrong
    m.up_axis = b'x';
    assert_eq!(mocap_expected(&m), Err(FactError::UpAxis(b'x')));
    m.up_axis = perch_ipc::UP_AXIS_Y;
    m.natnet_version = [9, 9];
    assert_eq!(
        mocap_expected(&m).unwrap_err().to_string(),
        "`mocap/facts` gives NatNet 9.9, which this perch does not decode"
    );
}
