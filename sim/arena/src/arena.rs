//! The world: two vehicles, their autopilots, the proximity models, contact, the mocap frames and
//! the ground truth. Deterministic for a seed and the same inputs.

use crate::config::{ArenaConfig, ArenaConfigError};
use crate::fault::{ActiveFault, Faults, InjectError};
use crate::gravity::G;
use crate::mocap::{MocapBody, MocapSample};
use crate::physics::{self, Body};
use crate::preset::Preset;
use crate::px4::Px4;
use nalgebra::{UnitQuaternion, Vector3};
use perch_ipc::{ArenaTruth, FaultSpec, TrueBody, BODY_FOLLOWER, BODY_TARGET, VEHICLES};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use std::collections::VecDeque;

/// Forces of the proximity models in the last step (for tests and plots).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ProximityForces {
    /// The follower's thrust factor from ground effect (1: none).
    pub ground_effect_follower: f64,
    /// The target's thrust factor from the floor's ground effect.
    pub ground_effect_target: f64,
    /// Downward force of the follower's wake on the carrier, N.
    pub downwash_n: f64,
    /// Turbulent force on the follower, N.
    pub turbulence_follower_n: [f64; 3],
    /// Normal force of the follower's gear on the platform, N.
    pub platform_normal_n: f64,
    /// Normal forces of the floor on [target, follower], N.
    pub floor_normal_n: [f64; 2],
}

/// Why [`Arena::set_external_force`] refused a force.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ExternalForceError {
    /// The body index is not 0 (target) or 1 (follower).
    #[error("no body {0}: the arena has bodies 0 (target) and 1 (follower)")]
    NoSuchBody(usize),
    /// A component is NaN or infinite.
    #[error("external force {0:?} N is not finite")]
    NotFinite([f64; 3]),
}

/// The simulated arena.
#[derive(Debug)]
pub struct Arena {
    cfg: ArenaConfig,
    presets: [Preset; VEHICLES],
    bodies: [Body; VEHICLES],
    px4: [Px4; VEHICLES],
    rng: ChaCha8Rng,
    sim_ns: u64,
    dt_ns: u64,
    frame_period_ns: f64,
    next_frame: u64,
    frames: VecDeque<MocapSample>,
    last_frame: Option<MocapSample>,
    turb: [f64; 4],
    forces: ProximityForces,
    in_contact: bool,
    was_above: bool,
    touchdown_ns: u64,
    /// The follower was clearly above the platform since the last recorded touchdown.
    lifted: bool,
    touchdown_dz_r: f64,
    touchdown_offset: f64,
    off_platform: bool,
    vision_loopback: Option<u64>,
    vision_queue: VecDeque<(u64, MocapSample)>,
    external: [Vector3<f64>; VEHICLES],
    faults: Faults,
    gust_applied: [[f64; 3]; VEHICLES],
    frames_made: u64,
}

impl Arena {
    /// An arena from the `[arena]` section and a seed (which replaces `cfg.seed`).
    pub fn new(mut cfg: ArenaConfig, seed: u64) -> Result<Self, ArenaConfigError> {
        cfg.seed = seed;
        cfg.validate()?;
        let presets = [0, 1]
            .map(|i| Preset::by_name(&cfg.vehicle[i].preset).unwrap_or(crate::preset::CARRIER_1));
        let bodies = [0, 1].map(|i| {
            let v = &cfg.vehicle[i];
            let mut p = Vector3::from(v.start_ned);
            // the gear never starts below the floor
            let lowest = cfg.physics.floor_d - presets[i].gear_below_m;
            if p.z > lowest {
                p.z = lowest;
            }
            Body::at_rest(p, v.start_yaw)
        });
        let px4 = [0, 1].map(|i| {
            let params = cfg.vehicle_params(i);
            Px4::new(params.MAV_SYS_ID as u8, params, presets[i])
        });
        let dt_ns = (cfg.physics_dt_s * 1e9).round() as u64;
        let frame_period_ns = 1e9 / cfg.rate_hz;
        Ok(Self {
            presets,
            bodies,
            px4,
            rng: ChaCha8Rng::seed_from_u64(seed),
            sim_ns: 0,
            dt_ns,
            frame_period_ns,
            next_frame: 0,
            frames: VecDeque::new(),
            last_frame: None,
            turb: [0.0; 4],
            forces: ProximityForces::default(),
            in_contact: false,
            was_above: false,
            touchdown_ns: 0,
            lifted: true,
            touchdown_dz_r: 0.0,
            touchdown_offset: 0.0,
            off_platform: false,
            vision_loopback: None,
            vision_queue: VecDeque::new(),
            external: [Vector3::zeros(); VEHICLES],
            faults: Faults::default(),
            gust_applied: [[0.0; 3]; VEHICLES],
            frames_made: 0,
            cfg,
        })
    }

