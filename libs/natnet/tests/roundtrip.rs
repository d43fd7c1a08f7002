//! The encoder against the decoder (every version, proptest), and robustness: random bytes,
//! truncations and mutations of the real fixtures never panic.

#![allow(clippy::float_cmp, clippy::needless_range_loop)] // exact comparisons are intended

mod common;

use common::{all_fixture_packets, fix_header, fixture, real_frames};
use perch_natnet::{
    decode, decode_frame, encode_echo_request, encode_echo_response, encode_frame,
    encode_server_info, AnalogData, CameraTicks, DecodeError, FrameOfData, LabeledMarker,
    MarkerSet, Message, NatNetVersion, PrecisionTimestamp, RawSection, RigidBody, RigidBodyMarker,
    Sender, ServerInfo, ServerStream, Skeleton,
};
use proptest::collection::vec;
use proptest::prelude::*;
use std::net::Ipv4Addr;

// ------------------------------------------------------------------ deterministic

#[test]
fn re_encoding_real_frames_gives_the_same_bytes() {
    for (bytes, v) in real_frames() {
        let f = decode_frame(&bytes, v).expect("decodes");
        let again = encode_frame(&f, v).expect("encodes");
        assert_eq!(again, bytes, "version {v}, frame {}", f.frame_number);
    }
}

#[test]
fn echo_encodings_match_the_fixtures() {
    assert_eq!(
        encode_echo_request(278554190),
        fixture("natnet-3.0-motive-2.1/echorequest_packet_v3.bin")
    );
    assert_eq!(
        encode_echo_response(278554190, 1416498545924),
        fixture("natnet-3.0-motive-2.1/echoresponse_packet_v3.bin")
    );
}

#[test]
fn server_info_round_trips() {
    for stream in [
        None,
        Some(ServerStream {
            clock_hz: 10_000_000,
            data_port: 15511,
            multicast: true,
            multicast_group: Ipv4Addr::new(239, 255, 42, 99),
        }),
    ] {
        let info = ServerInfo {
            sender: Sender {
                app_name: "perch-natnet-sim".into(),
                app_version: [0, 1, 0, 0],
                natnet_version: [3, 0, 0, 0],
            },
            stream,
        };
        let bytes = encode_server_info(&info).expect("encodes");
        assert_eq!(
            decode(&bytes, NatNetVersion::V3_0).expect("decodes"),
            Message::ServerInfo(info)
        );
    }
}

#[test]
fn every_truncation_of_a_real_packet_is_an_error() {
    for (bytes, v) in real_frames() {
        for cut in 0..bytes.len() {
            let short = bytes[..cut].to_vec();
            // as received (the header announces more than there is)
            assert!(decode_frame(&short, v).is_err(), "{v} cut at {cut}");
            assert!(decode(&short, v).is_err(), "{v} cut at {cut}");
            // with a consistent header: the body itself is short
            let fixed = fix_header(short);
            match decode_frame(&fixed, v) {
                Err(e) => assert!(!e.to_string().is_empty()),
                Ok(f) => panic!("{v}: a frame cut at {cut} decoded: {f:?}"),
            }
        }
    }
}

#[test]
fn errors_say_what_and_where() {
    let bytes = fixture("natnet-3.0-motive-2.1/mocapframe_packet_v3.bin");
    let e = decode_frame(&fix_header(bytes[..0x50].to_vec()), NatNetVersion::V3_0)
        .expect_err("cut inside the rigid bodies");
    let text = e.to_string();
    assert!(
        text.contains("rigid body") && text.contains("offset"),
        "{text}"
    );
    // the rigid-body count at 0x4c promises 1 body (>= 32 bytes), 4 are left
    assert!(
        matches!(
            e,
            DecodeError::BadCount {
                offset: 0x4c,
                count: 1,
                ..
            }
        ),
        "{e:?}"
    );
    assert!(text.contains("offset 76"), "{text}");
    let e = decode_frame(&fix_header(bytes[..0x70].to_vec()), NatNetVersion::V3_0)
        .expect_err("cut inside the rigid body");
    assert!(matches!(e, DecodeError::Truncated { .. }), "{e:?}");
    let mut long = bytes.clone();
    long.extend_from_slice(&[0, 0]);
    let e = decode_frame(&fix_header(long), NatNetVersion::V3_0).expect_err("2 bytes too many");
    assert!(
        matches!(
            e,
            DecodeError::TrailingBytes {
                extra: 2,
                offset: 336,
                ..
            }
        ),
        "{e}"
    );
    let e = decode_frame(&bytes[..3], NatNetVersion::V3_0).expect_err("no header");
    assert!(e.to_string().contains("offset 2"), "{e}");
    let e = decode_frame(
        &fixture("natnet-3.0-motive-2.1/echorequest_packet_v3.bin"),
        NatNetVersion::V3_0,
    )
    .expect_err("not a frame");
    assert!(
        matches!(e, DecodeError::UnexpectedMessage { got: 12, .. }),
        "{e}"
    );
}

