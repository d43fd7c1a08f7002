//! The `[link]` section of the launch file and its checks.

use crate::wire::{load_key, KeyError, KeyFormat};
use mavlink::ConnectionAddress;
use perch_common::{ConfigError, PipelineFile, RtConfig};
use perch_ipc::{BODY_FOLLOWER, BODY_TARGET, VEHICLES};
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// `[link]`: the ground station's MAVLink identity, the timeouts and the vehicles.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct LinkConfig {
    /// The ground station's own MAVLink system id (255 is QGroundControl's; 1-255).
    pub gcs_system_id: u8,
    /// The ground station's component id (190 = MAV_COMP_ID_MISSIONPLANNER).
    pub gcs_component_id: u8,
    /// No fresh approved command for this long (or one older than this on arrival): repeat the
    /// last approved position with zero feed-forward (a link hold).
    pub command_timeout_ms: u64,
    /// A vehicle whose last HEARTBEAT is older than this is lost (`link_ok = 0`).
    pub heartbeat_timeout_ms: u64,
    /// A mocap frame older than this on arrival (from its receive time) is not forwarded as
    /// vision: PX4 stamps vision on arrival without TIMESYNC, so an old pose would be fused as a
    /// new one. Optional, 100 ms by default.
    #[serde(default = "default_vision_max_age_ms")]
    pub vision_max_age_ms: u64,
    /// Vision to PX4 as `"vision_position_estimate"` (the default) or `"odometry"` (ODOMETRY,
    /// estimator type VISION).
    #[serde(default)]
    pub vision_message: VisionMessage,
    /// Send every Nth mocap frame (by its sequence number: 1, N+1, ...) as vision (1, the
    /// default: every frame, 100 Hz from the arena; PX4 documents 30-50 Hz for EKF2's vision).
    #[serde(default = "default_vision_every")]
    pub vision_every: u32,
    /// ODOMETRY velocity: `"unknown"` (NaN, the default: EKF2 then fuses the pose only) or
    /// `"mocap"` (the mocap's finite-difference velocity, in the body frame).
    #[serde(default)]
    pub odometry_velocity: OdometryVelocity,
    /// Position standard deviation floor, m: sigma = max(mean marker error, floor).
    /// Optional, 0.0005 (0.5 mm).
    #[serde(default = "default_sigma_floor_m")]
    pub vision_sigma_floor_m: f64,
    /// Attitude standard deviation floor, rad: sigma = max(error / vision_lever_m, floor).
    /// Optional, 0.005 (0.3 degree).
    #[serde(default = "default_sigma_floor_rad")]
    pub vision_sigma_floor_rad: f64,
    /// The markers' distance from the body's centre, m: an attitude error of err / lever rad
    /// moves a marker by err. Optional, 0.1.
    #[serde(default = "default_lever_m")]
    pub vision_lever_m: f64,
    /// Retransmissions of a COMMAND_LONG (OFFBOARD, arm, disarm, land, message intervals)
    /// after its first send, until COMMAND_ACK accepts and the heartbeat shows it. Optional, 16:
    /// 8 s at 500 ms, enough for the follower's disarm, which PX4 refuses until its land
    /// detector fires (about 3 s after touchdown), with a Wi-Fi's losses on top.
    #[serde(default = "default_command_retries")]
    pub command_retries: u32,
    /// Between two sends of a COMMAND_LONG, ms. Optional, 500.
    #[serde(default = "default_command_retry_ms")]
    pub command_retry_ms: u64,
    /// Approved setpoints must have flowed this long before OFFBOARD is requested (PX4 wants
    /// the stream first), ms. Optional, 1000.
    #[serde(default = "default_stream_before_offboard_ms")]
    pub stream_before_offboard_ms: u64,
    /// TIMESYNC requests to each vehicle this often, ms (to measure offset and round trip).
    /// Optional, 1000.
    #[serde(default = "default_timesync_period_ms")]
    pub timesync_period_ms: u64,
    /// Rates asked of PX4 with MAV_CMD_SET_MESSAGE_INTERVAL once its heartbeat is seen.
    #[serde(default)]
    pub message_interval_hz: MessageRates,
    /// Real-time settings of the sending thread (see [`RtConfig`]).
    #[serde(default)]
    pub rt: RtConfig,
    /// `[[link.vehicle]]`: one connection per vehicle.
    #[serde(default)]
    pub vehicle: Vec<VehicleConfig>,
}

fn default_vision_max_age_ms() -> u64 {
    100
}
fn default_vision_every() -> u32 {
    1
}
fn default_sigma_floor_m() -> f64 {
    0.0005
}
fn default_sigma_floor_rad() -> f64 {
    0.005
}
fn default_lever_m() -> f64 {
    0.1
}

