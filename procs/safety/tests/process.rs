//! The process end to end: the `perch-safety` binary in its own namespace, fed frames and
//! setpoints by this test through iceoryx2, its commands and verdicts read back.
//!
//! Timing is measured and printed; the assertions are generous (this is a shared 2-core VM).

// exact comparisons are the point here: boundary values and bit-identical passthrough
#![allow(clippy::float_cmp)]

use perch_common::{now_ns, Inlet, Outlet, PerchNode, PeriodicTimer};
use perch_ipc::{
    reason, BodyPose, Command, CommandSource, MocapFrame, OperatorOp, OperatorRequest, Phase,
    ProcessStats, SafetyState, Setpoint, Topic, VehicleSetpoint, Verdict, BODY_FOLLOWER,
    BODY_TARGET,
};
use std::collections::HashMap;
use std::path::PathBuf;
use std::process::{Child, Command as Proc, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

const MS: u64 = 1_000_000;

fn unique_ns() -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    format!(
        "ts{}x{}",
        std::process::id(),
        N.fetch_add(1, Ordering::SeqCst)
    )
}

fn temp_dir(ns: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("perch-safety-{ns}"));
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

/// A launch file with a copy of the shipped `[safety]` section.
fn config_file(dir: &std::path::Path, edit: impl FnOnce(&mut toml::Table)) -> PathBuf {
    let shipped = concat!(env!("CARGO_MANIFEST_DIR"), "/../../pipeline.toml");
    let text = std::fs::read_to_string(shipped).expect("pipeline.toml");
    let table: toml::Table = text.parse().expect("toml");
    let mut safety = table["safety"].as_table().expect("[safety]").clone();
    edit(&mut safety);
    let mut out = toml::Table::new();
    out.insert("safety".into(), toml::Value::Table(safety));
    let path = dir.join("pipeline.toml");
    std::fs::write(&path, toml::to_string(&out).expect("toml")).expect("write config");
    path
}

/// The child process; stopped (SIGTERM, then SIGKILL) and its log printed when dropped.
struct Safety {
    child: Child,
    log: PathBuf,
}

impl Safety {
    fn start(ns: &str, config: &std::path::Path, dir: &std::path::Path) -> Self {
        let log = dir.join("safety.log");
        let child = Proc::new(env!("CARGO_BIN_EXE_perch-safety"))
            .arg("--config")
            .arg(config)
            .env("PERCH_NS", ns)
            .env("RUST_LOG", "info")
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&log).expect("log file"))
            .spawn()
            .expect("spawn perch-safety");
        Self { child, log }
    }

    /// SIGTERM, then wait up to 3 s; returns the exit status if it exited by itself.
    fn stop(&mut self) -> Option<std::process::ExitStatus> {
        // SAFETY: kill() on our own child's pid.
        unsafe { libc::kill(self.child.id() as i32, libc::SIGTERM) };
        let t = Instant::now();
        while t.elapsed() < Duration::from_secs(3) {
            if let Ok(Some(s)) = self.child.try_wait() {
                return Some(s);
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        None
    }
}

impl Drop for Safety {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
        let log = std::fs::read_to_string(&self.log).unwrap_or_default();
        println!("---- perch-safety log ----\n{log}---- end of log ----");
    }
}

const TARGET_SP: [f64; 3] = [0.0, 0.0, -1.5];
const FOLLOWER_SP: [f64; 3] = [0.0, 0.0, -2.5];
/// Where mocap sees the target (a little off its set-point).
const TARGET_SEEN: [f64; 3] = [0.05, -0.02, -1.52];

/// The test's side of the pipeline: mocap at 100 Hz and guidance at 50 Hz, on one timer.
struct World {
    frames: Outlet<MocapFrame>,
    setpoints: Outlet<Setpoint>,
    operator: Outlet<OperatorRequest>,
    commands: Inlet<Command>,
    verdicts: Inlet<Verdict>,
    stats: Inlet<ProcessStats>,
    timer: PeriodicTimer,
    tick: u64,
    /// Guidance publishes while true.
    guidance: bool,
    /// Mocap publishes while true.
    mocap: bool,
    /// The follower's measured offset north of the target, m.
    follower_dn: f64,
    sent: HashMap<u64, Setpoint>,
    sent_ns: Vec<u64>,
    /// When each of this test's frames was published.
    frame_ns: Vec<u64>,
    last_setpoint_ns: u64,
    got: Vec<Command>,
    verdicts_got: Vec<Verdict>,
    last_stats: Option<ProcessStats>,
}

