//! `perch preflight`: the set-up mistakes that make a first real flight fail, caught before the
//! propellers spin. With the pipeline up, it watches for `[preflight] seconds` (4 s) and prints
//! a checklist, each item pass, warn, fail (or skip, for the optional geometry step) with the
//! figure behind it and what to change. Exit status 0 only when nothing fails.
//!
//! Where each figure comes from (decisions):
//! - **Motive's identity and model definitions**: preflight's own NatNet command socket to
//!   `[preflight] natnet_server` (default: `[mocap] server`:`command_port`): CONNECT ->
//!   SERVERINFO, REQUEST_MODELDEF -> MODELDEF, through perch-mocap's [`Session`]. Motive (and the
//!   arena) serve several command clients, so this never disturbs mocap's own session; frames
//!   that Motive unicasts to this socket meanwhile are ignored, and a DISCONNECT ends it.
//! - **Rate, tracking, marker error, up axis**: `mocap/frame`, i.e. what the pipeline really
//!   uses after mocap's decoding and its `up_axis` conversion (so a Y-up/Z-up mismatch shows).
//!   The up axis is judged on resting bodies (vehicle disarmed, body slower than 0.1 m/s): a
//!   vehicle on the floor has its origin just above it (height in [-0.05, rest_height_max_m])
//!   and is level (tilt under `tilt_max_deg`); with the axes swapped a horizontal coordinate
//!   becomes the height and at least one of the two vehicles shows it. (The vehicles' own
//!   ATTITUDE against mocap is not used: the link does not forward ATTITUDE.)
//! - **Vehicles and parameters**: `link/vehicles` (heartbeat, armed, landed state) and
//!   `link/preflight` (autopilot, foreign system ids, the PX4 parameters, LOCAL_POSITION_NED,
//!   TIMESYNC): the link owns the vehicles' UDP endpoints (a udpin-like peer, the arena or
//!   mavlink-router's server endpoint, answers only the last sender, so a second ground-station
//!   socket would steal the link's telemetry); it reads the parameters with
//!   PARAM_REQUEST_READ and forwards them (see perch-link's `preflight` module). Without the
//!   pipeline up there is nothing to check: every vehicle item fails with "is `perch up`
//!   running?".
//! - **Vision fused**: each LOCAL_POSITION_NED the link reported in the window against the
//!   mocap frame received nearest to it; the largest distance must be under
//!   `vision_tolerance_m` (5 cm).
//! - **Needed parameter values** ([`check_param`]): from perch's own configuration where one
//!   exists (MAV_SYS_ID = `[[link.vehicle]] system_id`; MPC_Z_VEL_MAX_DN >= the largest descent
//!   speed of the laws, MPC_Z_VEL_MAX_UP and MPC_XY_VEL_MAX >= positioning's speeds;
//!   EKF2_EV_DELAY within `ev_delay_tolerance_ms` of the measured vision delay = mocap's frame age
//!   at publication + half the TIMESYNC round trip), otherwise PX4 v1.14's documented meanings.

use perch_common::{Inlet, PerchNode, PipelineFile, Shutdown};
use perch_ipc::{
    LinkPreflight, MocapFrame, Topic, VehicleStatus, BODY_FOLLOWER, BODY_TARGET, PREFLIGHT_PARAMS,
    VEHICLES,
};
use perch_natnet::{BodyRef, NatNetVersion, Session, SessionConfig, UpAxis};
use serde::{Deserialize, Serialize};
use std::net::{SocketAddr, UdpSocket};
use std::path::Path;
use std::time::{Duration, Instant};

/// MAV_AUTOPILOT_PX4.
const AUTOPILOT_PX4: u8 = 12;
/// A body slower than this is at rest, m/s.
const REST_SPEED_MPS: f64 = 0.1;

/// `[preflight]`: the bounds of the checks. Every key has a default.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PreflightConfig {
    /// Motive's command address `HOST:PORT`; "" = `[mocap] server`:`command_port`.
    pub natnet_server: String,
    /// How long the check watches the pipeline, s.
    pub seconds: f64,
    /// Mocap frames per second below which the rate fails.
    pub min_rate_hz: f64,
    /// Mean marker error above which a body warns (fails above twice this), mm.
    pub marker_error_max_mm: f64,
    /// A resting vehicle's rigid-body origin is at most this far above the floor, m.
    pub rest_height_max_m: f64,
    /// The floor, NED D (m).
    pub floor_d: f64,
    /// A resting vehicle tilts less than this, degrees.
    pub tilt_max_deg: f64,
    /// LOCAL_POSITION_NED within this of mocap, m.
    pub vision_tolerance_m: f64,
    /// TIMESYNC round trip above which the link warns, ms.
    pub rtt_warn_ms: f64,
    /// EKF2_EV_DELAY within this of the measured vision delay, ms.
    pub ev_delay_tolerance_ms: f64,
    /// Geometry: z_r of the resting follower within this of the configured contact, m.
    pub geometry_tolerance_m: f64,
}

