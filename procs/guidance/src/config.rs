//! The `[guidance]` section of the launch file.

use crate::any_law::AnyLaw;
use crate::jerk::{JerkLimited, JerkLimits};
use crate::laws::{BangBang, BangZeroBang, Bounds};
use perch_common::{ConfigError, PipelineFile, RtConfig};
use perch_ipc::Law as WireLaw;
use serde::{Deserialize, Deserializer};
use std::path::PathBuf;

/// The most frames a contact streak may need (`touchdown.contact_frames`).
pub const CONTACT_FRAMES_MAX: usize = 64;

/// The section name in the launch file.
pub const SECTION: &str = "guidance";

/// `[guidance]`: every key has a default (Table 1 of the paper for the limits).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GuidanceConfig {
    /// `"bang-bang"` (eq. 11), `"bang-zero-bang"` (eqs. 13-16) or `"jerk-limited"`: the law of
    /// an autostart landing and of a Land request that names none.
    #[serde(deserialize_with = "de_law")]
    pub law: WireLaw,
    /// Integration period (the paper's dt), ms. Default 10 (100 Hz).
    pub period_ms: u64,
    /// A setpoint every this many ticks. Default 2 (50 Hz).
    pub setpoint_every: u64,
    /// With feed-forward (type_mask 2048) the follower's landing set-point is the reference
    /// this far ahead, ms (default 0; rounded to whole periods; at most 200): the delay from a
    /// set-point's computation to the follower's thrust (the 50 Hz set-point's age, the link,
    /// PX4's velocity loop and the motors, 30-70 ms in the arena) would otherwise bring a law's
    /// braking that much late. Bang-bang brakes at 2.5 m/s² in its last 0.2 s: 70 ms late, the
    /// follower met the deck at 0.2-0.45 m/s in one landing in eight.
    pub setpoint_lead_ms: u64,
    /// Start the landing from the first frame with both bodies valid, with no operator (for
    /// tests of the pipeline's plumbing and replays). Default false: a landing starts from
    /// phase ready on the operator's Land.
    pub autostart: bool,
    /// The target's hover set-point `(N_t^o, E_t^o, D_t^o)`, NED metres (eqs. 22-24).
    pub target_hover_ned: [f64; 3],
    /// MAVLink POSITION_TARGET_TYPEMASK of the landing setpoints of bang-bang and
    /// bang-zero-bang (2552 position only, as the paper flew; 2048 with velocity and
    /// acceleration feed-forward). Default 2552. The jerk-limited law has its own
    /// (`jerk_limited.type_mask`, 2048); every other phase sends 2048 (its feed-forward is the
    /// smooth ramp's, zero at rest).
    pub type_mask: u16,
    /// What the relative reference is relative to: `"measured"` (the target's measured position,
    /// low-pass filtered with `target_filter_s`, on all three axes) or `"setpoint"` (the paper:
    /// eq. 19 with the target's set-point `D_t^o`, eqs. 25-26 with its raw measured N, E).
    /// Default `"measured"`: the touchdown is relative to where the platform really is (a carrier
    /// pushed down by the follower's downwash, or hovering a few cm off its set-point, would
    /// otherwise leave the reference ending above or inside the platform).
    pub reference_target: ReferenceTarget,
    /// Time constant of the low-pass filter on the target's measured position, s. Default 0.2.
    pub target_filter_s: f64,
    /// While landing, the follower's N, E set-point leads the carrier's estimate by this many
    /// times the measured horizontal offset of the follower from it (default 0: the carrier's
    /// estimate, eqs. 25-26). PX4's horizontal position loop then acts as if its gain were
    /// `(1 + chase_gain) MPC_XY_P`: near the platform the follower's own turbulence (3 % of its
    /// weight at 0.2 s) drifts it 10-15 cm sideways in the last second under PX4's default 0.95,
    /// which the cone then holds. Keep `(1 + chase_gain) MPC_XY_P` within PX4's own range of
    /// MPC_XY_P (at most 2); at most 2.
    pub chase_gain: f64,
    /// Height of the landing platform's surface above the carrier's rigid-body origin, m
    /// (>= 0). Default 0 (the paper's point bodies): set it to the vehicles' geometry.
    pub platform_height_m: f64,
    /// Depth of the follower's landing gear below its rigid-body origin, m (>= 0). Default 0.
    /// `z_r` is measured gear to platform: `z_r = D_t - D_f - platform_height_m - gear_offset_m`.
    pub gear_offset_m: f64,
    /// An abort climbs the follower to this height above the platform, m. Default 1.5.
    pub abort_separation_m: f64,
    /// A guidance process that starts (a restart after a crash, a swap) publishes nothing for
    /// up to this long, ms, while it learns where the landing stands from safety's verdict, the
    /// vehicles' status and a frame, then takes over the landing its predecessor was flying
    /// (see [`crate::Guidance::take_over`]; not with `autostart`, which lands from the measured
    /// state anyway). Default 300 (verdicts come at the frame rate, the status at 10 Hz).
    pub take_over_wait_ms: u64,
    /// `[guidance.positioning]`.
    pub positioning: PositioningConfig,
    /// `[guidance.touchdown]`.
    pub touchdown: TouchdownConfig,
    /// `[guidance.terminal]`.
    pub terminal: TerminalConfig,
    /// `[guidance.wake]`.
    pub wake: WakeConfig,
    /// `[guidance.damping]`.
    pub damping: DampingConfig,
    /// `[guidance.carrier]`: the carrier's path (a hover by default, as the paper).
    pub carrier: crate::CarrierConfig,
    /// `[guidance.frame_lock]`: the loop locked in phase to the mocap frames.
    pub frame_lock: crate::FrameLockConfig,
    /// `[guidance.jerk_limited]`.
    pub jerk_limited: JerkLimitedConfig,
    /// Heading set-point of both vehicles, radians from north.
    pub yaw_rad: f64,
    /// Real-time settings.
    pub rt: RtConfig,
    /// `[guidance.bang_bang]`.
    pub bang_bang: BangBangConfig,
    /// `[guidance.bang_zero_bang]`.
    pub bang_zero_bang: BangZeroBangConfig,
}

