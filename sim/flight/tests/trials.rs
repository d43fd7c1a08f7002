//! perch trials: determinism for a seed, the JSON's shape, the command line, and that a landing
//! forced to abort is counted as an abort.
#![allow(clippy::unwrap_used)]

use clap::Parser;
use perch_flight::trials::{
    fly, run_seed, run_trials, summarize, to_json, Cli, Disturbances, Outcome, Preset, Trial,
    PRESETS,
};
use perch_guidance::PathKind;
use perch_ipc::Law;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn default_preset() -> &'static Preset {
    Preset::by_name("default").unwrap()
}

#[test]
fn the_same_seed_gives_the_same_json() {
    let t = [Trial::new(Law::JerkLimited, None, default_preset())];
    let json = |seed| {
        let runs = run_trials(&t, 4, seed, 2, false);
        to_json(&summarize(&t[0], &runs[0], seed))
    };
    let a = json(7);
    assert_eq!(a, json(7), "same seed, same JSON");
    // and independent of the threads
    let one = run_trials(&t, 4, 7, 1, false);
    assert_eq!(a, to_json(&summarize(&t[0], &one[0], 7)));
    assert_ne!(a, json(8), "another seed draws other disturbances");
}

#[test]
fn the_json_has_every_figure_of_a_landing_distribution() {
    let t = Trial::new(Law::JerkLimited, None, default_preset());
    let runs = run_trials(&[t], 2, 3, 2, false);
    let s = summarize(&t, &runs[0], 3);
    let line = to_json(&s);
    assert!(!line.contains('\n'));
    let v: serde_json::Value = serde_json::from_str(&line).unwrap();
    assert_eq!(v["law"], "jerk-limited");
    assert_eq!(v["feed_forward"], true);
    assert_eq!(v["runs"], 2);
    assert_eq!(v["seed"], 3);
    assert_eq!(v["preset"], "default");
    assert_eq!(v["carrier_path"], "hover");
    assert_eq!(v["carrier_speed_mps"], 0.0);
    for k in ["landed", "aborts", "holds", "off_platform"] {
        assert!(v[k].is_u64(), "{k}: {}", v[k]);
    }
    for k in [
        "t_land_s",
        "touchdown_speed_mps",
        "max_h_tf_m",
        "contact_wait_s",
        "follower_descent_at_contact_mps",
        "carrier_climb_at_contact_mps",
        "h_tf_at_contact_m",
    ] {
        for p in ["p50", "p95", "max"] {
            assert!(
                v[k][p].is_f64() || v[k][p].is_null(),
                "{k}.{p}: {}",
                v[k][p]
            );
        }
    }
    assert!(v["max_h_tf_m"]["max"].as_f64().unwrap() > 0.0);
    // a landing's figures are where the JSON says they are
    if v["landed"].as_u64().unwrap() > 0 {
        let tl = v["t_land_s"]["p50"].as_f64().unwrap();
        assert!(tl > 1.0 && tl < 60.0, "t_land_s p50 {tl}");
    }
}

#[test]
fn the_command_line_parses_and_refuses_clearly() {
    let c = Cli::try_parse_from(["perch-trials"]).unwrap();
    assert_eq!(c.laws(), Law::ALL);
    assert_eq!(c.runs, 200);
    assert_eq!(c.preset.name, "default");
    assert_eq!(c.feed_forward, None);
    assert!(c.turbulence);
    let c = Cli::try_parse_from([
        "perch-trials",
        "--law",
        "bang-zero-bang",
        "--feed-forward",
        "on",
        "--runs",
        "5",
        "--seed",
        "9",
        "--preset",
        "paper",
        "--json",
        "--out",
        "x",
        "--turbulence",
        "off",
        "--carrier-path",
        "line",
        "--carrier-speed",
        "1.5",
    ])
    .unwrap();
    assert!(!c.turbulence);
    assert_eq!((c.carrier_path, c.carrier_speed), (PathKind::Line, 1.5));
    assert_eq!(c.laws(), [Law::BangZeroBang]);
    assert_eq!(c.feed_forward, Some(true));
    assert_eq!((c.runs, c.seed, c.json), (5, 9, true));
    assert_eq!(c.preset.name, "paper");
    assert_eq!(c.out.as_deref(), Some(std::path::Path::new("x")));
    for (args, says) in [
        (vec!["--law", "fast"], "unknown Law `fast`"),
        (vec!["--feed-forward", "yes"], "expected on or off"),
        (vec!["--turbulence", "some"], "expected on or off"),
        (
            vec!["--carrier-path", "square"],
            "expected hover, line or circle",
        ),
        (vec!["--carrier-speed", "3"], "from 0 to 2 m/s"),
        (vec!["--preset", "lab"], "expected one of default, paper"),
        (vec!["--runs", "0"], "--runs"),
        (vec!["--runs", "many"], "--runs"),
        (vec!["--bogus"], "--bogus"),
    ] {
        let e = Cli::try_parse_from(std::iter::once("perch-trials").chain(args.clone()))
            .unwrap_err()
            .to_string();
        assert!(e.contains(says), "{args:?}: {e}");
    }
}

