//! The `[arena]` section of the launch file. Every sub-table and key has a default, so a
//! missing key never breaks a launch file; an unknown key is an error naming the key.

pub use crate::params::Px4Params;
use serde::Deserialize;
use std::collections::BTreeMap;
use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4};

/// `[arena]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ArenaConfig {
    /// Where NatNet frames go (= `[mocap] listen`); "" for no fixed destination (frames then
    /// go only to the CONNECTed clients, or to the multicast group).
    pub natnet_dest: String,
    /// NatNet version of the frames: "3.0" or "4.1".
    pub natnet_version: String,
    /// Mocap frames per second (Motive's camera rate).
    pub rate_hz: f64,
    /// Seed of every random draw (noise, dropouts, network, turbulence).
    pub seed: u64,
    /// Motive's high-resolution clock (SERVERINFO), ticks per second.
    pub clock_hz: u64,
    /// The NatNet command port (CONNECT, REQUEST_MODELDEF, KEEPALIVE); "" for none.
    pub natnet_command: String,
    /// Multicast group the frames are sent to ("" = off: unicast only), as Motive's
    /// "multicast" transmission type; SERVERINFO then advertises it.
    pub natnet_multicast_group: String,
    /// Address of the interface multicast frames leave on (IP_MULTICAST_IF).
    pub natnet_multicast_interface: String,
    /// The multicast data port (Motive's 1511); SERVERINFO's data port in multicast.
    pub natnet_multicast_port: u16,
    /// The port NatNet frames leave from, as Motive's data port 1511 (= `[mocap]
    /// server_data_port`: mocap takes frames only from there); 0 = an ephemeral one.
    pub natnet_data_port: u16,
    /// A copy of every MAVLink datagram the vehicles receive goes to this UDP address, as it
    /// arrived (before the network model and any fault): the independent checker's tap
    /// (tests/py/checker.py). "" for none.
    pub mavlink_tap: String,
    /// Physics step, seconds (1 ms = 1 kHz).
    pub physics_dt_s: f64,
    /// Wake-up period of the process, seconds: each wake runs the physics steps due and
    /// serves the sockets.
    pub tick_s: f64,
    /// The two vehicles.
    pub vehicle: Vec<VehicleConfig>,
    /// Proximity aerodynamics and contact.
    pub physics: PhysicsConfig,
    /// Motion-capture imperfections.
    pub mocap: MocapNoiseConfig,
    /// MAVLink network impairments (both directions).
    pub network: NetworkConfig,
    /// PX4 parameters (both vehicles).
    pub px4: Px4Params,
    /// Real-time settings of the process.
    pub rt: perch_common::RtConfig,
}

impl Default for ArenaConfig {
    fn default() -> Self {
        Self {
            natnet_dest: "127.0.0.1:15511".into(),
            natnet_version: "3.0".into(),
            rate_hz: 100.0,
            seed: 1,
            clock_hz: 10_000_000,
            natnet_command: "".into(),
            natnet_multicast_group: "".into(),
            natnet_multicast_interface: "127.0.0.1".into(),
            natnet_multicast_port: 1511,
            natnet_data_port: 0,
            mavlink_tap: "".into(),
            physics_dt_s: 0.001,
            tick_s: 0.005,
            vehicle: vec![VehicleConfig::target(), VehicleConfig::follower()],
            physics: PhysicsConfig::default(),
            mocap: MocapNoiseConfig::default(),
            network: NetworkConfig::default(),
            px4: Px4Params::default(),
            rt: perch_common::RtConfig::default(),
        }
    }
}

/// `[[arena.vehicle]]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleConfig {
    /// "target" or "follower".
    pub name: String,
    /// The UDP address this vehicle's PX4 listens on (udpin-like: it replies to the last sender).
    pub listen: String,
    /// MAV_SYS_ID.
    pub system_id: u8,
    /// Motive rigid-body id.
    pub body_id: i32,
    /// "CARRIER-1" or "ANT-R".
    pub preset: String,
    /// Initial rigid-body origin, NED (m); lifted so the gear is not below the floor.
    pub start_ned: [f64; 3],
    /// Initial heading, rad.
    #[serde(default)]
    pub start_yaw: f64,
    /// This vehicle's PX4 parameters over `[arena.px4]`, e.g. `{ EKF2_EV_CTRL = 0 }` (a set-up
    /// mistake to seed); `MAV_SYS_ID` here overrides `system_id` (the vehicle then speaks with
    /// it). Unknown names are errors.
    #[serde(default)]
    pub params: BTreeMap<String, f64>,
}