/// `reference_target`: see [`GuidanceConfig::reference_target`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ReferenceTarget {
    /// The target's measured position, low-pass filtered.
    Measured,
    /// The target's set-point (eq. 19 as the paper).
    Setpoint,
}

/// `[guidance.positioning]`: take-off and positioning before a landing.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PositioningConfig {
    /// `z_r(t_0)`: the gap above the platform a landing starts from, m. Default 1.5 (the paper).
    pub z0_m: f64,
    /// Speed limit of the vertical set-point ramps, m/s. Default 0.5.
    pub climb_speed: f64,
    /// Speed limit of the horizontal set-point ramps, m/s. Default 0.5.
    pub horizontal_speed: f64,
    /// Acceleration limit of the ramps, m/s². Default 0.5.
    pub accel: f64,
    /// Ready: each vehicle within this of its set-point, m. Default 0.05.
    pub position_tolerance_m: f64,
    /// Ready: each vehicle slower than this, m/s. Default 0.05.
    pub speed_tolerance_mps: f64,
    /// Ready: both within tolerance for this long, s. Default 1.0.
    pub settle_s: f64,
    /// The follower leaves its climb for the move above the target once within this of the
    /// climb height, m. Default 0.15.
    pub leg_tolerance_m: f64,
}

impl Default for PositioningConfig {
    fn default() -> Self {
        Self {
            z0_m: 1.5,
            climb_speed: 0.5,
            horizontal_speed: 0.5,
            accel: 0.5,
            position_tolerance_m: 0.05,
            speed_tolerance_mps: 0.05,
            settle_s: 1.0,
            leg_tolerance_m: 0.15,
        }
    }
}

/// `[guidance.touchdown]`: contact detection and what follows.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TouchdownConfig {
    /// Contact: the measured gap `z_r` within this of 0, m. Default 0.03.
    pub contact_tolerance_m: f64,
    /// Contact: the filtered measured `|dz_r|` below this, m/s. Default 0.15. (Filtered:
    /// mocap's frame-to-frame rate carries the marker noise over 10 ms, 0.1-0.2 m/s with 0.5-1
    /// mm of noise, and would break every streak.)
    pub contact_speed_mps: f64,
    /// Contact: for this many consecutive frames. Default 5.
    pub contact_frames: u32,
    /// Contact: over those frames the measured gap's rate, fitted by least squares, is below
    /// this, m/s (default 0.04: three standard deviations of the fit with 1 mm of marker noise
    /// on each body over 10 frames at 100 Hz). A follower floating in the ground-effect cushion
    /// while its set-point goes on down is moving; one resting on the deck is not. (The spread
    /// of the gap would do the same with less noise rejection: with 1 mm of noise 10 frames
    /// spread ~4 mm, the speed of a slow float over them.)
    pub contact_still_mps: f64,
    /// After contact the follower's set-point goes this far below the platform (pressing down
    /// until it is disarmed), m. Default 0.4: PX4's land detector needs a descent commanded
    /// (velocity set-point > 0.3 m/s with MPC_Z_P = 1) that does not happen, or low thrust.
    pub press_m: f64,
    /// The press is reached on a ramp at this rate, m/s (default 0.15), so that a contact
    /// detected a little early never drives the follower into the platform.
    pub press_rate_mps: f64,
}

impl Default for TouchdownConfig {
    fn default() -> Self {
        Self {
            contact_tolerance_m: 0.03,
            contact_speed_mps: 0.15,
            contact_frames: 5,
            contact_still_mps: 0.04,
            press_m: 0.4,
            press_rate_mps: 0.15,
        }
    }
}

