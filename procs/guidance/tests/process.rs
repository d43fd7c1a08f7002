//! The `perch-guidance` binary against frames published from the test: 50 Hz cadence, the 20 ms
//! tick grid, setpoint contents (eqs. 19, 25-26), its stats, a clean stop on SIGTERM, and a
//! config error that names the file and key.
// bit-exact comparisons are the point of these tests
#![allow(clippy::float_cmp)]

use perch_common::{PerchNode, PeriodicTimer};
use perch_ipc::{
    BodyPose, MocapFrame, Phase, ProcessStats, Setpoint, Topic, BODY_FOLLOWER, BODY_TARGET,
};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_perch-guidance");

fn unique(prefix: &str) -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    format!(
        "{prefix}{}x{}",
        std::process::id(),
        N.fetch_add(1, Ordering::SeqCst)
    )
}

/// Kills the child when the test ends, whatever happened.
struct Guard(Option<Child>, PathBuf);

impl Drop for Guard {
    fn drop(&mut self) {
        if let Some(c) = self.0.as_mut() {
            let _ = c.kill();
            let _ = c.wait();
        }
        let _ = std::fs::remove_file(&self.1);
    }
}

fn write_config(ns: &str, text: &str) -> PathBuf {
    let path = std::env::temp_dir().join(format!("perch-guidance-{ns}.toml"));
    std::fs::write(&path, text).expect("write the config");
    path
}

fn body(p: [f64; 3]) -> BodyPose {
    BodyPose {
        position: p,
        quat_wxyz: [1.0, 0.0, 0.0, 0.0],
        valid: 1,
        ..Default::default()
    }
}

fn quantile(v: &mut [u64], q: f64) -> u64 {
    v.sort_unstable();
    v[((v.len() - 1) as f64 * q) as usize]
}

