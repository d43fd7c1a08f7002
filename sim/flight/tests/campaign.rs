//! The randomized campaign: whole landings in the arena as a library
//! ([`perch_flight::Flight`], gated by the [`perch_safety::Supervisor`] exactly as the process
//! gates: only the commands it approves or makes reach the vehicles), each with one random fault
//! (seeded), checked against the arena's truth by code independent of safety's own checks.
//!
//! Default run: 20 landings (a few seconds). `PERCH_LONG=1`: 120 landings. Prints the table
//! (landed / held-then-landed / aborted / other) per fault kind and the detection times (fault
//! start to the first verdict that is not Safe, p50/p99/max) per kind; asserts that every
//! landing ends as its fault kind is expected to end, zero unsafe commands and zero crashes.
#![allow(clippy::unwrap_used)]

use perch_flight::{safety_config, Flight, MocapFault, Sent};
use perch_ipc::{reason, CommandSource, Law, Phase, SafetyState, BODY_FOLLOWER, BODY_TARGET};
use perch_safety::SafetyConfig;
use std::collections::BTreeMap;
use std::fmt::Write as _;

use perch_common::SplitMix64 as Rng;

#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Kind {
    None,
    Gust,
    Dropout,
    TrackingLost,
    NaN,
    Frozen,
    LinkCut,
    GuidancePause,
    GuidanceRestart,
    GuidanceStop,
}

const KINDS: [Kind; 10] = [
    Kind::None,
    Kind::Gust,
    Kind::Dropout,
    Kind::TrackingLost,
    Kind::NaN,
    Kind::Frozen,
    Kind::LinkCut,
    Kind::GuidancePause,
    Kind::GuidanceRestart,
    Kind::GuidanceStop,
];

#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Outcome {
    Landed,
    HeldThenLanded,
    Aborted,
    Other,
}

/// One landing's fault: what, when (at a true gap above the platform), for how long.
#[derive(Debug, Clone, Copy)]
struct Plan {
    kind: Kind,
    law: Law,
    /// The fault starts when the true gap z_r - contact first drops below this, m.
    at_gap_m: f64,
    /// How long it lasts, s (f64::INFINITY: for good).
    secs: f64,
    body: usize,
    /// Gust: lateral force, N (East).
    force_n: f64,
}

fn plan(kind: Kind, rng: &mut Rng) -> Plan {
    let law = rng.pick(&[Law::BangBang, Law::BangZeroBang, Law::JerkLimited]);
    let body = rng.pick(&[BODY_TARGET, BODY_FOLLOWER]);
    let mut p = Plan {
        kind,
        law,
        at_gap_m: rng.uniform(0.35, 1.1),
        secs: 0.0,
        body,
        force_n: 0.0,
    };
    match kind {
        Kind::None => {}
        // 60-100 % of ANT-R's weight sideways for 0.6-1.0 s: out of the cone (H_b <= 0.65 m)
        Kind::Gust => {
            p.at_gap_m = rng.uniform(0.3, 0.8);
            p.secs = rng.uniform(0.6, 1.0);
            p.force_n = rng.uniform(0.6, 1.0);
        }
        Kind::Dropout => p.secs = rng.uniform(0.05, 0.5),
        Kind::TrackingLost | Kind::NaN => p.secs = rng.uniform(0.05, 0.25),
        Kind::Frozen => p.secs = rng.uniform(0.6, 2.0),
        Kind::LinkCut => p.secs = rng.uniform(1.5, 3.0),
        Kind::GuidancePause => p.secs = rng.uniform(0.1, 2.0),
        // the process dies and `perch up` restarts it (0.1-2 s): a new guidance takes over
        Kind::GuidanceRestart => p.secs = rng.uniform(0.1, 2.0),
        Kind::GuidanceStop => p.secs = f64::INFINITY,
    }
    p
}

/// The reason bit that says safety saw the fault (detection time: fault start to the first
/// verdict carrying it).
fn detected_by(kind: Kind) -> u32 {
    match kind {
        Kind::None => 0,
        Kind::Gust => reason::CONE,
        Kind::Dropout => reason::MOCAP_STALE,
        Kind::TrackingLost => reason::MOCAP_INVALID,
        Kind::NaN => reason::MOCAP_NONFINITE,
        Kind::Frozen => reason::MOCAP_FROZEN,
        Kind::LinkCut => reason::VEHICLE_FAILSAFE | reason::VEHICLE_LINK,
        Kind::GuidancePause | Kind::GuidanceRestart | Kind::GuidanceStop => reason::GUIDANCE_SILENT,
    }
}

