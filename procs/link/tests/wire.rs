//! The bytes on the wire, pure: framing of datagrams (garbage, truncated, bad CRC), signing
//! (sign, verify, wrong key, replay, unsigned where required), MAVLink 1, bad enums, the key
//! files and their config errors.

#![allow(clippy::unwrap_used)]

use mavlink::dialects::common::{
    MavAutopilot, MavMessage, MavModeFlag, MavState, MavType, HEARTBEAT_DATA,
};
use mavlink::{MAVLinkV2MessageRaw, MavHeader};
use perch_common::PipelineFile;
use perch_link::{
    gcs_heartbeat, key_from_bytes, scan, Damage, KeyFormat, LinkConfigError, LinkSettings,
    LoadError, Reject, Wire,
};
use proptest::prelude::*;
use std::path::PathBuf;

const KEY: [u8; 32] = [7u8; 32];

fn heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 6 << 16,
        mavtype: MavType::MAV_TYPE_QUADROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
        base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

fn bytes(w: &Wire, msg: &MavMessage) -> Vec<u8> {
    w.encode(1, 1, msg).raw_bytes().to_vec()
}

#[test]
fn scan_takes_whole_frames_and_names_each_damaged_stretch() {
    let w = Wire::unsigned();
    let a = bytes(&w, &heartbeat());
    let b = bytes(&w, &gcs_heartbeat());
    // two good frames back to back
    let two = [a.clone(), b.clone()].concat();
    let s = scan(&two);
    assert_eq!(s.frames, vec![&a[..], &b[..]]);
    assert!(s.damage.is_empty());

    // garbage before, between and after
    let junk = b"\x00\x11hello";
    let d = [&junk[..], &a, &junk[..], &b, &junk[..]].concat();
    let s = scan(&d);
    assert_eq!(s.frames.len(), 2);
    assert_eq!(s.damage, vec![Damage::Garbage; 3]);

    // a bad CRC (one payload byte flipped) between two good frames
    let mut bad = a.clone();
    bad[12] ^= 0x40;
    let three = [a.clone(), bad, b.clone()].concat();
    let s = scan(&three);
    assert_eq!(s.frames, vec![&a[..], &b[..]]);
    assert_eq!(s.damage, vec![Damage::BadCrc]);

    // truncated: the frame's declared length runs past the datagram
    let s = scan(&a[..a.len() - 3]);
    assert!(s.frames.is_empty());
    assert_eq!(s.damage, vec![Damage::Truncated]);
    let s = scan(&[0xFD]);
    assert_eq!(s.damage, vec![Damage::Truncated]);

    // unknown incompatibility flags
    let mut flags = a.clone();
    flags[2] = 0x80;
    assert_eq!(scan(&flags).damage, vec![Damage::BadFlags]);

    // an empty datagram is nothing
    assert_eq!(scan(&[]).frames.len() + scan(&[]).damage.len(), 0);
}

proptest! {
    #[test]
    fn scan_never_panics_and_keeps_good_frames(junk in proptest::collection::vec(any::<u8>(), 0..400), cut in 0usize..60) {
        let w = Wire::unsigned();
        let a = bytes(&w, &heartbeat());
        let s = scan(&junk);
        for f in &s.frames {
            // whatever scan takes is a whole frame that the wire can judge without panicking
            let _ = w.decode(f);
        }
        // a good frame after junk is still found, whatever the junk (unless the junk's own
        // candidate frame swallows it: then at least something is reported)
        let d = [junk.clone(), a.clone()].concat();
        let s = scan(&d);
        prop_assert!(s.frames.contains(&&a[..]) || !s.damage.is_empty());
        // a truncated copy never yields more than it holds
        let t = &a[..cut.min(a.len())];
        let s = scan(t);
        prop_assert!(s.frames.len() <= 1);
    }
}

