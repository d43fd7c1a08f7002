//! # Trials: landings measured as distributions
//!
//! One landing in the arena says little: the mocap noise, the turbulence near the carrier and a
//! gust decide a touchdown speed or a hold as much as the law does. [`run_trials`] flies many
//! landings per law through [`Flight`] (the arena, guidance and the safety gate as a library,
//! far faster than real time), each with its own seeded draw of the arena's disturbances, and
//! [`summarize`] reports each law's distribution (`perch trials`, the `perch-trials` binary).
//!
//! ## One run
//! Gated by safety ([`crate::safety_config`]): `Start`, positioning until guidance is `Ready`
//! ([`Flight::to_ready`]), a small push on the follower (its initial offset and velocity), `Land`
//! ([`Flight::land`], t_0), then 10 ms ticks until guidance detects the contact (phase
//! `Touchdown`: a landing), an abort (guidance's phase `Abort` or safety's verdict `Abort`), or
//! [`LANDING_BUDGET_S`] of simulated time after t_0 (a timeout, neither landed nor aborted).
//! Measured: `t_land_s` (t_l - t_0 from guidance's [`perch_guidance::LandingReport`]), the
//! touchdown speed |dz_r(t_l)| from the arena's **truth** at the first contact of the gear with
//! the platform (`ArenaTruth::touchdown_dz_r`), `off_platform` (the arena's truth: the gear's
//! footprint not wholly on the 0.5 x 0.5 m platform at contact, i.e. more than 0.17 m off-centre
//! along an axis, or the follower fell past its edge), `max_h_tf_m` (the largest true horizontal
//! distance from t_0 to the contact), the holds (guidance's report, or the entries into `Hold`
//! counted here when there is no report), and `contact_wait_s`: from the reference's touchdown
//! (z_r^o = 0, [`perch_guidance::Guidance::landing_time_s`]) to the detected contact (0 when the
//! contact came first).
//!
//! ## The disturbances ([`Disturbances::draw`]) and why these ranges
//! Every draw is modest: the point is a distribution a user would believe of a lab flight on a
//! calm day, not a stress test (the safety campaign does that).
//! - **Turbulence** on (the arena's Ornstein-Uhlenbeck model near the carrier), its intensity
//!   uniform in 2-4 % of the follower's weight (the arena's default is 3 %).
//! - **Gusts on the follower**: 0-2, each 0.3-1.0 N horizontal in a random direction and
//!   -0.2..0.2 N vertical, for 0.1-0.3 s, starting 0-8 s after t_0 (a gust after the contact
//!   never comes). 1 N is 14 % of the follower's weight: a draught, not a storm.
//! - **Carrier sway**: the arena's carrier hovers still (0.1 mm), so a horizontal sinusoidal
//!   force on it, amplitude 0-0.4 N (1.4 % of its weight), period 2-5 s, random direction and
//!   phase: under its position loop it wanders about 2 cm (median of the largest excursion) to
//!   6 cm (the largest), a PX4 octocopter's hover in a mocap room (each run's
//!   `max_carrier_offset_m` in `--out`'s runs files).
//! - **Mocap noise**: position sigma 0.2-1.0 mm, attitude 0.5-2 mrad per axis (Motive with a
//!   good to an ordinary calibration).
//! - **Mocap dropouts**: 0-2, each 1-3 frames (10-30 ms) with no frame at all, 0-8 s after t_0.
//! - **Platform-height error**: guidance's `platform_height_m` off the arena's truth by -5..5 mm
//!   (a tape-measured platform).
//! - **Initial offset and velocity**: a push of 0.1-0.3 N horizontal for 0.3 s on the follower
//!   in Ready, just before Land: a few cm and cm/s, within what Ready tolerates (a run that
//!   leaves Ready waits until it is Ready again, then lands).
//! - **Latency** ([`crate::Latency`]): Motive's capture to the frame at the ground station
//!   2-8 ms (its processing at 100-240 Hz, the LAN), the ground station to the vehicles 1-10 ms
//!   per message plus a jitter of 0 up to 0-5 ms (a radio or Wi-Fi link in a lab), on the
//!   commands and on the vision alike; messages stay in order. Guidance's `setpoint_lead_ms`
//!   (50 ms) is not retuned per draw: a lab does not know its latency that well either.
//!
//! Run `i` of seed `S` draws from its own seed ([`run_seed`]); the arena's own RNG is seeded
//! from it too. The same run of every law sees the same disturbances (common random numbers), so
//! the laws are compared on the same flights. Runs go on `threads` threads and are ordered by
//! run, so the output is the same for a seed whatever the threads.
//!
//! ## Presets ([`PRESETS`])
//! `default` is the shipped set-up; `paper` is the paper's: Table 1's limits (guidance's
//! defaults), position-only set-points (type_mask 2552) for every law, and the arena the lead
//! tunes to reproduce Table 2: MPC_Z_P = 2.0 and an uncompensated contact offset (guidance's
//! `gear_offset_m` 0.05 m short of the truth).

use crate::{guidance_config, safety_config, Flight, FlightError, Latency, MocapFault};
use perch_arena::{ArenaConfig, ExternalForceError, BODY_FOLLOWER, BODY_TARGET};
use perch_guidance::{GuidanceConfig, PathKind};
use perch_ipc::{Law, Phase, SafetyState};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

/// POSITION_TARGET_TYPEMASK with position, velocity and acceleration (the feed-forward).
pub const MASK_FEED_FORWARD: u16 = 2048;
/// POSITION_TARGET_TYPEMASK with position only (as the paper flew).
pub const MASK_POSITION_ONLY: u16 = 2552;
/// Simulated time a landing may take from t_0 before it counts as a timeout, s.
pub const LANDING_BUDGET_S: f64 = 60.0;
/// After the detected contact, how long to wait for the truth's first contact (a contact
/// detected early, e.g. from a platform-height error, is pressed down to it), s.
pub const TRUTH_CONTACT_WAIT_S: f64 = 3.0;

