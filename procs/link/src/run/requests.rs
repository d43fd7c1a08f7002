//! The operator's Start and Stop, the touchdown's disarm and the set-up requests: the offboard
//! protocol's COMMAND_LONGs per vehicle, their ACKs and their transitions.

use super::{Link, MSG_EXTENDED_SYS_STATE, MSG_LOCAL_POSITION_NED};
use crate::offboard::{FlightOut, HeartbeatView, Request};
use mavlink::dialects::common::{MavMessage, TIMESYNC_DATA};
use perch_common::now_ns;
use perch_ipc::{FlightState, OperatorOp, OperatorRequest, BODY_FOLLOWER};

impl Link {
    pub(super) fn flight_summary(&self) -> String {
        self.vehicles
            .iter()
            .zip(&self.flights)
            .map(|(v, f)| format!("{}: {}", v.spec.config.name, f.state()))
            .collect::<Vec<_>>()
            .join(", ")
    }

    pub(super) fn heartbeat_view(&self, k: usize, now: u64) -> HeartbeatView {
        let t = self.vehicles[k].telemetry();
        HeartbeatView {
            link_ok: t.link_ok(now, self.settings.config.heartbeat_timeout_ms * 1_000_000),
            armed: t.armed,
            custom_mode: t.custom_mode,
        }
    }

    pub(super) fn log_transition(&self, k: usize, out: &FlightOut) {
        let Some(t) = &out.transition else {
            return;
        };
        let name = &self.vehicles[k].spec.config.name;
        match t.to {
            FlightState::Refused => {
                tracing::error!(vehicle = %name, "flight {} -> {}: {}", t.from, t.to, t.why)
            }
            FlightState::LeftOffboard => {
                tracing::warn!(vehicle = %name, "flight {} -> {}: {}", t.from, t.to, t.why)
            }
            _ => tracing::info!(vehicle = %name, "flight {} -> {}: {}", t.from, t.to, t.why),
        }
    }

    pub(super) fn on_operator(&mut self, req: &OperatorRequest) {
        let now = now_ns();
        if self.last_operator_id == Some(req.id) {
            return;
        }
        self.last_operator_id = Some(req.id);
        let op = match OperatorOp::try_from(req.op) {
            Ok(op) => op,
            Err(e) => {
                self.dropped(format_args!("operator request {}: {e}", req.id));
                return;
            }
        };
        if !matches!(op, OperatorOp::Start | OperatorOp::Stop) {
            return; // land, abort, hold, resume are guidance's and safety's
        }
        // aged on arrival by this process's clock: a future stamp never passes
        if let Err(e) = req.age_on_arrival(now) {
            self.dropped(format_args!("operator {op} request {} {e}", req.id));
            return;
        }
        tracing::info!("operator request {}: {op}", req.id);
        for k in 0..self.vehicles.len() {
            let hb = self.heartbeat_view(k, now);
            let t = match op {
                OperatorOp::Start => {
                    let t = self.flights[k].start();
                    if t.is_none() {
                        tracing::warn!(
                            vehicle = %self.vehicles[k].spec.config.name,
                            "operator Start ignored: the flight is {}",
                            self.flights[k].state()
                        );
                    }
                    t
                }
                _ => self.flights[k].stop(now, &hb),
            };
            let out = FlightOut {
                send: None,
                transition: t,
            };
            self.log_transition(k, &out);
        }
    }

    pub(super) fn on_touchdown(&mut self, now: u64) {
        for k in 0..self.vehicles.len() {
            if self.vehicles[k].spec.index == BODY_FOLLOWER {
                let out = FlightOut {
                    send: None,
                    transition: self.flights[k].touchdown(now),
                };
                self.log_transition(k, &out);
            }
        }
    }

    pub(super) fn send_request(&mut self, k: usize, request: Request, confirmation: u8) {
        let v = &self.vehicles[k];
        let msg = request.message(
            v.spec.config.system_id,
            v.spec.config.component_id,
            confirmation,
        );
        let level_retry = confirmation > 0;
        if level_retry {
            tracing::info!(
                vehicle = %v.spec.config.name,
                "{}: retry {confirmation}",
                request.name()
            );
        } else {
            tracing::info!(vehicle = %v.spec.config.name, "{}: sent", request.name());
        }
        self.commands_sent += 1;
        self.write(k, &msg);
    }

    pub(super) fn protocol_tick(&mut self, now: u64) {
        let timesync_due = now >= self.next_timesync_ns;
        if timesync_due {
            self.next_timesync_ns += self.settings.config.timesync_period_ms * 1_000_000;
            if self.next_timesync_ns <= now {
                self.next_timesync_ns = now + self.settings.config.timesync_period_ms * 1_000_000;
            }
        }
        for k in 0..self.vehicles.len() {
            self.drain_events(k);
            let hb = self.heartbeat_view(k, now);
            let name = self.vehicles[k].spec.config.name.clone();
            // Heartbeat loss and recovery.
            if hb.link_ok != self.link_was_ok[k] {
                self.link_was_ok[k] = hb.link_ok;
                if hb.link_ok {
                    tracing::info!(vehicle = %name, "heartbeat seen: asking for the message rates");
                    let requests = self.message_requests();
                    self.setups[k].begin(&requests);
                } else if self.flights[k].engaged() {
                    tracing::error!(
                        vehicle = %name,
                        "vehicle LOST while {}: no heartbeat for {} ms",
                        self.flights[k].state(),
                        self.settings.config.heartbeat_timeout_ms
                    );
                } else if self.vehicles[k].telemetry().heartbeats > 0 {
                    tracing::warn!(
                        vehicle = %name,
                        "vehicle lost: no heartbeat for {} ms",
                        self.settings.config.heartbeat_timeout_ms
                    );
                }
            }
            // The offboard protocol.
            let out = self.flights[k].tick(now, &hb);
            self.log_transition(k, &out);
            if let Some((r, c)) = out.send {
                self.send_request(k, r, c);
            }
            // The message rates.
            if hb.link_ok {
                let s = self.setups[k].tick(now, &hb, self.rule);
                if let Some((r, c)) = s.send {
                    self.send_request(k, r, c);
                }
                if let Some(r) = s.accepted {
                    tracing::info!(vehicle = %name, "{r:?} accepted");
                }
                if let Some((_, why)) = s.refused {
                    tracing::warn!(vehicle = %name, "{why}: the vehicle keeps its own rate");
                }
            }
            // Our TIMESYNC request (tc1 = 0, ts1 = our time).
            if timesync_due && hb.link_ok {
                let v = &self.vehicles[k];
                let msg = MavMessage::TIMESYNC(TIMESYNC_DATA {
                    tc1: 0,
                    ts1: now_ns() as i64,
                    target_system: v.spec.config.system_id,
                    target_component: v.spec.config.component_id,
                });
                self.write(k, &msg);
            }
        }
    }

    pub(super) fn message_requests(&self) -> Vec<Request> {
        let r = self.settings.config.message_interval_hz;
        [
            (MSG_EXTENDED_SYS_STATE, r.extended_sys_state),
            (MSG_LOCAL_POSITION_NED, r.local_position_ned),
        ]
        .into_iter()
        .filter(|(_, hz)| *hz > 0.0)
        .map(|(message_id, hz)| Request::MessageInterval {
            message_id,
            interval_us: (1e6 / hz) as f32,
        })
        .collect()
    }
}
