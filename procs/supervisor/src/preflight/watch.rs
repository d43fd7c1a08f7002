//! Watching the pipeline: every mocap frame, the vehicles' status, the link's reports and the
//! processes' facts of the window, while the NatNet probe asks Motive itself.

use super::config::PreflightConfig;
use super::natnet::{probe_server, NatNetVersion, ProbeError, ServerSeen};
use perch_common::{Inlet, NodeError, PerchNode, Shutdown};
use perch_ipc::{
    GuidanceFacts, LinkPreflight, MocapFacts, MocapFrame, OpenError, Topic, VehicleStatus,
};
use std::time::{Duration, Instant};

/// How long the watch waits for `mocap/facts` (Motive's address and NatNet version) before it
/// probes `[preflight] natnet_server` without them, s. Mocap publishes at 1 Hz with history 1,
/// so a running mocap's facts arrive at once.
const FACTS_WAIT_S: f64 = 1.5;

/// Everything watched, for [`evaluate`](super::evaluate).
#[derive(Debug, Clone, Default)]
pub struct Observed {
    /// How long it watched, s.
    pub seconds: f64,
    /// The command channel, when a server was probed.
    pub server: Option<ServerSeen>,
    /// Every mocap frame of the window.
    pub frames: Vec<MocapFrame>,
    /// The last `link/vehicles`.
    pub status: Option<VehicleStatus>,
    /// Every `link/preflight` of the window.
    pub reports: Vec<LinkPreflight>,
    /// The last `mocap/facts` (None: mocap published none).
    pub mocap: Option<MocapFacts>,
    /// The last `guidance/facts` (None: guidance published none).
    pub guidance: Option<GuidanceFacts>,
}

/// Watching the pipeline failed.
#[derive(Debug, thiserror::Error)]
pub enum ObserveError {
    /// The iceoryx2 node.
    #[error("iceoryx2: {0}")]
    Node(#[from] NodeError),
    /// A service.
    #[error("iceoryx2: {0}")]
    Open(#[from] OpenError),
    /// The NatNet command socket.
    #[error(transparent)]
    Probe(#[from] ProbeError),
    /// The thread of the NatNet probe.
    #[error("the NatNet probe thread panicked")]
    ProbePanicked,
}

/// The NatNet version mocap is configured with (None: auto, or not published or not one this
/// build decodes: the probe then takes SERVERINFO's).
fn facts_version(m: Option<&MocapFacts>) -> Option<NatNetVersion> {
    let [major, minor] = m?.natnet_version;
    NatNetVersion::from_bytes([major, minor, 0, 0])
}

/// Watches the pipeline of namespace `ns` for `[preflight] seconds`; the NatNet probe runs
/// meanwhile, at Motive's command address ([`PreflightConfig::command_server`]) as soon as it
/// is known.
pub fn observe(
    cfg: &PreflightConfig,
    ns: &str,
    shutdown: &Shutdown,
) -> Result<Observed, ObserveError> {
    let node = PerchNode::new(&format!("preflight-{}", std::process::id()), ns)?;
    let frames: Inlet<MocapFrame> = node.inlet_buffered(Topic::Frame, 256)?;
    let vehicles: Inlet<VehicleStatus> = node.inlet(Topic::Vehicles)?;
    let reports: Inlet<LinkPreflight> = node.inlet_buffered(Topic::Preflight, 16)?;
    let mocap: Inlet<MocapFacts> = node.inlet(Topic::MocapFacts)?;
    let guidance: Inlet<GuidanceFacts> = node.inlet(Topic::GuidanceFacts)?;
    let seconds = cfg.seconds;
    let mut obs = Observed {
        seconds,
        ..Observed::default()
    };
    let mut probe = None;
    let mut probed = false;
    let t0 = Instant::now();
    let mut first = true;
    loop {
        let elapsed = t0.elapsed().as_secs_f64();
        if let Some(m) = mocap.latest() {
            obs.mocap = Some(m);
        }
        if let Some(g) = guidance.latest() {
            obs.guidance = Some(g);
        }
        // the probe starts once Motive's address and version are known (or given)
        if !probed && (obs.mocap.is_some() || elapsed >= FACTS_WAIT_S) {
            probed = true;
            let version = facts_version(obs.mocap.as_ref());
            let timeout = Duration::from_secs_f64((seconds - elapsed).clamp(1.0, 5.0));
            probe = cfg
                .command_server(obs.mocap.as_ref())
                .map(|s| std::thread::spawn(move || probe_server(s, version, timeout)));
        }
        if elapsed >= seconds || shutdown.requested() {
            break;
        }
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
        obs.server = Some(h.join().map_err(|_| ObserveError::ProbePanicked)??);
    }
    Ok(obs)
}
