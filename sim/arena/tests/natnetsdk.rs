//! perch-natnet's encoder checked by the official decoder: the NatNet SDK Python client (PyPI
//! `natnetsdk` 4.1.1, its `NatNetClient` unpacker) decodes the arena's frames (two rigid
//! bodies with noise, tracking lost in some frames, camera ticks on the arena clock) and a full
//! encoder frame (marker sets, other markers, a skeleton, an asset, labeled markers, a force
//! plate, a device) to the values the encoder was given, in NatNet 3.0, 4.0 and 4.1; and the
//! arena's MODELDEF and SERVERINFO to the bodies' names and ids and the server's versions.
//! No perch decoder is in the loop (perch-natnet's own round trip is its tests/roundtrip.rs).
//!
//! What the SDK cannot read, stated precisely: in 4.0 it reads the 4.1 precision timestamp
//! (`if major >= 4:` in `__unpack_frame_suffix_data`, NatNetClient.py, under its own comment
//! "Precision Timestamp (Version 4.1 and later)") although 4.0 frames have none (FIELD-NOTES;
//! perch's decoder and encoder, like the SDK's comment, put it in 4.1 only):
//! its 8 bytes are taken from the frame params and the end-of-data tag, and the params read
//! past the end raise `struct.error`. Everything before the suffix (the rigid bodies its
//! listener delivers, frame number) still matches; the test checks both.
#![allow(clippy::unwrap_used, clippy::float_cmp)]

mod common;

use common::peers::python;
use perch_arena::{
    encode_sample, frame_of, model_def, server_info, Arena, ArenaConfig, MocapSample,
};
use perch_natnet::{
    encode_frame, AnalogData, CameraTicks, FrameOfData, LabeledMarker, MarkerSet, NatNetVersion,
    PrecisionTimestamp, RawSection, RigidBody, RigidBodyMarker, Skeleton,
};
use serde_json::Value;
use std::path::PathBuf;
use std::process::Command;

const CLOCK_HZ: u64 = 10_000_000;
const LATENCY_NS: u64 = 3_000_000;

/// 60 frames of the arena (noise on), the follower untracked in every 7th.
fn arena_samples() -> Vec<MocapSample> {
    let mut a = Arena::new(ArenaConfig::default(), 11).unwrap();
    let mut out = Vec::new();
    while out.len() < 60 {
        a.step();
        for mut s in a.take_frames() {
            if s.frame_number % 7 == 3 {
                s.bodies[1].tracked = false;
            }
            out.push(s);
        }
    }
    out
}

fn body(id: i32, k: f32, markers: bool) -> RigidBody {
    RigidBody {
        id,
        position: [0.1 * k, 1.2 + k, -0.3 * k],
        orientation: [0.1, -0.2, 0.3, 0.927_361_8],
        markers: if markers {
            vec![RigidBodyMarker {
                position: [k, 2.0 * k, 3.0],
                id: 40 + id,
                size: 0.012,
            }]
        } else {
            Vec::new()
        },
        mean_error: 0.000_25 * k,
        params: Some(if id % 2 == 0 { 0 } else { 1 }),
    }
}

/// An asset in the layout the SDK reads (`__unpack_asset`): id, one rigid body, one marker.
fn asset_bytes() -> Vec<u8> {
    let mut b = Vec::new();
    b.extend_from_slice(&77i32.to_le_bytes());
    b.extend_from_slice(&1i32.to_le_bytes());
    b.extend_from_slice(&5i32.to_le_bytes());
    for v in [0.5f32, 1.0, 1.5, 0.0, 0.0, 0.0, 1.0, 0.0003] {
        b.extend_from_slice(&v.to_le_bytes());
    }
    b.extend_from_slice(&1i16.to_le_bytes());
    b.extend_from_slice(&1i32.to_le_bytes());
    b.extend_from_slice(&9i32.to_le_bytes());
    for v in [0.1f32, 0.2, 0.3, 0.014] {
        b.extend_from_slice(&v.to_le_bytes());
    }
    b.extend_from_slice(&0i16.to_le_bytes());
    b.extend_from_slice(&0.0001f32.to_le_bytes());
    b
}

