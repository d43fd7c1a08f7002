//! The operator's commands (`start`, `land`, `abort`, `hold`, `resume`, `stop`), the landing
//! report computed from the pipeline's topics, and `perch demo`, the main job.

use crate::client::ClientError;
use perch_common::PerchNode;
use perch_ipc::*;
use perch_operator::OperatorError;
pub use perch_operator::{Operator, Recording, Watch};
use serde_json::{json, Value};
use std::time::Duration;

/// The paper's Table 2 for a law: (t_l - t_0 in s, dz_r(t_l) in m/s), flown in FlyART.
pub fn paper_row(law: Law) -> Option<(f64, f64)> {
    match law {
        Law::BangBang => Some((6.1, -0.49)),
        Law::BangZeroBang => Some((7.5, -0.088)),
        Law::JerkLimited => None,
    }
}

/// Computes the landing report from the samples of one landing.
///
/// - t_0 is the tick of the first setpoint in phase `landing`, z0 its reference z_r (eq. 21);
///   t_l the tick of the first setpoint in phase `touchdown` (guidance's contact detection).
/// - The touchdown speed from mocap is dz_r = dD_t - dD_f (mocap's finite-difference velocities)
///   averaged over the 3 frames before the follower first came within 1 cm of its lowest
///   measured z_r around t_l; from the truth, the arena's own record at the physical contact.
/// - The largest H_tf (eq. 27) during the landing is given with the cone H_b (eq. 28) then.
pub fn report(law: Law, rec: &Recording) -> Value {
    let phase_of = |s: &Setpoint| Phase::try_from(s.phase).ok();
    let t0s = rec
        .setpoints
        .iter()
        .find(|s| phase_of(s) == Some(Phase::Landing));
    let tls = rec
        .setpoints
        .iter()
        .find(|s| phase_of(s) == Some(Phase::Touchdown));
    let aborted = rec
        .setpoints
        .iter()
        .any(|s| phase_of(s) == Some(Phase::Abort))
        || rec
            .verdicts
            .iter()
            .any(|v| v.state == SafetyState::Abort as u8);
    let t0 = t0s.map(|s| s.tick_ns);
    let tl = tls.map(|s| s.tick_ns);
    let within = |t: u64| t0.is_some_and(|a| t >= a) && tl.is_none_or(|b| t <= b);
    let z0 = t0s.map(|s| s.reference.z_r);
    let t_land = t0.zip(tl).map(|(a, b)| (b - a) as f64 / 1e9);
    // mocap touchdown speed
    let z_r =
        |f: &MocapFrame| f.bodies[BODY_TARGET].position[2] - f.bodies[BODY_FOLLOWER].position[2];
    let dz_r =
        |f: &MocapFrame| f.bodies[BODY_TARGET].velocity[2] - f.bodies[BODY_FOLLOWER].velocity[2];
    let valid = |f: &&MocapFrame| f.bodies.iter().all(|b| b.is_valid());
    let mocap_speed = tl.and_then(|tl| {
        let win: Vec<&MocapFrame> = rec
            .frames
            .iter()
            .filter(valid)
            .filter(|f| f.capture_ns + 2_000_000_000 >= tl && f.capture_ns <= tl + 500_000_000)
            .collect();
        let lowest = win.iter().map(|f| z_r(f)).fold(f64::INFINITY, f64::min);
        let i = win.iter().position(|f| z_r(f) <= lowest + 0.01)?;
        let before = &win[i.saturating_sub(3)..i.max(1)];
        Some(before.iter().map(|f| dz_r(f)).sum::<f64>() / before.len() as f64)
    });
    // the arena records each touchdown: this landing's is one newer than the recording's start
    let before = rec.truth.first().map_or(0, |t| t.touchdown_sim_ns);
    let truth_td = rec
        .truth
        .iter()
        .find(|t| t.touchdown_sim_ns != 0 && t.touchdown_sim_ns != before);
    let off_platform = rec.truth.iter().any(|t| t.off_platform != 0);
    let (max_h, h_b_then) = rec
        .verdicts
        .iter()
        .filter(|v| within(v.publish_ns) && v.h_tf.is_finite())
        .fold((0.0f64, f64::NAN), |(m, hb), v| {
            if v.h_tf > m {
                (v.h_tf, v.h_b)
            } else {
                (m, hb)
            }
        });
    let mut holds = 0;
    let mut prev = SafetyState::Safe as u8;
    for v in rec.verdicts.iter().filter(|v| within(v.publish_ns)) {
        if v.state == SafetyState::Hold as u8 && prev != SafetyState::Hold as u8 {
            holds += 1;
        }
        prev = v.state;
    }
    // tracking: the follower's measured D against its set-point, at each setpoint of the landing
    let mut max_err = 0.0f64;
    let mut fi = 0;
    for s in rec
        .setpoints
        .iter()
        .filter(|s| within(s.tick_ns) && phase_of(s) == Some(Phase::Landing))
    {
        while fi + 1 < rec.frames.len() && rec.frames[fi + 1].capture_ns <= s.tick_ns {
            fi += 1;
        }
        if let Some(f) = rec
            .frames
            .get(fi)
            .filter(|f| f.bodies[BODY_FOLLOWER].is_valid())
        {
            max_err = max_err.max(
                (f.bodies[BODY_FOLLOWER].position[2] - s.vehicles[BODY_FOLLOWER].position[2]).abs(),
            );
        }
    }
    let sent = rec.commands.iter().filter(|c| within(c.publish_ns)).count();
    // the type_mask flown (the landing's set-points carry it)
    let type_mask = rec
        .setpoints
        .iter()
        .find(|s| within(s.tick_ns) && phase_of(s) == Some(Phase::Landing))
        .map(|s| s.vehicles[BODY_FOLLOWER].type_mask);
    // the largest interval between approved commands during the landing (the link writes each
    // at once; its own `setpoint-interval` figure measures the datagrams themselves)
    let times: Vec<u64> = rec
        .commands
        .iter()
        .filter(|c| within(c.publish_ns))
        .map(|c| c.publish_ns)
        .collect();
    let max_gap_ms = times
        .windows(2)
        .map(|w| w[1].saturating_sub(w[0]))
        .max()
        .map(|g| g as f64 / 1e6);
    let landed =
        tl.is_some() && !aborted && !off_platform && (rec.truth.is_empty() || truth_td.is_some());
    let paper = paper_row(law);
    json!({
        "law": law.as_str(),
        "type_mask": type_mask,
        "feed_forward": type_mask.map(|m| m == 2048),
        "z0_m": z0,
        "t_land_s": t_land,
        "touchdown_speed_mps": truth_td.map(|t| t.touchdown_dz_r),
        "touchdown_speed_mocap_mps": mocap_speed,
        "touchdown_offset_m": truth_td.map(|t| t.touchdown_offset_m),
        "max_h_tf_m": max_h,
        "h_b_at_max_m": if h_b_then.is_finite() { json!(h_b_then) } else { Value::Null },
        "holds": holds,
        "aborts": u32::from(aborted),
        "max_tracking_error_m": max_err,
        "setpoints_sent": sent,
        "max_setpoint_gap_ms": max_gap_ms,
        "landed": landed,
        "off_platform": off_platform,
        "paper_t_land_s": paper.map(|p| p.0),
        "paper_touchdown_speed_mps": paper.map(|p| p.1),
    })
}