#[test]
fn type_masks_follow_the_law_the_preset_and_the_flag() {
    let d = default_preset();
    let paper = Preset::by_name("paper").unwrap();
    assert!(!Trial::new(Law::BangBang, None, d).feed_forward);
    assert!(!Trial::new(Law::BangZeroBang, None, d).feed_forward);
    assert!(Trial::new(Law::JerkLimited, None, d).feed_forward);
    assert!(!Trial::new(Law::JerkLimited, None, paper).feed_forward);
    assert!(Trial::new(Law::BangBang, Some(true), paper).feed_forward);
    let dist = Disturbances::calm();
    for (t, mask) in [
        (Trial::new(Law::BangBang, Some(true), d), 2048),
        (Trial::new(Law::JerkLimited, Some(false), d), 2552),
    ] {
        let g = t.guidance_config(0.17, &dist);
        assert_eq!(g.landing_type_mask(t.law), mask);
    }
    // paper: 5 cm of contact offset uncompensated, MPC_Z_P 2
    let g = Trial::new(Law::BangBang, None, paper).guidance_config(0.17, &dist);
    assert!(
        (g.contact_offset() - 0.12).abs() < 1e-9,
        "{}",
        g.contact_offset()
    );
    let a = Trial::new(Law::BangBang, None, paper).arena_config(&dist);
    assert!((a.px4.MPC_Z_P - 2.0).abs() < 1e-9);
    assert_eq!(PRESETS.len(), 2);
}

#[test]
fn drawn_disturbances_stay_in_their_ranges() {
    for i in 0..200 {
        let d = Disturbances::draw(&mut ChaCha8Rng::seed_from_u64(run_seed(1, i)));
        assert!((0.02..0.04).contains(&d.turbulence_sigma));
        assert!((0.0002..0.001).contains(&d.position_sigma_m));
        assert!(d.platform_height_error_m.abs() <= 0.005);
        assert!(d.gusts.len() <= 2 && d.dropouts.len() <= 2);
        for g in &d.gusts {
            let h = g.force_n[0].hypot(g.force_n[1]);
            assert!((0.3..1.0).contains(&h) && g.secs <= 0.3, "{g:?}");
        }
        for (_, n) in &d.dropouts {
            assert!((1..=3).contains(n));
        }
        assert!(d.sway_amplitude_n < 0.4);
        assert!((2.0..8.0).contains(&d.mocap_latency_ms));
        assert!((1.0..10.0).contains(&d.link_latency_ms));
        assert!((0.0..5.0).contains(&d.link_jitter_ms));
    }
}

#[test]
fn a_landing_forced_to_abort_counts_as_an_abort() {
    let t = Trial::new(Law::BangZeroBang, None, default_preset());
    // a 2 s mocap dropout 2 s into the landing: safety aborts on the stale frames
    let mut d = Disturbances::calm();
    d.dropouts = vec![(2.0, 200)];
    let r = fly(&t, 0, 5, &d);
    assert_eq!(r.outcome, Outcome::Aborted, "{r:?}");
    assert_eq!(r.t_land_s, None);
    // a gust that throws the follower 10 m away is a hold and a new approach, not an abort:
    // only the dropout is forced here
    let r2 = fly(&t, 1, 6, &d);
    assert_eq!(r2.outcome, Outcome::Aborted, "{r2:?}");
    let s = summarize(&t, &[r, r2], 5);
    assert_eq!((s.aborts, s.landed, s.runs), (2, 0, 2));
    assert_eq!(s.t_land_s.p50, None);
}