/// `[link] vision_message`: which MAVLink message carries the vision pose.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum VisionMessage {
    /// VISION_POSITION_ESTIMATE (102): NED position, Euler angles, covariance.
    #[default]
    VisionPositionEstimate,
    /// ODOMETRY (331): frame LOCAL_FRD, child BODY_FRD, quaternion, estimator type VISION.
    Odometry,
}

/// `[link] odometry_velocity`: what ODOMETRY says of the velocity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum OdometryVelocity {
    /// NaN: unknown.
    #[default]
    Unknown,
    /// The mocap's finite-difference velocity, rotated into the body frame.
    Mocap,
}

fn default_command_retries() -> u32 {
    16
}
fn default_command_retry_ms() -> u64 {
    500
}
fn default_stream_before_offboard_ms() -> u64 {
    1000
}
fn default_timesync_period_ms() -> u64 {
    1000
}

/// `[link] message_interval_hz = { extended_sys_state = 5.0, local_position_ned = 30.0 }`:
/// the rates (Hz) asked of each vehicle; 0 leaves the vehicle's own rate.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct MessageRates {
    /// EXTENDED_SYS_STATE (landed state), Hz. Optional, 5.
    #[serde(default = "default_extended_sys_state_hz")]
    pub extended_sys_state: f64,
    /// LOCAL_POSITION_NED (the vehicle's estimate), Hz. Optional, 30.
    #[serde(default = "default_local_position_hz")]
    pub local_position_ned: f64,
}

fn default_extended_sys_state_hz() -> f64 {
    5.0
}
fn default_local_position_hz() -> f64 {
    30.0
}

impl Default for MessageRates {
    fn default() -> Self {
        Self {
            extended_sys_state: default_extended_sys_state_hz(),
            local_position_ned: default_local_position_hz(),
        }
    }
}

/// `[[link.vehicle]]`: one vehicle and the connection to it.
#[derive(Debug, Clone, Deserialize, PartialEq, Eq)]
#[serde(deny_unknown_fields)]
pub struct VehicleConfig {
    /// `"target"` (the carrier: body and setpoint index 0) or `"follower"` (the lander: index 1).
    pub name: String,
    /// A rust-mavlink connection string: `udpout:HOST:PORT`, `udpin:HOST:PORT`,
    /// `udpbcast:HOST:PORT`, `tcpout:HOST:PORT`, `tcpin:HOST:PORT` or `serial:DEVICE:BAUD`.
    pub url: String,
    /// The vehicle's MAVLink system id (PX4's MAV_SYS_ID, 1-255): setpoints are addressed to it
    /// and messages from any other system id on this connection are dropped and counted.
    pub system_id: u8,
    /// The autopilot's component id (1 = MAV_COMP_ID_AUTOPILOT1): setpoints are addressed to it
    /// and only its HEARTBEATs describe the vehicle.
    pub component_id: u8,
    /// MAVLink 2 signing: the file holding this link's secret key (relative paths are from the
    /// launch file's directory). Optional: without it nothing is signed.
    #[serde(default)]
    pub signing_key_file: Option<PathBuf>,
    /// How the key file is written: `"hex"` (64 hex digits, the default), `"raw"` (exactly 32
    /// bytes) or `"passphrase"` (one line, the key is its SHA-256 as MAVProxy and
    /// QGroundControl derive it).
    #[serde(default)]
    pub signing_key_format: KeyFormat,
    /// The link id in our signatures (MAVLink's per-channel id, 0-255). Optional, 0.
    #[serde(default)]
    pub signing_link_id: u8,
    /// Refuse (and count) every unsigned frame from this vehicle. Needs `signing_key_file`.
    /// Optional, false (signed frames are still verified, unsigned ones taken).
    #[serde(default)]
    pub require_signed: bool,
}

/// A link's 32-byte signing key (its Debug output does not show it).
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct SigningKey(pub [u8; 32]);

impl std::fmt::Debug for SigningKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("SigningKey(<32 bytes>)")
    }
}

/// One checked vehicle: its config and the index of its body and setpoint in the pipeline's
/// two-vehicle arrays.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct VehicleSpec {
    /// The config entry.
    pub config: VehicleConfig,
    /// [`BODY_TARGET`] or [`BODY_FOLLOWER`].
    pub index: usize,
    /// The signing key read from `signing_key_file`, if any.
    pub key: Option<SigningKey>,
}

/// The longest duration a `[link]` key may give, ms (an hour).
pub const MAX_DURATION_MS: u64 = 3_600_000;

