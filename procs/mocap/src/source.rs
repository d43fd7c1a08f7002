//! Where datagrams come from: a live UDP socket or a recorded capture. Both hand out the same
//! thing (a datagram and its receive time on CLOCK_MONOTONIC), so the rest of the pipeline
//! cannot tell them apart. A live datagram's receive time is the kernel's (`SO_TIMESTAMPNS`
//! on both sockets, [`perch_common::recv_stamped`]): when the datagram reached the socket, not
//! when mocap woke up to read it. Neither blocks for more than [`POLL`], so the caller can check for
//! a shutdown between calls.

use crate::capture::{Capture, CaptureError, CaptureStats};
pub use crate::config::ServerPin;
pub use crate::pace::POLL;
use crate::pace::{Due, Event, Pace, Schedule};
use crate::recording::{RecordingError, RecordingSource};
use perch_common::{enable_receive_stamps, now_ns, recv_stamped};
use perch_natnet::{
    self as natnet, message_id, Message, NatNetVersion, ServerInfo, ServerStream, Session,
    SessionConfig, Update, NATNET_COMMAND_PORT, NATNET_DATA_PORT,
};
use socket2::{Domain, Protocol, Socket, Type};
use std::net::{Ipv4Addr, SocketAddr, UdpSocket};
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};