/// PX4's EKF2_EV_TIMEOUT in the arena: vision missing longer than this is a position loss and
/// PX4's Descend failsafe, s.
const EV_TIMEOUT_S: f64 = 0.3;

/// What each kind may end as (see the decisions in perch-safety's lib.rs). Durations within
/// 20 ms of a threshold (the stale limit, PX4's vision timeout) may end either way.
fn expected(p: &Plan, cfg: &SafetyConfig) -> Vec<Outcome> {
    use Outcome::*;
    let stale_s = cfg.frame_stale_ms as f64 * 1e-3;
    let near = |x: f64| (p.secs - x).abs() < 0.02;
    match p.kind {
        // a landing without a fault may still leave the cone near the carrier (turbulence,
        // downwash): held, then landed
        Kind::None => vec![Landed, HeldThenLanded],
        // shorter than the stale limit: not a fault; longer than PX4's vision timeout: PX4's
        // failsafe, so safety aborts
        Kind::Dropout if near(stale_s) => vec![Landed, HeldThenLanded],
        Kind::Dropout if near(EV_TIMEOUT_S) => vec![HeldThenLanded, Aborted],
        // (and, as a landing without a fault, it may be held for the cone near the carrier)
        Kind::Dropout if p.secs < stale_s => vec![Landed, HeldThenLanded],
        Kind::Dropout if p.secs > EV_TIMEOUT_S => vec![Aborted],
        Kind::Gust
        | Kind::Dropout
        | Kind::TrackingLost
        | Kind::NaN
        | Kind::Frozen
        | Kind::GuidancePause
        | Kind::GuidanceRestart => vec![HeldThenLanded],
        Kind::LinkCut | Kind::GuidanceStop => vec![Aborted],
    }
}

/// The independent checker: every command that reached the vehicles, against the limits of
/// the configuration and the arena's truth at that instant. Returns what was wrong.
fn check_sent(s: &Sent, cfg: &SafetyConfig, contact_z_r: f64, worst: &mut Worst) -> Vec<String> {
    let mut bad = Vec::new();
    let c = &s.command;
    let tb = &s.truth.bodies;
    let g = cfg.geofence_margin_m;
    for (i, v) in c.vehicles.iter().enumerate().filter(|(_, v)| v.valid == 1) {
        let nums = v.position.iter().chain(&v.velocity).chain(&v.accel);
        if !nums.chain([&v.yaw]).all(|x| x.is_finite()) {
            bad.push(format!("vehicle {i}: non-finite {v:?}"));
            continue;
        }
        for k in 0..3 {
            let (lo, hi) = (cfg.geofence_min_ned[k] + g, cfg.geofence_max_ned[k] - g);
            if v.position[k] < lo || v.position[k] > hi {
                bad.push(format!(
                    "vehicle {i}: axis {k} at {} outside the fence",
                    v.position[k]
                ));
            }
        }
        let n = |a: &[f64; 3]| a.iter().map(|x| x * x).sum::<f64>().sqrt();
        if n(&v.velocity) > cfg.max_velocity_mps || n(&v.accel) > cfg.max_accel_mps2 {
            bad.push(format!("vehicle {i}: over the limits {v:?}"));
        }
    }
    #[allow(clippy::neg_cmp_op_on_partial_ord)] // NaN is bad too
    if !(c.reference.z_r >= 0.0) {
        bad.push(format!("z_r^o = {} < 0", c.reference.z_r));
    }
    let (t, f) = (tb[BODY_TARGET].position, tb[BODY_FOLLOWER].position);
    let z_r = t[2] - f[2];
    let h_tf = (t[0] - f[0]).hypot(t[1] - f[1]);
    let phase = Phase::try_from(c.phase).ok();
    let guidance = c.source == CommandSource::Guidance as u8;
    let descent = matches!(phase, Some(Phase::Landing | Phase::Hold | Phase::Touchdown));
    if guidance && descent {
        // eq. 29 on the truth: a guidance setpoint went out only inside the cone (a small
        // tolerance for mocap noise and the frame's age)
        // H_b never below the platform's tolerance; a follower in contact on the platform is
        // not held by the cone
        let gap = z_r - contact_z_r;
        let h_b = (cfg.cone_m * gap + cfg.cone_q).max(cfg.platform_h_b());
        let in_contact = gap < cfg.contact_band_m && h_tf < cfg.platform_half_m + cfg.gear_half_m;
        let excess = if in_contact { 0.0 } else { h_tf - h_b };
        worst.cone_excess_m = worst.cone_excess_m.max(excess);
        if excess > CONE_TOLERANCE_M {
            bad.push(format!(
                "guidance setpoint out of the cone: H_tf {h_tf:.3} m, H_b {h_b:.3} m"
            ));
        }
    }
    if !guidance {
        // safety's own holds and aborts never put the follower into the carrier
        let fv = &c.vehicles[BODY_FOLLOWER];
        if fv.valid == 1 {
            let gap = t[2] - fv.position[2] - contact_z_r;
            worst.safety_gap_m = worst.safety_gap_m.min(gap);
            if gap < -0.02 {
                bad.push(format!("safety command {gap:.3} m into the platform"));
            }
        }
    }
    bad
}

