//! One vehicle's MAVLink connection: sending from the main thread, a receiver thread that keeps
//! the vehicle's [`Telemetry`] behind a mutex.

use crate::config::VehicleSpec;
use crate::telemetry::{Incoming, Telemetry};
use crate::wire::{scan, Damage, Reject, Wire};
use mavlink::dialects::common::{MavCmd, MavMessage, MavResult, TIMESYNC_DATA};
use mavlink::error::MessageReadError;
use mavlink::{Connectable, ConnectionAddress, MAVLinkMessageRaw, MavConnection, MavHeader};
use perch_common::now_ns;
use std::io::ErrorKind;
use std::net::{SocketAddr, ToSocketAddrs, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{channel, Receiver, Sender};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::Duration;

/// How often a blocked receive wakes to look at the stop flag (UDP read timeout).
const RECV_POLL: Duration = Duration::from_millis(200);
/// Back-off after a receive error that is not a timeout (so a broken socket cannot spin).
const RECV_ERROR_BACKOFF: Duration = Duration::from_millis(50);

/// Logs an event at most once per interval, with how many happened in between.
#[derive(Debug, Clone)]
pub struct RateLimit {
    interval_ns: u64,
    next_ns: u64,
    pending: u64,
}

impl RateLimit {
    /// At most one log line per `interval`.
    pub fn new(interval: Duration) -> Self {
        Self {
            interval_ns: interval.as_nanos() as u64,
            next_ns: 0,
            pending: 0,
        }
    }
    /// Counts one event at `now_ns`; returns `Some(n)` (events since the last line, this one
    /// included) when a line is due.
    pub fn hit(&mut self, now_ns: u64) -> Option<u64> {
        self.pending += 1;
        if now_ns < self.next_ns {
            return None;
        }
        self.next_ns = now_ns + self.interval_ns;
        Some(std::mem::take(&mut self.pending))
    }
}

/// Opening a vehicle's connection failed.
#[derive(Debug, thiserror::Error)]
#[error("cannot open the MAVLink connection `{url}` to the {name}: {cause}")]
pub struct OpenLinkError {
    /// The vehicle.
    pub name: String,
    /// Its connection string.
    pub url: String,
    /// The reason.
    pub cause: std::io::Error,
}

/// A TIMESYNC answer older than this is not one of ours (we ask at 1 Hz).
const TIMESYNC_MAX_RTT_NS: i64 = 5_000_000_000;

/// What the receiver thread hands to the main thread, in order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RxEvent {
    /// A COMMAND_ACK of the autopilot for us.
    Ack {
        /// The command.
        command: MavCmd,
        /// The result.
        result: MavResult,
    },
    /// A TIMESYNC round trip completed: our request time `ts1` came back.
    TimeSync {
        /// Round trip, ns.
        rtt_ns: u64,
        /// The vehicle's clock minus ours at the midpoint of the round trip, ns
        /// (`(2 tc1 - ts1 - now) / 2`, as PX4 computes it).
        offset_ns: i64,
    },
    /// A TIMESYNC request of the vehicle was answered.
    TimeSyncAnswered,
}

/// What became of one send.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sent {
    /// The datagram (or bytes) went out.
    Written(usize),
    /// Nothing was written: a `udpin` connection has not heard its peer yet.
    NoPeer,
    /// The write failed (counted and logged, rate-limited).
    Failed,
}

type Conn = mavlink::Connection<MavMessage>;

/// The largest datagram read (a MAVLink 2 frame is at most 280 bytes; several may share one).
const DATAGRAM_MAX: usize = 65_536;

/// How bytes move: UDP framed here (so every bad byte is seen and counted), or a stream
/// transport (serial, TCP) framed by rust-mavlink.
enum Transport {
    Udp {
        socket: UdpSocket,
        /// Where to send: fixed for udpout/udpbcast, the pinned peer for udpin.
        dest: Mutex<Option<SocketAddr>>,
        /// The only address whose datagrams are believed: the configured one for udpout,
        /// learnt for udpin and udpbcast (see [`Pinning`]).
        peer: Mutex<Option<SocketAddr>>,
        /// How the peer is found.
        pinning: Pinning,
    },
    Stream(Box<Conn>),
}

/// How a UDP connection finds the one address it believes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Pinning {
    /// udpout: the configured address, fixed.
    Fixed,
    /// udpin: the first address that sends a valid frame of the vehicle (its system and
    /// component id), moved only by another such frame (logged); replies go there.
    Learn,
    /// udpbcast: learnt as udpin, but sends stay broadcast.
    LearnReceiveOnly,
}

