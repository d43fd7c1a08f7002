//! scratch probe (not committed)
#![allow(clippy::unwrap_used)]
use perch_flight::{safety_config, Flight};
use perch_ipc::{Law, Phase, SafetyState};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let n: u64 = args.get(1).map(|s| s.parse().unwrap()).unwrap_or(3);
    let masks: Vec<u16> = args.get(2).map(|s| s.split(',').map(|m| m.parse().unwrap()).collect()).unwrap_or(vec![2552, 2048]);
    let laws: Vec<Law> = args.get(3).map(|s| s.split(',').map(|m| m.parse().unwrap()).collect()).unwrap_or(vec![Law::BangBang, Law::BangZeroBang, Law::JerkLimited]);
    let verbose = std::env::var("V").is_ok();
    for &law in &laws {
        for &mask in &masks {
            let mut tl = vec![]; let mut sp = vec![];
            for seed in 1..=n {
                let mut f = Flight::new(seed, Some(&safety_config(0.17))).unwrap();
                let mut gc = f.g.config().clone();
                gc.type_mask = mask;
                gc.jerk_limited.type_mask = mask;
                if let Ok(v) = std::env::var("VC") { gc.terminal.closing_speed_mps = v.parse().unwrap(); }
                if let Ok(v) = std::env::var("CAP") { gc.terminal.capture_height_m = v.parse().unwrap(); } if let Ok(v) = std::env::var("CA") { gc.terminal.closing_accel_mps2 = v.parse().unwrap(); } if let Ok(v) = std::env::var("GE") { gc.terminal.ground_effect_gain = v.parse().unwrap(); }
                f.g = perch_guidance::Guidance::new(&gc);
                f.to_ready(law).unwrap();
                let t0 = f.land(law).unwrap();
                let mut max_htf: f64 = 0.0;
                let mut holds = 0;
                let mut was_hold = false;
                let mut ref_td: Option<f64> = None;
                let mut gd_td: Option<f64> = None;
                let mut k = 0;
                while f.t() - t0 < 40.0 {
                    f.tick();
                    k += 1;
                    max_htf = max_htf.max(f.true_h_tf());
                    let h = f.verdict().is_some_and(|v| v.state == SafetyState::Hold as u8);
                    if h && !was_hold { holds += 1; }
                    was_hold = h;
                    if ref_td.is_none() && f.g.reference().landed { ref_td = Some(f.t() - t0); }
                    if gd_td.is_none() && f.g.phase() == Phase::Touchdown { gd_td = Some(f.t() - t0); }
                    if verbose && k % 2 == 0 && f.t() - t0 > 2.9 && gd_td.is_none() {
                        let fr = f.frame().unwrap();
                        { let b = f.arena.truth().bodies; println!("  t {:.2} vt {:.3} vf {:.3} truth z {:.4} dz {:.3} ref {:.3} dref {:.3} phase {} ", f.t()-t0, b[0].velocity[2], b[1].velocity[2], f.true_z_r(), b[0].velocity[2]-b[1].velocity[2], f.g.reference().z_r, f.g.reference().dz_r, f.g.phase()); }
                        let _ = fr;
                    }
                    let tr = f.arena.truth();
                    if tr.touchdown_sim_ns != 0 && gd_td.is_some() { break; }
                    if matches!(f.g.phase(), Phase::Landed | Phase::Abort) { break; }
                }
                let tr = f.arena.truth();
                let rep = f.g.last_report().copied();
                let ttd = tr.touchdown_sim_ns as f64 * 1e-9 - t0;
                println!(
                    "{law:>15} {mask} seed {seed}: {} truth_td {:.2} dz {:.3} off {:.3} | ref_td {:.2} det {:.2} wait {:?} holds {holds} max_htf {:.3} dz_mocap {:.3}",
                    f.g.phase(), ttd, tr.touchdown_dz_r, tr.touchdown_offset_m,
                    ref_td.unwrap_or(-1.0), gd_td.unwrap_or(-1.0), rep.and_then(|r| r.contact_wait_s).map(|w| (w*100.0).round()/100.0), max_htf,
                    rep.map_or(0.0, |r| r.touchdown_dz_r_mocap),
                );
                if let Some(r) = rep { tl.push(r.t_land_s); sp.push(tr.touchdown_dz_r.abs()); }
            }
            tl.sort_by(|a,b| a.partial_cmp(b).unwrap()); sp.sort_by(|a,b| a.partial_cmp(b).unwrap());
            if !tl.is_empty() { println!("== {law} {mask}: t_l p50 {:.2} max {:.2} | |dz| p50 {:.3} max {:.3}", tl[tl.len()/2], tl[tl.len()-1], sp[sp.len()/2], sp[sp.len()-1]); }
        }
    }
}
