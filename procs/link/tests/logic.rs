//! The pure parts of the link: the setpoint stream and its hold, incoming telemetry, the config
//! checks, the interval figure's misses.

#![allow(clippy::float_cmp, clippy::unwrap_used)] // tests: exact values on purpose

use mavlink::dialects::common::{
    MavAutopilot, MavLandedState, MavMessage, MavModeFlag, MavState, MavType, MavVtolState,
    EXTENDED_SYS_STATE_DATA, HEARTBEAT_DATA,
};
use mavlink::MavHeader;
use perch_common::PipelineFile;
use perch_ipc::{Command, VehicleSetpoint, BODY_FOLLOWER, BODY_TARGET};
use perch_link::{
    hold_of, missed_periods, CommandOutcome, EncodeError, Incoming, LinkConfigError, LinkSettings,
    LoadError, RateLimit, SetpointStream, Slot, Telemetry, TYPE_MASK_FULL, TYPE_MASK_POSITION,
};
use std::path::PathBuf;

const MS: u64 = 1_000_000;

fn sp(z: f64, mask: u16) -> VehicleSetpoint {
    VehicleSetpoint {
        position: [0.1, 0.2, z],
        velocity: [0.0, 0.0, 0.4],
        accel: [0.0, 0.0, 0.2],
        yaw: 0.3,
        type_mask: mask,
        valid: 1,
        _pad: [0; 5],
    }
}

fn command(at_ns: u64, target: VehicleSetpoint, follower: VehicleSetpoint) -> Command {
    Command {
        seq: 1,
        origin_ns: at_ns,
        publish_ns: at_ns,
        vehicles: [target, follower],
        ..Default::default()
    }
}

#[test]
fn never_invents_a_setpoint() {
    let mut s = SetpointStream::new(60 * MS);
    for k in 0..500 {
        let t = s.on_tick(k * 20 * MS);
        assert!(!t.entered_hold);
        assert_eq!(t.send, [None, None]);
    }
    assert!(!s.holding());
    assert_eq!(s.holds(), 0);
}

#[test]
fn commands_are_sent_as_approved_and_hold_after_the_timeout() {
    let mut s = SetpointStream::new(60 * MS);
    let t0 = 1_000 * MS;
    let c = command(t0, sp(-1.5, TYPE_MASK_POSITION), sp(-3.0, TYPE_MASK_FULL));
    let CommandOutcome::Fresh { slots, resumed } = s.on_command(&c, t0 + MS) else {
        panic!("fresh")
    };
    assert!(!resumed);
    assert_eq!(
        slots,
        [Slot::Send(c.vehicles[0]), Slot::Send(c.vehicles[1])]
    );
    // within the timeout: nothing extra
    for dt in [20, 40, 60] {
        let t = s.on_tick(t0 + dt * MS);
        assert_eq!(t.send, [None, None], "at +{dt} ms");
    }
    // past it: a hold of both, once entered, then repeated
    let t = s.on_tick(t0 + 62 * MS);
    assert!(t.entered_hold);
    assert_eq!(
        t.send,
        [Some(hold_of(&c.vehicles[0])), Some(hold_of(&c.vehicles[1]))]
    );
    let h = t.send[1].expect("follower held");
    assert_eq!(h.position, [0.1, 0.2, -3.0]);
    assert_eq!((h.velocity, h.accel), ([0.0; 3], [0.0; 3]));
    assert_eq!(h.type_mask, TYPE_MASK_POSITION);
    assert!(s.holding_vehicle(BODY_TARGET) && s.holding_vehicle(BODY_FOLLOWER));
    for k in 1..50 {
        let t = s.on_tick(t0 + (62 + 20 * k) * MS);
        assert!(!t.entered_hold);
        assert!(t.send.iter().all(|x| x.is_some()));
    }
    assert_eq!(s.holds(), 1);
    // a fresh command ends the hold
    let now = t0 + 2_000 * MS;
    let c2 = command(
        now,
        sp(-1.4, TYPE_MASK_POSITION),
        sp(-2.9, TYPE_MASK_POSITION),
    );
    let CommandOutcome::Fresh { resumed, .. } = s.on_command(&c2, now) else {
        panic!("fresh")
    };
    assert!(resumed);
    assert!(!s.holding());
    assert_eq!(s.on_tick(now + 20 * MS).send, [None, None]);
    // the next hold repeats the new position
    let t = s.on_tick(now + 80 * MS);
    assert!(t.entered_hold);
    assert_eq!(t.send[1].map(|h| h.position[2]), Some(-2.9));
    assert_eq!(s.holds(), 2);
}

