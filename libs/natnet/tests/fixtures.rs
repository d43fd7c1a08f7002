//! Conformance: the decoder against packets that real Motive servers sent
//! (`fixtures/natnet/`, see its README.md for where each value comes from). The session
//! capture of those packets (pcapng) is read by perch-mocap's tests/capture.rs.

#![allow(clippy::float_cmp, clippy::needless_range_loop)] // exact comparisons are intended

use perch_natnet::{
    decode, decode_frame, message_id, DataDescription, FrameOfData, Message, NatNetVersion,
};
use std::net::Ipv4Addr;
mod common;
use common::{fixture as read, near, near3};

fn v3(name: &str) -> Vec<u8> {
    read(&format!("natnet-3.0-motive-2.1/{name}"))
}

fn v2(name: &str) -> Vec<u8> {
    read(&format!("natnet-2.x-motive-1.x/{name}"))
}

// ---------------------------------------------------------------- NatNet 3.0 (Motive 2.1)

#[test]
fn frame_v3_values() {
    let bytes = v3("mocapframe_packet_v3.bin");
    assert_eq!(bytes.len(), 336);
    let f = decode_frame(&bytes, NatNetVersion::V3_0).expect("decodes");
    assert_eq!(f.frame_number, 162734);
    assert_eq!(f.marker_sets.len(), 0);
    assert_eq!(f.other_markers.len(), 5);
    assert_eq!(f.rigid_bodies.len(), 1);
    let b = &f.rigid_bodies[0];
    assert_eq!(b.id, 2);
    near3(b.position, [0.1744466, 1.4471314, -0.7343040], 1e-7);
    let q = [-0.05459423, 0.5099482, 0.04370357, -0.8573577];
    for k in 0..4 {
        near(b.orientation[k] as f64, q[k], 1e-7);
    }
    near(b.mean_error as f64, 0.0005152203, 1e-10);
    assert!(b.tracking_valid());
    assert!(b.markers.is_empty(), "3.0 rigid bodies carry no markers");
    assert_eq!(f.skeletons.len(), 0);
    assert_eq!(f.labeled_markers.len(), 6);
    near(f.timestamp.expect("3.0 has a timestamp"), 1356.1167, 1e-4);
    let t = f.ticks.expect("3.0 has camera ticks");
    assert_eq!(t.mid_exposure, 1416497730518);
    assert_eq!(t.data_received, 1416497745808);
    assert_eq!(t.transmit, 1416497748722);
    assert_eq!(f.params, Some(0));
    assert_eq!(f.software_latency, None);
    assert!(f.force_plates.is_empty() && f.devices.is_empty());
    // latency (transmit - mid-exposure) / clock = 18204 / 3312787
    assert_eq!(t.transmit - t.mid_exposure, 18204);
    near(t.latency_s(3312787).expect("clock known"), 0.005495, 5e-7);
    // labeled markers as the SampleClient printed them (first: model 2, marker 1)
    let m = &f.labeled_markers[0];
    assert_eq!((m.model_id(), m.marker_id()), (2, 1));
    assert!(m.residual.is_some() && m.params.is_some());
    assert_eq!(f.labeled_markers[5].marker_id(), 50007);
}

#[test]
fn frame_v3_generic_decode_agrees() {
    let bytes = v3("mocapframe_packet_v3.bin");
    match decode(&bytes, NatNetVersion::V3_0).expect("decodes") {
        Message::FrameOfData(f) => assert_eq!(f.frame_number, 162734),
        other => panic!("expected a frame, got {other:?}"),
    }
}

#[test]
fn frame_v3_occluded() {
    let f = decode_frame(
        &v3("mocapframe_packet_occluded_v3.bin"),
        NatNetVersion::V3_0,
    )
    .expect("decodes");
    assert_eq!(f.frame_number, 269007);
    assert_eq!(f.rigid_bodies.len(), 1);
    assert_eq!(f.rigid_bodies[0].id, 7);
    let occluded = f
        .labeled_markers
        .iter()
        .filter(|m| m.params.is_some_and(|p| p & 0x01 != 0))
        .count();
    assert_eq!(occluded, 1, "one marker occluded: {:?}", f.labeled_markers);
}

#[test]
fn serverinfo_v3() {
    let bytes = v3("serverinfo_packet_v3.bin");
    assert_eq!(bytes.len(), 283);
    let Message::ServerInfo(s) = decode(&bytes, NatNetVersion::V3_0).expect("decodes") else {
        panic!("not a SERVERINFO")
    };
    assert_eq!(s.sender.app_name, "Motive");
    assert_eq!(&s.sender.app_version[..2], &[2, 1]);
    assert_eq!(&s.sender.natnet_version[..2], &[3, 0]);
    assert_eq!(
        NatNetVersion::from_bytes(s.sender.natnet_version),
        Some(NatNetVersion::V3_0)
    );
    let st = s.stream.expect("3.0 SERVERINFO has the stream part");
    assert_eq!(st.clock_hz, 3312787);
    assert_eq!(st.data_port, 1511);
    assert_eq!(st.multicast_group, Ipv4Addr::new(239, 255, 42, 99));
}

