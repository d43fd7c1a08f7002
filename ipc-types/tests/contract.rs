//! The contract's shape: names, sizes, type names, enum round trips.

use iceoryx2::prelude::ZeroCopySend;
use perch_ipc::*;
use std::collections::BTreeSet;
use std::mem::{align_of, size_of};

#[test]
fn service_names_are_versioned_namespaced_and_distinct() {
    let topics = [
        Topic::Frame,
        Topic::Setpoint,
        Topic::Verdict,
        Topic::Command,
        Topic::Vehicles,
        Topic::Operator,
        Topic::SupervisorStatus,
        Topic::SupervisorControl,
        Topic::Stats("guidance"),
        Topic::BenchHop,
        Topic::Truth,
        Topic::Fault,
    ];
    let names: BTreeSet<String> = topics.iter().map(|t| t.service_name("lab")).collect();
    assert_eq!(names.len(), topics.len(), "two topics share a service name");
    for n in &names {
        assert!(
            n.starts_with("perch/v1/lab/"),
            "{n} is not under perch/v1/<ns>/"
        );
    }
    assert_eq!(
        Topic::Command.service_name("x"),
        "perch/v1/x/safety/command"
    );
    assert_ne!(
        Topic::Frame.service_name("a"),
        Topic::Frame.service_name("b")
    );
}

#[test]
fn type_names_carry_the_contract_version() {
    // SAFETY: type_name only returns the static string set by #[type_name].
    let names = unsafe {
        [
            MocapFrame::type_name(),
            Setpoint::type_name(),
            Verdict::type_name(),
            Command::type_name(),
            VehicleStatus::type_name(),
            ProcessStats::type_name(),
            SupervisorStatus::type_name(),
            SupervisorControl::type_name(),
            OperatorRequest::type_name(),
            BenchHop::type_name(),
            ArenaTruth::type_name(),
            ArenaFault::type_name(),
        ]
    };
    let set: BTreeSet<&str> = names.iter().copied().collect();
    assert_eq!(set.len(), names.len());
    for n in names {
        assert!(n.starts_with("perch.v1."), "{n}");
    }
}

#[test]
fn sizes_are_fixed_and_aligned() {
    // the sizes are part of the contract: a change here is a contract change (bump v1)
    assert_eq!(size_of::<BodyPose>(), 96);
    assert_eq!(size_of::<MocapFrame>(), 40 + 2 * 96);
    assert_eq!(size_of::<VehicleSetpoint>(), 88);
    assert_eq!(size_of::<Setpoint>(), 48 + 2 * 88 + 32 + 8);
    assert_eq!(size_of::<Command>(), 48 + 2 * 88 + 32 + 8);
    assert_eq!(size_of::<Verdict>(), 6 * 8 + 3 * 8 + 8 + 8);
    for (name, size, align) in [
        (
            "MocapFrame",
            size_of::<MocapFrame>(),
            align_of::<MocapFrame>(),
        ),
        ("Setpoint", size_of::<Setpoint>(), align_of::<Setpoint>()),
        ("Verdict", size_of::<Verdict>(), align_of::<Verdict>()),
        ("Command", size_of::<Command>(), align_of::<Command>()),
        (
            "VehicleStatus",
            size_of::<VehicleStatus>(),
            align_of::<VehicleStatus>(),
        ),
        (
            "ProcessStats",
            size_of::<ProcessStats>(),
            align_of::<ProcessStats>(),
        ),
    ] {
        assert_eq!(size % align, 0, "{name}");
        assert!(size < 4096, "{name} is {size} bytes");
    }
}

#[test]
fn arena_fault_is_fixed_and_its_kinds_round_trip() {
    assert_eq!(size_of::<ArenaFault>(), 48);
    assert_eq!(size_of::<ArenaFault>() % align_of::<ArenaFault>(), 0);
    for k in FaultKind::ALL {
        assert_eq!(FaultKind::try_from(*k as u8), Ok(*k));
        assert_eq!(k.as_str().parse::<FaultKind>(), Ok(*k));
    }
    assert!(FaultKind::try_from(6).is_err());
    assert!("wind"
        .parse::<FaultKind>()
        .unwrap_err()
        .contains("link-cut"));
}

