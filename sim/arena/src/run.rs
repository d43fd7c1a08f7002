//! The `perch-arena` process: the arena paced in real time on absolute deadlines, MAVLink per
//! vehicle over UDP (udpin-like), NatNet frames to `natnet_dest`, the CONNECTed clients
//! (unicast) or the multicast group, ground truth on iceoryx2.

use crate::arena::Arena;
use crate::config::ArenaConfig;
use crate::natnet;
use crate::wire::MavWire;
use perch_common::{now_ns, Figures, PerchNode, PeriodicTimer, Shutdown, StatsOutlet};
use perch_ipc::{ArenaFault, ArenaTruth, FaultSpec, Topic, VEHICLES};
use std::collections::VecDeque;
use std::net::{SocketAddr, UdpSocket};
use std::time::Duration;

/// The process's name (node and stats service).
pub const PROCESS: &str = "arena";

/// The process could not start or had to stop.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The configuration is not usable.
    #[error(transparent)]
    Config(#[from] crate::config::ArenaConfigError),
    /// A socket could not be opened.
    #[error("cannot bind UDP {addr} ({what}): {cause}")]
    Bind {
        /// The address.
        addr: String,
        /// What it is for.
        what: String,
        /// The OS's reason.
        cause: std::io::Error,
    },
    /// Its node or a service.
    #[error(transparent)]
    Ipc(#[from] perch_common::IpcError),
}
perch_common::wraps_ipc_error!(RunError::Ipc);

/// What a run did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RunSummary {
    /// Simulated time at the end, ns.
    pub sim_ns: u64,
    /// NatNet frames sent.
    pub frames_sent: u64,
    /// MAVLink datagrams received / sent, both vehicles.
    pub mav_in: u64,
    /// Datagrams sent to the ground station.
    pub mav_out: u64,
    /// Datagrams lost by the network model.
    pub lost: u64,
    /// Undecodable MAVLink frames.
    pub undecodable: u64,
}

/// The most unicast NatNet clients the arena streams to at once.
const MAX_NATNET_CLIENTS: usize = 8;

fn bind(addr: &str, what: &str) -> Result<UdpSocket, RunError> {
    let err = |cause| RunError::Bind {
        addr: addr.into(),
        what: what.into(),
        cause,
    };
    let s = UdpSocket::bind(addr).map_err(err)?;
    s.set_nonblocking(true).map_err(err)?;
    Ok(s)
}

/// The socket NatNet frames leave from: `port` (0: an ephemeral one) of `dest`'s family; with
/// `multicast`, IPv4, multicast sent on its interface (IP_MULTICAST_IF), TTL 1 (the lab's
/// subnet), looped back to this machine's listeners.
fn natnet_data_socket(
    dest: Option<SocketAddr>,
    multicast: Option<(std::net::SocketAddrV4, std::net::Ipv4Addr)>,
    port: u16,
) -> Result<UdpSocket, RunError> {
    let v6 = multicast.is_none() && dest.is_some_and(|d| d.is_ipv6());
    let data = bind(
        &if v6 {
            format!("[::]:{port}")
        } else {
            format!("0.0.0.0:{port}")
        },
        "NatNet data",
    )?;
    if let Some((group, iface)) = multicast {
        let err = |cause| RunError::Bind {
            addr: format!("{group} via {iface}"),
            what: "NatNet multicast".into(),
            cause,
        };
        let s = socket2::SockRef::from(&data);
        s.set_multicast_if_v4(&iface).map_err(err)?;
        s.set_multicast_ttl_v4(1).map_err(err)?;
        s.set_multicast_loop_v4(true).map_err(err)?;
    }
    Ok(data)
}

