//! The real Motive 2.1 session (`fixtures/natnet/natnet-3.0-motive-2.1/`, see its README.md)
//! through mocap: its pcapng capture read by [`Capture`] and replayed by [`ReplaySource`], its
//! frames' capture times and their mapping to NED checked against the values Motive's
//! SampleClient printed. The decoder's own conformance tests are perch-natnet's
//! tests/fixtures.rs.

#![allow(clippy::float_cmp, clippy::needless_range_loop)] // exact comparisons are intended

use perch_ipc::BODY_FOLLOWER;
use perch_mocap::{capture_ns, Capture, FrameMapper, Pace, ReplaySource};
use perch_natnet::{
    decode, decode_frame, message_id, FrameOfData, Message, NatNetVersion, UpAxis, NATNET_DATA_PORT,
};
use std::net::Ipv4Addr;
#[path = "../../../libs/natnet/tests/common/mod.rs"]
mod common;
use common::{fixture as read, fixtures, near, near3};

fn v3(name: &str) -> Vec<u8> {
    read(&format!("natnet-3.0-motive-2.1/{name}"))
}

// ---------------------------------------------------------------- NatNet 3.0 (Motive 2.1)

#[test]
fn frame_v3_capture_time_from_its_latency() {
    let f = decode_frame(&v3("mocapframe_packet_v3.bin"), NatNetVersion::V3_0).expect("decodes");
    // latency (transmit - mid-exposure) / clock = 18204 / 3312787, as the NED frame's capture time
    let (c, used) = capture_ns(&f, 10_000_000_000, 3312787);
    assert!(used);
    near((10_000_000_000 - c) as f64 * 1e-9, 0.005495, 5e-7);
}

#[test]
fn frame_v3_in_ned() {
    let f = decode_frame(&v3("mocapframe_packet_v3.bin"), NatNetVersion::V3_0).expect("decodes");
    let mut m = FrameMapper::new(1, 2, UpAxis::Y, 3312787);
    let out = m.map(&f, 1_000_000_000);
    let b = out.bodies[BODY_FOLLOWER];
    assert!(b.is_valid());
    assert_eq!(b.id, 2);
    // NED = (x, z, -y)
    near(b.position[0], 0.1744466, 1e-7);
    near(b.position[1], -0.7343040, 1e-7);
    near(b.position[2], -1.4471314, 1e-7);
    // q = (w, qx, qz, -qy), normalised
    let q = [-0.8573577, -0.05459423, 0.04370357, -0.5099482];
    for k in 0..4 {
        near(b.quat_wxyz[k], q[k], 1e-6);
    }
    assert!(!out.bodies[0].is_valid(), "body 1 is not in the frame");
}

// ---------------------------------------------------------------- the real session capture

const CAPTURE: &str = "natnet-3.0-motive-2.1/raw/traffic.pcapng";

fn capture_frames() -> Vec<(u64, FrameOfData)> {
    let cap = Capture::read(fixtures().join(CAPTURE)).expect("pcapng reads");
    assert_eq!(cap.stats.packets, 550, "{:?}", cap.stats);
    cap.on_port(NATNET_DATA_PORT)
        .filter(|d| d.payload.get(..2) == Some(&[7, 0]))
        .map(|d| {
            let f = decode_frame(&d.payload, NatNetVersion::V3_0)
                .unwrap_or_else(|e| panic!("a FRAMEOFDATA of the capture: {e}"));
            (d.ts_ns, f)
        })
        .collect()
}

#[test]
fn capture_all_518_frames_decode_without_gap() {
    let frames = capture_frames();
    assert_eq!(frames.len(), 518);
    let numbers: Vec<i32> = frames.iter().map(|(_, f)| f.frame_number).collect();
    assert_eq!(numbers[0], 162734);
    assert_eq!(*numbers.last().expect("frames"), 163251);
    assert!(numbers.windows(2).all(|w| w[1] == w[0] + 1), "a gap");
    for (_, f) in &frames {
        let b = f.rigid_body(2).expect("rigid body 2 in every frame");
        assert!(b.tracking_valid(), "frame {}", f.frame_number);
    }
    // 4.31 s from the first to the last frame (also checks the pcapng time unit)
    let span = (frames.last().expect("frames").0 - frames[0].0) as f64 * 1e-9;
    near(span, 4.31, 0.01);
    // all multicast from 192.168.0.106:1511 to 239.255.42.99
    let cap = Capture::read(fixtures().join(CAPTURE)).expect("pcapng reads");
    let frame_dgrams: Vec<_> = cap
        .on_port(NATNET_DATA_PORT)
        .filter(|d| d.payload.get(..2) == Some(&[7, 0]))
        .collect();
    assert!(frame_dgrams
        .iter()
        .all(|d| d.src.ip() == &Ipv4Addr::new(192, 168, 0, 106)
            && d.src.port() == 1511
            && d.dst.ip() == &Ipv4Addr::new(239, 255, 42, 99)));
    // the first frame of the capture is the fixture packet
    let fixture =
        decode_frame(&v3("mocapframe_packet_v3.bin"), NatNetVersion::V3_0).expect("fixture");
    assert_eq!(frames[0].1, fixture);
}

