//! The command channel against a fake Motive over real UDP sockets on 127.0.0.1: CONNECT
//! answered with the real SERVERINFO of Motive 2.1 (fixture bytes), REQUEST_MODELDEF with its
//! real MODELDEF ("RaceQuad", id 2), ECHOREQUEST with the fake's clock, frames streamed to
//! the socket that sent CONNECT while KEEPALIVEs arrive.

#![allow(clippy::float_cmp)] // exact: the Y-up to NED map only permutes and negates

use perch_common::now_ns;
use perch_ipc::{MocapFrame, BODY_FOLLOWER, BODY_TARGET};
use perch_mocap::{
    apply_session, Applied, Event, FrameMapper, LiveSource, Outcome, Processor, TimeChoice,
    UNRESOLVED_ID,
};
use perch_natnet::{
    decode, encode_echo_response, encode_frame, message_id, BodyRef, CameraTicks, FrameOfData,
    Message, NatNetVersion, RigidBody, SessionConfig, UpAxis,
};
use std::net::{SocketAddr, UdpSocket};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

fn fixture(name: &str) -> Vec<u8> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures/natnet/natnet-3.0-motive-2.1")
        .join(name);
    std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// The fixture SERVERINFO's clock (Motive 2.1's high-resolution clock).
const CLOCK_HZ: u64 = 3_312_787;
/// The fake's clock: `motive_ns = local_ns - TRUE_OFFSET_NS`, so `local = motive + offset`.
const TRUE_OFFSET_NS: i64 = -1_000_000_000_000;
/// The cameras expose this long before the frame is sent (the true age at transmit).
const TRUE_AGE_NS: u64 = 4_000_000;
/// What the fake reports as its latency (transmit - mid-exposure): less than the truth, so
/// the echo method and the latency method give different capture times.
const REPORTED_LATENCY_NS: u64 = 1_000_000;
/// The fake stops streaming to a client that has not sent KEEPALIVE for this long.
const FAKE_KEEPALIVE_TIMEOUT: Duration = Duration::from_millis(600);

fn motive_ticks(local_ns: u64) -> u64 {
    let m = local_ns as i128 - TRUE_OFFSET_NS as i128;
    (m * CLOCK_HZ as i128 / 1_000_000_000) as u64
}

#[derive(Default)]
struct FakeStats {
    connects: AtomicU64,
    model_requests: AtomicU64,
    echoes: AtomicU64,
    keepalives: AtomicU64,
    frames: AtomicU64,
    streaming: AtomicBool,
}

struct FakeMotive {
    addr: SocketAddr,
    stats: Arc<FakeStats>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    /// The client's address, as the fake saw it.
    client: Arc<Mutex<Option<SocketAddr>>>,
}

impl FakeMotive {
    /// `frame_version` = the layout the fake encodes its frames in (Motive 2.1: 3.0).
    fn start(frame_version: NatNetVersion) -> Self {
        let sock = UdpSocket::bind("127.0.0.1:0").expect("bind fake");
        sock.set_read_timeout(Some(Duration::from_millis(2)))
            .expect("timeout");
        let addr = sock.local_addr().expect("addr");
        let stats = Arc::new(FakeStats::default());
        let stop = Arc::new(AtomicBool::new(false));
        let client = Arc::new(Mutex::new(None));
        let (st, sp, cl) = (stats.clone(), stop.clone(), client.clone());
        let server_info = fixture("serverinfo_packet_v3.bin");
        let model_def = fixture("modeldef_packet_v3.bin");
        let thread = std::thread::spawn(move || {
            let mut buf = [0u8; 2048];
            let mut peer: Option<SocketAddr> = None;
            let mut last_alive = Instant::now();
            let mut next_frame = Instant::now();
            let mut number = 1000;
            while !sp.load(Ordering::SeqCst) {
                if let Ok((n, from)) = sock.recv_from(&mut buf) {
                    let d = &buf[..n];
                    match decode(d, NatNetVersion::V3_0) {
                        Ok(Message::Connect(_)) => {
                            st.connects.fetch_add(1, Ordering::SeqCst);
                            peer = Some(from);
                            *cl.lock().expect("lock") = Some(from);
                            last_alive = Instant::now();
                            sock.send_to(&server_info, from).expect("send");
                        }
                        Ok(Message::RequestModelDef) => {
                            st.model_requests.fetch_add(1, Ordering::SeqCst);
                            sock.send_to(&model_def, from).expect("send");
                        }
                        Ok(Message::EchoRequest { stamp }) => {
                            st.echoes.fetch_add(1, Ordering::SeqCst);
                            // Motive stamps the request's arrival on its clock
                            let r = encode_echo_response(stamp, motive_ticks(now_ns()));
                            sock.send_to(&r, from).expect("send");
                        }
                        Ok(Message::Other { id, .. }) if id == message_id::KEEPALIVE => {
                            st.keepalives.fetch_add(1, Ordering::SeqCst);
                            if Some(from) == peer {
                                last_alive = Instant::now();
                            }
                        }
                        _ => {}
                    }
                }
                let alive = peer.is_some() && last_alive.elapsed() < FAKE_KEEPALIVE_TIMEOUT;
                st.streaming.store(alive, Ordering::SeqCst);
                if let (true, Some(p)) = (alive, peer) {
                    if Instant::now() >= next_frame {
                        next_frame += Duration::from_millis(10);
                        number += 1;
                        let now = now_ns();
                        let mid = now - TRUE_AGE_NS;
                        let mut f = FrameOfData::empty(number);
                        for (id, y) in [(2, 1.0f32), (5, 2.5f32)] {
                            f.rigid_bodies.push(RigidBody {
                                id,
                                position: [0.1, y, 0.2],
                                orientation: [0.0, 0.0, 0.0, 1.0],
                                markers: vec![],
                                mean_error: 0.0004,
                                params: Some(1),
                            });
                        }
                        f.timestamp = Some(number as f64 / 100.0);
                        f.ticks = Some(CameraTicks {
                            mid_exposure: motive_ticks(mid),
                            data_received: motive_ticks(mid + REPORTED_LATENCY_NS / 2),
                            transmit: motive_ticks(mid + REPORTED_LATENCY_NS),
                        });
                        f.params = Some(0);
                        let b = encode_frame(&f, frame_version).expect("encode");
                        if sock.send_to(&b, p).is_ok() {
                            st.frames.fetch_add(1, Ordering::SeqCst);
                        }
                    }
                }
            }
        });
        Self {
            addr,
            stats,
            stop,
            thread: Some(thread),
            client,
        }
    }
}

