//! Replay: pcap as well as pcapng, the recorded pace, looping; and the multicast join.

#![allow(clippy::float_cmp, clippy::needless_range_loop)] // exact comparisons are intended

use pcap_file::pcap::{PcapHeader, PcapPacket, PcapWriter};
use pcap_file::pcapng::{Block, PcapNgReader};
use pcap_file::DataLink;
use perch_common::now_ns;
use perch_mocap::{Event, FrameMapper, LiveSource, Outcome, Pace, Processor, ReplaySource};
use perch_natnet::{decode_frame, encode_frame, FrameOfData, NatNetVersion, UpAxis};
use std::net::{Ipv4Addr, SocketAddr, UdpSocket};
use std::path::PathBuf;
use std::time::{Duration, Instant};

fn capture() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures/natnet/natnet-3.0-motive-2.1/raw/traffic.pcapng")
}

fn temp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("perch-mocap-replay-{}", std::process::id()));
    std::fs::create_dir_all(&d).expect("temp dir");
    d.join(name)
}

/// The capture rewritten as a classic pcap (Ethernet, microsecond stamps), as tcpdump writes.
fn as_pcap() -> PathBuf {
    let bytes = std::fs::read(capture()).expect("capture");
    let mut reader = PcapNgReader::new(&bytes[..]).expect("pcapng");
    let path = temp("traffic.pcap");
    let file = std::fs::File::create(&path).expect("create");
    let header = PcapHeader {
        datalink: DataLink::ETHERNET,
        ..Default::default()
    };
    let mut writer = PcapWriter::with_header(file, header).expect("writer");
    let mut n = 0;
    while let Some(b) = reader.next_block() {
        if let Block::EnhancedPacket(p) = b.expect("block") {
            // pcap-file returns the raw microsecond count as nanoseconds: scale it
            let ts = Duration::from_micros(p.timestamp.as_nanos() as u64);
            writer
                .write_packet(&PcapPacket::new(ts, p.original_len, &p.data))
                .expect("write");
            n += 1;
        }
    }
    assert_eq!(n, 550);
    path
}

fn drain(r: &mut ReplaySource, p: &mut Processor, max: usize) -> Vec<(u64, u64)> {
    let mut out = Vec::new();
    while out.len() < max {
        match r.poll() {
            Event::Datagram { bytes, receive_ns } => {
                if let Outcome::Frame(f) = p.process(bytes, receive_ns) {
                    out.push((f.frame_number, receive_ns));
                }
            }
            Event::Idle => {}
            Event::End => break,
            Event::Frame(_) => panic!("a capture yields datagrams"),
        }
    }
    out
}

fn processor() -> Processor {
    Processor::new(
        NatNetVersion::V3_0,
        FrameMapper::new(1, 2, UpAxis::Y, 3312787),
    )
}

#[test]
fn a_classic_pcap_replays_like_the_pcapng() {
    let pcap = as_pcap();
    let a = ReplaySource::open(&pcap, Pace::Fast, false, NatNetVersion::V3_0).expect("pcap");
    let b = ReplaySource::open(capture(), Pace::Fast, false, NatNetVersion::V3_0).expect("pcapng");
    assert_eq!(a.len(), 518);
    assert_eq!(a.len(), b.len());
    assert_eq!(a.span_ns() / 1000, b.span_ns() / 1000);
    assert!(a.server_info().is_some());
    let (mut a, mut b) = (a, b);
    let (mut pa, mut pb) = (processor(), processor());
    let fa = drain(&mut a, &mut pa, 1000);
    let fb = drain(&mut b, &mut pb, 1000);
    let na: Vec<u64> = fa.iter().map(|x| x.0).collect();
    let nb: Vec<u64> = fb.iter().map(|x| x.0).collect();
    assert_eq!(na, nb);
    assert_eq!(na.first(), Some(&162734));
    assert_eq!(na.last(), Some(&163251));
    assert_eq!(pa.counters().gaps, 0);
    assert_eq!(pa.counters().malformed, 0);
    let _ = std::fs::remove_file(&pcap);
}

