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
//! (start-up, first connections) and start again.

use crate::launch::{resolve_command, write_isolated, LaunchFile};
use crate::load::{Load, LoadError};
use perch_common::{now_ns, Figures, Inlet, PerchNode, PeriodicTimer, Reader, Shutdown};
use perch_ipc::{BenchHop, LoopFigures, ProcessStats, Topic};
use serde_json::{json, Value};
use std::net::UdpSocket;
use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Child, Command};
use std::time::Duration;

/// SET_POSITION_TARGET_LOCAL_NED.
const MSG_SET_POSITION_TARGET_LOCAL_NED: u32 = 84;
/// VISION_POSITION_ESTIMATE.
const MSG_VISION_POSITION_ESTIMATE: u32 = 102;
/// HEARTBEAT.
const MSG_HEARTBEAT: u32 = 0;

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
    let mut sender = Command::new(exe)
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

/// What the vehicle endpoints saw.
#[derive(Debug)]
struct VehicleTap {
    setpoints: u64,
    vision: u64,
    heartbeats: u64,
    intervals: Figures,
    /// Kernel receive time of the last setpoint (CLOCK_REALTIME ns, used only for intervals).
    last_setpoint_ns: u64,
}

impl VehicleTap {
    fn new() -> Self {
        Self {
            setpoints: 0,
            vision: 0,
            heartbeats: 0,
            intervals: Figures::new("setpoint-interval", 20_000_000),
            last_setpoint_ns: 0,
        }
    }

    fn on_datagram(&mut self, datagram: &[u8], stamp_ns: u64) {
        for id in mavlink2_ids(datagram) {
            match id {
                MSG_SET_POSITION_TARGET_LOCAL_NED => {
                    self.setpoints += 1;
                    if self.last_setpoint_ns != 0 {
                        let iv = stamp_ns.saturating_sub(self.last_setpoint_ns);
                        self.intervals.record(iv);
                        if iv > 30_000_000 {
                            self.intervals
                                .miss(((iv as f64 / 20e6).round() as u64).saturating_sub(1));
                        }
                    }
                    self.last_setpoint_ns = stamp_ns;
                }
                MSG_VISION_POSITION_ESTIMATE => self.vision += 1,
                MSG_HEARTBEAT => self.heartbeats += 1,
                _ => {}
            }
        }
    }
}

/// How often the vehicle tap drains its sockets.
const TAP_DRAIN: Duration = Duration::from_millis(2);

/// The vehicles' stand-in. A real vehicle is across a network, so the link's write never wakes
/// it; a local receiver blocked in `recv` would be woken inside the link's `send_to` on
/// loopback (about 4 us a datagram on this VM), charging the bench's stand-in to the pipeline.
/// So nobody waits on these sockets: one thread drains them without blocking every
/// [`TAP_DRAIN`] and times each datagram with the kernel's receive stamp (`SO_TIMESTAMPNS`,
/// taken in the link's write on loopback), so the setpoint intervals are those at the link's
/// output, not the tap's wake-ups.
fn tap_vehicles(socks: Vec<UdpSocket>, stop_at_ns: u64, measure_from_ns: u64) -> Vec<VehicleTap> {
    let mut taps: Vec<VehicleTap> = socks.iter().map(|_| VehicleTap::new()).collect();
    for s in &socks {
        if let Err(e) = s.set_nonblocking(true).and_then(|()| enable_rx_stamps(s)) {
            eprintln!("bench: vehicle tap socket set-up failed: {e}");
        }
    }
    let mut timer = PeriodicTimer::new(TAP_DRAIN);
    let mut buf = [0u8; 2048];
    while now_ns() < stop_at_ns {
        timer.wait();
        let measuring = now_ns() >= measure_from_ns;
        for (s, tap) in socks.iter().zip(taps.iter_mut()) {
            while let Ok((n, stamp_ns)) = recv_stamped(s, &mut buf) {
                if measuring {
                    tap.on_datagram(&buf[..n], stamp_ns);
                }
            }
        }
    }
    taps
}

