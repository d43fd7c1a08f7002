//! Helpers of the library tests: a 50 Hz setpoint stream, arming and OFFBOARD as the link does.
#![allow(dead_code, clippy::unwrap_used)]

pub mod peers;

use mavlink::dialects::common::{
    MavCmd, MavFrame, MavResult, PositionTargetTypemask, SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use perch_arena::{main_mode, Arena, ArenaConfig, Px4Mavlink};

pub const ARM: MavCmd = MavCmd::MAV_CMD_COMPONENT_ARM_DISARM;
pub const SET_MODE: MavCmd = MavCmd::MAV_CMD_DO_SET_MODE;

pub fn params(p1: f32, p2: f32) -> [f32; 7] {
    [p1, p2, 0.0, 0.0, 0.0, 0.0, 0.0]
}

pub fn setpoint(
    system: u8,
    pos: [f64; 3],
    vel: [f64; 3],
    acc: [f64; 3],
    mask: u16,
) -> SET_POSITION_TARGET_LOCAL_NED_DATA {
    SET_POSITION_TARGET_LOCAL_NED_DATA {
        time_boot_ms: 0,
        x: pos[0] as f32,
        y: pos[1] as f32,
        z: pos[2] as f32,
        vx: vel[0] as f32,
        vy: vel[1] as f32,
        vz: vel[2] as f32,
        afx: acc[0] as f32,
        afy: acc[1] as f32,
        afz: acc[2] as f32,
        yaw: 0.0,
        yaw_rate: 0.0,
        type_mask: PositionTargetTypemask::from_bits_truncate(mask),
        target_system: system,
        target_component: 1,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
    }
}

pub fn pos_sp(system: u8, pos: [f64; 3]) -> SET_POSITION_TARGET_LOCAL_NED_DATA {
    setpoint(system, pos, [0.0; 3], [0.0; 3], 2552)
}

/// An ideal arena (no noise, no network) with vision looped back 5 ms late.
pub fn ideal_arena(seed: u64) -> Arena {
    let mut a = Arena::new(ArenaConfig::default().ideal(), seed).unwrap();
    a.set_vision_loopback(Some(5_000_000));
    a.run_for(0.3);
    a
}

/// Streams `sp(t)` to vehicle `i` at 50 Hz for `secs`, calling `each` after every 1 ms step.
pub fn stream(
    a: &mut Arena,
    i: usize,
    secs: f64,
    mut sp: impl FnMut(f64) -> SET_POSITION_TARGET_LOCAL_NED_DATA,
    mut each: impl FnMut(&Arena, f64),
) {
    let start = a.sim_ns();
    let end = start + (secs * 1e9) as u64;
    let mut next_sp = start;
    while a.sim_ns() < end {
        let t = (a.sim_ns() - start) as f64 * 1e-9;
        if a.sim_ns() >= next_sp {
            let m = sp(t);
            a.px4(i).set_position_target(&m).unwrap();
            next_sp += 20_000_000;
        }
        a.step();
        each(a, t);
    }
}

/// Streams a hold at the vehicle's position for 1 s, switches to OFFBOARD and arms.
pub fn offboard_and_arm(a: &mut Arena, i: usize) {
    let sys = a.px4(i).system_id;
    let p = a.bodies()[i].p;
    stream(a, i, 1.0, |_| pos_sp(sys, [p.x, p.y, p.z]), |_, _| {});
    assert_eq!(
        a.px4(i)
            .command_long(SET_MODE, params(1.0, main_mode::OFFBOARD as f32)),
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert_eq!(
        a.px4(i).command_long(ARM, params(1.0, 0.0)),
        MavResult::MAV_RESULT_ACCEPTED
    );
}

/// Step-response figures of `y` (samples at `dt`) from `y0` to `y1`.
#[derive(Debug, Clone, Copy)]
pub struct StepFigures {
    pub rise_s: f64,
    pub overshoot_pct: f64,
    pub settle_s: f64,
}

pub fn step_figures(y: &[f64], dt: f64, y0: f64, y1: f64, band: f64) -> StepFigures {
    let d = y1 - y0;
    let frac = |v: f64| (v - y0) / d;
    let t10 = y.iter().position(|v| frac(*v) >= 0.1).unwrap_or(y.len()) as f64 * dt;
    let t90 = y.iter().position(|v| frac(*v) >= 0.9).unwrap_or(y.len()) as f64 * dt;
    let peak = y.iter().map(|v| frac(*v)).fold(f64::MIN, f64::max);
    let last_out = y
        .iter()
        .rposition(|v| (v - y1).abs() > band * d.abs())
        .map_or(0, |k| k + 1);
    StepFigures {
        rise_s: t90 - t10,
        overshoot_pct: (peak - 1.0).max(0.0) * 100.0,
        settle_s: last_out as f64 * dt,
    }
}

/// Streams to both vehicles at 50 Hz: `sp(i, t)` gives vehicle `i`'s setpoint.
pub fn stream2(
    a: &mut Arena,
    secs: f64,
    mut sp: impl FnMut(usize, f64) -> SET_POSITION_TARGET_LOCAL_NED_DATA,
    mut each: impl FnMut(&Arena, f64),
) {
    let start = a.sim_ns();
    let end = start + (secs * 1e9) as u64;
    let mut next_sp = start;
    while a.sim_ns() < end {
        let t = (a.sim_ns() - start) as f64 * 1e-9;
        if a.sim_ns() >= next_sp {
            for i in 0..2 {
                let m = sp(i, t);
                a.px4(i).set_position_target(&m).unwrap();
            }
            next_sp += 20_000_000;
        }
        a.step();
        each(a, t);
    }
}

/// Both vehicles in OFFBOARD and armed, the carrier hovering at D = -1.5 and the follower
/// `above` metres over its platform's centre (z_r = contact_z_r + above), after `settle` s.
pub fn stack(a: &mut Arena, above: f64, settle: f64) {
    let hold = |a: &Arena, i: usize| {
        let p = a.bodies()[i].p;
        [p.x, p.y, p.z]
    };
    let h = [hold(a, 0), hold(a, 1)];
    stream2(a, 1.0, |i, _| pos_sp(i as u8 + 1, h[i]), |_, _| {});
    for i in 0..2 {
        assert_eq!(
            a.px4(i)
                .command_long(SET_MODE, params(1.0, main_mode::OFFBOARD as f32)),
            MavResult::MAV_RESULT_ACCEPTED
        );
        assert_eq!(
            a.px4(i).command_long(ARM, params(1.0, 0.0)),
            MavResult::MAV_RESULT_ACCEPTED
        );
    }
    let zc = a.contact_z_r();
    // the follower climbs first, then moves over the carrier, then the carrier climbs
    let ft = [0.0, 0.0, -1.5];
    let ff = [0.0, 0.0, -1.5 - zc - above];
    stream2(
        a,
        4.0,
        |i, _| {
            if i == 0 {
                pos_sp(1, h[0])
            } else {
                pos_sp(2, [h[1][0], h[1][1], -2.5])
            }
        },
        |_, _| {},
    );
    stream2(
        a,
        5.0,
        |i, _| {
            if i == 0 {
                pos_sp(1, h[0])
            } else {
                pos_sp(2, [0.0, 0.0, -2.5])
            }
        },
        |_, _| {},
    );
    stream2(
        a,
        settle,
        |i, _| if i == 0 { pos_sp(1, ft) } else { pos_sp(2, ff) },
        |_, _| {},
    );
}
