//! The jerk-limited law: lands from random states and limits, never below the platform, within
//! its jerk/acceleration/speed bounds on every tick, no chattering, close to a brute-force
//! time-optimal search, and bit-identical on replay.
#![allow(clippy::float_cmp)]

use perch_guidance::{JerkLimited, JerkLimits, Law, RefState};
use proptest::prelude::*;

const DT: f64 = 0.01;
/// Tolerance on the bounds (rounding of the exact profile evaluation).
const TOL: f64 = 1e-9;

fn law(jerk: f64, acc_down: f64, acc_up: f64, vmax: f64, touchdown_speed: f64) -> JerkLimited {
    JerkLimited {
        limits: JerkLimits {
            jerk,
            acc_down,
            acc_up,
            vmax,
            touchdown_speed,
        },
    }
}

fn defaults() -> JerkLimited {
    law(2.0, 1.0, 1.0, 0.8, 0.03)
}

struct Trace {
    ticks: Vec<RefState>,
    landed_after: Option<usize>,
    touchdown_dz: f64,
}

fn simulate(l: &JerkLimited, z0: f64, dz0: f64, max: usize) -> Trace {
    let mut s = RefState::initial(z0, dz0);
    let mut ticks = Vec::new();
    for k in 1..=max {
        Law::step(l, &mut s, DT);
        ticks.push(s);
        if s.landed {
            return Trace {
                ticks,
                landed_after: Some(k),
                touchdown_dz: s.touchdown_dz_r,
            };
        }
    }
    Trace {
        ticks,
        landed_after: None,
        touchdown_dz: 0.0,
    }
}

/// Checks the bounds of every tick; returns the landing time.
fn check(l: &JerkLimited, z0: f64, dz0: f64) -> f64 {
    let m = l.limits;
    let t = simulate(l, z0, dz0, 100_000);
    let k = t
        .landed_after
        .unwrap_or_else(|| panic!("{m:?} from ({z0}, {dz0}) did not land"));
    let mut prev = RefState::initial(z0, dz0);
    let mut inside = dz0 >= -m.vmax;
    let mut sign_changes = 0;
    let mut last_sign = 0i8;
    for (i, s) in t.ticks.iter().enumerate() {
        assert!(s.z_r >= 0.0, "tick {i}: z_r^o = {} < 0", s.z_r);
        assert!(
            s.u >= -m.acc_down - TOL && s.u <= m.acc_up + TOL,
            "tick {i}: u = {}",
            s.u
        );
        if !s.landed {
            assert!(
                (s.u - prev.u).abs() <= m.jerk * DT + TOL,
                "tick {i}: jerk {} over {}",
                (s.u - prev.u) / DT,
                m.jerk
            );
            assert!(s.jerk.abs() <= m.jerk + TOL);
            if s.dz_r >= -m.vmax - TOL {
                inside = true;
            } else {
                assert!(!inside, "tick {i}: dz = {} beyond vmax {}", s.dz_r, m.vmax);
            }
            let sg = (s.jerk > 1e-6) as i8 - (s.jerk < -1e-6) as i8;
            if sg != 0 && sg != last_sign {
                sign_changes += 1;
                last_sign = sg;
            }
        }
        prev = *s;
    }
    // a 7-phase profile changes the sign of its jerk at most 3 times (+ - + or - + -, twice
    // more when braking from a start beyond vmax): chattering would show many more
    assert!(
        sign_changes <= 5,
        "{sign_changes} jerk sign changes: chattering"
    );
    assert!(t.touchdown_dz <= 0.0);
    k as f64 * DT
}

/// Brute force: the time-optimal landing on a lattice (jerk in {-J, 0, J} per step `h`, Euler
/// integration), by breadth-first search over every reachable (a, v, z). The problem is made
/// lattice-exact: acc, vmax, touchdown speed and z0 are integer multiples of J h, J h^2, J h^3.
fn brute_force(ka_down: i32, ka_up: i32, kv: i32, kf: i32, kz: i64, kv0: i32) -> Option<usize> {
    let (amin, amax) = (-ka_down, ka_up);
    let vmin = -kv;
    let vmax_u = kv0.max(0) + 1;
    let zmax = kz + (kv0.max(0) as i64 + 1).pow(2) * 2 + 4;
    let na = (amax - amin + 1) as usize;
    let nv = (vmax_u - vmin + 1) as usize;
    let nz = (zmax + 1) as usize;
    let idx =
        |a: i32, v: i32, z: i64| (a - amin) as usize + na * ((v - vmin) as usize + nv * z as usize);
    let mut seen = vec![false; na * nv * nz];
    let mut front = vec![(0i32, kv0, kz)];
    seen[idx(0, kv0, kz)] = true;
    for step in 1..20_000 {
        let mut next = Vec::new();
        for &(a, v, z) in &front {
            for s in -1..=1 {
                let a1 = a + s;
                if a1 < amin || a1 > amax {
                    continue;
                }
                let v1 = v + a1;
                if v1 < vmin || v1 > vmax_u {
                    continue;
                }
                let z1 = z + v1 as i64;
                if z1 < 0 || z1 > zmax {
                    continue;
                }
                if z1 == 0 && a1 == 0 && v1 == -kf {
                    return Some(step);
                }
                let i = idx(a1, v1, z1);
                if !seen[i] {
                    seen[i] = true;
                    next.push((a1, v1, z1));
                }
            }
        }
        if next.is_empty() {
            return None;
        }
        front = next;
    }
    None
}