/// A `[link]` section that does not make sense, naming the key.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LinkConfigError {
    /// No `[[link.vehicle]]` entry.
    #[error("[link]: no [[link.vehicle]] entry: the link needs at least one vehicle")]
    NoVehicle,
    /// A vehicle name that is neither `target` nor `follower`.
    #[error("[link] vehicle[{entry}].name: `{name}` is not a vehicle perch flies (expected `target` or `follower`)")]
    UnknownName {
        /// The entry's position in the file (0-based).
        entry: usize,
        /// The name given.
        name: String,
    },
    /// The same vehicle twice.
    #[error("[link] vehicle[{entry}].name: `{name}` is configured twice")]
    DuplicateName {
        /// The entry's position in the file (0-based).
        entry: usize,
        /// The name given.
        name: String,
    },
    /// A system id of 0 (broadcast) for the GCS or a vehicle.
    #[error("[link] {key}: system id 0 is the broadcast address, not a system (use 1-255)")]
    ZeroSystemId {
        /// The key.
        key: String,
    },
    /// Two vehicles, or a vehicle and the GCS, with one system id.
    #[error("[link] {key}: system id {id} is already used by {other}")]
    DuplicateSystemId {
        /// The key.
        key: String,
        /// The id.
        id: u8,
        /// Who else has it.
        other: String,
    },
    /// A connection string rust-mavlink cannot parse (or whose transport is not built in).
    #[error("[link] vehicle[{entry}].url: `{url}` is not a MAVLink connection string this build understands ({cause}); expected udpout:HOST:PORT, udpin:HOST:PORT, udpbcast:HOST:PORT, tcpout:HOST:PORT, tcpin:HOST:PORT or serial:DEVICE:BAUD")]
    BadUrl {
        /// The entry's position in the file (0-based).
        entry: usize,
        /// The string given.
        url: String,
        /// rust-mavlink's reason.
        cause: String,
    },
    /// A zero timeout.
    #[error("[link] {key}: must be at least 1 ms")]
    ZeroTimeout {
        /// The key.
        key: &'static str,
    },
    /// A duration beyond [`MAX_DURATION_MS`].
    #[error("[link] {key}: {value} ms is more than {MAX_DURATION_MS} ms (an hour)")]
    TimeoutRange {
        /// The key.
        key: &'static str,
        /// The value given.
        value: u64,
    },
    /// The signing key file cannot be used.
    #[error("[link] vehicle[{entry}].signing_key_file: {cause}")]
    Key {
        /// The entry's position in the file (0-based).
        entry: usize,
        /// What is wrong with the file.
        cause: KeyError,
    },
    /// `require_signed = true` without a key.
    #[error("[link] vehicle[{entry}].require_signed: true needs signing_key_file (there is no key to check signatures with)")]
    RequireWithoutKey {
        /// The entry's position in the file (0-based).
        entry: usize,
    },
    /// `vision_every = 0`.
    #[error("[link] vision_every: must be at least 1 (1 = every mocap frame, N = every Nth)")]
    ZeroVisionEvery,
    /// A covariance parameter that is not a positive finite number.
    #[error("[link] {key}: {value} must be a positive finite number")]
    BadSigma {
        /// The key.
        key: &'static str,
        /// The value given.
        value: String,
    },
    /// A message rate that is negative, not finite or above 1 kHz.
    #[error("[link] message_interval_hz.{key}: {value} is not a rate (expected 0 to leave the vehicle's own rate, or 0 < Hz <= 1000)")]
    BadRate {
        /// The key.
        key: &'static str,
        /// The value given (as text, so the error stays `Eq`).
        value: String,
    },
}

/// Loading the link's configuration failed.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// The file or the section could not be read (the message names the file and the key).
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The section reads but does not make sense.
    #[error("{path}: {cause}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        cause: LinkConfigError,
    },
    /// The namespace is not valid.
    #[error("{path}: {cause}")]
    Namespace {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        cause: String,
    },
}

/// The name of the vehicle at `index`.
pub fn vehicle_name(index: usize) -> &'static str {
    match index {
        BODY_TARGET => "target",
        BODY_FOLLOWER => "follower",
        _ => "?",
    }
}

