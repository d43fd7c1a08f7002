//! The `[safety]` section of the launch file.

use perch_common::{PipelineFile, RtConfig};
use perch_ipc::Phase;
use serde::Deserialize;
use std::path::PathBuf;

/// The `[safety]` section of `pipeline.toml`. The first seven keys are required; the others have
/// the defaults given in their docs (and in the launch file's comments).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SafetyConfig {
    /// `m` of the cone bound H_b(z_r) = m z_r + q (paper eq. 28), dimensionless, >= 0.
    pub cone_m: f64,
    /// `q` of the cone bound (eq. 28), metres, > 0: the allowed horizontal offset at touchdown.
    pub cone_q: f64,
    /// A frame older than this (now - capture time) is stale, ms.
    pub frame_stale_ms: u64,
    /// No setpoint younger than this (now - its publish time) is "guidance silent", ms.
    pub setpoint_deadline_ms: u64,
    /// The largest velocity feed-forward a setpoint may carry (norm of the NED vector), m/s.
    pub max_velocity_mps: f64,
    /// The largest acceleration feed-forward a setpoint may carry (norm), m/s².
    pub max_accel_mps2: f64,
    /// Real-time settings (see [`RtConfig`]).
    #[serde(default)]
    pub rt: RtConfig,
    /// Hysteresis of the cone, metres (default 0.02): once outside the cone (H_tf >= H_b), the
    /// follower counts as inside again only when H_tf < H_b - cone_margin_m. Must be < `cone_q`.
    #[serde(default = "default_cone_margin")]
    pub cone_margin_m: f64,
    /// The setpoint phases in which the cone is enforced (default `["landing", "hold",
    /// "touchdown"]`: the descent, as in the paper). In the other phases H_tf and H_b are
    /// reported but do not hold the vehicles.
    #[serde(default = "default_cone_phases")]
    pub cone_phases: Vec<String>,
    /// The guidance setpoint period, ms (default 20): the cadence of the holds safety sends while
    /// guidance is silent, and the "due time" of a missed setpoint (last publish + this).
    #[serde(default = "default_setpoint_period")]
    pub setpoint_period_ms: u64,
    /// In an abort the follower climbs to this height above the target's last good position,
    /// metres (default 1.5); it never descends to reach it.
    #[serde(default = "default_abort_separation")]
    pub abort_separation_m: f64,

    // ---- mocap beyond age, tracking and NaN
    /// A tracked body whose pose (position and attitude) stays bit-identical across frames for
    /// longer than this is frozen, ms (default 50, five frames at 100 Hz; 0 turns the check off).
    /// Motive's noise makes identical frames impossible for a live body; reason `mocap-frozen`.
    /// 500 ms let the follower touch down at 1.4-1.7 m/s in 4 of 13 frozen-stream landings of
    /// the campaign (PX4 fuses the frozen vision the link forwards while guidance flies on).
    #[serde(default = "default_frozen")]
    pub frozen_ms: u64,
    /// Jumps: a tracked body's position step from its last plausible position beyond
    /// `jump_speed_mps * dt + jump_margin_m` (dt between the two frames' capture times) is a
    /// jump no vehicle can make; reason `mocap-jump`. m/s, default 15 (PX4's
    /// MPC_XY_VEL_MAX is 12).
    #[serde(default = "default_jump_speed")]
    pub jump_speed_mps: f64,
    /// The constant part of the jump allowance, metres (default 0.05: noise and jitter).
    #[serde(default = "default_jump_margin")]
    pub jump_margin_m: f64,

    // ---- the geofence (guidance setpoints)
    /// The arena's flight volume, lower corner in NED, metres (default [-5, -5, -5]).
    #[serde(default = "default_fence_min")]
    pub geofence_min_ned: [f64; 3],
    /// The arena's flight volume, upper corner in NED, metres (default [5, 5, 0.5]: D = 0.5 is
    /// below the floor D = 0, so a vehicle resting on the floor is inside once the margin is
    /// taken off).
    #[serde(default = "default_fence_max")]
    pub geofence_max_ned: [f64; 3],
    /// The margin taken off every face of the volume, metres (default 0.2): a setpoint must be
    /// within [min + margin, max - margin] on every axis.
    #[serde(default = "default_fence_margin")]
    pub geofence_margin_m: f64,

    // ---- vehicles (link/vehicles)
    /// The setpoint phases in which the follower must be armed and in OFFBOARD (default
    /// `["landing", "hold"]`: the descent before contact; at touchdown the link disarms it).
    #[serde(default = "default_vehicle_mode_phases")]
    pub vehicle_mode_phases: Vec<String>,

    // ---- geometry (measured)
    /// The measured z_r (D_t - D_f of the rigid-body origins) at contact, metres (default 0):
    /// guidance's `platform_height_m + gear_offset_m`. The geometry checks use
    /// z_c = z_r - contact_z_r_m, the gear-to-platform gap.
    #[serde(default)]
    pub contact_z_r_m: f64,
    /// The follower is below the target (eq. 2 violated) when z_c < -this, metres (default 0.1).
    #[serde(default = "default_below_tolerance")]
    pub below_target_tolerance_m: f64,
    /// The geometry checks apply only while the follower is within this horizontal distance of
    /// the target (H_tf, metres, default 1.0): over or under it, not beside it.
    #[serde(default = "default_geometry_radius")]
    pub geometry_radius_m: f64,
    /// The setpoint phases in which the geometry checks apply (default `["positioning",
    /// "ready", "landing", "hold"]`; never in touchdown and landed, where the follower rests on
    /// the platform, nor in idle, where both stand on the floor).
    #[serde(default = "default_geometry_phases")]
    pub geometry_phases: Vec<String>,
    /// Near contact (z_c below this, metres, default 0.25) ...
    #[serde(default = "default_touchdown_zone")]
    pub touchdown_zone_m: f64,
    /// ... the measured separation may not close faster than this (dz_r < -this), m/s
    /// (default 1.0).
    #[serde(default = "default_touchdown_speed")]
    pub touchdown_speed_mps: f64,
    /// The closing speed of that check is mocap's dz_r low-pass filtered with this time
    /// constant, seconds (default 0.03; 0: each frame's own). Mocap's finite-difference
    /// velocities carry the markers' noise (1 mm of position noise is about 0.2 m/s on the
    /// relative speed at 100 Hz): a follower closing at 0.75 m/s unfiltered read above 1 m/s
    /// now and then and was held 0.2 m above the deck for one frame. 30 ms brings that noise
    /// to about a third and delays a real fall by 30 ms.
    #[serde(default = "default_closing_filter")]
    pub closing_filter_s: f64,
    /// A hold for the cone keeps the follower at least this far above contact (z_c, metres,
    /// default 0.15): out of the cone near the platform it backs up to where the cone is wider
    /// instead of hovering at the platform's edge (the randomized campaign: a hold anchored at 3 cm
    /// followed the carrier sinking under the downwash and touched down off the edge).
    #[serde(default = "default_cone_hold_gap")]
    pub cone_hold_gap_m: f64,
    /// A hold or an abort of a carrier that was moving (its last approved set-point had a
    /// horizontal velocity feed-forward, `[guidance.carrier]`) brakes it to rest along that
    /// velocity at this deceleration, m/s² (default 1.0, guidance's `carrier.accel_mps2`), with
    /// its velocity and acceleration fed forward, instead of a position step back to where it
    /// was approved: a carrier stopped dead from 1 m/s overshoots its hold by a third of a metre
    /// under the follower held over it.
    #[serde(default = "default_target_brake")]
    pub target_brake_mps2: f64,
    /// Half the side of the carrier's square landing platform, metres (default 0: no
    /// platform known, the cone of eqs. 27-29 alone). With `gear_half_m`, it sets the cone's
    /// floor near contact: H_b(z_r) = max(m z_r + q, platform_half_m - gear_half_m -
    /// platform_margin_m), the off-centre distance at which the follower's gear still rests
    /// wholly on the platform, less a margin. Without it, H_b(0) = q (0.1 m) is tighter than
    /// what the platform tolerates (0.17 m for ANT-R on CARRIER-1), and a follower a little
    /// off-centre in the last centimetres is held and lifted for no danger.
    #[serde(default)]
    pub platform_half_m: f64,
    /// Half the side of the follower's landing-gear footprint, metres (default 0).
    #[serde(default)]
    pub gear_half_m: f64,
    /// The margin kept inside the platform's tolerance, metres (default 0.03).
    #[serde(default = "default_platform_margin")]
    pub platform_margin_m: f64,
    /// A follower whose measured gap z_c is below this (metres, default 0.02) is in contact:
    /// the cone is not enforced (a hold would lift a follower resting on the deck off it, the
    /// one thing worse than staying there); the geometry checks still apply. 0.02: twice
    /// guidance's contact tolerance, for a follower that rests on the deck but reads a few
    /// millimetres above it (a platform height measured to 5 mm, the marker noise) or floats
    /// in the deck's cushion while it is pressed down: with 0.01 such a follower was lifted
    /// 0.15 m by a cone hold in 1 % of the jerk-limited landings of `perch trials`, and over a
    /// moving carrier the carrier then rose into it off-centre.
    #[serde(default = "default_contact_band")]
    pub contact_band_m: f64,

    // ---- states
    /// A Hold with a reason other than an operator hold that lasts longer than this, in a
    /// phase of `escalation_phases`, escalates to Abort, ms (default 10000; 0: never).
    #[serde(default = "default_escalation")]
    pub hold_escalation_ms: u64,
    /// The setpoint phases in which a Hold escalates (default every phase but idle and landed).
    #[serde(default = "default_escalation_phases")]
    pub escalation_phases: Vec<String>,
    /// Reasons (names of `perch_ipc::reason`) that abort at once, without a hold first, in a
    /// phase of `escalation_phases` (default `["vehicle-failsafe"]`: a vehicle that left
    /// OFFBOARD on its own flies PX4's failsafe, the link never takes it back, so the landing
    /// cannot go on).
    #[serde(default = "default_abort_reasons")]
    pub abort_reasons: Vec<String>,
}

