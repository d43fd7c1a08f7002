//! What the link reads for `perch preflight` (published on `link/preflight`): the link owns the
//! vehicles' MAVLink endpoints (a second ground station on the same UDP port would steal the
//! replies of a udpin-like peer such as mavlink-router's server endpoint or the arena), so the
//! parameters are read here and the check reads them over iceoryx2.
//!
//! - **Parameters.** Once a vehicle's HEARTBEAT is heard, PARAM_REQUEST_READ (by name) for each
//!   of [`PREFLIGHT_PARAMS`] not read yet or read more than [`PARAM_MAX_AGE_NS`] (10 s) ago,
//!   at most once per [`PARAM_PERIOD_NS`] (1 s) per parameter: 13 small messages a second at
//!   start, then 13 every 10 s. PX4 also sends PARAM_VALUE by itself when a value changes.
//! - **Decoding.** PX4 sends integer parameters bytewise (the int's bytes in PARAM_VALUE's
//!   float, MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE); ArduPilot casts them (C-style).
//!   [`crate::param::decode_param_value`] decodes bytewise unless the autopilot is ArduPilot.
//! - **Report** at 2 Hz: the parameters, the heartbeat's autopilot and type, heartbeats from
//!   a system id other than the configured one, the vehicle's LOCAL_POSITION_NED and the
//!   TIMESYNC round trips.

use crate::telemetry::Telemetry;
use mavlink::dialects::common::{MavMessage, PARAM_REQUEST_READ_DATA};
use perch_ipc::{VehicleReport, PREFLIGHT_PARAMS, PREFLIGHT_PARAM_COUNT};

/// A parameter is asked again at most this often while unanswered, ns.
pub const PARAM_PERIOD_NS: u64 = 1_000_000_000;
/// A parameter read longer ago than this is read again, ns.
pub const PARAM_MAX_AGE_NS: u64 = 10_000_000_000;
/// The report's period, ns.
pub const REPORT_NS: u64 = 500_000_000;
/// When each parameter of one vehicle was last asked for.
#[derive(Debug, Clone, Default)]
pub struct ParamReader {
    asked_ns: [u64; PREFLIGHT_PARAM_COUNT],
    /// PARAM_REQUEST_READs produced.
    pub requests: u64,
}

impl ParamReader {
    /// The PARAM_REQUEST_READs due at `now_ns` for a vehicle in this state (none before its
    /// first heartbeat).
    pub fn due(&mut self, now_ns: u64, t: &Telemetry) -> Vec<MavMessage> {
        if t.heartbeats == 0 {
            return Vec::new();
        }
        let mut out = Vec::new();
        for (k, name) in PREFLIGHT_PARAMS.iter().enumerate() {
            let r = &t.params[k];
            let stale = !r.is_read() || now_ns.saturating_sub(r.received_ns) > PARAM_MAX_AGE_NS;
            let asked_recently =
                self.asked_ns[k] != 0 && now_ns.saturating_sub(self.asked_ns[k]) < PARAM_PERIOD_NS;
            if stale && !asked_recently {
                self.asked_ns[k] = now_ns;
                self.requests += 1;
                out.push(MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
                    param_index: -1,
                    target_system: t.system_id,
                    target_component: t.component_id,
                    param_id: (*name).into(),
                }));
            }
        }
        out
    }
}

/// TIMESYNC round trips of one vehicle.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RoundTrips {
    /// The last, ns.
    pub last_ns: u64,
    /// The smallest, ns.
    pub min_ns: u64,
    /// The largest, ns.
    pub max_ns: u64,
    /// How many.
    pub count: u64,
}

impl RoundTrips {
    /// Adds one.
    pub fn add(&mut self, rtt_ns: u64) {
        self.min_ns = if self.count == 0 {
            rtt_ns
        } else {
            self.min_ns.min(rtt_ns)
        };
        self.max_ns = self.max_ns.max(rtt_ns);
        self.last_ns = rtt_ns;
        self.count += 1;
    }
}