impl LinkConfig {
    /// Checks the section and maps each vehicle to its index (by name, not by position in the
    /// file, so the order of the entries does not matter); reads the signing keys (relative
    /// paths from `base`, the launch file's directory).
    pub fn vehicles(&self, base: &Path) -> Result<Vec<VehicleSpec>, LinkConfigError> {
        if self.vision_every == 0 {
            return Err(LinkConfigError::ZeroVisionEvery);
        }
        for (key, v) in [
            ("vision_sigma_floor_m", self.vision_sigma_floor_m),
            ("vision_sigma_floor_rad", self.vision_sigma_floor_rad),
            ("vision_lever_m", self.vision_lever_m),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(LinkConfigError::BadSigma {
                    key,
                    value: v.to_string(),
                });
            }
        }
        if self.vehicle.is_empty() {
            return Err(LinkConfigError::NoVehicle);
        }
        // every duration: at least 1 ms, at most an hour (ms -> ns never overflows, no
        // timeout wraps to nothing)
        for (key, v) in [
            ("command_timeout_ms", self.command_timeout_ms),
            ("heartbeat_timeout_ms", self.heartbeat_timeout_ms),
            ("vision_max_age_ms", self.vision_max_age_ms),
            ("command_retry_ms", self.command_retry_ms),
            ("stream_before_offboard_ms", self.stream_before_offboard_ms),
            ("timesync_period_ms", self.timesync_period_ms),
        ] {
            if v == 0 {
                return Err(LinkConfigError::ZeroTimeout { key });
            }
            if v > MAX_DURATION_MS {
                return Err(LinkConfigError::TimeoutRange { key, value: v });
            }
        }
        for (key, value) in [
            (
                "extended_sys_state",
                self.message_interval_hz.extended_sys_state,
            ),
            (
                "local_position_ned",
                self.message_interval_hz.local_position_ned,
            ),
        ] {
            if !value.is_finite() || !(0.0..=1000.0).contains(&value) {
                return Err(LinkConfigError::BadRate {
                    key,
                    value: value.to_string(),
                });
            }
        }
        if self.gcs_system_id == 0 {
            return Err(LinkConfigError::ZeroSystemId {
                key: "gcs_system_id".into(),
            });
        }
        let mut out: Vec<VehicleSpec> = Vec::with_capacity(VEHICLES);
        for (entry, v) in self.vehicle.iter().enumerate() {
            let index = match v.name.as_str() {
                "target" => BODY_TARGET,
                "follower" => BODY_FOLLOWER,
                _ => {
                    return Err(LinkConfigError::UnknownName {
                        entry,
                        name: v.name.clone(),
                    })
                }
            };
            if out.iter().any(|o| o.index == index) {
                return Err(LinkConfigError::DuplicateName {
                    entry,
                    name: v.name.clone(),
                });
            }
            let key = format!("vehicle[{entry}].system_id");
            if v.system_id == 0 {
                return Err(LinkConfigError::ZeroSystemId { key });
            }
            if v.system_id == self.gcs_system_id {
                return Err(LinkConfigError::DuplicateSystemId {
                    key,
                    id: v.system_id,
                    other: "the ground station (gcs_system_id)".into(),
                });
            }
            if let Some(o) = out.iter().find(|o| o.config.system_id == v.system_id) {
                return Err(LinkConfigError::DuplicateSystemId {
                    key,
                    id: v.system_id,
                    other: format!("the {}", o.config.name),
                });
            }
            ConnectionAddress::parse_address(&v.url).map_err(|e| LinkConfigError::BadUrl {
                entry,
                url: v.url.clone(),
                cause: e.to_string(),
            })?;
            let key = match &v.signing_key_file {
                Some(file) => {
                    let path = if file.is_absolute() {
                        file.clone()
                    } else {
                        base.join(file)
                    };
                    let key = load_key(&path, v.signing_key_format)
                        .map_err(|cause| LinkConfigError::Key { entry, cause })?;
                    Some(SigningKey(key))
                }
                None if v.require_signed => {
                    return Err(LinkConfigError::RequireWithoutKey { entry })
                }
                None => None,
            };
            out.push(VehicleSpec {
                config: v.clone(),
                index,
                key,
            });
        }
        out.sort_by_key(|s| s.index);
        Ok(out)
    }
}

/// A loaded and checked configuration: the section, its vehicles and the namespace.
#[derive(Debug, Clone)]
pub struct LinkSettings {
    /// The `[link]` section.
    pub config: LinkConfig,
    /// The checked vehicles, by index.
    pub vehicles: Vec<VehicleSpec>,
    /// The pipeline namespace (`PERCH_NS` wins over `[pipeline] namespace`).
    pub namespace: String,
}

impl LinkSettings {
    /// Reads `[link]` from the launch file at `path` and checks it.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, LoadError> {
        let file = PipelineFile::load(path.as_ref())?;
        Self::from_file(&file)
    }

    /// Reads `[link]` from a parsed launch file and checks it.
    pub fn from_file(file: &PipelineFile) -> Result<Self, LoadError> {
        let config: LinkConfig = file.section("link")?;
        let base = file
            .path
            .parent()
            .map(Path::to_path_buf)
            .unwrap_or_default();
        let vehicles = config.vehicles(&base).map_err(|cause| LoadError::Invalid {
            path: file.path.clone(),
            cause,
        })?;
        let namespace = file.namespace().map_err(|cause| LoadError::Namespace {
            path: file.path.clone(),
            cause,
        })?;
        Ok(Self {
            config,
            vehicles,
            namespace,
        })
    }
}