impl VehicleConfig {
    /// The default target: CARRIER-1, system 1, body 1, UDP 14540, at the origin.
    pub fn target() -> Self {
        Self {
            name: "target".into(),
            listen: "127.0.0.1:14540".into(),
            system_id: 1,
            body_id: 1,
            preset: "CARRIER-1".into(),
            start_ned: [0.0, 0.0, 0.0],
            start_yaw: 0.0,
            params: BTreeMap::new(),
        }
    }
    /// The default follower: ANT-R, system 2, body 2, UDP 14541, 2 m east of the target.
    pub fn follower() -> Self {
        Self {
            name: "follower".into(),
            listen: "127.0.0.1:14541".into(),
            system_id: 2,
            body_id: 2,
            preset: "ANT-R".into(),
            start_ned: [0.0, 2.0, 0.0],
            start_yaw: 0.0,
            params: BTreeMap::new(),
        }
    }
}

/// `[arena.physics]`: the proximity models and contact (see the crate docs for each model).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PhysicsConfig {
    /// Cheeseman-Bennett ground effect on the follower over the platform (and on both over
    /// the floor).
    pub ground_effect: bool,
    /// The follower's wake pushing the carrier's platform down.
    pub downwash: bool,
    /// Turbulence on the follower near the carrier (and the wake's unsteadiness on the carrier).
    pub turbulence: bool,
    /// Turbulence: force standard deviation at zero separation, as a fraction of the follower's
    /// weight.
    pub turbulence_sigma: f64,
    /// Turbulence: e-folding distance of its intensity with the vertical separation, m.
    pub turbulence_scale_m: f64,
    /// Turbulence: correlation time (Ornstein-Uhlenbeck), s.
    pub turbulence_tau_s: f64,
    /// Downwash: spreading half-angle of the follower's wake, degrees.
    pub wake_spread_deg: f64,
    /// Ground effect: largest thrust ratio T_IGE / T_OGE (the model diverges at z = R/4).
    pub ground_effect_max: f64,
    /// A steady wind on both vehicles (NED, m/s), felt through the linear drag.
    pub wind_ned: [f64; 3],
    /// Floor height, NED D (m).
    pub floor_d: f64,
    /// Contact stiffness per kg of the lighter body, N/m/kg (with critical damping).
    pub contact_stiffness: f64,
    /// Coulomb friction coefficient of the gear on the platform and the floor.
    pub friction: f64,
}

impl Default for PhysicsConfig {
    fn default() -> Self {
        Self {
            ground_effect: true,
            downwash: true,
            turbulence: true,
            turbulence_sigma: 0.03,
            turbulence_scale_m: 0.5,
            turbulence_tau_s: 0.2,
            wake_spread_deg: 12.0,
            ground_effect_max: 1.5,
            wind_ned: [0.0; 3],
            floor_d: 0.0,
            contact_stiffness: 3000.0,
            friction: 0.6,
        }
    }
}

/// `[arena.mocap]`: what Motive adds.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MocapNoiseConfig {
    /// Position noise, standard deviation per axis, m (Motive with a good calibration:
    /// sub-millimetre).
    pub position_sigma_m: f64,
    /// Orientation noise, standard deviation per axis, rad.
    pub attitude_sigma_rad: f64,
    /// Probability that a whole frame is not sent.
    pub frame_drop_prob: f64,
    /// Motive's system latency (mid-exposure to transmit), s.
    pub latency_s: f64,
    /// Tracking-lost intervals `[body_id, start_s, end_s]` (sim time): the body is sent with
    /// the tracking-valid bit clear.
    pub tracking_lost: Vec<[f64; 3]>,
}

impl Default for MocapNoiseConfig {
    fn default() -> Self {
        Self {
            position_sigma_m: 0.0003,
            attitude_sigma_rad: 0.001,
            frame_drop_prob: 0.0,
            latency_s: 0.003,
            tracking_lost: Vec::new(),
        }
    }
}

/// `[arena.network]`: MAVLink impairments; `up` = ground station to vehicle, `down` = back.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NetworkConfig {
    /// Ground station to vehicle.
    pub up: LinkImpairment,
    /// Vehicle to ground station.
    pub down: LinkImpairment,
}

