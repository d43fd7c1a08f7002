//! The arena's vehicles pin their ground station as a real vehicle's udpin link must: the
//! first address with a valid MAVLink frame, moved only by a valid frame of that system. A
//! stranger at 50 Hz (garbage, another system's HEARTBEAT) gets no datagram.
#![allow(clippy::unwrap_used)]

mod common;

use common::peers::{ports, spawn_arena as spawn};
use mavlink::dialects::common::{
    MavAutopilot, MavMessage, MavModeFlag, MavState, MavType, HEARTBEAT_DATA,
};
use mavlink::MavHeader;
use std::net::UdpSocket;
use std::time::{Duration, Instant};

fn heartbeat(system_id: u8) -> Vec<u8> {
    let mut out = Vec::new();
    let msg = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_GCS,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    });
    mavlink::write_v2_msg(
        &mut out,
        MavHeader {
            system_id: system_id.into(),
            component_id: 190,
            sequence: 0,
        },
        &msg,
    )
    .unwrap();
    out
}

#[test]
fn a_stranger_cannot_take_the_arena_vehicles_output() {
    let base = ports();
    let text = format!(
        "[pipeline]\nnamespace = \"arenat{pid}x{base}\"\n[arena]\nnatnet_dest = \"\"\nseed = 3\n\
         [[arena.vehicle]]\nname = \"target\"\nlisten = \"127.0.0.1:{t}\"\nsystem_id = 1\nbody_id = 1\npreset = \"CARRIER-1\"\nstart_ned = [0.0, 0.0, 0.0]\n\
         [[arena.vehicle]]\nname = \"follower\"\nlisten = \"127.0.0.1:{f}\"\nsystem_id = 2\nbody_id = 2\npreset = \"ANT-R\"\nstart_ned = [0.0, 2.0, 0.0]\n",
        pid = std::process::id(),
        t = base + 2,
        f = base + 3
    );
    let cfg = std::env::temp_dir().join(format!("arena-trust-{}-{base}.toml", std::process::id()));
    std::fs::write(&cfg, text).unwrap();
    let _arena = spawn(&cfg);
    let vehicle = format!("127.0.0.1:{}", base + 3);
    let gcs = UdpSocket::bind("127.0.0.1:0").unwrap();
    let stranger = UdpSocket::bind("127.0.0.1:0").unwrap();
    for s in [&gcs, &stranger] {
        s.set_read_timeout(Some(Duration::from_millis(5))).unwrap();
    }
    // the ground station speaks until the vehicle answers
    let mut buf = [0u8; 4096];
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        gcs.send_to(&heartbeat(255), &vehicle).unwrap();
        if gcs.recv_from(&mut buf).is_ok() {
            break;
        }
        assert!(Instant::now() < deadline, "the arena never answered");
        std::thread::sleep(Duration::from_millis(50));
    }
    // 2 s of a stranger at 50 Hz
    let (mut to_gcs, mut to_stranger) = (0, 0);
    let start = Instant::now();
    for i in 0..100u32 {
        let d = if i % 2 == 0 { vec![0x42] } else { heartbeat(7) };
        stranger.send_to(&d, &vehicle).unwrap();
        if i % 25 == 0 {
            gcs.send_to(&heartbeat(255), &vehicle).unwrap();
        }
        let due = start + Duration::from_millis(20 * (u64::from(i) + 1));
        while Instant::now() < due {
            if gcs.recv_from(&mut buf).is_ok() {
                to_gcs += 1;
            }
            if stranger.recv_from(&mut buf).is_ok() {
                to_stranger += 1;
            }
        }
    }
    println!("arena hijack: 100 stranger datagrams, to the stranger {to_stranger}, to the ground station {to_gcs}");
    assert_eq!(to_stranger, 0);
    assert!(to_gcs > 20, "{to_gcs}");
    let _ = std::fs::remove_file(&cfg);
}