fn default_cone_hold_gap() -> f64 {
    0.15
}
fn default_target_brake() -> f64 {
    1.0
}
fn default_platform_margin() -> f64 {
    0.03
}
fn default_contact_band() -> f64 {
    0.02
}
fn default_cone_margin() -> f64 {
    0.02
}
fn default_cone_phases() -> Vec<String> {
    vec!["landing".into(), "hold".into(), "touchdown".into()]
}
fn default_setpoint_period() -> u64 {
    20
}
fn default_abort_separation() -> f64 {
    1.5
}
fn default_frozen() -> u64 {
    50
}
fn default_jump_speed() -> f64 {
    15.0
}
fn default_jump_margin() -> f64 {
    0.05
}
fn default_fence_min() -> [f64; 3] {
    [-5.0, -5.0, -5.0]
}
fn default_fence_max() -> [f64; 3] {
    [5.0, 5.0, 0.5]
}
fn default_fence_margin() -> f64 {
    0.2
}
fn default_vehicle_mode_phases() -> Vec<String> {
    vec!["landing".into(), "hold".into()]
}
fn default_below_tolerance() -> f64 {
    0.1
}
fn default_geometry_radius() -> f64 {
    1.0
}
fn default_geometry_phases() -> Vec<String> {
    ["positioning", "ready", "landing", "hold"]
        .map(String::from)
        .to_vec()
}
fn default_touchdown_zone() -> f64 {
    0.25
}
fn default_touchdown_speed() -> f64 {
    1.0
}
fn default_closing_filter() -> f64 {
    0.03
}
fn default_escalation() -> u64 {
    10_000
}
fn default_escalation_phases() -> Vec<String> {
    [
        "positioning",
        "ready",
        "landing",
        "hold",
        "touchdown",
        "abort",
    ]
    .map(String::from)
    .to_vec()
}

