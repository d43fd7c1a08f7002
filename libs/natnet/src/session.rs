//! The NatNet command channel (UDP to Motive's command port, 1510) as a pure state machine:
//! no socket, no clock; the live source feeds it the datagrams from the server and the time,
//! and sends what [`Session::poll`] returns.
//!
//! The exchange, as the SDK's `NatNetClient` does it in unicast:
//! 1. CONNECT (our `sSender`), resent every `connect_retry` until SERVERINFO answers;
//! 2. SERVERINFO gives the server's name, Motive and NatNet versions, the high-resolution clock
//!    (3.0+), the data port and the multicast group. Its NatNet version selects the decoder
//!    when `natnet_version = "auto"`; a configured version that differs is reported (logged,
//!    counted in `version-mismatch`) and kept: never guessed;
//! 3. REQUEST_MODELDEF, resent until MODELDEF answers, and again when a frame says the tracked
//!    models changed: the rigid bodies' names to their ids;
//! 4. KEEPALIVE every `keepalive`: in unicast Motive streams frames to the socket that sent
//!    CONNECT while it keeps hearing from it;
//! 5. ECHOREQUEST every `echo_period` with our CLOCK_MONOTONIC send time as the stamp; the
//!    ECHORESPONSE returns it with Motive's high-resolution clock at its arrival, a sample of
//!    the clock offset ([`ClockSync`]).
//!
//! Nothing heard from the server (frames included) for `silence` while connected: the session
//! is lost (logged, counted in `reconnects`) and CONNECT starts again.

use crate::{
    encode_connect, encode_echo_request, encode_empty, message_id, DataDescription, DecodeError,
    Message, NatNetVersion, Sender, ServerInfo,
};
use std::collections::VecDeque;
use std::net::SocketAddr;

/// Settings of the command channel.
#[derive(Debug, Clone, PartialEq)]
pub struct SessionConfig {
    /// Motive's command address (port 1510 by default).
    pub server: SocketAddr,
    /// The configured decoder version; `None` = "auto" (SERVERINFO's).
    pub version: Option<NatNetVersion>,
    /// The configured Motive clock (Hz, 0 = unknown), used until a 3.0+ SERVERINFO gives it.
    pub clock_hz: u64,
    /// CONNECT and REQUEST_MODELDEF are resent this often until answered (ns).
    pub connect_retry_ns: u64,
    /// KEEPALIVE period while connected (ns).
    pub keepalive_ns: u64,
    /// ECHOREQUEST period while connected (ns); 0 = no echo.
    pub echo_period_ns: u64,
    /// Nothing from the server for this long while connected: connect again (ns).
    pub silence_ns: u64,
}

impl SessionConfig {
    /// The defaults: retry 1 s, keepalive 1 s, echo 1 s, silence 3 s.
    pub fn new(server: SocketAddr, version: Option<NatNetVersion>, clock_hz: u64) -> Self {
        Self {
            server,
            version,
            clock_hz,
            connect_retry_ns: 1_000_000_000,
            keepalive_ns: 1_000_000_000,
            echo_period_ns: 1_000_000_000,
            silence_ns: 3_000_000_000,
        }
    }
}

/// What the session counted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SessionCounters {
    /// CONNECTs sent.
    pub connects: u64,
    /// SERVERINFOs received.
    pub server_infos: u64,
    /// SERVERINFOs whose NatNet version differs from the configured one (or is unsupported).
    pub version_mismatches: u64,
    /// MODELDEFs received and decoded.
    pub model_defs: u64,
    /// KEEPALIVEs sent.
    pub keepalives: u64,
    /// ECHOREQUESTs sent.
    pub echo_requests: u64,
    /// ECHORESPONSEs taken as clock samples.
    pub echoes: u64,
    /// ECHORESPONSEs refused (not one of ours, too slow, no clock).
    pub echo_rejected: u64,
    /// Sessions lost to silence.
    pub reconnects: u64,
    /// Command-channel datagrams that did not decode.
    pub malformed: u64,
    /// Other valid messages on the command channel (MESSAGESTRING, UNRECOGNIZED_REQUEST, ...).
    pub other: u64,
}