#[test]
fn a_4_1_section_size_that_lies_is_an_error() {
    let mut f = FrameOfData::empty(3);
    f.other_markers = vec![[1.0, 2.0, 3.0]];
    let mut bytes = encode_frame(&f, NatNetVersion::V4_1).expect("encodes");
    // header 4, frame 4, marker set count 4 + size 4, other marker count 4, then its size
    let at = 4 + 4 + 8 + 4;
    assert_eq!(
        i32::from_le_bytes(bytes[at..at + 4].try_into().expect("4")),
        12
    );
    bytes[at..at + 4].copy_from_slice(&8i32.to_le_bytes());
    let e = decode_frame(&bytes, NatNetVersion::V4_1).expect_err("size 8 for 12 bytes");
    assert!(
        matches!(
            e,
            DecodeError::Truncated { .. } | DecodeError::SectionSize { .. }
        ),
        "{e}"
    );
}

/// A MODELDEF with one rigid body (two named markers) and, in 4.1, an asset to skip.
fn model_def(v: NatNetVersion) -> Vec<u8> {
    let mut body = Vec::new();
    body.extend_from_slice(b"Carrier\0");
    body.extend_from_slice(&1i32.to_le_bytes());
    body.extend_from_slice(&(-1i32).to_le_bytes());
    for x in [0.0f32, 0.1, 0.2] {
        body.extend_from_slice(&x.to_le_bytes());
    }
    body.extend_from_slice(&2i32.to_le_bytes());
    for x in [0.5f32, 0.0, 0.0, -0.5, 0.0, 0.0] {
        body.extend_from_slice(&x.to_le_bytes());
    }
    body.extend_from_slice(&0i32.to_le_bytes());
    body.extend_from_slice(&7i32.to_le_bytes());
    if v.at_least(4, 0) {
        body.extend_from_slice(b"M1\0M2\0");
    }
    let mut p = Vec::new();
    let n: i32 = if v.has_section_sizes() { 2 } else { 1 };
    p.extend_from_slice(&n.to_le_bytes());
    p.extend_from_slice(&1i32.to_le_bytes());
    if v.has_section_sizes() {
        p.extend_from_slice(&(body.len() as i32).to_le_bytes());
    }
    p.extend_from_slice(&body);
    if v.has_section_sizes() {
        p.extend_from_slice(&6i32.to_le_bytes());
        p.extend_from_slice(&5i32.to_le_bytes());
        p.extend_from_slice(&[1, 2, 3, 4, 5]);
    }
    let mut d = 5u16.to_le_bytes().to_vec();
    d.extend_from_slice(&(p.len() as u16).to_le_bytes());
    d.extend_from_slice(&p);
    d
}

#[test]
fn model_defs_of_3_0_4_0_and_4_1() {
    use perch_natnet::DataDescription;
    for v in [
        NatNetVersion::V3_0,
        NatNetVersion::V4_0,
        NatNetVersion::V4_1,
    ] {
        let bytes = model_def(v);
        let Message::ModelDef(d) = decode(&bytes, v).unwrap_or_else(|e| panic!("{v}: {e}")) else {
            panic!("{v}: not a MODELDEF")
        };
        let DataDescription::RigidBody(b) = &d[0] else {
            panic!("{v}: {d:?}")
        };
        assert_eq!((b.name.as_str(), b.id, b.parent_id), ("Carrier", 1, -1));
        assert_eq!(b.markers.len(), 2);
        assert_eq!(b.markers[1].active_label, 7);
        let names: Vec<_> = b.markers.iter().map(|m| m.name.clone()).collect();
        if v.at_least(4, 0) {
            assert_eq!(names, vec![Some("M1".to_string()), Some("M2".to_string())]);
        } else {
            assert_eq!(names, vec![None, None]);
        }
        if v.has_section_sizes() {
            assert_eq!(d[1], DataDescription::Skipped { kind: 6, bytes: 5 });
        }
        // every truncation (header fixed) is an error
        for cut in 4..bytes.len() {
            assert!(
                decode(&fix_header(bytes[..cut].to_vec()), v).is_err(),
                "{v} cut {cut}"
            );
        }
    }
}