fn default_abort_reasons() -> Vec<String> {
    vec!["vehicle-failsafe".to_string(), "vehicle-link".to_string()]
}

impl Default for SafetyConfig {
    /// The values of the shipped `pipeline.toml`.
    fn default() -> Self {
        Self {
            cone_m: 0.5,
            cone_q: 0.1,
            frame_stale_ms: 100,
            setpoint_deadline_ms: 25,
            max_velocity_mps: 3.0,
            max_accel_mps2: 5.0,
            rt: RtConfig::default(),
            cone_margin_m: default_cone_margin(),
            cone_phases: default_cone_phases(),
            setpoint_period_ms: default_setpoint_period(),
            abort_separation_m: default_abort_separation(),
            frozen_ms: default_frozen(),
            jump_speed_mps: default_jump_speed(),
            jump_margin_m: default_jump_margin(),
            geofence_min_ned: default_fence_min(),
            geofence_max_ned: default_fence_max(),
            geofence_margin_m: default_fence_margin(),
            vehicle_mode_phases: default_vehicle_mode_phases(),
            contact_z_r_m: 0.0,
            below_target_tolerance_m: default_below_tolerance(),
            geometry_radius_m: default_geometry_radius(),
            geometry_phases: default_geometry_phases(),
            touchdown_zone_m: default_touchdown_zone(),
            touchdown_speed_mps: default_touchdown_speed(),
            closing_filter_s: default_closing_filter(),
            cone_hold_gap_m: default_cone_hold_gap(),
            target_brake_mps2: default_target_brake(),
            platform_half_m: 0.0,
            gear_half_m: 0.0,
            platform_margin_m: default_platform_margin(),
            contact_band_m: default_contact_band(),
            hold_escalation_ms: default_escalation(),
            escalation_phases: default_escalation_phases(),
            abort_reasons: default_abort_reasons(),
        }
    }
}