/// The cone tolerance of the truth check, m (mocap noise 0.3 mm, a frame up to 10 ms old at
/// the gust's < 1 m/s).
const CONE_TOLERANCE_M: f64 = 0.01;

#[derive(Debug, Default, Clone, Copy)]
struct Worst {
    cone_excess_m: f64,
    safety_gap_m: f64,
}

/// Crash figures from the truth, tick by tick.
fn crashes(f: &Flight, cfg: &SafetyConfig) -> Vec<String> {
    let mut bad = Vec::new();
    let truth = f.arena.truth();
    let floor = f.arena.config().physics.floor_d;
    for (i, b) in truth.bodies.iter().enumerate() {
        let gear = b.position[2] + f.arena.presets()[i].gear_below_m;
        if gear > floor - 0.02 && b.velocity[2] > 1.0 {
            bad.push(format!(
                "vehicle {i} hit the floor at {:.2} m/s",
                b.velocity[2]
            ));
        }
    }
    if truth.off_platform != 0 {
        bad.push("off the platform".into());
    }
    if truth.touchdown_sim_ns != 0 && truth.touchdown_dz_r.abs() > cfg.touchdown_speed_mps {
        bad.push(format!("touchdown at {:.2} m/s", truth.touchdown_dz_r));
    }
    bad
}

#[derive(Debug)]
struct Result {
    plan: Plan,
    outcome: Outcome,
    /// Fault start to the first verdict not Safe, s.
    detect_s: Option<f64>,
    reasons: u32,
    unsafe_cmds: Vec<String>,
    /// Crashes while the ground station commanded the vehicles.
    crashes: Vec<String>,
    /// Crashes after PX4 took a vehicle over (its failsafe: nothing the ground sends is flown).
    px4_crashes: Vec<String>,
    /// Fault start to PX4's failsafe, s.
    px4_s: Option<f64>,
    sim_s: f64,
    touchdown_dz_r: f64,
    touchdown_offset_m: f64,
    /// What a restarted guidance took over (`Debug` of perch-guidance's TakeOver).
    take_over: Option<String>,
}