/// Opening or reading a source failed.
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    /// The socket could not be set up.
    #[error("cannot {what} {addr}: {cause}")]
    Socket {
        /// What was attempted.
        what: &'static str,
        /// The address.
        addr: String,
        /// The OS's reason.
        cause: std::io::Error,
    },
    /// The capture could not be read.
    #[error(transparent)]
    Capture(#[from] CaptureError),
    /// The perch recording could not be replayed.
    #[error(transparent)]
    Recording(#[from] RecordingError),
    /// A live source with neither a data socket nor a command channel.
    #[error("a live source needs `listen` or the command channel: nothing could arrive")]
    NothingToListen,
    /// The capture has no frame to replay.
    #[error("{path} holds no NatNet FRAMEOFDATA datagram from or to port {port} ({udp} UDP datagrams in {packets} packets)")]
    NoFrames {
        /// The file.
        path: PathBuf,
        /// The port looked for.
        port: u16,
        /// UDP datagrams in it.
        udp: usize,
        /// Packets in it.
        packets: u64,
    },
}

/// A UDP socket bound to the data port, optionally joined to a multicast group, and/or the
/// NatNet command channel ([`Session`]) on its own socket, where unicast frames arrive.
#[derive(Debug)]
pub struct LiveSource {
    socket: Option<UdpSocket>,
    /// The only sender believed (`None`: anyone, the library's tests only).
    pin: Option<ServerPin>,
    foreign: Foreign,
    /// The multicast group joined on the data socket.
    group: Option<Ipv4Addr>,
    command: Option<Box<CommandClient>>,
    buf: Vec<u8>,
    errors: u64,
}

/// The command socket and its session.
#[derive(Debug)]
struct CommandClient {
    socket: UdpSocket,
    session: Session,
    send_errors: u64,
}

/// Datagrams from a sender other than the pinned server: counted, logged at the 1st, 2nd,
/// 4th, 8th, ... (so a flood costs a log line per doubling, never one per datagram).
#[derive(Debug, Default)]
struct Foreign {
    count: u64,
}

impl Foreign {
    fn note(&mut self, from: SocketAddr, expected: &str, socket: &str) {
        self.count += 1;
        if self.count.is_power_of_two() {
            tracing::warn!(
                %from,
                expected,
                "foreign datagram on the {socket} socket (not the Motive server): dropped ({} so far)",
                self.count
            );
        }
    }
}

impl Drop for CommandClient {
    fn drop(&mut self) {
        if self.session.connected() {
            let _ = self.socket.send_to(
                &natnet::encode_empty(message_id::DISCONNECT),
                self.session.config().server,
            );
        }
    }
}

/// The sender of a datagram, the unspecified address when the OS named none.
fn unknown_or(from: Option<SocketAddr>) -> SocketAddr {
    from.unwrap_or(SocketAddr::from((Ipv4Addr::UNSPECIFIED, 0)))
}

fn would_block(e: &std::io::Error) -> bool {
    matches!(
        e.kind(),
        std::io::ErrorKind::WouldBlock
            | std::io::ErrorKind::TimedOut
            | std::io::ErrorKind::Interrupted
    )
}

impl LiveSource {
    /// Binds `listen` (address reuse on for a multicast port only, so other NatNet clients on
    /// this machine can share it; a unicast port is this source's alone) and joins `multicast` on the interface `interface` when given. The
    /// receive timeout is [`POLL`].
    pub fn bind(
        listen: SocketAddr,
        multicast: Option<(Ipv4Addr, Ipv4Addr)>,
    ) -> Result<Self, SourceError> {
        Ok(Self {
            socket: Some(bind_data(listen, multicast, None)?),
            pin: None,
            foreign: Foreign::default(),
            group: multicast.map(|(g, _)| g),
            command: None,
            buf: vec![0u8; 65536],
            errors: 0,
        })
    }

    /// Binds `listen` as [`LiveSource::bind`] does, believing only `pin`: frames from any
    /// other address are foreign. A multicast group is joined source-specific (IGMPv3, the
    /// kernel drops other hosts' datagrams) when the server is IPv4.
    pub fn bind_pinned(
        listen: SocketAddr,
        multicast: Option<(Ipv4Addr, Ipv4Addr)>,
        pin: ServerPin,
    ) -> Result<Self, SourceError> {
        let source = match pin.ip {
            std::net::IpAddr::V4(ip) => Some(ip),
            std::net::IpAddr::V6(_) => None,
        };
        Ok(Self {
            socket: Some(bind_data(listen, multicast, source)?),
            pin: Some(pin),
            foreign: Foreign::default(),
            group: multicast.map(|(g, _)| g),
            command: None,
            buf: vec![0u8; 65536],
            errors: 0,
        })
    }

    /// Believes only `pin` from now on (the command channel believes its server anyway).
    pub fn pinned(mut self, pin: ServerPin) -> Self {
        self.pin = Some(pin);
        self
    }

    /// The command channel only (`listen = ""`): unicast frames come to the command socket.
    pub fn command_only(session: SessionConfig) -> Result<Self, SourceError> {
        Self {
            socket: None,
            pin: None,
            foreign: Foreign::default(),
            group: None,
            command: None,
            buf: vec![0u8; 65536],
            errors: 0,
        }
        .with_command(session)
    }

    /// Adds the command channel: a UDP socket on an ephemeral port (the unspecified address
    /// of the server's family) that talks to `session.server`. Its first [`LiveSource::poll`]
    /// sends CONNECT.
    pub fn with_command(mut self, session: SessionConfig) -> Result<Self, SourceError> {
        let server = session.server;
        let bind = if server.is_ipv4() {
            "0.0.0.0:0"
        } else {
            "[::]:0"
        };
        let err = |what| {
            move |cause| SourceError::Socket {
                what,
                addr: server.to_string(),
                cause,
            }
        };
        let socket = UdpSocket::bind(bind).map_err(err("bind a command socket for"))?;
        socket
            .set_nonblocking(true)
            .map_err(err("set the command socket non-blocking for"))?;
        let s2 = socket2::SockRef::from(&socket);
        let _ = s2.set_recv_buffer_size(1 << 20);
        // unicast frames arrive here: their kernel receive time, as on the data socket
        let _ = enable_receive_stamps(&socket);
        if let Some(d) = &self.socket {
            d.set_nonblocking(true)
                .map_err(err("set the data socket non-blocking for"))?;
        }
        self.command = Some(Box::new(CommandClient {
            socket,
            session: Session::new(session),
            send_errors: 0,
        }));
        Ok(self)
    }

    /// The bound data address (the port, when `listen` asked for port 0).
    pub fn local_addr(&self) -> Option<SocketAddr> {
        self.socket.as_ref()?.local_addr().ok()
    }

    /// The command socket's address (where unicast frames arrive).
    pub fn command_addr(&self) -> Option<SocketAddr> {
        self.command.as_ref()?.socket.local_addr().ok()
    }

    /// The command session, when there is a command channel.
    pub fn session(&self) -> Option<&Session> {
        self.command.as_ref().map(|c| &c.session)
    }

    /// The command session, mutable (to ask for MODELDEF again).
    pub fn session_mut(&mut self) -> Option<&mut Session> {
        self.command.as_mut().map(|c| &mut c.session)
    }

    /// Datagrams from another sender than the server, on either socket (dropped).
    pub fn foreign(&self) -> u64 {
        self.foreign.count
    }

    /// True when `from` may send frames to the data socket.
    fn believed(&self, from: SocketAddr) -> bool {
        match (&self.pin, &self.command) {
            (Some(p), _) => from == p.data_addr() || self.is_command_server(from),
            (None, Some(c)) => from.ip() == c.session.config().server.ip(),
            (None, None) => true,
        }
    }

    /// [`Self::believed`] of a sender `recvmsg` may not name (never believed then).
    fn believed_opt(&self, from: Option<SocketAddr>) -> bool {
        from.is_some_and(|f| self.believed(f))
    }

    fn is_command_server(&self, from: SocketAddr) -> bool {
        self.command
            .as_ref()
            .is_some_and(|c| c.session.config().server == from)
    }

    fn expected(&self) -> String {
        match (&self.pin, &self.command) {
            (Some(p), Some(c)) => format!("{} or {}", p.data_addr(), c.session.config().server),
            (Some(p), None) => p.data_addr().to_string(),
            (None, Some(c)) => c.session.config().server.to_string(),
            (None, None) => "anyone".into(),
        }
    }

    /// Receive errors other than timeouts so far (logged, never fatal).
    pub fn errors(&self) -> u64 {
        self.errors
    }

    fn count_error(&mut self, e: &std::io::Error) {
        self.errors += 1;
        if self.errors.is_power_of_two() {
            tracing::warn!(
                "receive failed ({} times so far), going on: {e}",
                self.errors
            );
        }
    }

    /// Waits up to [`POLL`] for a frame datagram (with a command channel: sends what the
    /// session has due, and hands the server's other messages to the session meanwhile).
    pub fn poll(&mut self) -> Event<'_> {
        if self.command.is_none() {
            let Some(socket) = &self.socket else {
                return Event::End;
            };
            return match recv_stamped(socket, &mut self.buf, 0) {
                Ok(d) if !self.believed_opt(d.from) => {
                    let expected = self.expected();
                    self.foreign.note(unknown_or(d.from), &expected, "data");
                    Event::Idle
                }
                Ok(d) => Event::Datagram {
                    bytes: &self.buf[..d.len],
                    receive_ns: d.receive_ns(),
                },
                Err(e) if would_block(&e) => Event::Idle,
                Err(e) => {
                    self.count_error(&e);
                    Event::Idle
                }
            };
        }
        match self.poll_command() {
            Some((n, receive_ns)) => Event::Datagram {
                bytes: &self.buf[..n],
                receive_ns,
            },
            None => Event::Idle,
        }
    }

    /// The command-channel poll: the length of a frame datagram in `buf`, or `None` after
    /// [`POLL`] or as soon as the session learnt something (SERVERINFO, MODELDEF, an echo).
    fn poll_command(&mut self) -> Option<(usize, u64)> {
        let deadline = now_ns() + POLL.as_nanos() as u64;
        loop {
            let now = now_ns();
            let c = self.command.as_mut()?;
            for b in c.session.poll(now) {
                if let Err(e) = c.socket.send_to(&b, c.session.config().server) {
                    c.send_errors += 1;
                    if c.send_errors.is_power_of_two() {
                        tracing::warn!(
                            server = %c.session.config().server,
                            "command send failed ({} times so far), going on: {e}",
                            c.send_errors
                        );
                    }
                }
            }
            if now >= deadline {
                return None;
            }
            let wait_ns = deadline.min(c.session.next_due_ns()).saturating_sub(now);
            let mut fds = Vec::with_capacity(2);
            if let Some(d) = &self.socket {
                fds.push(libc::pollfd {
                    fd: d.as_raw_fd(),
                    events: libc::POLLIN,
                    revents: 0,
                });
            }
            fds.push(libc::pollfd {
                fd: c.socket.as_raw_fd(),
                events: libc::POLLIN,
                revents: 0,
            });
            let ms = wait_ns.div_ceil(1_000_000).min(i32::MAX as u64) as i32;
            // SAFETY: `fds` is a valid array of `fds.len()` pollfd that outlives the call.
            let r = unsafe { libc::poll(fds.as_mut_ptr(), fds.len() as libc::nfds_t, ms) };
            if r <= 0 {
                continue; // timeout or EINTR: sends due, deadline
            }
            // the data socket first (frames), then the command socket
            if let Some(d) = &self.socket {
                match recv_stamped(d, &mut self.buf, 0) {
                    Ok(d) if !self.believed_opt(d.from) => {
                        let expected = self.expected();
                        self.foreign.note(unknown_or(d.from), &expected, "data");
                        continue;
                    }
                    Ok(d) => return Some((d.len, d.receive_ns())),
                    Err(e) if would_block(&e) => {}
                    Err(e) => self.count_error(&e),
                }
            }
            let c = self.command.as_mut()?;
            match recv_stamped(&c.socket, &mut self.buf, 0) {
                Ok(d) => {
                    let (n, from, receive_ns) = (d.len, unknown_or(d.from), d.receive_ns());
                    let server = c.session.config().server;
                    // frames may come from the server's data port (the arena's, Motive's
                    // 1511): pinned, exactly that address; unpinned, the server's host
                    let is_frame =
                        natnet::peek_message_id(&self.buf[..n]) == Some(message_id::FRAMEOFDATA);
                    let frame_from_server = is_frame
                        && match &self.pin {
                            Some(p) => from == p.data_addr(),
                            None => from.ip() == server.ip(),
                        };
                    if from != server && !frame_from_server {
                        let expected = self.expected();
                        self.foreign.note(from, &expected, "command");
                        continue;
                    }
                    let Some(c) = self.command.as_mut() else {
                        return None;
                    };
                    let bytes = &self.buf[..n];
                    if natnet::peek_message_id(bytes) == Some(message_id::FRAMEOFDATA) {
                        c.session.heard(receive_ns);
                        return Some((n, receive_ns));
                    }
                    match c.session.handle(bytes, receive_ns) {
                        Update::Malformed(e) => {
                            tracing::warn!("malformed datagram from the server ({n} bytes): {e}");
                        }
                        Update::ServerInfo => {
                            let stream = c.session.server_info().and_then(|i| i.stream.as_ref());
                            let port = self
                                .socket
                                .as_ref()
                                .and_then(|d| d.local_addr().ok())
                                .map(|a| a.port());
                            if let Some(why) =
                                stream.and_then(|s| stream_mismatch(s, self.group, port))
                            {
                                tracing::warn!("{why}");
                            }
                            return None;
                        }
                        // the caller applies what the session learnt before the next frame
                        Update::ModelDef | Update::Echo(_) => return None,
                        Update::EchoRejected(_) | Update::Ignored(_) => {}
                    }
                }
                Err(e) if would_block(&e) => {}
                Err(e) => self.count_error(&e),
            }
        }
    }
}

