//! The guidance state machine without I/O: setpoint contents (eqs. 19, 22-26), phases, hold and
//! resume, determinism.
// bit-exact comparisons are the point of these tests
#![allow(clippy::float_cmp)]

use perch_common::Tick;
use perch_guidance::{Guidance, GuidanceConfig, LandRefused, Law};
use perch_ipc::{
    BodyPose, Law as WireLaw, MocapFrame, Phase, SafetyState, Setpoint, Verdict, BODY_FOLLOWER,
    BODY_TARGET,
};

const T0: u64 = 1_000_000_000;
const PERIOD: u64 = 10_000_000;
const DT: f64 = 0.01;

fn tick(index: u64) -> Tick {
    Tick {
        index,
        deadline_ns: T0 + index * PERIOD,
        // lateness must not matter to the output: make it vary
        lateness_ns: (index * 7919) % 300_000,
        skipped: 0,
    }
}

fn body(p: [f64; 3], v: [f64; 3]) -> BodyPose {
    BodyPose {
        position: p,
        velocity: v,
        quat_wxyz: [1.0, 0.0, 0.0, 0.0],
        valid: 1,
        ..Default::default()
    }
}

/// A frame: the target at `t`, the follower `z_r` above it (plus `dz_r` rate) and offset by
/// `off` horizontally.
fn frame(seq: u64, t: [f64; 3], z_r: f64, dz_r: f64, off: [f64; 2]) -> MocapFrame {
    MocapFrame {
        seq,
        frame_number: seq + 1000,
        capture_ns: T0 + seq * PERIOD - 3_000_000,
        receive_ns: T0 + seq * PERIOD - 2_000_000,
        publish_ns: T0 + seq * PERIOD - 1_000_000,
        bodies: [
            body(t, [0.0; 3]),
            body(
                [t[0] + off[0], t[1] + off[1], t[2] - z_r],
                [0.0, 0.0, -dz_r],
            ),
        ],
    }
}

fn verdict(state: SafetyState) -> Verdict {
    Verdict {
        state: state as u8,
        ..Default::default()
    }
}

fn cfg(law: WireLaw) -> GuidanceConfig {
    GuidanceConfig {
        law,
        target_hover_ned: [0.5, -0.25, -1.5],
        type_mask: 2048,
        yaw_rad: 0.3,
        // these tests land from the first frames, with no operator
        autostart: true,
        // the paper's eq. 19 (these tests check its setpoints bit for bit)
        reference_target: perch_guidance::ReferenceTarget::Setpoint,
        ..Default::default()
    }
}

#[test]
fn idle_before_any_valid_frame() {
    let mut g = Guidance::new(&cfg(WireLaw::BangZeroBang));
    let sp = g.tick(None, &tick(0)).expect("tick 0 publishes");
    assert_eq!(sp.phase, Phase::Idle as u8);
    assert_eq!(sp.vehicles[0].valid + sp.vehicles[1].valid, 0);
    assert_eq!((sp.frame_seq, sp.tick, sp.tick_ns), (0, 0, T0));
    assert!(g.tick(None, &tick(1)).is_none(), "50 Hz: every second tick");
    // a frame with the follower untracked: still idle, but the frame is reported
    let mut f = frame(1, [0.0, 0.0, -1.5], 1.5, 0.0, [0.0; 2]);
    f.bodies[BODY_FOLLOWER].valid = 0;
    let sp = g.tick(Some(&f), &tick(2)).expect("tick 2");
    assert_eq!(sp.phase, Phase::Idle as u8);
    assert_eq!(sp.vehicles[BODY_TARGET].valid, 0);
    assert_eq!(sp.frame_seq, 1);
    assert_eq!(g.phase(), Phase::Idle);
}