    /// The configuration in force.
    pub fn config(&self) -> &ArenaConfig {
        &self.cfg
    }
    /// Simulated time since the start, ns.
    pub fn sim_ns(&self) -> u64 {
        self.sim_ns
    }
    /// The physics step, ns.
    pub fn dt_ns(&self) -> u64 {
        self.dt_ns
    }
    /// The presets `[target, follower]`.
    pub fn presets(&self) -> &[Preset; VEHICLES] {
        &self.presets
    }
    /// The true bodies `[target, follower]`.
    pub fn bodies(&self) -> &[Body; VEHICLES] {
        &self.bodies
    }
    /// Moves a body (tests: start in the air, at rest). Its autopilot is not told.
    pub fn place(&mut self, i: usize, p: [f64; 3]) {
        self.bodies[i] = Body::at_rest(Vector3::from(p), self.bodies[i].yaw);
    }
    /// The autopilot of vehicle `i` (0 target, 1 follower).
    pub fn px4(&mut self, i: usize) -> &mut Px4 {
        &mut self.px4[i]
    }
    /// Both autopilots.
    pub fn px4s(&self) -> &[Px4; VEHICLES] {
        &self.px4
    }
    /// The proximity and contact forces of the last step.
    pub fn forces(&self) -> ProximityForces {
        self.forces
    }
    /// z_r at contact for these presets (see [`crate::contact_z_r`]).
    pub fn contact_z_r(&self) -> f64 {
        crate::preset::contact_z_r(&self.presets[BODY_TARGET], &self.presets[BODY_FOLLOWER])
    }

    /// Library use without a link: deliver every mocap frame to both autopilots as vision
    /// `latency_ns` after its mid-exposure (what the link does over MAVLink); `None` stops.
    pub fn set_vision_loopback(&mut self, latency_ns: Option<u64>) {
        self.vision_loopback = latency_ns;
    }

    /// A constant external force on body `i` (NED, N) from the next step on, added to every other
    /// force until changed (`[0.0; 3]` removes it): a gust, a push, a tether (fault injection).
    /// A body index past the vehicles or a non-finite component is refused, nothing changed.
    pub fn set_external_force(
        &mut self,
        i: usize,
        force_ned_n: [f64; 3],
    ) -> Result<(), ExternalForceError> {
        if i >= VEHICLES {
            return Err(ExternalForceError::NoSuchBody(i));
        }
        if force_ned_n.iter().any(|f| !f.is_finite()) {
            return Err(ExternalForceError::NotFinite(force_ned_n));
        }
        self.external[i] = Vector3::from(force_ned_n);
        Ok(())
    }
    /// The external force on body `i` set by [`Self::set_external_force`] (NED, N).
    pub fn external_force(&self, i: usize) -> [f64; 3] {
        let f = self.external.get(i).copied().unwrap_or_else(Vector3::zeros);
        [f.x, f.y, f.z]
    }

    /// Injects a fault from now (simulated time) for its duration (see [`crate::fault`]);
    /// refused, counted and logged when invalid.
    pub fn inject_fault(&mut self, spec: FaultSpec) -> Result<ActiveFault, InjectError> {
        match self.faults.inject(spec, self.sim_ns) {
            Ok(f) => {
                tracing::info!(
                    kind = %spec.kind, body = spec.body, duration_ms = spec.duration_ms,
                    force_n = ?spec.force_n, sim_ms = self.sim_ns / 1_000_000, "fault injected"
                );
                self.apply_gusts();
                Ok(f)
            }
            Err(e) => {
                tracing::warn!(kind = %spec.kind, body = spec.body, "fault refused: {e}");
                Err(e)
            }
        }
    }
    /// The faults in force and their counters.
    pub fn faults(&self) -> &Faults {
        &self.faults
    }
    /// The faults, mutable (the process counts the datagrams a link cut drops).
    pub fn faults_mut(&mut self) -> &mut Faults {
        &mut self.faults
    }
    /// True while vehicle `i`'s MAVLink is cut by a fault (the process drops its datagrams both
    /// ways; the library's vision loopback stops for it too).
    pub fn link_cut(&self, i: usize) -> bool {
        self.faults.link_cut(i)
    }
    /// Mocap frames made so far (sent or not: a dropout still advances the cameras' clock).
    pub fn frames_made(&self) -> u64 {
        self.frames_made
    }
    fn expire_faults(&mut self) {
        if self.faults.active().is_empty() {
            return;
        }
        let done = self.faults.expire(self.sim_ns);
        for f in &done {
            tracing::info!(kind = %f.spec.kind, body = f.spec.body, sim_ms = self.sim_ns / 1_000_000, "fault ended");
        }
        if !done.is_empty() {
            self.apply_gusts();
        }
    }
    /// Keeps the gusts in force in the external force of each body (on top of what
    /// [`Self::set_external_force`] set).
    fn apply_gusts(&mut self) {
        for i in 0..VEHICLES {
            let g = self.faults.gust(i);
            // exact: the same sum of the same requests is the same force
            #[allow(clippy::float_cmp)]
            let changed = g != self.gust_applied[i];
            if changed {
                let e = self.external[i];
                let old = self.gust_applied[i];
                self.external[i] = Vector3::new(
                    e.x - old[0] + g[0],
                    e.y - old[1] + g[1],
                    e.z - old[2] + g[2],
                );
                self.gust_applied[i] = g;
            }
        }
    }