#[test]
fn a_vehicle_safety_stopped_gets_nothing_even_in_a_hold() {
    let mut s = SetpointStream::new(60 * MS);
    let t0 = 1_000 * MS;
    let c = command(
        t0,
        sp(-1.5, TYPE_MASK_POSITION),
        sp(-3.0, TYPE_MASK_POSITION),
    );
    s.on_command(&c, t0);
    let mut off = c;
    off.vehicles[BODY_FOLLOWER].valid = 0;
    let CommandOutcome::Fresh { slots, .. } = s.on_command(&off, t0 + 20 * MS) else {
        panic!("fresh")
    };
    assert_eq!(slots[BODY_FOLLOWER], Slot::Nothing);
    let t = s.on_tick(t0 + 100 * MS);
    assert!(t.entered_hold);
    assert!(t.send[BODY_TARGET].is_some());
    assert_eq!(t.send[BODY_FOLLOWER], None);
    assert!(!s.holding_vehicle(BODY_FOLLOWER));
    assert!(s.holding_vehicle(BODY_TARGET));
}

#[test]
fn refused_setpoints_keep_the_last_good_hold_position() {
    let mut s = SetpointStream::new(60 * MS);
    let t0 = 1_000 * MS;
    s.on_command(
        &command(
            t0,
            sp(-1.5, TYPE_MASK_POSITION),
            sp(-3.0, TYPE_MASK_POSITION),
        ),
        t0,
    );
    let mut bad = command(
        t0 + 20 * MS,
        sp(-1.5, TYPE_MASK_POSITION),
        sp(f64::NAN, TYPE_MASK_POSITION),
    );
    bad.vehicles[BODY_TARGET].type_mask = 0x8000;
    let CommandOutcome::Fresh { slots, .. } = s.on_command(&bad, t0 + 20 * MS) else {
        panic!("fresh")
    };
    assert_eq!(
        slots,
        [
            Slot::Refused(EncodeError::UnknownTypeMaskBits(0x8000)),
            Slot::Refused(EncodeError::SetpointNonFinite)
        ]
    );
    let t = s.on_tick(t0 + 100 * MS);
    assert_eq!(t.send[BODY_FOLLOWER].map(|h| h.position[2]), Some(-3.0));
    assert_eq!(t.send[BODY_TARGET].map(|h| h.position[2]), Some(-1.5));
}

#[test]
fn stale_commands_are_not_sent_and_do_not_become_holds() {
    let mut s = SetpointStream::new(60 * MS);
    let now = 10_000 * MS;
    let old = command(
        now - 500 * MS,
        sp(-1.5, TYPE_MASK_POSITION),
        sp(-3.0, TYPE_MASK_POSITION),
    );
    assert_eq!(
        s.on_command(&old, now),
        CommandOutcome::Stale { age_ns: 500 * MS }
    );
    assert_eq!(s.on_tick(now + 1_000 * MS).send, [None, None]);
    assert_eq!(s.approved(BODY_FOLLOWER), None);
    // publish_ns 0: the origin decides
    let mut c = old;
    c.publish_ns = 0;
    c.origin_ns = now - 10 * MS;
    assert!(matches!(
        s.on_command(&c, now),
        CommandOutcome::Fresh { .. }
    ));
}

fn header(system_id: u32, component_id: u8) -> MavHeader {
    MavHeader {
        system_id,
        component_id,
        sequence: 0,
    }
}