#[test]
fn setpoints_follow_eqs_19_and_22_to_26() {
    let c = cfg(WireLaw::BangZeroBang);
    let mut g = Guidance::new(&c);
    let t = [0.52, -0.27, -1.48];
    let f1 = frame(1, t, 1.5, -0.1, [0.04, -0.03]);
    // landing starts from the first valid frame, state measured (eqs. 20-21)
    let sp = g.tick(Some(&f1), &tick(0)).expect("tick 0");
    assert_eq!(g.phase(), Phase::Landing);
    assert_eq!(sp.phase, Phase::Landing as u8);
    assert_eq!(sp.law, WireLaw::BangZeroBang as u8);
    let z0 = t[2] - (t[2] - 1.5);
    assert_eq!(sp.reference.z_r, z0);
    assert!((sp.reference.dz_r - -0.1).abs() < 1e-15);
    let mut last = sp;
    for k in 1..400u64 {
        // the target sways; the follower's N, E follow its measurement
        let tk = [
            0.5 + 0.02 * (k as f64 * 0.05).sin(),
            -0.25 + 0.01 * k as f64 / 400.0,
            -1.5,
        ];
        let f = frame(k + 1, tk, 1.0, 0.0, [0.02, 0.0]);
        let Some(sp) = g.tick(Some(&f), &tick(k)) else {
            assert!(k % 2 == 1);
            continue;
        };
        assert_eq!(k % 2, 0);
        assert_eq!((sp.tick, sp.tick_ns), (k, T0 + k * PERIOD));
        assert_eq!((sp.frame_seq, sp.frame_capture_ns), (f.seq, f.capture_ns));
        let (tv, fv) = (&sp.vehicles[BODY_TARGET], &sp.vehicles[BODY_FOLLOWER]);
        // eqs. 22-24
        assert_eq!(tv.position, c.target_hover_ned);
        assert_eq!((tv.velocity, tv.accel), ([0.0; 3], [0.0; 3]));
        // eqs. 25-26 and 19
        assert_eq!(fv.position[0], tk[0]);
        assert_eq!(fv.position[1], tk[1]);
        assert_eq!(fv.position[2], c.target_hover_ned[2] - sp.reference.z_r);
        // feed-forward: dD_f = -dz_r, ddD_f = -u (eq. 6)
        assert_eq!(fv.velocity, [0.0, 0.0, -sp.reference.dz_r]);
        assert_eq!(fv.accel, [0.0, 0.0, -sp.reference.u]);
        for v in [tv, fv] {
            assert_eq!((v.valid, v.type_mask, v.yaw), (1, 2048, 0.3));
        }
        // the reference descends smoothly: z falls by at most vmax over two ticks
        assert!(sp.reference.z_r <= last.reference.z_r + 1e-12);
        assert!(last.reference.z_r - sp.reference.z_r <= 0.3 * 2.0 * DT + 1e-12);
        assert!(sp.reference.dz_r >= -0.3 - 1e-12);
        last = sp;
    }
}

/// Runs a landing to the touchdown; returns the setpoints.
fn land(g: &mut Guidance, from: u64, to: u64, f: &MocapFrame) -> Vec<Setpoint> {
    (from..to)
        .filter_map(|k| g.tick(Some(f), &tick(k)))
        .collect()
}

