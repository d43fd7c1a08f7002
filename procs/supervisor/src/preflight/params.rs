//! The PX4 parameter rules: the value perch needs of each of the link's
//! [`PREFLIGHT_PARAMS`](perch_ipc::PREFLIGHT_PARAMS) and why. From what the processes publish
//! where one applies (MAV_SYS_ID = the link's system id; MPC_Z_VEL_MAX_DN >= the largest descent
//! speed of guidance's laws, MPC_Z_VEL_MAX_UP and MPC_XY_VEL_MAX >= positioning's speeds;
//! EKF2_EV_DELAY within `ev_delay_tolerance_ms` of the measured vision delay), otherwise PX4
//! v1.14's documented meanings.

use super::checklist::Status;
use super::expected::Expected;

/// The reason of a rule that needs guidance's facts when it published none.
const NO_FACTS: &str = "not checked: guidance published no facts";

/// The needed value of one parameter: (status, what perch needs, why).
pub fn check_param(
    exp: &Expected,
    vehicle: usize,
    name: &str,
    v: f64,
    measured_delay_ms: Option<f64>,
) -> (Status, String, String) {
    use Status::*;
    let bit = |b: i64| (v as i64) & b != 0;
    let guidance = exp.guidance.as_ref().ok();
    let no_facts = || (Skip, "-".to_string(), NO_FACTS.to_string());
    match name {
        "MAV_SYS_ID" => match exp.system_ids[vehicle] {
            Some(id) if v.round() as i64 == i64::from(id) => (Pass, format!("{id}"), "the link's system_id".into()),
            Some(id) => (
                Fail,
                format!("{id}"),
                format!("[[link.vehicle]] system_id = {id}: set MAV_SYS_ID = {id} and reboot, or change system_id"),
            ),
            None => (Warn, "-".into(), "no [[link.vehicle]] for this vehicle".into()),
        },
        "EKF2_EV_CTRL" => {
            if !(bit(1) && bit(2)) {
                let missing = match (bit(1), bit(2)) {
                    (false, false) => "horizontal (1) and vertical (2) position are",
                    (false, true) => "horizontal position (1) is",
                    _ => "vertical position (2) is",
                };
                (Fail, "bits 1+2 (+8) = 11 or 15".into(),
                 format!("vision's {missing} not fused, so PX4's position is not mocap's: set EKF2_EV_CTRL = 15 (11 without velocity)"))
            } else if !bit(8) {
                (Warn, "bit 8 (yaw) too".into(),
                 "without vision yaw PX4 takes the heading from the magnetometer, disturbed indoors: add bit 8".into())
            } else {
                (Pass, "bits 1+2+8".into(), "EKF2 fuses vision position and yaw".into())
            }
        }
        "EKF2_HGT_REF" => {
            if v.round() as i64 == 3 {
                (Pass, "3 (vision)".into(), "the height from mocap".into())
            } else {
                (Warn, "3 (vision)".into(),
                 "a baro height drifts and is pushed by the follower's downwash near the carrier: set EKF2_HGT_REF = 3".into())
            }
        }
        "EKF2_EV_DELAY" => match measured_delay_ms {
            Some(m) if (v - m).abs() <= exp.cfg.ev_delay_tolerance_ms => (Pass, format!("~{m:.0} ms (measured)"), "the vision delay EKF2 compensates".into()),
            Some(m) => (Warn, format!("~{m:.0} ms (measured)"),
                         format!("EKF2 fuses vision as taken EKF2_EV_DELAY earlier; measured {m:.0} ms (Motive's latency + the link): set EKF2_EV_DELAY = {:.0}", m.round())),
            None if (0.0..=50.0).contains(&v) => (Pass, "0-50 ms".into(), "no delay measured; a plausible value".into()),
            None => (Warn, "0-50 ms".into(), "Motive + Wi-Fi is a few ms: a large EKF2_EV_DELAY fuses vision against an old estimate".into()),
        },
        "COM_OF_LOSS_T" => {
            if v > 1.0 {
                (Fail, "0.2-1.0 s".into(),
                 "PX4 flies the last setpoint (feed-forward included) until COM_OF_LOSS_T: at 1 m/s over the carrier that is 1 m per second: set COM_OF_LOSS_T <= 1.0 (0.5)".into())
            } else if v < 0.2 {
                (Warn, "0.2-1.0 s".into(), "shorter than a Wi-Fi stall: spurious offboard-loss failsafes mid-landing".into())
            } else {
                (Pass, "0.2-1.0 s".into(), "offboard loss detected quickly".into())
            }
        }
        "COM_OBL_RC_ACT" => match v as i64 {
            0 | 4 | 5 => (Pass, "0 Position, 4 Land or 5 Hold".into(), "on offboard loss the vehicle holds or lands where it is".into()),
            1 | 2 => (Fail, "0, 4 or 5".into(), "Altitude/Manual hold no position: the follower drifts over the carrier: set COM_OBL_RC_ACT = 5 (Hold)".into()),
            3 => (Fail, "0, 4 or 5".into(), "Return climbs and flies home across the other vehicle: set COM_OBL_RC_ACT = 5 (Hold)".into()),
            _ => (Fail, "0, 4 or 5".into(), "Terminate/Disarm drop the vehicle (onto the carrier): set COM_OBL_RC_ACT = 5 (Hold)".into()),
        },
        "COM_RC_IN_MODE" => match v as i64 {
            4 => (Pass, "4 (no sticks) or RC with a pilot".into(), "offboard without a transmitter (PX4 docs); abort/stop come from perch".into()),
            0 | 2 | 3 => (Warn, "4, or an RC in a safety pilot's hands".into(),
                          "PX4 refuses to arm and fails safe without the transmitter: keep it on and held, with COM_RCL_EXCEPT bit 4 (offboard), or set COM_RC_IN_MODE = 4".into()),
            1 => (Fail, "4 (or 0 with an RC)".into(), "1 = MAVLink joystick only: perch sends no MANUAL_CONTROL, PX4 refuses to arm (no manual control input): set COM_RC_IN_MODE = 4".into()),
            _ => (Fail, "4".into(), "not a COM_RC_IN_MODE value: set 4".into()),
        },
        "COM_DISARM_LAND" => {
            if v > 0.0 && v <= 5.0 {
                (Pass, "0-5 s".into(), "PX4 disarms on the platform if the link's disarm is lost".into())
            } else {
                (Warn, "0-5 s".into(), "auto-disarm after landing off or slow: a follower whose disarm is lost keeps its motors spinning on the platform: set 2".into())
            }
        }
        "COM_DISARM_PRFLT" => {
            if v <= 0.0 || v >= 5.0 {
                (Pass, ">= 5 s (or off)".into(), "positioning takes off after arming".into())
            } else {
                (Warn, ">= 5 s".into(), "PX4 may disarm a vehicle waiting for its take-off: set 10".into())
            }
        }
        "MPC_Z_VEL_MAX_DN" => {
            let Some(g) = guidance else { return no_facts() };
            let need = g.descent_mps;
            if v >= need {
                (Pass, format!(">= {need:.2} m/s"), "the laws' largest descent speed".into())
            } else {
                (Fail, format!(">= {need:.2} m/s"),
                 format!("PX4 clamps the descent to {v:.2} m/s: the follower lags the reference and the switching curve no longer holds: set MPC_Z_VEL_MAX_DN >= {need:.2} (or lower the laws' vmax)"))
            }
        }
        "MPC_Z_VEL_MAX_UP" => {
            let Some(g) = guidance else { return no_facts() };
            let need = g.climb_mps;
            if v >= need {
                (Pass, format!(">= {need:.2} m/s"), "positioning's climb and the abort".into())
            } else {
                (Fail, format!(">= {need:.2} m/s"), format!("PX4 clamps climbs below positioning's {need:.2} m/s: an abort climbs slower than planned"))
            }
        }
        "MPC_XY_VEL_MAX" => {
            let Some(g) = guidance else { return no_facts() };
            let need = g.horizontal_mps;
            if v >= need {
                (Pass, format!(">= {need:.2} m/s"), "positioning's horizontal speed".into())
            } else {
                (Fail, format!(">= {need:.2} m/s"), format!("PX4 clamps horizontal moves below positioning's {need:.2} m/s"))
            }
        }
        "MPC_LAND_SPEED" => {
            if v > 0.0 && v <= 1.0 {
                (Pass, "<= 1.0 m/s".into(), "a failsafe landing is gentle".into())
            } else {
                (Warn, "<= 1.0 m/s".into(), "a failsafe AUTO.LAND descends at this speed, maybe onto the carrier: set 0.7".into())
            }
        }
        _ => (Warn, "-".into(), "not checked".into()),
    }
}