fn heartbeat(armed: bool, custom_mode: u32) -> MavMessage {
    let mut base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
    if armed {
        base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
    }
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode,
        mavtype: MavType::MAV_TYPE_QUADROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
        base_mode: base,
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

#[test]
fn telemetry_from_the_autopilot() {
    let mut t = Telemetry::new(2, 1);
    assert!(!t.link_ok(0, 3_000 * MS));
    assert_eq!(
        t.on_message(&header(2, 1), &heartbeat(false, 6 << 16), 100 * MS),
        Incoming::Heartbeat { changed: true }
    );
    assert_eq!(t.custom_mode, 393_216);
    assert_eq!(t.base_mode, 1);
    assert!(!t.armed);
    assert_eq!(t.system_status, MavState::MAV_STATE_ACTIVE as u8);
    assert_eq!(
        t.on_message(&header(2, 1), &heartbeat(false, 6 << 16), 1_100 * MS),
        Incoming::Heartbeat { changed: false }
    );
    assert_eq!(
        t.on_message(&header(2, 1), &heartbeat(true, 6 << 16), 2_100 * MS),
        Incoming::Heartbeat { changed: true }
    );
    assert!(t.armed);
    assert_eq!(t.base_mode, 129);
    assert_eq!(t.heartbeats, 3);
    assert_eq!(t.last_heartbeat_ns, 2_100 * MS);
    assert!(t.link_ok(5_100 * MS, 3_000 * MS));
    assert!(!t.link_ok(5_101 * MS, 3_000 * MS));

    let ess = MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
        vtol_state: MavVtolState::MAV_VTOL_STATE_UNDEFINED,
        landed_state: MavLandedState::MAV_LANDED_STATE_IN_AIR,
    });
    assert_eq!(
        t.on_message(&header(2, 1), &ess, 0),
        Incoming::LandedState { changed: true }
    );
    assert_eq!(t.landed_state, 2);
    assert_eq!(
        t.on_message(&header(2, 1), &ess, 0),
        Incoming::LandedState { changed: false }
    );
}

#[test]
fn telemetry_rejects_other_systems_and_ignores_other_components() {
    let mut t = Telemetry::new(2, 1);
    assert_eq!(
        t.on_message(&header(9, 1), &heartbeat(true, 0), MS),
        Incoming::Rejected { system_id: 9 }
    );
    assert_eq!(
        t.on_message(&header(1, 1), &heartbeat(true, 0), MS),
        Incoming::Rejected { system_id: 1 }
    );
    assert_eq!(t.rejected, 2);
    assert_eq!(t.heartbeats, 0);
    assert!(!t.armed, "a rejected heartbeat changes nothing");
    // a camera of the same system: not the autopilot
    assert_eq!(
        t.on_message(&header(2, 100), &heartbeat(true, 0), MS),
        Incoming::Ignored
    );
    assert!(!t.armed);
    assert_eq!(t.rejected, 2);
    t.on_undecodable();
    assert_eq!(t.undecodable, 1);
}

#[test]
fn missed_periods_of_intervals() {
    assert_eq!(missed_periods(20 * MS), 0);
    assert_eq!(missed_periods(30 * MS), 0);
    assert_eq!(missed_periods(31 * MS), 1); // round(1.55) - 1
    assert_eq!(missed_periods(40 * MS), 1);
    assert_eq!(missed_periods(49 * MS), 1);
    assert_eq!(missed_periods(50 * MS), 2);
    assert_eq!(missed_periods(80 * MS), 3);
    assert_eq!(missed_periods(1_000 * MS), 49);
}

#[test]
fn rate_limit_reports_the_count_between_lines() {
    let mut r = RateLimit::new(std::time::Duration::from_secs(1));
    assert_eq!(r.hit(0), Some(1));
    assert_eq!(r.hit(100 * MS), None);
    assert_eq!(r.hit(200 * MS), None);
    assert_eq!(r.hit(1_000 * MS), Some(3));
    assert_eq!(r.hit(1_500 * MS), None);
}

fn repo_file(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(rel)
}