/// One connection: its transport and its framing (sequence, signing).
pub(crate) struct Port {
    transport: Transport,
    wire: Wire,
    system: u8,
    component: u8,
    /// The vehicle's system and component id (the frames that may pin a learnt peer).
    vehicle: (u8, u8),
}

impl Port {
    fn open(
        url: &str,
        wire: Wire,
        (system, component): (u8, u8),
        vehicle: (u8, u8),
    ) -> std::io::Result<Self> {
        let udp = [
            ("udpin:", true, false),
            ("udpout:", false, false),
            ("udpbcast:", false, true),
        ]
        .into_iter()
        .find_map(|(p, server, bcast)| url.strip_prefix(p).map(|a| (a, server, bcast)));
        let transport = if let Some((addr, server, bcast)) = udp {
            let target = addr.to_socket_addrs()?.next().ok_or_else(|| {
                std::io::Error::new(
                    ErrorKind::InvalidInput,
                    format!("`{addr}` resolves to no address"),
                )
            })?;
            let socket = if server {
                UdpSocket::bind(target)?
            } else {
                UdpSocket::bind(("0.0.0.0", 0))?
            };
            socket.set_read_timeout(Some(RECV_POLL))?;
            if bcast {
                socket.set_broadcast(true)?;
            }
            let pinning = match (server, bcast) {
                (true, _) => Pinning::Learn,
                (false, true) => Pinning::LearnReceiveOnly,
                (false, false) => Pinning::Fixed,
            };
            Transport::Udp {
                socket,
                dest: Mutex::new((!server).then_some(target)),
                peer: Mutex::new((pinning == Pinning::Fixed).then_some(target)),
                pinning,
            }
        } else {
            let address = ConnectionAddress::parse_address(url)?;
            let address = match address {
                #[cfg(feature = "serial")]
                ConnectionAddress::Serial(s) => ConnectionAddress::Serial(s.timeout(RECV_POLL)),
                other => other,
            };
            let mut conn: Conn = address.connect::<MavMessage>()?;
            conn.set_protocol_version(mavlink::MavlinkVersion::V2);
            // MAVLink 1 frames are passed on to be counted and refused by the Wire.
            conn.set_allow_recv_any_version(true);
            Transport::Stream(Box::new(conn))
        };
        Ok(Self {
            transport,
            wire,
            system,
            component,
            vehicle,
        })
    }

    /// Writes one message; `Ok(0)` when a udpin connection has not heard its peer yet.
    fn send(&self, msg: &MavMessage) -> std::io::Result<usize> {
        let raw = self.wire.encode(self.system, self.component, msg);
        match &self.transport {
            Transport::Udp { socket, dest, .. } => {
                let to = *dest.lock().unwrap_or_else(|p| p.into_inner());
                match to {
                    Some(to) => socket.send_to(raw.raw_bytes(), to),
                    None => Ok(0),
                }
            }
            Transport::Stream(conn) => conn
                .send_raw(&MAVLinkMessageRaw::V2(raw))
                .map_err(|e| std::io::Error::other(e.to_string())),
        }
    }
}

/// What one receive gave.
enum Received {
    /// Frames checked by the Wire (decoded, or rejected with the reason), and the damaged
    /// stretches of the datagram.
    Frames(Vec<Result<(MavHeader, MavMessage), Reject>>, Vec<Damage>),
    /// Nothing within the poll interval.
    Timeout,
    /// A datagram from another address than the pinned peer, dropped unread (a learnt peer
    /// is moved instead when it carries a valid frame of the vehicle).
    Foreign {
        /// Its sender.
        from: SocketAddr,
        /// The peer believed (`None`: none yet).
        peer: Option<SocketAddr>,
    },
    /// The learnt peer was pinned or moved by a valid frame of the vehicle; its frames follow.
    Pinned {
        /// The peer before (`None`: the first).
        old: Option<SocketAddr>,
        /// The peer now.
        new: SocketAddr,
        /// The datagram's frames.
        frames: Vec<Result<(MavHeader, MavMessage), Reject>>,
        /// Its damaged stretches.
        damage: Vec<Damage>,
    },
    /// The transport failed.
    Failed(String),
}

