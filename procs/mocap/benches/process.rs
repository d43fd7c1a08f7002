//! The whole per-datagram path of the mocap process (decode, sequence checks, NED mapping:
//! `Processor::process`) on the real Motive 2.1 frame (NatNet 3.0 fixture):
//! `cargo bench -p perch-mocap --bench process`. The decoder alone is perch-natnet's
//! `decode` bench.

use criterion::{criterion_group, criterion_main, Criterion};
use perch_mocap::{FrameMapper, Processor};
use perch_natnet::{NatNetVersion, UpAxis};
use std::hint::black_box;
use std::path::PathBuf;

fn fixture(rel: &str) -> Vec<u8> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures/natnet")
        .join(rel);
    std::fs::read(&p).unwrap_or_else(|e| panic!("cannot read {}: {e}", p.display()))
}

fn process(c: &mut Criterion) {
    let v3 = fixture("natnet-3.0-motive-2.1/mocapframe_packet_v3.bin");
    // decode + sequence + NED mapping, as the process does per datagram
    let mut p = Processor::new(
        NatNetVersion::V3_0,
        FrameMapper::new(1, 2, UpAxis::Y, 10_000_000),
    );
    let mut t = 0u64;
    c.bench_function("Processor::process 3.0 fixture", |b| {
        b.iter(|| {
            t += 10_000_000;
            black_box(p.process(black_box(&v3), t))
        })
    });
}

criterion_group!(benches, process);
criterion_main!(benches);