impl Default for PreflightConfig {
    fn default() -> Self {
        Self {
            natnet_server: String::new(),
            seconds: 4.0,
            min_rate_hz: 80.0,
            marker_error_max_mm: 1.0,
            rest_height_max_m: 0.6,
            floor_d: 0.0,
            tilt_max_deg: 10.0,
            vision_tolerance_m: 0.05,
            rtt_warn_ms: 30.0,
            ev_delay_tolerance_ms: 20.0,
            geometry_tolerance_m: 0.02,
        }
    }
}

/// The outcome of one item.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    /// As perch needs it.
    Pass,
    /// Flies, but not as intended: read the advice.
    Warn,
    /// Do not fly.
    Fail,
    /// Not checked (the optional geometry step when the follower is not on the platform).
    Skip,
}

impl Status {
    fn label(self) -> &'static str {
        match self {
            Status::Pass => "PASS",
            Status::Warn => "WARN",
            Status::Fail => "FAIL",
            Status::Skip => "skip",
        }
    }
}

/// One line of the checklist.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Item {
    /// motive, vehicle, params, vision, geometry.
    pub group: &'static str,
    /// What it is about: the server, `target`, `follower`.
    pub subject: String,
    /// The check (a parameter's name for the params group).
    pub check: String,
    /// The outcome.
    pub status: Status,
    /// The figure behind it.
    pub figure: String,
    /// What to change (empty when it passes).
    pub advice: String,
}

fn item(
    group: &'static str,
    subject: &str,
    check: &str,
    status: Status,
    figure: impl Into<String>,
    advice: impl Into<String>,
) -> Item {
    Item {
        group,
        subject: subject.into(),
        check: check.into(),
        status,
        figure: figure.into(),
        advice: if status == Status::Pass {
            String::new()
        } else {
            advice.into()
        },
    }
}

/// What perch's configuration expects.
#[derive(Debug, Clone)]
pub struct Expected {
    /// `[preflight]`.
    pub cfg: PreflightConfig,
    /// Motive's command address, if any is configured.
    pub server: Option<SocketAddr>,
    /// `[mocap] natnet_version` (None: auto).
    pub natnet_version: Option<NatNetVersion>,
    /// `[mocap] up_axis`.
    pub up_axis: UpAxis,
    /// `[mocap]` target and follower bodies.
    pub bodies: [BodyRef; VEHICLES],
    /// `[[link.vehicle]] system_id` by vehicle (None: not configured).
    pub system_ids: [Option<u8>; VEHICLES],
    /// The largest descent speed guidance commands (the laws' vmax), m/s.
    pub descent_mps: f64,
    /// Positioning's climb speed, m/s.
    pub climb_mps: f64,
    /// Positioning's horizontal speed, m/s.
    pub horizontal_mps: f64,
    /// z_r of the origins at contact: `platform_height_m + gear_offset_m`, m.
    pub contact_z_r_m: f64,
}

/// Reading the launch file or watching the pipeline failed.
#[derive(Debug, thiserror::Error)]
pub enum PreflightError {
    /// The launch file.
    #[error("{0}")]
    Config(String),
    /// iceoryx2.
    #[error("iceoryx2: {0}")]
    Ipc(String),
    /// The NatNet command socket.
    #[error("cannot open a UDP socket for the NatNet command channel: {0}")]
    Socket(std::io::Error),
}

impl Expected {
    /// What the launch file configures.
    pub fn from_file(file: &PipelineFile) -> Result<Self, PreflightError> {
        let cfg: PreflightConfig = file
            .section_or_default("preflight")
            .map_err(|e| PreflightError::Config(e.to_string()))?;
        let bad = |key: &str, why: &str| {
            PreflightError::Config(format!("{}: [preflight] {key}: {why}", file.path.display()))
        };
        if !(cfg.seconds >= 1.0 && cfg.seconds <= 60.0) {
            return Err(bad("seconds", "must be in [1, 60]"));
        }
        for (k, v) in [
            ("min_rate_hz", cfg.min_rate_hz),
            ("marker_error_max_mm", cfg.marker_error_max_mm),
            ("rest_height_max_m", cfg.rest_height_max_m),
            ("tilt_max_deg", cfg.tilt_max_deg),
            ("vision_tolerance_m", cfg.vision_tolerance_m),
            ("rtt_warn_ms", cfg.rtt_warn_ms),
            ("ev_delay_tolerance_ms", cfg.ev_delay_tolerance_ms),
            ("geometry_tolerance_m", cfg.geometry_tolerance_m),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return Err(bad(k, "must be finite and > 0"));
            }
        }
        let mocap = perch_mocap::MocapConfig::from_file(file)
            .map_err(|e| PreflightError::Config(e.to_string()))?;
        let server = if cfg.natnet_server.trim().is_empty() {
            match &mocap.source {
                perch_mocap::SourceConfig::Live {
                    command: Some(c), ..
                } => Some(c.server),
                _ => None,
            }
        } else {
            Some(
                cfg.natnet_server
                    .parse()
                    .map_err(|e| bad("natnet_server", &format!("`{}`: {e}", cfg.natnet_server)))?,
            )
        };
        let link = perch_link::LinkSettings::from_file(file)
            .map_err(|e| PreflightError::Config(e.to_string()))?;
        let mut system_ids = [None; VEHICLES];
        for v in &link.vehicles {
            system_ids[v.index] = Some(v.config.system_id);
        }
        let g = perch_guidance::GuidanceConfig::from_file(file)
            .map_err(|e| PreflightError::Config(e.to_string()))?;
        Ok(Self {
            cfg,
            server,
            natnet_version: mocap.natnet_version,
            up_axis: mocap.up_axis,
            bodies: [mocap.target.clone(), mocap.follower.clone()],
            system_ids,
            descent_mps: g.jerk_limited.vmax.max(g.bang_zero_bang.vmax),
            climb_mps: g.positioning.climb_speed,
            horizontal_mps: g.positioning.horizontal_speed,
            contact_z_r_m: g.platform_height_m + g.gear_offset_m,
        })
    }
}