// ------------------------------------------------------------------ strategies

fn f32s() -> impl Strategy<Value = f32> {
    -1.0e4f32..1.0e4f32
}
fn v3s() -> impl Strategy<Value = [f32; 3]> {
    [f32s(), f32s(), f32s()]
}
fn name() -> impl Strategy<Value = String> {
    "[A-Za-z0-9 _]{0,16}"
}

fn rigid_body(v: NatNetVersion) -> impl Strategy<Value = RigidBody> {
    let markers = if v.major < 3 {
        vec((v3s(), any::<i32>(), f32s()), 0..4).boxed()
    } else {
        Just(vec![]).boxed()
    };
    let params = if v.at_least(2, 6) {
        any::<i16>().prop_map(Some).boxed()
    } else {
        Just(None).boxed()
    };
    (
        any::<i32>(),
        v3s(),
        [f32s(), f32s(), f32s(), f32s()],
        markers,
        f32s(),
        params,
    )
        .prop_map(
            |(id, position, orientation, m, mean_error, params)| RigidBody {
                id,
                position,
                orientation,
                markers: m
                    .into_iter()
                    .map(|(position, id, size)| RigidBodyMarker { position, id, size })
                    .collect(),
                mean_error,
                params,
            },
        )
}

fn analog() -> impl Strategy<Value = AnalogData> {
    (any::<i32>(), vec(vec(f32s(), 0..4), 0..3))
        .prop_map(|(id, channels)| AnalogData { id, channels })
}

fn labeled(v: NatNetVersion) -> impl Strategy<Value = LabeledMarker> {
    let has_params = v.at_least(2, 6);
    let has_residual = v.at_least(3, 0);
    (any::<i32>(), v3s(), f32s(), any::<i16>(), f32s()).prop_map(
        move |(id, position, size, p, r)| LabeledMarker {
            id,
            position,
            size,
            params: has_params.then_some(p),
            residual: has_residual.then_some(r),
        },
    )
}

fn frame(v: NatNetVersion) -> impl Strategy<Value = FrameOfData> {
    let body = (
        any::<i32>(),
        vec((name(), vec(v3s(), 0..4)), 0..3),
        vec(v3s(), 0..4),
        vec(rigid_body(v), 0..4),
        vec((any::<i32>(), vec(rigid_body(v), 0..3)), 0..2),
        vec(labeled(v), 0..4),
    );
    let rest = (
        vec(analog(), 0..2),
        vec(analog(), 0..2),
        (any::<i32>(), vec(any::<u8>(), 0..24)),
        (any::<u32>(), any::<u32>(), f32s(), -1.0e9f64..1.0e9f64),
        (any::<u64>(), any::<u64>(), any::<u64>()),
        (any::<u32>(), any::<u32>(), any::<i16>()),
    );
    (body, rest).prop_map(move |(b, r)| {
        let (n, sets, other, bodies, skeletons, labeled) = b;
        let (plates, devices, (acount, abytes), (tc, tcs, lat, ts), (t0, t1, t2), (ps, pf, params)) = r;
        let mut f = FrameOfData::empty(n);
        f.marker_sets = sets
            .into_iter()
            .map(|(name, markers)| MarkerSet { name, markers })
            .collect();
        f.other_markers = other;
        f.rigid_bodies = bodies;
        f.skeletons = skeletons
            .into_iter()
            .map(|(id, bones)| Skeleton { id, bones })
            .collect();
        f.labeled_markers = labeled;
        if v.at_least(4, 1) {
            f.assets = Some(RawSection {
                count: acount,
                bytes: abytes,
            });
            f.precision_timestamp = Some(PrecisionTimestamp {
                secs: ps,
                fraction: pf,
            });
        }
        if v.at_least(2, 9) {
            f.force_plates = plates;
        }
        if v.at_least(3, 0) {
            f.devices = devices;
            f.ticks = Some(CameraTicks {
                mid_exposure: t0,
                data_received: t1,
                transmit: t2,
            });
        } else {
            f.software_latency = Some(lat);
        }
        f.timecode = tc;
        f.timecode_subframe = tcs;
        if v.at_least(2, 7) {
            f.timestamp = Some(ts);
        } else if v.at_least(2, 6) {
            f.timestamp = Some(ts as f32 as f64);
        }
        if v.at_least(2, 6) {
            f.params = Some(params);
        }
        f
    })
}