/// What a command-channel datagram changed.
#[derive(Debug, Clone, PartialEq)]
pub enum Update {
    /// A SERVERINFO: connected (the server's versions and clock are known).
    ServerInfo,
    /// A MODELDEF: the body names are known.
    ModelDef,
    /// An ECHORESPONSE taken as a clock sample.
    Echo(EchoSample),
    /// An ECHORESPONSE refused.
    EchoRejected(EchoRejected),
    /// A message of no interest (counted).
    Ignored(u16),
    /// A datagram that did not decode (counted).
    Malformed(DecodeError),
}

/// The NatNet client session.
#[derive(Debug, Clone)]
pub struct Session {
    cfg: SessionConfig,
    connected: bool,
    server: Option<ServerInfo>,
    bodies: Option<Vec<(String, i32)>>,
    clock: ClockSync,
    counters: SessionCounters,
    last_heard_ns: u64,
    next_connect_ns: u64,
    next_keepalive_ns: u64,
    next_echo_ns: u64,
    next_model_ns: Option<u64>,
    revision: u64,
}

/// The `sSender` perch sends in CONNECT: "perch-mocap", speaking NatNet `version` (4.1 for auto).
pub fn client_sender(version: Option<NatNetVersion>) -> Sender {
    let v = version.unwrap_or(NatNetVersion::V4_1);
    Sender {
        app_name: "perch-mocap".into(),
        app_version: [0, 1, 0, 0],
        natnet_version: [v.major, v.minor, 0, 0],
    }
}