/// What is wrong between how the server says it streams (SERVERINFO) and how this source
/// listens (`group`: the multicast group joined; `port`: the data socket's port), `None` when
/// they agree: Motive multicasting to a group or port not joined, or streaming unicast while
/// only a multicast group is joined, means no frame will arrive.
pub fn stream_mismatch(
    stream: &ServerStream,
    group: Option<Ipv4Addr>,
    port: Option<u16>,
) -> Option<String> {
    match (stream.multicast, group) {
        (true, Some(g)) if g != stream.multicast_group || port != Some(stream.data_port) => {
            Some(format!(
                "Motive multicasts to {}:{} (SERVERINFO) but mocap joined {g} on port {}: set \
                 multicast_group and listen to match, or no frame will arrive",
                stream.multicast_group,
                stream.data_port,
                port.map_or("-".into(), |p| p.to_string())
            ))
        }
        (true, None) if port != Some(stream.data_port) => Some(format!(
            "Motive multicasts to {}:{} (SERVERINFO) but mocap joined no multicast group: set \
             multicast_group = \"{}\" and listen = \"0.0.0.0:{}\", or no frame will arrive",
            stream.multicast_group, stream.data_port, stream.multicast_group, stream.data_port
        )),
        (false, Some(g)) => Some(format!(
            "Motive streams unicast (SERVERINFO) but mocap joined the multicast group {g}: the \
             frames come to the command socket; multicast_group can be \"\""
        )),
        _ => None,
    }
}