fn fmt(v: &Value, prec: usize) -> String {
    v.as_f64().map_or("-".into(), |x| format!("{x:.prec$}"))
}

/// Prints reports beside the paper's Table 2.
pub fn print_reports(reports: &[Value]) {
    println!(
        "{:<15} {:>5} {:>6} {:>8} {:>9} {:>10} {:>10} {:>8} {:>7} {:>6} {:>6} {:>8} {:>7} {:>7} | {:>8} {:>9}",
        "law",
        "mask",
        "z0_m",
        "t_land_s",
        "dz_r_true",
        "dz_r_mocap",
        "max_H_tf_m",
        "H_b_m",
        "track_m",
        "holds",
        "aborts",
        "setpts",
        "gap_ms",
        "landed",
        "paper_t",
        "paper_dzr"
    );
    for r in reports {
        println!(
            "{:<15} {:>5} {:>6} {:>8} {:>9} {:>10} {:>10} {:>8} {:>7} {:>6} {:>6} {:>8} {:>7} {:>7} | {:>8} {:>9}",
            r["law"].as_str().unwrap_or("?"),
            r["type_mask"],
            fmt(&r["z0_m"], 2),
            fmt(&r["t_land_s"], 2),
            fmt(&r["touchdown_speed_mps"], 3),
            fmt(&r["touchdown_speed_mocap_mps"], 3),
            fmt(&r["max_h_tf_m"], 3),
            fmt(&r["h_b_at_max_m"], 3),
            fmt(&r["max_tracking_error_m"], 3),
            r["holds"],
            r["aborts"],
            r["setpoints_sent"],
            fmt(&r["max_setpoint_gap_ms"], 1),
            r["landed"],
            fmt(&r["paper_t_land_s"], 1),
            fmt(&r["paper_touchdown_speed_mps"], 3),
        );
    }
}

/// `perch start|abort|hold|resume|stop`: one request, acknowledged by every process that acts
/// on it ([`perch_operator::request`]). Exit 0 with its line on stdout when every one took it;
/// 1, with a line on stderr that says which did not (refused in phase X, or no answer, or no
/// guidance at all), when not.
pub fn simple(ns: &str, op: OperatorOp) -> Result<i32, ClientError> {
    let node = PerchNode::new(&format!("op-{}", std::process::id()), ns)?;
    match perch_operator::request(&node, op) {
        Ok(line) => {
            println!("{line}");
            Ok(0)
        }
        Err(OperatorError::NotTaken(msg)) => {
            eprintln!("perch: {msg}");
            Ok(1)
        }
        Err(e) => Err(e.into()),
    }
}

