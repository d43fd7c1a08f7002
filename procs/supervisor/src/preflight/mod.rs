//! `perch preflight`: the set-up mistakes that make a first real flight fail, caught before the
//! propellers spin. With the pipeline up, it watches for `[preflight] seconds` (4 s) and prints
//! a checklist, each item pass, warn, fail (or skip: the optional geometry step, or an item
//! whose expected value a process did not publish) with the figure behind it and what to
//! change. Exit status 0 only when nothing fails.
//!
//! Where each figure comes from (decisions):
//! - **What perch expects** ([`Expected`], the `facts` items): each process publishes what the
//!   check needs about itself, so the supervisor reads no process's configuration: mocap on
//!   `mocap/facts` (Motive's command address, the NatNet version, the up axis, the two bodies),
//!   guidance on `guidance/facts` (the highest descent speed of its laws, bang-bang's peak at
//!   its switching point included; positioning's climb and horizontal speeds; the contact
//!   `z_r`), the link on `link/preflight` (each vehicle's system id). A process that published
//!   nothing in the window fails its `facts` item saying so, and the items that need its facts
//!   are skipped.
//! - **Motive's identity and model definitions**: preflight's own NatNet command socket
//!   (module `natnet`) to `[preflight] natnet_server` (default: the address mocap publishes):
//!   CONNECT -> SERVERINFO, REQUEST_MODELDEF -> MODELDEF.
//! - **Rate, tracking, marker error, up axis**: `mocap/frame`, i.e. what the pipeline really
//!   uses after mocap's decoding and its `up_axis` conversion (so a Y-up/Z-up mismatch shows).
//!   The up axis is judged on resting bodies (vehicle disarmed, body slower than 0.1 m/s): a
//!   vehicle on the floor has its origin just above it (height in [-0.05, rest_height_max_m])
//!   and is level (tilt under `tilt_max_deg`); with the axes swapped a horizontal coordinate
//!   becomes the height and at least one of the two vehicles shows it. (The vehicles' own
//!   ATTITUDE against mocap is not used: the link does not forward ATTITUDE.)
//! - **Vehicles and parameters**: `link/vehicles` (heartbeat, armed, landed state) and
//!   `link/preflight` (autopilot, foreign system ids, the PX4 parameters, LOCAL_POSITION_NED,
//!   TIMESYNC): the link owns the vehicles' UDP endpoints; it reads the parameters with
//!   PARAM_REQUEST_READ and forwards them (see perch-link's `preflight` module).
//! - **Vision fused**: each LOCAL_POSITION_NED the link reported in the window against the
//!   mocap frame received nearest to it; the largest distance must be under
//!   `vision_tolerance_m` (5 cm).
//! - **Needed parameter values** ([`check_param`]): from the published facts where one applies,
//!   otherwise PX4 v1.14's documented meanings; EKF2_EV_DELAY against the measured vision delay
//!   = mocap's frame age at publication + half the TIMESYNC round trip.
//!
//! The modules, each one concern, none using another in a circle: `config` (`[preflight]`),
//! `natnet` (the socket to Motive), `watch` (the services), `expected` (the facts), `checklist`
//! (items and their text), the checks `motive`, `params`, `vehicle`, `vision`, `geometry`, and
//! this one, which runs them.

mod checklist;
mod config;
mod expected;
mod geometry;
mod motion;
mod motive;
mod natnet;
mod params;
mod vehicle;
mod vision;
mod watch;

#[cfg(test)]
mod tests;

pub use checklist::{render, Item, Status};
pub use config::{PreflightConfig, PreflightConfigError};
pub use expected::{mocap_expected, Expected, FactError, MocapExpected};
pub use natnet::{probe_server, ProbeError, ServerSeen};
pub use params::check_param;
pub use watch::{observe, ObserveError, Observed};

use perch_common::{ConfigError, PipelineFile, Shutdown};
use perch_ipc::{BODY_FOLLOWER, BODY_TARGET};
use std::path::Path;

/// `perch preflight` could not run its checks.
#[derive(Debug, thiserror::Error)]
pub enum PreflightError {
    /// The launch file could not be read.
    #[error(transparent)]
    Load(#[from] ConfigError),
    /// `[preflight]` is wrong.
    #[error(transparent)]
    Config(#[from] PreflightConfigError),
    /// Watching the pipeline failed.
    #[error(transparent)]
    Observe(#[from] ObserveError),
}

/// The checklist from what was watched (pure: no clock, no I/O).
pub fn evaluate(exp: &Expected, obs: &Observed) -> Vec<Item> {
    let mut out = Vec::new();
    expected::facts_items(exp, &mut out);
    motive::motive_items(exp, obs, &mut out);
    let status = obs.status;
    let report = obs.reports.last().copied();
    for i in [BODY_TARGET, BODY_FOLLOWER] {
        vehicle::vehicle_items(exp, obs, i, status, report, &mut out);
    }
    geometry::geometry_item(exp, obs, &mut out);
    out
}

/// `perch preflight`: watch, check, print; the exit status (0 only when nothing fails).
pub fn run(
    config: &Path,
    ns: &str,
    json: bool,
    shutdown: &Shutdown,
) -> Result<i32, PreflightError> {
    let file = PipelineFile::load(config)?;
    let cfg = PreflightConfig::from_file(&file)?;
    if !json {
        eprintln!(
            "perch preflight: watching namespace `{ns}` for {:.0} s ({})",
            cfg.seconds,
            config.display()
        );
    }
    let obs = observe(&cfg, ns, shutdown)?;
    let exp = Expected::new(cfg, &obs);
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