/// A named configuration of the arena and guidance (`--preset`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Preset {
    /// Its name.
    pub name: &'static str,
    /// One line about it.
    pub about: &'static str,
    /// MPC_Z_P of both vehicles' PX4 (None: the arena's default, 1.0).
    pub mpc_z_p: Option<f64>,
    /// Guidance's `gear_offset_m` is this much smaller than the truth, m (an uncompensated
    /// contact offset: guidance's z_r reads this much above the true gap).
    pub contact_offset_error_m: f64,
    /// Every law flies position-only set-points (2552) unless `--feed-forward on`.
    pub position_only: bool,
    /// Guidance's compensations beyond the paper: the carrier's feed-forward against the
    /// follower's wake (`[guidance.wake]`), the chase's lead (`chase_gain`), the set-point's
    /// lead (`setpoint_lead_ms`), the vertical damping (`[guidance.damping]`) and the
    /// ground-effect feed-forward (`[guidance.terminal]`).
    pub compensations: bool,
}

/// The presets: change them here.
pub const PRESETS: &[Preset] = &[
    Preset {
        name: "default",
        about: "the shipped set-up (2552 for the paper's laws, 2048 for jerk-limited)",
        mpc_z_p: None,
        contact_offset_error_m: 0.0,
        position_only: false,
        compensations: true,
    },
    Preset {
        name: "paper",
        about: "Table 1's limits, position-only set-points (2552), MPC_Z_P 2.0, contact offset 0.05 m uncompensated, no wake or ground-effect feed-forward, no chase or set-point lead, no damping",
        mpc_z_p: Some(2.0),
        contact_offset_error_m: 0.05,
        position_only: true,
        compensations: false,
    },
];

impl Preset {
    /// The preset of this name.
    pub fn by_name(name: &str) -> Option<&'static Preset> {
        PRESETS.iter().find(|p| p.name == name)
    }
}

/// `--preset` as clap parses it.
pub fn parse_preset(s: &str) -> Result<&'static Preset, String> {
    Preset::by_name(s).ok_or_else(|| {
        let names: Vec<&str> = PRESETS.iter().map(|p| p.name).collect();
        format!("unknown preset `{s}`: expected one of {}", names.join(", "))
    })
}

/// The laws of `--law`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Laws(pub Vec<Law>);

/// `--law`: a law or `all` (the three, in wire order).
pub fn parse_laws(s: &str) -> Result<Laws, String> {
    if s == "all" {
        Ok(Laws(Law::ALL.to_vec()))
    } else {
        s.parse::<Law>()
            .map(|l| Laws(vec![l]))
            .map_err(|e| format!("{e}, or all"))
    }
}

/// `--feed-forward on|off`.
pub fn parse_on_off(s: &str) -> Result<bool, String> {
    match s {
        "on" => Ok(true),
        "off" => Ok(false),
        _ => Err(format!("`{s}`: expected on or off")),
    }
}

/// `--carrier-speed`: 0 to 2 m/s.
pub fn parse_carrier_speed(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if (0.0..=2.0).contains(&v) => Ok(v),
        _ => Err(format!("`{s}`: expected a speed from 0 to 2 m/s")),
    }
}

/// The command line of `perch-trials` (and of `perch trials`, which passes it through).
#[derive(Debug, Clone, clap::Parser)]
#[command(
    name = "perch-trials",
    about = "Fly N seeded landings per law through the simulated arena (faster than real time) and report each law's distribution",
    after_help = "Examples:\n  perch trials --law all --runs 200\n  perch trials --law jerk-limited --runs 50 --seed 7 --json\n  perch trials --law bang-bang --feed-forward on --preset paper --out out/trials"
)]
pub struct Cli {
    /// bang-bang, bang-zero-bang, jerk-limited, or all.
    #[arg(long, value_parser = parse_laws, default_value = "all")]
    pub law: Laws,
    /// on: type_mask 2048 (position, velocity, acceleration); off: 2552 (position only).
    /// Default: the preset's (default: 2552 for the paper's laws, 2048 for jerk-limited).
    #[arg(long, value_parser = parse_on_off)]
    pub feed_forward: Option<bool>,
    /// Landings per law.
    #[arg(long, default_value_t = 200, value_parser = clap::value_parser!(u32).range(1..=100_000))]
    pub runs: u32,
    /// The seed of every draw (the same seed gives the same figures).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// default or paper.
    #[arg(long, value_parser = parse_preset, default_value = "default")]
    pub preset: &'static Preset,
    /// One JSON object per law, one a line.
    #[arg(long)]
    pub json: bool,
    /// Also write DIR/trials.json and a figure per law, DIR/trials-<law>.png.
    #[arg(long, value_name = "DIR")]
    pub out: Option<std::path::PathBuf>,
    /// No drawn disturbance: the shipped arena as it is (its default turbulence and mocap
    /// noise), no gusts, sway, dropouts, push or platform-height error: the baseline.
    #[arg(long)]
    pub calm: bool,
    /// off: no turbulence near the carrier and a steady wake on it (the arena's
    /// `physics.turbulence`), everything else drawn as with on: what the turbulence alone costs.
    #[arg(long, value_parser = parse_on_off, default_value = "on", action = clap::ArgAction::Set)]
    pub turbulence: bool,
    /// The carrier's path while the follower lands: hover, line or circle (guidance's
    /// `[guidance.carrier]` defaults otherwise: an 8 m line heading north, a 1.5 m circle).
    #[arg(long, default_value = "hover")]
    pub carrier_path: PathKind,
    /// The carrier's speed along its path, m/s (0 to 2).
    #[arg(long, default_value_t = 1.0, value_parser = parse_carrier_speed)]
    pub carrier_speed: f64,
    /// Worker threads.
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u32).range(1..=64))]
    pub threads: u32,
}