fn body(p: [f64; 3]) -> BodyPose {
    BodyPose {
        position: p,
        quat_wxyz: [1.0, 0.0, 0.0, 0.0],
        valid: 1,
        ..Default::default()
    }
}

impl World {
    fn new(node: &PerchNode) -> Self {
        Self {
            frames: node.outlet(Topic::Frame).expect("frame outlet"),
            setpoints: node.outlet(Topic::Setpoint).expect("setpoint outlet"),
            operator: node.outlet(Topic::Operator).expect("operator outlet"),
            commands: node
                .inlet_buffered(Topic::Command, 256)
                .expect("command inlet"),
            verdicts: node
                .inlet_buffered(Topic::Verdict, 256)
                .expect("verdict inlet"),
            stats: node.inlet(Topic::Stats("safety")).expect("stats inlet"),
            timer: PeriodicTimer::new(Duration::from_millis(10)),
            tick: 0,
            guidance: true,
            mocap: true,
            follower_dn: 0.0,
            sent: HashMap::new(),
            sent_ns: Vec::new(),
            frame_ns: Vec::new(),
            last_setpoint_ns: 0,
            got: Vec::new(),
            verdicts_got: Vec::new(),
            last_stats: None,
        }
    }

    fn step(&mut self) {
        let tick = self.timer.wait();
        self.tick += 1;
        let f = [
            TARGET_SEEN[0] + self.follower_dn,
            TARGET_SEEN[1],
            TARGET_SEEN[2] - 1.0,
        ];
        if self.mocap {
            let mut sent_at = 0;
            self.frames
                .publish(|seq, now| {
                    sent_at = now;
                    MocapFrame {
                        seq,
                        frame_number: seq,
                        capture_ns: now - 2 * MS,
                        receive_ns: now - MS / 2,
                        publish_ns: now,
                        bodies: [body(TARGET_SEEN), body(f)],
                    }
                })
                .expect("publish frame");
            self.frame_ns.push(sent_at);
        }
        if self.guidance && self.tick & 1 == 0 {
            let mut sp = Setpoint {
                tick: self.tick,
                tick_ns: tick.deadline_ns,
                phase: Phase::Landing as u8,
                law: 1,
                ..Default::default()
            };
            sp.vehicles[BODY_TARGET] = VehicleSetpoint {
                position: TARGET_SP,
                yaw: 0.3,
                type_mask: 2552,
                valid: 1,
                ..Default::default()
            };
            sp.vehicles[BODY_FOLLOWER] = VehicleSetpoint {
                position: FOLLOWER_SP,
                velocity: [0.0, 0.0, 0.1 + self.tick as f64 * 1e-6],
                accel: [0.0, 0.0, -0.05],
                yaw: -0.7,
                type_mask: 2048,
                valid: 1,
                ..Default::default()
            };
            sp.reference.z_r = 1.0;
            sp.reference.dz_r = -0.1;
            let mut sent = sp;
            self.setpoints
                .publish(|seq, now| {
                    sent.seq = seq;
                    sent.publish_ns = now;
                    sent
                })
                .expect("publish setpoint");
            self.last_setpoint_ns = sent.publish_ns;
            self.sent_ns.push(sent.publish_ns);
            self.sent.insert(sent.seq, sent);
        }
        while let Some(c) = self.commands.next() {
            self.got.push(c);
        }
        while let Some(v) = self.verdicts.next() {
            self.verdicts_got.push(v);
        }
        if let Some(s) = self.stats.latest() {
            self.last_stats = Some(s);
        }
    }

    /// Steps for `ms` milliseconds; returns the commands and verdicts received meanwhile.
    fn run_ms(&mut self, ms: u64) -> (Vec<Command>, Vec<Verdict>) {
        let (c0, v0) = (self.got.len(), self.verdicts_got.len());
        for _ in 0..ms / 10 {
            self.step();
        }
        (self.got[c0..].to_vec(), self.verdicts_got[v0..].to_vec())
    }

    /// The reasons that a pause of this test's own streams since `from_ns` explains (a hiccup
    /// of the test process on this shared VM, not of safety): guidance-silent when its
    /// setpoints paused past 22 ms (the deadline is 25 ms, every 20 ms is normal), mocap-stale
    /// when its frames paused past 90 ms (stale at 100 ms, every 10 ms is normal).
    fn pauses_since(&self, from_ns: u64) -> (u32, u64, u64) {
        let sp = longest_gap(&self.sent_ns, from_ns);
        let fr = longest_gap(&self.frame_ns, from_ns);
        let mut r = 0;
        if sp > 22 * MS {
            r |= reason::GUIDANCE_SILENT;
        }
        if fr > 90 * MS {
            r |= reason::MOCAP_STALE;
        }
        (r, sp, fr)
    }

