//! The offboard state machine, pure: time and heartbeats are made up here.

#![allow(clippy::unwrap_used, clippy::float_cmp)]

use mavlink::dialects::common::{MavCmd, MavMessage, MavResult};
use perch_ipc::FlightState;
use perch_link::{
    Flight, FlightConfig, HeartbeatView, Request, RetryRule, Setup, PX4_CUSTOM_MODE_AUTO_LAND,
    PX4_CUSTOM_MODE_OFFBOARD,
};

const MS: u64 = 1_000_000;
const POSCTL: u32 = 3 << 16;

fn config(retries: u32) -> FlightConfig {
    FlightConfig {
        rule: RetryRule {
            retries,
            retry_ns: 500 * MS,
        },
        stream_before_ns: 1000 * MS,
    }
}

fn hb(armed: bool, custom_mode: u32) -> HeartbeatView {
    HeartbeatView {
        link_ok: true,
        armed,
        custom_mode,
    }
}

/// Streams setpoints every 20 ms from `from` to `to` (ms) while ticking; returns the sends.
fn run(
    f: &mut Flight,
    from: u64,
    to: u64,
    view: HeartbeatView,
    stream: bool,
) -> Vec<(u64, Request, u8)> {
    let mut sends = Vec::new();
    let mut t = from;
    while t < to {
        if stream {
            f.on_setpoint(t * MS);
        }
        if let Some((r, c)) = f.tick(t * MS, &view).send {
            sends.push((t, r, c));
        }
        t += 20;
    }
    sends
}

#[test]
fn streams_a_second_before_asking_for_offboard() {
    let mut f = Flight::new(config(5));
    assert_eq!(f.state(), FlightState::Idle);
    assert!(f.start().is_some());
    assert_eq!(f.state(), FlightState::Streaming);
    // No setpoints: it waits.
    assert!(run(&mut f, 0, 3000, hb(false, POSCTL), false).is_empty());
    assert_eq!(f.state(), FlightState::Streaming);
    let sends = run(&mut f, 3000, 4100, hb(false, POSCTL), true);
    assert_eq!(f.state(), FlightState::RequestingOffboard);
    assert_eq!(sends.len(), 1);
    let (t, r, c) = sends[0];
    assert!((4000..4100).contains(&t), "asked at {t} ms");
    assert_eq!((r, c), (Request::SetOffboard, 0));
}

#[test]
fn a_gap_in_the_stream_restarts_the_second() {
    let mut f = Flight::new(config(5));
    f.start();
    run(&mut f, 0, 400, hb(false, POSCTL), true);
    // 620 ms without setpoints (> 500 ms: PX4's 2 Hz), then the second starts again
    run(&mut f, 400, 1000, hb(false, POSCTL), false);
    assert_eq!(f.state(), FlightState::Streaming);
    run(&mut f, 1000, 1900, hb(false, POSCTL), true);
    assert_eq!(f.state(), FlightState::Streaming, "only 0.9 s of stream");
    run(&mut f, 1900, 2100, hb(false, POSCTL), true);
    assert_eq!(f.state(), FlightState::RequestingOffboard);
}

#[test]
fn the_heartbeat_must_confirm_what_the_ack_accepted() {
    let mut f = Flight::new(config(5));
    f.start();
    run(&mut f, 0, 1020, hb(false, POSCTL), true);
    assert_eq!(f.state(), FlightState::RequestingOffboard);
    assert!(f.on_ack(MavCmd::MAV_CMD_DO_SET_MODE, MavResult::MAV_RESULT_ACCEPTED));
    // ACK accepted, heartbeat still POSCTL: retried every 500 ms with confirmation + 1.
    let sends = run(&mut f, 1020, 2100, hb(false, POSCTL), true);
    assert_eq!(f.state(), FlightState::RequestingOffboard);
    let conf: Vec<u8> = sends.iter().map(|s| s.2).collect();
    assert_eq!(conf, [1, 2]);
    assert_eq!(sends[1].0 - sends[0].0, 500);
    // The heartbeat shows OFFBOARD: arming at once.
    let sends = run(
        &mut f,
        2100,
        2120,
        hb(false, PX4_CUSTOM_MODE_OFFBOARD),
        true,
    );
    assert_eq!(f.state(), FlightState::Arming);
    assert_eq!(sends, [(2100, Request::Arm, 0)]);
    // The heartbeat says armed but no ACK yet: not flying.
    run(&mut f, 2120, 2400, hb(true, PX4_CUSTOM_MODE_OFFBOARD), true);
    assert_eq!(f.state(), FlightState::Arming);
    // An ACK of another command changes nothing.
    assert!(!f.on_ack(MavCmd::MAV_CMD_DO_SET_MODE, MavResult::MAV_RESULT_ACCEPTED));
    f.on_ack(
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        MavResult::MAV_RESULT_ACCEPTED,
    );
    run(&mut f, 2400, 2420, hb(true, PX4_CUSTOM_MODE_OFFBOARD), true);
    assert_eq!(f.state(), FlightState::Flying);
}

