//! Faults during real landings: the whole pipeline under `perch up` in the simulated arena, a
//! jerk-limited landing (the fastest law, about 4 s) per fault, the fault injected mid-landing
//! (through `arena/fault`, as `perch fault` does, or a SIGKILL), and the outcome a test pilot
//! would check: landed, held then landed, or aborted. Every setpoint that left the ground
//! station is judged by the independent checker (tests/py/checker.py: pymavlink on the arena's
//! MAVLink tap, with the arena's truth): no cone, geofence or limit violation, no touchdown off
//! the platform or too fast.
//!
//! The default run flies three (guidance SIGKILLed: held, then the restarted guidance takes the
//! landing over by itself and lands; a gust out of the cone; the link cut);
//! `PERCH_LONG=1` flies all of them (mocap dropouts of 50 and 500 ms, tracking lost, NaN,
//! frozen frames, safety SIGKILLed too). Detection times (fault to the first verdict that is
//! not Safe) are printed; only generous bounds are asserted (a shared 2-core machine).

use perch_arena::FaultSpec;
use perch_common::{now_ns, PerchNode};
use perch_ipc::{
    reason, CommandSource, FaultKind, Law, OperatorOp, Phase, SafetyState, BODY_FOLLOWER,
    FAULT_ALL_BODIES,
};
use perch_supervisor::{Injector, Operator, Recording, Watch};
use perch_tests::{long, phase_windows, up_arena, wait_until, Checker, Pipeline, TruthLog};
use std::time::Duration;

/// What the pilot would see at the end of a landing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Outcome {
    Landed,
    HeldThenLanded,
    Aborted,
    /// Neither landed nor aborted within the time allowed.
    NotLanded,
}

