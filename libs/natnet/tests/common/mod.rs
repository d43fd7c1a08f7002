//! The real NatNet packets of `fixtures/natnet/` (Motive 1.5-2.1, NatNet 2.5-3.0), shared by
//! the robustness and conformance tests of perch-natnet and perch-mocap (mocap includes this
//! file by path).
#![allow(dead_code)]

use perch_natnet::NatNetVersion;
use std::path::PathBuf;

/// `fixtures/natnet/` at the repository's root (the including crate sits two levels down).
pub fn fixtures() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/natnet")
}

pub fn fixture(rel: &str) -> Vec<u8> {
    let p = fixtures().join(rel);
    std::fs::read(&p).unwrap_or_else(|e| panic!("cannot read {}: {e}", p.display()))
}

#[track_caller]
pub fn near(a: f64, b: f64, tol: f64) {
    assert!((a - b).abs() <= tol, "{a} != {b} (tolerance {tol})");
}

#[track_caller]
pub fn near3(a: [f32; 3], b: [f64; 3], tol: f64) {
    for k in 0..3 {
        near(a[k] as f64, b[k], tol);
    }
}

/// The real frames and the version they are in.
pub fn real_frames() -> Vec<(Vec<u8>, NatNetVersion)> {
    let mut out = vec![
        (
            fixture("natnet-3.0-motive-2.1/mocapframe_packet_v3.bin"),
            NatNetVersion::V3_0,
        ),
        (
            fixture("natnet-3.0-motive-2.1/mocapframe_packet_occluded_v3.bin"),
            NatNetVersion::V3_0,
        ),
    ];
    for (m, v) in [
        ("1.5.0", NatNetVersion::V2_5),
        ("1.6b2", NatNetVersion::V2_6),
        ("1.7.2", NatNetVersion::V2_7),
        ("1.9.0", NatNetVersion::V2_9),
    ] {
        for i in 1..=2 {
            out.push((
                fixture(&format!("natnet-2.x-motive-1.x/frame-motive-{m}-00{i}.bin")),
                v,
            ));
        }
    }
    out
}

pub fn all_fixture_packets() -> Vec<Vec<u8>> {
    let mut out: Vec<Vec<u8>> = real_frames().into_iter().map(|(b, _)| b).collect();
    for f in [
        "serverinfo_packet_v3.bin",
        "modeldef_packet_v3.bin",
        "connect_packet_v3.bin",
        "discovery_packet_v3.bin",
        "echorequest_packet_v3.bin",
        "echoresponse_packet_v3.bin",
        "requestmodeldef_packet_v3.bin",
    ] {
        out.push(fixture(&format!("natnet-3.0-motive-2.1/{f}")));
    }
    out
}

/// With the header's payload size rewritten to match `bytes`.
pub fn fix_header(mut bytes: Vec<u8>) -> Vec<u8> {
    if bytes.len() >= 4 {
        let n = (bytes.len() - 4) as u16;
        bytes[2..4].copy_from_slice(&n.to_le_bytes());
    }
    bytes
}