impl Session {
    /// A session that will CONNECT at its first [`Session::poll`].
    pub fn new(cfg: SessionConfig) -> Self {
        Self {
            cfg,
            connected: false,
            server: None,
            bodies: None,
            clock: ClockSync::default(),
            counters: SessionCounters::default(),
            last_heard_ns: 0,
            next_connect_ns: 0,
            next_keepalive_ns: u64::MAX,
            next_echo_ns: u64::MAX,
            next_model_ns: None,
            revision: 0,
        }
    }
    /// The settings.
    pub fn config(&self) -> &SessionConfig {
        &self.cfg
    }
    /// True after SERVERINFO, until the server falls silent.
    pub fn connected(&self) -> bool {
        self.connected
    }
    /// The last SERVERINFO.
    pub fn server_info(&self) -> Option<&ServerInfo> {
        self.server.as_ref()
    }
    /// The server's NatNet version, if SERVERINFO gave a supported one.
    pub fn server_version(&self) -> Option<NatNetVersion> {
        self.server
            .as_ref()
            .and_then(|s| NatNetVersion::from_bytes(s.sender.natnet_version))
    }
    /// The version frames are decoded with: the configured one, else ("auto") SERVERINFO's;
    /// `None` while "auto" has no SERVERINFO yet.
    pub fn decoder_version(&self) -> Option<NatNetVersion> {
        self.cfg.version.or_else(|| self.server_version())
    }
    /// Motive's clock (Hz): SERVERINFO's (3.0+), else the configured one.
    pub fn clock_hz(&self) -> u64 {
        self.server
            .as_ref()
            .and_then(|s| s.stream.as_ref())
            .map_or(self.cfg.clock_hz, |s| s.clock_hz)
    }
    /// The clock-offset estimate.
    pub fn clock(&self) -> &ClockSync {
        &self.clock
    }
    /// The rigid bodies of the last MODELDEF (name, id), `None` before one arrived.
    pub fn bodies(&self) -> Option<&[(String, i32)]> {
        self.bodies.as_deref()
    }
    /// The id of the rigid body named `name` (exact match) in the last MODELDEF.
    pub fn body_id(&self, name: &str) -> Option<i32> {
        self.bodies
            .as_ref()?
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, id)| *id)
    }
    /// The counters.
    pub fn counters(&self) -> SessionCounters {
        self.counters
    }
    /// Bumped whenever the version, clock, bodies or clock offset may have changed.
    pub fn revision(&self) -> u64 {
        self.revision
    }
    /// Asks for MODELDEF again (a frame said the tracked models changed).
    pub fn request_model(&mut self, now_ns: u64) {
        if self.connected && self.next_model_ns.is_none() {
            self.next_model_ns = Some(now_ns);
        }
    }
    /// The earliest time something is due to be sent (for the caller's wait).
    pub fn next_due_ns(&self) -> u64 {
        if !self.connected {
            return self.next_connect_ns;
        }
        let silent = self.last_heard_ns.saturating_add(self.cfg.silence_ns);
        [
            self.next_keepalive_ns,
            self.next_echo_ns,
            self.next_model_ns.unwrap_or(u64::MAX),
            silent,
        ]
        .into_iter()
        .min()
        .unwrap_or(u64::MAX)
    }

    /// The datagrams due at `now_ns`, to send to the server in order.
    pub fn poll(&mut self, now_ns: u64) -> Vec<Vec<u8>> {
        let mut out = Vec::new();
        if self.connected && now_ns >= self.last_heard_ns.saturating_add(self.cfg.silence_ns) {
            self.connected = false;
            self.counters.reconnects += 1;
            self.next_connect_ns = now_ns;
            self.next_keepalive_ns = u64::MAX;
            self.next_echo_ns = u64::MAX;
            self.next_model_ns = None;
            tracing::warn!(
                server = %self.cfg.server,
                "nothing from Motive for {} ms: connecting again",
                self.cfg.silence_ns / 1_000_000
            );
        }
        if !self.connected {
            if now_ns >= self.next_connect_ns {
                if let Ok(b) = encode_connect(&client_sender(self.cfg.version)) {
                    out.push(b);
                }
                self.counters.connects += 1;
                self.next_connect_ns = now_ns.saturating_add(self.cfg.connect_retry_ns);
            }
            return out;
        }
        if let Some(due) = self.next_model_ns {
            if now_ns >= due {
                out.push(encode_empty(message_id::REQUEST_MODELDEF));
                self.next_model_ns = Some(now_ns.saturating_add(self.cfg.connect_retry_ns));
            }
        }
        if now_ns >= self.next_keepalive_ns {
            out.push(encode_empty(message_id::KEEPALIVE));
            self.counters.keepalives += 1;
            self.next_keepalive_ns = now_ns.saturating_add(self.cfg.keepalive_ns);
        }
        if now_ns >= self.next_echo_ns {
            out.push(encode_echo_request(now_ns));
            self.counters.echo_requests += 1;
            self.next_echo_ns = now_ns.saturating_add(self.cfg.echo_period_ns);
        }
        out
    }

    /// The server was heard at `now_ns` (a frame on the command socket keeps it alive).
    pub fn heard(&mut self, now_ns: u64) {
        self.last_heard_ns = self.last_heard_ns.max(now_ns);
    }

    /// A datagram from the server's command port (not a frame), received at `receive_ns`.
    pub fn handle(&mut self, datagram: &[u8], receive_ns: u64) -> Update {
        self.heard(receive_ns);
        // SERVERINFO and the echo do not depend on the version; MODELDEF needs the decoder's
        let version = self.decoder_version().unwrap_or(NatNetVersion::V3_0);
        let msg = match crate::decode(datagram, version) {
            Ok(m) => m,
            Err(e) => {
                self.counters.malformed += 1;
                return Update::Malformed(e);
            }
        };
        match msg {
            Message::ServerInfo(info) => {
                self.on_server_info(info, receive_ns);
                Update::ServerInfo
            }
            Message::ModelDef(descs) if self.decoder_version().is_some() => {
                let mut bodies: Vec<(String, i32)> = Vec::new();
                for d in descs {
                    if let DataDescription::RigidBody(r) = d {
                        if bodies.iter().any(|(n, _)| *n == r.name) {
                            tracing::warn!(
                                "MODELDEF names two rigid bodies `{}`: keeping the first",
                                r.name
                            );
                            continue;
                        }
                        bodies.push((r.name, r.id));
                    }
                }
                tracing::info!(?bodies, "MODELDEF: rigid bodies (name, id)");
                self.bodies = Some(bodies);
                self.counters.model_defs += 1;
                self.next_model_ns = None;
                self.revision += 1;
                Update::ModelDef
            }
            Message::EchoResponse {
                request_stamp,
                received_stamp,
            } => match self
                .clock
                .add(request_stamp, receive_ns, received_stamp, self.clock_hz())
            {
                Ok(s) => {
                    self.counters.echoes += 1;
                    self.revision += 1;
                    Update::Echo(s)
                }
                Err(e) => {
                    self.counters.echo_rejected += 1;
                    tracing::debug!("echo response refused: {e}");
                    Update::EchoRejected(e)
                }
            },
            other => {
                self.counters.other += 1;
                let id = crate::peek_message_id(datagram).unwrap_or(u16::MAX);
                if let Message::Other { id, payload_len } = other {
                    tracing::debug!(id, payload_len, "command channel message ignored");
                }
                Update::Ignored(id)
            }
        }
    }

    fn on_server_info(&mut self, info: ServerInfo, now_ns: u64) {
        self.counters.server_infos += 1;
        let v = info.sender.natnet_version;
        let server = NatNetVersion::from_bytes(v);
        let shown = format!("{}.{}.{}.{}", v[0], v[1], v[2], v[3]);
        match (self.cfg.version, server) {
            (Some(cfgv), Some(s)) if cfgv != s => {
                self.counters.version_mismatches += 1;
                tracing::warn!(
                    "Motive speaks NatNet {s} (SERVERINFO) but natnet_version = \"{cfgv}\": decoding \
                     as {cfgv}, as configured; frames that do not decode are counted as malformed"
                );
            }
            (_, None) => {
                self.counters.version_mismatches += 1;
                tracing::warn!(
                    "Motive speaks NatNet {shown} (SERVERINFO), which this decoder does not support{}",
                    match self.cfg.version {
                        Some(c) => format!(": decoding as {c}, as configured"),
                        None => ": with natnet_version = \"auto\" no frame is decoded".into(),
                    }
                );
            }
            _ => {}
        }
        let app = &info.sender;
        tracing::info!(
            server = %self.cfg.server,
            app = %app.app_name,
            app_version = ?app.app_version,
            natnet = %shown,
            stream = ?info.stream,
            "connected (SERVERINFO)"
        );
        let first = !self.connected;
        self.server = Some(info);
        self.connected = true;
        if first {
            self.next_keepalive_ns = now_ns.saturating_add(self.cfg.keepalive_ns);
            self.next_echo_ns = if self.cfg.echo_period_ns > 0 {
                now_ns
            } else {
                u64::MAX
            };
            self.next_model_ns = Some(now_ns);
        }
        self.revision += 1;
    }
}

