//! The vehicle items, from the link (it owns the vehicles' UDP endpoints: a udpin-like peer,
//! the arena or mavlink-router's server endpoint, answers only the last sender, so a second
//! ground-station socket would steal the link's telemetry): `link/vehicles` (heartbeat, armed)
//! and `link/preflight` (the configured system id, autopilot, foreign system ids, the PX4
//! parameters, TIMESYNC). Without the pipeline up there is nothing to check: every vehicle item
//! fails with "is `perch up` running?".

use super::checklist::{item, Item, Status, NAMES};
use super::expected::Expected;
use super::params::check_param;
use super::vision::vision_item;
use super::watch::Observed;
use perch_ipc::{LinkPreflight, VehicleStatus, PREFLIGHT_PARAMS};

/// MAV_AUTOPILOT_PX4.
pub(super) const AUTOPILOT_PX4: u8 = 12;

/// The vehicle items of vehicle `i` (heartbeat, autopilot, disarmed, TIMESYNC), its
/// parameters and whether PX4 fuses vision.
pub(super) fn vehicle_items(
    exp: &Expected,
    obs: &Observed,
    i: usize,
    status: Option<VehicleStatus>,
    report: Option<LinkPreflight>,
    out: &mut Vec<Item>,
) {
    let name = NAMES[i];
    // the link's report first: it says which vehicles the link is configured with
    let (Some(st), Some(rep)) = (status, report) else {
        out.push(item(
            "vehicle",
            name,
            "heartbeat",
            Status::Fail,
            "no link/vehicles or link/preflight from the link",
            "is `perch up` running (with this --config / --ns), and the link process up?",
        ));
        return;
    };
    let Some(expected_id) = exp.system_ids[i] else {
        out.push(item(
            "vehicle",
            name,
            "configured",
            Status::Warn,
            "no [[link.vehicle]]",
            "add the vehicle to [link]",
        ));
        return;
    };
    let s = st.vehicles[i];
    let r = rep.vehicles[i];
    // heartbeat
    let hb = if s.heartbeats > 0 && s.link_ok != 0 {
        item(
            "vehicle",
            name,
            "heartbeat",
            Status::Pass,
            format!("system {expected_id}, {} heartbeats", s.heartbeats),
            "",
        )
    } else if r.foreign_heartbeats > 0 {
        item(
            "vehicle",
            name,
            "heartbeat",
            Status::Fail,
            format!("none from system {expected_id}; {} from system {} on this link", r.foreign_heartbeats, r.foreign_system_id),
            format!(
                "the vehicle's MAV_SYS_ID is {}: set MAV_SYS_ID = {expected_id} on it (and reboot), or [[link.vehicle]] system_id = {}",
                r.foreign_system_id, r.foreign_system_id
            ),
        )
    } else {
        item(
            "vehicle",
            name,
            "heartbeat",
            Status::Fail,
            format!(
                "no heartbeat from system {expected_id} ({} before it was lost)",
                s.heartbeats
            ),
            "check the vehicle is powered, its companion's MAVLink router forwards to the ground \
             station, and [[link.vehicle]] url is its address and port",
        )
    };
    let heard = hb.status == Status::Pass;
    out.push(hb);
    if !heard {
        return;
    }
    out.push(if r.autopilot == AUTOPILOT_PX4 {
        item("vehicle", name, "autopilot", Status::Pass, "PX4", "")
    } else {
        item(
            "vehicle",
            name,
            "autopilot",
            Status::Fail,
            format!("MAV_AUTOPILOT {}", r.autopilot),
            "perch speaks PX4's custom modes and parameters: fly PX4",
        )
    });
    out.push(if s.armed == 0 {
        item("vehicle", name, "disarmed", Status::Pass, "disarmed", "")
    } else {
        item(
            "vehicle",
            name,
            "disarmed",
            Status::Fail,
            "armed",
            "disarm it: the check runs with the vehicles on the floor, disarmed",
        )
    });
    // TIMESYNC
    out.push(if r.timesyncs == 0 {
        item("vehicle", name, "timesync", Status::Warn, "no TIMESYNC round trip yet",
             "the link asks at timesync_period_ms; PX4 answers TIMESYNC: check the link's log")
    } else {
        let ms = |ns: u64| ns as f64 / 1e6;
        let st = if ms(r.timesync_rtt_ns) <= exp.cfg.rtt_warn_ms { Status::Pass } else { Status::Warn };
        item("vehicle", name, "timesync", st,
             format!("round trip {:.1} ms (min {:.1}, max {:.1}, {} samples)", ms(r.timesync_rtt_ns), ms(r.timesync_rtt_min_ns), ms(r.timesync_rtt_max_ns), r.timesyncs),
             format!("more than {:.0} ms on the Wi-Fi: a congested channel or a far access point; setpoints and vision arrive late", exp.cfg.rtt_warn_ms))
    });
    // parameters
    let measured_delay_ms = measured_vision_delay_ms(obs, r.timesync_rtt_ns);
    for (k, p) in PREFLIGHT_PARAMS.iter().enumerate() {
        let reading = r.params[k];
        if !reading.is_read() {
            out.push(item("params", name, p, Status::Fail,
                          format!("not read ({} PARAM_REQUEST_READs sent)", r.param_requests),
                          "the vehicle did not answer PARAM_REQUEST_READ: is it PX4, and does its MAVLink router forward both ways?"));
            continue;
        }
        let (st, need, why) = check_param(exp, i, p, reading.value, measured_delay_ms);
        let shown = if reading.param_type == 9 {
            format!("{}", reading.value as f32)
        } else {
            format!("{}", reading.value)
        };
        out.push(Item {
            group: "params",
            subject: name.into(),
            check: (*p).into(),
            status: st,
            figure: format!("{shown} (needs {need})"),
            advice: why,
        });
    }
    // vision fused
    vision_item(exp, obs, i, out);
}

/// Mocap's frame age at publication (median) plus half the TIMESYNC round trip, ms.
fn measured_vision_delay_ms(obs: &Observed, rtt_ns: u64) -> Option<f64> {
    let mut ages: Vec<u64> = obs
        .frames
        .iter()
        .filter(|f| f.capture_ns != 0 && f.publish_ns >= f.capture_ns)
        .map(|f| f.publish_ns - f.capture_ns)
        .collect();
    if ages.is_empty() || rtt_ns == 0 {
        return None;
    }
    ages.sort_unstable();
    Some((ages[ages.len() / 2] + rtt_ns / 2) as f64 / 1e6)
}
