//! What the link publishes of the vehicles: `link/vehicles` (heartbeat, mode, armed, landed,
//! link health, the flight state) and `link/preflight` (the parameter reads, the round trips).

use super::Link;
use perch_ipc::{FlightState, VehicleState, VehicleStatus, VEHICLES};

impl Link {
    pub(super) fn states(&mut self, now: u64) -> [VehicleState; VEHICLES] {
        let timeout_ns = self.settings.config.heartbeat_timeout_ms * 1_000_000;
        let mut out = [VehicleState::default(); VEHICLES];
        let (mut hb, mut rej, mut undec, mut send_err) = (0, 0, 0, 0);
        let (mut damaged, mut v1, mut unsigned, mut badsig) = (0, 0, 0, 0);
        let (mut foreign, mut peer_changes) = (0, 0);
        for v in &self.vehicles {
            let t = v.telemetry();
            let i = v.spec.index;
            hb += t.heartbeats;
            rej += t.rejected;
            undec += t.undecodable;
            damaged += t.damaged;
            v1 += t.mavlink1;
            unsigned += t.unsigned;
            badsig += t.bad_signature;
            foreign += t.foreign;
            peer_changes += t.peer_changes;
            send_err += v.send_errors();
            out[i] = VehicleState {
                last_heartbeat_ns: t.last_heartbeat_ns,
                heartbeats: t.heartbeats,
                setpoints_sent: self.setpoints_sent[i],
                vision_sent: self.vision_sent[i],
                rejected: t.refused(),
                custom_mode: t.custom_mode,
                system_id: t.system_id,
                base_mode: t.base_mode,
                system_status: t.system_status,
                armed: u8::from(t.armed),
                landed_state: t.landed_state,
                link_ok: u8::from(t.link_ok(now, timeout_ns)),
                link_hold: u8::from(self.stream.holding_vehicle(i)),
                flight: FlightState::Idle as u8,
            };
        }
        for (k, v) in self.vehicles.iter().enumerate() {
            out[v.spec.index].flight = self.flights[k].state() as u8;
        }
        self.counters.heartbeats_in = hb;
        self.counters.rejected = rej;
        self.counters.undecodable = undec;
        self.counters.damaged = damaged;
        self.counters.mavlink1 = v1;
        self.counters.unsigned = unsigned;
        self.counters.bad_signature = badsig;
        self.counters.foreign = foreign;
        self.counters.peer_changes = peer_changes;
        self.counters.send_errors = send_err;
        out
    }

    /// The pre-flight parameter reads due, and the `link/preflight` report every REPORT_NS.
    pub(super) fn preflight_tick(&mut self, now: u64) {
        for k in 0..self.vehicles.len() {
            let t = self.vehicles[k].telemetry();
            for m in self.param_readers[k].due(now, &t) {
                self.write(k, &m);
            }
        }
        if now < self.next_preflight_ns {
            return;
        }
        self.next_preflight_ns = now + crate::preflight::REPORT_NS;
        let mut vehicles = [perch_ipc::VehicleReport::default(); VEHICLES];
        for (k, v) in self.vehicles.iter().enumerate() {
            let t = v.telemetry();
            vehicles[v.spec.index] = crate::preflight::report(
                &t,
                &self.param_readers[k],
                &self.round_trips[k],
                v.spec.config.system_id,
            );
        }
        if let Err(e) = self
            .preflight
            .publish(|seq, publish_ns| perch_ipc::LinkPreflight {
                seq,
                publish_ns,
                vehicles,
            })
        {
            if let Some(n) = self.publish_log.hit(now) {
                tracing::warn!("{e} ({n} times since the last report)");
            }
        }
    }

    pub(super) fn publish_status(&mut self, states: [VehicleState; VEHICLES], now: u64) {
        let operator_ack = self.last_operator_id.map_or(0, perch_ipc::ack);
        if let Err(e) = self.status.publish(|seq, publish_ns| VehicleStatus {
            seq,
            publish_ns,
            vehicles: states,
            operator_ack,
            _pad: [0; 4],
        }) {
            if let Some(n) = self.publish_log.hit(now) {
                tracing::warn!("{e} ({n} times since the last report)");
            }
        }
        self.last_status = Some(states);
        self.last_status_ns = now;
    }
}