/// `[guidance.terminal]`: the last centimetres, for every law and both type masks.
///
/// The laws of the paper end with the reference at the contact point, `z_r^o = 0, dz_r^o = 0`
/// (eq. 3). A real follower is not there yet: PX4's position loop lags the reference, and in
/// the last centimetres the platform's ground effect adds thrust (about +11 % at contact for
/// ANT-R), so a set-point parked at the contact point leaves the follower floating above the
/// deck while the position error, and with it the descent PX4 commands, decays to nothing.
/// So once the reference reaches the deck (or, with `capture_height_m > 0`, once it is within
/// that height and no faster than the closing speed) the terminal phase flies a descent at a
/// definite speed. With feed-forward (type_mask 2048) the set-point restarts at the
/// follower's measured height (so PX4's position error, the few centimetres it lagged the
/// reference, no longer adds to the descent it commands) and goes down through the deck at
/// `closing_speed_mps`, reached from the measured descent rate at `closing_accel_mps2`, with
/// that velocity and acceleration as feed-forward. With position-only set-points (2552), where
/// PX4 lags the reference by a second or more, the set-point aims `closing_speed_mps /
/// px4_z_p` below the deck, so PX4's P position loop (MPC_Z_P) slows the follower towards the
/// closing speed at contact, and goes on down from there at the closing speed. In the
/// ground-effect cushion the follower slows; the set-point goes on, the position error grows
/// and with it the descent PX4 commands, until the follower is through. The set-point never
/// goes deeper than `max_depth_m` below the deck before contact; after contact the press of
/// `[guidance.touchdown]` continues from where it is.
///
/// If no contact is detected within `contact_timeout_s` of the set-point reaching the deck, the
/// landing is aborted (the follower climbs to `abort_separation_m`), logged as a warning and
/// counted (`contact_timeouts`): a follower that does not reach a deck it is being pressed
/// towards is not where guidance thinks it is (a wrong platform height, a carrier that
/// climbed), and a second try must start from a fresh positioning, which the operator asks for.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TerminalConfig {
    /// The terminal phase starts when the reference is within this height of the deck and no
    /// faster than the closing speed, m (default 0: when the reference reaches the deck).
    pub capture_height_m: f64,
    /// The speed at which the set-point goes on through the deck, m/s (default 0.1).
    pub closing_speed_mps: f64,
    /// The acceleration at which the set-point's speed changes to the closing speed, m/s²
    /// (default 0.5).
    pub closing_accel_mps2: f64,
    /// The set-point never goes deeper than this below the deck before contact, m (default 0.4:
    /// deep enough that PX4's land detector, which wants a commanded descent over 0.3 m/s that
    /// does not happen, sees a follower pressed on the deck even if mocap does not).
    pub max_depth_m: f64,
    /// The follower's PX4 vertical position gain MPC_Z_P, 1/s (default 1.0, PX4's default):
    /// with position-only set-points the terminal set-point leads the follower by
    /// `closing_speed_mps / px4_z_p`.
    pub px4_z_p: f64,
    /// With position-only set-points, the follower's PX4 vertical velocity gain
    /// MPC_Z_VEL_P_ACC, 1/s (default 0: off; PX4's default is 4): the ground-effect
    /// feed-forward is then flown as a position offset, the modelled lift over
    /// `px4_z_vel_p_acc * px4_z_p` below the terminal set-point and the press (what PX4's
    /// cascade turns into that downward acceleration). It shortens the wait in the cushion
    /// and lands harder: in `perch trials` bang-zero-bang's contact wait p95 went from 1.38 to
    /// 0.98 s and its touchdown speed p50 from 0.080 to 0.146 m/s (bang-bang's from 0.12 to
    /// 0.19), which is why the shipped file leaves it off.
    pub px4_z_vel_p_acc: f64,
    /// No contact within this long of the terminal set-point reaching the deck: abort, s
    /// (default 3.0).
    pub contact_timeout_s: f64,
    /// The follower's rotor radius, m, for the ground-effect feed-forward (default 0: off).
    ///
    /// Over the platform a rotor's thrust grows by Cheeseman and Bennett's ratio
    /// `1 / (1 - (R / 4h)^2)` at a rotor height `h` above the deck (+11 % at contact for
    /// ANT-R's 5-inch props 5 cm above its gear). PX4's velocity loop needs a speed error of
    /// that lift over MPC_Z_VEL_P_ACC (~0.27 m/s) to cancel it, so a follower asked to close
    /// at 0.1 m/s stalls in the cushion and then breaks through faster. With feed-forward
    /// (type_mask 2048) guidance adds `ground_effect_gain` of the lift the model predicts, `g
    /// (1 - 1/ratio)`, to the follower's downward acceleration feed-forward while it lands,
    /// from the measured gap. The model is a flat infinite surface; a real platform of finite
    /// size gives less, which is why the gain is below 1: what the model over-predicts would
    /// push the follower into the deck, what it under-predicts the closing ramp absorbs.
    pub ground_effect_rotor_radius_m: f64,
    /// The follower's rotor plane above the bottom of its gear, m (default 0.05).
    pub ground_effect_rotor_above_gear_m: f64,
    /// The fraction of the modelled lift fed forward (default 0.7, at most 1).
    pub ground_effect_gain: f64,
}

impl TerminalConfig {
    /// The ground-effect feed-forward at a measured gear-to-deck gap `gap`: the downward
    /// acceleration, m/s², that cancels `ground_effect_gain` of the modelled lift (0 when off,
    /// far from the deck, or with the gap unknown).
    pub fn ground_effect_ff(&self, gap: f64) -> f64 {
        let r = self.ground_effect_rotor_radius_m;
        if r <= 0.0 || !gap.is_finite() {
            return 0.0;
        }
        let h = gap.max(0.0) + self.ground_effect_rotor_above_gear_m;
        // the model's divergence below R/4 capped as the arena's (ratio 1.5)
        let k = (r / (4.0 * h)).min(0.577);
        let ratio = 1.0 / (1.0 - k * k);
        self.ground_effect_gain * 9.80665 * (1.0 - 1.0 / ratio)
    }
}

impl Default for TerminalConfig {
    fn default() -> Self {
        Self {
            capture_height_m: 0.0,
            closing_speed_mps: 0.1,
            closing_accel_mps2: 0.5,
            max_depth_m: 0.4,
            px4_z_p: 1.0,
            px4_z_vel_p_acc: 0.0,
            contact_timeout_s: 3.0,
            ground_effect_rotor_radius_m: 0.0,
            ground_effect_rotor_above_gear_m: 0.05,
            ground_effect_gain: 0.7,
        }
    }
}