fn bind_data(
    listen: SocketAddr,
    multicast: Option<(Ipv4Addr, Ipv4Addr)>,
    source: Option<Ipv4Addr>,
) -> Result<UdpSocket, SourceError> {
    let err = |what, addr: String| move |cause| SourceError::Socket { what, addr, cause };
    let socket = Socket::new(
        Domain::for_address(listen),
        Type::DGRAM,
        Some(Protocol::UDP),
    )
    .map_err(err("create a UDP socket for", listen.to_string()))?;
    // address reuse only to share a multicast port with other NatNet clients: on a unicast
    // port a second listener (SO_REUSEADDR) would take the frames of the first
    if multicast.is_some() {
        socket
            .set_reuse_address(true)
            .map_err(err("set SO_REUSEADDR on", listen.to_string()))?;
    }
    // a burst of big frames must not overflow the default buffer; best effort
    let _ = socket.set_recv_buffer_size(1 << 20);
    socket
        .bind(&listen.into())
        .map_err(err("bind", listen.to_string()))?;
    match (multicast, source) {
        (Some((group, iface)), Some(src)) => {
            socket.join_ssm_v4(&src, &group, &iface).map_err(err(
                "join the multicast group (source-specific, from the server)",
                format!("{group} from {src} on {iface}"),
            ))?
        }
        (Some((group, iface)), None) => socket.join_multicast_v4(&group, &iface).map_err(err(
            "join the multicast group",
            format!("{group} on {iface}"),
        ))?,
        (None, _) => {}
    }
    socket
        .set_read_timeout(Some(POLL))
        .map_err(err("set the receive timeout on", listen.to_string()))?;
    // each frame's receive time is the kernel's (when it queued the datagram), not mocap's
    // wake-up: best effort, without it the time of the read is taken
    let _ = enable_receive_stamps(&socket);
    Ok(socket.into())
}