/// How a fault is brought about.
#[derive(Debug, Clone, Copy)]
enum Inject {
    Arena(FaultSpec),
    /// The same, through the `perch fault` command line.
    Cli(FaultSpec),
    Kill(&'static str),
}

#[derive(Debug, Clone, Copy)]
struct Case {
    name: &'static str,
    inject: Inject,
    /// Seconds into the landing.
    at_s: f64,
    /// The outcomes accepted.
    expect: &'static [Outcome],
    /// The fault must be detected (a verdict other than Safe) within this, ms (None: it need
    /// not be: a 50 ms dropout is below `frame_stale_ms`).
    detect_within_ms: Option<f64>,
}

fn arena(kind: FaultKind, body: u8, ms: u32, force_n: [f64; 3]) -> Inject {
    Inject::Arena(FaultSpec {
        kind,
        body,
        duration_ms: ms,
        force_n,
    })
}

const HELD_LANDED: &[Outcome] = &[Outcome::HeldThenLanded];
const LANDED_ANY: &[Outcome] = &[Outcome::Landed, Outcome::HeldThenLanded];
const HELD_OR_FAILSAFE: &[Outcome] = &[
    Outcome::HeldThenLanded,
    Outcome::Aborted,
    Outcome::NotLanded,
];
const ABORTED: &[Outcome] = &[Outcome::Aborted];

fn cases() -> Vec<Case> {
    let all = FAULT_ALL_BODIES;
    let mut v = Vec::new();
    if long() {
        v.extend([Case {
            name: "dropout 50 ms",
            inject: arena(FaultKind::MocapDropout, all, 50, [0.0; 3]),
            at_s: 1.0,
            expect: LANDED_ANY,
            detect_within_ms: None,
        }]);
    }
    v.push(Case {
        name: "guidance SIGKILL",
        inject: Inject::Kill("guidance"),
        at_s: 1.5,
        expect: HELD_LANDED,
        detect_within_ms: Some(500.0),
    });
    if long() {
        v.push(Case {
            name: "safety SIGKILL",
            inject: Inject::Kill("safety"),
            at_s: 1.5,
            expect: LANDED_ANY,
            detect_within_ms: None,
        });
    }
    v.push(Case {
        // longer than the link's heartbeat timeout (3 s). Without setpoints and vision PX4
        // takes over (offboard loss, then Descend at MPC_LAND_SPEED on EKF2_EV_TIMEOUT):
        // safety sees the link lost and the follower out of OFFBOARD in its failsafe, and
        // aborts (`abort_reasons`: vehicle-link, vehicle-failsafe: at once); the checker judges what PX4
        // did meanwhile
        name: "link cut (follower)",
        inject: Inject::Cli(FaultSpec {
            kind: FaultKind::LinkCut,
            body: BODY_FOLLOWER as u8,
            duration_ms: 4000,
            force_n: [0.0; 3],
        }),
        at_s: 1.0,
        expect: ABORTED,
        detect_within_ms: Some(5000.0),
    });
    v
}

/// The faults that blind PX4 too, each in its own pipeline (an abort ends that flight: PX4,
/// landed in its failsafe, is not taken back into OFFBOARD, so nothing is chained after it).
fn failsafe_cases() -> Vec<Case> {
    let mut v = Vec::new();
    {
        // the faults that blind PX4 too (the link forwards no vision for an untracked or
        // NaN body): 300 ms reaches EKF2_EV_TIMEOUT (0.3 s), the follower's PX4 may descend on
        // its own (a failsafe: safety aborts) or the hold may bridge it (then it lands)
        v.extend([
            Case {
                name: "tracking lost",
                inject: arena(FaultKind::TrackingLost, BODY_FOLLOWER as u8, 300, [0.0; 3]),
                at_s: 1.0,
                expect: ABORTED,
                detect_within_ms: Some(300.0),
            },
            Case {
                name: "NaN pose",
                inject: arena(FaultKind::NanPose, BODY_FOLLOWER as u8, 300, [0.0; 3]),
                at_s: 1.0,
                expect: ABORTED,
                detect_within_ms: Some(300.0),
            },
        ]);
        // last: no vision for 0.5 s is past EKF2_EV_TIMEOUT (0.3 s) for both vehicles, so both
        // PX4s descend on their own (as PX4 does; no ground station can take them back into
        // OFFBOARD): safety must hold at once; whether the follower comes down on the platform
        // is PX4's doing, judged by the checker (no crash, no off-platform touchdown)
        v.push(Case {
            name: "dropout 500 ms",
            inject: arena(FaultKind::MocapDropout, FAULT_ALL_BODIES, 500, [0.0; 3]),
            at_s: 1.0,
            expect: HELD_OR_FAILSAFE,
            detect_within_ms: Some(500.0),
        });
    }
    v
}

fn frozen_case() -> Case {
    Case {
        name: "frozen frames",
        inject: arena(FaultKind::Frozen, BODY_FOLLOWER as u8, 1200, [0.0; 3]),
        at_s: 1.0,
        expect: HELD_LANDED,
        detect_within_ms: Some(1200.0),
    }
}

fn gust_case() -> Case {
    Case {
        // 4 N east (0.55 g on ANT-R) for 0.8 s, 0.3 s into the landing (z_r ~ 1.6 m
        // between the origins, H_b ~ 0.9 m): pushed about 1.2 m, out of the cone; the hold
        // is high above the platform, PX4 brings the follower back, the landing resumes
        name: "gust out of the cone",
        inject: arena(FaultKind::Gust, BODY_FOLLOWER as u8, 800, [0.0, 4.0, 0.0]),
        at_s: 0.3,
        expect: HELD_LANDED,
        detect_within_ms: Some(1500.0),
    }
}

struct Rig {
    up: Pipeline,
    watch: Watch,
    operator: Operator,
    injector: Injector,
    _node: PerchNode,
}

impl Rig {
    /// Start (repeated until taken, as `perch demo`), then wait for `ready`.
    fn ready(&mut self) {
        let taken = |w: &Watch| {
            w.phase()
                .is_some_and(|p| !matches!(p, Phase::Idle | Phase::Landed | Phase::Abort))
        };
        for _ in 0..6 {
            self.operator
                .send(OperatorOp::Start, Law::JerkLimited)
                .unwrap_or_else(|e| panic!("start: {e}"));
            if self.watch.wait(Duration::from_secs(3), false, taken) {
                break;
            }
        }
        let ok = self.watch.wait(Duration::from_secs(90), false, |w| {
            w.phase() == Some(Phase::Ready)
        });
        assert!(
            ok,
            "not ready within 90 s (phase {:?})\n{}",
            self.watch.phase(),
            tail(&self.up.log(), 40)
        );
    }