#[test]
fn enums_round_trip_and_reject_bad_values() {
    for l in Law::ALL {
        assert_eq!(Law::try_from(*l as u8), Ok(*l));
        assert_eq!(l.as_str().parse::<Law>(), Ok(*l));
    }
    for p in Phase::ALL {
        assert_eq!(Phase::try_from(*p as u8), Ok(*p));
    }
    for s in SafetyState::ALL {
        assert_eq!(SafetyState::try_from(*s as u8), Ok(*s));
    }
    let e = Phase::try_from(200).unwrap_err();
    assert!(e.to_string().contains("200"));
    assert!("fast".parse::<Law>().unwrap_err().contains("bang-bang"));
}

#[test]
fn names_and_control_arguments_survive_shared_memory_encoding() {
    assert_eq!(Name::new("guidance").as_str(), "guidance");
    assert_eq!(
        Name::new("a-very-long-process-name-beyond-24")
            .as_str()
            .len(),
        24
    );
    assert_eq!(Name::new("ééééééééééééé").as_str().len(), 24); // cut at a char boundary
    let args = vec![
        "perch-guidance".to_string(),
        "--config".into(),
        "/tmp/x y.toml".into(),
    ];
    let c = SupervisorControl::new(7, ControlOp::Swap, "guidance", &args).unwrap();
    assert_eq!(c.args(), args);
    assert_eq!(c.process.as_str(), "guidance");
    assert!(SupervisorControl::new(1, ControlOp::Swap, "g", &["x".repeat(2000)]).is_err());
    assert!(SupervisorControl::new(1, ControlOp::Restart, "g", &[])
        .unwrap()
        .args()
        .is_empty());
}

#[test]
fn reason_names_follow_the_bits() {
    assert_eq!(
        reason::names(reason::CONE | reason::GUIDANCE_SILENT),
        vec!["cone", "guidance-silent"]
    );
    assert!(reason::names(0).is_empty());
    let all: u32 = reason::NAMES.iter().map(|(b, _)| b).fold(0, |a, b| a | b);
    assert_eq!(
        all.count_ones() as usize,
        reason::NAMES.len(),
        "reason bits overlap"
    );
    // the first contract's bits keep their values (recordings and peers decode them)
    assert_eq!(reason::GEOFENCE, 1 << 11);
    assert_eq!(reason::CONE, 1);
    assert_eq!(all, (1 << 19) - 1, "bits 0-18, no gap");
    assert_eq!(
        reason::names(reason::MOCAP_FROZEN | reason::ESCALATED | reason::SETPOINT_INVALID),
        vec!["mocap-frozen", "escalated", "setpoint-invalid"]
    );
}

#[test]
fn namespaces_are_checked() {
    assert!(validate_namespace("lab-1_a").is_ok());
    assert!(validate_namespace("").is_err());
    assert!(validate_namespace("a/b").is_err());
    assert!(validate_namespace(&"x".repeat(33)).is_err());
}

#[test]
fn a_setpoint_acknowledges_only_the_request_it_names() {
    let id: u64 = 0x1234_5678_9abc_def0;
    let mut s = Setpoint::default();
    assert_eq!(s.acknowledges(id), None, "nothing handled yet");
    s.operator_ack = id as u32;
    assert_eq!(
        s.acknowledges(id),
        None,
        "outcome none: not an acknowledgement"
    );
    s.operator_outcome = RequestOutcome::Accepted as u8;
    assert_eq!(s.acknowledges(id), Some(RequestOutcome::Accepted));
    s.operator_outcome = RequestOutcome::Refused as u8;
    assert_eq!(s.acknowledges(id), Some(RequestOutcome::Refused));
    assert_eq!(s.acknowledges(id + 1), None, "another request");
    s.operator_outcome = 9;
    assert_eq!(s.acknowledges(id), None, "not a valid outcome");
    // the acknowledgement fills v1's padding: the layout of every other field is unchanged
    assert_eq!(std::mem::offset_of!(Setpoint, phase), 256);
    assert_eq!(std::mem::offset_of!(Setpoint, operator_ack), 260);
}