#[test]
fn refused_after_the_last_retry_with_the_result() {
    let mut f = Flight::new(config(2));
    f.start();
    let mut sends = run(&mut f, 0, 1020, hb(false, POSCTL), true);
    for t in (1020..4000).step_by(20) {
        f.on_ack(
            MavCmd::MAV_CMD_DO_SET_MODE,
            MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
        );
        f.on_setpoint(t * MS);
        let out = f.tick(t * MS, &hb(false, POSCTL));
        if let Some((r, c)) = out.send {
            sends.push((t, r, c));
        }
        if let Some(tr) = out.transition {
            assert_eq!(tr.to, FlightState::Refused);
            assert!(
                tr.why.contains("refused after 3 sends")
                    && tr.why.contains("MAV_RESULT_TEMPORARILY_REJECTED"),
                "{}",
                tr.why
            );
            // refused when the last retry's window ends
            assert_eq!(t, sends.last().unwrap().0 + 500);
        }
    }
    assert_eq!(f.state(), FlightState::Refused);
    let conf: Vec<u8> = sends.iter().map(|s| s.2).collect();
    assert_eq!(conf, [0, 1, 2], "1 send + 2 retries");
    // A new Start may try again.
    assert!(f.start().is_some());
    assert_eq!(f.state(), FlightState::Streaming);
}

fn flying() -> Flight {
    let mut f = Flight::new(config(5));
    f.start();
    run(&mut f, 0, 1020, hb(false, POSCTL), true);
    f.on_ack(MavCmd::MAV_CMD_DO_SET_MODE, MavResult::MAV_RESULT_ACCEPTED);
    run(
        &mut f,
        1020,
        1040,
        hb(false, PX4_CUSTOM_MODE_OFFBOARD),
        true,
    );
    f.on_ack(
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        MavResult::MAV_RESULT_ACCEPTED,
    );
    run(&mut f, 1040, 1060, hb(true, PX4_CUSTOM_MODE_OFFBOARD), true);
    assert_eq!(f.state(), FlightState::Flying);
    f
}

#[test]
fn leaving_offboard_is_reported_and_not_taken_back() {
    let mut f = flying();
    let out = f.tick(2000 * MS, &hb(true, POSCTL));
    let t = out.transition.expect("a transition");
    assert_eq!(t.to, FlightState::LeftOffboard);
    assert!(t.why.contains("0x30000"), "{}", t.why);
    // Nothing is sent, ever, while it stays so.
    assert!(run(&mut f, 2000, 10_000, hb(true, POSCTL), true).is_empty());
    assert_eq!(f.state(), FlightState::LeftOffboard);
    // A lost heartbeat does not count as leaving OFFBOARD.
    let mut g = flying();
    let mut lost = hb(true, POSCTL);
    lost.link_ok = false;
    assert!(g.tick(2000 * MS, &lost).transition.is_none());
    assert_eq!(g.state(), FlightState::Flying);
}

#[test]
fn touchdown_disarms_and_stop_lands() {
    let mut f = flying();
    assert!(f.touchdown(2000 * MS).is_some());
    assert_eq!(f.state(), FlightState::Disarming);
    let sends = run(&mut f, 2000, 2020, hb(true, PX4_CUSTOM_MODE_OFFBOARD), true);
    assert_eq!(sends, [(2000, Request::Disarm, 0)]);
    f.on_ack(
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        MavResult::MAV_RESULT_ACCEPTED,
    );
    run(
        &mut f,
        2020,
        2040,
        hb(false, PX4_CUSTOM_MODE_OFFBOARD),
        true,
    );
    assert_eq!(f.state(), FlightState::Done);
    // A second touchdown command does nothing.
    assert!(f.touchdown(2100 * MS).is_none());

    let mut g = flying();
    let t = g
        .stop(2000 * MS, &hb(true, PX4_CUSTOM_MODE_OFFBOARD))
        .unwrap();
    assert_eq!(t.to, FlightState::Disarming);
    let sends = run(&mut g, 2000, 2020, hb(true, PX4_CUSTOM_MODE_OFFBOARD), true);
    assert_eq!(sends, [(2000, Request::Land, 0)]);
    g.on_ack(MavCmd::MAV_CMD_NAV_LAND, MavResult::MAV_RESULT_ACCEPTED);
    // Landing: nothing more is sent, Done only when PX4 disarms.
    assert!(run(
        &mut g,
        2020,
        12_000,
        hb(true, PX4_CUSTOM_MODE_AUTO_LAND),
        true
    )
    .is_empty());
    assert_eq!(g.state(), FlightState::Disarming);
    run(
        &mut g,
        12_000,
        12_020,
        hb(false, PX4_CUSTOM_MODE_AUTO_LAND),
        true,
    );
    assert_eq!(g.state(), FlightState::Done);
    // Stop on a vehicle that is not armed: Done at once, nothing sent.
    let mut h = Flight::new(config(5));
    h.start();
    assert_eq!(h.stop(0, &hb(false, POSCTL)).unwrap().to, FlightState::Done);
    assert!(run(&mut h, 0, 2000, hb(false, POSCTL), true).is_empty());
}

#[test]
fn start_is_ignored_during_a_flight() {
    let mut f = flying();
    assert!(f.start().is_none());
    assert_eq!(f.state(), FlightState::Flying);
}