impl Cli {
    /// The laws of `--law`.
    pub fn laws(&self) -> &[Law] {
        &self.law.0
    }
}

/// A force on a body for a while, starting `at_s` after t_0.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gust {
    /// Start, s after t_0.
    pub at_s: f64,
    /// Duration, s.
    pub secs: f64,
    /// Force, NED, N.
    pub force_n: [f64; 3],
}

impl Gust {
    fn active(&self, t: f64) -> bool {
        t >= self.at_s && t < self.at_s + self.secs
    }
}

/// What one run draws (see the module docs for the ranges).
#[derive(Debug, Clone, PartialEq)]
pub struct Disturbances {
    /// The arena's turbulence intensity, fraction of the follower's weight.
    pub turbulence_sigma: f64,
    /// Mocap position noise, m.
    pub position_sigma_m: f64,
    /// Mocap attitude noise, rad.
    pub attitude_sigma_rad: f64,
    /// Guidance's platform height minus the truth, m.
    pub platform_height_error_m: f64,
    /// The push on the follower in Ready just before Land (`at_s` ignored).
    pub push: Gust,
    /// Gusts on the follower during the landing.
    pub gusts: Vec<Gust>,
    /// Carrier sway: amplitude, N.
    pub sway_amplitude_n: f64,
    /// Carrier sway: period, s.
    pub sway_period_s: f64,
    /// Carrier sway: phase at t_0, rad.
    pub sway_phase_rad: f64,
    /// Carrier sway: direction, rad from north.
    pub sway_direction_rad: f64,
    /// Mocap dropouts: (start s after t_0, frames).
    pub dropouts: Vec<(f64, u32)>,
    /// Motive's capture to the frame at the ground station, ms.
    pub mocap_latency_ms: f64,
    /// The ground station to the vehicles, each message, ms.
    pub link_latency_ms: f64,
    /// The link's jitter: a further 0..this per message, ms.
    pub link_jitter_ms: f64,
}

fn horizontal(rng: &mut ChaCha8Rng, lo: f64, hi: f64, vertical: f64) -> [f64; 3] {
    let m = rng.random_range(lo..hi);
    let d = rng.random_range(0.0..std::f64::consts::TAU);
    let v = if vertical > 0.0 {
        rng.random_range(-vertical..vertical)
    } else {
        0.0
    };
    [m * d.cos(), m * d.sin(), v]
}

impl Disturbances {
    /// One run's draw.
    pub fn draw(rng: &mut ChaCha8Rng) -> Self {
        let push = Gust {
            at_s: 0.0,
            secs: 0.3,
            force_n: horizontal(rng, 0.1, 0.3, 0.0),
        };
        let gusts = (0..rng.random_range(0..=2u32))
            .map(|_| Gust {
                at_s: rng.random_range(0.0..8.0),
                secs: rng.random_range(0.1..0.3),
                force_n: horizontal(rng, 0.3, 1.0, 0.2),
            })
            .collect();
        let dropouts = (0..rng.random_range(0..=2u32))
            .map(|_| (rng.random_range(0.0..8.0), rng.random_range(1..=3u32)))
            .collect();
        Self {
            turbulence_sigma: rng.random_range(0.02..0.04),
            position_sigma_m: rng.random_range(0.0002..0.001),
            attitude_sigma_rad: rng.random_range(0.0005..0.002),
            platform_height_error_m: rng.random_range(-0.005..0.005),
            push,
            gusts,
            sway_amplitude_n: rng.random_range(0.0..0.4),
            sway_period_s: rng.random_range(2.0..5.0),
            sway_phase_rad: rng.random_range(0.0..std::f64::consts::TAU),
            sway_direction_rad: rng.random_range(0.0..std::f64::consts::TAU),
            dropouts,
            // drawn last: the draws above stay those of the seed
            mocap_latency_ms: rng.random_range(2.0..8.0),
            link_latency_ms: rng.random_range(1.0..10.0),
            link_jitter_ms: rng.random_range(0.0..5.0),
        }
    }

    /// The delays of the run for [`Flight::latency`] (jitter drawn from `seed`).
    pub fn latency(&self, seed: u64) -> Latency {
        let ns = |ms: f64| (ms * 1e6).round() as u64;
        Latency {
            mocap_ns: ns(self.mocap_latency_ms),
            link_ns: ns(self.link_latency_ms),
            link_jitter_ns: ns(self.link_jitter_ms),
            seed,
        }
    }

    /// No drawn disturbance: the arena's default turbulence and mocap noise, nothing else.
    pub fn calm() -> Self {
        let a = ArenaConfig::default();
        Self {
            turbulence_sigma: if a.physics.turbulence {
                a.physics.turbulence_sigma
            } else {
                0.0
            },
            position_sigma_m: a.mocap.position_sigma_m,
            attitude_sigma_rad: a.mocap.attitude_sigma_rad,
            platform_height_error_m: 0.0,
            push: Gust {
                at_s: 0.0,
                secs: 0.0,
                force_n: [0.0; 3],
            },
            gusts: Vec::new(),
            sway_amplitude_n: 0.0,
            sway_period_s: 1.0,
            sway_phase_rad: 0.0,
            sway_direction_rad: 0.0,
            dropouts: Vec::new(),
            mocap_latency_ms: 0.0,
            link_latency_ms: 0.0,
            link_jitter_ms: 0.0,
        }
    }

    /// The gusts' force on the follower at `t` s after t_0, N.
    pub fn follower_force(&self, t: f64) -> [f64; 3] {
        let mut f = [0.0; 3];
        for g in self.gusts.iter().filter(|g| g.active(t)) {
            for (fk, gk) in f.iter_mut().zip(g.force_n) {
                *fk += gk;
            }
        }
        f
    }