fn enable_rx_stamps(s: &UdpSocket) -> std::io::Result<()> {
    use std::os::fd::AsRawFd;
    let on: libc::c_int = 1;
    // SAFETY: setsockopt on an open socket with a c_int option value of the right size.
    let rc = unsafe {
        libc::setsockopt(
            s.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_TIMESTAMPNS,
            (&on as *const libc::c_int).cast(),
            std::mem::size_of::<libc::c_int>() as libc::socklen_t,
        )
    };
    if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

/// One datagram without blocking and its kernel receive time (CLOCK_REALTIME ns; the time the
/// datagram is read when the kernel gave no stamp).
fn recv_stamped(s: &UdpSocket, buf: &mut [u8]) -> std::io::Result<(usize, u64)> {
    use std::os::fd::AsRawFd;
    let mut iov = libc::iovec {
        iov_base: buf.as_mut_ptr().cast(),
        iov_len: buf.len(),
    };
    // room for one SCM_TIMESTAMPNS control message, u64-aligned
    let mut control = [0u64; 8];
    // SAFETY: msghdr is plain data; all-zero is a valid empty header, filled in below.
    let mut msg: libc::msghdr = unsafe { std::mem::zeroed() };
    msg.msg_iov = &mut iov;
    msg.msg_iovlen = 1;
    msg.msg_control = control.as_mut_ptr().cast();
    msg.msg_controllen = std::mem::size_of_val(&control) as _;
    // SAFETY: the header points at `iov` (into `buf`) and `control`, both live for the call.
    let n = unsafe { libc::recvmsg(s.as_raw_fd(), &mut msg, libc::MSG_DONTWAIT) };
    if n < 0 {
        return Err(std::io::Error::last_os_error());
    }
    let mut stamp = None;
    // SAFETY: the CMSG macros walk the control buffer the kernel filled, bounded by
    // msg_controllen; SCM_TIMESTAMPNS carries one timespec.
    unsafe {
        let mut c = libc::CMSG_FIRSTHDR(&msg);
        while !c.is_null() {
            if (*c).cmsg_level == libc::SOL_SOCKET && (*c).cmsg_type == libc::SCM_TIMESTAMPNS {
                let ts = std::ptr::read_unaligned(libc::CMSG_DATA(c) as *const libc::timespec);
                stamp = Some(ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64);
            }
            c = libc::CMSG_NXTHDR(&msg, c);
        }
    }
    let stamp = stamp.unwrap_or_else(|| {
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64)
    });
    Ok((n as usize, stamp))
}

/// The message ids of the MAVLink 2 frames in a datagram (only timing is taken here; the tests
/// decode the frames with pymavlink).
pub fn mavlink2_ids(mut b: &[u8]) -> Vec<u32> {
    let mut ids = Vec::new();
    while b.len() >= 12 && b[0] == 0xFD {
        let len = b[1] as usize;
        let signed = b[2] & 1 != 0;
        let total = 10 + len + 2 + if signed { 13 } else { 0 };
        if b.len() < total {
            break;
        }
        ids.push(b[7] as u32 | (b[8] as u32) << 8 | (b[9] as u32) << 16);
        b = &b[total..];
    }
    ids
}