/// Every section filled, as the version has it.
fn full_frame(v: NatNetVersion) -> FrameOfData {
    let mut f = FrameOfData::empty(4242);
    f.marker_sets = vec![MarkerSet {
        name: "carrier".into(),
        markers: vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]],
    }];
    f.other_markers = vec![[7.0, 8.0, 9.0]];
    f.rigid_bodies = vec![
        body(1, 1.0, !v.at_least(3, 0)),
        body(2, 2.0, !v.at_least(3, 0)),
    ];
    f.skeletons = vec![Skeleton {
        id: 3,
        bones: vec![body(301, 3.0, !v.at_least(3, 0))],
    }];
    if v.at_least(4, 1) {
        f.assets = Some(RawSection {
            count: 1,
            bytes: asset_bytes(),
        });
        f.precision_timestamp = Some(PrecisionTimestamp {
            secs: 1_765_000_000,
            fraction: 123_456,
        });
    }
    f.labeled_markers = vec![LabeledMarker {
        id: (1 << 16) | 2,
        position: [0.3, 0.4, 0.5],
        size: 0.014,
        params: Some(4),
        residual: Some(0.0002),
    }];
    f.force_plates = vec![AnalogData {
        id: 1,
        channels: vec![vec![1.5, 2.5], vec![3.5]],
    }];
    f.devices = vec![AnalogData {
        id: 2,
        channels: vec![vec![0.25]],
    }];
    f.timecode = 0x0102_0304;
    f.timecode_subframe = 5;
    f.timestamp = Some(12.345_678_9);
    f.ticks = Some(CameraTicks {
        mid_exposure: 123_456_789,
        data_received: 123_466_789,
        transmit: 123_486_789,
    });
    f.params = Some(1);
    f
}

/// Runs the SDK over the datagrams; one JSON value per datagram.
fn sdk_decode(datagrams: &[Vec<u8>], v: NatNetVersion, tag: &str) -> Vec<Value> {
    let path = std::env::temp_dir().join(format!(
        "natnetsdk-{}-{tag}-{}{}.bin",
        std::process::id(),
        v.major,
        v.minor
    ));
    let mut file = Vec::new();
    for d in datagrams {
        file.extend_from_slice(&(d.len() as u32).to_le_bytes());
        file.extend_from_slice(d);
    }
    std::fs::write(&path, file).unwrap();
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/py/natnetsdk_decode.py");
    let out = Command::new(python())
        .arg(script)
        .arg(&path)
        .args([v.major.to_string(), v.minor.to_string()])
        .output()
        .unwrap();
    let _ = std::fs::remove_file(&path);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let lines: Vec<Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), datagrams.len());
    lines
}

/// The f32 a JSON number stands for (serde_json's default float parsing may be 1 ulp off in
/// f64, never in f32).
fn f32_of(v: &Value) -> f32 {
    v.as_f64().unwrap() as f32
}

/// The SDK's bodies equal the encoder's input, value for value (the wire's f32s exactly).
fn assert_bodies(sdk: &Value, bodies: &[RigidBody], full: bool, ctx: &str) {
    let got = sdk["bodies"].as_array().unwrap();
    assert_eq!(got.len(), bodies.len(), "{ctx}: {sdk}");
    for (g, b) in got.iter().zip(bodies) {
        let g = g.as_array().unwrap();
        assert_eq!(g[0].as_i64().unwrap(), b.id as i64, "{ctx}");
        for k in 0..3 {
            assert_eq!(f32_of(&g[1 + k]), b.position[k], "{ctx}");
        }
        for k in 0..4 {
            assert_eq!(f32_of(&g[4 + k]), b.orientation[k], "{ctx}");
        }
        if full {
            assert_eq!(f32_of(&g[8]), b.mean_error, "{ctx}");
            assert_eq!(g[9].as_bool().unwrap(), b.tracking_valid(), "{ctx}");
        }
    }
}

/// The frame suffix the SDK read equals the encoder's input.
fn assert_suffix(sdk: &Value, f: &FrameOfData, v: NatNetVersion, ctx: &str) {
    assert_eq!(
        sdk["frame"].as_i64().unwrap(),
        f.frame_number as i64,
        "{ctx}"
    );
    let (ts, want) = (sdk["timestamp"].as_f64().unwrap(), f.timestamp.unwrap());
    assert!(
        (ts - want).abs() <= 1e-12 * want.abs(),
        "{ctx}: {ts} {want}"
    );
    let t = f.ticks.unwrap();
    assert_eq!(sdk["mid"].as_u64(), Some(t.mid_exposure), "{ctx}");
    assert_eq!(sdk["received"].as_u64(), Some(t.data_received), "{ctx}");
    assert_eq!(sdk["transmit"].as_u64(), Some(t.transmit), "{ctx}");
    assert_eq!(sdk["param"].as_i64(), f.params.map(i64::from), "{ctx}");
    if v.at_least(4, 1) {
        // the arena's frames carry none: the encoder writes an absent field as 0
        let p = f.precision_timestamp.unwrap_or(PrecisionTimestamp {
            secs: 0,
            fraction: 0,
        });
        assert_eq!(sdk["prec_secs"].as_u64(), Some(p.secs as u64), "{ctx}");
        assert_eq!(sdk["prec_frac"].as_u64(), Some(p.fraction as u64), "{ctx}");
    }
    // the SDK stops at the frame params; the 4-byte end-of-data tag follows
    assert_eq!(
        sdk["consumed"].as_u64().unwrap() + 4,
        sdk["size"].as_u64().unwrap(),
        "{ctx}: the SDK read the whole frame"
    );
}