impl Port {
    fn recv(&self, buf: &mut [u8]) -> Received {
        match &self.transport {
            Transport::Udp {
                socket,
                dest,
                peer,
                pinning,
            } => match socket.recv_from(buf) {
                Ok((n, from)) => {
                    let believed = *peer.lock().unwrap_or_else(|p| p.into_inner());
                    if believed == Some(from) {
                        let s = scan(&buf[..n]);
                        let frames = s.frames.iter().map(|f| self.wire.decode(f)).collect();
                        return Received::Frames(frames, s.damage);
                    }
                    if *pinning == Pinning::Fixed {
                        return Received::Foreign {
                            from,
                            peer: believed,
                        };
                    }
                    // a learnt peer moves only on a valid frame of the vehicle
                    let s = scan(&buf[..n]);
                    let frames: Vec<_> = s.frames.iter().map(|f| self.wire.decode(f)).collect();
                    let (sys, comp) = self.vehicle;
                    let of_vehicle = frames.iter().any(|f| {
                        matches!(f, Ok((h, _)) if h.system_id == u32::from(sys) && h.component_id == comp)
                    });
                    if !of_vehicle {
                        return Received::Foreign {
                            from,
                            peer: believed,
                        };
                    }
                    *peer.lock().unwrap_or_else(|p| p.into_inner()) = Some(from);
                    if *pinning == Pinning::Learn {
                        *dest.lock().unwrap_or_else(|p| p.into_inner()) = Some(from);
                    }
                    Received::Pinned {
                        old: believed,
                        new: from,
                        frames,
                        damage: s.damage,
                    }
                }
                Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {
                    Received::Timeout
                }
                Err(e) => Received::Failed(e.to_string()),
            },
            Transport::Stream(conn) => match conn.recv_raw() {
                Ok(raw) => {
                    let bytes = match &raw {
                        MAVLinkMessageRaw::V1(m) => m.raw_bytes(),
                        MAVLinkMessageRaw::V2(m) => m.raw_bytes(),
                    };
                    Received::Frames(vec![self.wire.decode(bytes)], Vec::new())
                }
                Err(MessageReadError::Io(e))
                    if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) =>
                {
                    Received::Timeout
                }
                Err(e) => Received::Failed(e.to_string()),
            },
        }
    }
}

/// One vehicle's connection.
pub struct VehicleLink {
    /// The vehicle.
    pub spec: VehicleSpec,
    port: Arc<Port>,
    telemetry: Arc<Mutex<Telemetry>>,
    stop: Arc<AtomicBool>,
    receiver: Option<JoinHandle<()>>,
    events: Receiver<RxEvent>,
    send_errors: u64,
    no_peer: u64,
    error_log: RateLimit,
}

impl std::fmt::Debug for VehicleLink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VehicleLink")
            .field("spec", &self.spec)
            .field("wire", &self.port.wire)
            .field("send_errors", &self.send_errors)
            .finish_non_exhaustive()
    }
}

fn lock(t: &Mutex<Telemetry>) -> MutexGuard<'_, Telemetry> {
    t.lock().unwrap_or_else(|p| p.into_inner())
}

impl VehicleLink {
    /// Opens the connection (MAVLink 2, the GCS's ids in every header, signed with `key` when
    /// given) and starts its receiver thread.
    pub fn open(
        spec: &VehicleSpec,
        gcs_system_id: u8,
        gcs_component_id: u8,
    ) -> Result<Self, OpenLinkError> {
        let err = |cause| OpenLinkError {
            name: spec.config.name.clone(),
            url: spec.config.url.clone(),
            cause,
        };
        let wire = match spec.key {
            Some(key) => Wire::signed(
                key.0,
                spec.config.signing_link_id,
                spec.config.require_signed,
            ),
            None => Wire::unsigned(),
        };
        let port = Arc::new(
            Port::open(
                &spec.config.url,
                wire,
                (gcs_system_id, gcs_component_id),
                (spec.config.system_id, spec.config.component_id),
            )
            .map_err(err)?,
        );
        let mut t = Telemetry::new(spec.config.system_id, spec.config.component_id);
        t.gcs_system_id = gcs_system_id;
        let telemetry = Arc::new(Mutex::new(t));
        let stop = Arc::new(AtomicBool::new(false));
        let (tx, events) = channel();
        let receiver = {
            let (port, telemetry, stop) = (port.clone(), telemetry.clone(), stop.clone());
            let name = spec.config.name.clone();
            let rx = RxThread {
                port,
                telemetry,
                stop,
                name,
                events: tx,
            };
            std::thread::Builder::new()
                .name(format!("rx-{}", spec.config.name))
                .spawn(move || rx.run())
                .map_err(err)?
        };
        Ok(Self {
            spec: spec.clone(),
            port,
            telemetry,
            stop,
            receiver: Some(receiver),
            events,
            send_errors: 0,
            no_peer: 0,
            error_log: RateLimit::new(Duration::from_secs(1)),
        })
    }