#[test]
fn signed_frames_verify_and_the_wrong_key_does_not() {
    let tx = Wire::signed(KEY, 3, false);
    let rx = Wire::signed(KEY, 0, true);
    let f = bytes(&tx, &heartbeat());
    assert_eq!(f[2] & 1, 1, "the signed flag is set");
    assert_eq!(
        f.len(),
        12 + 9 + 13,
        "header, HEARTBEAT's 9 bytes, CRC, signature"
    );
    assert_eq!(f[f.len() - 13], 3, "the link id");
    let (h, m) = rx.decode(&f).expect("verifies");
    assert_eq!(
        h,
        MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: 0
        }
    );
    assert_eq!(m, heartbeat());

    // the same frame again: a replay (its timestamp does not go forward)
    assert_eq!(rx.decode(&f), Err(Reject::BadSignature(0)));
    // the next frame verifies
    assert!(rx.decode(&bytes(&tx, &heartbeat())).is_ok());

    // another key
    let other = Wire::signed([9u8; 32], 3, false);
    assert_eq!(
        rx.decode(&bytes(&other, &heartbeat())),
        Err(Reject::BadSignature(0))
    );
    // a tampered signature byte
    let mut t = bytes(&tx, &heartbeat());
    let n = t.len();
    t[n - 1] ^= 1;
    assert_eq!(rx.decode(&t), Err(Reject::BadSignature(0)));

    // unsigned frames: refused when required, taken otherwise
    let plain = bytes(&Wire::unsigned(), &heartbeat());
    assert_eq!(rx.decode(&plain), Err(Reject::Unsigned(0)));
    assert!(Wire::signed(KEY, 0, false).decode(&plain).is_ok());
    // without a key, signed frames are taken unchecked
    assert!(Wire::unsigned()
        .decode(&bytes(&other, &heartbeat()))
        .is_ok());
}

#[test]
fn mavlink1_and_bad_enums_are_refused_with_a_reason() {
    let w = Wire::unsigned();
    let mut v1 = Vec::new();
    mavlink::write_v1_msg(
        &mut v1,
        MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: 0,
        },
        &heartbeat(),
    )
    .unwrap();
    assert_eq!(scan(&v1).frames.len(), 1, "a CRC-valid MAVLink 1 frame");
    assert_eq!(w.decode(&v1), Err(Reject::Mavlink1(0)));

    // a HEARTBEAT with MAV_TYPE 250 (no such type), CRC fixed up: undecodable
    let mut raw = MAVLinkV2MessageRaw::new();
    raw.serialize_message(
        MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: 0,
        },
        &heartbeat(),
    );
    let mut f = raw.raw_bytes().to_vec();
    f[10 + 4] = 250; // payload: custom_mode (4 bytes), then type
    let end = f.len() - 2;
    let crc = mavlink::calculate_crc(&f[1..end], 50);
    f[end..].copy_from_slice(&crc.to_le_bytes());
    assert_eq!(scan(&f).frames.len(), 1, "CRC-valid");
    let e = w.decode(&f).unwrap_err();
    assert!(matches!(e, Reject::Undecodable { id: 0, .. }), "{e:?}");
    assert!(e.to_string().contains("message id 0"), "{e}");
}

#[test]
fn key_files_in_three_formats() {
    let hex = "07".repeat(32);
    assert_eq!(key_from_bytes(hex.as_bytes(), KeyFormat::Hex), Ok(KEY));
    assert_eq!(
        key_from_bytes(format!("  {hex}\n").as_bytes(), KeyFormat::Hex),
        Ok(KEY)
    );
    assert_eq!(key_from_bytes(&KEY, KeyFormat::Raw), Ok(KEY));
    // SHA-256("abc"), the FIPS 180-2 test vector; the trailing newline is not part of it
    let abc = key_from_bytes(b"abc\n", KeyFormat::Passphrase).unwrap();
    assert_eq!(
        abc[..4],
        [0xba, 0x78, 0x16, 0xbf],
        "SHA-256 of the passphrase"
    );
    assert_eq!(abc[31], 0xad);
    for (bytes, format, says) in [
        (&b"0707"[..], KeyFormat::Hex, "4 characters"),
        (&[7u8; 31][..], KeyFormat::Raw, "31 bytes"),
        (&b"\n"[..], KeyFormat::Passphrase, "empty"),
        (&[0u8; 32][..], KeyFormat::Raw, "all-zero"),
    ] {
        let (_, why) = key_from_bytes(bytes, format).unwrap_err();
        assert!(why.contains(says), "{why}");
    }
    let (_, why) = key_from_bytes("zz".repeat(32).as_bytes(), KeyFormat::Hex).unwrap_err();
    assert!(why.contains("not hex"), "{why}");
}

