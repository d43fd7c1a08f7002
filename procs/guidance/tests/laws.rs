//! The laws against their continuous-time optimum: landing, bounds, no chattering, timing.
// bit-exact comparisons are the point of these tests
#![allow(clippy::float_cmp)]

use perch_guidance::{
    bang_zero_bang_continuous, discrete_stopping_distance, AnyLaw, BangBang, BangZeroBang, Bounds,
    Law, RefState,
};
use proptest::prelude::*;

const DT: f64 = 0.01;

/// One simulated landing of the reference.
#[derive(Debug)]
struct Trace {
    /// (z, dz, u) after each tick.
    ticks: Vec<(f64, f64, f64)>,
    /// Ticks until the touchdown (None: not within the budget).
    landed_after: Option<usize>,
    touchdown_dz: f64,
}

fn simulate(law: &dyn Law, z0: f64, dz0: f64, max_ticks: usize) -> Trace {
    let mut s = RefState::initial(z0, dz0);
    let mut ticks = Vec::new();
    let mut landed_after = None;
    for k in 1..=max_ticks {
        let u = law.step(&mut s, DT);
        ticks.push((s.z_r, s.dz_r, u));
        if s.landed {
            landed_after = Some(k);
            break;
        }
    }
    Trace {
        ticks,
        landed_after,
        touchdown_dz: s.touchdown_dz_r,
    }
}

/// Changes of the sign class (-, 0, +) of u over the ticks before the touchdown.
fn switches(t: &Trace) -> usize {
    let n = t.ticks.len().saturating_sub(1); // the touchdown tick sets u = 0
    let class = |u: f64| (u > 0.0) as i8 - (u < 0.0) as i8;
    t.ticks[..n]
        .windows(2)
        .filter(|w| class(w[0].2) != class(w[1].2))
        .count()
}

/// The continuous-time optimum of the landing that eqs. 17-18 integrate: (t_l - t_0, touchdown
/// speed), with the speed bound `w` (infinite for bang-bang).
///
/// Semi-implicit Euler leads the continuous trajectory: `z_k = z_{k-1} + h v_k`, while the exact
/// integral of a piecewise-constant `u` is `h (v_{k-1} + v_k) / 2`. So `ζ = z - h v / 2` follows the
/// continuous double integrator *exactly* (`ζ_k - ζ_{k-1} = h (v_{k-1} + v_k) / 2`), and the
/// discrete landing from `(z0, v0)` is the continuous one from `(z0 - h v0 / 2, v0)` to
/// `ζ = -h v_td / 2` (0 up to `b h^2 / 2` when the stop is feasible). Without that shift a start at
/// 0.5 m/s would look more than a tick faster than the optimum for a long manoeuvre.
fn optimum(z0: f64, v0: f64, a: f64, b: f64, w: f64) -> (f64, f64) {
    let zeta0 = z0 - DT * v0 / 2.0;
    if v0 < 0.0 && z0 < discrete_stopping_distance(v0, b, DT) {
        // infeasible: brake all the way until z = zeta + h v / 2 = 0:
        // z0 + (v0 + h b / 2) t + b t^2 / 2 = 0
        let p = v0 + DT * b / 2.0;
        let t = (-p - (p * p - 2.0 * b * z0).max(0.0).sqrt()) / b;
        return (t, v0 + b * t);
    }
    if v0 < -w {
        // shed the excess at b, coast at w, brake at b
        let coast = zeta0 - v0 * v0 / (2.0 * b);
        return ((-w - v0) / b + coast.max(0.0) / w + w / b, 0.0);
    }
    // accelerate at a to the peak speed V, then brake at b
    let peak = ((2.0 * a * b * zeta0 + b * v0 * v0) / (a + b))
        .max(0.0)
        .sqrt();
    if peak <= w {
        return ((v0 + peak) / a + peak / b, 0.0);
    }
    let z1 = zeta0 + (v0 * v0 - w * w) / (2.0 * a);
    let coast = z1 - w * w / (2.0 * b);
    ((v0 + w) / a + coast / w + w / b, 0.0)
}

fn table1_bb() -> BangBang {
    BangBang {
        bounds: Bounds {
            dec: -2.5,
            acc: 0.1,
        },
    }
}

fn table1_bzb() -> BangZeroBang {
    BangZeroBang {
        bounds: Bounds {
            dec: -0.1,
            acc: 0.1,
        },
        vmax: 0.3,
    }
}