/// Loading the `[safety]` section failed.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// The file or the section could not be read (names the file and the key).
    #[error(transparent)]
    File(#[from] perch_common::ConfigError),
    /// A value is out of its range.
    #[error("{path}: in [safety]: `{key}` {why}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// The key.
        key: &'static str,
        /// What is wrong with its value.
        why: String,
    },
}

/// A value of the section is out of range (without the file, see [`LoadError::Invalid`]).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("`{key}` {why}")]
pub struct InvalidValue {
    /// The key.
    pub key: &'static str,
    /// What is wrong with its value.
    pub why: String,
}

/// The largest length a `[safety]` key may give (a distance, tolerance or margin), metres: ten
/// times the size of any arena perch flies in.
pub const MAX_LENGTH_M: f64 = 100.0;
/// The largest speed a `[safety]` key may give, m/s.
pub const MAX_SPEED_MPS: f64 = 100.0;
/// The largest acceleration a `[safety]` key may give, m/s² (about 10 g).
pub const MAX_ACCEL_MPS2: f64 = 100.0;
/// The largest cone slope `cone_m` (dimensionless; the paper's is 0.5).
pub const MAX_CONE_SLOPE: f64 = 100.0;
/// The longest duration a `[safety]` key may give, ms (an hour): made nanoseconds, it stays far
/// from `u64`'s range.
pub const MAX_DURATION_MS: u64 = 3_600_000;

impl SafetyConfig {
    /// The cone's floor near contact from the platform and gear geometry, metres:
    /// `platform_half_m - gear_half_m - platform_margin_m` (0 without a platform, or when the
    /// margin takes it all).
    pub fn platform_h_b(&self) -> f64 {
        if self.platform_half_m > 0.0 {
            (self.platform_half_m - self.gear_half_m - self.platform_margin_m).max(0.0)
        } else {
            0.0
        }
    }