#[test]
fn both_laws_touch_down_and_stay_down() {
    for (law, t_opt) in [
        (WireLaw::BangBang, (2.0 * 1.5 * 2.6 / 0.25_f64).sqrt()),
        (WireLaw::BangZeroBang, 8.0),
    ] {
        let mut g = Guidance::new(&cfg(law));
        let f = frame(1, [0.0, 0.0, -1.5], 1.5, 0.0, [0.0; 2]);
        // 8.5 s: the reference lands (5.6 s, 8.0 s), the terminal phase waits for contact
        land(&mut g, 0, 850, &f);
        assert!(g.reference().landed);
        assert_eq!(g.phase(), Phase::Landing, "no contact in the frames yet");
        let t = g.landing_time_s().expect("landed");
        println!("{law}: t_l - t_0 = {t:.2} s (continuous optimum {t_opt:.3} s)");
        assert!((t - t_opt).abs() <= DT + 1e-6, "{t} vs {t_opt}");
        // contact: z_r = 0 in 5 consecutive frames
        let c = frame(2, [0.0, 0.0, -1.5], 0.0, 0.0, [0.0; 2]);
        let sps = land(&mut g, 850, 870, &c);
        assert_eq!(g.phase(), Phase::Touchdown);
        let down: Vec<_> = sps
            .iter()
            .skip_while(|s| s.phase != Phase::Touchdown as u8)
            .collect();
        assert!(down.len() > 3);
        let press = |s: &&Setpoint| s.vehicles[BODY_FOLLOWER].position[2] - (-1.5);
        let mut prev = 0.0;
        for s in &down {
            assert_eq!(
                (s.reference.z_r, s.reference.dz_r, s.reference.u),
                (0.0, 0.0, 0.0)
            );
            // pressing down on the platform on a ramp (press_rate_mps), never beyond press_m
            let p = press(s);
            let td = perch_guidance::TouchdownConfig::default();
            assert!(
                p >= prev && p <= td.press_m + 1e-12,
                "press {p} after {prev}"
            );
            assert!(
                p - prev <= td.press_rate_mps * 2.0 * DT + 1e-9,
                "press step {} too steep",
                p - prev
            );
            prev = p;
        }
        assert!(prev > 0.0, "the follower is not pressed down");
        let r = g.last_report().expect("a report");
        assert_eq!(r.law, law);
        assert!(r.t_land_s > t);
        // a hold after the touchdown changes nothing
        g.on_verdict(&verdict(SafetyState::Hold)).expect("verdict");
        land(&mut g, 1200, 1210, &f);
        assert_eq!(g.phase(), Phase::Touchdown);
    }
}

#[test]
fn hold_brings_the_reference_to_rest_and_safe_resumes_it() {
    let c = cfg(WireLaw::BangZeroBang);
    let b = c.bang_zero_bang_law().bounds();
    let mut g = Guidance::new(&c);
    let f = frame(1, [0.0, 0.0, -1.5], 1.5, 0.0, [0.0; 2]);
    let mut prev = *g.reference();
    let mut k = 0u64;
    let mut f_now = f;
    let step =
        |g: &mut Guidance, k: &mut u64, prev: &mut perch_guidance::RefState, f: &MocapFrame| {
            g.tick(Some(f), &tick(*k));
            *k += 1;
            let s = *g.reference();
            // never a jump: the speed changes within the bounds, the position by the speed
            if !s.landed && *k > 1 {
                assert!(s.dz_r - prev.dz_r <= b.brake() * DT + 1e-12);
                assert!(prev.dz_r - s.dz_r <= b.acc * DT + 1e-12);
                assert!((s.z_r - prev.z_r - s.dz_r * DT).abs() < 1e-12);
            }
            *prev = s;
            s
        };
    // 4 s of landing: at vmax by then
    while k < 400 {
        step(&mut g, &mut k, &mut prev, &f_now);
    }
    assert_eq!(g.phase(), Phase::Landing);
    assert!(
        (prev.dz_r + 0.3).abs() < 1e-12,
        "coasting at vmax: {}",
        prev.dz_r
    );
    g.on_verdict(&verdict(SafetyState::Hold)).expect("verdict");
    // braking at -dec = 0.1 m/s^2 from 0.3 m/s: 3 s to rest
    let mut braking = 0;
    loop {
        let s = step(&mut g, &mut k, &mut prev, &f_now);
        assert_eq!(g.phase(), Phase::Hold);
        if s.dz_r == 0.0 {
            break;
        }
        assert_eq!(s.u, b.brake());
        braking += 1;
        assert!(braking < 1000);
    }
    assert!((299..=300).contains(&braking), "{braking} ticks of braking");
    let held = prev.z_r;
    assert!(held > 0.0);
    for _ in 0..300 {
        let s = step(&mut g, &mut k, &mut prev, &f_now);
        assert_eq!((s.z_r, s.dz_r, s.u), (held, 0.0, 0.0));
    }
    let sp = g.tick(Some(&f), &tick(k)).or_else(|| {
        k += 1;
        g.tick(Some(&f), &tick(k))
    });
    k += 1;
    let sp = sp.expect("a setpoint");
    assert_eq!(sp.phase, Phase::Hold as u8);
    assert_eq!(sp.reference.z_r, held);
    assert_eq!(sp.vehicles[BODY_FOLLOWER].position[2], -1.5 - held);
    prev = *g.reference();
    // Safe: the law resumes from the measured state (eqs. 20-21), here where the hold kept the
    // follower (the reference's held gap, at rest), so without a jump, and lands
    f_now = frame(2, [0.0, 0.0, -1.5], held, 0.0, [0.0; 2]);
    g.on_verdict(&verdict(SafetyState::Safe)).expect("verdict");
    let s = step(&mut g, &mut k, &mut prev, &f_now);
    assert_eq!(g.phase(), Phase::Landing);
    assert_eq!(s.u, -b.acc);
    while !g.reference().landed {
        step(&mut g, &mut k, &mut prev, &f_now);
        assert!(k < 5000);
    }
    let t = g.landing_time_s().expect("landed");
    println!("bang-zero-bang with a 3 s hold: t_l - t_0 = {t:.2} s");
    assert!(t > 8.0 + 3.0);
}

