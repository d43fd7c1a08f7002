//! The motive items: Motive's identity and model definitions (preflight's own command
//! socket), and what the pipeline really receives on `mocap/frame` after mocap's decoding and
//! its up-axis conversion: the rate, each body's tracking and marker error, and the up axis
//! judged on resting bodies (a vehicle on the floor has its origin just above it and is level;
//! with the axes swapped a horizontal coordinate becomes the height).

use super::checklist::{item, Item, Status, NAMES};
use super::expected::{body_text, Expected};
use super::motion::{mean_speed, tilt_deg, REST_SPEED_MPS};
use super::natnet::{BodyRef, NatNetVersion, UpAxis};
use super::watch::Observed;
use perch_ipc::{BODY_FOLLOWER, BODY_TARGET};

/// The figure of an item that needs mocap's facts when it published none.
const NO_FACTS: &str = "not checked: mocap published no facts";

fn fmt_version(v: [u8; 4]) -> String {
    format!("{}.{}.{}.{}", v[0], v[1], v[2], v[3])
}

/// The motive items: the server's answers, the frame rate, and per body its tracking, marker
/// error and (at rest) the up axis.
pub(super) fn motive_items(exp: &Expected, obs: &Observed, out: &mut Vec<Item>) {
    let mocap = exp.mocap.as_ref().ok();
    const G: &str = "motive";
    // the server
    match (&exp.server, &obs.server) {
        (None, _) => out.push(item(
            G,
            "server",
            "answers",
            Status::Warn,
            "not checked: no command address",
            "set [preflight] natnet_server (or [mocap] server) to Motive's HOST:1510",
        )),
        (Some(addr), seen) => {
            let seen = seen.clone().unwrap_or_default();
            match &seen.info {
                None => out.push(item(
                    G,
                    "server",
                    "answers",
                    Status::Fail,
                    format!("no SERVERINFO from {addr} in {:.0} s", obs.seconds),
                    "in Motive: Streaming > Broadcast Frame Data on, command port 1510, the \
                     local interface on the lab network; a firewall passing UDP 1510/1511",
                )),
                Some((app, appv, nn)) => {
                    let mismatch = mocap.and_then(|m| m.natnet_version).filter(|v| {
                        NatNetVersion::from_bytes(*nn)
                            .is_none_or(|s| s.major != v.major || s.minor != v.minor)
                    });
                    let figure = format!(
                        "{app} {} speaking NatNet {} at {addr}",
                        fmt_version(*appv),
                        fmt_version(*nn)
                    );
                    out.push(match mismatch {
                        Some(v) => item(
                            G,
                            "server",
                            "answers",
                            Status::Fail,
                            format!("{figure}; [mocap] natnet_version = \"{v}\""),
                            format!(
                                "set [mocap] natnet_version = \"{}.{}\" (or \"auto\")",
                                nn[0], nn[1]
                            ),
                        ),
                        None => item(G, "server", "answers", Status::Pass, figure, ""),
                    });
                }
            }
            if seen.info.is_some() {
                match &seen.bodies {
                    None => out.push(item(
                        G,
                        "server",
                        "model definitions",
                        Status::Warn,
                        "no MODELDEF answer",
                        "Motive did not send its data descriptions: check its version and \
                         that rigid bodies exist",
                    )),
                    Some(_) if mocap.is_none() => {
                        for name in NAMES {
                            out.push(item(
                                G,
                                name,
                                "in model definitions",
                                Status::Skip,
                                NO_FACTS,
                                "see the facts items",
                            ));
                        }
                    }
                    Some(list) => {
                        let have: Vec<String> =
                            list.iter().map(|(n, id)| format!("{id} `{n}`")).collect();
                        let bodies = mocap.map_or(&[][..], |m| &m.bodies[..]);
                        for (i, b) in bodies.iter().enumerate() {
                            let found = list.iter().find(|(n, id)| match b {
                                BodyRef::Id(x) => id == x,
                                BodyRef::Name(x) => n == x,
                            });
                            out.push(match found {
                                Some((n, id)) => item(
                                    G,
                                    NAMES[i],
                                    "in model definitions",
                                    Status::Pass,
                                    format!("rigid body {id} `{n}`"),
                                    "",
                                ),
                                None => item(
                                    G,
                                    NAMES[i],
                                    "in model definitions",
                                    Status::Fail,
                                    format!(
                                        "{} not among Motive's rigid bodies [{}]",
                                        body_text(b),
                                        have.join(", ")
                                    ),
                                    format!(
                                        "create the {}'s rigid body in Motive with that Streaming \
                                         ID (or name), or set [mocap] {}_body_id to its id",
                                        NAMES[i], NAMES[i]
                                    ),
                                ),
                            });
                        }
                    }
                }
            }
        }
    }
    // the rate
    let n = obs.frames.len();
    let span_s = match (obs.frames.first(), obs.frames.last()) {
        (Some(a), Some(b)) if n > 1 => b.receive_ns.saturating_sub(a.receive_ns) as f64 * 1e-9,
        _ => 0.0,
    };
    let rate = if span_s > 0.0 {
        (n - 1) as f64 / span_s
    } else {
        0.0
    };
    let min = exp.cfg.min_rate_hz;
    out.push(if n < 2 {
        item(
            G,
            "frames",
            "data rate",
            Status::Fail,
            format!("{n} mocap frames in {:.0} s", obs.seconds),
            "no frames reach the pipeline: is `perch up` running, Motive streaming, and \
             [mocap] listen / multicast_group the address Motive sends to?",
        )
    } else {
        let st = if rate < min {
            Status::Fail
        } else {
            Status::Pass
        };
        item(
            G,
            "frames",
            "data rate",
            st,
            format!("{rate:.1} frames/s ({n} in {span_s:.1} s)"),
            format!("raise Motive's camera frame rate (100 Hz or more; below {min:.0} Hz fails)"),
        )
    });
    // per body: tracked, marker error, up axis
    for i in [BODY_TARGET, BODY_FOLLOWER] {
        let name = NAMES[i];
        if n == 0 {
            continue;
        }
        let tracked: Vec<_> = obs
            .frames
            .iter()
            .map(|f| f.bodies[i])
            .filter(|b| b.is_valid() && b.is_finite())
            .collect();
        let frac = tracked.len() as f64 / n as f64;
        out.push(item(
            G,
            name,
            "tracked",
            if frac >= 0.99 {
                Status::Pass
            } else if frac >= 0.9 {
                Status::Warn
            } else {
                Status::Fail
            },
            format!(
                "{:.1} % of {n} frames ({})",
                frac * 100.0,
                mocap.map_or_else(|| "body unknown".to_string(), |m| body_text(&m.bodies[i]))
            ),
            "Motive does not track the body: markers occluded or missing, the rigid body \
             disabled or not streamed, or the wrong id in [mocap]",
        ));
        if tracked.is_empty() {
            continue;
        }
        let err_mm =
            tracked.iter().map(|b| b.mean_error_m as f64).sum::<f64>() / tracked.len() as f64 * 1e3;
        let max = exp.cfg.marker_error_max_mm;
        out.push(item(
            G,
            name,
            "marker error",
            if err_mm <= max {
                Status::Pass
            } else if err_mm <= 2.0 * max {
                Status::Warn
            } else {
                Status::Fail
            },
            format!("mean {err_mm:.2} mm (bound {max:.1} mm)"),
            "recalibrate the cameras (wanding), clean or replace markers, re-create the rigid body",
        ));
        // up axis on a resting, disarmed vehicle
        let armed = obs
            .status
            .map(|s| s.vehicles[i].armed != 0)
            .unwrap_or(false);
        let last = tracked[tracked.len() - 1];
        let speed = mean_speed(tracked.iter());
        if armed || speed > REST_SPEED_MPS {
            out.push(item(
                G,
                name,
                "up axis",
                Status::Skip,
                format!("not at rest (armed {armed}, {speed:.2} m/s)"),
                "run the check with the vehicles disarmed on the floor",
            ));
            continue;
        }
        let Some(m) = mocap else {
            out.push(item(
                G,
                name,
                "up axis",
                Status::Skip,
                NO_FACTS,
                "see the facts items",
            ));
            continue;
        };
        let mean =
            |k: usize| tracked.iter().map(|b| b.position[k]).sum::<f64>() / tracked.len() as f64;
        let height = exp.cfg.floor_d - mean(2);
        let tilt = tilt_deg(last.quat_wxyz);
        let ok =
            (-0.05..=exp.cfg.rest_height_max_m).contains(&height) && tilt <= exp.cfg.tilt_max_deg;
        let other = match m.up_axis {
            UpAxis::Y => "Z",
            UpAxis::Z => "Y",
        };
        let cfg_axis = match m.up_axis {
            UpAxis::Y => "y",
            UpAxis::Z => "z",
        };
        out.push(item(
            G,
            name,
            "up axis",
            if ok { Status::Pass } else { Status::Fail },
            format!(
                "resting: origin {height:.2} m above the floor, tilt {tilt:.1} deg (up_axis = \"{cfg_axis}\")"
            ),
            format!(
                "a vehicle on the floor must be level and less than {:.1} m up: Motive streams \
                 another up axis than [mocap] up_axis = \"{cfg_axis}\" (set Motive's Streaming > \
                 Up Axis to {}, or up_axis = \"{}\"), or the ground plane is not set (Motive: \
                 Calibration > Ground Plane)",
                exp.cfg.rest_height_max_m,
                cfg_axis.to_uppercase(),
                other.to_lowercase()
            ),
        ));
    }
}
