//! `perch-natnet-sim`: a NatNet 3.0 sender of two moving rigid bodies, streamed in Motive's
//! Y-up frame like Motive does, a stand-in for the arena until the simulated one lands.
//!
//! The motion (NED, `t` seconds since start, `w = 2 pi / sway_period_s`):
//! - target: `target_ned + sway_m * (sin(w t), sin(w t) cos(w t), 0.25 sin(2 w t))`, a slow
//!   figure-of-eight with a little heave, level, heading 0;
//! - follower: the target's position `+ follower_drift_m * (sin(w t / 2), cos(w t / 2) - 1, 0)`
//!   and `follower_above_m` higher (more negative down), heading `0.1 sin(w t / 2)` rad.
//!
//! Camera ticks come from CLOCK_MONOTONIC at `clock_hz`: transmit = now, data received 1 ms
//! and mid-exposure 2 ms before it, so a receiver on this machine computes a 2 ms age. Frame
//! numbers are the timer's deadline over its period (mod 2^31), a camera-frame count on
//! CLOCK_MONOTONIC: a restarted sender goes on counting up, and skipped ticks are gaps.
//!
//! With `command_listen` set it is also a small Motive on a command port ([`SimCommand`]):
//! CONNECT -> SERVERINFO (NatNet 3.0), REQUEST_MODELDEF -> MODELDEF (the bodies' names),
//! ECHOREQUEST -> ECHORESPONSE (its clock = CLOCK_MONOTONIC at `clock_hz`, stamped on
//! arrival: the port has its own thread), KEEPALIVE; frames go to `dest` and to every client
//! heard within [`SIM_CLIENT_TIMEOUT_NS`].

use crate::config::SimConfig;
use perch_common::{now_ns, PeriodicTimer, Shutdown};
use perch_natnet::{
    decode, encode_echo_response, encode_frame, encode_model_def, encode_server_info, message_id,
    position_from_ned, quat_from_ned, CameraTicks, EncodeError, FrameOfData, Message,
    NatNetVersion, RigidBody, RigidBodyDescription, Sender, ServerInfo, ServerStream, UpAxis,
};
use std::f64::consts::PI;
use std::net::{Ipv4Addr, SocketAddr, UdpSocket};
use std::time::Duration;

/// The camera mid-exposure precedes the transmit stamp by this (ns).
pub const SIM_AGE_NS: u64 = 2_000_000;

/// A pose in NED: position (m) and quaternion `[w, x, y, z]`.
pub type NedPose = ([f64; 3], [f64; 4]);

/// The two bodies' NED poses at `t_s` seconds: `[target, follower]`.
pub fn scene(cfg: &SimConfig, t_s: f64) -> [NedPose; 2] {
    let w = 2.0 * PI / cfg.sway_period_s;
    let s = (w * t_s).sin();
    let c = (w * t_s).cos();
    let t = cfg.target_ned;
    let target = [
        t[0] + cfg.sway_m * s,
        t[1] + cfg.sway_m * s * c,
        t[2] + cfg.sway_m * 0.25 * (2.0 * w * t_s).sin(),
    ];
    let half = 0.5 * w * t_s;
    let follower = [
        target[0] + cfg.follower_drift_m * half.sin(),
        target[1] + cfg.follower_drift_m * (half.cos() - 1.0),
        target[2] - cfg.follower_above_m,
    ];
    let yaw = 0.1 * half.sin();
    let q_follower = [(yaw / 2.0).cos(), 0.0, 0.0, (yaw / 2.0).sin()];
    [(target, [1.0, 0.0, 0.0, 0.0]), (follower, q_follower)]
}

/// Camera ticks for a frame sent at `now_ns` with a clock of `clock_hz`.
pub fn ticks_at(now_ns: u64, clock_hz: u64) -> CameraTicks {
    let to_ticks = |ns: u64| (ns as u128 * clock_hz as u128 / 1_000_000_000) as u64;
    let transmit = to_ticks(now_ns);
    CameraTicks {
        mid_exposure: transmit.saturating_sub(to_ticks(SIM_AGE_NS)),
        data_received: transmit.saturating_sub(to_ticks(SIM_AGE_NS / 2)),
        transmit,
    }
}

