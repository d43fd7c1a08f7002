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
    let _term = RawTerminal::new();
    let (mut s_sup, mut s_sp, mut s_fr, mut s_vd, mut s_ve) = (None, None, None, None, None);
    let mut s_stats: Vec<Option<ProcessStats>> = vec![None; stats.len()];
    let mut n = 0u64;
    print!("\x1b[?25l");
    while !shutdown.requested() && (frames == 0 || n < frames) {
        n += 1;
        s_sup = sup.latest().or(s_sup);
        s_sp = sp.latest().or(s_sp);
        s_fr = fr.latest().or(s_fr);
        s_vd = vd.latest().or(s_vd);
        s_ve = ve.latest().or(s_ve);
        for (i, s) in stats.iter().enumerate() {
            s_stats[i] = s.latest().or(s_stats[i]);
        }
        let mut o = String::new();
        o.push_str("\x1b[H\x1b[2J");
        o.push_str(&format!("perch top  namespace {ns}  (q to quit)\n\n"));
        o.push_str(&format!(
            "{:<12} {:>8} {:>8} {:>8}\n",
            "process", "pid", "alive", "restarts"
        ));
        for p in s_sup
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
        for s in s_stats.iter().flatten() {
            let j = stats_json(s);
            for l in j["loops"].as_array().into_iter().flatten() {
                o.push_str(&format!(
                    "{:<10} {:<18} {:>8} {:>7} {:>9.1} {:>9.1} {:>9.1} {:>6.2}\n",
                    s.process.as_str(),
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
        if let Some(g) = s_stats
            .iter()
            .flatten()
            .find(|s| s.process.as_str() == "guidance")
        {
            if let Some(l) = crate::client::frame_lock_line(&crate::client::frame_lock_json(g)) {
                o.push_str(&l);
                o.push('\n');
            }
        }
        if let Some(s) = s_sp {
            o.push_str(&format!(
                "\nphase {}  law {}  z_r^o {:.3} m  dz_r^o {:.3} m/s  u {:.3} m/s2\n",
                name(Phase::try_from(s.phase), Phase::as_str),
                name(Law::try_from(s.law), Law::as_str),
                s.reference.z_r,
                s.reference.dz_r,
                s.reference.u
            ));
        }
        if let Some(f) = s_fr {
            let (t, fo) = (f.bodies[BODY_TARGET], f.bodies[BODY_FOLLOWER]);
            o.push_str(&format!(
                "measured z_r {:.3} m  dz_r {:.3} m/s  (frame {}, age {:.1} ms)\n",
                t.position[2] - fo.position[2],
                t.velocity[2] - fo.velocity[2],
                f.frame_number,
                now_ns().saturating_sub(f.capture_ns) as f64 / 1e6
            ));
        }
        if let Some(v) = s_vd {
            o.push_str(&format!(
                "safety {}  reasons {:?}  H_tf {:.3} m  H_b {:.3} m\n",
                name(SafetyState::try_from(v.state), SafetyState::as_str),
                reason::names(v.reasons),
                v.h_tf,
                v.h_b
            ));
        }
        if let Some(v) = s_ve {
            for (i, s) in v.vehicles.iter().enumerate() {
                let hb = if s.last_heartbeat_ns == 0 {
                    "never".into()
                } else {
                    format!(
                        "{:.0} ms",
                        now_ns().saturating_sub(s.last_heartbeat_ns) as f64 / 1e6
                    )
                };
                o.push_str(&format!(
                    "{:<9} sysid {:>3}  {:<20} armed {:<5}  mode {:>8}  landed {}  heartbeat {hb}\n",
                    if i == BODY_TARGET { "target" } else { "follower" },
                    s.system_id,
                    name(FlightState::try_from(s.flight), FlightState::as_str),
                    s.armed != 0,
                    s.custom_mode,
                    s.landed_state
                ));
            }
        }
        print!("{o}");
        let _ = std::io::stdout().flush();
        // a few refreshes a second; q quits
        let until = now_ns() + 250_000_000;
        while now_ns() < until && !shutdown.requested() {
            let mut b = [0u8; 8];
            if let Ok(k) = std::io::stdin().read(&mut b) {
                if b[..k].contains(&b'q') {
                    return Ok(0);
                }
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
    Ok(0)
}