fn check(v: NatNetVersion) {
    let samples = arena_samples();
    // what the arena sends (its own encoding path) and the frames it encodes
    let mut datagrams: Vec<Vec<u8>> = samples
        .iter()
        .map(|s| encode_sample(s, v, CLOCK_HZ, LATENCY_NS).unwrap())
        .collect();
    let mut frames: Vec<FrameOfData> = samples
        .iter()
        .map(|s| frame_of(s, CLOCK_HZ, LATENCY_NS))
        .collect();
    frames.push(full_frame(v));
    datagrams.push(encode_frame(&full_frame(v), v).unwrap());
    let sdk = sdk_decode(&datagrams, v, "stream");
    let mut untracked = 0;
    for (i, (f, s)) in frames.iter().zip(&sdk).enumerate() {
        let ctx = format!("NatNet {v}, datagram {i}");
        if v == NatNetVersion::V4_0 {
            // the SDK reads a precision timestamp 4.0 does not have, then fails in the suffix
            assert!(!s["ok"].as_bool().unwrap(), "{ctx}: {s}");
            let e = s["error"].as_str().unwrap();
            assert!(e.starts_with("error: unpack requires"), "{ctx}: {e}");
            // what it delivered before that: the top-level rigid bodies, then the skeleton's
            let mut all = f.rigid_bodies.clone();
            all.extend(f.skeletons.iter().flat_map(|k| k.bones.clone()));
            assert_bodies(s, &all, false, &ctx);
        } else {
            assert!(s["ok"].as_bool().unwrap(), "{ctx}: {s}");
            assert_bodies(s, &f.rigid_bodies, true, &ctx);
            assert_suffix(s, &f, v, &ctx);
        }
        untracked += f
            .rigid_bodies
            .iter()
            .filter(|b| !b.tracking_valid())
            .count();
    }
    assert!(untracked >= 8, "tracking lost in some frames: {untracked}");
    println!(
        "NatNet {v}: natnetsdk {} {} datagrams ({} arena frames + a full frame)",
        if v == NatNetVersion::V4_0 {
            "delivered the rigid bodies of, then failed in the suffix of,"
        } else {
            "decoded, to the encoder's input,"
        },
        datagrams.len(),
        samples.len()
    );
}

#[test]
fn natnetsdk_decodes_the_arena_and_encoder_frames_in_3_0_to_their_values() {
    check(NatNetVersion::V3_0);
}

#[test]
fn natnetsdk_decodes_the_arena_and_encoder_frames_in_4_1_to_their_values() {
    check(NatNetVersion::V4_1);
}

#[test]
fn natnetsdk_reads_4_0_frames_as_4_1_and_fails_in_the_suffix() {
    check(NatNetVersion::V4_0);
}

#[test]
fn natnetsdk_reads_the_arenas_modeldef_and_serverinfo() {
    for v in [
        NatNetVersion::V3_0,
        NatNetVersion::V4_0,
        NatNetVersion::V4_1,
    ] {
        let datagrams = vec![
            model_def(v, &[("target", 1), ("follower", 2)]).unwrap(),
            server_info(v, CLOCK_HZ, 1511, None).unwrap(),
        ];
        let sdk = sdk_decode(&datagrams, v, "modeldef");
        let ctx = format!("NatNet {v}");
        let (md, si) = (&sdk[0], &sdk[1]);
        assert!(md["ok"].as_bool().unwrap(), "{ctx}: {md}");
        let bodies: Vec<(String, i64, i64)> = md["descriptions"]
            .as_array()
            .unwrap()
            .iter()
            .map(|d| {
                let d = d.as_array().unwrap();
                for k in 3..6 {
                    assert_eq!(d[k].as_f64(), Some(0.0), "{ctx}: offset {d:?}");
                }
                assert_eq!(d[6].as_u64(), Some(0), "{ctx}: no markers {d:?}");
                (
                    d[0].as_str().unwrap().to_string(),
                    d[1].as_i64().unwrap(),
                    d[2].as_i64().unwrap(),
                )
            })
            .collect();
        assert_eq!(
            bodies,
            vec![("target".into(), 1, -1), ("follower".into(), 2, -1)],
            "{ctx}"
        );
        assert_eq!(
            md["consumed"], md["size"],
            "{ctx}: the SDK read the whole MODELDEF"
        );
        assert!(si["ok"].as_bool().unwrap(), "{ctx}: {si}");
        assert_eq!(si["app"], "Motive", "{ctx}");
        assert_eq!(si["app_version"], serde_json::json!([3, 1, 0, 0]), "{ctx}");
        assert_eq!(
            si["natnet_version"],
            serde_json::json!([v.major, v.minor, 0, 0]),
            "{ctx}"
        );
        // the SDK reads the 264-byte sender block; the 15 bytes of clock and stream follow
        assert_eq!(si["consumed"].as_u64(), Some(264), "{ctx}");
        assert_eq!(si["size"].as_u64(), Some(264 + 15), "{ctx}");
    }
    println!("natnetsdk read the arena's MODELDEF and SERVERINFO in NatNet 3.0, 4.0 and 4.1");
}