#[test]
fn after_a_hold_the_reference_restarts_from_where_the_follower_is() {
    // safety's hold kept the follower 0.9 m above the platform while the reference's own stop
    // ran on below that: the landing resumes from the measured gap, not from the reference
    let mut g = Guidance::new(&cfg(WireLaw::BangZeroBang));
    let f = frame(1, [0.0, 0.0, -1.5], 1.5, 0.0, [0.0; 2]);
    land(&mut g, 0, 600, &f);
    g.on_verdict(&verdict(SafetyState::Hold)).expect("verdict");
    land(&mut g, 600, 1000, &f);
    let held = g.reference().z_r;
    assert_eq!(g.phase(), Phase::Hold);
    assert!(held < 0.85, "the reference stopped at {held}");
    let at = frame(2, [0.0, 0.0, -1.5], 0.9, 0.0, [0.0; 2]);
    land(&mut g, 1000, 1100, &at);
    assert_eq!(g.reference().z_r, held, "held while the verdict says so");
    g.on_verdict(&verdict(SafetyState::Safe)).expect("verdict");
    let sps = land(&mut g, 1100, 1102, &at);
    assert_eq!(g.phase(), Phase::Landing);
    let z = g.reference().z_r;
    // one or two steps of the law from 0.9 m at rest (filtered rate ~0)
    assert!((z - 0.9).abs() < 1e-3, "resumed from {z}, measured 0.9");
    let d = sps[0].vehicles[BODY_FOLLOWER].position[2];
    assert!(
        (d - (-1.5 - 0.9)).abs() < 1e-3,
        "the set-point is at the follower: {d}"
    );
}

#[test]
fn abort_climbs_away_and_latches_until_a_new_land_request() {
    let mut g = Guidance::new(&cfg(WireLaw::BangBang));
    let f = frame(1, [0.0, 0.0, -1.5], 1.5, 0.0, [0.0; 2]);
    land(&mut g, 0, 100, &f);
    g.on_verdict(&verdict(SafetyState::Abort)).expect("verdict");
    let sps = land(&mut g, 100, 1000, &f);
    assert_eq!(g.phase(), Phase::Abort);
    // the follower climbs to abort_separation_m (1.5) above the platform, smoothly
    let last = sps.last().expect("setpoints");
    assert!((last.vehicles[BODY_FOLLOWER].position[2] - (-1.5 - 1.5)).abs() < 1e-9);
    g.on_verdict(&verdict(SafetyState::Safe)).expect("verdict");
    land(&mut g, 1000, 1010, &f);
    assert_eq!(g.phase(), Phase::Abort, "abort is latched");
    // Land after an abort re-positions (and lands once ready)
    g.request_land(WireLaw::BangZeroBang, 1011).expect("land");
    assert_eq!(
        g.phase(),
        Phase::Abort,
        "positions only once both vehicles fly"
    );
    assert_eq!(
        g.request_land(WireLaw::JerkLimited, 1012),
        Ok(()),
        "the pending law is replaced"
    );
}