/// The frame Motive would send: both bodies in Y-up, tracked, with ticks at `now_ns`.
pub fn sim_frame(cfg: &SimConfig, frame_number: i32, t_s: f64, now_ns: u64) -> FrameOfData {
    let poses = scene(cfg, t_s);
    let mut f = FrameOfData::empty(frame_number);
    for (id, (p, q)) in [cfg.target_body_id, cfg.follower_body_id]
        .into_iter()
        .zip(poses)
    {
        f.rigid_bodies.push(RigidBody {
            id,
            position: position_from_ned(p, UpAxis::Y).map(|v| v as f32),
            orientation: quat_from_ned(q, UpAxis::Y).map(|v| v as f32),
            markers: Vec::new(),
            mean_error: 0.0002,
            params: Some(1),
        });
    }
    f.timestamp = Some(t_s);
    f.ticks = Some(ticks_at(now_ns, cfg.clock_hz));
    f.params = Some(0);
    f
}

/// Sending failed in a way that stops the sender.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The socket could not be created.
    #[error("cannot open a UDP socket to send to {dest}: {cause}")]
    Socket {
        /// The destination.
        dest: String,
        /// The OS's reason.
        cause: std::io::Error,
    },
    /// A frame could not be encoded.
    #[error(transparent)]
    Encode(#[from] EncodeError),
}

/// What a run of the sender did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SimSummary {
    /// Frames sent.
    pub sent: u64,
    /// Sends that failed (e.g. nothing listens on loopback yet): logged, not fatal.
    pub send_errors: u64,
    /// Timer ticks skipped after a stall.
    pub skipped: u64,
    /// Command datagrams answered (CONNECT, REQUEST_MODELDEF, ECHOREQUEST).
    pub commands: u64,
    /// Frames sent to connected (unicast) clients.
    pub client_frames: u64,
}

/// A unicast client that has not sent CONNECT or KEEPALIVE for this long is dropped (ns).
pub const SIM_CLIENT_TIMEOUT_NS: u64 = 3_000_000_000;

/// The command port of the sender, a small Motive: CONNECT -> SERVERINFO (NatNet 3.0, the
/// sender's clock, data port = `dest`'s), REQUEST_MODELDEF -> MODELDEF (the two bodies'
/// names and ids), ECHOREQUEST -> ECHORESPONSE (the sender's clock, CLOCK_MONOTONIC at
/// `clock_hz`), KEEPALIVE keeps a client; DISCONNECT drops it. Connected clients get every
/// frame on the address they sent CONNECT from, as Motive does in unicast.
#[derive(Debug)]
pub struct SimCommand {
    socket: UdpSocket,
    clients: Vec<(SocketAddr, u64)>,
    server_info: Vec<u8>,
    model_def: Vec<u8>,
    clock_hz: u64,
    buf: Vec<u8>,
}