fn version() -> impl Strategy<Value = NatNetVersion> {
    proptest::sample::select(NatNetVersion::SUPPORTED.to_vec())
}

// ------------------------------------------------------------------ properties

proptest! {
    #![proptest_config(ProptestConfig { cases: 400, ..ProptestConfig::default() })]

    /// decode(encode(f)) == f for every version, and the bytes are stable.
    #[test]
    fn frames_round_trip(f in version().prop_flat_map(|v| (Just(v), frame(v)))) {
        let (v, f) = f;
        let bytes = encode_frame(&f, v).expect("encodes");
        let back = decode_frame(&bytes, v).expect("decodes");
        prop_assert_eq!(&back, &f);
        prop_assert_eq!(encode_frame(&back, v).expect("encodes"), bytes);
    }

    /// NatNet 3.0, 3.1 and 4.0 share one frame layout.
    #[test]
    fn the_3_x_and_4_0_frame_layouts_agree(
        f in frame(NatNetVersion::V3_0),
        v in proptest::sample::select(vec![NatNetVersion::V3_1, NatNetVersion::V4_0]),
    ) {
        let bytes = encode_frame(&f, NatNetVersion::V3_0).expect("encodes");
        prop_assert_eq!(encode_frame(&f, v).expect("encodes"), bytes.clone());
        prop_assert_eq!(decode_frame(&bytes, v).expect("decodes"), f);
    }

    /// Random bytes never panic, whatever the version.
    #[test]
    fn random_bytes_never_panic(bytes in vec(any::<u8>(), 0..700), v in version()) {
        let _ = decode(&bytes, v);
        let _ = decode_frame(&bytes, v);
    }

    /// Random payloads behind a valid header of every message id never panic.
    #[test]
    fn random_payloads_with_valid_headers_never_panic(
        id in prop_oneof![0u16..16, Just(100u16)],
        payload in vec(any::<u8>(), 0..700),
        v in version(),
    ) {
        let mut bytes = id.to_le_bytes().to_vec();
        bytes.extend_from_slice(&(payload.len() as u16).to_le_bytes());
        bytes.extend_from_slice(&payload);
        let _ = decode(&bytes, v);
        let _ = decode_frame(&bytes, v);
    }

    /// Mutated real packets (bytes overwritten, cut, header fixed or not) never panic.
    #[test]
    fn mutated_fixtures_never_panic(
        which in 0usize..15,
        edits in vec((any::<prop::sample::Index>(), any::<u8>()), 1..8),
        cut in any::<prop::sample::Index>(),
        fix in any::<bool>(),
        v in version(),
    ) {
        let packets = all_fixture_packets();
        let mut bytes = packets[which % packets.len()].clone();
        for (i, b) in edits {
            let at = i.index(bytes.len());
            bytes[at] = b;
        }
        let keep = cut.index(bytes.len() + 1);
        bytes.truncate(keep);
        if fix {
            bytes = fix_header(bytes);
        }
        let _ = decode(&bytes, v);
        let _ = decode_frame(&bytes, v);
    }

    /// Big counts in a frame never allocate or panic: counts are checked against the bytes left.
    #[test]
    fn hostile_counts_are_errors(count in any::<i32>(), at in 0usize..4, v in version()) {
        let f = FrameOfData::empty(1);
        let mut bytes = encode_frame(&f, v).expect("encodes");
        // marker sets, other markers, rigid bodies, skeletons: counts every 4 (8 in 4.1) bytes
        let stride = if v.has_section_sizes() { 8 } else { 4 };
        let pos = 8 + at * stride;
        if pos + 4 <= bytes.len() && count > 0 {
            bytes[pos..pos + 4].copy_from_slice(&count.to_le_bytes());
            prop_assert!(decode_frame(&bytes, v).is_err());
        }
    }
}