/// Which disturbance does what (not a test: `cargo test --release -p perch-flight --test trials
/// -- --ignored --nocapture`).
#[test]
#[ignore]
fn each_disturbance_alone() {
    let laws = [Law::BangBang, Law::JerkLimited];
    let n = 100u64;
    type Pick = fn(&mut Disturbances, &Disturbances);
    let cases: [(&str, Pick); 8] = [
        ("calm", |_, _| {}),
        ("all", |c, d| *c = d.clone()),
        ("gusts", |c, d| c.gusts = d.gusts.clone()),
        ("sway", |c, d| {
            c.sway_amplitude_n = d.sway_amplitude_n;
            c.sway_period_s = d.sway_period_s;
            c.sway_phase_rad = d.sway_phase_rad;
            c.sway_direction_rad = d.sway_direction_rad;
        }),
        ("noise+turb", |c, d| {
            c.turbulence_sigma = d.turbulence_sigma;
            c.position_sigma_m = d.position_sigma_m;
            c.attitude_sigma_rad = d.attitude_sigma_rad;
        }),
        ("push+height", |c, d| {
            c.push = d.push;
            c.platform_height_error_m = d.platform_height_error_m;
        }),
        ("dropouts", |c, d| c.dropouts = d.dropouts.clone()),
        ("latency", |c, d| {
            c.mocap_latency_ms = d.mocap_latency_ms;
            c.link_latency_ms = d.link_latency_ms;
            c.link_jitter_ms = d.link_jitter_ms;
        }),
    ];
    for law in laws {
        let t = Trial::new(law, None, default_preset());
        for (name, pick) in cases {
            let runs: Vec<_> = (0..n)
                .map(|i| {
                    let rs = run_seed(1, i);
                    let drawn = Disturbances::draw(&mut ChaCha8Rng::seed_from_u64(rs));
                    let mut d = Disturbances::calm();
                    pick(&mut d, &drawn);
                    fly(&t, i, rs, &d)
                })
                .collect();
            let s = summarize(&t, &runs, 1);
            let sway = perch_flight::trials::Stats::of(runs.iter().map(|r| r.max_carrier_offset_m));
            println!("  carrier offset {sway:?}");
            println!(
                "{law} {name:<12} landed {} aborts {} holds {} t_l {:?} speed {:?} h_tf {:?}",
                s.landed, s.aborts, s.holds, s.t_land_s, s.touchdown_speed_mps, s.max_h_tf_m
            );
        }
    }
}

/// The turbulence near the carrier moves the carrier under the follower at the contact; with
/// it off (the rest drawn the same) the carrier is nearly still then, and the touchdown speed
/// is the follower's descent plus the carrier's climb, on or off.
#[test]
fn the_touchdown_speed_is_the_follower_descent_plus_the_carrier_climb() {
    let on = Trial::new(Law::JerkLimited, None, default_preset());
    let off = on.with_turbulence(false);
    let runs = run_trials(&[on, off], 12, 5, 2, false);
    let (s_on, s_off) = (summarize(&on, &runs[0], 5), summarize(&off, &runs[1], 5));
    assert!(s_on.turbulence && !s_off.turbulence);
    for r in runs.iter().flatten() {
        assert_eq!(r.outcome, Outcome::Landed, "run {}: {:?}", r.run, r.error);
        let (v, f, c) = (
            r.touchdown_speed_mps.unwrap(),
            r.follower_descent_at_contact_mps.unwrap(),
            r.carrier_climb_at_contact_mps.unwrap(),
        );
        // 0-10 ms apart: within what 10 ms of contact-free flight changes
        assert!(
            (v - (f + c)).abs() < 0.03,
            "run {}: {v} vs {f} + {c}",
            r.run
        );
    }
    let big = |s: &perch_flight::trials::Summary| {
        let c = s.carrier_climb_at_contact_mps;
        c.max.unwrap().max(-c.p50.unwrap())
    };
    assert!(
        big(&s_off) < 0.02,
        "a steady wake: {:?}",
        s_off.carrier_climb_at_contact_mps
    );
    assert!(
        big(&s_on) > big(&s_off),
        "turbulence moves the carrier: {:?} vs {:?}",
        s_on.carrier_climb_at_contact_mps,
        s_off.carrier_climb_at_contact_mps
    );
}

/// On a carrier flying a line the summary says so, and the landings land on it.
#[test]
fn a_carrier_on_a_line_is_in_the_json_and_is_landed_on() {
    let t = Trial::new(Law::JerkLimited, None, default_preset()).with_carrier(PathKind::Line, 0.5);
    let runs = run_trials(&[t], 4, 2, 2, false);
    let s = summarize(&t, &runs[0], 2);
    assert_eq!(
        (s.carrier_path.as_str(), s.carrier_speed_mps),
        ("line", 0.5)
    );
    assert_eq!(s.landed, 4, "{:?}", runs[0]);
    assert!(
        s.h_tf_at_contact_m.max.unwrap() < 0.17,
        "{:?}",
        s.h_tf_at_contact_m
    );
}
