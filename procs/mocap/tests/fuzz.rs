//! A time-bounded fuzz campaign over the datagram decoder, run in CI: mutations of the real
//! Motive packets (`fixtures/natnet/`) and of 3.1/4.0/4.1 encoder frames, fed to
//! [`decode`], [`decode_frame`] and a [`Processor`] (what the live source calls). No input
//! may panic; every rejection is counted by kind; the counts add up.
//!
//! Why not cargo-fuzz: it needs nightly and libFuzzer in CI; this harness runs on stable in
//! `cargo test`, seeded and reproducible (`PERCH_FUZZ_SEED`), with a wall-clock budget:
//! `PERCH_FUZZ_SECS`, else 3 s by default and 60 s with `PERCH_LONG=1`. A panic prints the
//! input (hex), its mutation, the version and the seed.
//!
//! Mutations: truncate (header kept, or fixed to the new length), flip 1-8 bits, overwrite
//! 1-8 bytes, splice two packets, insert or delete a run of bytes, oversize (append junk up to
//! past the 65535 bytes a header can announce), wrong message id, wrong version (decode under
//! another version than the packet's); each of the byte mutations half the time with the
//! header's payload size fixed, so the mutation reaches past the length check.

#[path = "../../../libs/natnet/tests/common/mod.rs"]
mod common;

use common::{all_fixture_packets, fix_header, real_frames};
use perch_mocap::{FrameMapper, Outcome, Processor};
use perch_natnet::{
    decode, decode_frame, encode_frame, CameraTicks, DecodeError, FrameOfData, LabeledMarker,
    MarkerSet, NatNetVersion, PrecisionTimestamp, RawSection, RigidBody, RigidBodyMarker, Skeleton,
    UpAxis,
};
use std::collections::BTreeMap;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::time::{Duration, Instant};

use perch_common::SplitMix64 as Rng;

fn encoder_frame(v: NatNetVersion) -> Vec<u8> {
    let mut f = FrameOfData::empty(77);
    f.marker_sets = vec![MarkerSet {
        name: "carrier".into(),
        markers: vec![[1.0, 2.0, 3.0]; 3],
    }];
    f.other_markers = vec![[0.5, 0.5, 0.5]];
    let body = |id| RigidBody {
        id,
        position: [0.1, 1.5, -0.2],
        orientation: [0.0, 0.0, 0.0, 1.0],
        markers: if v.at_least(3, 0) {
            Vec::new()
        } else {
            vec![RigidBodyMarker {
                position: [1.0, 1.0, 1.0],
                id: 3,
                size: 0.01,
            }]
        },
        mean_error: 0.0002,
        params: Some(1),
    };
    f.rigid_bodies = vec![body(1), body(2)];
    f.skeletons = vec![Skeleton {
        id: 5,
        bones: vec![body(501)],
    }];
    f.labeled_markers = vec![LabeledMarker {
        id: 65538,
        position: [0.3, 0.2, 0.1],
        size: 0.014,
        params: Some(0),
        residual: Some(0.0001),
    }];
    if v.at_least(4, 1) {
        f.assets = Some(RawSection {
            count: 1,
            bytes: vec![0; 12],
        });
        f.precision_timestamp = Some(PrecisionTimestamp {
            secs: 1,
            fraction: 2,
        });
    }
    f.timestamp = Some(1.25);
    f.ticks = Some(CameraTicks {
        mid_exposure: 100,
        data_received: 200,
        transmit: 300,
    });
    f.params = Some(0);
    encode_frame(&f, v).expect("encodes")
}

/// The seed packets and the version each is in (non-frames: 3.0).
fn corpus() -> Vec<(Vec<u8>, NatNetVersion)> {
    let mut c = real_frames();
    let frames = c.len();
    for p in all_fixture_packets().into_iter().skip(frames) {
        c.push((p, NatNetVersion::V3_0));
    }
    for v in [
        NatNetVersion::V3_1,
        NatNetVersion::V4_0,
        NatNetVersion::V4_1,
    ] {
        c.push((encoder_frame(v), v));
    }
    c
}