#[test]
fn modeldef_v3() {
    let bytes = v3("modeldef_packet_v3.bin");
    assert_eq!(bytes.len(), 249);
    let Message::ModelDef(d) = decode(&bytes, NatNetVersion::V3_0).expect("decodes") else {
        panic!("not a MODELDEF")
    };
    let bodies: Vec<_> = d
        .iter()
        .filter_map(|x| match x {
            DataDescription::RigidBody(b) => Some(b),
            _ => None,
        })
        .collect();
    assert_eq!(bodies.len(), 1);
    assert_eq!(bodies[0].name, "RaceQuad");
    assert_eq!(bodies[0].id, 2);
    assert_eq!(bodies[0].markers.len(), 5);
    let sets: Vec<_> = d
        .iter()
        .filter_map(|x| match x {
            DataDescription::MarkerSet { name, markers } => Some((name.as_str(), markers.len())),
            _ => None,
        })
        .collect();
    assert_eq!(sets, vec![("RaceQuad", 5), ("all", 5)]);
}

#[test]
fn echo_v3() {
    let req = decode(&v3("echorequest_packet_v3.bin"), NatNetVersion::V3_0).expect("request");
    assert_eq!(req, Message::EchoRequest { stamp: 278554190 });
    let resp = decode(&v3("echoresponse_packet_v3.bin"), NatNetVersion::V3_0).expect("response");
    assert_eq!(
        resp,
        Message::EchoResponse {
            request_stamp: 278554190,
            received_stamp: 1416498545924
        }
    );
}

#[test]
fn connect_discovery_and_request_modeldef_v3() {
    for (file, id) in [
        ("connect_packet_v3.bin", message_id::CONNECT),
        ("discovery_packet_v3.bin", message_id::DISCOVERY),
    ] {
        let bytes = v3(file);
        assert_eq!(bytes.len(), 268);
        let s = match decode(&bytes, NatNetVersion::V3_0).expect(file) {
            Message::Connect(s) if id == message_id::CONNECT => s,
            Message::Discovery(s) if id == message_id::DISCOVERY => s,
            other => panic!("{file}: {other:?}"),
        };
        assert_eq!(s.app_name, "NatNetLib");
        assert_eq!(&s.natnet_version[..2], &[3, 0]);
    }
    let r = v3("requestmodeldef_packet_v3.bin");
    assert_eq!(r.len(), 4);
    assert_eq!(
        decode(&r, NatNetVersion::V3_0).expect("header only"),
        Message::RequestModelDef
    );
}

#[test]
fn the_wrong_version_is_an_error_not_a_wrong_frame() {
    let bytes = v3("mocapframe_packet_v3.bin");
    for v in [NatNetVersion::V2_9, NatNetVersion::V4_1] {
        let e = decode_frame(&bytes, v).expect_err("a 3.0 frame read as another version");
        assert!(!e.to_string().is_empty());
    }
    // 3.1 and 4.0 share 3.0's frame layout
    for v in [NatNetVersion::V3_1, NatNetVersion::V4_0] {
        assert_eq!(
            decode_frame(&bytes, v).expect("same layout").frame_number,
            162734
        );
    }
}

// ---------------------------------------------------------------- NatNet 2.x (Motive 1.x)

fn frame2(file: &str, v: NatNetVersion) -> FrameOfData {
    decode_frame(&v2(file), v).unwrap_or_else(|e| panic!("{file} as {v}: {e}"))
}

#[test]
fn sender_packets_2x() {
    for (file, minor) in [
        ("frame-motive-1.5.0-000.bin", 5u8),
        ("frame-motive-1.6b2-000.bin", 6),
        ("frame-motive-1.7.2-000.bin", 7),
        ("frame-motive-1.9.0-000.bin", 9),
    ] {
        let bytes = v2(file);
        assert_eq!(bytes.len(), 268, "{file}");
        let Message::ServerInfo(s) = decode(&bytes, NatNetVersion::V2_5).expect(file) else {
            panic!("{file}: not a sender packet")
        };
        assert_eq!(s.sender.app_name, "NatNetLib", "{file}");
        assert_eq!(&s.sender.natnet_version[..2], &[2, minor], "{file}");
        assert!(s.stream.is_none(), "{file}: 2.x has no stream part");
    }
}