/// `[guidance.damping]`: vertical velocity damping fed forward as acceleration, on both
/// vehicles, while the follower lands with feed-forward (type_mask 2048).
///
/// Near the platform both vehicles are shaken vertically by the follower's wake: its
/// turbulence on the follower and its unsteadiness on the platform, forces correlated over a
/// few tenths of a second. PX4's vertical velocity loop (MPC_Z_VEL_P_ACC, 4 /s by default)
/// rejects them only in proportion to its gain, so the relative speed at the first contact
/// scatters by some 0.05 m/s around the closing speed. Guidance adds to each vehicle's
/// acceleration feed-forward `-k (v_z - v_z^o)`, its measured vertical velocity (low-pass
/// filtered with `filter_s`) against its set-point's, which raises the vertical loop's gain by
/// `k` for those seconds. The measured velocity is mocap's (noise 0.3 mm per frame is ~0.04 m/s
/// raw at 100 Hz; ~0.01 m/s after a 30 ms filter) and reaches PX4 through the set-point's age
/// and the link: gains above PX4's own did no better in `perch trials`. The follower's is
/// applied over a hovering carrier only: over a carrier on its path (`[guidance.carrier]`) it
/// raised the cone's holds at 1 m/s along a line from 12 to 25 of 200 landings, the carrier's
/// alone lowered them. Off with `k = 0` (the default, and the paper's set-up).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DampingConfig {
    /// The follower's added vertical velocity gain while it lands, 1/s (default 0: off).
    pub follower_per_s: f64,
    /// The carrier's added vertical velocity gain while the follower lands on it, 1/s
    /// (default 0: off).
    pub carrier_per_s: f64,
    /// The time constant of the filter on the measured vertical velocities it acts on, s
    /// (default 0.03).
    pub filter_s: f64,
}

impl Default for DampingConfig {
    fn default() -> Self {
        Self {
            follower_per_s: 0.0,
            carrier_per_s: 0.0,
            filter_s: 0.03,
        }
    }
}

/// `[guidance.wake]`: the carrier's feed-forward against the follower's wake.
///
/// The follower's rotors blow down on the carrier's platform. A round jet leaving rotors of
/// total disc area `pi r^2` (one disc of radius `rotor_disc_radius_m = r_rotor sqrt(n)`) spreads
/// at `spread_deg`; the square platform of half-size `platform_half_m` at a distance `h` below
/// the rotor plane intercepts the fraction `1 - exp(-a^2 / b^2)` of its momentum flux, with `a`
/// the radius of a disc of the platform's area and `b = r / sqrt(2) + h tan(spread)` the jet's
/// radius (a Gaussian jet). The follower's lift, `follower_mass_kg (g + a_up)`, is that
/// momentum flux; the intercepted part pushes the carrier down. From the 1.5 m of the start
/// (about 40 % of ANT-R's weight on the platform) to contact (all of it) the push on CARRIER-1
/// grows by some 4.5 N, 16 % of its weight, in three seconds: faster than PX4's velocity
/// integrator follows, so without feed-forward the carrier sinks by a quarter of a metre under
/// the landing follower and rises back as it arrives, which is the relative speed at contact
/// that a follower tracking its set-points perfectly still has.
///
/// Guidance adds `gain` times the modelled push, over `carrier_mass_kg`, to the carrier's upward
/// acceleration feed-forward, from the measured geometry, in every phase: it grows smoothly as
/// the follower climbs over the carrier, and falls back as it leaves, so the carrier's own
/// integrator never has to carry it. The carrier's set-points then have type_mask 2048 with a
/// zero velocity feed-forward (for a hovering carrier, the position set-point of eqs. 22-24 and
/// the acceleration), whatever the follower's. Off with `gain = 0` (the default, and `perch
/// trials --preset paper`: the paper's set-up).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WakeConfig {
    /// The fraction of the modelled change fed forward (default 0: off; at most 1.5).
    pub gain: f64,
    /// The follower's mass, kg (default 0.73, ANT-R).
    pub follower_mass_kg: f64,
    /// The carrier's mass, kg (default 2.9, CARRIER-1).
    pub carrier_mass_kg: f64,
    /// The follower's rotors as one disc of their total area: radius, m (default 0.127: four
    /// 5-inch props).
    pub rotor_disc_radius_m: f64,
    /// The follower's rotor plane above the bottom of its gear, m (default 0.05).
    pub rotor_above_gear_m: f64,
    /// The half-angle at which the wake spreads, degrees (default 12).
    pub spread_deg: f64,
    /// Half the side of the carrier's square platform, m (default 0.25).
    pub platform_half_m: f64,
}

impl Default for WakeConfig {
    fn default() -> Self {
        Self {
            gain: 0.0,
            follower_mass_kg: 0.73,
            carrier_mass_kg: 2.9,
            rotor_disc_radius_m: 0.127,
            rotor_above_gear_m: 0.05,
            spread_deg: 12.0,
            platform_half_m: 0.25,
        }
    }
}

impl WakeConfig {
    /// The modelled downward push of the wake on the platform, N, with the follower's gear
    /// `gap` metres above the deck and `offset` metres off its centre horizontally, lifting at
    /// `lift_accel` m/s² above hovering (upward positive). 0 below the deck, once the rotors
    /// are off the platform by a jet radius, or with a gap that is not finite.
    pub fn push_n(&self, gap: f64, offset: f64, lift_accel: f64) -> f64 {
        let h = gap + self.rotor_above_gear_m;
        if !(h > 0.0 && offset.is_finite()) {
            return 0.0;
        }
        let b = self.rotor_disc_radius_m * std::f64::consts::FRAC_1_SQRT_2
            + h * self.spread_deg.to_radians().tan();
        let a2 = 4.0 * self.platform_half_m * self.platform_half_m / std::f64::consts::PI;
        let intercepted = 1.0 - (-a2 / (b * b)).exp();
        // off-centre: full over the platform, none a jet radius beyond its edge
        let over = 1.0 - ((offset - self.platform_half_m) / b).clamp(0.0, 1.0);
        let lift = self.follower_mass_kg * (9.80665 + lift_accel).max(0.0);
        lift * intercepted * over
    }