impl SimCommand {
    /// Binds `cfg.command_listen` (non-blocking).
    pub fn bind(cfg: &SimConfig, listen: SocketAddr) -> Result<Self, SimError> {
        let err = |cause| SimError::Socket {
            dest: format!("command port {listen}"),
            cause,
        };
        let socket = UdpSocket::bind(listen).map_err(err)?;
        socket.set_nonblocking(true).map_err(err)?;
        let server_info = encode_server_info(&ServerInfo {
            sender: Sender {
                app_name: "perch-natnet-sim".into(),
                app_version: [0, 1, 0, 0],
                natnet_version: [3, 0, 0, 0],
            },
            stream: Some(ServerStream {
                clock_hz: cfg.clock_hz,
                data_port: cfg.dest.port(),
                multicast: false,
                multicast_group: Ipv4Addr::new(239, 255, 42, 99),
            }),
        })?;
        let bodies: Vec<RigidBodyDescription> = [cfg.target_body_id, cfg.follower_body_id]
            .into_iter()
            .zip(&cfg.body_names)
            .map(|(id, name)| RigidBodyDescription {
                name: name.clone(),
                id,
                parent_id: -1,
                offset: [0.0; 3],
                markers: Vec::new(),
            })
            .collect();
        let model_def = encode_model_def(&bodies, NatNetVersion::V3_0)?;
        Ok(Self {
            socket,
            clients: Vec::new(),
            server_info,
            model_def,
            clock_hz: cfg.clock_hz,
            buf: vec![0u8; 2048],
        })
    }
    /// The bound address.
    pub fn local_addr(&self) -> Option<SocketAddr> {
        self.socket.local_addr().ok()
    }
    /// Answers every command waiting; returns how many were answered.
    pub fn serve(&mut self, now: u64) -> u64 {
        let mut answered = 0;
        while let Ok((n, from)) = self.socket.recv_from(&mut self.buf) {
            let reply = match decode(&self.buf[..n], NatNetVersion::V3_0) {
                Ok(Message::Connect(_)) => {
                    match self.clients.iter_mut().find(|c| c.0 == from) {
                        Some(c) => c.1 = now,
                        None => {
                            tracing::info!(%from, "NatNet client connected");
                            self.clients.push((from, now));
                        }
                    }
                    Some(self.server_info.clone())
                }
                Ok(Message::RequestModelDef) => Some(self.model_def.clone()),
                Ok(Message::EchoRequest { stamp }) => Some(encode_echo_response(
                    stamp,
                    (now_ns() as u128 * self.clock_hz as u128 / 1_000_000_000) as u64,
                )),
                Ok(Message::Other { id, .. }) if id == message_id::KEEPALIVE => {
                    for c in self.clients.iter_mut().filter(|c| c.0 == from) {
                        c.1 = now;
                    }
                    None
                }
                Ok(Message::Other { id, .. }) if id == message_id::DISCONNECT => {
                    self.clients.retain(|c| c.0 != from);
                    None
                }
                Ok(_) => None,
                Err(e) => {
                    tracing::debug!(%from, "undecodable command: {e}");
                    None
                }
            };
            if let Some(r) = reply {
                answered += 1;
                let _ = self.socket.send_to(&r, from);
            }
        }
        let before = self.clients.len();
        self.clients
            .retain(|c| now.saturating_sub(c.1) < SIM_CLIENT_TIMEOUT_NS);
        if self.clients.len() < before {
            tracing::info!("a NatNet client timed out (no KEEPALIVE)");
        }
        answered
    }
    /// Sends `frame` to every connected client; returns how many got it.
    pub fn stream(&self, frame: &[u8]) -> u64 {
        self.clients
            .iter()
            .filter(|c| self.socket.send_to(frame, c.0).is_ok())
            .count() as u64
    }
    /// The connected clients.
    pub fn clients(&self) -> usize {
        self.clients.len()
    }
}

/// Streams frames to `cfg.dest` at `cfg.rate_hz` on an absolute-deadline timer until
/// `shutdown` (or `max_frames`, when given).
pub fn run_sim(
    cfg: &SimConfig,
    shutdown: &Shutdown,
    max_frames: Option<u64>,
) -> Result<SimSummary, SimError> {
    let bind = if cfg.dest.is_ipv4() {
        SocketAddr::from((Ipv4Addr::UNSPECIFIED, cfg.data_port))
    } else {
        SocketAddr::from((std::net::Ipv6Addr::UNSPECIFIED, cfg.data_port))
    };
    let socket = UdpSocket::bind(bind).map_err(|cause| SimError::Socket {
        dest: cfg.dest.to_string(),
        cause,
    })?;
    // the command port on its own thread, so echo requests are stamped on arrival (not at
    // the next frame tick): it blocks in poll(2) on the socket, no spinning
    let command = match cfg.command_listen {
        Some(l) => {
            let c = SimCommand::bind(cfg, l)?;
            tracing::info!(command = ?c.local_addr(), "answering NatNet commands");
            Some(std::sync::Arc::new(std::sync::Mutex::new(c)))
        }
        None => None,
    };
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let served = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
    let server_thread = command.as_ref().map(|c| {
        let (c, stop, served) = (c.clone(), stop.clone(), served.clone());
        std::thread::spawn(move || {
            use std::os::fd::AsRawFd;
            let fd = c.lock().map(|g| g.socket.as_raw_fd()).unwrap_or(-1);
            while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                let mut p = libc::pollfd {
                    fd,
                    events: libc::POLLIN,
                    revents: 0,
                };
                // SAFETY: one valid pollfd for the duration of the call.
                let r = unsafe { libc::poll(&mut p, 1, 100) };
                if let Ok(mut g) = c.lock() {
                    // also on timeout, to drop clients that went silent
                    let n = g.serve(now_ns());
                    if r > 0 {
                        served.fetch_add(n, std::sync::atomic::Ordering::Relaxed);
                    }
                }
            }
        })
    });
    let period = Duration::from_secs_f64(1.0 / cfg.rate_hz);
    let mut timer = PeriodicTimer::new(period);
    let start = now_ns();
    let mut summary = SimSummary::default();
    tracing::info!(
        dest = %cfg.dest,
        rate_hz = cfg.rate_hz,
        "streaming NatNet 3.0 frames of rigid bodies {} (target) and {} (follower)",
        cfg.target_body_id,
        cfg.follower_body_id
    );
    while !shutdown.requested() && max_frames.is_none_or(|m| summary.sent + summary.send_errors < m)
    {
        let tick = timer.wait();
        summary.skipped += tick.skipped;
        // frame numbers count camera frames on the monotonic clock
        let frame_number = ((tick.deadline_ns / timer.period_ns()) % (i32::MAX as u64)) as i32;
        let now = now_ns();
        // the scene at the frame's mid-exposure (its ticks say now - SIM_AGE_NS), so poses
        // and ticks agree even when this thread wakes late (a loaded host), as Motive's do
        let t_s = now.saturating_sub(SIM_AGE_NS).saturating_sub(start) as f64 * 1e-9;
        let bytes = encode_frame(&sim_frame(cfg, frame_number, t_s, now), NatNetVersion::V3_0)?;
        if let Some(c) = &command {
            if let Ok(g) = c.lock() {
                summary.client_frames += g.stream(&bytes);
            }
        }
        match socket.send_to(&bytes, cfg.dest) {
            Ok(_) => summary.sent += 1,
            Err(e) => {
                summary.send_errors += 1;
                if summary.send_errors.is_power_of_two() {
                    tracing::warn!(
                        "send to {} failed ({} times so far), going on: {e}",
                        cfg.dest,
                        summary.send_errors
                    );
                }
            }
        }
    }
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    if let Some(t) = server_thread {
        let _ = t.join();
    }
    summary.commands = served.load(std::sync::atomic::Ordering::Relaxed);
    tracing::info!(
        sent = summary.sent,
        send_errors = summary.send_errors,
        commands = summary.commands,
        client_frames = summary.client_frames,
        skipped = summary.skipped,
        "sender stopped"
    );
    Ok(summary)
}