impl Default for NetworkConfig {
    fn default() -> Self {
        Self {
            up: LinkImpairment::wifi(),
            down: LinkImpairment::wifi(),
        }
    }
}

/// One direction's latency, jitter and loss.
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LinkImpairment {
    /// Fixed one-way latency, ms.
    pub latency_ms: f64,
    /// Jitter: |N(0, jitter)| added to each datagram, ms (datagrams may reorder, as UDP can).
    pub jitter_ms: f64,
    /// Probability that a datagram is lost.
    pub loss: f64,
}

impl LinkImpairment {
    /// Wi-Fi-like (an uncongested 5 GHz lab network, engineering estimate): 3 ms one way,
    /// 1.5 ms jitter, 0.5 % loss.
    pub fn wifi() -> Self {
        Self {
            latency_ms: 3.0,
            jitter_ms: 1.5,
            loss: 0.005,
        }
    }
    /// No impairment.
    pub fn none() -> Self {
        Self {
            latency_ms: 0.0,
            jitter_ms: 0.0,
            loss: 0.0,
        }
    }
}

impl Default for LinkImpairment {
    fn default() -> Self {
        Self::wifi()
    }
}

/// The largest `clock_hz`, ticks per second (Motive's clock is 10 MHz): frame ticks stay far
/// from `u64`'s range.
pub const MAX_CLOCK_HZ: u64 = 10_000_000_000;
/// The largest one-way latency or jitter of `[arena.network]`, ms (10 s).
pub const MAX_DELAY_MS: f64 = 10_000.0;
/// The largest length an `[arena]` key may give (a position, the floor, a scale), metres.
pub const MAX_LENGTH_M: f64 = 1000.0;

/// The `[arena]` section is not usable.
#[derive(Debug, thiserror::Error)]
pub enum ArenaConfigError {
    /// A key's value is out of range or malformed.
    #[error("[arena] {key}: {why}")]
    Bad {
        /// The key.
        key: String,
        /// Why.
        why: String,
    },
}

fn bad(key: impl Into<String>, why: impl Into<String>) -> ArenaConfigError {
    ArenaConfigError::Bad {
        key: key.into(),
        why: why.into(),
    }
}