    /// The sway's force on the carrier at `t` s after t_0, N.
    pub fn carrier_force(&self, t: f64) -> [f64; 3] {
        let s = self.sway_amplitude_n
            * (std::f64::consts::TAU * t / self.sway_period_s + self.sway_phase_rad).sin();
        let d = self.sway_direction_rad;
        [s * d.cos(), s * d.sin(), 0.0]
    }

    /// True while a mocap dropout is on at `t` s after t_0.
    pub fn dropout(&self, t: f64) -> bool {
        self.dropouts
            .iter()
            .any(|&(at, n)| t >= at && t < at + f64::from(n) * 0.01)
    }
}

/// The seed of run `i` of seed `seed` (splitmix64: neighbouring runs draw unrelated streams).
pub fn run_seed(seed: u64, i: u64) -> u64 {
    let mut z = seed
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(i.wrapping_add(1).wrapping_mul(0xBF58_476D_1CE4_E5B9));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// One law's landings: the law, its set-points and the preset.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Trial {
    /// The law.
    pub law: Law,
    /// True: type_mask 2048; false: 2552.
    pub feed_forward: bool,
    /// The preset.
    pub preset: &'static Preset,
    /// The arena's turbulence near the carrier (and the wake's unsteadiness on it) as drawn;
    /// false: off (`--turbulence off`).
    pub turbulence: bool,
    /// The carrier's path and speed (`--carrier-path`, `--carrier-speed`).
    pub carrier: (PathKind, f64),
}

impl Trial {
    /// A trial with the preset's default set-points for this law when `feed_forward` is None.
    pub fn new(law: Law, feed_forward: Option<bool>, preset: &'static Preset) -> Self {
        let default = if preset.position_only {
            false
        } else {
            guidance_config(0.17).landing_type_mask(law) == MASK_FEED_FORWARD
        };
        Self {
            law,
            feed_forward: feed_forward.unwrap_or(default),
            preset,
            turbulence: true,
            carrier: (PathKind::Hover, 0.0),
        }
    }

    /// The same trial with the carrier on `path` at `speed_mps`.
    pub fn with_carrier(self, path: PathKind, speed_mps: f64) -> Self {
        Self {
            carrier: (path, speed_mps),
            ..self
        }
    }

    /// The same trial with the turbulence on or off.
    pub fn with_turbulence(self, turbulence: bool) -> Self {
        Self { turbulence, ..self }
    }

    /// The arena of a run: the shipped arena, the preset's PX4 gain, the draw's turbulence and
    /// mocap noise.
    pub fn arena_config(&self, d: &Disturbances) -> ArenaConfig {
        let mut a = ArenaConfig::default();
        if let Some(kp) = self.preset.mpc_z_p {
            a.px4.MPC_Z_P = kp;
        }
        a.physics.turbulence = self.turbulence && d.turbulence_sigma > 0.0;
        a.physics.turbulence_sigma = d.turbulence_sigma;
        a.mocap.position_sigma_m = d.position_sigma_m;
        a.mocap.attitude_sigma_rad = d.attitude_sigma_rad;
        a
    }

    /// Guidance of a run: the launch-file values ([`guidance_config`]) with the trial's type
    /// mask, the draw's platform-height error and the preset's contact-offset error.
    pub fn guidance_config(&self, contact_z_r: f64, d: &Disturbances) -> GuidanceConfig {
        let mut g = guidance_config(contact_z_r);
        let mask = if self.feed_forward {
            MASK_FEED_FORWARD
        } else {
            MASK_POSITION_ONLY
        };
        g.type_mask = mask;
        g.jerk_limited.type_mask = mask;
        g.platform_height_m += d.platform_height_error_m;
        g.gear_offset_m = (g.gear_offset_m - self.preset.contact_offset_error_m).max(0.0);
        g.carrier.path = self.carrier.0;
        g.carrier.speed_mps = self.carrier.1;
        if !self.preset.compensations {
            g.wake.gain = 0.0;
            g.chase_gain = 0.0;
            g.setpoint_lead_ms = 0;
            g.damping.follower_per_s = 0.0;
            g.damping.carrier_per_s = 0.0;
            // no ground-effect compensation in the paper's set-up (with position only it is
            // the terminal set-point's offset; with feed-forward, acceleration)
            g.terminal.ground_effect_rotor_radius_m = 0.0;
        }
        g
    }
}

/// How a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Outcome {
    /// Guidance detected the contact.
    Landed,
    /// Guidance or safety aborted.
    Aborted,
    /// Neither within [`LANDING_BUDGET_S`].
    Timeout,
    /// The flight never got to Land (positioning failed): what went wrong is in `error`.
    Error,
}

/// One landing's figures.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Run {
    /// Run index.
    pub run: u64,
    /// Its seed ([`run_seed`]).
    pub seed: u64,
    /// How it ended.
    pub outcome: Outcome,
    /// Holds during the landing.
    pub holds: u32,
    /// The gear was not wholly on the platform at the first contact, or fell past it (truth).
    pub off_platform: bool,
    /// t_l - t_0, s (guidance's report), when landed.
    pub t_land_s: Option<f64>,
    /// |dz_r| at the first true contact, m/s.
    pub touchdown_speed_mps: Option<f64>,
    /// The follower's true downward speed at the last tick before the first contact (0-10 ms
    /// before it), m/s: with the carrier's, what the touchdown speed is made of.
    pub follower_descent_at_contact_mps: Option<f64>,
    /// The carrier's true upward speed then (towards the follower), m/s.
    pub carrier_climb_at_contact_mps: Option<f64>,
    /// The true horizontal distance of the follower from the carrier at the first contact, m.
    pub h_tf_at_contact_m: Option<f64>,
    /// The first contact came before the reference reached the deck (the follower ahead of
    /// its reference: tracking, a gust, the carrier rising, a platform-height error).
    pub contact_before_reference: bool,
    /// t_0 to the first true contact (the arena's), s: what a stopwatch on the vehicles reads,
    /// where t_l is guidance's detection of it.
    pub t_contact_s: Option<f64>,
    /// Largest true H_tf from t_0 to the contact (or the end), m.
    pub max_h_tf_m: f64,
    /// The reference's touchdown to the detected contact, s (0 when the contact came first).
    pub contact_wait_s: Option<f64>,
    /// The carrier's largest true horizontal distance from its hover set-point from t_0 to
    /// the contact, m (how much it swayed).
    pub max_carrier_offset_m: f64,
    /// Simulated time of the whole run (positioning included), s.
    pub sim_s: f64,
    /// Why the run failed before Land (outcome `error`).
    pub error: Option<String>,
}