    /// The carrier's upward acceleration feed-forward, m/s², against a push of `push_n` (0
    /// when off).
    pub fn carrier_accel(&self, push_n: f64) -> f64 {
        if self.gain <= 0.0 {
            return 0.0;
        }
        self.gain * push_n / self.carrier_mass_kg
    }
}

/// `[guidance.jerk_limited]`: the jerk-limited law's limits (see [`JerkLimited`]).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct JerkLimitedConfig {
    /// Largest relative jerk, m/s³. Default 2.0.
    pub jerk: f64,
    /// Largest closing (downward) relative acceleration, m/s². Default 1.0.
    pub acc_down: f64,
    /// Largest braking (upward) relative acceleration, m/s². Default 1.0.
    pub acc_up: f64,
    /// Largest closing speed, m/s. Default 0.8.
    pub vmax: f64,
    /// Closing speed at contact, m/s. Default 0.03.
    pub touchdown_speed: f64,
    /// POSITION_TARGET_TYPEMASK of its landing setpoints. Default 2048 (feed-forward: the law is
    /// smooth so that PX4 can track it with its velocity and acceleration feed-forward).
    pub type_mask: u16,
}

impl Default for JerkLimitedConfig {
    fn default() -> Self {
        Self {
            jerk: 2.0,
            acc_down: 1.0,
            acc_up: 1.0,
            vmax: 0.8,
            touchdown_speed: 0.03,
            type_mask: 2048,
        }
    }
}

/// `[guidance.bang_bang]`: Table 1's bang-bang column by default.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BangBangConfig {
    /// `\ddot D_f^{dec} < 0`, m/s². Default -2.5.
    pub dec: f64,
    /// `\ddot D_f^{acc} > 0`, m/s². Default 0.1.
    pub acc: f64,
}

/// `[guidance.bang_zero_bang]`: Table 1's bang-zero-bang column by default.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BangZeroBangConfig {
    /// `\ddot D_f^{dec} < 0`, m/s². Default -0.1.
    pub dec: f64,
    /// `\ddot D_f^{acc} > 0`, m/s². Default 0.1.
    pub acc: f64,
    /// `\dot D^o_max > 0`, m/s. Default 0.3.
    pub vmax: f64,
}

impl Default for BangBangConfig {
    fn default() -> Self {
        Self {
            dec: -2.5,
            acc: 0.1,
        }
    }
}

impl Default for BangZeroBangConfig {
    fn default() -> Self {
        Self {
            dec: -0.1,
            acc: 0.1,
            vmax: 0.3,
        }
    }
}

impl Default for GuidanceConfig {
    fn default() -> Self {
        Self {
            law: WireLaw::BangZeroBang,
            period_ms: 10,
            setpoint_every: 2,
            autostart: false,
            target_hover_ned: [0.0, 0.0, -1.5],
            type_mask: 2552,
            reference_target: ReferenceTarget::Measured,
            target_filter_s: 0.2,
            chase_gain: 0.0,
            setpoint_lead_ms: 0,
            platform_height_m: 0.0,
            gear_offset_m: 0.0,
            abort_separation_m: 1.5,
            take_over_wait_ms: 300,
            positioning: PositioningConfig::default(),
            touchdown: TouchdownConfig::default(),
            terminal: TerminalConfig::default(),
            wake: WakeConfig::default(),
            damping: DampingConfig::default(),
            carrier: crate::CarrierConfig::default(),
            frame_lock: crate::FrameLockConfig::default(),
            jerk_limited: JerkLimitedConfig::default(),
            yaw_rad: 0.0,
            rt: RtConfig::default(),
            bang_bang: BangBangConfig::default(),
            bang_zero_bang: BangZeroBangConfig::default(),
        }
    }
}

fn de_law<'de, D: Deserializer<'de>>(d: D) -> Result<WireLaw, D::Error> {
    let s = String::deserialize(d)?;
    s.parse().map_err(serde::de::Error::custom)
}

/// A value of `[guidance]` that parses but cannot be flown.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("[guidance] {key} = {value}: {why}")]
pub struct InvalidConfig {
    /// The key, dotted below the section (e.g. `bang_bang.dec`).
    pub key: &'static str,
    /// The value found.
    pub value: String,
    /// What it must be.
    pub why: &'static str,
}

/// Loading `[guidance]` from a launch file failed.
#[derive(Debug, thiserror::Error)]
pub enum LoadConfigError {
    /// The file or section could not be read or parsed (names the file and key).
    #[error(transparent)]
    File(#[from] ConfigError),
    /// A value is out of range.
    #[error("{path}: {invalid}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        invalid: InvalidConfig,
    },
}

impl GuidanceConfig {
    /// Reads and checks `[guidance]` of a launch file (an absent section gives the defaults).
    pub fn from_file(file: &PipelineFile) -> Result<Self, LoadConfigError> {
        let cfg: Self = file.section_or_default(SECTION)?;
        cfg.validate().map_err(|invalid| LoadConfigError::Invalid {
            path: file.path.clone(),
            invalid,
        })?;
        Ok(cfg)
    }