impl Drop for FakeMotive {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

struct Client {
    src: LiveSource,
    processor: Processor,
    target: BodyRef,
    follower: BodyRef,
    applied: Applied,
}

impl Client {
    fn new(server: SocketAddr, version: Option<NatNetVersion>, target: BodyRef) -> Self {
        let mut s = SessionConfig::new(server, version, 0);
        s.keepalive_ns = 200_000_000;
        s.echo_period_ns = 100_000_000;
        let src = LiveSource::command_only(s).expect("command socket");
        let mapper = FrameMapper::new(UNRESOLVED_ID, 5, UpAxis::Y, 0);
        let processor = match version {
            Some(v) => Processor::new(v, mapper),
            None => Processor::unversioned(mapper),
        };
        Self {
            src,
            processor,
            target,
            follower: BodyRef::Id(5),
            applied: Applied::default(),
        }
    }

    /// The run loop of `perch-mocap` without iceoryx2: frames out for `d`.
    fn run_for(&mut self, d: Duration) -> Vec<MocapFrame> {
        let end = Instant::now() + d;
        let mut out = Vec::new();
        while Instant::now() < end {
            if let Some(s) = self.src.session() {
                apply_session(
                    s,
                    &mut self.processor,
                    &self.target,
                    &self.follower,
                    TimeChoice::Echo,
                    &mut self.applied,
                );
            }
            if let Event::Datagram { bytes, receive_ns } = self.src.poll() {
                if let Outcome::Frame(f) = self.processor.process(bytes, receive_ns) {
                    out.push(f);
                }
            }
        }
        out
    }
}

#[test]
fn handshake_names_keepalive_and_echo_clock_against_a_fake_motive() {
    let fake = FakeMotive::start(NatNetVersion::V3_0);
    let mut c = Client::new(fake.addr, None, BodyRef::Name("RaceQuad".into()));
    let frames = c.run_for(Duration::from_millis(1500));
    let s = c.src.session().expect("session");
    // the handshake
    assert!(s.connected());
    assert_eq!(
        s.decoder_version(),
        Some(NatNetVersion::V3_0),
        "auto: SERVERINFO's"
    );
    assert_eq!(s.clock_hz(), CLOCK_HZ);
    let info = s.server_info().expect("info");
    assert_eq!(info.sender.app_name, "Motive");
    assert_eq!(s.body_id("RaceQuad"), Some(2));
    assert_eq!(
        c.processor.mapper_mut().ids(),
        [2, 5],
        "target mapped by name"
    );
    assert_eq!(
        *fake.client.lock().expect("lock"),
        c.src
            .command_addr()
            .map(|a| SocketAddr::new("127.0.0.1".parse().expect("ip"), a.port())),
        "frames go to the socket that sent CONNECT"
    );
    // frames arrived on the command socket, both bodies valid
    assert!(frames.len() > 50, "{} frames", frames.len());
    let last = frames.last().expect("a frame");
    assert!(last.bodies[BODY_TARGET].is_valid() && last.bodies[BODY_FOLLOWER].is_valid());
    assert_eq!(last.bodies[BODY_TARGET].id, 2);
    assert_eq!(
        last.bodies[BODY_TARGET].position,
        [0.1f32 as f64, 0.2f32 as f64, -1.0]
    );
    assert_eq!(last.bodies[BODY_FOLLOWER].position[2], -2.5);
    assert!((last.bodies[BODY_TARGET].mean_error_m - 0.0004).abs() < 1e-9);
    let k = s.counters();
    assert!(k.keepalives >= 5, "{k:?}");
    assert!(fake.stats.keepalives.load(Ordering::SeqCst) >= 5);
    assert!(k.echoes >= 5, "{k:?}");
    assert_eq!(k.version_mismatches, 0);
    // the clock offset: within the stated bound (half the best round trip, plus a tick)
    let est = s.clock().offset_ns().expect("offset");
    let bound = s.clock().bound_ns().expect("bound") as i64;
    let tick = (1_000_000_000 / CLOCK_HZ) as i64 + 1;
    let err = est - TRUE_OFFSET_NS;
    println!(
        "clock offset error {err} ns, bound {bound} ns (rtt/2), {} echo samples",
        k.echoes
    );
    assert!(
        err.abs() <= bound + tick,
        "error {err} ns > bound {bound} ns"
    );
    assert!(bound < 50_000_000, "round trip on loopback: {bound} ns");
    // capture times: the true age (4 ms at transmit), not the reported latency (1 ms)
    let echo_timed = c.processor.counters().timed_echo;
    assert!(echo_timed > 20, "{:?}", c.processor.counters());
    let ages: Vec<i64> = frames
        .iter()
        .rev()
        .take(20)
        .map(|f| f.receive_ns as i64 - f.capture_ns as i64)
        .collect();
    println!("receive - capture of the last 20 frames (ns): {ages:?}");
    for a in &ages {
        // true age = 4 ms + the loopback transit; the estimate is within the bound of it
        assert!(
            *a >= TRUE_AGE_NS as i64 - bound - tick && *a < TRUE_AGE_NS as i64 + 20_000_000,
            "age {a} ns"
        );
    }
    // keepalives stop: the fake stops streaming
    assert!(fake.stats.streaming.load(Ordering::SeqCst));
    std::thread::sleep(FAKE_KEEPALIVE_TIMEOUT + Duration::from_millis(300));
    assert!(
        !fake.stats.streaming.load(Ordering::SeqCst),
        "the fake streams on without keepalives"
    );
    let sent = fake.stats.frames.load(Ordering::SeqCst);
    std::thread::sleep(Duration::from_millis(100));
    assert_eq!(fake.stats.frames.load(Ordering::SeqCst), sent);
    assert_eq!(
        fake.stats.connects.load(Ordering::SeqCst),
        1,
        "one CONNECT was enough"
    );
}

#[test]
fn a_configured_version_that_differs_from_serverinfo_is_reported_not_guessed() {
    // Motive 2.1 says 3.0 and sends 3.0 frames; the config says 4.1
    let fake = FakeMotive::start(NatNetVersion::V3_0);
    let mut c = Client::new(fake.addr, Some(NatNetVersion::V4_1), BodyRef::Id(2));
    let frames = c.run_for(Duration::from_millis(600));
    let s = c.src.session().expect("session");
    assert_eq!(s.counters().version_mismatches, 1);
    assert_eq!(s.server_version(), Some(NatNetVersion::V3_0));
    assert_eq!(
        s.decoder_version(),
        Some(NatNetVersion::V4_1),
        "kept as configured"
    );
    let p = c.processor.counters();
    println!("{p:?}");
    assert!(frames.is_empty(), "3.0 frames must not decode as 4.1");
    assert!(p.malformed > 10, "{p:?}");
    assert_eq!(p.frames, 0);
}

#[test]
fn an_unknown_body_name_is_published_invalid() {
    let fake = FakeMotive::start(NatNetVersion::V3_0);
    let mut c = Client::new(fake.addr, None, BodyRef::Name("NoSuchBody".into()));
    let frames = c.run_for(Duration::from_millis(500));
    assert!(!frames.is_empty());
    let last = frames.last().expect("frame");
    assert!(!last.bodies[BODY_TARGET].is_valid());
    assert_eq!(last.bodies[BODY_TARGET].id, UNRESOLVED_ID);
    assert!(last.bodies[BODY_FOLLOWER].is_valid());
    assert!(fake.stats.model_requests.load(Ordering::SeqCst) >= 1);
}
