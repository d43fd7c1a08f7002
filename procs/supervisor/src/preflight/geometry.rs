//! The geometry step: the configured contact against the follower resting on the platform.

use super::checklist::{item, Item, Status};
use super::expected::Expected;
use super::motion::{mean_speed, REST_SPEED_MPS};
use super::watch::Observed;
use perch_ipc::{BODY_FOLLOWER, BODY_TARGET};

/// The optional geometry step: with the follower resting on the carrier's platform, the z_r of
/// the origins against guidance's contact (`platform_height_m + gear_offset_m`).
pub(super) fn geometry_item(exp: &Expected, obs: &Observed, out: &mut Vec<Item>) {
    let both: Vec<_> = obs
        .frames
        .iter()
        .filter(|f| f.bodies[BODY_TARGET].is_valid() && f.bodies[BODY_FOLLOWER].is_valid())
        .collect();
    let Some(last) = both.last() else {
        out.push(item(
            "geometry",
            "follower",
            "on the platform",
            Status::Skip,
            "bodies not tracked",
            "",
        ));
        return;
    };
    let (t, f) = (last.bodies[BODY_TARGET], last.bodies[BODY_FOLLOWER]);
    let horiz =
        ((t.position[0] - f.position[0]).powi(2) + (t.position[1] - f.position[1]).powi(2)).sqrt();
    let z_r = t.position[2] - f.position[2];
    let still = [BODY_TARGET, BODY_FOLLOWER]
        .iter()
        .all(|&i| mean_speed(both.iter().map(|f| &f.bodies[i])) < REST_SPEED_MPS);
    if !(horiz < 0.3 && z_r > 0.0 && z_r < 0.6 && still) {
        out.push(item(
            "geometry",
            "follower",
            "on the platform",
            Status::Skip,
            format!("the follower is not resting on the platform ({horiz:.2} m aside, z_r {z_r:.2} m)"),
            "optional: set the follower on the carrier's platform and run again to check platform_height_m + gear_offset_m",
        ));
        return;
    }
    let mean = both
        .iter()
        .map(|f| f.bodies[BODY_TARGET].position[2] - f.bodies[BODY_FOLLOWER].position[2])
        .sum::<f64>()
        / both.len() as f64;
    let Ok(g) = &exp.guidance else {
        out.push(item(
            "geometry",
            "follower",
            "on the platform",
            Status::Skip,
            format!("z_r of the origins {mean:.3} m; not checked: guidance published no facts"),
            "see the facts items",
        ));
        return;
    };
    let contact = g.contact_z_r_m;
    let diff = mean - contact;
    out.push(item(
        "geometry",
        "follower",
        "on the platform",
        if diff.abs() <= exp.cfg.geometry_tolerance_m { Status::Pass } else { Status::Fail },
        format!("z_r of the origins {mean:.3} m, configured contact {:.3} m ({diff:+.3} m)", contact),
        format!(
            "set [guidance] platform_height_m + gear_offset_m (and [safety] contact_z_r_m) to the measured {mean:.3} m"
        ),
    ));
}