    /// Checks that every verdict since `from_ns` is `state` with exactly `reasons`, or, where
    /// it is not, that it has all of `reasons` plus only extra ones that a real pause of this
    /// test's own streams explains (and is then `state` or a hold), and says so.
    fn only_hiccups(&self, from_ns: u64, verdicts: &[Verdict], state: SafetyState, reasons: u32) {
        let odd: Vec<_> = verdicts
            .iter()
            .filter(|v| !(is(v, state) && v.reasons == reasons))
            .collect();
        if odd.is_empty() {
            return;
        }
        let (allowed, sp, fr) = self.pauses_since(from_ns);
        let explained = |v: &Verdict| {
            let extra = v.reasons & !reasons;
            v.reasons & reasons == reasons
                && extra != 0
                && extra & !allowed == 0
                && (is(v, state) || is(v, SafetyState::Hold))
        };
        assert!(
            odd.iter().all(|v| explained(v)),
            "unexpected verdicts (want {state:?} with reasons {reasons:#x}): {odd:?} \
             (longest pause of the test's setpoints {sp} ns, of its frames {fr} ns)"
        );
        println!(
            "note: this test's own streams paused (setpoints {:.1} ms, frames {:.1} ms: a \
             hiccup of the test process): {} verdicts with reasons {allowed:#x} too, rightly",
            sp as f64 / 1e6,
            fr as f64 / 1e6,
            odd.len()
        );
    }

    /// Whether the verdict `c` went with saw mocap stale (a pause of this test's frames): its
    /// hold is then a blind one, where the follower was last measured (tested on its own in
    /// `tests/mocap_track.rs`), not the one the check in hand expects.
    fn blind(&self, c: &Command) -> bool {
        self.verdicts_got
            .iter()
            .any(|v| v.seq == c.verdict_seq && v.reasons & reason::MOCAP_STALE != 0)
    }

    /// Steps until `pred` holds for a received verdict (at most `ms`); the verdict if it did.
    fn until(&mut self, ms: u64, pred: impl Fn(&Verdict) -> bool) -> Option<Verdict> {
        let v0 = self.verdicts_got.len();
        for _ in 0..ms / 10 {
            self.step();
            if let Some(v) = self.verdicts_got[v0..].iter().find(|v| pred(v)) {
                return Some(*v);
            }
        }
        None
    }
}

/// The longest gap in `times` since `from_ns` (counting from the last one before it, and up
/// to now).
fn longest_gap(times: &[u64], from_ns: u64) -> u64 {
    let start = times.partition_point(|&t| t < from_ns).saturating_sub(1);
    times[start..]
        .windows(2)
        .map(|p| p[1] - p[0])
        .chain([now_ns().saturating_sub(*times.last().unwrap_or(&0))])
        .max()
        .unwrap_or(0)
}

fn bits(v: &VehicleSetpoint) -> (Vec<u64>, u16, u8, [u8; 5]) {
    let f = v
        .position
        .iter()
        .chain(&v.velocity)
        .chain(&v.accel)
        .chain([&v.yaw])
        .map(|x| x.to_bits())
        .collect();
    (f, v.type_mask, v.valid, v._pad)
}

fn is(v: &Verdict, s: SafetyState) -> bool {
    v.state == s as u8
}

fn stats_line(s: &ProcessStats) -> String {
    let mut out = String::new();
    for l in s.loops() {
        out += &format!(
            "  {}: n={} missed={} p50={:.1}us p99={:.1}us max={:.1}us\n",
            l.name.as_str(),
            l.count,
            l.missed,
            l.p50_ns as f64 / 1e3,
            l.p99_ns as f64 / 1e3,
            l.max_ns as f64 / 1e3
        );
    }
    for c in s.counters() {
        out += &format!("  {} = {}\n", c.name.as_str(), c.value);
    }
    out
}