    /// Checks the values: signs of the limits as the paper, a period, a setpoint divider,
    /// finite set-points and an implemented law.
    pub fn validate(&self) -> Result<(), InvalidConfig> {
        let bad = |key, value: String, why| Err(InvalidConfig { key, value, why });
        if self.period_ms == 0 || self.period_ms > 1000 {
            return bad("period_ms", self.period_ms.to_string(), "must be 1 to 1000");
        }
        if self.setpoint_every == 0 {
            return bad("setpoint_every", "0".into(), "must be at least 1");
        }
        if !self.target_hover_ned.iter().all(|v| v.is_finite()) {
            return bad(
                "target_hover_ned",
                format!("{:?}", self.target_hover_ned),
                "must be finite",
            );
        }
        if self.take_over_wait_ms > 5000 {
            return bad(
                "take_over_wait_ms",
                self.take_over_wait_ms.to_string(),
                "must be at most 5000 (safety escalates a hold of a silent guidance to an abort)",
            );
        }
        if !self.yaw_rad.is_finite() {
            return bad("yaw_rad", self.yaw_rad.to_string(), "must be finite");
        }
        if let Some((key, value, why)) = self.carrier.invalid() {
            return bad(key, value.to_string(), why);
        }
        let dec_why = "must be < 0 and finite (the follower's largest upward deceleration, \
                       paper eq. 5 and Table 1)";
        let acc_why = "must be > 0 and finite (the follower's largest downward acceleration, \
                       paper eq. 5 and Table 1)";
        let neg = |v: f64| v.is_finite() && v < 0.0;
        let pos = |v: f64| v.is_finite() && v > 0.0;
        if !neg(self.bang_bang.dec) {
            return bad("bang_bang.dec", self.bang_bang.dec.to_string(), dec_why);
        }
        if !pos(self.bang_bang.acc) {
            return bad("bang_bang.acc", self.bang_bang.acc.to_string(), acc_why);
        }
        let z = &self.bang_zero_bang;
        if !neg(z.dec) {
            return bad("bang_zero_bang.dec", z.dec.to_string(), dec_why);
        }
        if !pos(z.acc) {
            return bad("bang_zero_bang.acc", z.acc.to_string(), acc_why);
        }
        if !pos(z.vmax) {
            return bad(
                "bang_zero_bang.vmax",
                z.vmax.to_string(),
                "must be > 0 and finite (the relative speed bound, paper eq. 13)",
            );
        }
        let j = &self.jerk_limited;
        let pos_why = "must be > 0 and finite";
        for (key, v) in [
            ("jerk_limited.jerk", j.jerk),
            ("jerk_limited.acc_down", j.acc_down),
            ("jerk_limited.acc_up", j.acc_up),
            ("jerk_limited.vmax", j.vmax),
            ("positioning.z0_m", self.positioning.z0_m),
            ("positioning.climb_speed", self.positioning.climb_speed),
            (
                "positioning.horizontal_speed",
                self.positioning.horizontal_speed,
            ),
            ("positioning.accel", self.positioning.accel),
            (
                "positioning.position_tolerance_m",
                self.positioning.position_tolerance_m,
            ),
            (
                "positioning.speed_tolerance_mps",
                self.positioning.speed_tolerance_mps,
            ),
            (
                "positioning.leg_tolerance_m",
                self.positioning.leg_tolerance_m,
            ),
            (
                "touchdown.contact_tolerance_m",
                self.touchdown.contact_tolerance_m,
            ),
            (
                "touchdown.contact_speed_mps",
                self.touchdown.contact_speed_mps,
            ),
            ("abort_separation_m", self.abort_separation_m),
            ("wake.follower_mass_kg", self.wake.follower_mass_kg),
            ("wake.carrier_mass_kg", self.wake.carrier_mass_kg),
            ("wake.rotor_disc_radius_m", self.wake.rotor_disc_radius_m),
            (
                "touchdown.contact_still_mps",
                self.touchdown.contact_still_mps,
            ),
            (
                "terminal.closing_speed_mps",
                self.terminal.closing_speed_mps,
            ),
            (
                "terminal.closing_accel_mps2",
                self.terminal.closing_accel_mps2,
            ),
            ("terminal.max_depth_m", self.terminal.max_depth_m),
            ("terminal.px4_z_p", self.terminal.px4_z_p),
            (
                "terminal.contact_timeout_s",
                self.terminal.contact_timeout_s,
            ),
            // NaN would give the whole press at once, a negative rate reverse it
            ("touchdown.press_rate_mps", self.touchdown.press_rate_mps),
        ] {
            if !pos(v) {
                return bad(key, v.to_string(), pos_why);
            }
        }
        let fl = &self.frame_lock;
        let p_us = self.period_ms.saturating_mul(1000);
        for (key, v, max) in [
            ("frame_lock.margin_us", fl.margin_us, p_us / 2),
            ("frame_lock.max_slew_us", fl.max_slew_us, p_us / 10),
            ("frame_lock.locked_within_us", fl.locked_within_us, p_us / 4),
            ("frame_lock.lost_after_ms", fl.lost_after_ms, 10_000),
        ] {
            if v > max {
                return bad(key, v.to_string(), "must be at most a fraction of the period (margin half, slew a tenth, lock band a quarter; lost_after_ms 10 s)");
            }
        }
        if fl.spin_us > fl.margin_us {
            return bad(
                "frame_lock.spin_us",
                fl.spin_us.to_string(),
                "must be at most margin_us (the spin is a window around the frame's expected arrival, inside the tick's wait)",
            );
        }
        if !(fl.gain.is_finite() && fl.gain > 0.0 && fl.gain <= 1.0) {
            return bad("frame_lock.gain", fl.gain.to_string(), "must be in (0, 1]");
        }
        if fl.lock_after_frames == 0 || fl.lock_after_frames > 10_000 {
            return bad(
                "frame_lock.lock_after_frames",
                fl.lock_after_frames.to_string(),
                "must be 1 to 10000",
            );
        }
        if self.setpoint_lead_ms > 200 {
            return bad(
                "setpoint_lead_ms",
                self.setpoint_lead_ms.to_string(),
                "must be at most 200 ms",
            );
        }
        if self.setpoint_every > 100 {
            return bad(
                "setpoint_every",
                self.setpoint_every.to_string(),
                "must be 1 to 100",
            );
        }
        let nonneg = |v: f64| v.is_finite() && v >= 0.0;
        for (key, v) in [
            ("positioning.settle_s", self.positioning.settle_s),
            ("touchdown.press_m", self.touchdown.press_m),
            ("target_filter_s", self.target_filter_s),
            ("chase_gain", self.chase_gain),
            ("platform_height_m", self.platform_height_m),
            ("gear_offset_m", self.gear_offset_m),
            ("terminal.capture_height_m", self.terminal.capture_height_m),
            ("terminal.px4_z_vel_p_acc", self.terminal.px4_z_vel_p_acc),
            (
                "terminal.ground_effect_rotor_radius_m",
                self.terminal.ground_effect_rotor_radius_m,
            ),
            (
                "terminal.ground_effect_rotor_above_gear_m",
                self.terminal.ground_effect_rotor_above_gear_m,
            ),
            (
                "terminal.ground_effect_gain",
                self.terminal.ground_effect_gain,
            ),
            ("wake.gain", self.wake.gain),
            ("damping.follower_per_s", self.damping.follower_per_s),
            ("damping.carrier_per_s", self.damping.carrier_per_s),
            ("damping.filter_s", self.damping.filter_s),
            ("wake.rotor_above_gear_m", self.wake.rotor_above_gear_m),
            ("wake.spread_deg", self.wake.spread_deg),
            ("wake.platform_half_m", self.wake.platform_half_m),
        ] {
            if !nonneg(v) {
                return bad(key, v.to_string(), "must be >= 0 and finite");
            }
        }
        if !(j.touchdown_speed.is_finite()
            && j.touchdown_speed >= 0.0
            && j.touchdown_speed < j.vmax)
        {
            return bad(
                "jerk_limited.touchdown_speed",
                j.touchdown_speed.to_string(),
                "must be >= 0 and below jerk_limited.vmax",
            );
        }
        let t = &self.terminal;
        for (key, v, max, why) in [
            (
                "terminal.closing_speed_mps",
                t.closing_speed_mps,
                0.5,
                "must be at most 0.5 m/s (a landing, not a crash)",
            ),
            (
                "terminal.capture_height_m",
                t.capture_height_m,
                0.5,
                "must be at most 0.5 m",
            ),
            (
                "terminal.max_depth_m",
                t.max_depth_m,
                1.0,
                "must be at most 1 m below the deck",
            ),
            (
                "terminal.contact_timeout_s",
                t.contact_timeout_s,
                30.0,
                "must be at most 30 s",
            ),
            (
                "terminal.ground_effect_gain",
                t.ground_effect_gain,
                1.0,
                "must be at most 1 (more than the modelled lift would push into the deck)",
            ),
            (
                "terminal.ground_effect_rotor_radius_m",
                t.ground_effect_rotor_radius_m,
                1.0,
                "must be at most 1 m",
            ),
            (
                "chase_gain",
                self.chase_gain,
                2.0,
                "must be at most 2 (PX4's horizontal loop at three times its gain)",
            ),
            (
                "wake.gain",
                self.wake.gain,
                1.5,
                "must be at most 1.5 (more would lift the carrier into the follower)",
            ),
            (
                "damping.follower_per_s",
                self.damping.follower_per_s,
                8.0,
                "must be at most 8 /s (twice PX4's own vertical velocity gain, reached through the set-point's age and the link)",
            ),
            (
                "damping.carrier_per_s",
                self.damping.carrier_per_s,
                8.0,
                "must be at most 8 /s (twice PX4's own vertical velocity gain, reached through the set-point's age and the link)",
            ),
            (
                "damping.filter_s",
                self.damping.filter_s,
                1.0,
                "must be at most 1 s",
            ),
            (
                "wake.spread_deg",
                self.wake.spread_deg,
                45.0,
                "must be at most 45 degrees",
            ),
            (
                "wake.carrier_mass_kg",
                self.wake.carrier_mass_kg,
                100.0,
                "must be at most 100 kg",
            ),
            (
                "wake.follower_mass_kg",
                self.wake.follower_mass_kg,
                100.0,
                "must be at most 100 kg",
            ),
        ] {
            if v > max {
                return bad(key, v.to_string(), why);
            }
        }
        if self.touchdown.contact_frames == 0
            || self.touchdown.contact_frames as usize > CONTACT_FRAMES_MAX
        {
            return bad(
                "touchdown.contact_frames",
                self.touchdown.contact_frames.to_string(),
                "must be 1 to 64",
            );
        }
        for (key, m) in [
            ("type_mask", self.type_mask),
            ("jerk_limited.type_mask", j.type_mask),
        ] {
            if m != 2048 && m != 2552 {
                return bad(
                    key,
                    m.to_string(),
                    "must be 2552 (position only) or 2048 (with velocity and acceleration feed-forward)",
                );
            }
        }
        Ok(())
    }