#[cfg(test)]
#[allow(clippy::float_cmp, clippy::needless_range_loop)] // exact: the maps only permute and negate
mod tests {
    use super::*;
    use crate::convert::FrameMapper;
    use perch_natnet::decode_frame;

    fn cfg() -> SimConfig {
        SimConfig {
            dest: "127.0.0.1:9".parse().expect("addr"),
            rate_hz: 100.0,
            clock_hz: 10_000_000,
            target_body_id: 1,
            follower_body_id: 2,
            target_ned: [0.5, -0.25, -1.5],
            sway_m: 0.02,
            sway_period_s: 4.0,
            follower_above_m: 1.5,
            follower_drift_m: 0.05,
            command_listen: None,
            data_port: 0,
            body_names: ["target".into(), "follower".into()],
            rt: Default::default(),
        }
    }

    #[test]
    fn scene_keeps_the_follower_above_the_target() {
        let c = cfg();
        for i in 0..400 {
            let [(t, _), (f, _)] = scene(&c, i as f64 * 0.01);
            // z_r = D_t - D_f = follower_above_m
            assert!((t[2] - f[2] - 1.5).abs() < 1e-12);
            let d = ((t[0] - c.target_ned[0]).powi(2) + (t[1] - c.target_ned[1]).powi(2)).sqrt();
            assert!(d <= c.sway_m + 1e-12);
        }
    }

    #[test]
    fn frames_decode_back_to_the_scene_in_ned() {
        let c = cfg();
        let now = 5_000_000_000;
        let bytes =
            encode_frame(&sim_frame(&c, 42, 1.3, now), NatNetVersion::V3_0).expect("encode");
        let f = decode_frame(&bytes, NatNetVersion::V3_0).expect("decode");
        let mut m = FrameMapper::new(1, 2, UpAxis::Y, c.clock_hz);
        let out = m.map(&f, now + 100_000);
        assert_eq!(out.frame_number, 42);
        // 2 ms of age from the ticks
        assert!((now + 100_000 - out.capture_ns).abs_diff(SIM_AGE_NS) <= 200);
        let expect = scene(&c, 1.3);
        for (i, (p, q)) in expect.iter().enumerate() {
            let b = out.bodies[i];
            assert!(b.is_valid());
            for k in 0..3 {
                assert!((b.position[k] - p[k]).abs() < 1e-6, "{i} {k}");
            }
            for k in 0..4 {
                assert!((b.quat_wxyz[k] - q[k]).abs() < 1e-6, "{i} {k}");
            }
        }
    }
}