/// What Motive's command channel said.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ServerSeen {
    /// SERVERINFO: application name, its version, its NatNet version.
    pub info: Option<(String, [u8; 4], [u8; 4])>,
    /// MODELDEF's rigid bodies (name, id).
    pub bodies: Option<Vec<(String, i32)>>,
}

/// Everything watched, for [`evaluate`].
#[derive(Debug, Clone, Default)]
pub struct Observed {
    /// How long it watched, s.
    pub seconds: f64,
    /// The command channel, when a server is configured.
    pub server: Option<ServerSeen>,
    /// Every mocap frame of the window.
    pub frames: Vec<MocapFrame>,
    /// The last `link/vehicles`.
    pub status: Option<VehicleStatus>,
    /// Every `link/preflight` of the window.
    pub reports: Vec<LinkPreflight>,
}

const NAMES: [&str; VEHICLES] = ["target", "follower"];

fn body_text(b: &BodyRef) -> String {
    match b {
        BodyRef::Id(id) => format!("id {id}"),
        BodyRef::Name(n) => format!("`{n}`"),
    }
}

fn fmt_version(v: [u8; 4]) -> String {
    format!("{}.{}.{}.{}", v[0], v[1], v[2], v[3])
}

/// A resting body's tilt (angle of its z axis from the vertical), degrees.
fn tilt_deg(q: [f64; 4]) -> f64 {
    let [w, x, y, _z] = q;
    // body z axis in NED: third column of the rotation matrix; its down component
    let zz = 1.0 - 2.0 * (x * x + y * y);
    let _ = w;
    zz.clamp(-1.0, 1.0).acos().to_degrees()
}