/// The report of one vehicle, whose configured MAVLink system id is `system_id`.
pub fn report(
    t: &Telemetry,
    reader: &ParamReader,
    rtt: &RoundTrips,
    system_id: u8,
) -> VehicleReport {
    let p = t.local_position;
    VehicleReport {
        local_position: p.position.map(f64::from),
        local_position_ns: p.received_ns,
        local_positions: t.local_positions,
        timesync_rtt_ns: rtt.last_ns,
        timesync_rtt_min_ns: rtt.min_ns,
        timesync_rtt_max_ns: rtt.max_ns,
        timesyncs: rtt.count,
        foreign_heartbeats: t.foreign_heartbeats,
        param_requests: reader.requests,
        foreign_system_id: t.foreign_system_id,
        autopilot: t.autopilot,
        mav_type: t.mav_type,
        system_id,
        _pad: [0; 4],
        params: t.params,
    }
}

#[cfg(test)]
#[allow(clippy::float_cmp)]
mod tests {
    use super::*;
    use crate::param::tests::value;
    use mavlink::dialects::common::MavParamType;
    use mavlink::MavHeader;

    #[test]
    fn parameters_are_asked_after_the_heartbeat_then_again_only_when_unanswered_or_old() {
        let mut t = Telemetry::new(2, 1);
        let mut r = ParamReader::default();
        assert!(r.due(1, &t).is_empty(), "nothing before a heartbeat");
        t.heartbeats = 1;
        let first = r.due(1_000, &t);
        assert_eq!(first.len(), PREFLIGHT_PARAM_COUNT);
        let MavMessage::PARAM_REQUEST_READ(q) = &first[1] else {
            panic!("{first:?}")
        };
        assert_eq!(
            (q.target_system, q.target_component, q.param_index),
            (2, 1, -1)
        );
        assert_eq!(q.param_id.to_str().ok(), Some("EKF2_EV_CTRL"));
        assert!(
            r.due(500_000_000, &t).is_empty(),
            "not again within a second"
        );
        // one answer arrives (through the telemetry, as the receiver thread feeds it)
        let h = MavHeader {
            system_id: 2,
            component_id: 1,
            sequence: 0,
        };
        let msg = MavMessage::PARAM_VALUE(value(
            "EKF2_EV_CTRL",
            f32::from_bits(15),
            MavParamType::MAV_PARAM_TYPE_INT32,
        ));
        t.autopilot = 12;
        assert_eq!(t.on_message(&h, &msg, 900_000_000), crate::Incoming::Param);
        assert_eq!(t.params[1].value, 15.0);
        let again = r.due(1_100_000_000, &t);
        assert_eq!(
            again.len(),
            PREFLIGHT_PARAM_COUNT - 1,
            "the answered one is not asked"
        );
        // ten seconds later the answered one is old: asked again
        let later = r.due(11_000_000_000, &t);
        assert_eq!(later.len(), PREFLIGHT_PARAM_COUNT);
        let rep = report(&t, &r, &RoundTrips::default(), 2);
        assert_eq!(rep.params[1].value, 15.0);
        assert_eq!(
            rep.system_id, 2,
            "the configured system id travels with the report"
        );
        assert_eq!(rep.param_requests, 3 * PREFLIGHT_PARAM_COUNT as u64 - 1);
    }

    #[test]
    fn a_heartbeat_from_another_system_id_is_counted_with_its_id() {
        let mut t = Telemetry::new(2, 1);
        let h = MavHeader {
            system_id: 7,
            component_id: 1,
            sequence: 0,
        };
        let hb = crate::gcs_heartbeat();
        t.on_message(&h, &hb, 1);
        assert_eq!(
            (t.foreign_heartbeats, t.foreign_system_id, t.heartbeats),
            (1, 7, 0)
        );
        let mut rt = RoundTrips::default();
        rt.add(5);
        rt.add(3);
        rt.add(9);
        assert_eq!((rt.last_ns, rt.min_ns, rt.max_ns, rt.count), (9, 3, 9, 3));
    }
}