/// `perch land`: starts a landing from `ready`; with `wait`, blocks until it ends and prints
/// the report.
pub fn land(
    ns: &str,
    law: Law,
    ff: FeedForward,
    wait: bool,
    as_json: bool,
) -> Result<i32, ClientError> {
    let node = PerchNode::new(&format!("land-{}", std::process::id()), ns)?;
    if !wait {
        println!("{}", perch_operator::land(&node, law, ff)?);
        return Ok(0);
    }
    let mut watch = Watch::new(&node)?;
    perch_operator::await_ready(&mut watch, ns)?;
    let mut operator = Operator::new(&node)?;
    let r = land_once(&mut operator, &mut watch, law, ff, true)?.unwrap_or(Value::Null);
    if as_json {
        println!("{r}");
    } else {
        print_reports(std::slice::from_ref(&r));
    }
    Ok(if r["landed"] == true { 0 } else { 1 })
}

/// Sends Land ([`perch_operator::start_landing`]) and, with `wait`, records until touchdown
/// (or abort) and a second after.
pub fn land_once(
    operator: &mut Operator,
    watch: &mut Watch,
    law: Law,
    ff: FeedForward,
    wait: bool,
) -> Result<Option<Value>, ClientError> {
    perch_operator::start_landing(operator, watch, law, ff)?;
    if !wait {
        return Ok(None);
    }
    let ended = |w: &Watch| {
        matches!(
            w.phase(),
            Some(Phase::Touchdown | Phase::Landed | Phase::Abort)
        )
    };
    watch.wait(Duration::from_secs(60), true, ended);
    // then the contact, the truth's touchdown record and the disarm: until the follower is
    // landed (disarmed on the platform) or aborted, 15 s at most
    let settled = |w: &Watch| matches!(w.phase(), Some(Phase::Landed | Phase::Abort));
    watch.wait(Duration::from_secs(15), true, settled);
    watch.wait(Duration::from_millis(200), true, |_| false);
    Ok(Some(report(law, &watch.take())))
}

/// Reads the samples of a recording (`perch-recorder`'s MCAP) back into a [`Recording`].
/// Messages that do not parse are counted in the second value.
pub fn recording_from_mcap(path: &std::path::Path) -> Result<(Recording, usize), ClientError> {
    let r = perch_mcap::read_recording(path)?;
    let mut rec = Recording::default();
    let mut bad = 0;
    fn take<T: serde::de::DeserializeOwned>(
        r: &perch_mcap::Recording,
        topic: &str,
        bad: &mut usize,
    ) -> Vec<T> {
        r.messages(topic)
            .iter()
            .filter_map(|m| match serde_json::from_value(m.value.clone()) {
                Ok(v) => Some(v),
                Err(_) => {
                    *bad += 1;
                    None
                }
            })
            .collect()
    }
    rec.frames = take(&r, "/mocap/frame", &mut bad);
    rec.setpoints = take(&r, "/guidance/setpoint", &mut bad);
    rec.verdicts = take(&r, "/safety/verdict", &mut bad);
    rec.commands = take(&r, "/safety/command", &mut bad);
    rec.truth = take(&r, "/arena/truth", &mut bad);
    Ok((rec, bad))
}

/// The law of the landing in a recording (from its landing setpoints).
pub fn recorded_law(rec: &Recording) -> Law {
    rec.setpoints
        .iter()
        .find(|s| s.phase == Phase::Landing as u8)
        .and_then(|s| Law::try_from(s.law).ok())
        .unwrap_or(Law::BangZeroBang)
}

/// `perch report FILE.mcap`: the landing report computed from the recording alone.
pub fn report_file(path: &std::path::Path, as_json: bool) -> Result<i32, ClientError> {
    let (rec, bad) = recording_from_mcap(path)?;
    if bad > 0 {
        eprintln!(
            "perch report: {bad} messages of {} did not parse and were skipped",
            path.display()
        );
    }
    if !rec
        .setpoints
        .iter()
        .any(|s| s.phase == Phase::Landing as u8)
    {
        return Err(ClientError::Usage(format!(
            "{} holds no landing (no setpoint in phase landing)",
            path.display()
        )));
    }
    let mut r = report(recorded_law(&rec), &rec);
    r["recording"] = json!(path.display().to_string());
    if as_json {
        println!("{r}");
    } else {
        print_reports(std::slice::from_ref(&r));
    }
    Ok(if r["landed"] == true { 0 } else { 1 })
}

/// The plot options for a launch file: measured z_r made gear-to-platform with `[guidance]`'s
/// `platform_height_m + gear_offset_m`, as guidance's z_r^o (0 when the file has none).
pub fn plot_options(config: &std::path::Path) -> perch_mcap::PlotOptions {
    let offset = perch_common::PipelineFile::load(config)
        .ok()
        .and_then(|f| f.section::<toml::Table>("guidance").ok())
        .map(|g| {
            let v = |k: &str| g.get(k).and_then(|x| x.as_float()).unwrap_or(0.0);
            v("platform_height_m") + v("gear_offset_m")
        })
        .unwrap_or(0.0);
    perch_mcap::PlotOptions {
        z_r_offset_m: -offset,
        ..Default::default()
    }
}