/// One datagram to replay.
#[derive(Debug, Clone)]
struct Recorded {
    payload: Vec<u8>,
}

/// Replays the NatNet frames of a pcap or pcapng capture.
#[derive(Debug)]
pub struct ReplaySource {
    path: PathBuf,
    frames: Vec<Recorded>,
    server_info: Option<ServerInfo>,
    stats: CaptureStats,
    schedule: Schedule,
}

impl ReplaySource {
    /// Loads `path`: keeps the IPv4/UDP payloads from or to port 1511 whose NatNet message id
    /// is 7 (FRAMEOFDATA), in file order, and the first SERVERINFO found on port 1510 (to
    /// learn the capture's clock). `version` decodes that SERVERINFO only.
    pub fn open(
        path: impl AsRef<Path>,
        pace: Pace,
        looping: bool,
        version: NatNetVersion,
    ) -> Result<Self, SourceError> {
        let path = path.as_ref().to_path_buf();
        let capture = Capture::read(&path)?;
        let mut frames = Vec::new();
        let mut times = Vec::new();
        for d in capture.on_port(NATNET_DATA_PORT) {
            if natnet::peek_message_id(&d.payload) != Some(message_id::FRAMEOFDATA) {
                continue;
            }
            times.push(d.ts_ns);
            frames.push(Recorded {
                payload: d.payload.clone(),
            });
        }
        if frames.is_empty() {
            return Err(SourceError::NoFrames {
                path,
                port: NATNET_DATA_PORT,
                udp: capture.datagrams.len(),
                packets: capture.stats.packets,
            });
        }
        let server_info = capture
            .on_port(NATNET_COMMAND_PORT)
            .filter(|d| natnet::peek_message_id(&d.payload) == Some(message_id::SERVERINFO))
            .find_map(|d| match natnet::decode(&d.payload, version) {
                Ok(Message::ServerInfo(s)) => Some(s),
                _ => None,
            });
        Ok(Self {
            path,
            frames,
            server_info,
            stats: capture.stats,
            schedule: Schedule::new(times, pace, looping),
        })
    }