#[test]
fn recorded_pace_follows_the_capture_timestamps() {
    let mut r =
        ReplaySource::open(capture(), Pace::Recorded, false, NatNetVersion::V3_0).expect("opens");
    let mut p = processor();
    let frames = drain(&mut r, &mut p, 120);
    assert_eq!(frames.len(), 120);
    // the capture is 120 Hz: 119 intervals are about 0.99 s
    let span = (frames[119].1 - frames[0].1) as f64 * 1e-9;
    println!("recorded pace: 119 intervals replayed in {span:.3} s (capture: 120 Hz)");
    assert!(span > 0.9 && span < 1.5, "{span}");
    // fast pace takes far less
    let mut r =
        ReplaySource::open(capture(), Pace::Fast, false, NatNetVersion::V3_0).expect("opens");
    let t0 = Instant::now();
    let frames = drain(&mut r, &mut p, 518);
    assert_eq!(frames.len(), 518);
    assert!(t0.elapsed() < Duration::from_secs(2));
}

#[test]
fn a_looping_replay_restarts_the_stream() {
    let mut r =
        ReplaySource::open(capture(), Pace::Fast, true, NatNetVersion::V3_0).expect("opens");
    let mut p = processor();
    let frames = drain(&mut r, &mut p, 518 * 2 + 5);
    assert_eq!(frames.len(), 518 * 2 + 5, "a loop never ends");
    assert_eq!(frames[518].0, 162734);
    assert_eq!(r.loops(), 2);
    let c = p.counters();
    assert_eq!(c.restarts, 2);
    assert_eq!(c.duplicates, 0);
    assert_eq!(c.gaps, 0);
}

#[test]
fn a_capture_without_frames_is_a_clear_error() {
    let path = temp("empty.pcap");
    let file = std::fs::File::create(&path).expect("create");
    let mut w = PcapWriter::new(file).expect("writer");
    w.write_packet(&PcapPacket::new(Duration::from_secs(1), 4, &[1, 2, 3, 4]))
        .expect("write");
    drop(w);
    let e =
        ReplaySource::open(&path, Pace::Fast, false, NatNetVersion::V3_0).expect_err("no frames");
    assert!(e.to_string().contains("no NatNet FRAMEOFDATA"), "{e}");
    let e = ReplaySource::open(temp("absent.pcap"), Pace::Fast, false, NatNetVersion::V3_0)
        .expect_err("no file");
    assert!(e.to_string().contains("absent.pcap"), "{e}");
    let _ = std::fs::remove_file(&path);
}

#[test]
fn multicast_join_receives_group_traffic() {
    let group = Ipv4Addr::new(239, 255, 42, 99);
    let iface = Ipv4Addr::LOCALHOST;
    let port = {
        let s = UdpSocket::bind("127.0.0.1:0").expect("bind");
        s.local_addr().expect("addr").port()
    };
    let listen: SocketAddr = format!("0.0.0.0:{port}").parse().expect("addr");
    let mut src = LiveSource::bind(listen, Some((group, iface))).expect("joins the group");
    let tx =
        socket2::Socket::new(socket2::Domain::IPV4, socket2::Type::DGRAM, None).expect("socket");
    tx.set_multicast_if_v4(&iface).expect("multicast if");
    tx.set_multicast_loop_v4(true).expect("loop");
    let tx: UdpSocket = tx.into();
    let mut f = FrameOfData::empty(99);
    f.ticks = None;
    let bytes = encode_frame(&f, NatNetVersion::V3_0).expect("encodes");
    let deadline = Instant::now() + Duration::from_secs(5);
    let mut got = None;
    while got.is_none() && Instant::now() < deadline {
        tx.send_to(&bytes, (group, port))
            .expect("send to the group");
        if let Event::Datagram { bytes, receive_ns } = src.poll() {
            assert!(receive_ns <= now_ns());
            got = Some(decode_frame(bytes, NatNetVersion::V3_0).expect("decodes"));
        }
    }
    assert_eq!(got.expect("a multicast frame").frame_number, 99);
}