#[test]
fn the_process_publishes_setpoints_at_50_hz_on_the_tick_grid() {
    let ns = unique("tg");
    let hover = [0.1, -0.2, -1.5];
    let path = write_config(
        &ns,
        &format!(
            "[pipeline]\nnamespace = \"{ns}\"\n\n[guidance]\nlaw = \"bang-bang\"\nautostart = true\nreference_target = \"setpoint\"\n\
             target_hover_ned = [{}, {}, {}]\ntype_mask = 2048\nrt = {{ timer_slack_ns = 1 }}\n",
            hover[0], hover[1], hover[2]
        ),
    );
    let log = std::env::temp_dir().join(format!("perch-guidance-{ns}.log"));
    let child = Command::new(BIN)
        .arg("--config")
        .arg(&path)
        .env("PERCH_NS", &ns)
        .stdin(Stdio::null())
        .stderr(std::fs::File::create(&log).expect("log file"))
        .spawn()
        .expect("start perch-guidance");
    let pid = child.id();
    let mut guard = Guard(Some(child), path);

    let node = PerchNode::new("guidance-test", &ns).expect("node");
    let mut frames = node
        .outlet::<MocapFrame>(Topic::Frame)
        .expect("frame outlet");
    let setpoints = node
        .inlet_buffered::<Setpoint>(Topic::Setpoint, 256)
        .expect("setpoint inlet");
    let stats = node
        .inlet::<ProcessStats>(Topic::Stats("guidance"))
        .expect("stats inlet");

    // frames at 100 Hz: the target sways in N, E; the follower starts 0.3 m above it at rest
    let mut sent: Vec<MocapFrame> = vec![MocapFrame::default()]; // index = seq
    let mut got: Vec<Setpoint> = Vec::new();
    let mut last_stats = None;
    let (mut stats_samples, mut locked_samples) = (0u32, 0u32);
    let mut timer = PeriodicTimer::new(Duration::from_millis(10));
    let start = Instant::now();
    let mut first_at: Option<Instant> = None;
    while start.elapsed() < Duration::from_secs(20) {
        timer.wait();
        let k = sent.len() as f64;
        let t = [
            hover[0] + 0.03 * (k * 0.02).sin(),
            hover[1] + 0.02 * (k * 0.03).cos(),
            hover[2] + 0.001 * (k * 0.05).sin(),
        ];
        let fo = [t[0] + 0.01, t[1] - 0.01, -1.8];
        let seq = frames
            .publish(|seq, now| MocapFrame {
                seq,
                frame_number: seq,
                capture_ns: now - 2_000_000,
                receive_ns: now - 1_000_000,
                publish_ns: now,
                bodies: [body(t), body(fo)],
            })
            .expect("publish a frame");
        sent.push(MocapFrame {
            seq,
            bodies: [body(t), body(fo)],
            ..Default::default()
        });
        while let Some(sp) = setpoints.next() {
            got.push(sp);
        }
        if let Some(s) = stats.latest() {
            if s.counter("frame-lock") == Some(2) {
                locked_samples += 1;
            }
            stats_samples += 1;
            last_stats = Some(s);
        }
        let first_landing = got.iter().any(|s| s.phase == Phase::Landing as u8);
        if first_landing && first_at.is_none() {
            first_at = Some(Instant::now());
        }
        // 4 s after the landing started: bang-bang from 0.3 m takes 2.5 s
        if first_at.is_some_and(|t| t.elapsed() > Duration::from_secs(4)) && last_stats.is_some() {
            break;
        }
    }
    assert!(
        first_at.is_some(),
        "no landing setpoint within 20 s; {} setpoints; log:\n{}",
        got.len(),
        std::fs::read_to_string(&log).unwrap_or_default()
    );

    // cadence: setpoints published within a 2 s window
    let t_end = got.last().expect("setpoints").publish_ns;
    let window = got
        .iter()
        .filter(|s| s.publish_ns + 2_000_000_000 > t_end)
        .count();
    println!("{window} setpoints in the last 2 s (50 Hz: 100)");
    assert!((50..=150).contains(&window), "{window} setpoints in 2 s");

    // the tick grid: consecutive setpoints are two periods apart (a multiple after a stall), as
    // their tick indices say; the frame lock moves the grid by at most its slew (20 us a tick),
    // and a locked tick starts when its frame arrives, up to two margins early
    let early_ns = 2 * perch_guidance::FrameLockConfig::default().margin_us as i64 * 1000;
    let mut near = 0;
    let mut pairs = 0;
    for w in got.windows(2) {
        if w[1].seq != w[0].seq + 1 {
            continue; // a sample overwritten in the buffer: not consecutive
        }
        pairs += 1;
        let d = w[1].tick_ns as i64 - w[0].tick_ns as i64;
        let k = w[1].tick - w[0].tick;
        assert!(k >= 2 && k % 2 == 0, "ticks {} -> {}", w[0].tick, w[1].tick);
        let off = d - (k * 10_000_000) as i64;
        assert!(
            off.abs() < early_ns + 100_000,
            "tick_ns spacing {d} ns over {k} ticks"
        );
        near += (off.abs() < 100_000) as usize;
    }
    // how close to the grid the starts are depends on when this test's own frames arrive
    // (a shared host delays them): a figure, not an assertion
    println!("{near} of {pairs} consecutive setpoints within 0.1 ms of 20 ms apart");
    assert!(pairs > 100, "{pairs} consecutive setpoint pairs");
    // locked to the frames: each tick used a frame published just before it (free-running,
    // the frame's age is spread over the period)
    let mut ages: Vec<i64> = got
        .iter()
        .rev()
        .take(50)
        .filter(|s| s.frame_seq > 0)
        .map(|s| s.tick_ns as i64 - (s.frame_capture_ns as i64 + 2_000_000))
        .collect();
    ages.sort_unstable();
    let age_p50 = ages[ages.len() / 2];
    println!("frame age at the tick, last 50 setpoints: p50 {age_p50} ns");
    // the lock's state over the run (2: locked); a loaded host may drop it for a moment
    let lock = last_stats.and_then(|s| s.counter("frame-lock"));
    println!("frame lock: {locked_samples} of {stats_samples} stats samples locked, last {lock:?}");
    assert!(
        locked_samples > 0,
        "the frame lock never locked ({stats_samples} stats samples)"
    );
    // locked at the end: the ticks start on their frames; free-running: within one period
    let bound = if lock == Some(2) {
        1_000_000
    } else {
        10_000_000
    };
    assert!(
        age_p50 >= 0 && age_p50 < bound,
        "p50 {age_p50} ns, lock {lock:?}"
    );

    // contents: eqs. 19, 22-26; the reference from the measured z_r(t_0) = 0.3 m to 0
    let mut z_prev = f64::INFINITY;
    let mut reference_landed = false;
    let mut z_terminal = f64::INFINITY;
    let mut latency: Vec<u64> = Vec::new();
    for sp in &got {
        latency.push(sp.publish_ns.saturating_sub(sp.tick_ns));
        if sp.phase == Phase::Idle as u8 {
            assert_eq!(sp.vehicles[0].valid + sp.vehicles[1].valid, 0);
            continue;
        }
        assert!(
            sp.phase == Phase::Landing as u8 || sp.phase == Phase::Touchdown as u8,
            "phase {}",
            sp.phase
        );
        let f = &sent[sp.frame_seq as usize];
        let (tv, fv) = (&sp.vehicles[BODY_TARGET], &sp.vehicles[BODY_FOLLOWER]);
        assert_eq!(tv.position, hover);
        assert_eq!(fv.position[0], f.bodies[BODY_TARGET].position[0]);
        assert_eq!(fv.position[1], f.bodies[BODY_TARGET].position[1]);
        assert_eq!(fv.position[2], hover[2] - sp.reference.z_r);
        assert_eq!(fv.velocity[2], -sp.reference.dz_r);
        assert_eq!(
            (tv.type_mask, fv.type_mask, tv.valid, fv.valid),
            (2048, 2048, 1, 1)
        );
        assert!(sp.reference.z_r >= 0.0 && sp.reference.z_r <= 0.3 + 0.01);
        if reference_landed {
            // the terminal phase: the set-point restarts at the (static) follower and goes on
            // down at the closing speed
            assert!(sp.reference.dz_r <= 0.0 && sp.reference.z_r <= z_terminal + 1e-12);
            z_terminal = sp.reference.z_r;
        } else if sp.reference.z_r > z_prev {
            // the reference reached the deck (between two setpoints): the terminal set-point
            // starts at the follower, measured 0.3 m above the platform
            assert!(
                (sp.reference.z_r - 0.3).abs() < 0.01,
                "{}",
                sp.reference.z_r
            );
            assert!(z_prev < 0.01, "the reference was {z_prev} m above the deck");
            reference_landed = true;
            z_terminal = sp.reference.z_r;
        }
        z_prev = sp.reference.z_r;
    }
    let last = got.last().expect("setpoints");
    // the reference reached 0 within 4 s; the touchdown itself needs contact in the frames,
    // which this test's static follower never makes
    assert_eq!(last.phase, Phase::Landing as u8);
    assert!(reference_landed, "the reference reached 0");
    println!(
        "tick deadline to publish: p50 {} us, p99 {} us, max {} us",
        quantile(&mut latency, 0.5) / 1000,
        quantile(&mut latency, 0.99) / 1000,
        quantile(&mut latency, 1.0) / 1000
    );

    // stats at 1 Hz, and no spinning
    let s = last_stats.expect("stats");
    assert_eq!(s.process.as_str(), "guidance");
    assert_eq!(s.pid, pid);
    assert!(s.counter("ticks").unwrap_or(0) > 100);
    assert!(s.counter("setpoints").unwrap_or(0) > 50);
    let wake = s.find_loop("wake").expect("wake figures");
    let compute = s.find_loop("compute").expect("compute figures");
    assert_eq!(wake.period_ns, 10_000_000);
    let cpu = s.cpu_ns as f64 / (s.publish_ns - s.started_ns) as f64;
    println!(
        "guidance stats: wake p50 {} us p99 {} us max {} us, {} missed of {}; compute p50 {} us \
         p99 {} us; cpu {:.2} %",
        wake.p50_ns / 1000,
        wake.p99_ns / 1000,
        wake.max_ns / 1000,
        wake.missed,
        wake.count,
        compute.p50_ns / 1000,
        compute.p99_ns / 1000,
        cpu * 100.0
    );
    assert!(cpu < 0.10, "guidance uses {:.1} % of a core", cpu * 100.0);

    // SIGTERM: a clean stop
    let mut child = guard.0.take().expect("child");
    // SAFETY: kill(2) with a pid we own and a valid signal number.
    unsafe { libc::kill(pid as libc::pid_t, libc::SIGTERM) };
    let t = Instant::now();
    let status = loop {
        if let Some(st) = child.try_wait().expect("wait") {
            break Some(st);
        }
        if t.elapsed() > Duration::from_secs(5) {
            let _ = child.kill();
            let _ = child.wait();
            break None;
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    let text = std::fs::read_to_string(&log).unwrap_or_default();
    let _ = std::fs::remove_file(&log);
    let status = status.expect("stops within 5 s of SIGTERM");
    assert!(status.success(), "exit {status:?}; log:\n{text}");
    assert!(text.contains("touchdown"), "log:\n{text}");
}

#[test]
fn a_bad_config_exits_with_the_file_and_key() {
    let ns = unique("tgbad");
    let path = write_config(&ns, "[guidance.bang_zero_bang]\nvmax = -0.3\n");
    let _guard = Guard(None, path.clone());
    let out = Command::new(BIN)
        .arg("--config")
        .arg(&path)
        .env("PERCH_NS", &ns)
        .output()
        .expect("run perch-guidance");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains(&path.display().to_string()) && err.contains("bang_zero_bang.vmax"),
        "{err}"
    );
    let out = Command::new(BIN)
        .arg("--config")
        .arg("/nonexistent/perch.toml")
        .output()
        .expect("run perch-guidance");
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/perch.toml"));
    let out = Command::new(BIN)
        .arg("--help")
        .output()
        .expect("run perch-guidance");
    assert!(String::from_utf8_lossy(&out.stdout).contains("Example"));
}

/// Without autostart the process waits for the operator's Land; a Hold verdict brings the
/// reference to rest and holds it; Safe resumes it from there.
#[test]
fn the_process_obeys_land_requests_and_verdicts() {
    use perch_ipc::{Law as WireLaw, OperatorOp, OperatorRequest, SafetyState, Verdict};
    let ns = unique("tgv");
    let path = write_config(
        &ns,
        "[guidance]\nlaw = \"bang-bang\"\nautostart = false\nreference_target = \"setpoint\"\n\
         target_hover_ned = [0.0, 0.0, -1.5]\n",
    );
    let log = std::env::temp_dir().join(format!("perch-guidance-{ns}.log"));
    let child = Command::new(BIN)
        .arg("--config")
        .arg(&path)
        .env("PERCH_NS", &ns)
        .stdin(Stdio::null())
        .stderr(std::fs::File::create(&log).expect("log file"))
        .spawn()
        .expect("start perch-guidance");
    let _guard = Guard(Some(child), path);
    let node = PerchNode::new("guidance-test", &ns).expect("node");
    let mut frames = node
        .outlet::<MocapFrame>(Topic::Frame)
        .expect("frame outlet");
    let mut verdicts = node
        .outlet::<Verdict>(Topic::Verdict)
        .expect("verdict outlet");
    let mut operator = node
        .outlet::<OperatorRequest>(Topic::Operator)
        .expect("operator outlet");
    let setpoints = node
        .inlet_buffered::<Setpoint>(Topic::Setpoint, 256)
        .expect("setpoint inlet");
    let mut verdict = |state: SafetyState| {
        verdicts
            .publish(|seq, now| Verdict {
                seq,
                publish_ns: now,
                state: state as u8,
                ..Default::default()
            })
            .expect("publish a verdict");
    };

    #[derive(Debug, PartialEq)]
    enum Step {
        Idle,
        Landing,
        Holding,
        Held,
        Resumed,
    }
    let mut step = Step::Idle;
    let mut idle_seen = 0;
    let mut vehicles = node
        .outlet::<perch_ipc::VehicleStatus>(Topic::Vehicles)
        .expect("vehicles outlet");
    let mut flying = perch_ipc::VehicleStatus::default();
    for v in flying.vehicles.iter_mut() {
        v.armed = 1;
        v.flight = perch_ipc::FlightState::Flying as u8;
    }
    let mut land_sent = false;
    let mut held_z = f64::NAN;
    let mut timer = PeriodicTimer::new(Duration::from_millis(10));
    let start = Instant::now();
    let mut mark = Instant::now();
    // the follower hovers 1.5 m above the target
    let mut bodies = [body([0.0, 0.0, -1.5]), body([0.0, 0.0, -3.0])];
    while step != Step::Resumed {
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "stuck in {step:?}; log:\n{}",
            std::fs::read_to_string(&log).unwrap_or_default()
        );
        timer.wait();
        vehicles
            .publish(|seq, now| {
                let mut v = flying;
                v.seq = seq;
                v.publish_ns = now;
                v
            })
            .expect("publish the vehicles");
        frames
            .publish(|seq, now| MocapFrame {
                seq,
                capture_ns: now,
                publish_ns: now,
                bodies,
                ..Default::default()
            })
            .expect("publish a frame");
        while let Some(sp) = setpoints.next() {
            let phase = Phase::try_from(sp.phase).expect("a phase");
            let r = sp.reference;
            if step == Step::Idle && phase == Phase::Landing {
                assert!(land_sent, "a landing before the Land request");
                assert!(idle_seen >= 10, "a landing before the request");
                assert!((r.z_r - 1.5).abs() < 0.01, "from the measured z_r: {r:?}");
                step = Step::Landing;
                mark = Instant::now();
            }
            match step {
                Step::Idle => {
                    // Start (both vehicles fly) -> positioning -> ready, then Land
                    assert!(
                        matches!(phase, Phase::Idle | Phase::Positioning | Phase::Ready),
                        "no landing before the request: {phase}"
                    );
                    idle_seen += 1;
                    let op = if idle_seen == 10 {
                        Some(OperatorOp::Start)
                    } else if phase == Phase::Ready && !land_sent {
                        land_sent = true;
                        Some(OperatorOp::Land)
                    } else {
                        None
                    };
                    if let Some(op) = op {
                        operator
                            .publish(|seq, now| OperatorRequest {
                                id: seq,
                                publish_ns: now,
                                op: op as u8,
                                law: WireLaw::BangZeroBang as u8,
                                ..Default::default()
                            })
                            .expect("publish a request");
                    }
                    if idle_seen > 400 {
                        panic!("the Start and Land requests were not acted on");
                    }
                }
                Step::Landing if phase == Phase::Ready => {}
                Step::Landing => {
                    assert_eq!(phase, Phase::Landing);
                    assert_eq!(sp.law, WireLaw::BangZeroBang as u8, "the request's law");
                    if mark.elapsed() > Duration::from_millis(1500) {
                        verdict(SafetyState::Hold);
                        step = Step::Holding;
                    }
                }
                Step::Holding => {
                    if phase == Phase::Hold && r.dz_r == 0.0 {
                        held_z = r.z_r;
                        // the follower is held there (by safety, in the pipeline): the landing
                        // resumes from the measured gap
                        bodies[1] = body([0.0, 0.0, -1.5 - held_z]);
                        step = Step::Held;
                        mark = Instant::now();
                    } else if phase == Phase::Hold {
                        assert!(r.u > 0.0 && r.dz_r < 0.0, "braking: {r:?}");
                    }
                }
                Step::Held => {
                    if phase == Phase::Hold {
                        assert_eq!((r.z_r, r.dz_r), (held_z, 0.0), "held");
                        if mark.elapsed() > Duration::from_millis(500) {
                            verdict(SafetyState::Safe);
                        }
                    } else {
                        assert_eq!(phase, Phase::Landing);
                        // resumed from the measured state (where it was held), no jump
                        assert!(
                            r.z_r <= held_z && r.z_r > held_z - 0.001,
                            "{r:?} vs {held_z}"
                        );
                        step = Step::Resumed;
                    }
                }
                Step::Resumed => {}
            }
        }
    }
    println!("held at z_r^o = {held_z:.4} m, resumed");
    let _ = std::fs::remove_file(&log);
}