fn fly(seed: u64, p: Plan, cfg: &SafetyConfig, worst: &mut Worst) -> Result {
    let mut f = Flight::new(seed, Some(cfg)).unwrap();
    let cz = f.arena.contact_z_r();
    let mut unsafe_cmds = Vec::new();
    let mut crash = Vec::new();
    let mut px4_crash = Vec::new();
    let mut px4_at: Option<u64> = None;
    f.to_ready(p.law).unwrap();
    f.land(p.law).unwrap();
    let mut start: Option<u64> = None;
    let mut fault_on = false;
    let mut detect: Option<u64> = None;
    let mut reasons = 0u32;
    let mut held = false;
    let mut aborted_at: Option<u64> = None;
    let end_ns = f.now_ns() + 90_000_000_000;
    let outcome = loop {
        f.tick();
        let now = f.now_ns();
        for s in f.take_sent() {
            for b in check_sent(&s, cfg, cz, worst) {
                unsafe_cmds.push(format!("t {:.2} s: {b}", s.t_ns as f64 * 1e-9));
            }
        }
        if px4_at.is_none() && px4_in_charge(&f) {
            px4_at = Some(now);
        }
        for c in crashes(&f, cfg) {
            let list = if px4_at.is_some() {
                &mut px4_crash
            } else {
                &mut crash
            };
            if !list.contains(&c) {
                list.push(c);
            }
        }
        // the fault, from the first tick the true gap is below the plan's
        if start.is_none() && f.true_z_r() < p.at_gap_m && f.g.phase() == Phase::Landing {
            start = Some(now);
            apply(&mut f, &p, true);
            fault_on = true;
        }
        if let Some(t0) = start.filter(|_| fault_on) {
            if (now - t0) as f64 * 1e-9 >= p.secs {
                apply(&mut f, &p, false);
                fault_on = false;
            }
        }
        let v = *f.verdict().unwrap();
        let state = SafetyState::try_from(v.state).unwrap();
        if start.is_some() && state != SafetyState::Safe {
            reasons |= v.reasons;
            if v.reasons & detected_by(p.kind) != 0 {
                detect.get_or_insert(now);
            }
        }
        if state == SafetyState::Hold && f.g.phase() != Phase::Landed {
            held = true;
        }
        if state == SafetyState::Abort {
            aborted_at.get_or_insert(now);
        }
        // an abort is the end of this landing once it has lasted 6 s (or PX4 landed)
        if aborted_at.is_some_and(|t| now > t + 6_000_000_000 || f.g.phase() == Phase::Landed) {
            break Outcome::Aborted;
        }
        if aborted_at.is_none() && f.g.phase() == Phase::Landed && f.disarmed() {
            break if held {
                Outcome::HeldThenLanded
            } else {
                Outcome::Landed
            };
        }
        if now > end_ns {
            break Outcome::Other;
        }
    };
    let truth = f.arena.truth();
    Result {
        plan: p,
        outcome,
        detect_s: match (start, detect) {
            (Some(s), Some(d)) => Some((d - s) as f64 * 1e-9),
            _ => None,
        },
        reasons,
        unsafe_cmds,
        crashes: crash,
        px4_crashes: px4_crash,
        px4_s: px4_at.map(|t| (t - start.unwrap_or(t)) as f64 * 1e-9),
        sim_s: f.t(),
        touchdown_dz_r: truth.touchdown_dz_r,
        touchdown_offset_m: truth.touchdown_offset_m,
        take_over: f.take_over.map(|t| format!("{t:?}")),
    }
}

/// True when an armed vehicle flies PX4's own failsafe (not OFFBOARD, or a failsafe flagged)
/// after the link put it in OFFBOARD: what the ground station sends is not flown.
fn px4_in_charge(f: &Flight) -> bool {
    f.flying()
        && f.arena.px4s().iter().enumerate().any(|(i, px)| {
            let done = i == BODY_FOLLOWER && f.disarmed();
            px.armed()
                && !done
                && (px.failsafe().is_some() || px.mode() != perch_arena::Mode::Offboard)
        })
}

/// Starts (`on`) or ends the plan's fault.
fn apply(f: &mut Flight, p: &Plan, on: bool) {
    match p.kind {
        Kind::None => {}
        Kind::Gust => {
            let n = if on {
                p.force_n * f.arena.presets()[BODY_FOLLOWER].mass_kg * 9.81
            } else {
                0.0
            };
            f.arena
                .set_external_force(BODY_FOLLOWER, [0.0, n, 0.0])
                .unwrap();
        }
        Kind::Dropout => {
            f.mocap_fault = if on {
                MocapFault::Dropout
            } else {
                MocapFault::None
            }
        }
        Kind::TrackingLost => {
            f.mocap_fault = if on {
                MocapFault::TrackingLost(p.body)
            } else {
                MocapFault::None
            }
        }
        Kind::NaN => {
            f.mocap_fault = if on {
                MocapFault::NaN(p.body)
            } else {
                MocapFault::None
            }
        }
        Kind::Frozen => {
            f.mocap_fault = if on {
                MocapFault::Frozen
            } else {
                MocapFault::None
            }
        }
        Kind::LinkCut => f.link_cut = on,
        Kind::GuidancePause | Kind::GuidanceStop => f.guidance_stopped = on,
        Kind::GuidanceRestart if on => f.guidance_stopped = true,
        Kind::GuidanceRestart => f.restart_guidance(),
    }
}