/// Checks every property of one landing; returns (t_discrete, t_optimum).
fn check(law: &AnyLaw, z0: f64, dz0: f64) -> (f64, f64) {
    let b = law.bounds();
    let (a, br) = (b.acc, -b.dec);
    let w = match law {
        AnyLaw::BangBang(_) => f64::INFINITY,
        AnyLaw::BangZeroBang(l) => l.vmax,
        AnyLaw::JerkLimited(_) => unreachable!("tests/jerk.rs tests the jerk-limited law"),
    };
    let (t_opt, v_td) = optimum(z0, dz0, a, br, w);
    let budget = ((t_opt * 2.0 + 5.0) / DT) as usize;
    let t = simulate(law, z0, dz0, budget);
    let k = t
        .landed_after
        .unwrap_or_else(|| panic!("{law:?} from ({z0}, {dz0}) did not land in {budget} ticks"));
    let mut within_speed = false;
    for (i, &(z, dz, u)) in t.ticks.iter().enumerate() {
        assert!(
            (b.close()..=b.brake()).contains(&u),
            "tick {i}: u = {u} outside [{}, {}]",
            b.close(),
            b.brake()
        );
        assert!(z >= 0.0, "tick {i}: z_r^o = {z} < 0");
        if w.is_finite() {
            if dz.abs() <= w + 1e-9 {
                within_speed = true;
            } else {
                assert!(!within_speed, "tick {i}: |dz| = {} > vmax {w}", dz.abs());
            }
        }
    }
    let last = t.ticks[k - 1];
    assert_eq!(
        (last.0, last.1, last.2),
        (0.0, 0.0, 0.0),
        "the state after touchdown"
    );
    // the touchdown speed: below one tick of braking when a stop is feasible, else the speed a
    // full brake leaves (within one tick of braking)
    assert!(
        t.touchdown_dz <= 0.0 && (t.touchdown_dz - v_td).abs() <= br * DT + 1e-9,
        "touchdown dz {} vs {v_td} (b dt = {})",
        t.touchdown_dz,
        br * DT
    );
    let sw = switches(&t);
    let max_sw = if w.is_finite() { 4 } else { 2 };
    assert!(sw <= max_sw, "{sw} switches of u (chattering?)");
    let t_disc = k as f64 * DT;
    // within one tick, plus 1 ms for the intermediate u of each switching tick (an interpolated
    // switch moves the landing by a fraction of a millisecond; seen: 0.03 ms over one tick)
    assert!(
        (t_disc - t_opt).abs() <= DT + 1e-3,
        "{law:?} from ({z0}, {dz0}): {t_disc} s vs the optimum {t_opt} s"
    );
    (t_disc, t_opt)
}

#[test]
fn bang_bang_from_rest_table_1() {
    let law = AnyLaw::BangBang(table1_bb());
    let (t, t_opt) = check(&law, 1.5, 0.0);
    // accelerate at 0.1 then brake at 2.5: t = sqrt(2 z0 (a + b) / (a b))
    assert!((t_opt - (2.0 * 1.5 * 2.6 / 0.25_f64).sqrt()).abs() < 1e-12);
    let tr = simulate(&law, 1.5, 0.0, 10_000);
    assert_eq!(switches(&tr), 1, "one switch: accelerate, then brake");
    println!("bang-bang from 1.5 m at rest: t_l - t_0 = {t:.2} s (optimum {t_opt:.3} s)");
}

#[test]
fn bang_zero_bang_from_rest_table_1() {
    let law = AnyLaw::BangZeroBang(table1_bzb());
    let (t, t_opt) = check(&law, 1.5, 0.0);
    // 3 s to 0.3 m/s (0.45 m), 2 s coasting (0.6 m), 3 s braking (0.45 m)
    assert!((t_opt - 8.0).abs() < 1e-12);
    let tr = simulate(&law, 1.5, 0.0, 10_000);
    assert_eq!(switches(&tr), 2, "accelerate, coast, brake");
    let coast = tr.ticks.iter().filter(|x| x.2 == 0.0).count();
    assert!((199..=201).contains(&coast), "{coast} coasting ticks");
    assert!(tr.ticks.iter().all(|x| x.1 >= -0.3));
    println!("bang-zero-bang from 1.5 m at rest: t_l - t_0 = {t:.2} s (optimum {t_opt:.3} s)");
}

/// Table 1 limits from 1.5 m at rest, as the paper's benchmark (Table 2 measured 6.1 s and
/// 7.5 s with the real vehicles tracking the reference; these are the ideal reference times).
#[test]
fn table_1_figures() {
    println!("Table 1 limits, z_r(t_0) = 1.5 m, dz_r(t_0) = 0, dt = 10 ms (reference only):");
    println!("  law             t_l - t_0   optimum   dz_r^o at touchdown   paper (flown)");
    for (name, law, paper) in [
        (
            "bang-bang",
            AnyLaw::BangBang(table1_bb()),
            "6.1 s, -0.49 m/s",
        ),
        (
            "bang-zero-bang",
            AnyLaw::BangZeroBang(table1_bzb()),
            "7.5 s, -0.088 m/s",
        ),
    ] {
        let w = match law {
            AnyLaw::BangZeroBang(l) => l.vmax,
            _ => f64::INFINITY,
        };
        let b = law.bounds();
        let (t_opt, _) = optimum(1.5, 0.0, b.acc, -b.dec, w);
        let tr = simulate(&law, 1.5, 0.0, 10_000);
        let k = tr.landed_after.expect("lands");
        println!(
            "  {name:<15} {:>7.2} s   {t_opt:>5.3} s   {:>+10.4} m/s        {paper}",
            k as f64 * DT,
            tr.touchdown_dz
        );
        assert!((k as f64 * DT - t_opt).abs() <= DT + 1e-6);
    }
}

