//! One vehicle's MAVLink connection: sending from the main thread, a receiver thread that keeps
//! the vehicle's [`Telemetry`] behind a mutex.

use crate::config::VehicleSpec;
use crate::telemetry::{Incoming, Telemetry};
use mavlink::dialects::common::{MavCmd, MavMessage, MavResult, TIMESYNC_DATA};
use mavlink::error::MessageReadError;
use mavlink::{Connectable, ConnectionAddress, MavConnection, MavHeader};
use perch_common::now_ns;
use std::io::ErrorKind;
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

/// One vehicle's connection.
pub struct VehicleLink {
    /// The vehicle.
    pub spec: VehicleSpec,
    conn: Arc<Conn>,
    telemetry: Arc<Mutex<Telemetry>>,
    stop: Arc<AtomicBool>,
    receiver: Option<JoinHandle<()>>,
    events: Receiver<RxEvent>,
    header: MavHeader,
    send_errors: u64,
    no_peer: u64,
    error_log: RateLimit,
}

impl std::fmt::Debug for VehicleLink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VehicleLink")
            .field("spec", &self.spec)
            .field("send_errors", &self.send_errors)
            .finish_non_exhaustive()
    }
}

fn lock(t: &Mutex<Telemetry>) -> MutexGuard<'_, Telemetry> {
    t.lock().unwrap_or_else(|p| p.into_inner())
}

impl VehicleLink {
    /// Opens the connection (MAVLink 2, the GCS's ids in every header) and starts its receiver
    /// thread.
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
        let address = ConnectionAddress::parse_address(&spec.config.url).map_err(err)?;
        let address = match address {
            ConnectionAddress::Udp(udp) => ConnectionAddress::Udp(udp.read_timeout(RECV_POLL)),
            #[cfg(feature = "serial")]
            ConnectionAddress::Serial(s) => ConnectionAddress::Serial(s.timeout(RECV_POLL)),
            other => other,
        };
        let mut conn: Conn = address.connect::<MavMessage>().map_err(err)?;
        conn.set_protocol_version(mavlink::MavlinkVersion::V2);
        conn.set_allow_recv_any_version(false);
        let conn = Arc::new(conn);
        let mut t = Telemetry::new(spec.config.system_id, spec.config.component_id);
        t.gcs_system_id = gcs_system_id;
        let telemetry = Arc::new(Mutex::new(t));
        let stop = Arc::new(AtomicBool::new(false));
        let header = MavHeader {
            system_id: u32::from(gcs_system_id),
            component_id: gcs_component_id,
            sequence: 0,
        };
        let (tx, events) = channel();
        let receiver = {
            let (conn, telemetry, stop) = (conn.clone(), telemetry.clone(), stop.clone());
            let name = spec.config.name.clone();
            let rx = RxThread {
                conn,
                telemetry,
                stop,
                name,
                header,
                events: tx,
            };
            std::thread::Builder::new()
                .name(format!("rx-{}", spec.config.name))
                .spawn(move || rx.run())
                .map_err(err)?
        };
        Ok(Self {
            spec: spec.clone(),
            conn,
            telemetry,
            stop,
            receiver: Some(receiver),
            events,
            header,
            send_errors: 0,
            no_peer: 0,
            error_log: RateLimit::new(Duration::from_secs(1)),
        })
    }

    /// Sends one message (the connection numbers the sequence). Errors are counted and logged at
    /// most once a second, never fatal.
    pub fn send(&mut self, msg: &MavMessage) -> Sent {
        match self.conn.send(&self.header, msg) {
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
    conn: Arc<Conn>,
    telemetry: Arc<Mutex<Telemetry>>,
    stop: Arc<AtomicBool>,
    name: String,
    header: MavHeader,
    events: Sender<RxEvent>,
}

impl RxThread {
    /// The receiver thread: `recv` in a loop. A frame that does not decode (CRC-valid with a bad
    /// enum, an unknown id) is counted and the loop goes on; a timeout is the stop-flag poll; any
    /// other error is logged (rate-limited) and retried after a short back-off. TIMESYNC
    /// requests are answered here at once (the answer's `tc1` is then closest to the arrival).
    fn run(self) {
        let name = self.name.as_str();
        let telemetry = &*self.telemetry;
        let mut parse_log = RateLimit::new(Duration::from_secs(5));
        let mut io_log = RateLimit::new(Duration::from_secs(5));
        let mut reject_log = RateLimit::new(Duration::from_secs(5));
        let mut position_log = RateLimit::new(Duration::from_secs(1));
        while !self.stop.load(Ordering::Relaxed) {
            match self.conn.recv() {
                Ok((header, msg)) => {
                    let now = now_ns();
                    let outcome = lock(telemetry).on_message(&header, &msg, now);
                    match outcome {
                        Incoming::Rejected { system_id } => {
                            if let Some(n) = reject_log.hit(now) {
                                tracing::warn!(
                                    vehicle = name,
                                    "dropped {n} message(s) from system id {system_id} (not this vehicle's; last: {})",
                                    message_name(&msg)
                                );
                            }
                        }
                        Incoming::Heartbeat { changed: true } => {
                            let t = *lock(telemetry);
                            tracing::info!(
                                vehicle = name,
                                armed = t.armed,
                                custom_mode = t.custom_mode,
                                base_mode = t.base_mode,
                                system_status = t.system_status,
                                "heartbeat changed"
                            );
                        }
                        Incoming::StatusText => {
                            if let MavMessage::STATUSTEXT(s) = &msg {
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
                            if self.conn.send(&self.header, &answer).is_ok() {
                                let _ = self.events.send(RxEvent::TimeSyncAnswered);
                            }
                        }
                        Incoming::TimeSyncAnswer { tc1, ts1 } => {
                            let now = now as i64;
                            let rtt = now - ts1;
                            if ts1 > 0 && (0..TIMESYNC_MAX_RTT_NS).contains(&rtt) {
                                let offset_ns = (tc1.saturating_mul(2) - ts1 - now) / 2;
                                let _ = self.events.send(RxEvent::TimeSync {
                                    rtt_ns: rtt as u64,
                                    offset_ns,
                                });
                            }
                        }
                        Incoming::LocalPosition if position_log.hit(now).is_some() => {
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
                Err(MessageReadError::Io(e))
                    if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {}
                Err(MessageReadError::Parse(e)) => {
                    lock(telemetry).on_undecodable();
                    if let Some(n) = parse_log.hit(now_ns()) {
                        tracing::warn!(
                            vehicle = name,
                            "{n} undecodable frame(s) dropped (last: {e})"
                        );
                    }
                }
                Err(MessageReadError::Io(e)) => {
                    if let Some(n) = io_log.hit(now_ns()) {
                        tracing::warn!(vehicle = name, "receive failed ({n} times): {e}");
                    }
                    std::thread::sleep(RECV_ERROR_BACKOFF);
                }
            }
        }
    }
}

fn message_name(msg: &MavMessage) -> &'static str {
    use mavlink::Message;
    msg.message_name()
}