#[test]
fn motive_1_5_natnet_2_5() {
    let v = NatNetVersion::V2_5;
    let f = frame2("frame-motive-1.5.0-001.bin", v);
    assert_eq!(f.frame_number, 92881);
    let names: Vec<_> = f.marker_sets.iter().map(|s| s.name.as_str()).collect();
    assert!(
        names.contains(&"all") && names.contains(&"Rigid Body 1"),
        "{names:?}"
    );
    assert_eq!(f.other_markers.len(), 2);
    assert_eq!(f.rigid_bodies.len(), 1);
    let b = &f.rigid_bodies[0];
    assert_eq!(b.id, 1);
    assert_eq!(
        b.markers.iter().map(|m| m.id).collect::<Vec<_>>(),
        vec![1, 2, 3]
    );
    near3(b.position, [-0.26316, 0.03913, 1.12352], 1e-5);
    assert_eq!(b.params, None, "2.5 has no rigid-body params");
    assert!(b.tracking_valid());
    assert_eq!(f.labeled_markers.len(), 3);
    assert!(f.labeled_markers.iter().all(|m| m.params.is_none()));
    assert_eq!(f.timestamp, None, "2.5 has no timestamp");
    assert_eq!(f.params, None);
    assert!(f.software_latency.is_some());
    let g = frame2("frame-motive-1.5.0-002.bin", v);
    assert_eq!(g.frame_number, 92882);
}

#[test]
fn motive_1_6_natnet_2_6() {
    let v = NatNetVersion::V2_6;
    let f = frame2("frame-motive-1.6b2-001.bin", v);
    let g = frame2("frame-motive-1.6b2-002.bin", v);
    assert_eq!(g.frame_number, f.frame_number + 1);
    assert_eq!(f.rigid_bodies.len(), 1);
    let b = &f.rigid_bodies[0];
    assert_eq!(b.id, 1);
    assert_eq!(b.params, Some(1));
    assert!(b.tracking_valid());
    assert_eq!(b.markers.len(), 3);
    // 2.6: the timestamp is a float, the labeled markers have params
    let ts = f.timestamp.expect("2.6 has a timestamp");
    assert!(ts > 0.0 && ts == ts as f32 as f64, "{ts}");
    assert!(f.labeled_markers.iter().all(|m| m.params.is_some()));
    assert!(f.params.is_some());
}

#[test]
fn motive_1_7_natnet_2_7() {
    let v = NatNetVersion::V2_7;
    let f = frame2("frame-motive-1.7.2-001.bin", v);
    let names: Vec<_> = f.marker_sets.iter().map(|s| s.name.as_str()).collect();
    assert!(
        names.contains(&"all") && names.contains(&"Rigid Body 1"),
        "{names:?}"
    );
    assert_eq!(f.other_markers.len(), 2);
    assert_eq!(f.rigid_bodies.len(), 1);
    assert_eq!(f.rigid_bodies[0].id, 1);
    assert_eq!(
        f.rigid_bodies[0]
            .markers
            .iter()
            .map(|m| m.id)
            .collect::<Vec<_>>(),
        vec![1, 2, 3]
    );
    assert_eq!(f.labeled_markers.len(), 3);
    let ts = f.timestamp.expect("2.7 has a timestamp");
    near(ts, 3426.775, 1e-3);
    let g = frame2("frame-motive-1.7.2-002.bin", v);
    assert_eq!(g.frame_number, f.frame_number + 1);
    assert!(g.timestamp.expect("timestamp") > ts);
}

#[test]
fn motive_1_9_natnet_2_9() {
    let v = NatNetVersion::V2_9;
    let f = frame2("frame-motive-1.9.0-001.bin", v);
    assert_eq!(f.frame_number, 11823217);
    let names: Vec<_> = f.marker_sets.iter().map(|s| s.name.as_str()).collect();
    assert!(
        names.contains(&"all") && names.contains(&"Triangle"),
        "{names:?}"
    );
    let tri = f
        .marker_sets
        .iter()
        .find(|s| s.name == "Triangle")
        .expect("Triangle");
    near3(tri.markers[0], [0.344206, 0.015133, 0.150544], 1e-6);
    assert_eq!(f.other_markers.len(), 0);
    assert_eq!(f.rigid_bodies.len(), 1);
    let b = &f.rigid_bodies[0];
    assert_eq!(b.id, 2);
    near3(b.position, [0.24534, 0.01696, 0.22016], 1e-5);
    assert!(b.tracking_valid());
    assert_eq!(f.labeled_markers.len(), 3);
    // force plates present in 2.9 (none connected)
    assert!(f.force_plates.is_empty());
    assert!(f.timestamp.is_some());
    let g = frame2("frame-motive-1.9.0-002.bin", v);
    assert_eq!(g.frame_number, 11823218);
    // the same bytes read as 2.7 (no force-plate count) leave 4 bytes over: an error
    assert!(decode_frame(&v2("frame-motive-1.9.0-001.bin"), NatNetVersion::V2_7).is_err());
}