#[test]
fn moving_starts_by_hand() {
    let bb = AnyLaw::BangBang(table1_bb());
    let bzb = AnyLaw::BangZeroBang(table1_bzb());
    for &(z0, dz0) in &[
        (1.5, -0.5),
        (1.5, 0.5),
        (0.2, -0.9),
        (5.0, -1.0),
        (0.2, 0.0),
    ] {
        check(&bb, z0, dz0);
        check(&bzb, z0, dz0);
    }
    // faster than vmax and feasible: brake to vmax, coast, brake
    let tr = simulate(&bzb, 5.0, -0.5, 100_000);
    assert!(tr.ticks[0].2 == 0.1 && tr.ticks.iter().skip(300).all(|x| x.1 >= -0.3));
    // infeasible: brake all the way, touch down at the least speed possible
    let tr = simulate(&bzb, 0.2, -0.5, 100_000);
    let n = tr.ticks.len();
    assert!(tr.ticks[..n - 1].iter().all(|x| x.2 == 0.1));
    let v = -(0.25_f64 - 2.0 * 0.1 * 0.2).sqrt();
    assert!((tr.touchdown_dz - v).abs() < 0.1 * DT + 1e-9);
}

#[test]
fn a_start_on_the_target_is_landed() {
    let s = RefState::initial(0.0, -0.2);
    assert!(s.landed && s.z_r == 0.0 && s.dz_r == 0.0 && s.touchdown_dz_r == -0.2);
    let mut s = s;
    assert_eq!(table1_bb().step(&mut s, DT), 0.0);
    assert_eq!((s.z_r, s.dz_r), (0.0, 0.0));
}

/// The same count that the laws pass catches the chattering of the continuous law sampled
/// naively (eq. 14 corrected, evaluated each tick, integrated by eqs. 17-18).
#[test]
fn the_naive_discretisation_chatters() {
    let b = table1_bzb().bounds;
    let (mut z, mut dz) = (1.5_f64, 0.0_f64);
    let mut us = Vec::new();
    let mut overshoot = false;
    for _ in 0..2000 {
        let u = bang_zero_bang_continuous(z, dz, &b, 0.3);
        dz += u * DT;
        z += dz * DT;
        us.push(u);
        if z < 0.0 {
            overshoot = true;
            break;
        }
    }
    let class = |u: f64| (u > 0.0) as i8 - (u < 0.0) as i8;
    let sw = us.windows(2).filter(|w| class(w[0]) != class(w[1])).count();
    println!("naive bang-zero-bang: {sw} switches of u, overshoot below the target: {overshoot}");
    assert!(sw > 10, "{sw}");
}

/// Random starts and limits, as the brief: z0 in [0.2, 5] m, dz0 in [-1, 0.5] m/s.
fn limits() -> impl Strategy<Value = (f64, f64, f64)> {
    (-3.0..-0.05f64, 0.05..3.0f64, 0.1..2.0f64)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn bang_bang_lands_from_moving_starts(z0 in 0.2..5.0f64, dz0 in -1.0..0.5f64,
                                          (dec, acc, _) in limits()) {
        check(&AnyLaw::BangBang(BangBang { bounds: Bounds { dec, acc } }), z0, dz0);
    }

    #[test]
    fn bang_zero_bang_lands_from_moving_starts(z0 in 0.2..5.0f64, dz0 in -1.0..0.5f64,
                                               (dec, acc, vmax) in limits()) {
        let law = BangZeroBang { bounds: Bounds { dec, acc }, vmax };
        check(&AnyLaw::BangZeroBang(law), z0, dz0);
    }

    /// Deterministic: the same start gives bit-identical traces.
    #[test]
    fn laws_are_deterministic(z0 in 0.2..5.0f64, dz0 in -1.0..0.5f64) {
        let law = AnyLaw::BangZeroBang(table1_bzb());
        let a = simulate(&law, z0, dz0, 200_000);
        let b = simulate(&law, z0, dz0, 200_000);
        prop_assert_eq!(a.ticks.len(), b.ticks.len());
        for (x, y) in a.ticks.iter().zip(&b.ticks) {
            prop_assert_eq!(x.0.to_bits(), y.0.to_bits());
            prop_assert_eq!(x.1.to_bits(), y.1.to_bits());
            prop_assert_eq!(x.2.to_bits(), y.2.to_bits());
        }
    }
}