impl ArenaConfig {
    /// Checks the values that serde cannot: ranges, names, addresses, the two vehicles.
    pub fn validate(&self) -> Result<(), ArenaConfigError> {
        if !(self.rate_hz > 0.0 && self.rate_hz <= 1000.0) {
            return Err(bad("rate_hz", "must be in (0, 1000]"));
        }
        if !(self.physics_dt_s > 0.0 && self.physics_dt_s <= 0.001) {
            return Err(bad(
                "physics_dt_s",
                "must be in (0, 0.001] (1 kHz or finer)",
            ));
        }
        if !(self.tick_s >= self.physics_dt_s && self.tick_s <= 0.05) {
            return Err(bad("tick_s", "must be in [physics_dt_s, 0.05]"));
        }
        if !(1..=MAX_CLOCK_HZ).contains(&self.clock_hz) {
            return Err(bad(
                "clock_hz",
                format!(
                    "is {}, must be 1 to {MAX_CLOCK_HZ} ticks per second",
                    self.clock_hz
                ),
            ));
        }
        if self.natnet_version_parsed().is_none() {
            return Err(bad("natnet_version", "must be \"3.0\" or \"4.1\""));
        }
        if !self.natnet_dest.is_empty() {
            self.natnet_dest
                .parse::<SocketAddr>()
                .map_err(|e| bad("natnet_dest", format!("`{}`: {e}", self.natnet_dest)))?;
        }
        self.natnet_multicast()?;
        if !self.natnet_command.is_empty() {
            self.natnet_command
                .parse::<SocketAddr>()
                .map_err(|e| bad("natnet_command", format!("`{}`: {e}", self.natnet_command)))?;
        }
        if !self.mavlink_tap.is_empty() {
            self.mavlink_tap
                .parse::<SocketAddr>()
                .map_err(|e| bad("mavlink_tap", format!("`{}`: {e}", self.mavlink_tap)))?;
        }
        if self.vehicle.len() != 2 {
            return Err(bad(
                "vehicle",
                "exactly two [[arena.vehicle]] entries are needed",
            ));
        }
        for (i, name) in ["target", "follower"].iter().enumerate() {
            let v = &self.vehicle[i];
            let key = |k: &str| format!("vehicle[{i}].{k}");
            if v.name != *name {
                return Err(bad(
                    key("name"),
                    format!("entry {i} must be \"{name}\" (target first, follower second)"),
                ));
            }
            v.listen
                .parse::<SocketAddr>()
                .map_err(|e| bad(key("listen"), format!("`{}`: {e}", v.listen)))?;
            if v.system_id == 0 {
                return Err(bad(key("system_id"), "must be 1..=255"));
            }
            crate::preset::Preset::by_name(&v.preset).ok_or_else(|| {
                bad(
                    key("preset"),
                    format!("unknown preset `{}`: CARRIER-1 or ANT-R", v.preset),
                )
            })?;
            if v.start_ned
                .iter()
                .any(|x| !(x.is_finite() && x.abs() <= MAX_LENGTH_M))
            {
                return Err(bad(
                    key("start_ned"),
                    format!("must be finite and within +-{MAX_LENGTH_M} m"),
                ));
            }
            if !(v.start_yaw.is_finite() && v.start_yaw.abs() <= 100.0) {
                return Err(bad(
                    key("start_yaw"),
                    format!("is {}, must be a finite angle in rad", v.start_yaw),
                ));
            }
        }
        for (name, _) in crate::params::PARAMS {
            let v = self.px4.get(name).unwrap_or(f64::NAN);
            crate::params::check_value(name, v)
                .map_err(|e| bad(format!("px4.{name}"), e.to_string()))?;
        }
        for (i, v) in self.vehicle.iter().enumerate() {
            for (name, value) in &v.params {
                crate::params::check_value(name, *value)
                    .map_err(|e| bad(format!("vehicle[{i}].params.{name}"), e.to_string()))?;
            }
            let id = self.vehicle_params(i).MAV_SYS_ID;
            if !(1.0..=255.0).contains(&id) {
                return Err(bad(
                    format!("vehicle[{i}].params.MAV_SYS_ID"),
                    "must be 1..=255",
                ));
            }
        }
        if self.vehicle_params(0).MAV_SYS_ID as u8 == self.vehicle_params(1).MAV_SYS_ID as u8 {
            return Err(bad("vehicle", "the two system ids must differ"));
        }
        if self.vehicle[0].body_id == self.vehicle[1].body_id {
            return Err(bad("vehicle", "the two body ids must differ"));
        }
        for (k, p) in [
            ("mocap.frame_drop_prob", self.mocap.frame_drop_prob),
            ("network.up.loss", self.network.up.loss),
            ("network.down.loss", self.network.down.loss),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return Err(bad(k, "must be a probability in [0, 1]"));
            }
        }
        // (key, value, lowest, lowest excluded, highest): every number finite and in range
        let ph = &self.physics;
        for (k, v, lo, strict, hi) in [
            (
                "mocap.position_sigma_m",
                self.mocap.position_sigma_m,
                0.0,
                false,
                1.0,
            ),
            (
                "mocap.attitude_sigma_rad",
                self.mocap.attitude_sigma_rad,
                0.0,
                false,
                1.0,
            ),
            // made nanoseconds and added to the clock: at most a second
            ("mocap.latency_s", self.mocap.latency_s, 0.0, false, 1.0),
            (
                "network.up.latency_ms",
                self.network.up.latency_ms,
                0.0,
                false,
                MAX_DELAY_MS,
            ),
            (
                "network.up.jitter_ms",
                self.network.up.jitter_ms,
                0.0,
                false,
                MAX_DELAY_MS,
            ),
            (
                "network.down.latency_ms",
                self.network.down.latency_ms,
                0.0,
                false,
                MAX_DELAY_MS,
            ),
            (
                "network.down.jitter_ms",
                self.network.down.jitter_ms,
                0.0,
                false,
                MAX_DELAY_MS,
            ),
            (
                "physics.turbulence_sigma",
                ph.turbulence_sigma,
                0.0,
                false,
                10.0,
            ),
            (
                "physics.turbulence_scale_m",
                ph.turbulence_scale_m,
                0.0,
                true,
                MAX_LENGTH_M,
            ),
            (
                "physics.turbulence_tau_s",
                ph.turbulence_tau_s,
                0.0,
                true,
                100.0,
            ),
            // a half-angle of 90° or more is no jet
            (
                "physics.wake_spread_deg",
                ph.wake_spread_deg,
                0.0,
                true,
                80.0,
            ),
            (
                "physics.ground_effect_max",
                ph.ground_effect_max,
                1.0,
                false,
                10.0,
            ),
            (
                "physics.floor_d",
                ph.floor_d,
                -MAX_LENGTH_M,
                false,
                MAX_LENGTH_M,
            ),
            // stiffer than this, the contact spring rings at the physics step
            (
                "physics.contact_stiffness",
                ph.contact_stiffness,
                0.0,
                true,
                100_000.0,
            ),
            ("physics.friction", ph.friction, 0.0, false, 10.0),
        ] {
            let ok = v.is_finite() && (if strict { v > lo } else { v >= lo }) && v <= hi;
            if !ok {
                let rel = if strict { "<" } else { "<=" };
                return Err(bad(
                    k,
                    format!("is {v}, must be finite and {lo} {rel} value <= {hi}"),
                ));
            }
        }
        if ph
            .wind_ned
            .iter()
            .any(|w| !(w.is_finite() && w.abs() <= 50.0))
        {
            return Err(bad(
                "physics.wind_ned",
                format!("is {:?}, must be finite and within +-50 m/s", ph.wind_ned),
            ));
        }
        for (i, t) in self.mocap.tracking_lost.iter().enumerate() {
            if !(t.iter().all(|x| x.is_finite()) && t[1] <= t[2] && t[0] >= 0.0) {
                return Err(bad(
                    format!("mocap.tracking_lost[{i}]"),
                    format!("is {t:?}, must be [body_id, start_s, end_s], finite, start <= end"),
                ));
            }
        }
        Ok(())
    }

    /// The multicast destination (group:port) and the interface address, `None` when
    /// `natnet_multicast_group` is "" (unicast only).
    pub fn natnet_multicast(&self) -> Result<Option<(SocketAddrV4, Ipv4Addr)>, ArenaConfigError> {
        let group = self.natnet_multicast_group.trim();
        if group.is_empty() {
            return Ok(None);
        }
        let g: Ipv4Addr = group
            .parse()
            .map_err(|e| bad("natnet_multicast_group", format!("`{group}`: {e}")))?;
        if !g.is_multicast() {
            return Err(bad(
                "natnet_multicast_group",
                format!("{g} is not a multicast address (224.0.0.0/4)"),
            ));
        }
        let iface = self.natnet_multicast_interface.trim();
        let i: Ipv4Addr = iface
            .parse()
            .map_err(|e| bad("natnet_multicast_interface", format!("`{iface}`: {e}")))?;
        if self.natnet_multicast_port == 0 {
            return Err(bad("natnet_multicast_port", "must be > 0"));
        }
        Ok(Some((SocketAddrV4::new(g, self.natnet_multicast_port), i)))
    }

    /// The PX4 parameters of vehicle `i`: `[arena.px4]`, MAV_SYS_ID = its `system_id`, then its
    /// own `params`.
    pub fn vehicle_params(&self, i: usize) -> Px4Params {
        let mut p = self.px4;
        if let Some(v) = self.vehicle.get(i) {
            p.MAV_SYS_ID = f64::from(v.system_id);
            for (name, value) in &v.params {
                p.set(name, *value);
            }
        }
        p
    }

    /// The NatNet version of the frames, if supported ("3.0" or "4.1").
    pub fn natnet_version_parsed(&self) -> Option<perch_natnet::NatNetVersion> {
        match self.natnet_version.as_str() {
            "3.0" => Some(perch_natnet::NatNetVersion::V3_0),
            "4.1" => Some(perch_natnet::NatNetVersion::V4_1),
            _ => None,
        }
    }

    /// The same configuration with every imperfection off: no noise, no drops, no network
    /// impairment, no turbulence (proximity forces stay as configured). For step tests.
    pub fn ideal(mut self) -> Self {
        self.mocap.position_sigma_m = 0.0;
        self.mocap.attitude_sigma_rad = 0.0;
        self.mocap.frame_drop_prob = 0.0;
        self.mocap.tracking_lost.clear();
        self.network.up = LinkImpairment::none();
        self.network.down = LinkImpairment::none();
        self.physics.turbulence = false;
        self
    }
}