/// One echo round trip.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EchoSample {
    /// Our send time (the request's stamp), CLOCK_MONOTONIC ns.
    pub sent_ns: u64,
    /// When the response arrived, CLOCK_MONOTONIC ns.
    pub received_ns: u64,
    /// Motive's clock at the request's arrival, in ns of its high-resolution clock.
    pub server_ns: i64,
    /// The round trip, ns.
    pub rtt_ns: u64,
    /// `CLOCK_MONOTONIC - Motive clock` (ns): `(sent + received) / 2 - server`.
    pub offset_ns: i64,
}

/// An echo response that is not a clock sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum EchoRejected {
    /// Its stamp is later than its arrival: not one of our requests.
    #[error("the echoed stamp {stamp} ns is later than the response's arrival {received} ns")]
    FromTheFuture {
        /// The echoed stamp.
        stamp: u64,
        /// The arrival.
        received: u64,
    },
    /// The round trip is longer than [`MAX_ECHO_RTT_NS`].
    #[error("round trip of {rtt_ns} ns, longer than the {max} ns a clock sample may take")]
    TooSlow {
        /// The round trip.
        rtt_ns: u64,
        /// The limit.
        max: u64,
    },
    /// Motive's clock rate is unknown (no 3.0+ SERVERINFO and `clock_hz = 0`).
    #[error("Motive's clock rate is unknown (no 3.0+ SERVERINFO, clock_hz = 0)")]
    NoClock,
}

/// A round trip longer than this is not a clock sample (its error bound, half of it, would
/// be worse than the latency method's).
pub const MAX_ECHO_RTT_NS: u64 = 100_000_000;

/// How many echo samples the filter keeps.
pub const ECHO_WINDOW: usize = 8;

/// The offset between Motive's high-resolution clock and CLOCK_MONOTONIC, from echo round
/// trips: `local = motive + offset`.
///
/// Each round trip (send `t0`, Motive's stamp `ts` at the request's arrival, receive `t3`)
/// gives `offset = (t0 + t3) / 2 - ts`, whose error is at most half the round trip (the
/// asymmetry of the two legs, plus Motive's own handling time). The filter keeps the last
/// [`ECHO_WINDOW`] samples and uses the one with the shortest round trip (the NTP
/// minimum-delay filter): a delayed leg lengthens the round trip, so the shortest is the
/// least disturbed. Its error bound is `rtt_min / 2` plus the drift of the two clocks over
/// the window (crystals: tens of ppm, so < 0.5 ms over 8 s at the default 1 Hz echo).
#[derive(Debug, Clone, Default)]
pub struct ClockSync {
    samples: VecDeque<EchoSample>,
}