    /// Sends one message (numbered, and signed when the link has a key). Errors are counted
    /// and logged at most once a second, never fatal.
    pub fn send(&mut self, msg: &MavMessage) -> Sent {
        match self.port.send(msg) {
            Ok(0) => {
                self.no_peer += 1;
                if self.no_peer == 1 {
                    tracing::info!(
                        vehicle = %self.spec.config.name,
                        "{}: no peer heard yet, nothing is sent until the vehicle speaks",
                        self.spec.config.url
                    );
                }
                Sent::NoPeer
            }
            Ok(n) => Sent::Written(n),
            Err(e) => {
                self.send_errors += 1;
                if let Some(n) = self.error_log.hit(now_ns()) {
                    tracing::warn!(
                        vehicle = %self.spec.config.name,
                        "sending to {} failed ({n} since the last report, {} in all): {e}",
                        self.spec.config.url, self.send_errors
                    );
                }
                Sent::Failed
            }
        }
    }

    /// The next event of the receiver thread, if any.
    pub fn next_event(&self) -> Option<RxEvent> {
        self.events.try_recv().ok()
    }

    /// A copy of the vehicle's telemetry.
    pub fn telemetry(&self) -> Telemetry {
        *lock(&self.telemetry)
    }

    /// Send errors so far.
    pub fn send_errors(&self) -> u64 {
        self.send_errors
    }

    /// Stops the receiver thread (waits for it where the transport's receive times out).
    pub fn close(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(h) = self.receiver.take() {
            // A UDP receive wakes within RECV_POLL; a serial one may block in the library's own
            // retry loop, so it is left to end with the process rather than hang the shutdown.
            let deadline = std::time::Instant::now() + RECV_POLL * 3;
            while !h.is_finished() && std::time::Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(10));
            }
            if h.is_finished() {
                let _ = h.join();
            }
        }
    }
}

impl Drop for VehicleLink {
    fn drop(&mut self) {
        self.close();
    }
}

/// What the receiver thread owns.
struct RxThread {
    port: Arc<Port>,
    telemetry: Arc<Mutex<Telemetry>>,
    stop: Arc<AtomicBool>,
    name: String,
    events: Sender<RxEvent>,
}

/// The receiver thread's rate-limited logs.
struct RxLogs {
    damage: RateLimit,
    foreign: RateLimit,
    pinned: RateLimit,
    heartbeat: RateLimit,
    reject: RateLimit,
    io: RateLimit,
    stranger: RateLimit,
    position: RateLimit,
}

impl RxThread {
    /// The receiver thread: receive in a loop. Damaged bytes and rejected frames (MAVLink 1,
    /// unsigned where signing is required, bad signatures, undecodable: a bad enum, an unknown
    /// shape) are counted and logged (rate-limited) and the loop goes on; a timeout is the
    /// stop-flag poll; a transport error is logged and retried after a short back-off. TIMESYNC
    /// requests are answered here at once (the answer's `tc1` is then closest to the arrival).
    fn run(self) {
        let mut logs = RxLogs {
            damage: RateLimit::new(Duration::from_secs(5)),
            foreign: RateLimit::new(Duration::from_secs(5)),
            pinned: RateLimit::new(Duration::from_secs(1)),
            heartbeat: RateLimit::new(Duration::from_secs(1)),
            reject: RateLimit::new(Duration::from_secs(5)),
            io: RateLimit::new(Duration::from_secs(5)),
            stranger: RateLimit::new(Duration::from_secs(5)),
            position: RateLimit::new(Duration::from_secs(1)),
        };
        let mut buf = vec![0u8; DATAGRAM_MAX];
        while !self.stop.load(Ordering::Relaxed) {
            let received = match self.port.recv(&mut buf) {
                Received::Foreign { from, peer } => {
                    let n_all = {
                        let mut t = lock(&self.telemetry);
                        t.foreign += 1;
                        t.foreign
                    };
                    if let Some(n) = logs.foreign.hit(now_ns()) {
                        tracing::warn!(
                            vehicle = self.name.as_str(),
                            %from,
                            peer = %peer.map_or_else(|| "none yet".to_string(), |p| p.to_string()),
                            "{n} datagram(s) from another address than the vehicle's dropped ({n_all} in all)"
                        );
                    }
                    continue;
                }
                Received::Pinned {
                    old,
                    new,
                    frames,
                    damage,
                } => {
                    lock(&self.telemetry).peer_changes += 1;
                    if let Some(n) = logs.pinned.hit(now_ns()) {
                        match old {
                            None => tracing::info!(
                                vehicle = self.name.as_str(),
                                peer = %new,
                                "pinned to the first address that sent a valid frame of the vehicle"
                            ),
                            Some(old) => tracing::warn!(
                                vehicle = self.name.as_str(),
                                %old,
                                %new,
                                "the vehicle's address changed (a valid frame of its system from a new address; {n} change(s) since the last report)"
                            ),
                        }
                    }
                    Received::Frames(frames, damage)
                }
                other => other,
            };
            match received {
                Received::Frames(frames, damage) => {
                    for d in damage {
                        lock(&self.telemetry).on_damage(d);
                        if let Some(n) = logs.damage.hit(now_ns()) {
                            tracing::warn!(
                                vehicle = self.name.as_str(),
                                "{n} damaged stretch(es) of received bytes dropped (last: {d:?})"
                            );
                        }
                    }
                    for f in frames {
                        match f {
                            Ok((header, msg)) => self.on_message(&header, &msg, &mut logs),
                            Err(r) => {
                                lock(&self.telemetry).on_reject(&r);
                                if let Some(n) = logs.reject.hit(now_ns()) {
                                    tracing::warn!(
                                        vehicle = self.name.as_str(),
                                        "{n} frame(s) refused (last: {r})"
                                    );
                                }
                            }
                        }
                    }
                }
                Received::Timeout | Received::Foreign { .. } | Received::Pinned { .. } => {}
                Received::Failed(e) => {
                    if let Some(n) = logs.io.hit(now_ns()) {
                        tracing::warn!(
                            vehicle = self.name.as_str(),
                            "receive failed ({n} times): {e}"
                        );
                    }
                    std::thread::sleep(RECV_ERROR_BACKOFF);
                }
            }
        }
    }