/// What can stop a run.
#[derive(Debug, thiserror::Error)]
pub enum TrialError {
    /// The flight.
    #[error(transparent)]
    Flight(#[from] FlightError),
    /// A disturbance force was refused.
    #[error("disturbance: {0}")]
    Force(#[from] ExternalForceError),
}

/// Flies one landing of `trial` with the disturbances `d` (arena seed `seed`).
pub fn fly(trial: &Trial, run: u64, seed: u64, d: &Disturbances) -> Run {
    let mut r = Run {
        run,
        seed,
        outcome: Outcome::Error,
        holds: 0,
        off_platform: false,
        t_land_s: None,
        touchdown_speed_mps: None,
        follower_descent_at_contact_mps: None,
        carrier_climb_at_contact_mps: None,
        h_tf_at_contact_m: None,
        contact_before_reference: false,
        t_contact_s: None,
        max_h_tf_m: 0.0,
        contact_wait_s: None,
        max_carrier_offset_m: 0.0,
        sim_s: 0.0,
        error: None,
    };
    if let Err(e) = fly_into(trial, seed, d, &mut r) {
        r.outcome = Outcome::Error;
        r.error = Some(e.to_string());
    }
    r
}

fn fly_into(trial: &Trial, seed: u64, d: &Disturbances, r: &mut Run) -> Result<(), TrialError> {
    let arena = trial.arena_config(d);
    let cz = perch_arena::contact_z_r(&perch_arena::CARRIER_1, &perch_arena::ANT_R);
    let gc = trial.guidance_config(cz, d);
    let sc = safety_config(cz);
    let hover = gc.target_hover_ned;
    // the arena's own RNG on a stream of its own (the draw came from `seed`)
    let mut f = Flight::with_configs(arena, gc, seed ^ 0x5EED_A7EA, Some(&sc))?;
    f.latency = d.latency(seed ^ 0x11A7_E5C7);
    f.to_ready(trial.law)?;
    // the initial offset and velocity: a push in Ready, then back to Ready if it left it
    if d.push.secs > 0.0 {
        f.arena.set_external_force(BODY_FOLLOWER, d.push.force_n)?;
        f.for_s(d.push.secs, |_| {});
        f.arena.set_external_force(BODY_FOLLOWER, [0.0; 3])?;
        if f.g.phase() != Phase::Ready {
            f.until_phase(Phase::Ready)?;
        }
    }
    f.land(trial.law)?;
    // on a carrier's line the landing may wait for a straight leg: t_0 is its start
    if f.g.phase() == Phase::Ready {
        f.until_phase(Phase::Landing)?;
    }
    let t0_ns = f.now_ns().saturating_sub(crate::PERIOD_NS);
    let end_ns = t0_ns + (LANDING_BUDGET_S * 1e9) as u64;
    let mut holds = 0u32;
    let mut was_hold = false;
    let mut truth_contact: Option<f64> = None;
    let mut truth_contact_t: Option<f64> = None;
    let mut detected_ns: Option<u64> = None;
    // the vertical velocities (NED, down +) of [carrier, follower] at the previous tick
    let mut before = [0.0f64; 2];
    let mut at_contact: Option<[f64; 2]> = None;
    r.outcome = Outcome::Timeout;
    loop {
        let now = f.now_ns();
        let t = now.saturating_sub(t0_ns) as f64 * 1e-9;
        let truth = f.arena.truth();
        if truth_contact.is_none() && truth.touchdown_sim_ns > t0_ns {
            truth_contact = Some(truth.touchdown_dz_r.abs());
            truth_contact_t = Some(truth.touchdown_sim_ns.saturating_sub(t0_ns) as f64 * 1e-9);
            r.off_platform |= truth.off_platform != 0;
            at_contact = Some(before);
            r.h_tf_at_contact_m = Some(f.true_h_tf());
            r.contact_before_reference = detected_ns.is_none() && f.g.landing_time_s().is_none();
        }
        before = [
            truth.bodies[BODY_TARGET].velocity[2],
            truth.bodies[BODY_FOLLOWER].velocity[2],
        ];
        if detected_ns.is_none() {
            r.max_h_tf_m = r.max_h_tf_m.max(f.true_h_tf());
            let c = truth.bodies[BODY_TARGET].position;
            let off = (c[0] - hover[0]).hypot(c[1] - hover[1]);
            r.max_carrier_offset_m = r.max_carrier_offset_m.max(off);
        }
        if let Some(td) = detected_ns {
            let waited = now.saturating_sub(td) as f64 * 1e-9;
            if truth_contact.is_some() || waited >= TRUTH_CONTACT_WAIT_S {
                break;
            }
        } else {
            let phase = f.g.phase();
            let hold = phase == Phase::Hold;
            if hold && !was_hold {
                holds += 1;
            }
            was_hold = hold;
            let safety_abort = f
                .verdict()
                .is_some_and(|v| v.state == SafetyState::Abort as u8);
            if phase == Phase::Abort || safety_abort {
                r.outcome = Outcome::Aborted;
                break;
            }
            if matches!(phase, Phase::Touchdown | Phase::Landed) {
                r.outcome = Outcome::Landed;
                detected_ns = Some(now);
                let rep = f.g.last_report().copied();
                r.t_land_s = rep.map(|p| p.t_land_s);
                holds = holds.max(rep.map_or(0, |p| p.holds));
                r.contact_wait_s = match (r.t_land_s, f.g.landing_time_s()) {
                    (Some(tl), Some(tr)) => Some((tl - tr).max(0.0)),
                    (Some(_), None) => Some(0.0),
                    _ => None,
                };
                continue;
            }
            if now >= end_ns {
                break;
            }
        }
        f.arena
            .set_external_force(BODY_FOLLOWER, d.follower_force(t))?;
        f.arena
            .set_external_force(BODY_TARGET, d.carrier_force(t))?;
        f.mocap_fault = if d.dropout(t) {
            MocapFault::Dropout
        } else {
            MocapFault::None
        };
        f.tick();
    }
    r.holds = holds;
    r.sim_s = f.t();
    r.off_platform |= f.arena.truth().off_platform != 0;
    if r.outcome == Outcome::Landed {
        r.touchdown_speed_mps = truth_contact;
        r.t_contact_s = truth_contact_t;
        r.carrier_climb_at_contact_mps = at_contact.map(|v| 0.0 - v[0]);
        r.follower_descent_at_contact_mps = at_contact.map(|v| v[1]);
    }
    Ok(())
}

/// Flies `runs` landings of every trial, run `i` of each with the disturbances of
/// [`run_seed`]`(seed, i)` (with `calm`, [`Disturbances::calm`]; the arena still seeded from
/// it), on `threads` threads; the runs of each trial in order.
pub fn run_trials(
    trials: &[Trial],
    runs: u64,
    seed: u64,
    threads: usize,
    calm: bool,
) -> Vec<Vec<Run>> {
    let jobs: Vec<(usize, u64)> = (0..trials.len())
        .flat_map(|k| (0..runs).map(move |i| (k, i)))
        .collect();
    let next = AtomicUsize::new(0);
    let done: Mutex<Vec<(usize, Run)>> = Mutex::new(Vec::with_capacity(jobs.len()));
    std::thread::scope(|s| {
        for _ in 0..threads.max(1) {
            s.spawn(|| loop {
                let j = next.fetch_add(1, Ordering::Relaxed);
                let Some(&(k, i)) = jobs.get(j) else {
                    break;
                };
                let rs = run_seed(seed, i);
                let d = if calm {
                    Disturbances::calm()
                } else {
                    Disturbances::draw(&mut ChaCha8Rng::seed_from_u64(rs))
                };
                let r = fly(&trials[k], i, rs, &d);
                if let Ok(mut v) = done.lock() {
                    v.push((k, r));
                }
            });
        }
    });
    let mut out: Vec<Vec<Run>> = vec![Vec::new(); trials.len()];
    let all = done.into_inner().unwrap_or_else(|e| e.into_inner());
    for (k, r) in all {
        out[k].push(r);
    }
    for v in &mut out {
        v.sort_by_key(|r| r.run);
    }
    out
}

/// p50, p95 and max of a sample (nearest rank; None when empty).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Stats {
    /// Median.
    pub p50: Option<f64>,
    /// 95th percentile.
    pub p95: Option<f64>,
    /// Largest.
    pub max: Option<f64>,
}

impl Stats {
    /// Of these values (NaNs ignored).
    pub fn of(values: impl IntoIterator<Item = f64>) -> Self {
        let mut v: Vec<f64> = values.into_iter().filter(|x| !x.is_nan()).collect();
        v.sort_by(f64::total_cmp);
        let rank = |p: f64| -> Option<f64> {
            if v.is_empty() {
                return None;
            }
            let k = ((p * v.len() as f64).ceil() as usize).clamp(1, v.len());
            Some(v[k - 1])
        };
        // 0.1 ms, 0.1 mm, 0.1 mm/s: what the figures can mean, and readable JSON
        let r4 = |x: Option<f64>| x.map(|x| (x * 1e4).round() / 1e4);
        Self {
            p50: r4(rank(0.50)),
            p95: r4(rank(0.95)),
            max: r4(v.last().copied()),
        }
    }
}

/// One law's distribution (one JSON line of `--json`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// The law.
    pub law: String,
    /// type_mask 2048 (true) or 2552.
    pub feed_forward: bool,
    /// Landings flown.
    pub runs: u64,
    /// Contacts detected by guidance.
    pub landed: u64,
    /// Aborted by guidance or safety.
    pub aborts: u64,
    /// Neither within the budget.
    pub timeouts: u64,
    /// Never got to Land.
    pub errors: u64,
    /// Landings with at least one hold.
    pub holds: u64,
    /// Contacts not wholly on the platform (truth).
    pub off_platform: u64,
    /// t_l - t_0 of the landings, s.
    pub t_land_s: Stats,
    /// |dz_r(t_l)| at the first true contact, m/s.
    pub touchdown_speed_mps: Stats,
    /// The follower's true downward speed just before the first contact, m/s.
    pub follower_descent_at_contact_mps: Stats,
    /// The carrier's true upward speed then, m/s (negative: it was sinking away).
    pub carrier_climb_at_contact_mps: Stats,
    /// The true H_tf at the first contact, m.
    pub h_tf_at_contact_m: Stats,
    /// The carrier's path (`hover`, `line`, `circle`).
    pub carrier_path: String,
    /// Its speed along the path, m/s (0 at a hover).
    pub carrier_speed_mps: f64,
    /// Landings whose first contact came before the reference reached the deck.
    pub contacts_before_reference: u64,
    /// t_0 to the first true contact, s.
    pub t_contact_s: Stats,
    /// Largest true H_tf of each run, m.
    pub max_h_tf_m: Stats,
    /// The reference's touchdown to the detected contact, s.
    pub contact_wait_s: Stats,
    /// The seed.
    pub seed: u64,
    /// The preset.
    pub preset: String,
    /// The arena's turbulence was on (`--turbulence`).
    pub turbulence: bool,
}