#[test]
fn capture_other_messages_decode() {
    let cap = Capture::read(fixtures().join(CAPTURE)).expect("pcapng reads");
    let mut seen = std::collections::BTreeSet::new();
    for d in &cap.datagrams {
        let Some(id) = perch_natnet::peek_message_id(&d.payload) else {
            continue;
        };
        if d.src.port() == 1510 || d.dst.port() == 1510 {
            let m = decode(&d.payload, NatNetVersion::V3_0)
                .unwrap_or_else(|e| panic!("message {id} on the command port: {e}"));
            if let Message::ServerInfo(s) = &m {
                assert_eq!(s.stream.as_ref().map(|s| s.clock_hz), Some(3312787));
            }
            seen.insert(id);
        }
    }
    for id in [
        message_id::CONNECT,
        message_id::SERVERINFO,
        message_id::MODELDEF,
        message_id::ECHOREQUEST,
        message_id::ECHORESPONSE,
        message_id::UNRECOGNIZED_REQUEST,
    ] {
        assert!(seen.contains(&id), "no message {id} in {seen:?}");
    }
}

#[test]
fn replay_source_reads_the_capture() {
    let mut r = ReplaySource::open(
        fixtures().join(CAPTURE),
        Pace::Fast,
        false,
        NatNetVersion::V3_0,
    )
    .expect("opens");
    assert_eq!(r.len(), 518);
    near(r.span_ns() as f64 * 1e-9, 4.31, 0.01);
    let clock = r
        .server_info()
        .and_then(|s| s.stream.as_ref())
        .map(|s| s.clock_hz);
    assert_eq!(clock, Some(3312787));
    let mut n = 0;
    loop {
        match r.poll() {
            perch_mocap::Event::Datagram { bytes, .. } => {
                decode_frame(bytes, NatNetVersion::V3_0).expect("decodes");
                n += 1;
            }
            perch_mocap::Event::Idle => {}
            perch_mocap::Event::End => break,
            perch_mocap::Event::Frame(_) => panic!("a capture yields datagrams"),
        }
    }
    assert_eq!(n, 518);
}

/// One frame of the SampleClient's text output.
#[derive(Debug)]
struct Golden {
    frame: i32,
    timestamp: f64,
    system_latency_ms: Option<f64>,
    body: Option<(i32, bool, [f64; 7])>,
}

fn golden() -> Vec<Golden> {
    let text = String::from_utf8_lossy(&read("natnet-3.0-motive-2.1/raw/SampleClient_output.txt"))
        .into_owned();
    let mut out: Vec<Golden> = Vec::new();
    let mut lines = text.lines().peekable();
    while let Some(line) = lines.next() {
        let line = line.trim();
        if let Some(n) = line.strip_prefix("FrameID : ") {
            out.push(Golden {
                frame: n.trim().parse().expect("frame id"),
                timestamp: f64::NAN,
                system_latency_ms: None,
                body: None,
            });
        } else if let Some(g) = out.last_mut() {
            if let Some(t) = line.strip_prefix("Timestamp : ") {
                g.timestamp = t.trim().parse().expect("timestamp");
            } else if let Some(l) = line.strip_prefix("System latency : ") {
                g.system_latency_ms = l.split_whitespace().next().and_then(|v| v.parse().ok());
            } else if let Some(rest) = line.strip_prefix("Rigid Body [ID=") {
                let id: i32 = rest
                    .split_whitespace()
                    .next()
                    .and_then(|v| v.parse().ok())
                    .expect("rigid body id");
                let valid = rest.contains("Valid=1");
                // the header line, then the values (other output may interleave: skip it)
                let mut values = None;
                for l in lines.by_ref() {
                    let nums: Vec<f64> = l
                        .split_whitespace()
                        .filter_map(|v| v.parse().ok())
                        .collect();
                    if nums.len() == 7 && l.starts_with('\t') {
                        values = Some([
                            nums[0], nums[1], nums[2], nums[3], nums[4], nums[5], nums[6],
                        ]);
                        break;
                    }
                }
                if let Some(v) = values {
                    g.body = Some((id, valid, v));
                }
            }
        }
    }
    out
}

#[test]
fn capture_matches_the_sample_client_golden_values() {
    let golden = golden();
    assert!(golden.len() >= 200, "{} frames parsed", golden.len());
    assert_eq!(golden[0].frame, 162734);
    let frames = capture_frames();
    let mut checked = 0;
    // spot checks across the file: first, a few in the middle, the last
    let picks = [0, 1, 2, 50, 100, 150, 200, golden.len() - 1];
    for &i in &picks {
        let g = &golden[i];
        let (_, f) = frames
            .iter()
            .find(|(_, f)| f.frame_number == g.frame)
            .unwrap_or_else(|| panic!("frame {} not in the capture", g.frame));
        // printed with %3.2f: within half a unit of the last digit (+ float slack)
        let tol = 0.005 + 1e-6;
        near(f.timestamp.expect("timestamp"), g.timestamp, tol);
        if let Some(ms) = g.system_latency_ms {
            let t = f.ticks.expect("ticks");
            near(t.latency_s(3312787).expect("latency") * 1e3, ms, tol);
        }
        let (id, valid, v) = g
            .body
            .unwrap_or_else(|| panic!("frame {}: no rigid body", g.frame));
        let b = f.rigid_body(id).expect("the golden body");
        assert_eq!(b.tracking_valid(), valid);
        near3(b.position, [v[0], v[1], v[2]], tol);
        for k in 0..4 {
            near(b.orientation[k] as f64, v[3 + k], tol);
        }
        checked += 1;
    }
    assert_eq!(checked, picks.len());
}