    /// The gap `z_r` at contact measured between the rigid-body origins: `platform_height_m +
    /// gear_offset_m`.
    pub fn contact_offset(&self) -> f64 {
        self.platform_height_m + self.gear_offset_m
    }

    /// The jerk-limited law with `[guidance.jerk_limited]`'s limits.
    pub fn jerk_limited_law(&self) -> JerkLimited {
        let j = &self.jerk_limited;
        JerkLimited {
            limits: JerkLimits {
                jerk: j.jerk,
                acc_down: j.acc_down,
                acc_up: j.acc_up,
                vmax: j.vmax,
                touchdown_speed: j.touchdown_speed,
            },
        }
    }

    /// The type_mask of the landing setpoints of `law`.
    pub fn landing_type_mask(&self, law: WireLaw) -> u16 {
        match law {
            WireLaw::JerkLimited => self.jerk_limited.type_mask,
            _ => self.type_mask,
        }
    }

    /// The integration step dt, seconds.
    pub fn dt(&self) -> f64 {
        self.period_ms as f64 / 1000.0
    }

    /// Bang-bang with `[guidance.bang_bang]`'s limits.
    pub fn bang_bang_law(&self) -> BangBang {
        BangBang {
            bounds: Bounds {
                dec: self.bang_bang.dec,
                acc: self.bang_bang.acc,
            },
        }
    }

