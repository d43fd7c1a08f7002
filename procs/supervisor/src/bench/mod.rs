//! `perch bench`: the machine's limits and the pipeline's figures, measured in one run.
//!
//! 1. The bare baseline, for `seconds` each, one after the other: a bare absolute-deadline
//!    100 Hz timer loop (a thread of this process, sleeping to each deadline, with guidance's
//!    real-time settings) and a bare iceoryx2 publish+notify hop between two processes (a child
//!    `perch __hop-sender` publishes at 100 Hz; this process blocks on the event and records
//!    now - publish time).
//! 2. The pipeline, for `seconds` after a warm-up: the launch file's processes in an isolated
//!    copy (own namespace, own UDP ports) fed by the two-body NatNet sender, while this process
//!    plays both vehicles' UDP endpoints and timestamps every MAVLink datagram the link writes.
//! 3. The bare baseline again, half as long (2-10 s each), so the pipeline is bracketed: a VM's
//!    speed changes within minutes, and the report gives the ratios against both brackets.
//!
//! Figures of the pipeline come from the processes' own stats and from the datagrams seen at the
//! vehicle ports. Both cover the measured window only: the processes are started with
//! `PERCH_FIGURES_FROM_NS` at the end of the warm-up, when their histograms drop what they hold
//! (start-up, first connections) and start again. Beside them the bench reads every frame,
//! setpoint and command the pipeline publishes, to pair each MAVLink datagram with the NatNet
//! datagram it came from ([`motion`]: `motion_to_setpoint`, `motion_to_vision`).
//!
//! `--pairs N` runs N landing pairs side by side in step 2, each its own pipeline instance
//! (the launch file isolated again: own namespace, own UDP ports, own NatNet sender and vehicle
//! endpoints), as a lab flies separate vehicle pairs from one station: pairs share only the
//! machine, so one that fails does not take the others down, and each maps onto its own Motive
//! rigid bodies and PX4s. The report gives every pair's figures (`pair_figures`; the first's
//! also at the top level) and the CPU per process, per pair, of all pairs and of the station.

mod motion;
mod remote;
mod tap;

use crate::client::frame_lock_json;
use crate::launch::{resolve_command, write_isolated, IsolatedPorts, LaunchFile};
use crate::load::{Load, LoadError};
use motion::{motion_to_setpoint, motion_to_vision, Published, Window};
use perch_common::{now_ns, Figures, Inlet, PerchNode, PeriodicTimer, Reader, Shutdown};
use perch_ipc::{BenchHop, Command, LoopFigures, MocapFrame, ProcessStats, Setpoint, Topic};
use serde_json::{json, Value};
use std::net::UdpSocket;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::Child;
use std::time::Duration;

pub use tap::mavlink2_ids;