    /// Mocap frames made since the last call (what Motive streamed), oldest first.
    pub fn take_frames(&mut self) -> Vec<MocapSample> {
        self.frames.drain(..).collect()
    }
    /// The latest mocap frame (what Motive would stream now, with noise), if one was made.
    pub fn mocap_poses(&self) -> Option<MocapSample> {
        self.last_frame
    }

    /// Runs physics steps until the simulated time reaches `sim_ns`.
    pub fn run_until(&mut self, sim_ns: u64) {
        while self.sim_ns + self.dt_ns <= sim_ns {
            self.step();
        }
    }
    /// Runs `secs` of simulated time.
    pub fn run_for(&mut self, secs: f64) {
        self.run_until(self.sim_ns + (secs * 1e9) as u64);
    }

    /// One physics step (1 ms by default): autopilots, actuators, forces, contact, integration,
    /// then the mocap frame if one is due.
    pub fn step(&mut self) {
        let dt = self.dt_ns as f64 * 1e-9;
        self.expire_faults();
        // vision loopback (library use)
        if self.vision_loopback.is_some() {
            while let Some((due, _)) = self.vision_queue.front() {
                if *due > self.sim_ns {
                    break;
                }
                let Some((_, f)) = self.vision_queue.pop_front() else {
                    break;
                };
                for i in 0..VEHICLES {
                    let b = f.bodies[i];
                    if b.tracked && !self.faults.link_cut(i) {
                        let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                            b.quat_wxyz[0],
                            b.quat_wxyz[1],
                            b.quat_wxyz[2],
                            b.quat_wxyz[3],
                        ));
                        self.px4[i].vision(b.position, q.euler_angles().2);
                    }
                }
            }
        }
        // autopilots and actuators
        for i in 0..VEHICLES {
            let act = self.px4[i].update(self.sim_ns, dt, &self.bodies[i]);
            physics::actuate(&mut self.bodies[i], &self.presets[i], &act, dt);
        }
        self.forces_and_integrate(dt);
        self.sim_ns += self.dt_ns;
        // mocap frame
        let due = (self.next_frame as f64 * self.frame_period_ns) as u64;
        if self.sim_ns >= due {
            self.frames_made += 1;
            if let Some(f) = self.make_frame() {
                if let Some(lat) = self.vision_loopback {
                    self.vision_queue.push_back((f.sim_ns + lat, f));
                }
            }
            self.next_frame += 1;
        }
    }

    fn forces_and_integrate(&mut self, dt: f64) {
        let ph = self.cfg.physics.clone();
        let (t, f) = (BODY_TARGET, BODY_FOLLOWER);
        let (pt, pf) = (self.presets[t], self.presets[f]);
        let (bt, bf) = (self.bodies[t], self.bodies[f]);
        let mut fext = [Vector3::zeros(); VEHICLES];
        let mut forces = ProximityForces {
            ground_effect_follower: 1.0,
            ground_effect_target: 1.0,
            ..Default::default()
        };
        // geometry of the follower over the platform
        let plat_top = bt.p.z - pt.platform_above_m;
        let dx = bf.p.x - bt.p.x;
        let dy = bf.p.y - bt.p.y;
        let gap = plat_top - (bf.p.z + pf.gear_below_m); // > 0: gear above the platform
        let rotor_height = plat_top - bf.p.z; // rotor plane ~ the follower's origin
        let r_eq = pf.rotor_radius_m * (pf.rotors as f64).sqrt();
        let over = physics::overlap(dx, dy, pt.platform_half_m, r_eq);
        // ground effect: platform (follower) and floor (both)
        let ge = |h: f64, r: f64| physics::cheeseman_bennett(h, r, ph.ground_effect_max);
        if ph.ground_effect {
            let floor_f = ge(ph.floor_d - bf.p.z, pf.rotor_radius_m);
            let plat_f = if rotor_height > 0.0 {
                1.0 + over * (ge(rotor_height, pf.rotor_radius_m) - 1.0)
            } else {
                1.0
            };
            forces.ground_effect_follower = floor_f.max(plat_f);
            forces.ground_effect_target = ge(ph.floor_d - bt.p.z, pt.rotor_radius_m);
        }
        // downwash of the follower on the platform
        let thrust_f = bf.thrust_n * forces.ground_effect_follower;
        if ph.downwash && rotor_height > 0.0 && thrust_f > 0.0 {
            let b0 = r_eq * std::f64::consts::FRAC_1_SQRT_2;
            // the wake leaves along the thrust axis; its centre reaches the platform offset
            let frac = physics::wake_fraction(
                rotor_height,
                b0,
                pt.platform_half_m,
                ph.wake_spread_deg.to_radians(),
            );
            let centred = physics::overlap(dx, dy, pt.platform_half_m, b0 + rotor_height * 0.2);
            forces.downwash_n = thrust_f * frac * centred * (-bf.n.z).max(0.0);
        }
        // turbulence near the carrier (OU processes)
        if ph.turbulence {
            let a = dt / ph.turbulence_tau_s;
            let s = (2.0 * a).sqrt();
            for k in 0..4 {
                let n: f64 = StandardNormal.sample(&mut self.rng);
                self.turb[k] += -self.turb[k] * a + s * n;
            }
            let near = if rotor_height > -0.2 && over > 0.0 || rotor_height > 0.0 {
                let horiz = (dx * dx + dy * dy).sqrt();
                (-(rotor_height.abs() / ph.turbulence_scale_m)).exp()
                    * (-(horiz / (pt.platform_half_m * 4.0))).exp()
            } else {
                0.0
            };
            let scale = ph.turbulence_sigma * pf.mass_kg * G * near;
            let tf = Vector3::new(self.turb[0], self.turb[1], self.turb[2]) * scale;
            forces.turbulence_follower_n = [tf.x, tf.y, tf.z];
            fext[f] += tf;
            // the wake's unsteadiness on the carrier: 10 % of the downwash
            forces.downwash_n *= 1.0 + 0.1 * self.turb[3];
        }
        fext[t] += Vector3::new(0.0, 0.0, forces.downwash_n.max(0.0));
        // contact: follower gear on the platform
        let reach = pt.platform_half_m + pf.gear_half_m;
        let inside = dx.abs() <= reach && dy.abs() <= reach;
        if gap > 0.0 && inside {
            self.was_above = true;
        }
        // clearly airborne again (5 cm): the next contact is a new touchdown (one per landing)
        if gap > 0.05 {
            self.lifted = true;
        }
        let pen = -gap;
        let k = ph.contact_stiffness * pf.mass_kg;
        let c = 2.0 * (k * pf.mass_kg).sqrt();
        let mut touching = false;
        if inside && pen > 0.0 && (pen < 0.05 || self.in_contact) {
            touching = true;
            let closing = bf.v.z - bt.v.z;
            if !self.in_contact && self.lifted {
                self.lifted = false;
                self.touchdown_ns = self.sim_ns;
                self.touchdown_dz_r = bt.v.z - bf.v.z;
                self.touchdown_offset = (dx * dx + dy * dy).sqrt();
                let edge = pt.platform_half_m - pf.gear_half_m;
                if dx.abs() > edge || dy.abs() > edge {
                    self.off_platform = true;
                }
                tracing::debug!(
                    dz_r = self.touchdown_dz_r,
                    offset = self.touchdown_offset,
                    "touchdown"
                );
            }
            let n = physics::normal_force(pen, closing, k, c);
            let fr = physics::friction(bf.v - bt.v, n, ph.friction, pf.mass_kg * 50.0);
            let on_f = Vector3::new(0.0, 0.0, -n) + fr;
            fext[f] += on_f;
            fext[t] -= on_f;
            forces.platform_normal_n = n;
        } else if self.was_above && !inside && pen > 0.02 {
            // fell past the platform's edge
            let horiz = dx.abs().max(dy.abs());
            if horiz < reach + 0.5 {
                self.off_platform = true;
            }
        }
        self.in_contact = touching;
        // floor
        for i in 0..VEHICLES {
            let b = &self.bodies[i];
            let pr = &self.presets[i];
            let pen = b.p.z + pr.gear_below_m - ph.floor_d;
            let m = pr.mass_kg + if i == t && touching { pf.mass_kg } else { 0.0 };
            let k = ph.contact_stiffness * m;
            let c = 2.0 * (k * m).sqrt();
            let n = physics::normal_force(pen, b.v.z, k, c);
            if n > 0.0 {
                let fr = physics::friction(b.v, n, ph.friction, m * 50.0);
                fext[i] += Vector3::new(0.0, 0.0, -n) + fr;
                forces.floor_normal_n[i] = n;
            }
        }
        for (fi, ext) in fext.iter_mut().zip(self.external.iter()) {
            *fi += ext;
        }
        let wind = Vector3::from(ph.wind_ned);
        let ge = [forces.ground_effect_target, forces.ground_effect_follower];
        for i in 0..VEHICLES {
            physics::integrate(
                &mut self.bodies[i],
                &self.presets[i],
                ge[i],
                wind,
                fext[i],
                dt,
            );
        }
        self.forces = forces;
    }

    /// The frame due now; None when a fault drops it (a random drop still returns it).
    fn make_frame(&mut self) -> Option<MocapSample> {
        let m = self.cfg.mocap.clone();
        let t_s = self.sim_ns as f64 * 1e-9;
        let mut bodies = [MocapBody {
            id: 0,
            position: [0.0; 3],
            quat_wxyz: [1.0, 0.0, 0.0, 0.0],
            tracked: false,
        }; VEHICLES];
        for (i, out) in bodies.iter_mut().enumerate() {
            let b = &self.bodies[i];
            let id = self.cfg.vehicle[i].body_id;
            let mut n3 = || -> Vector3<f64> {
                Vector3::new(
                    StandardNormal.sample(&mut self.rng),
                    StandardNormal.sample(&mut self.rng),
                    StandardNormal.sample(&mut self.rng),
                )
            };
            let p = b.p + n3() * m.position_sigma_m;
            let dq = UnitQuaternion::from_scaled_axis(n3() * m.attitude_sigma_rad);
            let q = dq * b.attitude();
            let lost = m
                .tracking_lost
                .iter()
                .any(|l| l[0] as i32 == id && t_s >= l[1] && t_s < l[2]);
            *out = MocapBody {
                id,
                position: [p.x, p.y, p.z],
                quat_wxyz: [q.w, q.i, q.j, q.k],
                tracked: !lost,
            };
        }
        let mut sample = MocapSample {
            frame_number: (self.next_frame % i32::MAX as u64) as i32,
            sim_ns: self.sim_ns,
            bodies,
        };
        if !self.faults.apply_frame(&mut sample) {
            return None;
        }
        let dropped = m.frame_drop_prob > 0.0 && self.rng.random::<f64>() < m.frame_drop_prob;
        if !dropped {
            if self.frames.len() >= 1000 {
                self.frames.pop_front();
            }
            self.frames.push_back(sample);
            self.last_frame = Some(sample);
        }
        Some(sample)
    }

    /// The ground truth now (seq and publish_ns left 0 for the publisher to fill).
    pub fn truth(&self) -> ArenaTruth {
        let mut bodies = [TrueBody::default(); VEHICLES];
        for (i, out) in bodies.iter_mut().enumerate() {
            let b = &self.bodies[i];
            let q = b.attitude();
            let px4 = &self.px4[i];
            *out = TrueBody {
                position: [b.p.x, b.p.y, b.p.z],
                velocity: [b.v.x, b.v.y, b.v.z],
                accel: [b.a.x, b.a.y, b.a.z],
                quat_wxyz: [q.w, q.i, q.j, q.k],
                thrust_n: b.thrust_n,
                armed: px4.armed() as u8,
                main_mode: ((px4.mode().custom_mode() >> 16) & 0xff) as u8,
                failsafe: px4.failsafe().is_some() as u8,
                landed_state: px4.landed_state(),
                _pad: [0; 4],
            };
        }
        ArenaTruth {
            seq: 0,
            publish_ns: 0,
            sim_ns: self.sim_ns,
            bodies,
            touchdown_sim_ns: self.touchdown_ns,
            touchdown_dz_r: self.touchdown_dz_r,
            touchdown_offset_m: self.touchdown_offset,
            in_contact: self.in_contact as u8,
            off_platform: self.off_platform as u8,
            _pad: [0; 2],
            fault_ack: 0,
        }
    }
}