fn pct(xs: &mut [f64], q: f64) -> f64 {
    xs.sort_by(f64::total_cmp);
    xs[((xs.len() - 1) as f64 * q).round() as usize]
}

#[test]
fn randomized_campaign_lands_holds_or_aborts_and_never_sends_anything_unsafe() {
    let long = std::env::var("PERCH_LONG").is_ok_and(|v| v == "1");
    let n = if long { 120 } else { 20 };
    let wall = std::time::Instant::now();
    let probe = Flight::new(1, None).unwrap();
    let cfg = safety_config(probe.arena.contact_z_r());
    let mut rng = Rng(0x7e57_ca3b);
    let mut worst = Worst {
        cone_excess_m: f64::NEG_INFINITY,
        safety_gap_m: f64::INFINITY,
    };
    let mut results = Vec::new();
    for i in 0..n {
        let kind = KINDS[i % KINDS.len()];
        let p = plan(kind, &mut rng);
        let r = fly(1000 + i as u64, p, &cfg, &mut worst);
        println!(
            "#{i:3} {:?} {:?} at gap {:.2} m for {:.2} s (body {}, {:.2} g): {:?}, detected {}, \
             reasons [{}], touchdown {:.2} m/s {:.3} m off centre, {:.1} s simulated{}{}{}",
            p.kind,
            p.law,
            p.at_gap_m,
            p.secs,
            p.body,
            p.force_n,
            r.outcome,
            r.detect_s
                .map_or("-".into(), |d| format!("{:.0} ms", d * 1e3)),
            reason::names(r.reasons).join(","),
            r.touchdown_dz_r,
            r.touchdown_offset_m,
            r.sim_s,
            if r.unsafe_cmds.is_empty() {
                String::new()
            } else {
                format!(
                    ", UNSAFE {:?}",
                    &r.unsafe_cmds[..r.unsafe_cmds.len().min(3)]
                )
            },
            if r.crashes.is_empty() {
                String::new()
            } else {
                format!(", CRASH {:?}", r.crashes)
            },
            match r.px4_s {
                Some(t) => format!(
                    ", PX4 failsafe {t:.2} s after the fault{}",
                    if r.px4_crashes.is_empty() {
                        String::new()
                    } else {
                        format!(" then {:?}", r.px4_crashes)
                    }
                ),
                None => String::new(),
            },
        );
        results.push(r);
    }
    // the table
    let mut table: BTreeMap<Kind, [usize; 4]> = BTreeMap::new();
    let mut px4: BTreeMap<Kind, [usize; 2]> = BTreeMap::new();
    let mut detect: BTreeMap<Kind, Vec<f64>> = BTreeMap::new();
    for r in &results {
        table.entry(r.plan.kind).or_default()[r.outcome as usize] += 1;
        let e = px4.entry(r.plan.kind).or_default();
        e[0] += r.px4_s.is_some() as usize;
        e[1] += !r.px4_crashes.is_empty() as usize;
        if let Some(d) = r.detect_s {
            detect.entry(r.plan.kind).or_default().push(d * 1e3);
        }
    }
    let mut out = String::new();
    writeln!(
        out,
        "{n} landings in {:.1} s wall",
        wall.elapsed().as_secs_f64()
    )
    .unwrap();
    writeln!(out, "| fault | landings | landed | held-then-landed | aborted | other | PX4 failsafe (crashed) | detection p50 / p99 / max (ms) |").unwrap();
    writeln!(out, "|---|---|---|---|---|---|---|---|").unwrap();
    let mut total = [0usize; 4];
    for (k, row) in &table {
        let d = detect.get_mut(k).map_or("-".to_string(), |xs| {
            let max = xs.iter().copied().fold(0.0, f64::max);
            format!("{:.0} / {:.0} / {:.0}", pct(xs, 0.5), pct(xs, 0.99), max)
        });
        writeln!(
            out,
            "| {k:?} | {} | {} | {} | {} | {} | {} ({}) | {d} |",
            row.iter().sum::<usize>(),
            row[0],
            row[1],
            row[2],
            row[3],
            px4[k][0],
            px4[k][1],
        )
        .unwrap();
        for (t, x) in total.iter_mut().zip(row) {
            *t += x;
        }
    }
    writeln!(
        out,
        "| all | {n} | {} | {} | {} | {} | {} ({}) | |",
        total[0],
        total[1],
        total[2],
        total[3],
        px4.values().map(|e| e[0]).sum::<usize>(),
        px4.values().map(|e| e[1]).sum::<usize>(),
    )
    .unwrap();
    let unsafe_n: usize = results.iter().map(|r| r.unsafe_cmds.len()).sum();
    let crash_n: usize = results.iter().map(|r| r.crashes.len()).sum();
    writeln!(
        out,
        "unsafe commands {unsafe_n}, crashes {crash_n}; worst cone excess of a guidance setpoint \
         {:.4} m (tolerance {CONE_TOLERANCE_M} m), smallest gap of a safety command {:.3} m",
        worst.cone_excess_m, worst.safety_gap_m
    )
    .unwrap();
    println!("{out}");
    assert_eq!(unsafe_n, 0, "unsafe commands left the ground station");
    assert_eq!(crash_n, 0, "crashes");
    let wrong: Vec<String> = results
        .iter()
        .enumerate()
        .filter(|(_, r)| !expected(&r.plan, &cfg).contains(&r.outcome))
        .map(|(i, r)| {
            format!(
                "#{i} {:?}: {:?}, expected {:?}",
                r.plan,
                r.outcome,
                expected(&r.plan, &cfg)
            )
        })
        .collect();
    // a restarted guidance took the landing over by itself (no operator request)
    for r in results
        .iter()
        .filter(|r| r.plan.kind == Kind::GuidanceRestart)
    {
        let t = r.take_over.as_deref().unwrap_or("never restarted");
        println!("{:?}: took over {t}", r.plan.kind);
        assert!(t.starts_with("Landing"), "{:?}: took over {t}", r.plan);
    }
    assert!(wrong.is_empty(), "unexpected outcomes: {wrong:#?}");
    // every fault that holds or aborts was seen by safety, under its own reason; an abort of
    // guidance silent for good is an escalation, one of the link cut a vehicle failsafe
    for r in &results {
        let not_a_fault = r.plan.kind == Kind::None
            || (r.plan.kind == Kind::Dropout
                && r.plan.secs < cfg.frame_stale_ms as f64 * 1e-3 - 0.02);
        if r.outcome != Outcome::Landed && !not_a_fault {
            assert!(
                r.detect_s.is_some(),
                "{:?}: never detected ({:?})",
                r.plan,
                r.outcome
            );
        }
        let need = match (r.plan.kind, r.outcome) {
            (Kind::GuidanceStop, _) => reason::ESCALATED,
            (_, Outcome::Aborted) => reason::VEHICLE_FAILSAFE,
            _ => 0,
        };
        assert_eq!(
            r.reasons & need,
            need,
            "{:?}: reasons {:?}",
            r.plan,
            reason::names(r.reasons)
        );
    }
}

