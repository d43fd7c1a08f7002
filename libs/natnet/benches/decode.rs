//! Decode time per frame: `cargo bench -p perch-natnet --bench decode`.
//! The real Motive 2.1 frame (NatNet 3.0 fixture), a 4.1 frame of the encoder (the arena's
//! content: two rigid bodies, camera ticks, precision timestamp), the real Motive 1.5 frame
//! (NatNet 2.5 fixture). The whole per-datagram path of the mocap process (decode, sequence
//! checks, NED mapping) is perch-mocap's `process` bench.

use criterion::{criterion_group, criterion_main, Criterion};
use perch_natnet::{
    decode_frame, encode_frame, CameraTicks, FrameOfData, NatNetVersion, PrecisionTimestamp,
    RigidBody,
};
use std::hint::black_box;
use std::path::PathBuf;

fn fixture(rel: &str) -> Vec<u8> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures/natnet")
        .join(rel);
    std::fs::read(&p).unwrap_or_else(|e| panic!("cannot read {}: {e}", p.display()))
}

fn encoder_4_1() -> Vec<u8> {
    let mut f = FrameOfData::empty(12345);
    for (id, y) in [(1, 0.25f32), (2, 1.5)] {
        f.rigid_bodies.push(RigidBody {
            id,
            position: [0.1, y, 2.0],
            orientation: [0.0, 0.0, 0.0, 1.0],
            markers: Vec::new(),
            mean_error: 0.0002,
            params: Some(1),
        });
    }
    f.timestamp = Some(123.45);
    f.ticks = Some(CameraTicks {
        mid_exposure: 1_234_500_000,
        data_received: 1_234_515_000,
        transmit: 1_234_530_000,
    });
    f.precision_timestamp = Some(PrecisionTimestamp {
        secs: 1,
        fraction: 2,
    });
    f.params = Some(0);
    encode_frame(&f, NatNetVersion::V4_1).expect("encodes")
}

fn decode(c: &mut Criterion) {
    let v3 = fixture("natnet-3.0-motive-2.1/mocapframe_packet_v3.bin");
    let v41 = encoder_4_1();
    let v25 = fixture("natnet-2.x-motive-1.x/frame-motive-1.5.0-001.bin");
    let mut g = c.benchmark_group("decode_frame");
    for (name, bytes, v) in [
        ("3.0 Motive 2.1 fixture", &v3, NatNetVersion::V3_0),
        ("4.1 encoder, 2 bodies", &v41, NatNetVersion::V4_1),
        ("2.5 Motive 1.5 fixture", &v25, NatNetVersion::V2_5),
    ] {
        decode_frame(bytes, v).expect("decodes");
        let label = format!("{name} ({} B)", bytes.len());
        g.bench_function(label, |b| {
            b.iter(|| decode_frame(black_box(bytes), v).expect("decodes"))
        });
    }
    g.finish();
}

criterion_group!(benches, decode);
criterion_main!(benches);