const BASE: &str = "[link]\ngcs_system_id = 255\ngcs_component_id = 190\ncommand_timeout_ms = 60\nheartbeat_timeout_ms = 3000\n";

fn load_in(dir: &std::path::Path, vehicle_extra: &str) -> Result<LinkSettings, LoadError> {
    let text = format!(
        "{BASE}[[link.vehicle]]\nname = \"target\"\nurl = \"udpout:127.0.0.1:1\"\nsystem_id = 1\ncomponent_id = 1\n{vehicle_extra}"
    );
    let f = PipelineFile::parse(dir.join("pipeline.toml"), &text).expect("toml");
    LinkSettings::from_file(&f)
}

#[test]
fn signing_config_reads_the_key_relative_to_the_launch_file_and_refuses_bad_ones() {
    let dir = std::env::temp_dir().join(format!("perch-wire-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("good.key"), "07".repeat(32)).unwrap();
    std::fs::write(dir.join("short.key"), "0707").unwrap();

    let s = load_in(
        &dir,
        "signing_key_file = \"good.key\"\nsigning_link_id = 4\nrequire_signed = true\n",
    )
    .expect("valid");
    assert_eq!(s.vehicles[0].key.map(|k| k.0), Some(KEY));
    assert_eq!(s.vehicles[0].config.signing_link_id, 4);
    assert!(
        !format!("{:?}", s.vehicles[0]).contains("7, 7"),
        "the key is not in Debug output"
    );
    assert_eq!(load_in(&dir, "").unwrap().vehicles[0].key, None);

    let invalid = |extra: &str| match load_in(&dir, extra) {
        Err(LoadError::Invalid { cause, .. }) => cause,
        other => panic!("expected an invalid config, got {other:?}"),
    };
    let e = invalid("signing_key_file = \"missing.key\"\n");
    assert!(matches!(e, LinkConfigError::Key { entry: 0, .. }), "{e:?}");
    let text = e.to_string();
    assert!(
        text.contains("vehicle[0].signing_key_file") && text.contains("missing.key"),
        "{text}"
    );
    let e = invalid("signing_key_file = \"short.key\"\n").to_string();
    assert!(e.contains("4 characters") && e.contains("hex"), "{e}");
    let e = invalid("signing_key_file = \"good.key\"\nsigning_key_format = \"raw\"\n").to_string();
    assert!(e.contains("64 bytes, a key is exactly 32"), "{e}");
    assert_eq!(
        invalid("require_signed = true\n"),
        LinkConfigError::RequireWithoutKey { entry: 0 }
    );
    // an unknown format is serde's error, naming the key
    let e = load_in(&dir, "signing_key_format = \"base64\"\n")
        .unwrap_err()
        .to_string();
    assert!(e.contains("base64"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn vision_config_keys_are_checked() {
    let load = |extra: &str| {
        let text = format!(
            "{BASE}{extra}[[link.vehicle]]\nname = \"target\"\nurl = \"udpout:127.0.0.1:1\"\nsystem_id = 1\ncomponent_id = 1\n"
        );
        let f = PipelineFile::parse(PathBuf::from("/x/p.toml"), &text).expect("toml");
        LinkSettings::from_file(&f)
    };
    let s =
        load("vision_message = \"odometry\"\nvision_every = 3\nodometry_velocity = \"mocap\"\n")
            .expect("valid");
    assert_eq!(s.config.vision_message, perch_link::VisionMessage::Odometry);
    assert_eq!(s.config.vision_every, 3);
    let d = load("").expect("defaults");
    assert_eq!(
        (d.config.vision_message, d.config.vision_every),
        (perch_link::VisionMessage::VisionPositionEstimate, 1)
    );
    assert!(matches!(
        load("vision_every = 0\n"),
        Err(LoadError::Invalid {
            cause: LinkConfigError::ZeroVisionEvery,
            ..
        })
    ));
    assert!(matches!(
        load("vision_sigma_floor_m = -1.0\n"),
        Err(LoadError::Invalid {
            cause: LinkConfigError::BadSigma { .. },
            ..
        })
    ));
    assert!(load("vision_message = \"mocap\"\n").is_err());
}
