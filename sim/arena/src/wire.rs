//! The vehicles' MAVLink side as datagrams on simulated time, through the network model.
//!
//! [`MavWire`] is what the process puts on UDP, without the sockets: the ground station's
//! datagrams go up through a [`DelayLine`] per vehicle (latency, jitter, loss of
//! `[arena.network.up]`), are decoded and handled by the vehicle's [`MavVehicle`] when due; the
//! replies and the telemetry come back down through the other delay line
//! (`[arena.network.down]`). The process (`run`) feeds it from its sockets; a library user
//! (a test flying a ground station's real MAVLink bytes faster than real time) calls
//! [`MavWire::send`], [`MavWire::step`] and [`MavWire::recv`] directly, so the Wi-Fi model
//! applies to both alike.

use crate::arena::Arena;
use crate::config::ArenaConfig;
use crate::mav::MavVehicle;
use crate::net::DelayLine;
use mavlink::dialects::common::MavMessage;
use mavlink::{MavHeader, MavlinkReader};
use perch_ipc::VEHICLES;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Seed offset of the network's random draws (kept apart from the physics' draws, so traffic
/// never changes the flight's noise).
const NETWORK_SEED: u64 = 0x5eed_ba11_0000_0001;

/// What the wire counted, both vehicles.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct WireCounters {
    /// Datagrams from the ground station.
    pub up: u64,
    /// Datagrams to the ground station (delivered by [`MavWire::recv`]).
    pub down: u64,
    /// Datagrams lost by the network model (either direction).
    pub lost: u64,
    /// Undecodable MAVLink frames in datagrams that arrived.
    pub undecodable: u64,
}

/// Parses every MAVLink message of a datagram; returns how many frames were undecodable.
pub fn parse_datagram(bytes: &[u8], mut f: impl FnMut(MavHeader, MavMessage)) -> u64 {
    let mut reader = MavlinkReader::new(bytes);
    let mut bad = 0;
    for _ in 0..64 {
        match reader.read_any_message::<MavMessage>() {
            Ok((h, m)) => f(h, m),
            Err(mavlink::error::MessageReadError::Io(_)) => break,
            Err(_) => bad += 1,
        }
    }
    bad
}

/// Both vehicles' MAVLink endpoints with the network between them and the ground station.
#[derive(Debug)]
pub struct MavWire {
    up: Vec<DelayLine<Vec<u8>>>,
    down: Vec<DelayLine<Vec<u8>>>,
    mav: Vec<MavVehicle>,
    system_id: [u8; VEHICLES],
    seq: [u8; VEHICLES],
    rng: ChaCha8Rng,
    counters: WireCounters,
}

impl MavWire {
    /// The wire of this configuration (its `network`, its vehicles' system ids, its seed).
    pub fn new(cfg: &ArenaConfig) -> Self {
        Self {
            up: (0..VEHICLES)
                .map(|_| DelayLine::new(cfg.network.up))
                .collect(),
            down: (0..VEHICLES)
                .map(|_| DelayLine::new(cfg.network.down))
                .collect(),
            mav: (0..VEHICLES).map(|_| MavVehicle::new()).collect(),
            // MAV_SYS_ID: the vehicle's system_id unless its params override it
            system_id: [0, 1].map(|i| cfg.vehicle_params(i).MAV_SYS_ID as u8),
            seq: [0; VEHICLES],
            rng: ChaCha8Rng::seed_from_u64(cfg.seed ^ NETWORK_SEED),
            counters: WireCounters::default(),
        }
    }

    /// A datagram from the ground station to vehicle `i` (0 target, 1 follower), sent at
    /// `now_ns` of simulated time; false if the network lost it.
    pub fn send(&mut self, i: usize, now_ns: u64, datagram: &[u8]) -> bool {
        self.counters.up += 1;
        let kept = self.up[i].push(now_ns, datagram.to_vec(), &mut self.rng);
        if !kept {
            self.counters.lost += 1;
        }
        kept
    }

    /// One physics step of `arena` with the MAVLink around it: the datagrams due at its time
    /// are handled by the autopilots (replies sent down), the step runs, then the telemetry
    /// due is sent down.
    pub fn step(&mut self, arena: &mut Arena) {
        let now = arena.sim_ns();
        for i in 0..VEHICLES {
            while let Some(d) = self.up[i].pop_due(now) {
                // a link cut (fault injection) drops what arrives, both ways
                if arena.link_cut(i) {
                    arena.faults_mut().count_cut();
                    continue;
                }
                let mut replies = Vec::new();
                let mav = &mut self.mav[i];
                self.counters.undecodable += parse_datagram(&d, |h, m| {
                    replies.extend(mav.handle(arena.px4(i), h, &m));
                });
                for r in replies {
                    self.push_down(i, now, &r);
                }
            }
        }
        arena.step();
        let now = arena.sim_ns();
        for i in 0..VEHICLES {
            let body = arena.bodies()[i];
            let cut = arena.link_cut(i);
            for m in self.mav[i].poll(arena.px4(i), &body) {
                if cut {
                    arena.faults_mut().count_cut();
                } else {
                    self.push_down(i, now, &m);
                }
            }
        }
    }

    /// Steps `arena` (with the wire) until its simulated time reaches `sim_ns`.
    pub fn run_until(&mut self, arena: &mut Arena, sim_ns: u64) {
        while arena.sim_ns() + arena.dt_ns() <= sim_ns {
            self.step(arena);
        }
    }

    /// The next datagram from vehicle `i` that has reached the ground station by `now_ns`.
    pub fn recv(&mut self, i: usize, now_ns: u64) -> Option<Vec<u8>> {
        let d = self.down[i].pop_due(now_ns);
        if d.is_some() {
            self.counters.down += 1;
        }
        d
    }

    /// What the wire counted.
    pub fn counters(&self) -> WireCounters {
        self.counters
    }

    /// The MAVLink adapter of vehicle `i` (its counters: vision used, setpoints refused, ...).
    pub fn vehicle(&self, i: usize) -> &MavVehicle {
        &self.mav[i]
    }

    fn push_down(&mut self, i: usize, now_ns: u64, m: &MavMessage) {
        let mut out = Vec::with_capacity(64);
        let h = MavHeader {
            system_id: self.system_id[i] as _,
            component_id: 1,
            sequence: self.seq[i],
        };
        self.seq[i] = self.seq[i].wrapping_add(1);
        if mavlink::write_v2_msg(&mut out, h, m).is_err() {
            return;
        }
        if !self.down[i].push(now_ns, out, &mut self.rng) {
            self.counters.lost += 1;
        }
    }
}