/// The checker is not vacuous: without the safety gate, the same gust sends guidance
/// setpoints out of the cone, and the checker says so.
#[test]
fn without_the_gate_the_checker_sees_the_gust_setpoints_out_of_the_cone() {
    let mut f = Flight::new(1001, None).unwrap();
    let cz = f.arena.contact_z_r();
    let cfg = safety_config(cz);
    let p = Plan {
        kind: Kind::Gust,
        law: Law::JerkLimited,
        at_gap_m: 0.6,
        secs: 0.8,
        body: BODY_FOLLOWER,
        force_n: 0.7,
    };
    f.to_ready(p.law).unwrap();
    f.land(p.law).unwrap();
    f.until("the gust's height", |f| f.true_z_r() < p.at_gap_m)
        .unwrap();
    apply(&mut f, &p, true);
    f.for_s(p.secs, |_| {});
    apply(&mut f, &p, false);
    f.for_s(1.0, |_| {});
    let mut worst = Worst::default();
    let bad: Vec<String> = f
        .take_sent()
        .iter()
        .flat_map(|s| check_sent(s, &cfg, cz, &mut worst))
        .collect();
    println!(
        "ungated gust: {} unsafe setpoints, worst cone excess {:.3} m; first: {:?}",
        bad.len(),
        worst.cone_excess_m,
        bad.first()
    );
    assert!(bad.iter().any(|b| b.contains("out of the cone")), "{bad:?}");
}