/// The distribution of one trial's runs.
pub fn summarize(trial: &Trial, runs: &[Run], seed: u64) -> Summary {
    let count = |p: &dyn Fn(&Run) -> bool| runs.iter().filter(|r| p(r)).count() as u64;
    Summary {
        law: trial.law.as_str().to_string(),
        feed_forward: trial.feed_forward,
        runs: runs.len() as u64,
        landed: count(&|r| r.outcome == Outcome::Landed),
        aborts: count(&|r| r.outcome == Outcome::Aborted),
        timeouts: count(&|r| r.outcome == Outcome::Timeout),
        errors: count(&|r| r.outcome == Outcome::Error),
        holds: count(&|r| r.holds > 0),
        off_platform: count(&|r| r.off_platform),
        t_land_s: Stats::of(runs.iter().filter_map(|r| r.t_land_s)),
        touchdown_speed_mps: Stats::of(runs.iter().filter_map(|r| r.touchdown_speed_mps)),
        follower_descent_at_contact_mps: Stats::of(
            runs.iter()
                .filter_map(|r| r.follower_descent_at_contact_mps),
        ),
        carrier_climb_at_contact_mps: Stats::of(
            runs.iter().filter_map(|r| r.carrier_climb_at_contact_mps),
        ),
        h_tf_at_contact_m: Stats::of(runs.iter().filter_map(|r| r.h_tf_at_contact_m)),
        carrier_path: trial.carrier.0.as_str().to_string(),
        carrier_speed_mps: if trial.carrier.0 == PathKind::Hover {
            0.0
        } else {
            trial.carrier.1
        },
        contacts_before_reference: count(&|r| {
            r.outcome == Outcome::Landed && r.contact_before_reference
        }),
        t_contact_s: Stats::of(runs.iter().filter_map(|r| r.t_contact_s)),
        max_h_tf_m: Stats::of(runs.iter().map(|r| r.max_h_tf_m)),
        contact_wait_s: Stats::of(runs.iter().filter_map(|r| r.contact_wait_s)),
        seed,
        preset: trial.preset.name.to_string(),
        turbulence: trial.turbulence,
    }
}

