//! `perch top`: the operator's live view, refreshed a few times a second. It exits cleanly on
//! `q` or Ctrl-C and leaves the terminal as it found it (termios restored, cursor shown).

use crate::client::{stats_json, ClientError};
use perch_common::{now_ns, Inlet, PerchNode, Shutdown};
use perch_ipc::*;
use std::io::{Read, Write};
use std::time::Duration;

/// Puts the terminal in non-canonical, no-echo mode and restores it on drop.
struct RawTerminal {
    saved: Option<libc::termios>,
}

impl RawTerminal {
    fn new() -> Self {
        // SAFETY: tcgetattr/tcsetattr on stdin with a termios we own; a non-tty fails harmlessly.
        unsafe {
            let mut t: libc::termios = std::mem::zeroed();
            if libc::tcgetattr(0, &mut t) != 0 {
                return Self { saved: None };
            }
            let saved = t;
            t.c_lflag &= !(libc::ICANON | libc::ECHO);
            t.c_cc[libc::VMIN] = 0;
            t.c_cc[libc::VTIME] = 0;
            libc::tcsetattr(0, libc::TCSANOW, &t);
            Self { saved: Some(saved) }
        }
    }
}

impl Drop for RawTerminal {
    fn drop(&mut self) {
        if let Some(t) = self.saved {
            // SAFETY: restores the attributes read in `new`.
            unsafe { libc::tcsetattr(0, libc::TCSANOW, &t) };
        }
        print!("\x1b[?25h");
        let _ = std::io::stdout().flush();
    }
}