#[test]
fn from_1_5_m_with_the_defaults() {
    let l = defaults();
    let t = simulate(&l, 1.5, 0.0, 10_000);
    let k = t.landed_after.expect("lands");
    let peak = t.ticks.iter().map(|s| s.dz_r).fold(0.0, f64::min);
    println!(
        "jerk-limited, defaults (J 2, acc_down 1, acc_up 1, vmax 0.8, touchdown 0.03) from 1.5 m: \
         t_l - t_0 = {:.2} s, dz_r^o at touchdown {:.4} m/s, peak closing speed {:.3} m/s",
        k as f64 * DT,
        t.touchdown_dz,
        peak
    );
    check(&l, 1.5, 0.0);
    assert!(k as f64 * DT < 3.5, "well under 4 s");
    assert!((t.touchdown_dz + 0.03).abs() < 1e-6, "{}", t.touchdown_dz);
}

#[test]
fn hold_stops_without_a_jump_and_resumes() {
    let l = defaults();
    let mut s = RefState::initial(1.5, 0.0);
    for _ in 0..120 {
        Law::step(&l, &mut s, DT);
    }
    assert!(s.dz_r < -0.3);
    let mut prev = s;
    let mut n = 0;
    while s.dz_r != 0.0 || s.u != 0.0 {
        Law::hold(&l, &mut s, DT);
        assert!((s.u - prev.u).abs() <= 2.0 * DT + TOL);
        assert!(s.z_r > 0.0);
        prev = s;
        n += 1;
        assert!(n < 1000);
    }
    let z = s.z_r;
    for _ in 0..50 {
        Law::hold(&l, &mut s, DT);
        assert_eq!((s.z_r, s.dz_r, s.u), (z, 0.0, 0.0));
    }
    while !s.landed {
        Law::step(&l, &mut s, DT);
        n += 1;
        assert!(n < 10_000);
    }
    assert!((s.touchdown_dz_r + 0.03).abs() < 1e-6);
}

#[test]
fn against_the_brute_force_by_hand() {
    for &(h, jerk, ka_d, ka_u, kv, kf, kz, kv0) in &[
        (0.05, 2.0, 10, 10, 160, 6, 6000i64, 0),
        (0.05, 2.0, 4, 8, 60, 3, 3000, -20),
        (0.04, 5.0, 5, 5, 100, 2, 5000, 10),
    ] {
        compare(h, jerk, ka_d, ka_u, kv, kf, kz, kv0);
    }
}

/// Runs both and checks the law's time against the lattice optimum: the law (exact, 10 ms
/// ticks) must not be slower than the brute force by more than 3 lattice steps + 1 tick
/// (Euler's lattice and the exact cubic differ by O(h)), nor faster by more than that.
#[allow(clippy::too_many_arguments)]
fn compare(h: f64, jerk: f64, ka_d: i32, ka_u: i32, kv: i32, kf: i32, kz: i64, kv0: i32) {
    let (ua, uv, uz) = (jerk * h, jerk * h * h, jerk * h * h * h);
    let l = law(
        jerk,
        ka_d as f64 * ua,
        ka_u as f64 * ua,
        kv as f64 * uv,
        kf as f64 * uv,
    );
    let (z0, v0) = (kz as f64 * uz, kv0 as f64 * uv);
    let t = check(&l, z0, v0);
    let Some(n) = brute_force(ka_d, ka_u, kv, kf, kz, kv0) else {
        return; // no lattice path (a start the lattice cannot stop in time)
    };
    let tb = n as f64 * h;
    println!(
        "{:?} from ({z0:.3}, {v0:.3}): law {t:.3} s, brute force {tb:.3} s",
        l.limits
    );
    assert!(t <= tb + 3.0 * h + DT, "law {t} s vs brute force {tb} s");
    assert!(t >= tb - 3.0 * h - DT, "law {t} s vs brute force {tb} s");
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn lands_within_bounds_from_random_states(
        z0 in 0.05..5.0f64, dz0 in -1.5..0.8f64, jerk in 0.5..20.0f64,
        acc_down in 0.2..4.0f64, acc_up in 0.2..4.0f64, vmax in 0.2..2.0f64, td in 0.0..0.1f64,
    ) {
        let l = law(jerk, acc_down, acc_up, vmax, td.min(vmax * 0.5));
        check(&l, z0, dz0);
    }

    #[test]
    fn bit_identical_replay(z0 in 0.05..5.0f64, dz0 in -1.0..0.5f64) {
        let l = defaults();
        let a = simulate(&l, z0, dz0, 100_000);
        let b = simulate(&l, z0, dz0, 100_000);
        prop_assert_eq!(a.ticks.len(), b.ticks.len());
        for (x, y) in a.ticks.iter().zip(&b.ticks) {
            prop_assert_eq!(
                (x.z_r.to_bits(), x.dz_r.to_bits(), x.u.to_bits(), x.jerk.to_bits()),
                (y.z_r.to_bits(), y.dz_r.to_bits(), y.u.to_bits(), y.jerk.to_bits())
            );
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn within_margin_of_the_brute_force(
        ka_d in 3..12i32, ka_u in 3..12i32, kv in 20..120i32, kf in 1..5i32,
        kz in 500..5000i64, kv0 in -15..10i32,
    ) {
        compare(0.05, 2.0, ka_d, ka_u, kv, kf, kz, kv0);
    }
}

/// A regression: braking from beyond vmax with room to spare chattered between two plans before
/// the delayed brake (`JerkLimited::plan`'s docs).
#[test]
fn braking_with_room_to_spare_does_not_chatter() {
    let l = law(1.352904011787478, 0.2, 3.3579360058345067, 0.2, 0.0);
    check(&l, 0.6695627641186049, -0.7830393154902907);
}