    fn on_message(&self, header: &MavHeader, msg: &MavMessage, logs: &mut RxLogs) {
        let name = self.name.as_str();
        let telemetry = &*self.telemetry;
        let now = now_ns();
        let outcome = lock(telemetry).on_message(header, msg, now);
        match outcome {
            Incoming::Rejected { system_id } => {
                if let Some(n) = logs.stranger.hit(now) {
                    tracing::warn!(
                        vehicle = name,
                        "dropped {n} message(s) from system id {system_id} (not this vehicle's; last: {})",
                        message_name(msg)
                    );
                }
            }
            Incoming::Heartbeat { changed: true } => {
                if let Some(n) = logs.heartbeat.hit(now) {
                    let t = *lock(telemetry);
                    tracing::info!(
                        vehicle = name,
                        armed = t.armed,
                        custom_mode = t.custom_mode,
                        base_mode = t.base_mode,
                        system_status = t.system_status,
                        changes = n,
                        "heartbeat changed"
                    );
                }
            }
            Incoming::StatusText => {
                if let MavMessage::STATUSTEXT(s) = msg {
                    let text = s.text.to_str().unwrap_or("<not UTF-8>");
                    tracing::info!(vehicle = name, severity = ?s.severity, "STATUSTEXT: {text}");
                }
            }
            Incoming::Ack { command, result } => {
                let _ = self.events.send(RxEvent::Ack { command, result });
            }
            Incoming::TimeSyncRequest { ts1 } => {
                let answer = MavMessage::TIMESYNC(TIMESYNC_DATA {
                    tc1: now_ns() as i64,
                    ts1,
                    target_system: header.system_id as u8,
                    target_component: header.component_id,
                });
                if self.port.send(&answer).is_ok() {
                    let _ = self.events.send(RxEvent::TimeSyncAnswered);
                }
            }
            Incoming::TimeSyncAnswer { tc1, ts1 } => {
                // hostile values (any i64) cannot overflow: i128 arithmetic, the offset
                // clamped into i64; a vehicle clock before its epoch (tc1 < 0) is no answer
                let now = i128::from(now);
                let rtt = now - i128::from(ts1);
                if ts1 > 0 && tc1 > 0 && (0..i128::from(TIMESYNC_MAX_RTT_NS)).contains(&rtt) {
                    let offset = (2 * i128::from(tc1) - i128::from(ts1) - now) / 2;
                    let offset_ns = offset.clamp(i128::from(i64::MIN), i128::from(i64::MAX)) as i64;
                    let _ = self.events.send(RxEvent::TimeSync {
                        rtt_ns: rtt as u64,
                        offset_ns,
                    });
                }
            }
            Incoming::LocalPosition if logs.position.hit(now).is_some() => {
                let p = lock(telemetry).local_position;
                tracing::debug!(
                    vehicle = name,
                    "LOCAL_POSITION_NED: position {:?} m, velocity {:?} m/s (time_boot_ms {})",
                    p.position,
                    p.velocity,
                    p.time_boot_ms
                );
            }
            _ => {}
        }
    }
}

fn message_name(msg: &MavMessage) -> &'static str {
    use mavlink::Message;
    msg.message_name()
}