/// Running the bench failed.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// The iceoryx2 node.
    #[error("bench set-up failed: {0}")]
    Node(#[from] perch_common::NodeError),
    /// A service.
    #[error("bench set-up failed: {0}")]
    Open(#[from] perch_ipc::OpenError),
    /// Publishing the bare hop's sample.
    #[error("bench set-up failed: {0}")]
    Publish(#[from] perch_common::PublishError),
    /// The isolated copy of the launch file.
    #[error("bench set-up failed: {0}")]
    Launch(#[from] crate::launch::LaunchError),
    /// The isolated copy of the launch file.
    #[error("bench set-up failed: {0}")]
    Isolate(#[from] crate::launch::IsolateError),
    /// Where this executable is (to start the hop sender).
    #[error("bench set-up failed: cannot find this executable: {0}")]
    Exe(std::io::Error),
    /// A UDP socket of the vehicle tap.
    #[error("bench set-up failed: cannot bind the vehicle tap: {0}")]
    Tap(std::io::Error),
    /// The launch file lacks a process the bench runs.
    #[error("bench set-up failed: the launch file has no process `{0}` for the bench")]
    NoProcess(String),
    /// A process could not be started.
    #[error("bench set-up failed: cannot start `{what}`: {cause}")]
    Start {
        /// The command (or the view client's shell line).
        what: String,
        /// The OS's reason.
        cause: std::io::Error,
    },
    /// A measuring thread panicked.
    #[error("bench set-up failed: the {0} panicked")]
    Panicked(&'static str),
    /// The bridge and its remote host (`--bridge`).
    #[error("bench --bridge: {0}")]
    Bridge(String),
    /// The background load (`--load`) failed.
    #[error(transparent)]
    Load(#[from] LoadError),
}

/// `perch __hop-sender`: the sending half of the bare hop.
pub fn hop_sender(ns: &str, seconds: f64) -> Result<i32, BenchError> {
    let node = PerchNode::new("bench-hop-sender", ns)?;
    let mut out = node.outlet::<BenchHop>(Topic::BenchHop)?;
    let mut timer = PeriodicTimer::new(Duration::from_millis(10));
    let n = (seconds * 100.0) as u64;
    for _ in 0..n {
        timer.wait();
        out.publish(|seq, now| BenchHop {
            seq,
            publish_ns: now,
            ..Default::default()
        })?;
    }
    Ok(0)
}

fn figures_json(f: &Figures) -> Value {
    json!({"count": f.count(), "missed": f.missed(),
        "p50_us": f.quantile(0.5) as f64 / 1e3, "p99_us": f.quantile(0.99) as f64 / 1e3,
        "p999_us": f.quantile(0.999) as f64 / 1e3, "max_us": f.quantile(1.0) as f64 / 1e3})
}

fn wire_json(f: &LoopFigures) -> Value {
    json!({"count": f.count, "missed": f.missed,
        "p50_us": f.p50_ns as f64 / 1e3, "p99_us": f.p99_ns as f64 / 1e3,
        "p999_us": f.p999_ns as f64 / 1e3, "max_us": f.max_ns as f64 / 1e3})
}

/// The bare baseline: timer lateness, then hop latency, one after the other, each alone (run
/// side by side, the timer thread's wake-ups kept the receiving CPU awake whenever the hop's
/// phase fell near them, and the hop's p50 flipped between ~11 and ~40 us from run to run on
/// a 2-core VM).
fn baseline(
    seconds: f64,
    rt: perch_common::RtConfig,
    shutdown: &Shutdown,
) -> Result<(Figures, Figures), BenchError> {
    let timer_thread = std::thread::spawn(move || {
        // the same real-time settings as the guidance loop, so the two are comparable
        rt.apply("bench-bare-timer");
        let mut f = Figures::new("bare-timer", 10_000_000);
        let mut t = PeriodicTimer::new(Duration::from_millis(10));
        for _ in 0..(seconds * 100.0) as u64 {
            let tick = t.wait();
            f.record(tick.lateness_ns);
            if tick.lateness_ns >= 10_000_000 {
                f.miss(1);
            }
        }
        f
    });
    let timer = timer_thread
        .join()
        .map_err(|_| BenchError::Panicked("timer thread"))?;
    let hop = bare_hop(seconds, "b", shutdown)?;
    Ok((timer, hop))
}

/// The bare hop: a `perch __hop-sender` process publishes and notifies at 100 Hz, this one
/// waits on the listener and takes the sample (namespace suffix `tag`).
fn bare_hop(seconds: f64, tag: &str, shutdown: &Shutdown) -> Result<Figures, BenchError> {
    let ns = format!("bench{}{tag}", std::process::id());
    let node = PerchNode::new("bench", &ns)?;
    let inlet: Inlet<BenchHop> = node.inlet_buffered(Topic::BenchHop, 16)?;
    let exe = std::env::current_exe().map_err(BenchError::Exe)?;
    let mut sender = std::process::Command::new(exe)
        .args(["__hop-sender", "--seconds", &seconds.to_string()])
        .env(perch_ipc::NAMESPACE_ENV, &ns)
        .spawn()
        .map_err(|cause| BenchError::Start {
            what: "perch __hop-sender".into(),
            cause,
        })?;
    let mut hop = Figures::new("bare-hop", 0);
    let until = now_ns() + ((seconds + 3.0) * 1e9) as u64;
    loop {
        inlet.wait_event(Duration::from_millis(100));
        let now = now_ns();
        while let Some(m) = inlet.next() {
            hop.record(now.saturating_sub(m.publish_ns));
        }
        if matches!(sender.try_wait(), Ok(Some(_))) || now > until || shutdown.requested() {
            break;
        }
    }
    let _ = sender.kill();
    let _ = sender.wait();
    Ok(hop)
}

/// How long the baseline after the pipeline (timer loop, then hop) runs, each, for a bench of
/// `seconds`.
fn after_seconds(seconds: f64) -> f64 {
    (seconds / 2.0).clamp(2.0, 10.0)
}

/// The hop's drift over the run (p50 after / p50 before) beyond which the machine's speed
/// changed too much for the ratios to mean much; the report says so.
const DRIFT_WARN: f64 = 1.4;

/// Each pair's processes' first stats sample published at or after `t_ns` (they publish at 1
/// Hz), none for a process that published none within `timeout` after `t_ns`; the pairs'
/// other readers are drained meanwhile.
fn stats_at(
    pairs: &mut [PairReaders],
    t_ns: u64,
    timeout: Duration,
) -> Vec<Vec<Option<ProcessStats>>> {
    let until = t_ns + timeout.as_nanos() as u64;
    let mut found: Vec<Vec<Option<ProcessStats>>> =
        pairs.iter().map(|p| vec![None; p.stats.len()]).collect();
    loop {
        for (p, found) in pairs.iter_mut().zip(found.iter_mut()) {
            p.drain();
            for (r, f) in p.stats.iter().zip(found.iter_mut()) {
                let (Some(r), None) = (r, &f) else { continue };
                // older samples (before `t_ns`) are read and dropped; later ones stay buffered
                while let Some(s) = r.next() {
                    if s.publish_ns >= t_ns {
                        *f = Some(s);
                        break;
                    }
                }
            }
        }
        if found.iter().flatten().all(Option::is_some) || now_ns() >= until {
            return found;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn stop_children(children: &mut [(String, Child)]) {
    for (_, c) in children.iter_mut().rev() {
        // SAFETY: kill(2) on our own unreaped child.
        unsafe { libc::kill(c.id() as libc::pid_t, libc::SIGTERM) };
    }
    let until = now_ns() + 3_000_000_000;
    for (_, c) in children.iter_mut().rev() {
        while matches!(c.try_wait(), Ok(None)) && now_ns() < until {
            std::thread::sleep(Duration::from_millis(5));
        }
        let _ = c.kill();
        let _ = c.wait();
    }
}

/// The processes of the pipeline that the bench runs (the NatNet sender stands in for Motive).
const BENCH_PROCESSES: &[&str] = &["natnet-sim", "mocap", "guidance", "safety", "link"];

/// The live view in the bench (`perch bench --view`): perch-view runs beside the pipeline,
/// and `client` (a shell command, `{url}` replaced by the view's `ws://` address), when given,
/// is started with it: a Foxglove client connected through the measured window.
#[derive(Debug, Clone, Default)]
pub struct BenchView {
    /// The client's command line.
    pub client: Option<String>,
}

/// Runs the bench and returns its report as JSON; with `load`, everything (both baselines and
/// the pipeline) runs beside that load ([`crate::load`]), and the report's `load` says what it
/// was and what it got.
#[allow(clippy::too_many_arguments)]
pub fn run(
    config: &Path,
    seconds: f64,
    pairs: usize,
    view: Option<&BenchView>,
    bridge: bool,
    load: Option<Load>,
    shutdown: &Shutdown,
) -> Result<Value, BenchError> {
    let background = load.map(crate::load::start).transpose()?;
    let report = measure(config, seconds, pairs, view, bridge, shutdown);
    let load = background.map(|b| b.finish()).transpose()?;
    let mut report = report?;
    report["load"] = load.unwrap_or(Value::Null);
    Ok(report)
}

/// One landing pair in the bench: an isolated pipeline instance (its own namespace, its own
/// UDP ports, its own NatNet sender) and the vehicle endpoints that stand in for its two PX4s.
struct Pair {
    ns: String,
    children: Vec<(String, Child)>,
    /// Each tapped vehicle's index in the commands (its `[[link.vehicle]]` name).
    vehicle_index: Vec<usize>,
    /// The link's `vision_every`.
    vision_every: u64,
}

/// What the bench reads of one pair while it runs.
struct PairReaders {
    stats: Vec<Option<Reader<ProcessStats>>>,
    frames: Option<Reader<MocapFrame>>,
    setpoints: Option<Reader<Setpoint>>,
    commands: Option<Reader<Command>>,
    published: Published,
}

impl PairReaders {
    /// A subscriber buffer holds 2.5 s of frames: the bench drains far more often.
    const BUFFER: usize = 256;

    fn open(node: &PerchNode) -> Self {
        Self {
            stats: perch_ipc::STATS_PROCESSES
                .iter()
                .map(|p| node.reader_buffered(Topic::Stats(p), 4).ok())
                .collect(),
            frames: node.reader_buffered(Topic::Frame, Self::BUFFER).ok(),
            setpoints: node.reader_buffered(Topic::Setpoint, Self::BUFFER).ok(),
            commands: node.reader_buffered(Topic::Command, Self::BUFFER).ok(),
            published: Published::default(),
        }
    }

    fn drain(&mut self) {
        let p = &mut self.published;
        if let Some(r) = &self.frames {
            while let Some(f) = r.next() {
                p.frame(&f);
            }
        }
        if let Some(r) = &self.setpoints {
            while let Some(s) = r.next() {
                p.setpoint(&s);
            }
        }
        if let Some(r) = &self.commands {
            while let Some(c) = r.next() {
                p.command(&c);
            }
        }
    }
}

/// The index of each `[[link.vehicle]]` in the commands (by name: `target` 0, `follower` 1;
/// by position otherwise) and the link's `vision_every`.
fn link_layout(path: &Path) -> (Vec<usize>, u64) {
    let link = perch_common::PipelineFile::load(path)
        .and_then(|f| f.section::<toml::Table>("link"))
        .unwrap_or_default();
    let index = link
        .get("vehicle")
        .and_then(|v| v.as_array())
        .map(|vs| {
            vs.iter()
                .enumerate()
                .map(|(i, v)| match v.get("name").and_then(|n| n.as_str()) {
                    Some("target") => perch_ipc::BODY_TARGET,
                    Some("follower") => perch_ipc::BODY_FOLLOWER,
                    _ => i,
                })
                .collect()
        })
        .unwrap_or_default();
    let every = link
        .get("vision_every")
        .and_then(|v| v.as_integer())
        .map_or(1, |v| v.max(1) as u64);
    (index, every)
}

/// Writes pair `k`'s isolated launch file and binds its vehicle endpoints. Fresh free ports are
/// drawn for each pair; a draw that meets a port of an earlier pair (the kernel may hand a
/// released port out again) is drawn again.
fn isolate_pair(
    config: &Path,
    dir: &Path,
    ns: &str,
    taken: &mut Vec<u16>,
) -> Result<(PathBuf, IsolatedPorts, Vec<UdpSocket>), BenchError> {
    let mut tries = 0;
    loop {
        let (path, ports) = write_isolated(config, dir, ns)?;
        let mut all = vec![
            ports.natnet,
            ports.natnet_command,
            ports.natnet_data_source,
            ports.view,
        ];
        all.extend(&ports.vehicles);
        let clash = all.iter().any(|p| taken.contains(p));
        let socks: Result<Vec<UdpSocket>, _> = ports
            .vehicles
            .iter()
            .map(|p| UdpSocket::bind(("127.0.0.1", *p)))
            .collect();
        match socks {
            Ok(socks) if !clash => {
                taken.extend(all);
                return Ok((path, ports, socks));
            }
            Err(e) if tries >= 5 => return Err(BenchError::Tap(e)),
            _ if tries >= 5 => {
                return Err(BenchError::Tap(std::io::Error::other(
                    "no free ports apart from the other pairs'",
                )))
            }
            _ => tries += 1,
        }
    }
}

/// Starts pair `ns`'s processes from its launch file `path` (the NatNet sender for Motive),
/// perch-view too when `view` is given, perch-bridge when `bridge` is.
fn start_pair(
    launch: &LaunchFile,
    path: &Path,
    ns: &str,
    measure_from: u64,
    view: bool,
    bridge: bool,
) -> Result<Vec<(String, Child)>, BenchError> {
    let mut children = Vec::new();
    // the two-body NatNet sender stands in for Motive (whatever the launch file uses)
    let sender = vec![
        "perch-natnet-sim".to_string(),
        "--config".into(),
        "{config}".into(),
    ];
    let mut names: Vec<&str> = BENCH_PROCESSES.to_vec();
    if view {
        names.push("view");
    }
    if bridge {
        names.push("bridge");
    }
    // the bridge's entry is commented out in the shipped launch file: its usual command
    let bridge_cmd = vec![
        "perch-bridge".to_string(),
        "--config".into(),
        "{config}".into(),
    ];
    for name in &names {
        let argv = if *name == "natnet-sim" {
            resolve_command(&sender, path)
        } else if *name == "bridge" {
            let cmd = launch.process(name).map_or(&bridge_cmd, |p| &p.cmd);
            resolve_command(cmd, path)
        } else {
            let spec = launch
                .process(name)
                .ok_or_else(|| BenchError::NoProcess(name.to_string()))?;
            resolve_command(&spec.cmd, path)
        };
        let mut cmd = std::process::Command::new(&argv[0]);
        if *name == "view" || *name == "bridge" {
            // its `view ws://...` (`bridge ...`) line is not the bench's report (stdout is the JSON)
            cmd.stdout(std::process::Stdio::null());
        }
        let child = cmd
            .args(&argv[1..])
            .env(perch_ipc::NAMESPACE_ENV, ns)
            .env(perch_common::FIGURES_FROM_ENV, measure_from.to_string())
            .process_group(0)
            .spawn()
            .map_err(|cause| BenchError::Start {
                what: argv[0].clone(),
                cause,
            })?;
        children.push((name.to_string(), child));
    }
    Ok(children)
}

/// The machine's CPU time so far from /proc/stat: (busy, all) in clock ticks over every core
/// (busy: user, nice, system, irq, softirq; all adds idle, iowait and the hypervisor's steal).
fn station_ticks() -> Option<(u64, u64)> {
    let stat = std::fs::read_to_string("/proc/stat").ok()?;
    let v: Vec<u64> = stat
        .lines()
        .next()?
        .split_whitespace()
        .skip(1)
        .filter_map(|x| x.parse().ok())
        .collect();
    let at = |i: usize| v.get(i).copied().unwrap_or(0);
    let busy = at(0) + at(1) + at(2) + at(5) + at(6);
    Some((busy, busy + at(3) + at(4) + at(7)))
}

/// A child's CPU time so far (user + system, /proc/PID/stat), ns.
fn child_cpu_ns(pid: u32) -> Option<u64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // the fields after the command name (which may hold spaces) in parentheses
    let rest = stat.rsplit_once(')')?.1;
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: u64 = f.get(11)?.parse::<u64>().ok()? + f.get(12)?.parse::<u64>().ok()?;
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) }.max(1) as u64;
    Some(ticks * 1_000_000_000 / hz)
}

/// CPU time used between two readings `(cpu ns, at ns)` as a percentage of one core.
fn cpu_percent(a: Option<(u64, u64)>, b: Option<(u64, u64)>) -> Option<f64> {
    match (a, b) {
        (Some((ca, ta)), Some((cb, tb))) if tb > ta => {
            Some(100.0 * cb.saturating_sub(ca) as f64 / (tb - ta) as f64)
        }
        _ => None,
    }
}

/// How long the bench's warm-up lasts for `pairs` pipelines (they start one after the other
/// on the same cores).
fn warmup_seconds(pairs: usize) -> f64 {
    2.0 + 0.5 * pairs.saturating_sub(1) as f64
}

fn measure(
    config: &Path,
    seconds: f64,
    pairs: usize,
    view: Option<&BenchView>,
    bridge: bool,
    shutdown: &Shutdown,
) -> Result<Value, BenchError> {
    let pairs = pairs.max(1);
    let rt = perch_common::PipelineFile::load(config)
        .and_then(|f| f.section::<toml::Table>("guidance"))
        .ok()
        .and_then(|v| v.get("rt").cloned())
        .and_then(|v| v.try_into::<perch_common::RtConfig>().ok())
        .unwrap_or_default();
    eprintln!(
        "bench: bare timer loop (rt as guidance: {rt:?}) and bare iceoryx2 hop for {seconds} s ..."
    );
    let (timer, hop) = baseline(seconds, rt.clone(), shutdown)?;
    let dir = std::env::temp_dir().join(format!("perch-bench-{}", std::process::id()));
    let warmup = warmup_seconds(pairs);
    let t0 = now_ns();
    let measure_from = t0 + (warmup * 1e9) as u64;
    let stop_at = measure_from + (seconds * 1e9) as u64;
    let mut taken = Vec::new();
    let mut socks = Vec::new();
    let mut running: Vec<Pair> = Vec::new();
    let mut view_port = None;
    let mut bridge_at = None;
    for k in 0..pairs {
        let ns = format!("bench{}p{k}", std::process::id());
        let (path, ports, s) = isolate_pair(config, &dir, &ns, &mut taken)?;
        let with_bridge = bridge && k == 0;
        if with_bridge {
            bridge_at = Some((remote::configure(&path)?, ns.clone()));
        }
        let launch = LaunchFile::load(&path)?;
        let (vehicle_index, vision_every) = link_layout(&path);
        socks.extend(s);
        let with_view = view.is_some() && k == 0;
        if with_view {
            view_port = Some(ports.view);
        }
        let started = start_pair(&launch, &path, &ns, measure_from, with_view, with_bridge);
        // a pair that cannot start stops the ones before it
        let children = match started {
            Ok(c) => c,
            Err(e) => {
                for p in &mut running {
                    stop_children(&mut p.children);
                }
                let _ = std::fs::remove_dir_all(&dir);
                return Err(e);
            }
        };
        running.push(Pair {
            ns,
            children,
            vehicle_index,
            vision_every,
        });
    }
    if let (Some(port), Some(v)) = (view_port, view) {
        let url = format!("ws://127.0.0.1:{port}");
        match &v.client {
            Some(cmd) => {
                let cmd = cmd.replace("{url}", &url);
                eprintln!("bench: the live view on {url}, client `{cmd}`");
                let child = std::process::Command::new("sh")
                    .args(["-c", &cmd])
                    .stdout(std::process::Stdio::null())
                    .process_group(0)
                    .spawn()
                    .map_err(|cause| BenchError::Start {
                        what: format!("the view client `{cmd}`"),
                        cause,
                    })?;
                running[0].children.push(("view-client".to_string(), child));
            }
            None => eprintln!("bench: the live view on {url}, no client"),
        }
    }
    let remote_host = match &bridge_at {
        Some((endpoint, ns)) => {
            eprintln!("bench: perch-bridge on {endpoint}, a Zenoh client here as the remote host");
            match remote::RemoteHost::connect(endpoint, ns, (measure_from, stop_at)) {
                Ok(h) => Some(h),
                Err(e) => {
                    for p in &mut running {
                        stop_children(&mut p.children);
                    }
                    let _ = std::fs::remove_dir_all(&dir);
                    return Err(e);
                }
            }
        }
        None => None,
    };
    eprintln!("bench: {pairs} pipeline(s) for {warmup} s warm-up + {seconds} s ...");
    let nodes: Vec<PerchNode> = running
        .iter()
        .map(|p| PerchNode::new("bench-reader", &p.ns))
        .collect::<Result<_, _>>()?;
    let mut readers: Vec<PairReaders> = nodes.iter().map(PairReaders::open).collect();
    let view_reader: Option<Reader<ProcessStats>> = view
        .is_some()
        .then(|| nodes[0].reader_buffered(Topic::Stats("view"), 4).ok())
        .flatten();
    let bridge_reader: Option<Reader<ProcessStats>> = bridge
        .then(|| nodes[0].reader_buffered(Topic::Stats("bridge"), 4).ok())
        .flatten();
    let tap_thread = std::thread::spawn(move || tap::tap_vehicles(socks, stop_at, measure_from));
    let drain = |readers: &mut [PairReaders]| readers.iter_mut().for_each(PairReaders::drain);
    // The processes' stats (1 Hz) are read as they come: the first sample after the warm-up
    // (CPU at the start) and the first after the end (CPU and figures over the window, which
    // so lasts `seconds` to `seconds` + 1 s; `figures_window_s` says how long for each).
    while now_ns() < measure_from && !shutdown.requested() {
        drain(&mut readers);
        std::thread::sleep(Duration::from_millis(10));
    }
    let station0 = station_ticks();
    let bench0 = (perch_common::cpu_time_ns(), now_ns());
    let sender_cpu = |p: &Pair| {
        let pid = p.children.iter().find(|(n, _)| n == "natnet-sim")?.1.id();
        Some((child_cpu_ns(pid)?, now_ns()))
    };
    let senders0: Vec<_> = running.iter().map(sender_cpu).collect();
    let stats_timeout = Duration::from_millis(2500);
    let cpu0 = stats_at(&mut readers, measure_from, stats_timeout);
    while now_ns() < stop_at && !shutdown.requested() {
        drain(&mut readers);
        std::thread::sleep(Duration::from_millis(20));
    }
    let station1 = station_ticks();
    let bench1 = (perch_common::cpu_time_ns(), now_ns());
    let senders1: Vec<_> = running.iter().map(sender_cpu).collect();
    let end = stats_at(&mut readers, stop_at, stats_timeout);
    let view_stats = view_reader.as_ref().and_then(|r| r.latest());
    let bridge_stats = bridge_reader.as_ref().and_then(|r| r.latest());
    let bridge_report = remote_host.as_ref().map(|h| h.report(bridge_stats));
    drop(remote_host);
    let taps = tap_thread
        .join()
        .map_err(|_| BenchError::Panicked("vehicle tap"))?;
    drain(&mut readers);
    let died: Vec<Vec<String>> = running
        .iter_mut()
        .map(|p| {
            p.children
                .iter_mut()
                .filter_map(|(n, c)| matches!(c.try_wait(), Ok(Some(_))).then(|| n.clone()))
                .collect()
        })
        .collect();
    for p in &mut running {
        stop_children(&mut p.children);
    }
    let _ = std::fs::remove_dir_all(&dir);
    // the baseline again, so the pipeline is bracketed: a VM's speed changes within minutes
    let after = after_seconds(seconds);
    eprintln!("bench: the bare timer loop and the bare iceoryx2 hop again, {after} s each ...");
    let (timer_after, hop_after) = baseline(after, rt, shutdown)?;

    let baselines = Baselines {
        timer: &timer,
        hop: &hop,
        timer_after: &timer_after,
        hop_after: &hop_after,
    };
    let window = Window {
        from_ns: measure_from,
        to_ns: stop_at,
    };
    let mut pair_reports = Vec::new();
    let mut tap_at = 0;
    for (k, p) in running.iter().enumerate() {
        let n = p.vehicle_index.len();
        let pair_taps = &taps[tap_at..tap_at + n];
        tap_at += n;
        pair_reports.push(pair_report(&PairRun {
            pair: p,
            taps: pair_taps,
            published: &readers[k].published,
            cpu0: &cpu0[k],
            end: &end[k],
            sender_cpu_percent: cpu_percent(senders0[k], senders1[k]),
            died: &died[k],
            measure_from,
            seconds,
            window,
            baselines: &baselines,
        }));
    }
    let pipelines_cpu: f64 = pair_reports
        .iter()
        .filter_map(|r| r["cpu_percent_pair"].as_f64())
        .sum();
    let station_cpu = match (station0, station1) {
        (Some((b0, a0)), Some((b1, a1))) if a1 > a0 => {
            let cores = std::thread::available_parallelism().map_or(1, |n| n.get()) as f64;
            Some(100.0 * cores * (b1 - b0) as f64 / (a1 - a0) as f64)
        }
        _ => None,
    };
    let mut report = json!({
        "seconds": seconds,
        "pairs": pairs,
        "bare_timer_lateness": figures_json(&timer),
        "bare_hop_latency": figures_json(&hop),
        "bare_timer_lateness_after": figures_json(&timer_after),
        "bare_hop_latency_after": figures_json(&hop_after),
        // how long the timer loop and the hop ran each in the bracket after the pipeline
        "bare_hop_after_seconds": after,
        // CPU in percent of one core over the measured window: every pair's processes (their
        // own stats, and the NatNet senders), this process (the vehicle stand-ins and the
        // readers) and the whole machine (/proc/stat: everything that ran, the bench included)
        "station": {
            "cores": std::thread::available_parallelism().map_or(1, |n| n.get()),
            "pipelines_cpu_percent": pipelines_cpu,
            "bench_cpu_percent": cpu_percent(Some(bench0), Some(bench1)),
            "station_cpu_percent": station_cpu,
        },
        "view": view_stats.map(|v| json!({
            "clients": v.counter("clients"),
            "samples": v.counter("samples"),
            "gaps": v.counter("gaps"),
            "sent": v.counter("sent"),
            "client_rejected": v.counter("client-rejected"),
            "cpu_s": v.cpu_ns as f64 / 1e9,
        })),
        "bridge": bridge_report,
    });
    // the first pair's figures stand at the top level too, where a one-pair report has them
    if let (Some(top), Some(Value::Object(first))) = (report.as_object_mut(), pair_reports.first())
    {
        for (k, v) in first {
            top.entry(k.clone()).or_insert_with(|| v.clone());
        }
    }
    report["pair_figures"] = Value::Array(pair_reports);
    Ok(report)
}

/// The bare baselines of the run.
struct Baselines<'a> {
    timer: &'a Figures,
    hop: &'a Figures,
    timer_after: &'a Figures,
    hop_after: &'a Figures,
}

/// What one pair left when the window ended.
struct PairRun<'a> {
    pair: &'a Pair,
    taps: &'a [tap::VehicleTap],
    published: &'a Published,
    cpu0: &'a [Option<ProcessStats>],
    end: &'a [Option<ProcessStats>],
    sender_cpu_percent: Option<f64>,
    died: &'a [String],
    measure_from: u64,
    seconds: f64,
    window: Window,
    baselines: &'a Baselines<'a>,
}

/// One pair's figures: its processes' own, the vehicle stand-ins', the motion paths.
fn pair_report(r: &PairRun) -> Value {
    let b = r.baselines;
    let stats = |proc_: &str| {
        let i = perch_ipc::STATS_PROCESSES
            .iter()
            .position(|p| *p == proc_)?;
        r.end[i].as_ref()
    };
    let find = |proc_: &str, name: &str| stats(proc_)?.find_loop(name).copied();
    // safety's own hold commands over the window (its counter runs from its start)
    let safety = perch_ipc::STATS_PROCESSES
        .iter()
        .position(|p| *p == "safety");
    let holds_at = |s: &[Option<ProcessStats>]| s.get(safety?)?.as_ref()?.counter("holds");
    let safety_holds = holds_at(r.end)
        .zip(holds_at(r.cpu0))
        .map(|(b, a)| b.saturating_sub(a));
    let wake = find("guidance", "wake");
    let frame_age = find("guidance", "frame-age");
    let sp_lat = find("link", "setpoint-latency");
    let sp_hops = find("link", "setpoint-hops");
    let cmd_hop = find("link", "command-hop");
    let gate = find("safety", "gate");
    let compute = find("guidance", "compute");
    let vis_lat = find("link", "vision-latency");
    // mocap's own hop: NatNet datagram received (kernel stamp) -> MocapFrame published
    let mocap_hop = find("mocap", "decode");
    let taps: Vec<&[tap::Tapped]> = r.taps.iter().map(|t| t.tapped.as_slice()).collect();
    let m2s = motion_to_setpoint(r.published, &taps, &r.pair.vehicle_index, r.window);
    let m2v = motion_to_vision(
        r.published,
        &taps,
        &r.pair.vehicle_index,
        r.pair.vision_every,
        r.window,
    );
    let ratio = |a: Option<u64>, b: u64| a.map(|a| a as f64 / b.max(1) as f64);
    let m2s_p50 = (m2s.figures.count() > 0).then(|| m2s.figures.quantile(0.5));
    let mut pair_cpu = r.sender_cpu_percent.unwrap_or(0.0);
    let mut cpu: Vec<Value> = perch_ipc::STATS_PROCESSES
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let at = |s: &Option<ProcessStats>| s.map(|s| (s.cpu_ns, s.publish_ns));
            let pct = cpu_percent(at(&r.cpu0[i]), at(&r.end[i]));
            pair_cpu += pct.unwrap_or(0.0);
            json!({"process": p, "cpu_percent": pct})
        })
        .collect();
    cpu.push(json!({"process": "natnet-sim", "cpu_percent": r.sender_cpu_percent}));
    let windows: serde_json::Map<String, Value> = perch_ipc::STATS_PROCESSES
        .iter()
        .zip(r.end)
        .map(|(p, e)| {
            let w = e.map(|e| e.publish_ns.saturating_sub(r.measure_from) as f64 / 1e9);
            (p.to_string(), json!(w))
        })
        .collect();
    let vehicles: Vec<Value> = r
        .taps
        .iter()
        .enumerate()
        .map(|(i, t)| {
            json!({"vehicle": i, "setpoints": t.setpoints, "vision": t.vision, "heartbeats": t.heartbeats,
                "setpoint_rate_hz": t.setpoints as f64 / r.seconds,
                "interval": figures_json(&t.intervals), "missed_setpoints": t.intervals.missed()})
        })
        .collect();
    json!({
        "namespace": r.pair.ns,
        // how long each process's figures ran (from the end of the warm-up to its stats sample)
        "figures_window_s": windows,
        "guidance_wake_lateness": wake.as_ref().map(wire_json),
        // the age of the frame each guidance tick used (tick start - mocap's publish), and the
        // frame lock's state and phase error at the end ([guidance.frame_lock])
        "frame_age_at_tick": frame_age.as_ref().map(wire_json),
        "frame_lock": stats("guidance").map(frame_lock_json),
        "setpoint_latency": sp_lat.as_ref().map(wire_json),
        "setpoint_hops": sp_hops.as_ref().map(wire_json),
        // where the setpoint's time goes: guidance's tick (wake to publish, after its
        // lateness), safety (setpoint published -> command published) and the link (command
        // published -> datagram written)
        "setpoint_breakdown": {
            "guidance_tick": compute.as_ref().map(wire_json),
            "safety_gate": gate.as_ref().map(wire_json),
            "link_hop_and_write": cmd_hop.as_ref().map(wire_json),
        },
        "vision_latency": vis_lat.as_ref().map(wire_json),
        "mocap_hop": mocap_hop.as_ref().map(wire_json),
        // the NatNet datagram's kernel receive at mocap -> the kernel receive at the vehicle
        // of the set-point computed from that frame, and of that frame's vision ([`motion`])
        "motion_to_setpoint": m2s.json(),
        "motion_to_vision": m2v.json(),
        "ratios": {
            "wake_p50_minus_bare_us": wake.map(|w| (w.p50_ns as f64 - b.timer.quantile(0.5) as f64) / 1e3),
            "wake_p99_over_bare": ratio(wake.map(|w| w.p99_ns), b.timer.quantile(0.99)),
            "wake_p99_over_bare_after": ratio(wake.map(|w| w.p99_ns), b.timer_after.quantile(0.99)),
            "setpoint_latency_p50_over_hop": ratio(sp_lat.map(|w| w.p50_ns), b.hop.quantile(0.5)),
            "setpoint_hops_p50_over_hop": ratio(sp_hops.map(|w| w.p50_ns), b.hop.quantile(0.5)),
            "vision_latency_p50_over_hop": ratio(vis_lat.map(|w| w.p50_ns), b.hop.quantile(0.5)),
            "motion_to_setpoint_p50_over_hop": ratio(m2s_p50, b.hop.quantile(0.5)),
            "setpoint_latency_p50_over_hop_after":
                ratio(sp_lat.map(|w| w.p50_ns), b.hop_after.quantile(0.5)),
            "hop_p50_after_over_before": ratio(Some(b.hop_after.quantile(0.5)), b.hop.quantile(0.5)),
        },
        "vehicles": vehicles,
        "cpu": cpu,
        // the pair's processes and its NatNet sender, percent of one core
        "cpu_percent_pair": pair_cpu,
        "processes_died": r.died,
        // commands safety made itself (holds: a set-point late past its deadline, ...) in the window
        "safety_holds": safety_holds,
    })
}

/// One row of the jitter table: the figures `f` (`figures_json`'s) under `name`, with `missed`.
fn figure_row(name: &str, f: &Value, missed: &Value) -> String {
    let us = |k: &str| f[k].as_f64().unwrap_or(f64::NAN);
    format!(
        "{:<28} {:>8} {:>7} {:>9.1} {:>9.1} {:>9.1} {:>9.1}",
        name,
        f["count"].as_u64().unwrap_or(0),
        missed.as_u64().unwrap_or(0),
        us("p50_us"),
        us("p99_us"),
        us("p999_us"),
        us("max_us")
    )
}

/// The table of `--pairs N`: one row per pair.
fn print_pairs(out: &mut String, pairs: &[Value]) {
    let us = |f: &Value, k: &str| f[k].as_f64().unwrap_or(f64::NAN);
    let n = |v: &Value| v.as_u64().unwrap_or(0);
    out.push_str(&format!(
        "{:<5} {:>7} {:>6} {:>17} {:>19} {:>25} {:>8} {:>10} {:>7}\n",
        "pair",
        "missed",
        "holds",
        "setpoint p50/p99",
        "frame age p50/p99",
        "motion->setpoint p50/p99",
        "m->s missed",
        "old frame",
        "cpu%"
    ));
    for (k, p) in pairs.iter().enumerate() {
        let missed: u64 = p["vehicles"]
            .as_array()
            .into_iter()
            .flatten()
            .map(|v| n(&v["missed_setpoints"]))
            .sum();
        let (sp, age, m) = (
            &p["setpoint_latency"],
            &p["frame_age_at_tick"],
            &p["motion_to_setpoint"],
        );
        out.push_str(&format!(
            "{:<5} {:>7} {:>6} {:>17} {:>19} {:>25} {:>11} {:>10} {:>7.2}\n",
            k,
            missed,
            n(&p["safety_holds"]),
            format!("{:.1}/{:.1}", us(sp, "p50_us"), us(sp, "p99_us")),
            format!("{:.1}/{:.1}", us(age, "p50_us"), us(age, "p99_us")),
            format!("{:.1}/{:.1}", us(m, "p50_us"), us(m, "p99_us")),
            n(&m["missed"]),
            format!("{}/{}", n(&m["from_old_frame"]), n(&m["count"])),
            p["cpu_percent_pair"].as_f64().unwrap_or(f64::NAN),
        ));
    }
}

/// Prints the bench report as the jitter table.
pub fn print_table(r: &Value, to_stderr: bool) {
    let mut out = String::new();
    macro_rules! println { ($($a:tt)*) => {{ out.push_str(&format!($($a)*)); out.push('\n'); }} }
    println!(
        "perch bench over {} s (times in microseconds){}",
        r["seconds"],
        if r["pairs"].as_u64().unwrap_or(1) > 1 {
            format!("; {} landing pairs, the first one's figures:", r["pairs"])
        } else {
            String::new()
        }
    );
    if let Some(l) = r.get("load").filter(|l| !l.is_null()) {
        println!(
            "under load: `{}`: {:.1} % of the machine's CPU time, {:.0} ops/s",
            l["command"].as_str().unwrap_or("?"),
            l["cpu_percent"].as_f64().unwrap_or(f64::NAN),
            l["ops_per_s"].as_f64().unwrap_or(f64::NAN)
        );
    }
    println!(
        "{:<28} {:>8} {:>7} {:>9} {:>9} {:>9} {:>9}",
        "figure", "count", "missed", "p50", "p99", "p99.9", "max"
    );
    for (name, key) in [
        ("bare timer lateness", "bare_timer_lateness"),
        ("bare timer lateness, after", "bare_timer_lateness_after"),
        ("guidance wake lateness", "guidance_wake_lateness"),
        ("frame age at guidance tick", "frame_age_at_tick"),
        ("bare iceoryx2 hop", "bare_hop_latency"),
        ("bare iceoryx2 hop, after", "bare_hop_latency_after"),
        ("setpoint latency tick->udp", "setpoint_latency"),
        ("setpoint hops publish->udp", "setpoint_hops"),
        ("vision latency natnet->udp", "vision_latency"),
        ("mocap hop datagram->publish", "mocap_hop"),
        ("motion->setpoint natnet->udp", "motion_to_setpoint"),
        ("motion->vision natnet->udp", "motion_to_vision"),
    ] {
        let f = &r[key];
        if f.is_null() {
            println!("{name:<28} (not measured)");
            continue;
        }
        println!("{}", figure_row(name, f, &f["missed"]));
    }
    for v in r["vehicles"].as_array().into_iter().flatten() {
        let name = format!("setpoint interval veh {}", v["vehicle"]);
        println!(
            "{}",
            figure_row(&name, &v["interval"], &v["missed_setpoints"])
        );
    }
    let ra = &r["ratios"];
    println!(
        "guidance wake p50 - bare p50: {:.1} us; wake p99 / bare p99: {:.2}; setpoint latency p50 / hop p50: {:.2} (its two hops alone, publish->udp: {:.2}); vision p50 / hop p50: {:.2}",
        ra["wake_p50_minus_bare_us"].as_f64().unwrap_or(f64::NAN),
        ra["wake_p99_over_bare"].as_f64().unwrap_or(f64::NAN),
        ra["setpoint_latency_p50_over_hop"].as_f64().unwrap_or(f64::NAN),
        ra["setpoint_hops_p50_over_hop"].as_f64().unwrap_or(f64::NAN),
        ra["vision_latency_p50_over_hop"].as_f64().unwrap_or(f64::NAN),
    );
    let stages = &r["motion_to_setpoint"]["stages"];
    let stage: Vec<String> = motion::STAGES
        .iter()
        .map(|n| {
            let p = |q: &str| stages[n][q].as_f64().unwrap_or(f64::NAN);
            format!("{n} {:.1} / {:.1}", p("p50_us"), p("p99_us"))
        })
        .collect();
    println!(
        "motion->setpoint p50 / hop p50: {:.2} (the NatNet datagram at mocap to the set-point's at the vehicle, against one bare hop); its stages p50 / p99 us: {}; {} of {} set-points from the frame a period before (their tick ran before its frame came)",
        ra["motion_to_setpoint_p50_over_hop"].as_f64().unwrap_or(f64::NAN),
        stage.join(", "),
        r["motion_to_setpoint"]["from_old_frame"],
        r["motion_to_setpoint"]["count"],
    );
    let drift = ra["hop_p50_after_over_before"].as_f64().unwrap_or(f64::NAN);
    println!(
        "bare hop p50 after the pipeline / before: {drift:.2}; setpoint latency p50 / hop p50 after: {:.2}; wake p99 / bare p99 after: {:.2}{}",
        ra["setpoint_latency_p50_over_hop_after"]
            .as_f64()
            .unwrap_or(f64::NAN),
        ra["wake_p99_over_bare_after"].as_f64().unwrap_or(f64::NAN),
        if drift.is_finite() && !(1.0 / DRIFT_WARN..=DRIFT_WARN).contains(&drift) {
            " (the machine's speed changed during the run: the ratios compare different moments)"
        } else {
            ""
        }
    );
    let b = &r["setpoint_breakdown"];
    let p50 = |k: &str| b[k]["p50_us"].as_f64().unwrap_or(f64::NAN);
    println!(
        "setpoint path p50: guidance tick {:.1} us (whole tick, after its wake lateness), safety {:.1} us (setpoint -> command), link {:.1} us (command -> datagram)",
        p50("guidance_tick"),
        p50("safety_gate"),
        p50("link_hop_and_write"),
    );
    let cpu: Vec<String> = r["cpu"]
        .as_array()
        .into_iter()
        .flatten()
        .map(|c| {
            format!(
                "{} {:.2}%",
                c["process"].as_str().unwrap_or("?"),
                c["cpu_percent"].as_f64().unwrap_or(f64::NAN)
            )
        })
        .collect();
    println!("cpu (of one core): {}", cpu.join(", "));
    let st = &r["station"];
    let pct = |v: &Value| v.as_f64().unwrap_or(f64::NAN);
    println!(
        "cpu of all {} pair(s) {:.1}%, of the bench's vehicle stand-ins and readers {:.1}%, of the whole station {:.1}% ({} cores: {:.0}%)",
        r["pairs"],
        pct(&st["pipelines_cpu_percent"]),
        pct(&st["bench_cpu_percent"]),
        pct(&st["station_cpu_percent"]),
        st["cores"],
        100.0 * st["cores"].as_f64().unwrap_or(f64::NAN),
    );
    let pairs = r["pair_figures"].as_array().map_or(&[][..], Vec::as_slice);
    if pairs.len() > 1 {
        print_pairs(&mut out, pairs);
    }
    let windows: Vec<String> = r["figures_window_s"]
        .as_object()
        .into_iter()
        .flatten()
        .map(|(p, w)| format!("{p} {:.1} s", w.as_f64().unwrap_or(f64::NAN)))
        .collect();
    println!(
        "the processes' figures cover the time after the warm-up: {}",
        windows.join(", ")
    );
    if let Some(d) = r["processes_died"].as_array().filter(|d| !d.is_empty()) {
        println!("processes that died during the bench: {d:?}");
    }
    let v = &r["view"];
    if !v.is_null() {
        out.push_str(&format!(
            "live view: {} client(s), {} samples read, {} pushed out unread, {} messages to clients, {:.2} s CPU\n",
            v["clients"], v["samples"], v["gaps"], v["sent"], v["cpu_s"].as_f64().unwrap_or(f64::NAN)
        ));
    }
    let b = &r["bridge"];
    if !b.is_null() {
        let f = |k: &str, q: &str| b[k][q].as_f64().unwrap_or(f64::NAN);
        out.push_str(&format!(
            "bridge to the remote host: setpoint p50 {:.0} us p99 {:.0} us max {:.0} us, frame p50 {:.0} us p99 {:.0} us; {} set-points received, {} missed; bridge queue-dropped {}, gaps {}, cpu {:.2} %\n",
            f("setpoint_to_remote", "p50_us"), f("setpoint_to_remote", "p99_us"), f("setpoint_to_remote", "max_us"),
            f("frame_to_remote", "p50_us"), f("frame_to_remote", "p99_us"),
            b["setpoints_received"], b["setpoints_missed"], b["bridge_queue_dropped"], b["bridge_gaps"],
            b["bridge_cpu_percent"].as_f64().unwrap_or(f64::NAN)
        ));
    }
    if to_stderr {
        eprint!("{out}");
    } else {
        print!("{out}");
    }
}