/// Ticks of a `clock_hz` clock to ns.
pub fn ticks_ns(ticks: u64, clock_hz: u64) -> Option<i64> {
    if clock_hz == 0 {
        return None;
    }
    i64::try_from(ticks as u128 * 1_000_000_000 / clock_hz as u128).ok()
}

impl ClockSync {
    /// Takes one round trip: `sent_ns` (the echoed stamp), `received_ns` (its arrival),
    /// `server_ticks` (Motive's clock at the request's arrival) at `clock_hz`.
    pub fn add(
        &mut self,
        sent_ns: u64,
        received_ns: u64,
        server_ticks: u64,
        clock_hz: u64,
    ) -> Result<EchoSample, EchoRejected> {
        if sent_ns > received_ns {
            return Err(EchoRejected::FromTheFuture {
                stamp: sent_ns,
                received: received_ns,
            });
        }
        let rtt_ns = received_ns - sent_ns;
        if rtt_ns > MAX_ECHO_RTT_NS {
            return Err(EchoRejected::TooSlow {
                rtt_ns,
                max: MAX_ECHO_RTT_NS,
            });
        }
        let server_ns = ticks_ns(server_ticks, clock_hz).ok_or(EchoRejected::NoClock)?;
        let mid = sent_ns as i128 + (rtt_ns / 2) as i128;
        let offset_ns = (mid - server_ns as i128).clamp(i64::MIN as i128, i64::MAX as i128) as i64;
        let s = EchoSample {
            sent_ns,
            received_ns,
            server_ns,
            rtt_ns,
            offset_ns,
        };
        if self.samples.len() == ECHO_WINDOW {
            self.samples.pop_front();
        }
        self.samples.push_back(s);
        Ok(s)
    }
    /// The sample in use: the shortest round trip of the window.
    pub fn best(&self) -> Option<EchoSample> {
        self.samples.iter().min_by_key(|s| s.rtt_ns).copied()
    }
    /// The offset estimate (`local = motive + offset`, ns).
    pub fn offset_ns(&self) -> Option<i64> {
        self.best().map(|s| s.offset_ns)
    }
    /// The estimate's error bound from the round trip (`rtt_min / 2`, ns; drift not included).
    pub fn bound_ns(&self) -> Option<u64> {
        self.best().map(|s| s.rtt_ns / 2)
    }
    /// Samples held.
    pub fn len(&self) -> usize {
        self.samples.len()
    }
    /// True before the first sample.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{
        encode_echo_response, encode_model_def, encode_server_info, RigidBodyDescription,
        ServerStream,
    };
    use std::net::Ipv4Addr;

    fn info(version: [u8; 4], clock_hz: u64) -> Vec<u8> {
        encode_server_info(&ServerInfo {
            sender: Sender {
                app_name: "Motive".into(),
                app_version: [3, 1, 0, 0],
                natnet_version: version,
            },
            stream: Some(ServerStream {
                clock_hz,
                data_port: 1511,
                multicast: false,
                multicast_group: Ipv4Addr::new(239, 255, 42, 99),
            }),
        })
        .expect("encodes")
    }

    fn cfg(version: Option<NatNetVersion>) -> SessionConfig {
        SessionConfig::new("127.0.0.1:1510".parse().expect("addr"), version, 0)
    }

    fn ids(out: &[Vec<u8>]) -> Vec<u16> {
        out.iter()
            .map(|b| crate::peek_message_id(b).expect("id"))
            .collect()
    }

    const S: u64 = 1_000_000_000;

    #[test]
    fn connect_retries_then_keepalive_modeldef_and_echo() {
        let mut s = Session::new(cfg(None));
        assert_eq!(ids(&s.poll(0)), [message_id::CONNECT]);
        assert!(s.poll(S / 2).is_empty());
        assert_eq!(ids(&s.poll(S)), [message_id::CONNECT]); // retried
        assert_eq!(s.decoder_version(), None);
        assert_eq!(
            s.handle(&info([4, 1, 0, 0], 10_000_000), S + 10),
            Update::ServerInfo
        );
        assert!(s.connected());
        assert_eq!(s.decoder_version(), Some(NatNetVersion::V4_1));
        assert_eq!(s.clock_hz(), 10_000_000);
        assert_eq!(
            ids(&s.poll(S + 20)),
            [message_id::REQUEST_MODELDEF, message_id::ECHOREQUEST]
        );
        let md = encode_model_def(
            &[RigidBodyDescription {
                name: "carrier".into(),
                id: 7,
                parent_id: -1,
                offset: [0.0; 3],
                markers: vec![],
            }],
            NatNetVersion::V4_1,
        )
        .expect("encodes");
        assert_eq!(s.handle(&md, S + 30), Update::ModelDef);
        assert_eq!(s.body_id("carrier"), Some(7));
        assert_eq!(s.body_id("Carrier"), None);
        assert_eq!(ids(&s.poll(2 * S + 10)), [message_id::KEEPALIVE]);
        assert_eq!(
            ids(&s.poll(2 * S + 20)),
            [message_id::ECHOREQUEST],
            "echo every second"
        );
        // silent for 3 s: connect again
        s.heard(2 * S + 20);
        assert_eq!(ids(&s.poll(5 * S + 20)), [message_id::CONNECT]);
        assert!(!s.connected());
        assert_eq!(s.counters().reconnects, 1);
    }

    #[test]
    fn a_configured_version_that_differs_is_reported_and_kept() {
        let mut s = Session::new(cfg(Some(NatNetVersion::V3_0)));
        s.poll(0);
        s.handle(&info([4, 1, 0, 0], 10_000_000), 1);
        assert_eq!(s.counters().version_mismatches, 1);
        assert_eq!(s.server_version(), Some(NatNetVersion::V4_1));
        assert_eq!(s.decoder_version(), Some(NatNetVersion::V3_0));
        // unsupported server version with auto: no decoder
        let mut a = Session::new(cfg(None));
        a.handle(&info([5, 0, 0, 0], 10_000_000), 1);
        assert_eq!(a.counters().version_mismatches, 1);
        assert_eq!(a.decoder_version(), None);
    }

    #[test]
    fn clock_sync_takes_the_shortest_round_trip() {
        let mut c = ClockSync::default();
        // Motive's clock at 1 MHz; local = motive + 5 s; legs of (100 us, 100 us) then (2 ms, 100 us)
        let true_offset = 5 * S as i64;
        let mut add = |t0: u64, up: u64, down: u64| {
            let ts_ns = (t0 + up) as i64 - true_offset;
            c.add(t0, t0 + up + down, (ts_ns / 1000) as u64, 1_000_000)
        };
        add(10 * S, 2_000_000, 100_000).expect("sample");
        add(11 * S, 100_000, 100_000).expect("sample");
        add(12 * S, 100_000, 3_000_000).expect("sample");
        let best = c.best().expect("best");
        assert_eq!(best.rtt_ns, 200_000);
        assert!((c.offset_ns().expect("offset") - true_offset).abs() <= 1_000);
        assert_eq!(c.bound_ns(), Some(100_000));
        assert!(matches!(
            c.add(5, 4, 0, 1_000_000),
            Err(EchoRejected::FromTheFuture { .. })
        ));
        assert!(matches!(
            c.add(0, 2 * MAX_ECHO_RTT_NS, 0, 1_000_000),
            Err(EchoRejected::TooSlow { .. })
        ));
        assert_eq!(c.add(0, 1, 0, 0), Err(EchoRejected::NoClock));
        assert_eq!(c.len(), 3);
    }

    #[test]
    fn echo_responses_feed_the_clock_and_garbage_is_counted() {
        let mut s = Session::new(cfg(None));
        s.handle(&info([3, 0, 0, 0], 1_000_000), 0);
        assert!(matches!(
            s.handle(&encode_echo_response(100, 42), 300),
            Update::Echo(_)
        ));
        assert_eq!(s.clock().offset_ns(), Some(200 - 42_000));
        assert!(matches!(s.handle(&[1, 0, 9], 400), Update::Malformed(_)));
        assert_eq!(s.counters().malformed, 1);
        assert_eq!(s.counters().echoes, 1);
    }
}