    /// The capture file.
    pub fn path(&self) -> &Path {
        &self.path
    }
    /// Frames in the capture.
    pub fn len(&self) -> usize {
        self.frames.len()
    }
    /// True when the capture holds no frame (never, once opened).
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }
    /// The capture's duration from its first to its last frame, ns.
    pub fn span_ns(&self) -> u64 {
        self.schedule.span_ns()
    }
    /// The SERVERINFO found in the capture, if any.
    pub fn server_info(&self) -> Option<&ServerInfo> {
        self.server_info.as_ref()
    }
    /// What the capture held besides UDP.
    pub fn capture_stats(&self) -> CaptureStats {
        self.stats
    }
    /// Completed passes over the capture.
    pub fn loops(&self) -> u64 {
        self.schedule.loops()
    }

    /// The next frame, once its time has come (at most [`POLL`] of sleep per call).
    pub fn poll(&mut self) -> Event<'_> {
        match self.schedule.poll() {
            Due::End => Event::End,
            Due::Idle => Event::Idle,
            Due::Item(i) => Event::Datagram {
                bytes: &self.frames[i].payload,
                receive_ns: now_ns(),
            },
        }
    }
}

/// A live or replay source behind one interface.
#[derive(Debug)]
pub enum Source {
    /// UDP from Motive or a sender.
    Live(LiveSource),
    /// A recorded capture.
    Replay(ReplaySource),
    /// A perch recording's `mocap/frame` channel.
    Recording(RecordingSource),
}

impl Source {
    /// The command session of a live source with a command channel.
    pub fn session(&self) -> Option<&Session> {
        match self {
            Source::Live(s) => s.session(),
            Source::Replay(_) | Source::Recording(_) => None,
        }
    }
    /// The same, mutable.
    pub fn session_mut(&mut self) -> Option<&mut Session> {
        match self {
            Source::Live(s) => s.session_mut(),
            Source::Replay(_) | Source::Recording(_) => None,
        }
    }
    /// Datagrams dropped because they were not from the Motive server (0 for a replay).
    pub fn foreign(&self) -> u64 {
        match self {
            Source::Live(s) => s.foreign(),
            Source::Replay(_) | Source::Recording(_) => 0,
        }
    }
    /// The next datagram, [`Event::Idle`] after [`POLL`] without one, or [`Event::End`].
    pub fn poll(&mut self) -> Event<'_> {
        match self {
            Source::Live(s) => s.poll(),
            Source::Replay(s) => s.poll(),
            Source::Recording(s) => s.poll(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stream(multicast: bool) -> ServerStream {
        ServerStream {
            clock_hz: 10_000_000,
            data_port: 1511,
            multicast,
            multicast_group: Ipv4Addr::new(239, 255, 42, 99),
        }
    }

    #[test]
    fn a_stream_that_cannot_reach_this_source_is_reported() {
        let g = Ipv4Addr::new(239, 255, 42, 99);
        assert_eq!(stream_mismatch(&stream(true), Some(g), Some(1511)), None);
        assert_eq!(stream_mismatch(&stream(false), None, None), None);
        assert_eq!(stream_mismatch(&stream(false), None, Some(15511)), None);
        let other = Ipv4Addr::new(239, 1, 1, 1);
        let e = stream_mismatch(&stream(true), Some(other), Some(1511)).expect("group");
        assert!(
            e.contains("239.255.42.99:1511") && e.contains("239.1.1.1"),
            "{e}"
        );
        assert!(stream_mismatch(&stream(true), Some(g), Some(1600)).is_some());
        let e = stream_mismatch(&stream(true), None, None).expect("no group");
        assert!(e.contains("multicast_group = \"239.255.42.99\""), "{e}");
        // a plain listener on the data port gets multicast only by joining; on the port alone
        // (a sender that unicasts to it) nothing is said
        assert_eq!(stream_mismatch(&stream(true), None, Some(1511)), None);
        assert!(stream_mismatch(&stream(false), Some(g), Some(1511)).is_some());
    }
}