#[test]
fn without_autostart_land_is_refused_until_ready() {
    let c = GuidanceConfig {
        autostart: false,
        ..cfg(WireLaw::BangBang)
    };
    let mut g = Guidance::new(&c);
    let f = frame(2, [0.0, 0.0, -1.5], 1.5, 0.0, [0.0; 2]);
    for k in 1..50 {
        g.tick(Some(&f), &tick(k));
    }
    assert_eq!(g.phase(), Phase::Idle);
    assert_eq!(
        g.request_land(WireLaw::BangBang, 50),
        Err(LandRefused::NotReady(Phase::Idle))
    );
    // idle: valid setpoints holding each vehicle where it was
    let sp = g.tick(Some(&f), &tick(50)).expect("tick 50");
    assert_eq!(
        sp.vehicles[BODY_FOLLOWER].position,
        f.bodies[BODY_FOLLOWER].position
    );
    assert_eq!(
        sp.vehicles[BODY_TARGET].position,
        f.bodies[BODY_TARGET].position
    );
    assert_eq!(sp.vehicles[0].valid + sp.vehicles[1].valid, 2);
}

#[test]
fn bad_frames_and_verdicts_are_counted_not_used() {
    let mut g = Guidance::new(&cfg(WireLaw::BangBang));
    let mut f = frame(1, [0.0, 0.0, -1.5], 1.5, 0.0, [0.0; 2]);
    f.bodies[BODY_TARGET].position[0] = f64::NAN;
    let sp = g.tick(Some(&f), &tick(0)).expect("tick 0");
    assert_eq!((g.phase(), sp.frame_seq), (Phase::Idle, 0));
    assert_eq!(g.counters().frames_rejected, 1);
    let bad = Verdict {
        state: 9,
        ..Default::default()
    };
    assert!(g.on_verdict(&bad).is_err());
    assert_eq!(g.counters().verdicts_rejected, 1);
    assert_eq!(g.safety(), SafetyState::Safe);
}

#[test]
fn skipped_ticks_are_integrated_and_keep_the_grid() {
    let f = frame(1, [0.0, 0.0, -1.5], 1.5, 0.0, [0.0; 2]);
    let mut a = Guidance::new(&cfg(WireLaw::BangBang));
    let mut b = Guidance::new(&cfg(WireLaw::BangBang));
    for k in 0..=30 {
        a.tick(Some(&f), &tick(k));
    }
    for k in 0..=10 {
        b.tick(Some(&f), &tick(k));
    }
    // b stalls: ticks 11..=29 skipped, tick 30 reports them
    let mut t = tick(30);
    t.skipped = 19;
    let sp = b.tick(Some(&f), &t).expect("tick 30 is on the 50 Hz grid");
    assert_eq!(a.reference(), b.reference());
    assert_eq!(sp.tick_ns, T0 + 30 * PERIOD);
}

/// The same frames, verdicts and ticks give bit-identical setpoints.
#[test]
fn deterministic() {
    let run = || {
        let mut g = Guidance::new(&cfg(WireLaw::BangZeroBang));
        let mut out = Vec::new();
        for k in 0..1500u64 {
            if k == 300 {
                g.on_verdict(&verdict(SafetyState::Hold)).expect("verdict");
            }
            if k == 500 {
                g.on_verdict(&verdict(SafetyState::Safe)).expect("verdict");
            }
            // frames at 100 Hz with mocap-like jitter: one lost every 7, noise on the target
            let f = (k % 7 != 3).then(|| {
                let n = ((k * 2654435761) % 1000) as f64 * 1e-6;
                frame(k + 1, [n, -n, -1.5 + n], 1.2 + n, n, [n, n])
            });
            if let Some(sp) = g.tick(f.as_ref(), &tick(k)) {
                out.push(format!("{sp:?}"));
            }
        }
        // (the follower never moves: after the hold the reference that lands with it 1.2 m
        // up is flown again from the measured state, so it is descending again at the end)
        assert!(g.counters().hold_ticks > 0);
        (out, g.phase())
    };
    let (a, pa) = run();
    let (b, pb) = run();
    assert_eq!(pa, Phase::Landing);
    assert_eq!(pb, pa);
    assert_eq!(a.len(), 750);
    assert_eq!(a, b);
}