fn name<T: Copy, E>(v: Result<T, E>, f: impl Fn(T) -> &'static str) -> &'static str {
    v.map(f).unwrap_or("?")
}

/// What one view of a pipeline shows: the newest sample of each service heard.
#[derive(Debug, Clone, Default)]
pub(crate) struct TopSamples {
    pub(crate) supervisor: Option<SupervisorStatus>,
    pub(crate) setpoint: Option<Setpoint>,
    pub(crate) frame: Option<MocapFrame>,
    pub(crate) verdict: Option<Verdict>,
    pub(crate) vehicles: Option<VehicleStatus>,
    /// The newest stats of each of [`STATS_PROCESSES`], in their order.
    pub(crate) stats: Vec<Option<ProcessStats>>,
}

impl TopSamples {
    pub(crate) fn new() -> Self {
        Self {
            stats: vec![None; STATS_PROCESSES.len()],
            ..Default::default()
        }
    }
}

/// Appends one pipeline's view to `o` under the line `title`; `now` is the pipeline host's
/// CLOCK_MONOTONIC (the ages are differences on it).
pub(crate) fn render(o: &mut String, title: &str, s: &TopSamples, now: u64) {
    o.push_str(title);
    o.push_str("\n\n");
    o.push_str(&format!(
        "{:<12} {:>8} {:>8} {:>8}\n",
        "process", "pid", "alive", "restarts"
    ));
    for p in s
        .supervisor
        .as_ref()
        .map(|s| s.processes().to_vec())
        .unwrap_or_default()
    {
        o.push_str(&format!(
            "{:<12} {:>8} {:>8} {:>8}\n",
            p.name.as_str(),
            p.pid,
            p.running != 0,
            p.restarts
        ));
    }
    o.push_str(&format!(
        "\n{:<10} {:<18} {:>8} {:>7} {:>9} {:>9} {:>9} {:>6}\n",
        "process", "loop", "count", "missed", "p50_us", "p99_us", "max_us", "cpu%"
    ));
    for st in s.stats.iter().flatten() {
        let j = stats_json(st);
        for l in j["loops"].as_array().into_iter().flatten() {
            o.push_str(&format!(
                "{:<10} {:<18} {:>8} {:>7} {:>9.1} {:>9.1} {:>9.1} {:>6.2}\n",
                st.process.as_str(),
                l["name"].as_str().unwrap_or("?"),
                l["count"],
                l["missed"],
                l["p50_us"].as_f64().unwrap_or(0.0),
                l["p99_us"].as_f64().unwrap_or(0.0),
                l["max_us"].as_f64().unwrap_or(0.0),
                j["cpu_percent"].as_f64().unwrap_or(0.0)
            ));
        }
    }
    if let Some(g) = s
        .stats
        .iter()
        .flatten()
        .find(|s| s.process.as_str() == "guidance")
    {
        if let Some(l) = crate::client::frame_lock_line(&crate::client::frame_lock_json(g)) {
            o.push_str(&l);
            o.push('\n');
        }
    }
    if let Some(sp) = s.setpoint {
        o.push_str(&format!(
            "\nphase {}  law {}  z_r^o {:.3} m  dz_r^o {:.3} m/s  u {:.3} m/s2\n",
            name(Phase::try_from(sp.phase), Phase::as_str),
            name(Law::try_from(sp.law), Law::as_str),
            sp.reference.z_r,
            sp.reference.dz_r,
            sp.reference.u
        ));
    }
    if let Some(f) = s.frame {
        let (t, fo) = (f.bodies[BODY_TARGET], f.bodies[BODY_FOLLOWER]);
        o.push_str(&format!(
            "measured z_r {:.3} m  dz_r {:.3} m/s  (frame {}, age {:.1} ms)\n",
            t.position[2] - fo.position[2],
            t.velocity[2] - fo.velocity[2],
            f.frame_number,
            now.saturating_sub(f.capture_ns) as f64 / 1e6
        ));
    }
    if let Some(v) = s.verdict {
        o.push_str(&format!(
            "safety {}  reasons {:?}  H_tf {:.3} m  H_b {:.3} m\n",
            name(SafetyState::try_from(v.state), SafetyState::as_str),
            reason::names(v.reasons),
            v.h_tf,
            v.h_b
        ));
    }
    if let Some(v) = s.vehicles {
        for (i, veh) in v.vehicles.iter().enumerate() {
            let hb = if veh.last_heartbeat_ns == 0 {
                "never".into()
            } else {
                format!(
                    "{:.0} ms",
                    now.saturating_sub(veh.last_heartbeat_ns) as f64 / 1e6
                )
            };
            o.push_str(&format!(
                "{:<9} sysid {:>3}  {:<20} armed {:<5}  mode {:>8}  landed {}  heartbeat {hb}\n",
                if i == BODY_TARGET {
                    "target"
                } else {
                    "follower"
                },
                veh.system_id,
                name(FlightState::try_from(veh.flight), FlightState::as_str),
                veh.armed != 0,
                veh.custom_mode,
                veh.landed_state
            ));
        }
    }
}

/// Redraws the screen with `screen()` a few times a second until `q`, Ctrl-C, or `frames`
/// refreshes (0 = forever).
pub(crate) fn refresh(shutdown: &Shutdown, frames: u64, mut screen: impl FnMut() -> String) {
    let _term = RawTerminal::new();
    let mut n = 0u64;
    print!("\x1b[?25l");
    while !shutdown.requested() && (frames == 0 || n < frames) {
        n += 1;
        let mut o = String::from("\x1b[H\x1b[2J");
        o.push_str(&screen());
        print!("{o}");
        let _ = std::io::stdout().flush();
        // a few refreshes a second; q quits
        let until = now_ns() + 250_000_000;
        while now_ns() < until && !shutdown.requested() {
            let mut b = [0u8; 8];
            if let Ok(k) = std::io::stdin().read(&mut b) {
                if b[..k].contains(&b'q') {
                    return;
                }
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

/// Runs the live view until `q`, Ctrl-C, or `frames` refreshes (for tests; 0 = forever).
pub fn run(ns: &str, shutdown: &Shutdown, frames: u64) -> Result<i32, ClientError> {
    let node = PerchNode::new(&format!("top-{}", std::process::id()), ns)?;
    let sup: Inlet<SupervisorStatus> = node.inlet(Topic::SupervisorStatus)?;
    let sp: Inlet<Setpoint> = node.inlet(Topic::Setpoint)?;
    let fr: Inlet<MocapFrame> = node.inlet(Topic::Frame)?;
    let vd: Inlet<Verdict> = node.inlet(Topic::Verdict)?;
    let ve: Inlet<VehicleStatus> = node.inlet(Topic::Vehicles)?;
    let stats: Vec<Inlet<ProcessStats>> = STATS_PROCESSES
        .iter()
        .map(|p| node.inlet(Topic::Stats(p)))
        .collect::<Result<_, _>>()?;
    let mut s = TopSamples::new();
    let title = format!("perch top  namespace {ns}  (q to quit)");
    refresh(shutdown, frames, || {
        s.supervisor = sup.latest().or(s.supervisor);
        s.setpoint = sp.latest().or(s.setpoint);
        s.frame = fr.latest().or(s.frame);
        s.verdict = vd.latest().or(s.verdict);
        s.vehicles = ve.latest().or(s.vehicles);
        for (i, inlet) in stats.iter().enumerate() {
            s.stats[i] = inlet.latest().or(s.stats[i]);
        }
        let mut o = String::new();
        render(&mut o, &title, &s, now_ns());
        o
    });
    Ok(0)
}