/// Runs the arena until `shutdown` (or `max_sim_s` of simulated time).
pub fn run(
    cfg: &ArenaConfig,
    ns: &str,
    shutdown: &Shutdown,
    max_sim_s: Option<f64>,
) -> Result<RunSummary, RunError> {
    let mut arena = Arena::new(cfg.clone(), cfg.seed)?;
    let version = cfg
        .natnet_version_parsed()
        .unwrap_or(perch_natnet::NatNetVersion::V3_0);
    let socks: Vec<UdpSocket> = cfg
        .vehicle
        .iter()
        .map(|v| bind(&v.listen, &format!("MAVLink of {}", v.name)))
        .collect::<Result<_, _>>()?;
    let dest: Option<SocketAddr> = if cfg.natnet_dest.is_empty() {
        None
    } else {
        Some(cfg.natnet_dest.parse().map_err(|e| RunError::Bind {
            addr: cfg.natnet_dest.clone(),
            what: "natnet_dest".into(),
            cause: std::io::Error::new(std::io::ErrorKind::InvalidInput, format!("{e}")),
        })?)
    };
    let multicast = cfg.natnet_multicast()?;
    let data = natnet_data_socket(dest, multicast, cfg.natnet_data_port)?;
    // SERVERINFO's data port: the multicast port, else where the unicast frames go
    let data_port = match (multicast, dest) {
        (Some((g, _)), _) => g.port(),
        (None, Some(d)) => d.port(),
        (None, None) => data.local_addr().map_or(0, |a| a.port()),
    };
    let command = if cfg.natnet_command.is_empty() {
        None
    } else {
        Some(bind(&cfg.natnet_command, "NatNet command")?)
    };
    let node = PerchNode::new(PROCESS, ns)?;
    let mut truth_out = node.outlet::<ArenaTruth>(Topic::Truth)?;
    let faults_in = node.inlet_buffered::<ArenaFault>(Topic::Fault, 16)?;
    let tap: Option<SocketAddr> = cfg.mavlink_tap.parse().ok();
    let mut last_fault_id = 0u64;
    let mut frames_published = 0u64;
    let mut stats = StatsOutlet::new(&node, PROCESS)?;
    let applied = cfg.rt.apply(PROCESS);
    for r in &applied.refused {
        tracing::warn!("real-time setting refused: {r}");
    }
    let mut wire = MavWire::new(cfg);
    let mut peers: [Option<SocketAddr>; VEHICLES] = [None; VEHICLES];
    // the system id of each vehicle's pinned ground station, and the datagrams dropped
    let mut gcs_sys: [Option<u32>; VEHICLES] = [None; VEHICLES];
    let mut foreign: u64 = 0;
    let mut mocap_q: VecDeque<(u64, Vec<u8>)> = VecDeque::new();
    let mut clients: Vec<(SocketAddr, u64)> = Vec::new();
    let mut refused_clients: u64 = 0;
    let latency_ns = (cfg.mocap.latency_s * 1e9) as u64;
    let names: Vec<(&str, i32)> = cfg
        .vehicle
        .iter()
        .map(|v| (v.name.as_str(), v.body_id))
        .collect();
    let mut sum = RunSummary::default();
    let mut wake = Figures::new("wake", (cfg.tick_s * 1e9) as u64);
    let mut work = Figures::new("tick-work", 0);
    let mut buf = vec![0u8; 65536];
    let mut timer = PeriodicTimer::new(Duration::from_secs_f64(cfg.tick_s));
    let start = now_ns();
    tracing::info!(
        natnet = %cfg.natnet_dest, multicast = ?multicast, version = %version, rate_hz = cfg.rate_hz,
        target = %cfg.vehicle[0].listen, follower = %cfg.vehicle[1].listen,
        "arena running (seed {})", cfg.seed
    );
    while !shutdown.requested() {
        if max_sim_s.is_some_and(|m| arena.sim_ns() as f64 * 1e-9 >= m) {
            break;
        }
        let tick = timer.wait();
        wake.record(tick.lateness_ns);
        wake.miss(tick.skipped);
        let t0 = now_ns();
        let wall_sim = t0.saturating_sub(start);
        // faults requested (those before this process started are the service's history)
        while let Some(req) = faults_in.next() {
            if req.publish_ns < start || req.id == last_fault_id {
                continue;
            }
            last_fault_id = req.id;
            match FaultSpec::from_request(&req) {
                Ok(spec) => {
                    let _ = arena.inject_fault(spec);
                }
                Err(e) => {
                    arena.faults_mut().count_rejected();
                    tracing::warn!(id = req.id, "fault request refused: {e}");
                }
            }
        }
        // MAVLink in
        for i in 0..VEHICLES {
            loop {
                match socks[i].recv_from(&mut buf) {
                    Ok((n, src)) => {
                        // the checker's copy, as it arrived (before the network and any fault)
                        if let Some(t) = tap {
                            let _ = socks[i].send_to(&buf[..n], t);
                        }
                        // pinned as a vehicle pins its GCS: the first address with a valid
                        // frame, moved only by a valid frame of that system; anything else
                        // from another address is foreign (dropped, counted)
                        if peers[i] != Some(src) {
                            let mut sys = None;
                            crate::wire::parse_datagram(&buf[..n], |h, _| {
                                sys = sys.or(Some(h.system_id));
                            });
                            let ok = match (sys, gcs_sys[i]) {
                                (Some(s), None) => {
                                    gcs_sys[i] = Some(s);
                                    true
                                }
                                (Some(s), Some(g)) => s == g,
                                (None, _) => false,
                            };
                            if !ok {
                                foreign += 1;
                                if foreign.is_power_of_two() {
                                    tracing::warn!(
                                        %src,
                                        vehicle = %cfg.vehicle[i].name,
                                        "foreign MAVLink datagram (not the pinned ground station): dropped ({foreign} so far)"
                                    );
                                }
                                continue;
                            }
                            if let Some(old) = peers[i] {
                                tracing::warn!(%old, new = %src, vehicle = %cfg.vehicle[i].name, "the ground station's address changed");
                            }
                            peers[i] = Some(src);
                        }
                        wire.send(i, arena.sim_ns(), &buf[..n]);
                    }
                    Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break,
                    Err(e) => {
                        tracing::debug!("recv on {}: {e}", cfg.vehicle[i].listen);
                        break;
                    }
                }
            }
        }
        // NatNet commands
        if let Some(cmd) = &command {
            while let Ok((n, src)) = cmd.recv_from(&mut buf) {
                let id = perch_natnet::peek_message_id(&buf[..n]);
                let reply = match id {
                    Some(0) => {
                        if !clients.iter().any(|c| c.0 == src) {
                            if clients.len() >= MAX_NATNET_CLIENTS {
                                // any CONNECT sender became a client: bounded, so a flood
                                // of CONNECTs cannot make the arena stream to everyone
                                refused_clients += 1;
                                if refused_clients.is_power_of_two() {
                                    tracing::warn!(%src, "NatNet CONNECT refused: {MAX_NATNET_CLIENTS} clients already ({refused_clients} refused so far)");
                                }
                                continue;
                            }
                            clients.push((src, t0));
                        }
                        natnet::server_info(
                            version,
                            cfg.clock_hz,
                            data_port,
                            multicast.map(|(g, _)| *g.ip()),
                        )
                        .ok()
                    }
                    Some(4) => natnet::model_def(version, &names).ok(),
                    Some(10) => {
                        for c in clients.iter_mut().filter(|c| c.0 == src) {
                            c.1 = t0;
                        }
                        None
                    }
                    Some(9) => {
                        clients.retain(|c| c.0 != src);
                        None
                    }
                    // the arena clock (the frames' ticks) at the request's arrival
                    Some(12) => natnet::echo_response(
                        &buf[..n],
                        now_ns().saturating_sub(start),
                        cfg.clock_hz,
                    ),
                    _ => None,
                };
                if let Some(r) = reply {
                    let _ = cmd.send_to(&r, src);
                }
            }
            clients.retain(|c| t0.saturating_sub(c.1) < 30_000_000_000);
        }
        // physics up to the wall clock
        while arena.sim_ns() + arena.dt_ns() <= wall_sim {
            wire.step(&mut arena);
            for f in arena.take_frames() {
                match natnet::encode_sample(&f, version, cfg.clock_hz, latency_ns) {
                    Ok(b) => mocap_q.push_back((f.sim_ns + latency_ns, b)),
                    Err(e) => tracing::warn!("cannot encode a frame: {e}"),
                }
            }
            // the truth at every camera frame, sent or not (a dropout does not stop the world)
            while frames_published < arena.frames_made() {
                frames_published += 1;
                let truth = arena.truth();
                let _ = truth_out.publish(|s, p| {
                    let mut t = truth;
                    t.seq = s;
                    t.publish_ns = p;
                    t.fault_ack = perch_ipc::ack(last_fault_id);
                    t
                });
            }
        }
        // out: MAVLink to the last sender of each vehicle, frames to the mocap
        let now = arena.sim_ns();
        for i in 0..VEHICLES {
            while let Some(b) = wire.recv(i, now) {
                if let Some(p) = peers[i] {
                    if socks[i].send_to(&b, p).is_ok() {
                        sum.mav_out += 1;
                    }
                }
            }
        }
        while mocap_q.front().is_some_and(|(due, _)| *due <= now) {
            let Some((_, b)) = mocap_q.pop_front() else {
                break;
            };
            let mut sent = false;
            if let Some((g, _)) = multicast {
                sent |= data.send_to(&b, g).is_ok();
            }
            if let Some(d) = dest {
                sent |= data.send_to(&b, d).is_ok();
            }
            // Motive streams to its unicast clients only in the unicast transmission type
            if multicast.is_none() {
                for c in &clients {
                    sent |= data.send_to(&b, c.0).is_ok();
                }
            }
            sum.frames_sent += sent as u64;
        }
        work.record(now_ns().saturating_sub(t0));
        let w = wire.counters();
        (sum.mav_in, sum.lost, sum.undecodable) = (w.up, w.lost, w.undecodable);
        let px = arena.px4s();
        let fc = arena.faults().counters;
        let active = arena.faults().active().len() as u64;
        stats.maybe_publish(
            &mut [&mut wake, &mut work],
            &[
                ("sim-ms", arena.sim_ns() / 1_000_000),
                ("frames", sum.frames_sent),
                ("mav-in", sum.mav_in),
                ("mav-out", sum.mav_out),
                ("lost", sum.lost),
                ("undecodable", sum.undecodable),
                (
                    "setpoints-rejected",
                    px[0].rejected_setpoints + px[1].rejected_setpoints,
                ),
                ("faults", fc.injected),
                ("faults-active", active),
                ("faults-rejected", fc.rejected),
                ("fault-frames-dropped", fc.frames_dropped),
                ("fault-bodies-altered", fc.bodies_altered),
                ("fault-datagrams-cut", fc.datagrams_cut),
            ],
        );
    }
    sum.sim_ns = arena.sim_ns();
    tracing::info!(?sum, "arena stopped");
    Ok(sum)
}