/// The summary as one JSON line.
pub fn to_json(s: &Summary) -> String {
    serde_json::to_string(s).unwrap_or_else(|e| format!("{{\"error\":\"{e}\"}}"))
}

fn fmt3(s: &Stats, unit_digits: usize) -> String {
    let f = |x: Option<f64>| x.map_or("-".to_string(), |v| format!("{v:.unit_digits$}"));
    format!("{}/{}/{}", f(s.p50), f(s.p95), f(s.max))
}

/// The readable table: one row per law.
pub fn table(sums: &[Summary]) -> String {
    let mut out = String::new();
    out.push_str(&format!(
        "{:<15} {:>4} {:>5} {:>6} {:>6} {:>5} {:>5} {:>4} {:>18} {:>18} {:>18} {:>18}\n",
        "law",
        "ff",
        "runs",
        "landed",
        "aborts",
        "t/out",
        "holds",
        "off",
        "t_l-t_0 s",
        "|dz_r(t_l)| m/s",
        "max H_tf m",
        "contact wait s"
    ));
    out.push_str(&format!(
        "{:<15} {:>4} {:>5} {:>6} {:>6} {:>5} {:>5} {:>4} {:>18} {:>18} {:>18} {:>18}\n",
        "", "", "", "", "", "", "", "", "p50/p95/max", "p50/p95/max", "p50/p95/max", "p50/p95/max"
    ));
    for s in sums {
        out.push_str(&format!(
            "{:<15} {:>4} {:>5} {:>6} {:>6} {:>5} {:>5} {:>4} {:>18} {:>18} {:>18} {:>18}\n",
            s.law,
            if s.feed_forward { "on" } else { "off" },
            s.runs,
            s.landed,
            s.aborts,
            s.timeouts + s.errors,
            s.holds,
            s.off_platform,
            fmt3(&s.t_land_s, 2),
            fmt3(&s.touchdown_speed_mps, 3),
            fmt3(&s.max_h_tf_m, 3),
            fmt3(&s.contact_wait_s, 2),
        ));
    }
    out.push_str(&format!(
        "\n{:<15} {:>4} {:>6} {:>18} {:>18} {:>18}\n{:<15} {:>4} {:>6} {:>18} {:>18} {:>18}\n",
        "at the contact",
        "ff",
        "early",
        "follower down m/s",
        "carrier up m/s",
        "H_tf m",
        "",
        "",
        "",
        "p50/p95/max",
        "p50/p95/max",
        "p50/p95/max"
    ));
    for s in sums {
        out.push_str(&format!(
            "{:<15} {:>4} {:>6} {:>18} {:>18} {:>18}\n",
            s.law,
            if s.feed_forward { "on" } else { "off" },
            s.contacts_before_reference,
            fmt3(&s.follower_descent_at_contact_mps, 3),
            fmt3(&s.carrier_climb_at_contact_mps, 3),
            fmt3(&s.h_tf_at_contact_m, 3),
        ));
    }
    if let Some(s) = sums.first() {
        out.push_str(&format!(
            "seed {}, preset {}, turbulence {}, carrier {}{}; ff on = type_mask 2048, off = 2552; t/out = timeouts + runs that never reached Land; early = first contact before the reference reached the deck; follower down, carrier up = true vertical speeds 0-10 ms before the first contact\n",
            s.seed,
            s.preset,
            if s.turbulence { "on" } else { "off" },
            s.carrier_path,
            if s.carrier_speed_mps > 0.0 {
                format!(" at {} m/s", s.carrier_speed_mps)
            } else {
                String::new()
            }
        ));
    }
    out
}