    /// Bang-zero-bang with `[guidance.bang_zero_bang]`'s limits.
    pub fn bang_zero_bang_law(&self) -> BangZeroBang {
        BangZeroBang {
            bounds: Bounds {
                dec: self.bang_zero_bang.dec,
                acc: self.bang_zero_bang.acc,
            },
            vmax: self.bang_zero_bang.vmax,
        }
    }

    /// The law `law` with this section's limits (every law of the contract is flown).
    pub fn law_for(&self, law: WireLaw) -> AnyLaw {
        match law {
            WireLaw::BangBang => AnyLaw::BangBang(self.bang_bang_law()),
            WireLaw::BangZeroBang => AnyLaw::BangZeroBang(self.bang_zero_bang_law()),
            WireLaw::JerkLimited => AnyLaw::JerkLimited(self.jerk_limited_law()),
        }
    }
}

#[cfg(test)]
#[allow(clippy::float_cmp)] // exact values are the point
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<GuidanceConfig, LoadConfigError> {
        let f = PipelineFile::parse("test.toml".into(), text)?;
        GuidanceConfig::from_file(&f)
    }

    #[test]
    fn defaults_are_table_1() {
        let c = parse("[guidance]\n").expect("defaults");
        assert_eq!(c, GuidanceConfig::default());
        assert_eq!(c.bang_bang.dec, -2.5);
        assert_eq!(c.bang_zero_bang.vmax, 0.3);
        assert_eq!(c.dt(), 0.01);
    }

    #[test]
    fn the_repository_launch_file_parses() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../pipeline.toml");
        let f = PipelineFile::load(path).expect("pipeline.toml");
        let c = GuidanceConfig::from_file(&f).expect("[guidance]");
        assert_eq!(c.period_ms, 10);
        assert_eq!(c.setpoint_every, 2);
        // the carrier's section spells out the defaults: a hover
        assert_eq!(c.carrier, crate::CarrierConfig::default());
    }

    #[test]
    fn a_carrier_path_out_of_range_is_named() {
        let c = parse("[guidance.carrier]\npath = \"circle\"\nspeed_mps = 0.5\n").expect("circle");
        assert_eq!(c.carrier.path, crate::PathKind::Circle);
        let e = parse("[guidance.carrier]\npath = \"square\"\n").expect_err("path");
        assert!(e.to_string().contains("square"), "{e}");
        let e = parse("[guidance.carrier]\npath = \"line\"\nspeed_mps = 3.0\n").expect_err("speed");
        assert!(e.to_string().contains("carrier.speed_mps = 3"), "{e}");
    }

    #[test]
    fn errors_name_the_file_and_key() {
        let e = parse("[guidance]\nlaw = \"bang\"\n").expect_err("bad law");
        let s = e.to_string();
        assert!(
            s.contains("test.toml") && s.contains("bang-zero-bang"),
            "{s}"
        );
        let e = parse("[guidance]\nspeed = 3\n").expect_err("unknown key");
        assert!(e.to_string().contains("speed"), "{e}");
        let e = parse("[guidance.bang_bang]\ndec = 2.5\n").expect_err("sign");
        let s = e.to_string();
        assert!(
            s.contains("test.toml") && s.contains("bang_bang.dec = 2.5"),
            "{s}"
        );
        let c = parse("[guidance]\nlaw = \"jerk-limited\"\n").expect("jerk-limited");
        assert_eq!(c.law, WireLaw::JerkLimited);
        let e = parse("[guidance.jerk_limited]\ntouchdown_speed = 0.9\n").expect_err("td");
        assert!(
            e.to_string().contains("jerk_limited.touchdown_speed"),
            "{e}"
        );
        let e = parse("[guidance]\nreference_target = \"moon\"\n").expect_err("target");
        assert!(
            e.to_string().contains("moon") && e.to_string().contains("measured"),
            "{e}"
        );
        let e = parse("[guidance]\ntype_mask = 7\n").expect_err("mask");
        assert!(e.to_string().contains("type_mask = 7"), "{e}");
        let e = parse("[guidance]\nsetpoint_every = 0\n").expect_err("divider");
        assert!(e.to_string().contains("setpoint_every"), "{e}");
    }
}