const MUTATIONS: [&str; 9] = [
    "truncate",
    "flip",
    "overwrite",
    "splice",
    "insert",
    "delete",
    "oversize",
    "wrong-id",
    "wrong-version",
];

/// One mutated datagram: (bytes, the version to decode it with).
fn mutate(
    rng: &mut Rng,
    which: usize,
    corpus: &[(Vec<u8>, NatNetVersion)],
) -> (Vec<u8>, NatNetVersion) {
    let (seed, v) = &corpus[rng.below(corpus.len())];
    let mut b = seed.clone();
    let mut version = *v;
    let fix = rng.coin();
    match MUTATIONS[which] {
        "truncate" => b.truncate(rng.below(b.len())),
        "flip" => {
            for _ in 0..1 + rng.below(8) {
                let i = rng.below(b.len());
                b[i] ^= 1 << rng.below(8);
            }
        }
        "overwrite" => {
            for _ in 0..1 + rng.below(8) {
                let i = rng.below(b.len());
                b[i] = rng.next() as u8;
            }
        }
        "splice" => {
            let (other, _) = &corpus[rng.below(corpus.len())];
            b.truncate(rng.below(b.len() + 1));
            b.extend_from_slice(&other[rng.below(other.len())..]);
        }
        "insert" => {
            let at = rng.below(b.len() + 1);
            let junk: Vec<u8> = (0..1 + rng.below(64)).map(|_| rng.next() as u8).collect();
            b.splice(at..at, junk);
        }
        "delete" => {
            let at = rng.below(b.len());
            let n = (1 + rng.below(64)).min(b.len() - at);
            b.drain(at..at + n);
        }
        "oversize" => {
            let n = if rng.below(8) == 0 {
                70_000
            } else {
                1 + rng.below(2000)
            };
            b.extend((0..n).map(|_| rng.next() as u8));
        }
        "wrong-id" => {
            let id = match rng.below(3) {
                0 => rng.below(16) as u16,
                1 => 100,
                _ => rng.next() as u16,
            };
            b[0..2].copy_from_slice(&id.to_le_bytes());
            return (b, version);
        }
        _ => {
            // wrong-version
            let others: Vec<NatNetVersion> = NatNetVersion::SUPPORTED
                .into_iter()
                .filter(|o| o != v)
                .collect();
            version = others[rng.below(others.len())];
            return (b, version);
        }
    }
    if fix && b.len() <= 65_539 {
        b = fix_header(b);
    }
    (b, version)
}

fn budget() -> Duration {
    let secs = std::env::var("PERCH_FUZZ_SECS")
        .ok()
        .and_then(|s| s.parse::<f64>().ok())
        .unwrap_or(if std::env::var_os("PERCH_LONG").is_some() {
            60.0
        } else {
            3.0
        });
    Duration::from_secs_f64(secs)
}