#[test]
fn gate_hold_resume_cone_abort() {
    let ns = unique_ns();
    let dir = temp_dir(&ns);
    // The synthetic world here is noise-free and steps the follower sideways in one frame: its
    // bit-identical poses and its steps are what the frozen and jump checks (rightly) hold, so
    // they are off in this test; they have their own tests (tests/mocap_track.rs).
    let config = config_file(&dir, |t| {
        t.insert("frozen_ms".into(), 0.into());
        t.insert("jump_margin_m".into(), 100.0.into());
    });
    let node = PerchNode::new("safety-test", &ns).expect("node");
    let mut w = World::new(&node);
    let mut safety = Safety::start(&ns, &config, &dir);

    // ---- start-up with nothing: Hold verdicts at the setpoint cadence, and no command at all
    w.guidance = false;
    w.mocap = false;
    let v = w
        .until(5000, |_| true)
        .expect("no verdict within 5 s of starting");
    assert!(is(&v, SafetyState::Hold));
    assert_eq!(v.reasons, reason::GUIDANCE_SILENT | reason::MOCAP_STALE);
    assert_eq!((v.frame_age_ns, v.setpoint_age_ns), (u64::MAX, u64::MAX));
    let (cmds, verdicts) = w.run_ms(300);
    assert!(cmds.is_empty(), "a command made of nothing: {cmds:?}");
    assert!(verdicts.len() >= 8, "{} verdicts in 300 ms", verdicts.len());

    // ---- mocap alone: holds computed by safety, without guidance, at the setpoint cadence
    w.mocap = true;
    w.until(3000, |v| v.reasons == reason::GUIDANCE_SILENT)
        .expect("mocap not seen");
    let (cmds, _) = w.run_ms(400);
    assert!(cmds.len() >= 12, "{} holds in 400 ms", cmds.len());
    for c in &cmds {
        assert_eq!(c.source, CommandSource::SafetyHold as u8);
        // the target holds where it was seen, the follower at the measured z_r (1 m) above it
        assert_eq!(c.vehicles[BODY_TARGET].position, TARGET_SEEN);
        let f = c.vehicles[BODY_FOLLOWER].position;
        assert_eq!((f[0], f[1]), (TARGET_SEEN[0], TARGET_SEEN[1]));
        assert!((f[2] - (TARGET_SEEN[2] - 1.0)).abs() < 1e-9, "{f:?}");
    }

    // ---- guidance starts: the first approved setpoint
    w.guidance = true;
    let first = w.until(3000, |v| is(v, SafetyState::Safe));
    assert!(
        first.is_some(),
        "no Safe verdict within 3 s of guidance starting"
    );

    // ---- safe passthrough, bit-identical
    let t0 = now_ns();
    let (cmds, verdicts) = w.run_ms(600);
    w.only_hiccups(t0, &verdicts, SafetyState::Safe, 0);
    let guided: Vec<_> = cmds
        .iter()
        .filter(|c| c.source == CommandSource::Guidance as u8)
        .collect();
    if verdicts.iter().all(|v| is(v, SafetyState::Safe)) {
        assert_eq!(
            guided.len(),
            cmds.len(),
            "only guidance commands while safe"
        );
    }
    assert!(guided.len() >= 15, "{} commands in 600 ms", guided.len());
    for c in &guided {
        let sp = w.sent.get(&c.setpoint_seq).expect("a setpoint we sent");
        for i in 0..2 {
            assert_eq!(bits(&c.vehicles[i]), bits(&sp.vehicles[i]), "vehicle {i}");
        }
        assert_eq!(c.reference, sp.reference);
        assert_eq!(c.origin_ns, sp.tick_ns);
        assert_eq!(c.state, SafetyState::Safe as u8);
    }
    let mut gates: Vec<u64> = guided
        .iter()
        .map(|c| c.publish_ns - w.sent[&c.setpoint_seq].publish_ns)
        .collect();
    gates.sort_unstable();
    println!(
        "gate (setpoint publish -> command publish), {} samples: p50 {:.1} us, max {:.1} us",
        gates.len(),
        gates[gates.len() / 2] as f64 / 1e3,
        gates[gates.len() - 1] as f64 / 1e3
    );
    // every setpoint gets its command (consecutive seqs, none skipped), bar scheduling hiccups
    let seqs: Vec<u64> = guided.iter().map(|c| c.setpoint_seq).collect();
    let skipped = seqs.windows(2).filter(|p| p[1] != p[0] + 1).count();
    assert!(skipped <= 3, "setpoints without a command: {seqs:?}");

    // ---- guidance stops: hold, at once and at the setpoint cadence
    w.guidance = false;
    w.step();
    let last_sp = w.last_setpoint_ns;
    let (cmds, verdicts) = w.run_ms(600);
    let holds: Vec<_> = cmds
        .iter()
        .filter(|c| c.publish_ns > last_sp && c.source == CommandSource::SafetyHold as u8)
        .collect();
    assert!(!holds.is_empty(), "no hold command after guidance stopped");
    let reaction = holds[0].publish_ns - last_sp;
    println!(
        "hold reaction: {:.2} ms after the last setpoint ({:.2} ms after the missed one was due)",
        reaction as f64 / 1e6,
        (reaction as f64 - 20e6) / 1e6
    );
    assert!(
        reaction < 200 * MS,
        "first hold {reaction} ns after the last setpoint"
    );
    assert!(
        reaction > 20 * MS,
        "a hold before the setpoint was even due"
    );
    let intervals: Vec<u64> = holds
        .windows(2)
        .map(|p| p[1].publish_ns - p[0].publish_ns)
        .collect();
    let span = holds[holds.len() - 1].publish_ns - holds[0].publish_ns;
    let mean = span as f64 / intervals.len() as f64;
    println!(
        "hold cadence: {} holds, mean interval {:.2} ms ({:.1} Hz), min {:.2} ms, max {:.2} ms",
        holds.len(),
        mean / 1e6,
        1e9 / mean,
        *intervals.iter().min().expect("intervals") as f64 / 1e6,
        *intervals.iter().max().expect("intervals") as f64 / 1e6
    );
    assert!((15e6..30e6).contains(&mean), "mean hold interval {mean} ns");
    assert!(holds.len() >= 15, "{} holds in ~600 ms", holds.len());
    let after: Vec<Verdict> = verdicts
        .iter()
        .filter(|v| v.publish_ns >= holds[0].publish_ns)
        .copied()
        .collect();
    w.only_hiccups(
        holds[0].publish_ns,
        &after,
        SafetyState::Hold,
        reason::GUIDANCE_SILENT,
    );
    for h in &holds {
        let t = &h.vehicles[BODY_TARGET];
        let f = &h.vehicles[BODY_FOLLOWER];
        assert_eq!(
            t.position, TARGET_SP,
            "the target holds its last approved set-point"
        );
        assert_eq!(t.yaw, 0.3);
        // the follower: straight above the measured target, at the approved z_r (1 m)
        assert_eq!(f.position[0], TARGET_SEEN[0]);
        assert_eq!(f.position[1], TARGET_SEEN[1]);
        assert!((f.position[2] - (TARGET_SEEN[2] - 1.0)).abs() < 1e-12);
        assert_eq!(f.yaw, -0.7);
        for v in [t, f] {
            assert_eq!(
                (v.velocity, v.accel, v.type_mask, v.valid),
                ([0.0; 3], [0.0; 3], 2552, 1)
            );
        }
        assert_eq!(h.state, SafetyState::Hold as u8);
        assert_eq!(h.phase, Phase::Hold as u8);
        assert_eq!(h.setpoint_seq, 0);
        assert!(h.origin_ns <= h.publish_ns && h.publish_ns - h.origin_ns < 50 * MS);
    }

    // ---- guidance resumes: safe again
    w.guidance = true;
    let t = now_ns();
    let back = w.until(3000, |v| is(v, SafetyState::Safe));
    assert!(back.is_some(), "not Safe within 3 s of guidance resuming");
    println!(
        "back to safe {:.1} ms after guidance resumed",
        (now_ns() - t) as f64 / 1e6
    );
    let t0 = now_ns();
    let (cmds, verdicts) = w.run_ms(200);
    w.only_hiccups(t0, &verdicts, SafetyState::Safe, 0);
    if verdicts.iter().all(|v| is(v, SafetyState::Safe)) {
        assert!(cmds
            .iter()
            .all(|c| c.source == CommandSource::Guidance as u8));
    }

    // ---- the follower leaves the cone (z_r = 1, the shipped contact_z_r_m 0.17: H_b = 0.5 *
    // (1 - 0.17) + 0.1 = 0.515)
    w.follower_dn = 0.8;
    let t_cone = now_ns();
    let v = w.until(3000, |v| {
        is(v, SafetyState::Hold) && v.reasons & reason::CONE != 0
    });
    let v = v.expect("no Hold with the follower 0.8 m off");
    w.only_hiccups(t_cone, &[v], SafetyState::Hold, reason::CONE);
    assert!(
        (v.h_tf - 0.8).abs() < 1e-9 && (v.h_b - 0.515).abs() < 1e-9,
        "{v:?}"
    );
    let t0 = now_ns();
    let (cmds, verdicts) = w.run_ms(300);
    w.only_hiccups(t0, &verdicts, SafetyState::Hold, reason::CONE);
    assert!(cmds.len() >= 10, "{} hold commands in 300 ms", cmds.len());
    for c in cmds.iter().filter(|c| !w.blind(c)) {
        assert_eq!(c.source, CommandSource::SafetyHold as u8);
        let f = &c.vehicles[BODY_FOLLOWER];
        // back over the target (eqs. 25-26), at the held z_r
        assert_eq!(
            (f.position[0], f.position[1]),
            (TARGET_SEEN[0], TARGET_SEEN[1])
        );
        assert_eq!(f.velocity, [0.0; 3]);
    }
    // back inside: safe
    w.follower_dn = 0.0;
    assert!(w.until(3000, |v| is(v, SafetyState::Safe)).is_some());

    // ---- operator abort, then a new landing
    w.operator
        .publish(|seq, now| OperatorRequest {
            id: seq,
            publish_ns: now,
            op: OperatorOp::Abort as u8,
            ..Default::default()
        })
        .expect("publish abort");
    let t_abort = now_ns();
    let v = w
        .until(3000, |v| is(v, SafetyState::Abort))
        .expect("no Abort verdict");
    w.only_hiccups(t_abort, &[v], SafetyState::Abort, reason::OPERATOR_ABORT);
    let (cmds, _) = w.run_ms(100);
    assert!(!cmds.is_empty());
    for c in cmds.iter().filter(|c| !w.blind(c)) {
        assert_eq!(c.source, CommandSource::SafetyAbort as u8);
        let f = c.vehicles[BODY_FOLLOWER].position;
        assert_eq!(f, [TARGET_SEEN[0], TARGET_SEEN[1], TARGET_SEEN[2] - 1.5]);
    }
    w.operator
        .publish(|seq, now| OperatorRequest {
            id: seq,
            publish_ns: now,
            op: OperatorOp::Land as u8,
            ..Default::default()
        })
        .expect("publish land");
    // a Land (or Start) clears the abort latch; Resume does not
    assert!(w.until(3000, |v| is(v, SafetyState::Safe)).is_some());

    // ---- its own figures, and its CPU use over a steady second
    let s0 = w.last_stats.expect("stats from safety");
    w.run_ms(2100);
    let s1 = w.last_stats.expect("stats from safety");
    assert!(s1.seq > s0.seq, "stats not published at 1 Hz");
    let cpu = (s1.cpu_ns - s0.cpu_ns) as f64 / (s1.publish_ns - s0.publish_ns) as f64;
    println!(
        "safety stats:\n{}cpu {:.2} % of a core (steady state)",
        stats_line(&s1),
        cpu * 100.0
    );
    assert!(cpu < 0.2, "safety uses {:.1} % of a core", cpu * 100.0);
    let gate = s1.find_loop("gate").expect("gate figures");
    assert!(gate.count > 100);
    let reaction = s1
        .find_loop("hold-reaction")
        .expect("hold-reaction figures");
    assert!(reaction.count >= 1);
    assert!(s1.counter("holds").unwrap_or(0) >= 30);
    assert!(s1.counter("no-command").unwrap_or(0) >= 8);
    assert!(s1.counter("aborts").unwrap_or(0) >= 1);
    assert!(s1.counter("state-changes").unwrap_or(0) >= 7);

    let status = safety.stop().expect("perch-safety did not stop on SIGTERM");
    assert!(status.success(), "{status:?}");
    drop(safety); // prints its log
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn config_errors_exit_non_zero_and_name_the_key() {
    let ns = unique_ns();
    let dir = temp_dir(&ns);
    let config = config_file(&dir, |t| {
        t.insert("cone_margin_m".into(), toml::Value::Float(0.5));
    });
    let out = Proc::new(env!("CARGO_BIN_EXE_perch-safety"))
        .arg("--config")
        .arg(&config)
        .env("PERCH_NS", &ns)
        .output()
        .expect("run perch-safety");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("cone_margin_m") && err.contains("pipeline.toml"),
        "{err}"
    );

    let config = config_file(&dir, |t| {
        t.insert("cone_w".into(), toml::Value::Float(0.5));
    });
    let out = Proc::new(env!("CARGO_BIN_EXE_perch-safety"))
        .arg("--config")
        .arg(&config)
        .env("PERCH_NS", &ns)
        .output()
        .expect("run perch-safety");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("cone_w"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