#[test]
fn command_messages_are_what_px4_wants() {
    let m = Request::SetOffboard.message(2, 1, 3);
    let MavMessage::COMMAND_LONG(c) = m else {
        panic!()
    };
    assert_eq!(c.command, MavCmd::MAV_CMD_DO_SET_MODE);
    assert_eq!((c.param1, c.param2), (1.0, 6.0));
    assert_eq!(
        (c.target_system, c.target_component, c.confirmation),
        (2, 1, 3)
    );
    let MavMessage::COMMAND_LONG(c) = Request::Arm.message(2, 1, 0) else {
        panic!()
    };
    assert_eq!(
        (c.command, c.param1, c.param2),
        (MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0)
    );
    let MavMessage::COMMAND_LONG(c) = Request::Disarm.message(2, 1, 0) else {
        panic!()
    };
    assert_eq!((c.param1, c.param2), (0.0, 0.0), "not forced");
    let MavMessage::COMMAND_LONG(c) = Request::Land.message(2, 1, 0) else {
        panic!()
    };
    assert_eq!(c.command, MavCmd::MAV_CMD_NAV_LAND);
    assert!(c.param5.is_nan() && c.param6.is_nan(), "land here");
    let r = Request::MessageInterval {
        message_id: 245,
        interval_us: 200_000.0,
    };
    let MavMessage::COMMAND_LONG(c) = r.message(2, 1, 0) else {
        panic!()
    };
    assert_eq!(
        (c.command, c.param1, c.param2),
        (MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, 245.0, 200_000.0)
    );
}

#[test]
fn setup_sends_each_rate_until_accepted_and_skips_a_refused_one() {
    let rule = RetryRule {
        retries: 1,
        retry_ns: 500 * MS,
    };
    let a = Request::MessageInterval {
        message_id: 245,
        interval_us: 200_000.0,
    };
    let b = Request::MessageInterval {
        message_id: 32,
        interval_us: 33_333.0,
    };
    let mut s = Setup::default();
    s.begin(&[a, b]);
    let view = hb(false, POSCTL);
    let out = s.tick(0, &view, rule);
    assert_eq!(out.send, Some((a, 0)));
    // unanswered: one retry, then refused and the next one goes
    assert_eq!(s.tick(500 * MS, &view, rule).send, Some((a, 1)));
    let out = s.tick(1000 * MS, &view, rule);
    assert!(out
        .refused
        .is_some_and(|(r, why)| r == a && why.contains("no COMMAND_ACK")));
    assert_eq!(s.tick(1020 * MS, &view, rule).send, Some((b, 0)));
    s.on_ack(
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        MavResult::MAV_RESULT_ACCEPTED,
    );
    assert_eq!(s.tick(1040 * MS, &view, rule).accepted, Some(b));
    assert!(s.idle());
}

#[test]
fn offboard_config_keys_default_and_are_checked() {
    use perch_common::PipelineFile;
    use perch_link::{LinkConfigError, LinkSettings, LoadError};
    let base = "[link]\ngcs_system_id = 255\ngcs_component_id = 190\ncommand_timeout_ms = 60\n\
                heartbeat_timeout_ms = 3000\n";
    let vehicle = "\n[[link.vehicle]]\nname = \"target\"\nurl = \"udpout:127.0.0.1:14540\"\n\
                   system_id = 1\ncomponent_id = 1\n";
    let load = |extra: &str| {
        let text = format!("{base}{extra}{vehicle}");
        let f = PipelineFile::parse("/x/t.toml".into(), &text).expect("toml");
        LinkSettings::from_file(&f)
    };
    let c = load("").expect("defaults").config;
    assert_eq!(
        (
            c.command_retries,
            c.command_retry_ms,
            c.stream_before_offboard_ms,
            c.timesync_period_ms
        ),
        (16, 500, 1000, 1000)
    );
    assert_eq!(
        (
            c.message_interval_hz.extended_sys_state,
            c.message_interval_hz.local_position_ned
        ),
        (5.0, 30.0)
    );
    let c = load("message_interval_hz = { local_position_ned = 0.0 }\ncommand_retries = 0\n")
        .expect("0 Hz leaves PX4's rate; 0 retries is one send")
        .config;
    assert_eq!(
        (c.message_interval_hz.local_position_ned, c.command_retries),
        (0.0, 0)
    );
    match load("command_retry_ms = 0\n") {
        Err(LoadError::Invalid { cause, .. }) => assert_eq!(
            cause,
            LinkConfigError::ZeroTimeout {
                key: "command_retry_ms"
            }
        ),
        other => panic!("{other:?}"),
    }
    match load("message_interval_hz = { extended_sys_state = -1.0 }\n") {
        Err(LoadError::Invalid { cause, .. }) => {
            assert!(cause
                .to_string()
                .contains("message_interval_hz.extended_sys_state"))
        }
        other => panic!("{other:?}"),
    }
    let e = load("message_interval_hz = { extended = 1.0 }\n").unwrap_err();
    assert!(e.to_string().contains("/x/t.toml"), "{e}");
}