/// The speed of the mean velocity of some poses (finite differences of single frames are
/// noisy: 0.3 mm of noise at 100 Hz is several cm/s), m/s.
fn mean_speed<'a>(poses: impl Iterator<Item = &'a perch_ipc::BodyPose>) -> f64 {
    let (mut sum, mut n) = ([0.0f64; 3], 0usize);
    for p in poses {
        for (s, v) in sum.iter_mut().zip(p.velocity) {
            *s += v;
        }
        n += 1;
    }
    if n == 0 {
        return 0.0;
    }
    (sum.iter().map(|v| (v / n as f64).powi(2)).sum::<f64>()).sqrt()
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// The checklist from what was watched (pure: no clock, no I/O).
pub fn evaluate(exp: &Expected, obs: &Observed) -> Vec<Item> {
    let mut out = Vec::new();
    motive_items(exp, obs, &mut out);
    let status = obs.status;
    let report = obs.reports.last().copied();
    for i in [BODY_TARGET, BODY_FOLLOWER] {
        vehicle_items(exp, obs, i, status, report, &mut out);
    }
    geometry_item(exp, obs, &mut out);
    out
}

fn motive_items(exp: &Expected, obs: &Observed, out: &mut Vec<Item>) {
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
                    let mismatch = exp.natnet_version.filter(|v| {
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
                    Some(list) => {
                        let have: Vec<String> =
                            list.iter().map(|(n, id)| format!("{id} `{n}`")).collect();
                        for (i, b) in exp.bodies.iter().enumerate() {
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
                body_text(&exp.bodies[i])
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
        let mean =
            |k: usize| tracked.iter().map(|b| b.position[k]).sum::<f64>() / tracked.len() as f64;
        let height = exp.cfg.floor_d - mean(2);
        let tilt = tilt_deg(last.quat_wxyz);
        let ok =
            (-0.05..=exp.cfg.rest_height_max_m).contains(&height) && tilt <= exp.cfg.tilt_max_deg;
        let other = match exp.up_axis {
            UpAxis::Y => "Z",
            UpAxis::Z => "Y",
        };
        let cfg_axis = match exp.up_axis {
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

/// The needed value of one parameter: (status, what perch needs, why).
pub fn check_param(
    exp: &Expected,
    vehicle: usize,
    name: &str,
    v: f64,
    measured_delay_ms: Option<f64>,
) -> (Status, String, String) {
    use Status::*;
    let bit = |b: i64| (v as i64) & b != 0;
    match name {
        "MAV_SYS_ID" => match exp.system_ids[vehicle] {
            Some(id) if v.round() as i64 == i64::from(id) => (Pass, format!("{id}"), "the link's system_id".into()),
            Some(id) => (
                Fail,
                format!("{id}"),
                format!("[[link.vehicle]] system_id = {id}: set MAV_SYS_ID = {id} and reboot, or change system_id"),
            ),
            None => (Warn, "-".into(), "no [[link.vehicle]] for this vehicle".into()),
        },
        "EKF2_EV_CTRL" => {
            if !(bit(1) && bit(2)) {
                let missing = match (bit(1), bit(2)) {
                    (false, false) => "horizontal (1) and vertical (2) position are",
                    (false, true) => "horizontal position (1) is",
                    _ => "vertical position (2) is",
                };
                (Fail, "bits 1+2 (+8) = 11 or 15".into(),
                 format!("vision's {missing} not fused, so PX4's position is not mocap's: set EKF2_EV_CTRL = 15 (11 without velocity)"))
            } else if !bit(8) {
                (Warn, "bit 8 (yaw) too".into(),
                 "without vision yaw PX4 takes the heading from the magnetometer, disturbed indoors: add bit 8".into())
            } else {
                (Pass, "bits 1+2+8".into(), "EKF2 fuses vision position and yaw".into())
            }
        }
        "EKF2_HGT_REF" => {
            if v.round() as i64 == 3 {
                (Pass, "3 (vision)".into(), "the height from mocap".into())
            } else {
                (Warn, "3 (vision)".into(),
                 "a baro height drifts and is pushed by the follower's downwash near the carrier: set EKF2_HGT_REF = 3".into())
            }
        }
        "EKF2_EV_DELAY" => match measured_delay_ms {
            Some(m) if (v - m).abs() <= exp.cfg.ev_delay_tolerance_ms => (Pass, format!("~{m:.0} ms (measured)"), "the vision delay EKF2 compensates".into()),
            Some(m) => (Warn, format!("~{m:.0} ms (measured)"),
                         format!("EKF2 fuses vision as taken EKF2_EV_DELAY earlier; measured {m:.0} ms (Motive's latency + the link): set EKF2_EV_DELAY = {:.0}", m.round())),
            None if (0.0..=50.0).contains(&v) => (Pass, "0-50 ms".into(), "no delay measured; a plausible value".into()),
            None => (Warn, "0-50 ms".into(), "Motive + Wi-Fi is a few ms: a large EKF2_EV_DELAY fuses vision against an old estimate".into()),
        },
        "COM_OF_LOSS_T" => {
            if v > 1.0 {
                (Fail, "0.2-1.0 s".into(),
                 "PX4 flies the last setpoint (feed-forward included) until COM_OF_LOSS_T: at 1 m/s over the carrier that is 1 m per second: set COM_OF_LOSS_T <= 1.0 (0.5)".into())
            } else if v < 0.2 {
                (Warn, "0.2-1.0 s".into(), "shorter than a Wi-Fi stall: spurious offboard-loss failsafes mid-landing".into())
            } else {
                (Pass, "0.2-1.0 s".into(), "offboard loss detected quickly".into())
            }
        }
        "COM_OBL_RC_ACT" => match v as i64 {
            0 | 4 | 5 => (Pass, "0 Position, 4 Land or 5 Hold".into(), "on offboard loss the vehicle holds or lands where it is".into()),
            1 | 2 => (Fail, "0, 4 or 5".into(), "Altitude/Manual hold no position: the follower drifts over the carrier: set COM_OBL_RC_ACT = 5 (Hold)".into()),
            3 => (Fail, "0, 4 or 5".into(), "Return climbs and flies home across the other vehicle: set COM_OBL_RC_ACT = 5 (Hold)".into()),
            _ => (Fail, "0, 4 or 5".into(), "Terminate/Disarm drop the vehicle (onto the carrier): set COM_OBL_RC_ACT = 5 (Hold)".into()),
        },
        "COM_RC_IN_MODE" => match v as i64 {
            4 => (Pass, "4 (no sticks) or RC with a pilot".into(), "offboard without a transmitter (PX4 docs); abort/stop come from perch".into()),
            0 | 2 | 3 => (Warn, "4, or an RC in a safety pilot's hands".into(),
                          "PX4 refuses to arm and fails safe without the transmitter: keep it on and held, with COM_RCL_EXCEPT bit 4 (offboard), or set COM_RC_IN_MODE = 4".into()),
            1 => (Fail, "4 (or 0 with an RC)".into(), "1 = MAVLink joystick only: perch sends no MANUAL_CONTROL, PX4 refuses to arm (no manual control input): set COM_RC_IN_MODE = 4".into()),
            _ => (Fail, "4".into(), "not a COM_RC_IN_MODE value: set 4".into()),
        },
        "COM_DISARM_LAND" => {
            if v > 0.0 && v <= 5.0 {
                (Pass, "0-5 s".into(), "PX4 disarms on the platform if the link's disarm is lost".into())
            } else {
                (Warn, "0-5 s".into(), "auto-disarm after landing off or slow: a follower whose disarm is lost keeps its motors spinning on the platform: set 2".into())
            }
        }
        "COM_DISARM_PRFLT" => {
            if v <= 0.0 || v >= 5.0 {
                (Pass, ">= 5 s (or off)".into(), "positioning takes off after arming".into())
            } else {
                (Warn, ">= 5 s".into(), "PX4 may disarm a vehicle waiting for its take-off: set 10".into())
            }
        }
        "MPC_Z_VEL_MAX_DN" => {
            let need = exp.descent_mps;
            if v >= need {
                (Pass, format!(">= {need:.2} m/s"), "the laws' largest descent speed".into())
            } else {
                (Fail, format!(">= {need:.2} m/s"),
                 format!("PX4 clamps the descent to {v:.2} m/s: the follower lags the reference and the switching curve no longer holds: set MPC_Z_VEL_MAX_DN >= {need:.2} (or lower the laws' vmax)"))
            }
        }
        "MPC_Z_VEL_MAX_UP" => {
            let need = exp.climb_mps;
            if v >= need {
                (Pass, format!(">= {need:.2} m/s"), "positioning's climb and the abort".into())
            } else {
                (Fail, format!(">= {need:.2} m/s"), format!("PX4 clamps climbs below positioning's {need:.2} m/s: an abort climbs slower than planned"))
            }
        }
        "MPC_XY_VEL_MAX" => {
            let need = exp.horizontal_mps;
            if v >= need {
                (Pass, format!(">= {need:.2} m/s"), "positioning's horizontal speed".into())
            } else {
                (Fail, format!(">= {need:.2} m/s"), format!("PX4 clamps horizontal moves below positioning's {need:.2} m/s"))
            }
        }
        "MPC_LAND_SPEED" => {
            if v > 0.0 && v <= 1.0 {
                (Pass, "<= 1.0 m/s".into(), "a failsafe landing is gentle".into())
            } else {
                (Warn, "<= 1.0 m/s".into(), "a failsafe AUTO.LAND descends at this speed, maybe onto the carrier: set 0.7".into())
            }
        }
        _ => (Warn, "-".into(), "not checked".into()),
    }
}

fn vehicle_items(
    exp: &Expected,
    obs: &Observed,
    i: usize,
    status: Option<VehicleStatus>,
    report: Option<LinkPreflight>,
    out: &mut Vec<Item>,
) {
    let name = NAMES[i];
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

fn vision_item(exp: &Expected, obs: &Observed, i: usize, out: &mut Vec<Item>) {
    let name = NAMES[i];
    // the distinct LOCAL_POSITION_NED samples of the window
    let mut samples: Vec<(u64, [f64; 3])> = Vec::new();
    for r in &obs.reports {
        let v = r.vehicles[i];
        if v.local_position_ns != 0 && samples.last().is_none_or(|s| s.0 != v.local_position_ns) {
            samples.push((v.local_position_ns, v.local_position));
        }
    }
    let window_start = obs.frames.first().map_or(0, |f| f.receive_ns);
    samples.retain(|s| s.0 + 500_000_000 >= window_start);
    if samples.is_empty() {
        out.push(item(
            "vision",
            name,
            "fused",
            Status::Fail,
            format!("no LOCAL_POSITION_NED in {:.0} s", obs.seconds),
            "PX4 has no local position: vision is not fused (EKF2_EV_CTRL bits 1+2), the link \
             sends no vision for this body (is it tracked?), or PX4 does not stream \
             LOCAL_POSITION_NED",
        ));
        return;
    }
    let mut worst = 0.0f64;
    let mut worst_axis = [0.0f64; 3];
    let mut pairs = 0;
    for (t, p) in &samples {
        let near = obs
            .frames
            .iter()
            .filter(|f| f.bodies[i].is_valid())
            .min_by_key(|f| f.receive_ns.abs_diff(*t));
        if let Some(f) = near {
            if f.receive_ns.abs_diff(*t) > 200_000_000 {
                continue;
            }
            let m = f.bodies[i].position;
            let d = dist(*p, m);
            pairs += 1;
            if d > worst {
                worst = d;
                worst_axis = [p[0] - m[0], p[1] - m[1], p[2] - m[2]];
            }
        }
    }
    if pairs == 0 {
        out.push(item(
            "vision",
            name,
            "fused",
            Status::Fail,
            "no mocap frame beside PX4's positions",
            "the body is not tracked: see the motive items",
        ));
        return;
    }
    let tol = exp.cfg.vision_tolerance_m;
    let vertical = worst_axis[2].abs() > worst_axis[0].abs().max(worst_axis[1].abs());
    out.push(item(
        "vision",
        name,
        "fused",
        if worst <= tol { Status::Pass } else { Status::Fail },
        format!(
            "LOCAL_POSITION_NED within {worst:.3} m of mocap over {pairs} samples (bound {tol:.2} m; worst N/E/D {:+.3} {:+.3} {:+.3})",
            worst_axis[0], worst_axis[1], worst_axis[2]
        ),
        if vertical {
            "PX4's height is not mocap's: fuse vision height (EKF2_EV_CTRL bit 2, EKF2_HGT_REF = 3)"
        } else {
            "PX4's position is not mocap's: vision not fused or a frame mismatch (the link sends NED; check [mocap] up_axis and the body ids)"
        },
    ));
}

fn geometry_item(exp: &Expected, obs: &Observed, out: &mut Vec<Item>) {
    let both: Vec<_> = obs
        .frames
        .iter()
        .filter(|f| f.bodies[BODY_TARGET].is_valid() && f.bodies[BODY_FOLLOWER].is_valid())
        .collect();
    let Some(last) = both.last() else {
        out.push(item(
            "geometry",
            "follower",
            "on the platform",
            Status::Skip,
            "bodies not tracked",
            "",
        ));
        return;
    };
    let (t, f) = (last.bodies[BODY_TARGET], last.bodies[BODY_FOLLOWER]);
    let horiz =
        ((t.position[0] - f.position[0]).powi(2) + (t.position[1] - f.position[1]).powi(2)).sqrt();
    let z_r = t.position[2] - f.position[2];
    let still = [BODY_TARGET, BODY_FOLLOWER]
        .iter()
        .all(|&i| mean_speed(both.iter().map(|f| &f.bodies[i])) < REST_SPEED_MPS);
    if !(horiz < 0.3 && z_r > 0.0 && z_r < 0.6 && still) {
        out.push(item(
            "geometry",
            "follower",
            "on the platform",
            Status::Skip,
            format!("the follower is not resting on the platform ({horiz:.2} m aside, z_r {z_r:.2} m)"),
            "optional: set the follower on the carrier's platform and run again to check platform_height_m + gear_offset_m",
        ));
        return;
    }
    let mean = both
        .iter()
        .map(|f| f.bodies[BODY_TARGET].position[2] - f.bodies[BODY_FOLLOWER].position[2])
        .sum::<f64>()
        / both.len() as f64;
    let diff = mean - exp.contact_z_r_m;
    out.push(item(
        "geometry",
        "follower",
        "on the platform",
        if diff.abs() <= exp.cfg.geometry_tolerance_m { Status::Pass } else { Status::Fail },
        format!("z_r of the origins {mean:.3} m, configured contact {:.3} m ({diff:+.3} m)", exp.contact_z_r_m),
        format!(
            "set [guidance] platform_height_m + gear_offset_m (and [safety] contact_z_r_m) to the measured {mean:.3} m"
        ),
    ));
}

/// Motive's answers on our own command socket, within `timeout`.
pub fn probe_server(
    server: SocketAddr,
    version: Option<NatNetVersion>,
    timeout: Duration,
) -> Result<ServerSeen, PreflightError> {
    let bind = if server.is_ipv4() {
        "0.0.0.0:0"
    } else {
        "[::]:0"
    };
    let sock = UdpSocket::bind(bind).map_err(PreflightError::Socket)?;
    sock.set_read_timeout(Some(Duration::from_millis(50)))
        .map_err(PreflightError::Socket)?;
    let mut session = Session::new(SessionConfig::new(server, version, 0));
    let t0 = Instant::now();
    let mut buf = vec![0u8; 65536];
    while t0.elapsed() < timeout {
        let now = perch_common::now_ns();
        for d in session.poll(now) {
            let _ = sock.send_to(&d, server);
        }
        if let Ok((n, src)) = sock.recv_from(&mut buf) {
            if src == server {
                match perch_natnet::peek_message_id(&buf[..n]) {
                    Some(perch_natnet::message_id::FRAMEOFDATA) => session.heard(now),
                    _ => {
                        session.handle(&buf[..n], perch_common::now_ns());
                    }
                }
            }
        }
        if session.server_info().is_some() && session.bodies().is_some() {
            break;
        }
    }
    if session.connected() {
        let _ = sock.send_to(
            &perch_natnet::encode_empty(perch_natnet::message_id::DISCONNECT),
            server,
        );
    }
    Ok(ServerSeen {
        info: session.server_info().map(|i| {
            (
                i.sender.app_name.clone(),
                i.sender.app_version,
                i.sender.natnet_version,
            )
        }),
        bodies: session.bodies().map(<[_]>::to_vec),
    })
}

/// Watches the pipeline of namespace `ns` for `[preflight] seconds` (the NatNet probe runs
/// meanwhile).
pub fn observe(exp: &Expected, ns: &str, shutdown: &Shutdown) -> Result<Observed, PreflightError> {
    let node = PerchNode::new(&format!("preflight-{}", std::process::id()), ns)
        .map_err(|e| PreflightError::Ipc(e.to_string()))?;
    let ipc = |e: perch_ipc::OpenError| PreflightError::Ipc(e.to_string());
    let frames: Inlet<MocapFrame> = node.inlet_buffered(Topic::Frame, 256).map_err(ipc)?;
    let vehicles: Inlet<VehicleStatus> = node.inlet(Topic::Vehicles).map_err(ipc)?;
    let reports: Inlet<LinkPreflight> = node.inlet_buffered(Topic::Preflight, 16).map_err(ipc)?;
    let seconds = exp.cfg.seconds;
    let probe = exp.server.map(|s| {
        let v = exp.natnet_version;
        std::thread::spawn(move || probe_server(s, v, Duration::from_secs_f64(seconds.min(5.0))))
    });
    let mut obs = Observed {
        seconds,
        ..Observed::default()
    };
    let t0 = Instant::now();
    let mut first = true;
    while t0.elapsed().as_secs_f64() < seconds && !shutdown.requested() {
        frames.wait_event(Duration::from_millis(20));
        while let Some(f) = frames.next() {
            // the history sample may be old: keep the window's frames only
            if first && perch_common::now_ns().saturating_sub(f.receive_ns) > 500_000_000 {
                continue;
            }
            obs.frames.push(f);
        }
        first = false;
        if let Some(s) = vehicles.latest() {
            obs.status = Some(s);
        }
        while let Some(r) = reports.next() {
            obs.reports.push(r);
        }
    }
    if let Some(h) = probe {
        obs.server = Some(
            h.join()
                .map_err(|_| PreflightError::Ipc("the NatNet probe thread panicked".into()))??,
        );
    }
    Ok(obs)
}

/// `perch preflight`: watch, check, print; the exit status (0 only when nothing fails).
pub fn run(
    config: &Path,
    ns: &str,
    json: bool,
    shutdown: &Shutdown,
) -> Result<i32, PreflightError> {
    let file = PipelineFile::load(config).map_err(|e| PreflightError::Config(e.to_string()))?;
    let exp = Expected::from_file(&file)?;
    if !json {
        eprintln!(
            "perch preflight: watching namespace `{ns}` for {:.0} s ({})",
            exp.cfg.seconds,
            config.display()
        );
    }
    let obs = observe(&exp, ns, shutdown)?;
    let items = evaluate(&exp, &obs);
    let count = |s: Status| items.iter().filter(|i| i.status == s).count();
    let (pass, warn, fail, skip) = (
        count(Status::Pass),
        count(Status::Warn),
        count(Status::Fail),
        count(Status::Skip),
    );
    if json {
        let v = serde_json::json!({
            "items": items,
            "passed": pass,
            "warned": warn,
            "failed": fail,
            "skipped": skip,
            "ok": fail == 0,
        });
        println!("{v}");
    } else {
        print!("{}", render(&items));
        println!(
            "preflight: {fail} failed, {warn} warned, {pass} passed, {skip} skipped: {}",
            if fail == 0 {
                "ready to fly"
            } else {
                "do not fly"
            }
        );
    }
    Ok(if fail == 0 { 0 } else { 1 })
}

/// The checklist as text, one item a line and its advice below it.
pub fn render(items: &[Item]) -> String {
    let mut s = String::new();
    for it in items {
        s += &format!(
            "{:<4}  {:<8} {:<8} {:<20} {}\n",
            it.status.label(),
            it.group,
            it.subject,
            it.check,
            it.figure
        );
        if !it.advice.is_empty() && it.status != Status::Pass {
            s += &format!("{:<44}-> {}\n", "", it.advice);
        }
    }
    s
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use perch_ipc::{BodyPose, VehicleState};

    fn expected() -> Expected {
        Expected {
            cfg: PreflightConfig::default(),
            server: None,
            natnet_version: Some(NatNetVersion::V3_0),
            up_axis: UpAxis::Z,
            bodies: [BodyRef::Id(1), BodyRef::Id(2)],
            system_ids: [Some(1), Some(2)],
            descent_mps: 1.0,
            climb_mps: 0.5,
            horizontal_mps: 0.5,
            contact_z_r_m: 0.17,
        }
    }

    fn pose(id: i32, p: [f64; 3]) -> BodyPose {
        BodyPose {
            position: p,
            quat_wxyz: [1.0, 0.0, 0.0, 0.0],
            mean_error_m: 0.0002,
            id,
            valid: 1,
            ..BodyPose::default()
        }
    }

    fn frames(t: [f64; 3], f: [f64; 3], n: u64) -> Vec<MocapFrame> {
        (0..n)
            .map(|k| {
                let mut fr = MocapFrame {
                    seq: k + 1,
                    receive_ns: 1_000_000_000 + k * 10_000_000,
                    ..MocapFrame::default()
                };
                fr.capture_ns = fr.receive_ns - 4_000_000;
                fr.publish_ns = fr.receive_ns;
                fr.bodies = [pose(1, t), pose(2, f)];
                fr
            })
            .collect()
    }

    #[test]
    fn each_parameter_is_judged_with_its_reason() {
        let e = expected();
        let st = |name: &str, v: f64| check_param(&e, BODY_FOLLOWER, name, v, Some(8.0)).0;
        assert_eq!(st("MAV_SYS_ID", 2.0), Status::Pass);
        assert_eq!(st("MAV_SYS_ID", 1.0), Status::Fail);
        assert_eq!(st("EKF2_EV_CTRL", 15.0), Status::Pass);
        assert_eq!(st("EKF2_EV_CTRL", 3.0), Status::Warn, "no yaw");
        assert_eq!(st("EKF2_EV_CTRL", 0.0), Status::Fail);
        assert_eq!(st("EKF2_EV_CTRL", 13.0), Status::Fail, "no vertical");
        assert_eq!(st("EKF2_HGT_REF", 3.0), Status::Pass);
        assert_eq!(st("EKF2_HGT_REF", 0.0), Status::Warn);
        assert_eq!(st("EKF2_EV_DELAY", 5.0), Status::Pass);
        assert_eq!(st("EKF2_EV_DELAY", 80.0), Status::Warn);
        assert_eq!(st("COM_OF_LOSS_T", 0.5), Status::Pass);
        assert_eq!(st("COM_OF_LOSS_T", 5.0), Status::Fail);
        assert_eq!(st("COM_OF_LOSS_T", 0.05), Status::Warn);
        for (v, s) in [
            (0.0, Status::Pass),
            (4.0, Status::Pass),
            (5.0, Status::Pass),
        ] {
            assert_eq!(st("COM_OBL_RC_ACT", v), s);
        }
        for v in [1.0, 2.0, 3.0, 6.0, 7.0] {
            assert_eq!(st("COM_OBL_RC_ACT", v), Status::Fail, "{v}");
        }
        assert_eq!(st("COM_RC_IN_MODE", 4.0), Status::Pass);
        assert_eq!(st("COM_RC_IN_MODE", 0.0), Status::Warn);
        assert_eq!(st("COM_RC_IN_MODE", 1.0), Status::Fail);
        assert_eq!(st("COM_DISARM_LAND", 2.0), Status::Pass);
        assert_eq!(st("COM_DISARM_LAND", -1.0), Status::Warn);
        assert_eq!(st("COM_DISARM_PRFLT", 2.0), Status::Warn);
        assert_eq!(st("MPC_Z_VEL_MAX_DN", 1.5), Status::Pass);
        assert_eq!(
            st("MPC_Z_VEL_MAX_DN", 0.8),
            Status::Fail,
            "below the laws' 1.0 m/s"
        );
        assert_eq!(st("MPC_Z_VEL_MAX_UP", 0.3), Status::Fail);
        assert_eq!(st("MPC_XY_VEL_MAX", 0.3), Status::Fail);
        assert_eq!(st("MPC_LAND_SPEED", 1.5), Status::Warn);
        let (_, need, why) = check_param(&e, BODY_FOLLOWER, "MPC_Z_VEL_MAX_DN", 0.8, None);
        assert_eq!(need, ">= 1.00 m/s");
        assert!(why.contains("clamps the descent to 0.80 m/s"), "{why}");
    }

    #[test]
    fn resting_bodies_show_the_up_axis_and_the_geometry_step_runs_only_on_the_platform() {
        let e = expected();
        // correct: both on the floor, 2 m apart
        let obs = Observed {
            seconds: 4.0,
            frames: frames([0.0, 0.0, -0.25], [0.0, 2.0, -0.05], 300),
            ..Observed::default()
        };
        let items = evaluate(&e, &obs);
        let get = |items: &[Item], s: &str, c: &str| {
            items
                .iter()
                .find(|i| i.subject == s && i.check == c)
                .cloned()
                .unwrap()
        };
        assert_eq!(get(&items, "follower", "up axis").status, Status::Pass);
        assert_eq!(get(&items, "frames", "data rate").status, Status::Pass);
        assert_eq!(
            get(&items, "follower", "on the platform").status,
            Status::Skip
        );
        // without the link, every vehicle fails and says why
        let hb = get(&items, "target", "heartbeat");
        assert_eq!(hb.status, Status::Fail);
        assert!(hb.advice.contains("perch up"));
        // a Y-up stream read as Z-up: the follower 2 m up
        let obs = Observed {
            seconds: 4.0,
            frames: frames([0.0, -0.25, 0.0], [0.0, -0.05, -2.0], 300),
            ..Observed::default()
        };
        let up = get(&evaluate(&e, &obs), "follower", "up axis");
        assert_eq!(up.status, Status::Fail);
        assert!(up.figure.contains("2.00 m above"), "{}", up.figure);
        // the follower resting on the platform 0.20 m above the carrier's origin: 3 cm off
        let obs = Observed {
            seconds: 4.0,
            frames: frames([0.0, 0.0, -0.25], [0.0, 0.0, -0.45], 300),
            ..Observed::default()
        };
        let g = get(&evaluate(&e, &obs), "follower", "on the platform");
        assert_eq!(g.status, Status::Fail);
        assert!(g.advice.contains("0.200"), "{}", g.advice);
    }

    #[test]
    fn vision_follows_mocap_or_fails_naming_the_axis() {
        let e = expected();
        let fr = frames([0.0, 0.0, -0.25], [0.0, 2.0, -0.05], 300);
        let mut st = VehicleStatus::default();
        for v in st.vehicles.iter_mut() {
            *v = VehicleState {
                heartbeats: 5,
                link_ok: 1,
                ..VehicleState::default()
            };
        }
        let reports: Vec<LinkPreflight> = (0..8u64)
            .map(|k| {
                let mut r = LinkPreflight::default();
                let t = 1_000_000_000 + k * 400_000_000;
                r.vehicles[0].local_position = [0.0, 0.0, -0.25];
                r.vehicles[0].local_position_ns = t;
                r.vehicles[1].local_position = [0.0, 2.0, -0.05 + 0.3];
                r.vehicles[1].local_position_ns = t;
                for v in r.vehicles.iter_mut() {
                    v.autopilot = AUTOPILOT_PX4;
                }
                r
            })
            .collect();
        let obs = Observed {
            seconds: 4.0,
            frames: fr,
            status: Some(st),
            reports,
            server: None,
        };
        let items = evaluate(&e, &obs);
        let fused = |s: &str| {
            items
                .iter()
                .find(|i| i.group == "vision" && i.subject == s)
                .cloned()
                .unwrap()
        };
        assert_eq!(fused("target").status, Status::Pass);
        let f = fused("follower");
        assert_eq!(f.status, Status::Fail);
        assert!(f.advice.contains("height"), "{}", f.advice);
        // parameters not read: each fails, with the requests counted
        let p = items
            .iter()
            .find(|i| i.group == "params" && i.check == "EKF2_EV_CTRL")
            .unwrap();
        assert_eq!(p.status, Status::Fail);
        assert!(p.figure.contains("not read"));
    }
}
