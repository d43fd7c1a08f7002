//! Whether PX4 fuses the vision poses: the vehicle's own estimate (LOCAL_POSITION_NED, from
//! `link/preflight`) against mocap's frames.

use super::checklist::{item, Item, Status, NAMES};
use super::expected::Expected;
use super::motion::dist;
use super::watch::Observed;

/// Vision fused: each LOCAL_POSITION_NED the link reported in the window against the mocap
/// frame received nearest to it; the largest distance must be under `vision_tolerance_m`.
pub(super) fn vision_item(exp: &Expected, obs: &Observed, i: usize, out: &mut Vec<Item>) {
    let name = NAMES[i];
    // the distinct LOCAL_POSITION_NED samples of the window
    let mut samples: Vec<(u64, [f64; 3])> = Vec::new();
    for r in &obs.reports {
        let v = r.vehicles[i];
        if v.local_position_ns != 0 && samples.last().is_none_or(|s| s.0 != v.local_position_ns) {
            samples.push((v.local_position_ns, v.local_position));
        }
    }
    let window_start = obs.frames.first().map_or(0, |f| f.receive_ns);
    samples.retain(|s| s.0 + 500_000_000 >= window_start);
    if samples.is_empty() {
        out.push(item(
            "vision",
            name,
            "fused",
            Status::Fail,
            format!("no LOCAL_POSITION_NED in {:.0} s", obs.seconds),
            "PX4 has no local position: vision is not fused (EKF2_EV_CTRL bits 1+2), the link \
             sends no vision for this body (is it tracked?), or PX4 does not stream \
             LOCAL_POSITION_NED",
        ));
        return;
    }
    let mut worst = 0.0f64;
    let mut worst_axis = [0.0f64; 3];
    let mut pairs = 0;
    for (t, p) in &samples {
        let near = obs
            .frames
            .iter()
            .filter(|f| f.bodies[i].is_valid())
            .min_by_key(|f| f.receive_ns.abs_diff(*t));
        if let Some(f) = near {
            if f.receive_ns.abs_diff(*t) > 200_000_000 {
                continue;
            }
            let m = f.bodies[i].position;
            let d = dist(*p, m);
            pairs += 1;
            if d > worst {
                worst = d;
                worst_axis = [p[0] - m[0], p[1] - m[1], p[2] - m[2]];
            }
        }
    }
    if pairs == 0 {
        out.push(item(
            "vision",
            name,
            "fused",
            Status::Fail,
            "no mocap frame beside PX4's positions",
            "the body is not tracked: see the motive items",
        ));
        return;
    }
    let tol = exp.cfg.vision_tolerance_m;
    let vertical = worst_axis[2].abs() > worst_axis[0].abs().max(worst_axis[1].abs());
    out.push(item(
        "vision",
        name,
        "fused",
        if worst <= tol { Status::Pass } else { Status::Fail },
        format!(
            "LOCAL_POSITION_NED within {worst:.3} m of mocap over {pairs} samples (bound {tol:.2} m; worst N/E/D {:+.3} {:+.3} {:+.3})",
            worst_axis[0], worst_axis[1], worst_axis[2]
        ),
        if vertical {
            "PX4's height is not mocap's: fuse vision height (EKF2_EV_CTRL bit 2, EKF2_HGT_REF = 3)"
        } else {
            "PX4's position is not mocap's: vision not fused or a frame mismatch (the link sends NED; check [mocap] up_axis and the body ids)"
        },
    ));
}