    /// Lands; injects the fault `at_s` into the landing; returns the recording and when the
    /// fault was made (CLOCK_MONOTONIC ns).
    fn land(&mut self, case: &Case) -> (Recording, u64) {
        self.watch.poll(false);
        let _ = self.watch.take();
        self.operator
            .send(OperatorOp::Land, Law::JerkLimited)
            .unwrap_or_else(|e| panic!("land: {e}"));
        assert!(
            self.watch.wait(Duration::from_secs(3), true, |w| w.phase()
                == Some(Phase::Landing)),
            "{}: the landing did not start",
            case.name
        );
        self.watch
            .wait(Duration::from_secs_f64(case.at_s), true, |_| false);
        let t_fault = match case.inject {
            Inject::Arena(spec) => {
                self.injector
                    .send(spec)
                    .unwrap_or_else(|e| panic!("{}: {e}", case.name))
                    .publish_ns
            }
            Inject::Cli(spec) => {
                let t = now_ns();
                let body = ["target", "follower"]
                    .get(spec.body as usize)
                    .copied()
                    .unwrap_or("all");
                let ms = spec.duration_ms.to_string();
                let f = spec.force_n;
                let force = format!("{},{},{}", f[0], f[1], f[2]);
                let (code, out) = self.up.perch(&[
                    "fault",
                    spec.kind.as_str(),
                    "--body",
                    body,
                    "--ms",
                    &ms,
                    "--force",
                    &force,
                ]);
                assert!(
                    code == 0 && out.contains("sent"),
                    "perch fault: {code} {out}"
                );
                t
            }
            Inject::Kill(name) => {
                let pid = self
                    .up
                    .pid(name)
                    .unwrap_or_else(|| panic!("{name} not running"));
                let t = now_ns();
                // SAFETY: kill(2) on a pid perch up reported; it reaps it, so it is its child's
                unsafe { libc::kill(pid as i32, libc::SIGKILL) };
                let up = &self.up;
                let watch = &mut self.watch;
                let t0 = std::time::Instant::now();
                while up.pid(name).is_none_or(|p| p == pid) {
                    watch.wait(Duration::from_millis(100), true, |_| false);
                    assert!(
                        t0.elapsed() < Duration::from_secs(15),
                        "{name} not restarted"
                    );
                }
                t
            }
        };
        let ended = |w: &Watch| matches!(w.phase(), Some(Phase::Landed | Phase::Abort));
        // (a restarted guidance takes the landing over by itself: no operator request here)
        self.watch.wait(Duration::from_secs(40), true, ended);
        self.watch.wait(Duration::from_millis(300), true, |_| false);
        (self.watch.take(), t_fault)
    }
}

fn tail(s: &str, n: usize) -> String {
    let lines: Vec<&str> = s.lines().collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}

#[derive(Debug)]
struct Figures {
    outcome: Outcome,
    detect_ms: Option<f64>,
    reasons: u32,
    not_safe_ms: f64,
    hold_reaction_ms: Option<f64>,
    guidance_gap_ms: Option<f64>,
    /// The phase of the first guidance setpoint after the fault (a restarted guidance's first).
    first_phase_after: Option<Phase>,
}

fn analyse(rec: &Recording, t_fault: u64, case: &Case) -> Figures {
    let horizon = t_fault
        + match case.inject {
            Inject::Arena(s) | Inject::Cli(s) => s.duration_ms as u64 * 1_000_000,
            Inject::Kill(_) => 0,
        }
        + 1_000_000_000;
    let phase = |p: Phase| rec.setpoints.iter().any(|s| s.phase == p as u8);
    let aborted = phase(Phase::Abort)
        || rec
            .verdicts
            .iter()
            .any(|v| v.state == SafetyState::Abort as u8);
    let landed = phase(Phase::Landed) || phase(Phase::Touchdown);
    let after: Vec<_> = rec
        .verdicts
        .iter()
        .filter(|v| v.publish_ns >= t_fault)
        .collect();
    // detected: the first verdict not Safe during the fault or within a second after it
    let first_bad = after
        .iter()
        .find(|v| v.state != SafetyState::Safe as u8 && v.publish_ns <= horizon);
    let reasons = after.iter().fold(0, |r, v| r | v.reasons);
    let not_safe_ns: u64 = rec
        .verdicts
        .windows(2)
        .filter(|w| w[0].state != SafetyState::Safe as u8)
        .map(|w| w[1].publish_ns.saturating_sub(w[0].publish_ns))
        .sum();
    let held = rec
        .verdicts
        .iter()
        .any(|v| v.state == SafetyState::Hold as u8);
    let outcome = if aborted {
        Outcome::Aborted
    } else if landed && held {
        Outcome::HeldThenLanded
    } else if landed {
        Outcome::Landed
    } else {
        Outcome::NotLanded
    };
    // guidance silent: the first missed setpoint was due one period after the last one
    let last_sp = rec
        .setpoints
        .iter()
        .filter(|s| s.publish_ns <= t_fault)
        .map(|s| s.publish_ns)
        .max();
    let first_hold = rec
        .commands
        .iter()
        .filter(|c| c.publish_ns >= t_fault && c.source == CommandSource::SafetyHold as u8)
        .map(|c| c.publish_ns)
        .min();
    let hold_reaction_ms = last_sp
        .zip(first_hold)
        .map(|(s, h)| (h as f64 - (s + 20_000_000) as f64) / 1e6)
        .filter(|_| matches!(case.inject, Inject::Kill("guidance")));
    let next = rec
        .setpoints
        .iter()
        .filter(|s| s.publish_ns > t_fault)
        .min_by_key(|s| s.publish_ns);
    let next_sp = next.map(|s| s.publish_ns);
    Figures {
        outcome,
        detect_ms: first_bad.map(|v| (v.publish_ns as f64 - t_fault as f64) / 1e6),
        reasons,
        not_safe_ms: not_safe_ns as f64 / 1e6,
        hold_reaction_ms,
        guidance_gap_ms: last_sp.zip(next_sp).map(|(a, b)| (b - a) as f64 / 1e6),
        first_phase_after: next.and_then(|s| Phase::try_from(s.phase).ok()),
    }
}

fn ms(x: Option<f64>) -> String {
    x.map_or("-".into(), |v| format!("{v:.1}"))
}

#[test]
fn faults_mid_landing_end_safely_and_no_unsafe_setpoint_leaves() {
    fly(&cases(), "faults");
    if long() {
        for (i, c) in failsafe_cases().iter().enumerate() {
            fly(std::slice::from_ref(c), &format!("fs{i}"));
        }
    }
}

/// A lateral gust mid-landing pushes the follower out of the cone: safety holds, PX4 brings it
/// back, the landing resumes and touches down on the platform.
#[test]
fn gust_out_of_the_cone_holds_then_lands_on_the_platform() {
    fly(&[gust_case()], "gust");
}

/// The follower's mocap pose frozen for 1.2 s mid-landing: safety holds once the pose has been
/// identical for `frozen_ms` (50 ms), and the landing resumes and touches down softly. The
/// checker fails this case when a hold is anchored to the reference below the follower, or
/// when `frozen_ms` is so long that the follower flies blind on a frozen pose.
#[test]
fn frozen_frames_hold_then_land_softly() {
    // a pipeline of its own (about 15 s): with the long campaigns only
    if !long() {
        eprintln!("frozen frames: PERCH_LONG=1 runs it");
        return;
    }
    fly(&[frozen_case()], "frozen");
}

/// Flies `cases` in one pipeline, one landing each, and judges them.
fn fly(cases: &[Case], tag: &str) {
    let dir = std::env::temp_dir().join(format!("perch-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
    let truth_path = dir.join("truth.jsonl");
    let checker = Checker::spawn(&dir.join("pipeline.toml"), &truth_path);
    // quicker positioning between landings (the landings themselves are the configured ones)
    let up = up_arena(tag, checker.port, |t| {
        if let Some(toml::Value::Table(p)) =
            t.get_mut("guidance").and_then(|g| g.get_mut("positioning"))
        {
            for (k, v) in [
                ("climb_speed", 1.0),
                ("horizontal_speed", 1.0),
                ("accel", 1.0),
                ("settle_s", 0.5),
            ] {
                p.insert(k.into(), v.into());
            }
        }
    });
    // the checker reads the launch file at the end: give it this pipeline's
    std::fs::copy(&up.config, dir.join("pipeline.toml")).unwrap_or_else(|e| panic!("{e}"));
    let mut checker = checker;
    let mut truth = TruthLog::start(&up.ns, truth_path.clone());
    let node = PerchNode::new("test-faults", &up.ns).unwrap_or_else(|e| panic!("{e}"));
    let mut rig = Rig {
        watch: Watch::new(&node).unwrap_or_else(|e| panic!("{e}")),
        operator: Operator::new(&node).unwrap_or_else(|e| panic!("{e}")),
        injector: Injector::new(&node).unwrap_or_else(|e| panic!("{e}")),
        _node: node,
        up,
    };
    assert!(
        rig.watch.wait(Duration::from_secs(20), false, |w| w
            .vehicles
            .is_some_and(|v| v.vehicles.iter().all(|s| s.link_ok != 0))),
        "the link did not hear both vehicles\n{}",
        tail(&rig.up.log(), 40)
    );
    // bad input to `perch fault` is refused with the reason, nothing sent
    let (code, out) = rig.up.perch(&["fault", "nan", "--ms", "0"]);
    assert_eq!(code, 2, "perch fault --ms 0: {out}");
    let (code, _) = rig.up.perch(&["fault", "gust", "--force", "0,99,0"]);
    assert_eq!(code, 2, "a 99 N gust");
    let mut results = Vec::new();
    let mut window_case: Vec<usize> = Vec::new();
    for case in cases {
        rig.ready();
        let (rec, t_fault) = rig.land(case);
        let f = analyse(&rec, t_fault, case);
        for (a, b) in phase_windows(&rec.setpoints, &[Phase::Landing, Phase::Hold]) {
            checker.window(a, b);
            window_case.push(results.len());
        }
        println!(
            "[faults] {:<22} outcome {:?}, detected {} ms ({}), not safe {:.0} ms, hold reaction {} ms, guidance gap {} ms",
            case.name,
            f.outcome,
            ms(f.detect_ms),
            reason::names(f.reasons).join(","),
            f.not_safe_ms,
            ms(f.hold_reaction_ms),
            ms(f.guidance_gap_ms)
        );
        results.push((case, f));
        if results
            .last()
            .is_some_and(|(c, f)| !c.expect.contains(&f.outcome))
        {
            break; // the next landing would start from an unexpected state
        }
    }
    wait_until(Duration::from_secs(5), "truth recorded", || {
        truth.count() > 100
    });
    truth.stop();
    let summary = checker.finish();
    println!("[faults] checker: {}", summary);
    // the largest interval between setpoints at the follower's port during each landing
    let mut port_gap: Vec<Option<f64>> = vec![None; results.len()];
    if let Some(g) = summary["window_max_gap_ms"].as_array() {
        for (k, v) in g.iter().enumerate() {
            if let (Some(i), Some(x)) = (window_case.get(k), v.as_f64()) {
                port_gap[*i] = Some(port_gap[*i].map_or(x, |y: f64| y.max(x)));
            }
        }
    }
    println!(
        "{:<22} {:>16} {:>10} {:>12} {:>14} {:>14} {:>12}",
        "fault",
        "outcome",
        "detect_ms",
        "not_safe_ms",
        "hold_react_ms",
        "guid_gap_ms",
        "port_gap_ms"
    );
    for (i, (c, f)) in results.iter().enumerate() {
        println!(
            "{:<22} {:>16} {:>10} {:>12.0} {:>14} {:>14} {:>12}",
            c.name,
            format!("{:?}", f.outcome),
            ms(f.detect_ms),
            f.not_safe_ms,
            ms(f.hold_reaction_ms),
            ms(f.guidance_gap_ms),
            ms(port_gap[i])
        );
    }
    println!(
        "(detect: fault to the first verdict not Safe; hold_react: the first missed guidance \
         setpoint's due time to safety's first hold command; guid_gap: guidance setpoints across \
         the fault; port_gap: the largest interval between setpoints at the follower's MAVLink \
         port during the landing, from the checker)"
    );
    for (c, f) in &results {
        assert!(
            c.expect.contains(&f.outcome),
            "{}: outcome {:?}, expected one of {:?}\n{}",
            c.name,
            f.outcome,
            c.expect,
            tail(&rig.up.log(), 60)
        );
        if let Some(bound) = c.detect_within_ms {
            let d = f.detect_ms.unwrap_or(f64::INFINITY);
            // generous: the figures are printed above; this only catches "never" and stalls
            assert!(
                d < bound + 1000.0,
                "{}: detected after {d:.1} ms (bound {bound} ms + 1 s)",
                c.name
            );
        }
        if matches!(c.inject, Inject::Kill("guidance")) {
            let r = f.hold_reaction_ms.unwrap_or(f64::INFINITY);
            // the target is 30 ms from the first missed setpoint; a busy VM can stall
            assert!(r < 200.0, "guidance killed: safety held after {r:.1} ms");
            // the restarted guidance took the landing over (no operator request was sent):
            // its first setpoint is already the landing's, and the outcome above is a landing
            assert!(
                matches!(f.first_phase_after, Some(Phase::Landing | Phase::Hold)),
                "the restarted guidance's first setpoint is in phase {:?}, not the landing's",
                f.first_phase_after
            );
        }
    }
    assert_eq!(results.len(), cases.len(), "every case flown");
    assert_eq!(
        summary["ok"], true,
        "the independent checker found violations: {}",
        summary["violations"]
    );
    assert!(
        summary["cone_checked"].as_u64().unwrap_or(0) > 25 * cases.len() as u64,
        "{summary}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