fn register_fonts() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        use plotters::style::FontStyle;
        // a failure shows as missing text, not as an error (the bars are the figure)
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            dejavu::sans::regular(),
        );
    });
}

fn histogram_bins(v: &[f64], bins: usize) -> (f64, f64, Vec<u32>) {
    let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let (lo, hi) = if !lo.is_finite() {
        (0.0, 1.0)
    } else if hi - lo < 1e-9 {
        (lo - 0.05 * lo.abs().max(0.1), hi + 0.05 * hi.abs().max(0.1))
    } else {
        let pad = (hi - lo) * 0.02;
        (lo - pad, hi + pad)
    };
    let w = (hi - lo) / bins as f64;
    let mut counts = vec![0u32; bins];
    for x in v {
        let k = (((x - lo) / w) as usize).min(bins - 1);
        counts[k] += 1;
    }
    (lo, hi, counts)
}

/// The figure of one law: histograms of t_l - t_0 and |dz_r(t_l)|, and t_l against the speed.
pub fn plot(path: &Path, s: &Summary, runs: &[Run]) -> Result<(), String> {
    use plotters::prelude::*;
    register_fonts();
    let pts: Vec<(f64, f64)> = runs
        .iter()
        .filter_map(|r| Some((r.t_land_s?, r.touchdown_speed_mps?)))
        .collect();
    let tl: Vec<f64> = pts.iter().map(|p| p.0).collect();
    let sp: Vec<f64> = pts.iter().map(|p| p.1).collect();
    let root = BitMapBackend::new(path, (1500, 520)).into_drawing_area();
    let e = |e: &dyn std::fmt::Display| format!("{}: {e}", path.display());
    root.fill(&WHITE).map_err(|x| e(&x))?;
    let title = format!(
        "{} ({}), preset {}, seed {}: {} runs, {} landed, {} aborts, {} holds, {} off the platform",
        s.law,
        if s.feed_forward {
            "feed-forward, 2048"
        } else {
            "position only, 2552"
        },
        s.preset,
        s.seed,
        s.runs,
        s.landed,
        s.aborts,
        s.holds,
        s.off_platform
    );
    let root = root.titled(&title, ("sans-serif", 20)).map_err(|x| e(&x))?;
    let panels = root.split_evenly((1, 3));
    for (k, (area, data, label)) in [
        (&panels[0], &tl, "t_l - t_0 (s)"),
        (&panels[1], &sp, "|dz_r(t_l)| true (m/s)"),
    ]
    .into_iter()
    .enumerate()
    {
        let (lo, hi, counts) = histogram_bins(data, 20);
        let top = counts.iter().copied().max().unwrap_or(0).max(1);
        let mut c = ChartBuilder::on(area)
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(45)
            .caption(
                {
                    let st = if k == 0 {
                        &s.t_land_s
                    } else {
                        &s.touchdown_speed_mps
                    };
                    let f = |x: Option<f64>| x.map_or("-".to_string(), |v| format!("{v:.3}"));
                    format!(
                        "{}: p50 {}, p95 {}",
                        if k == 0 {
                            "landing time"
                        } else {
                            "touchdown speed"
                        },
                        f(st.p50),
                        f(st.p95)
                    )
                },
                ("sans-serif", 18),
            )
            .build_cartesian_2d(lo..hi, 0u32..(top + top / 10 + 1))
            .map_err(|x| e(&x))?;
        c.configure_mesh()
            .x_desc(label)
            .y_desc("landings")
            .label_style(("sans-serif", 14))
            .draw()
            .map_err(|x| e(&x))?;
        let w = (hi - lo) / counts.len() as f64;
        c.draw_series(counts.iter().enumerate().map(|(i, &n)| {
            let x0 = lo + i as f64 * w;
            Rectangle::new([(x0, 0), (x0 + w * 0.92, n)], BLUE.mix(0.6).filled())
        }))
        .map_err(|x| e(&x))?;
    }
    let (xl, xh, _) = histogram_bins(&tl, 1);
    let (_, yh, _) = histogram_bins(&sp, 1);
    let mut c = ChartBuilder::on(&panels[2])
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(55)
        .caption("landing time against touchdown speed", ("sans-serif", 18))
        .build_cartesian_2d(xl..xh, 0.0..yh.max(0.01))
        .map_err(|x| e(&x))?;
    c.configure_mesh()
        .x_desc("t_l - t_0 (s)")
        .y_desc("|dz_r(t_l)| (m/s)")
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|x| e(&x))?;
    c.draw_series(
        pts.iter()
            .map(|&(x, y)| Circle::new((x, y), 3, RED.mix(0.6).filled())),
    )
    .map_err(|x| e(&x))?;
    root.present().map_err(|x| e(&x))?;
    Ok(())
}

/// `--out DIR`: DIR/trials.json (the JSON lines), DIR/runs-<law>.jsonl (every run, one a line)
/// and DIR/trials-<law>.png.
pub fn write_out(
    dir: &Path,
    sums: &[Summary],
    runs: &[Vec<Run>],
) -> Result<Vec<std::path::PathBuf>, String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let json: String = sums.iter().map(|s| to_json(s) + "\n").collect();
    let jp = dir.join("trials.json");
    std::fs::write(&jp, json).map_err(|e| format!("{}: {e}", jp.display()))?;
    let mut written = vec![jp];
    for (s, r) in sums.iter().zip(runs) {
        let rp = dir.join(format!("runs-{}.jsonl", s.law));
        let lines: String = r
            .iter()
            .filter_map(|x| serde_json::to_string(x).ok())
            .map(|l| l + "\n")
            .collect();
        std::fs::write(&rp, lines).map_err(|e| format!("{}: {e}", rp.display()))?;
        written.push(rp);
        let p = dir.join(format!("trials-{}.png", s.law));
        plot(&p, s, r)?;
        written.push(p);
    }
    Ok(written)
}