#[test]
fn fuzzed_datagrams_never_panic_and_every_rejection_is_counted_by_kind() {
    let seed = std::env::var("PERCH_FUZZ_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0x5eed_f00d_u64);
    let budget = budget();
    let corpus = corpus();
    let mut rng = Rng(seed);
    let mut processors: BTreeMap<NatNetVersion, Processor> = NatNetVersion::SUPPORTED
        .into_iter()
        .map(|v| {
            (
                v,
                Processor::new(v, FrameMapper::new(1, 2, UpAxis::Y, 10_000_000)),
            )
        })
        .collect();
    // mutation -> outcome (frame, other, duplicate, or the rejection's kind) -> count
    let mut table: BTreeMap<&str, BTreeMap<&str, u64>> = BTreeMap::new();
    let mut by_kind = [0u64; DecodeError::KINDS.len()];
    let mut inputs = 0u64;
    let mut cut_frames_accepted = 0u64;
    let start = Instant::now();
    let mut receive_ns = 1_000_000_000u64;
    while start.elapsed() < budget {
        for _ in 0..256 {
            let which = rng.below(MUTATIONS.len());
            let (bytes, v) = mutate(&mut rng, which, &corpus);
            let p = processors.get_mut(&v).expect("every version");
            receive_ns += 10_000_000;
            let r = catch_unwind(AssertUnwindSafe(|| {
                let whole = decode(&bytes, v);
                let frame = decode_frame(&bytes, v);
                (whole.is_ok(), frame.is_ok(), p.process(&bytes, receive_ns))
            }));
            let Ok((_, frame_ok, outcome)) = r else {
                panic!(
                    "the decoder panicked on a `{}` mutation, NatNet {v}, seed {seed}: {:02x?}",
                    MUTATIONS[which], bytes
                );
            };
            inputs += 1;
            let label = match &outcome {
                Outcome::Frame(_) => "frame",
                Outcome::Duplicate { .. } => "not-newer",
                Outcome::Other { .. } => "other",
                Outcome::Unversioned => "unversioned",
                Outcome::Malformed(e) => {
                    by_kind[e.kind_index()] += 1;
                    e.kind()
                }
            };
            *table
                .entry(MUTATIONS[which])
                .or_default()
                .entry(label)
                .or_default() += 1;
            // a frame cut short with its header unchanged must never decode
            if MUTATIONS[which] == "truncate"
                && bytes.len() >= 4
                && bytes[0] == 7
                && u16::from_le_bytes([bytes[2], bytes[3]]) as usize != bytes.len() - 4
                && frame_ok
            {
                cut_frames_accepted += 1;
            }
        }
    }
    let elapsed = start.elapsed().as_secs_f64();
    println!(
        "fuzz: {inputs} datagrams in {elapsed:.1} s ({:.0}/s), seed {seed:#x}, {} seed packets",
        inputs as f64 / elapsed,
        corpus.len()
    );
    for (m, outcomes) in &table {
        let row: Vec<String> = outcomes.iter().map(|(k, n)| format!("{k}={n}")).collect();
        println!("  {m:<14} {}", row.join(" "));
    }
    let kinds: Vec<String> = DecodeError::KINDS
        .iter()
        .zip(by_kind)
        .map(|(k, n)| format!("{k}={n}"))
        .collect();
    println!("  rejections by kind: {}", kinds.join(" "));
    assert_eq!(cut_frames_accepted, 0, "truncated frames decoded");
    // the processors' own counts agree with what the harness saw
    let mut total = perch_mocap::Counters::default();
    for p in processors.values() {
        let c = p.counters();
        assert_eq!(c.malformed, c.rejected.total(), "{c:?}");
        total.datagrams += c.datagrams;
        total.malformed += c.malformed;
        for (k, n) in c.rejected.iter() {
            let i = DecodeError::KINDS.iter().position(|x| *x == k).unwrap_or(0);
            by_kind[i] = by_kind[i].saturating_sub(n);
        }
    }
    assert_eq!(total.datagrams, inputs);
    assert!(
        by_kind.iter().all(|n| *n == 0),
        "the processors' rejections by kind equal the outcomes seen"
    );
    // every mutation ran, and the campaign is not trivially all-accepted or all-rejected
    assert_eq!(table.len(), MUTATIONS.len(), "{table:?}");
    assert!(inputs > 5_000, "{inputs} datagrams in {elapsed:.1} s");
    let rejected: u64 = table
        .values()
        .flat_map(|o| o.iter())
        .filter(|(k, _)| DecodeError::KINDS.contains(k))
        .map(|(_, n)| *n)
        .sum();
    assert!(
        rejected > inputs / 4 && rejected < inputs,
        "{rejected} of {inputs}"
    );
}