#[test]
fn the_launch_file_section_loads() {
    let s = LinkSettings::load(repo_file("pipeline.toml")).expect("pipeline.toml's [link] loads");
    assert_eq!(s.vehicles.len(), 2);
    assert_eq!(s.vehicles[0].index, BODY_TARGET);
    assert_eq!(s.vehicles[0].config.name, "target");
    assert_eq!(s.vehicles[1].index, BODY_FOLLOWER);
    assert!(s.config.command_timeout_ms > 0);
    assert_eq!(s.config.vision_max_age_ms, 100, "optional key, default");
}

const BASE: &str = r#"
[link]
gcs_system_id = 255
gcs_component_id = 190
command_timeout_ms = 60
heartbeat_timeout_ms = 3000
"#;

fn vehicle(name: &str, url: &str, sysid: u32) -> String {
    format!("[[link.vehicle]]\nname = \"{name}\"\nurl = \"{url}\"\nsystem_id = {sysid}\ncomponent_id = 1\n")
}

fn load(text: &str) -> Result<LinkSettings, LoadError> {
    let f = PipelineFile::parse(PathBuf::from("/x/test.toml"), text).expect("toml");
    LinkSettings::from_file(&f)
}

#[test]
fn vehicles_map_by_name_not_order() {
    let text = format!(
        "{BASE}{}{}",
        vehicle("follower", "udpin:127.0.0.1:14541", 2),
        vehicle("target", "udpout:127.0.0.1:14540", 1)
    );
    let s = load(&text).expect("valid");
    assert_eq!(s.vehicles[0].config.name, "target");
    assert_eq!(s.vehicles[0].index, 0);
    assert_eq!(s.vehicles[1].config.system_id, 2);
}

#[test]
fn config_errors_name_the_file_and_the_key() {
    let invalid = |text: String| match load(&text) {
        Err(LoadError::Invalid { path, cause }) => {
            assert_eq!(path, PathBuf::from("/x/test.toml"));
            cause
        }
        other => panic!("expected an invalid config, got {other:?}"),
    };
    assert_eq!(invalid(BASE.to_string()), LinkConfigError::NoVehicle);
    assert!(matches!(
        invalid(format!(
            "{BASE}{}",
            vehicle("carrier", "udpout:127.0.0.1:1", 1)
        )),
        LinkConfigError::UnknownName { entry: 0, .. }
    ));
    assert!(matches!(
        invalid(format!(
            "{BASE}{}{}",
            vehicle("target", "udpout:127.0.0.1:1", 1),
            vehicle("target", "udpout:127.0.0.1:2", 2)
        )),
        LinkConfigError::DuplicateName { entry: 1, .. }
    ));
    assert!(matches!(
        invalid(format!(
            "{BASE}{}{}",
            vehicle("target", "udpout:127.0.0.1:1", 1),
            vehicle("follower", "udpout:127.0.0.1:2", 1)
        )),
        LinkConfigError::DuplicateSystemId { id: 1, .. }
    ));
    assert!(matches!(
        invalid(format!(
            "{BASE}{}",
            vehicle("target", "udpout:127.0.0.1:1", 255)
        )),
        LinkConfigError::DuplicateSystemId { id: 255, .. }
    ));
    assert!(matches!(
        invalid(format!(
            "{BASE}{}",
            vehicle("target", "udpout:127.0.0.1:1", 0)
        )),
        LinkConfigError::ZeroSystemId { .. }
    ));
    let e = invalid(format!(
        "{BASE}{}",
        vehicle("target", "udp://127.0.0.1:1", 1)
    ));
    assert!(matches!(e, LinkConfigError::BadUrl { entry: 0, .. }));
    assert!(e.to_string().contains("vehicle[0].url"), "{e}");

    // serde's errors: the file, the section and the key
    let e = load(&format!("{BASE}bogus = 1\n")).unwrap_err().to_string();
    assert!(e.contains("/x/test.toml") && e.contains("bogus"), "{e}");
    let e = load(&format!(
        "{BASE}{}",
        vehicle("target", "udpout:127.0.0.1:1", 300)
    ))
    .unwrap_err()
    .to_string();
    assert!(e.contains("/x/test.toml") && e.contains("300"), "{e}");
}