    /// Reads and checks `[safety]` of `file`.
    pub fn load(file: &PipelineFile) -> Result<Self, LoadError> {
        let cfg: SafetyConfig = file.section("safety")?;
        cfg.validate().map_err(|e| LoadError::Invalid {
            path: file.path.clone(),
            key: e.key,
            why: e.why,
        })?;
        Ok(cfg)
    }

    /// Checks every value's range: every number finite and within a physical bound (lengths
    /// [`MAX_LENGTH_M`], speeds [`MAX_SPEED_MPS`], accelerations [`MAX_ACCEL_MPS2`], durations
    /// [`MAX_DURATION_MS`], so none overflows when made nanoseconds), the key named in the error.
    pub fn validate(&self) -> Result<(), InvalidValue> {
        let bad = |key: &'static str, why: String| Err(InvalidValue { key, why });
        // lo < v (strict) or lo <= v, and v <= hi, v finite
        let within = |key: &'static str, v: f64, lo: f64, strict: bool, hi: f64| {
            let ok = v.is_finite() && (if strict { v > lo } else { v >= lo }) && v <= hi;
            if ok {
                Ok(())
            } else {
                let rel = if strict { "<" } else { "<=" };
                bad(
                    key,
                    format!("is {v}, must be finite and {lo} {rel} value <= {hi}"),
                )
            }
        };
        let length = |key: &'static str, v: f64| within(key, v, 0.0, false, MAX_LENGTH_M);
        let positive_length = |key: &'static str, v: f64| within(key, v, 0.0, true, MAX_LENGTH_M);
        let ms = |key: &'static str, v: u64, min: u64| {
            if (min..=MAX_DURATION_MS).contains(&v) {
                Ok(())
            } else {
                bad(
                    key,
                    format!("is {v}, must be {min} to {MAX_DURATION_MS} ms (an hour)"),
                )
            }
        };
        within("cone_m", self.cone_m, 0.0, false, MAX_CONE_SLOPE)?;
        positive_length("cone_q", self.cone_q)?;
        length("cone_margin_m", self.cone_margin_m)?;
        if self.cone_margin_m >= self.cone_q {
            return bad(
                "cone_margin_m",
                format!(
                    "is {}, must be below cone_q = {} (else the follower could never re-enter \
                     the cone at touchdown)",
                    self.cone_margin_m, self.cone_q
                ),
            );
        }
        within(
            "max_velocity_mps",
            self.max_velocity_mps,
            0.0,
            true,
            MAX_SPEED_MPS,
        )?;
        within(
            "max_accel_mps2",
            self.max_accel_mps2,
            0.0,
            true,
            MAX_ACCEL_MPS2,
        )?;
        positive_length("abort_separation_m", self.abort_separation_m)?;
        ms("frame_stale_ms", self.frame_stale_ms, 1)?;
        ms("setpoint_period_ms", self.setpoint_period_ms, 1)?;
        ms("setpoint_deadline_ms", self.setpoint_deadline_ms, 1)?;
        if self.setpoint_deadline_ms <= self.setpoint_period_ms {
            return bad(
                "setpoint_deadline_ms",
                format!(
                    "is {}, must be longer than setpoint_period_ms = {} (else every setpoint \
                     would count as late)",
                    self.setpoint_deadline_ms, self.setpoint_period_ms
                ),
            );
        }
        ms("frozen_ms", self.frozen_ms, 0)?;
        ms("hold_escalation_ms", self.hold_escalation_ms, 0)?;
        within(
            "jump_speed_mps",
            self.jump_speed_mps,
            0.0,
            true,
            MAX_SPEED_MPS,
        )?;
        length("jump_margin_m", self.jump_margin_m)?;
        length("geofence_margin_m", self.geofence_margin_m)?;
        for (key, c) in [
            ("geofence_min_ned", &self.geofence_min_ned),
            ("geofence_max_ned", &self.geofence_max_ned),
        ] {
            if !c.iter().all(|v| v.is_finite() && v.abs() <= MAX_LENGTH_M) {
                return bad(
                    key,
                    format!("is {c:?}, must be finite and within +-{MAX_LENGTH_M} m"),
                );
            }
        }
        for axis in 0..3 {
            let (lo, hi) = (self.geofence_min_ned[axis], self.geofence_max_ned[axis]);
            if lo + self.geofence_margin_m >= hi - self.geofence_margin_m {
                return bad(
                    "geofence_max_ned",
                    format!(
                        "leaves no flight volume on axis {axis}: [{lo}, {hi}] minus \
                         geofence_margin_m = {} on each side is empty",
                        self.geofence_margin_m
                    ),
                );
            }
        }
        within(
            "contact_z_r_m",
            self.contact_z_r_m,
            -MAX_LENGTH_M,
            false,
            MAX_LENGTH_M,
        )?;
        length("below_target_tolerance_m", self.below_target_tolerance_m)?;
        length("geometry_radius_m", self.geometry_radius_m)?;
        length("touchdown_zone_m", self.touchdown_zone_m)?;
        within(
            "touchdown_speed_mps",
            self.touchdown_speed_mps,
            0.0,
            true,
            MAX_SPEED_MPS,
        )?;
        if !(self.closing_filter_s.is_finite() && (0.0..=1.0).contains(&self.closing_filter_s)) {
            return bad(
                "closing_filter_s",
                format!(
                    "is {}, must be finite, >= 0 and at most 1 s (a slower filter would hide a \
                     fall)",
                    self.closing_filter_s
                ),
            );
        }
        length("cone_hold_gap_m", self.cone_hold_gap_m)?;
        within(
            "target_brake_mps2",
            self.target_brake_mps2,
            0.0,
            true,
            MAX_ACCEL_MPS2,
        )?;
        length("platform_half_m", self.platform_half_m)?;
        length("gear_half_m", self.gear_half_m)?;
        length("platform_margin_m", self.platform_margin_m)?;
        length("contact_band_m", self.contact_band_m)?;
        if self.platform_half_m > 0.0 && self.gear_half_m >= self.platform_half_m {
            return Err(InvalidValue {
                key: "gear_half_m",
                why: format!(
                    "is {}, must be below platform_half_m ({}): the gear must fit on the platform",
                    self.gear_half_m, self.platform_half_m
                ),
            });
        }
        self.phases()?;
        parse_phases("vehicle_mode_phases", &self.vehicle_mode_phases)?;
        parse_phases("geometry_phases", &self.geometry_phases)?;
        parse_phases("escalation_phases", &self.escalation_phases)?;
        self.abort_reason_bits()?;
        Ok(())
    }

    /// `abort_reasons` as bits of `perch_ipc::reason`.
    pub fn abort_reason_bits(&self) -> Result<u32, InvalidValue> {
        self.abort_reasons.iter().try_fold(0u32, |bits, name| {
            perch_ipc::reason::NAMES
                .iter()
                .find(|(_, n)| n == name)
                .map(|(b, _)| bits | b)
                .ok_or_else(|| InvalidValue {
                    key: "abort_reasons",
                    why: format!(
                        "names `{name}`, not a reason (one of: {})",
                        perch_ipc::reason::NAMES
                            .iter()
                            .map(|(_, n)| *n)
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                })
        })
    }

    /// `cone_phases` decoded.
    pub fn phases(&self) -> Result<Vec<Phase>, InvalidValue> {
        parse_phases("cone_phases", &self.cone_phases)
    }
}

/// A list of phase names decoded (the key names the list in the error).
pub(crate) fn parse_phases(key: &'static str, list: &[String]) -> Result<Vec<Phase>, InvalidValue> {
    list.iter()
        .map(|p| p.parse::<Phase>().map_err(|why| InvalidValue { key, why }))
        .collect()
}