/// Each process's first stats sample published at or after `t_ns` (they publish at 1 Hz), none
/// for a process that published none within `timeout` after `t_ns`.
fn stats_at(
    readers: &[Option<Reader<ProcessStats>>],
    t_ns: u64,
    timeout: Duration,
) -> Vec<Option<ProcessStats>> {
    let until = t_ns + timeout.as_nanos() as u64;
    let mut found: Vec<Option<ProcessStats>> = vec![None; readers.len()];
    loop {
        for (r, f) in readers.iter().zip(found.iter_mut()) {
            let (Some(r), None) = (r, &f) else { continue };
            // older samples (before `t_ns`) are read and dropped; later ones stay buffered
            while let Some(s) = r.next() {
                if s.publish_ns >= t_ns {
                    *f = Some(s);
                    break;
                }
            }
        }
        if found.iter().all(Option::is_some) || now_ns() >= until {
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
pub fn run(
    config: &Path,
    seconds: f64,
    view: Option<&BenchView>,
    load: Option<Load>,
    shutdown: &Shutdown,
) -> Result<Value, BenchError> {
    let background = load.map(crate::load::start).transpose()?;
    let report = measure(config, seconds, view, shutdown);
    let load = background.map(|b| b.finish()).transpose()?;
    let mut report = report?;
    report["load"] = load.unwrap_or(Value::Null);
    Ok(report)
}

fn measure(
    config: &Path,
    seconds: f64,
    view: Option<&BenchView>,
    shutdown: &Shutdown,
) -> Result<Value, BenchError> {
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
    let ns = format!("bench{}p", std::process::id());
    let dir = std::env::temp_dir().join(format!("perch-bench-{}", std::process::id()));
    let (path, ports) = write_isolated(config, &dir, &ns)?;
    let launch = LaunchFile::load(&path)?;
    let socks: Vec<UdpSocket> = ports
        .vehicles
        .iter()
        .map(|p| UdpSocket::bind(("127.0.0.1", *p)))
        .collect::<Result<_, _>>()
        .map_err(BenchError::Tap)?;
    let warmup = 2.0;
    let t0 = now_ns();
    let measure_from = t0 + (warmup * 1e9) as u64;
    let stop_at = measure_from + (seconds * 1e9) as u64;
    let mut children = Vec::new();
    // the two-body NatNet sender stands in for Motive (whatever the launch file uses)
    let sender = vec![
        "perch-natnet-sim".to_string(),
        "--config".into(),
        "{config}".into(),
    ];
    let mut names: Vec<&str> = BENCH_PROCESSES.to_vec();
    if view.is_some() {
        names.push("view");
    }
    for name in &names {
        let argv = if *name == "natnet-sim" {
            resolve_command(&sender, &path)
        } else {
            let spec = launch
                .process(name)
                .ok_or_else(|| BenchError::NoProcess(name.to_string()))?;
            resolve_command(&spec.cmd, &path)
        };
        let mut cmd = Command::new(&argv[0]);
        if *name == "view" {
            // its `view ws://...` line is not the bench's report (stdout is the JSON)
            cmd.stdout(std::process::Stdio::null());
        }
        let child = cmd
            .args(&argv[1..])
            .env(perch_ipc::NAMESPACE_ENV, &ns)
            .env(perch_common::FIGURES_FROM_ENV, measure_from.to_string())
            .process_group(0)
            .spawn()
            .map_err(|cause| BenchError::Start {
                what: argv[0].clone(),
                cause,
            })?;
        children.push((name.to_string(), child));
    }
    let url = format!("ws://127.0.0.1:{}", ports.view);
    if let Some(cmd) = view.and_then(|v| v.client.as_ref()) {
        let cmd = cmd.replace("{url}", &url);
        eprintln!("bench: the live view on {url}, client `{cmd}`");
        let child = Command::new("sh")
            .args(["-c", &cmd])
            .stdout(std::process::Stdio::null())
            .process_group(0)
            .spawn()
            .map_err(|cause| BenchError::Start {
                what: format!("the view client `{cmd}`"),
                cause,
            })?;
        children.push(("view-client".to_string(), child));
    } else if view.is_some() {
        eprintln!("bench: the live view on {url}, no client");
    }
    eprintln!("bench: the pipeline for {warmup} s warm-up + {seconds} s ...");
    let node = PerchNode::new("bench-reader", &ns)?;
    let tap_thread = std::thread::spawn(move || tap_vehicles(socks, stop_at, measure_from));
    // The processes' stats (1 Hz) are read as they come: the first sample after the warm-up
    // (CPU at the start) and the first after the end (CPU and figures over the window, which
    // so lasts `seconds` to `seconds` + 1 s; `figures_window_s` says how long for each).
    let readers: Vec<Option<Reader<ProcessStats>>> = perch_ipc::STATS_PROCESSES
        .iter()
        .map(|p| node.reader_buffered(Topic::Stats(p), 4).ok())
        .collect();
    let view_reader: Option<Reader<ProcessStats>> = view
        .is_some()
        .then(|| node.reader_buffered(Topic::Stats("view"), 4).ok())
        .flatten();
    let stats_timeout = Duration::from_millis(2500);
    let cpu0 = stats_at(&readers, measure_from, stats_timeout);
    while now_ns() < stop_at && !shutdown.requested() {
        std::thread::sleep(Duration::from_millis(20));
    }
    let end = stats_at(&readers, stop_at, stats_timeout);
    let view_stats = view_reader.as_ref().and_then(|r| r.latest());
    let taps = tap_thread
        .join()
        .map_err(|_| BenchError::Panicked("vehicle tap"))?;
    let died: Vec<String> = children
        .iter_mut()
        .filter_map(|(n, c)| matches!(c.try_wait(), Ok(Some(_))).then(|| n.clone()))
        .collect();
    stop_children(&mut children);
    let _ = std::fs::remove_dir_all(&dir);
    // the baseline again, so the pipeline is bracketed: a VM's speed changes within minutes
    let after = after_seconds(seconds);
    eprintln!("bench: the bare timer loop and the bare iceoryx2 hop again, {after} s each ...");
    let (timer_after, hop_after) = baseline(after, rt, shutdown)?;

    let find = |proc_: &str, name: &str| -> Option<LoopFigures> {
        let i = perch_ipc::STATS_PROCESSES
            .iter()
            .position(|p| *p == proc_)?;
        end[i].as_ref()?.find_loop(name).copied()
    };
    let wake = find("guidance", "wake");
    let frame_age = find("guidance", "frame-age");
    let guidance_counter = |name: &str| {
        let i = perch_ipc::STATS_PROCESSES
            .iter()
            .position(|p| *p == "guidance")?;
        end[i].as_ref()?.counter(name)
    };
    let lock_state = guidance_counter("frame-lock").map(|s| match s {
        2 => "locked",
        1 => "locking",
        _ => "free-running",
    });
    let sp_lat = find("link", "setpoint-latency");
    let sp_hops = find("link", "setpoint-hops");
    let cmd_hop = find("link", "command-hop");
    let gate = find("safety", "gate");
    let compute = find("guidance", "compute");
    let vis_lat = find("link", "vision-latency");
    // mocap's own hop: NatNet datagram received -> MocapFrame published (its `decode` figure)
    let mocap_hop = find("mocap", "decode");
    let ratio = |a: Option<u64>, b: u64| a.map(|a| a as f64 / b.max(1) as f64);
    let cpu: Vec<Value> = perch_ipc::STATS_PROCESSES
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let pct = match (&cpu0[i], &end[i]) {
                (Some(a), Some(b)) if b.publish_ns > a.publish_ns => Some(
                    100.0 * (b.cpu_ns - a.cpu_ns) as f64 / (b.publish_ns - a.publish_ns) as f64,
                ),
                _ => None,
            };
            json!({"process": p, "cpu_percent": pct})
        })
        .collect();
    let windows: serde_json::Map<String, Value> = perch_ipc::STATS_PROCESSES
        .iter()
        .zip(&end)
        .map(|(p, e)| {
            let w = e.map(|e| e.publish_ns.saturating_sub(measure_from) as f64 / 1e9);
            (p.to_string(), json!(w))
        })
        .collect();
    let vehicles: Vec<Value> = taps
        .iter()
        .enumerate()
        .map(|(i, t)| {
            json!({"vehicle": i, "setpoints": t.setpoints, "vision": t.vision, "heartbeats": t.heartbeats,
                "setpoint_rate_hz": t.setpoints as f64 / seconds,
                "interval": figures_json(&t.intervals), "missed_setpoints": t.intervals.missed()})
        })
        .collect();
    Ok(json!({
        "seconds": seconds,
        // how long each process's figures ran (from the end of the warm-up to its stats sample)
        "figures_window_s": windows,
        "bare_timer_lateness": figures_json(&timer),
        "bare_hop_latency": figures_json(&hop),
        "bare_timer_lateness_after": figures_json(&timer_after),
        "bare_hop_latency_after": figures_json(&hop_after),
        // how long the timer loop and the hop ran each in the bracket after the pipeline
        "bare_hop_after_seconds": after,
        "guidance_wake_lateness": wake.as_ref().map(wire_json),
        // the age of the frame each guidance tick used (tick start - mocap's publish), and the
        // frame lock's state and phase error at the end ([guidance.frame_lock])
        "frame_age_at_tick": frame_age.as_ref().map(wire_json),
        "frame_lock": {
            "state": lock_state,
            "phase_error_us": guidance_counter("frame-lock-error-us"),
            "late_frames": guidance_counter("frames-late"),
        },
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
        "ratios": {
            "wake_p50_minus_bare_us": wake.map(|w| (w.p50_ns as f64 - timer.quantile(0.5) as f64) / 1e3),
            "wake_p99_over_bare": ratio(wake.map(|w| w.p99_ns), timer.quantile(0.99)),
            "wake_p99_over_bare_after": ratio(wake.map(|w| w.p99_ns), timer_after.quantile(0.99)),
            "setpoint_latency_p50_over_hop": ratio(sp_lat.map(|w| w.p50_ns), hop.quantile(0.5)),
            "setpoint_hops_p50_over_hop": ratio(sp_hops.map(|w| w.p50_ns), hop.quantile(0.5)),
            "vision_latency_p50_over_hop": ratio(vis_lat.map(|w| w.p50_ns), hop.quantile(0.5)),
            "setpoint_latency_p50_over_hop_after":
                ratio(sp_lat.map(|w| w.p50_ns), hop_after.quantile(0.5)),
            "hop_p50_after_over_before": ratio(Some(hop_after.quantile(0.5)), hop.quantile(0.5)),
        },
        "vehicles": vehicles,
        "cpu": cpu,
        "processes_died": died,
        "view": view_stats.map(|v| json!({
            "clients": v.counter("clients"),
            "samples": v.counter("samples"),
            "gaps": v.counter("gaps"),
            "sent": v.counter("sent"),
            "client_rejected": v.counter("client-rejected"),
            "cpu_s": v.cpu_ns as f64 / 1e9,
        })),
    }))
}

/// Prints the bench report as the jitter table.
pub fn print_table(r: &Value, to_stderr: bool) {
    let mut out = String::new();
    macro_rules! println { ($($a:tt)*) => {{ out.push_str(&format!($($a)*)); out.push('\n'); }} }
    println!(
        "perch bench over {} s (times in microseconds)",
        r["seconds"]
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
    ] {
        let f = &r[key];
        if f.is_null() {
            println!("{name:<28} (not measured)");
            continue;
        }
        println!(
            "{:<28} {:>8} {:>7} {:>9.1} {:>9.1} {:>9.1} {:>9.1}",
            name,
            f["count"],
            f["missed"],
            f["p50_us"].as_f64().unwrap_or(f64::NAN),
            f["p99_us"].as_f64().unwrap_or(f64::NAN),
            f["p999_us"].as_f64().unwrap_or(f64::NAN),
            f["max_us"].as_f64().unwrap_or(f64::NAN)
        );
    }
    for v in r["vehicles"].as_array().into_iter().flatten() {
        let f = &v["interval"];
        println!(
            "{:<28} {:>8} {:>7} {:>9.1} {:>9.1} {:>9.1} {:>9.1}",
            format!("setpoint interval veh {}", v["vehicle"]),
            f["count"],
            v["missed_setpoints"],
            f["p50_us"].as_f64().unwrap_or(f64::NAN),
            f["p99_us"].as_f64().unwrap_or(f64::NAN),
            f["p999_us"].as_f64().unwrap_or(f64::NAN),
            f["max_us"].as_f64().unwrap_or(f64::NAN)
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
    if to_stderr {
        eprint!("{out}");
    } else {
        print!("{out}");
    }
}
