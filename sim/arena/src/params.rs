//! PX4 parameters as the arena's autopilots hold them and serve them over MAVLink's parameter
//! protocol (PARAM_REQUEST_READ by name or index, PARAM_REQUEST_LIST, PARAM_SET, each answered
//! with PARAM_VALUE), as PX4's `mavlink_parameters.cpp` does.
//!
//! One table ([`PARAMS`]: name, MAVLink type, default, meaning) generates the typed
//! [`Px4Params`] that the controller and commander read, the `[arena.px4]` keys, and the
//! parameter protocol's index order. Values are `f64` in the struct; an INT32 parameter holds a
//! whole number.
//!
//! **Encoding (PX4's, MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE):** PARAM_VALUE's
//! `param_value` is a float; for a MAV_PARAM_TYPE_INT32 parameter PX4 puts the int32's four
//! bytes in it (`memcpy`, not a conversion), so 15 travels as the float whose bits are
//! 0x0000000F. The arena does the same ([`encode_value`] / [`decode_value`]); pymavlink hands
//! the float as is, so a Python peer unpacks it with `struct.unpack('<i', struct.pack('<f', v))`.
//! PARAM_SET is taken in the same encoding, for the type the table declares; a PARAM_SET whose
//! type differs, with a non-finite REAL32, or naming no parameter is refused (counted, answered
//! with the unchanged value when the name is known, silent otherwise, as PX4).

use serde::Deserialize;

/// The MAVLink type of a parameter (the two PX4 uses).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParamType {
    /// MAV_PARAM_TYPE_INT32 (6), sent bytewise.
    Int32,
    /// MAV_PARAM_TYPE_REAL32 (9).
    Real32,
}

impl ParamType {
    /// MAV_PARAM_TYPE value.
    pub fn mav(self) -> u8 {
        match self {
            ParamType::Int32 => 6,
            ParamType::Real32 => 9,
        }
    }
}

/// A value as PARAM_VALUE's float field carries it (bytewise for INT32).
pub fn encode_value(ty: ParamType, v: f64) -> f32 {
    match ty {
        ParamType::Int32 => f32::from_bits(v.round() as i32 as u32),
        ParamType::Real32 => v as f32,
    }
}

/// The inverse of [`encode_value`].
pub fn decode_value(ty: ParamType, raw: f32) -> f64 {
    match ty {
        ParamType::Int32 => raw.to_bits() as i32 as f64,
        ParamType::Real32 => raw as f64,
    }
}

macro_rules! px4_params {
    ($( $(#[doc = $doc:literal])+ $name:ident : $ty:ident = $def:expr ),+ $(,)?) => {
        /// `[arena.px4]` (and a vehicle's `params = { ... }`): PX4 parameters, PX4's defaults
        /// (v1.14) unless stated, for a vehicle set up to fly on mocap. Every field is also
        /// served over MAVLink (see the module docs); [`PARAMS`] lists them in index order.
        #[derive(Debug, Clone, Copy, Deserialize)]
        #[serde(deny_unknown_fields, default)]
        #[allow(non_snake_case)]
        pub struct Px4Params {
            $( $(#[doc = $doc])+ pub $name: f64, )+
        }

        impl Default for Px4Params {
            fn default() -> Self {
                Self { $( $name: $def, )+ }
            }
        }

        /// Every parameter: (name, type), in PARAM_VALUE index order.
        pub const PARAMS: &[(&str, ParamType)] = &[ $( (stringify!($name), ParamType::$ty) ),+ ];

        impl Px4Params {
            /// The value of the parameter `name`.
            pub fn get(&self, name: &str) -> Option<f64> {
                match name {
                    $( stringify!($name) => Some(self.$name), )+
                    _ => None,
                }
            }
            /// Sets the parameter `name`; false when there is none.
            pub fn set(&mut self, name: &str, v: f64) -> bool {
                match name {
                    $( stringify!($name) => { self.$name = v; true } )+
                    _ => false,
                }
            }
        }
    };
}

px4_params! {
    /// Position P gain, horizontal, 1/s.
    MPC_XY_P: Real32 = 0.95,
    /// Position P gain, vertical, 1/s.
    MPC_Z_P: Real32 = 1.0,
    /// Velocity P gain, horizontal, (m/s²)/(m/s).
    MPC_XY_VEL_P_ACC: Real32 = 1.8,
    /// Velocity I gain, horizontal.
    MPC_XY_VEL_I_ACC: Real32 = 0.4,
    /// Velocity D gain, horizontal.
    MPC_XY_VEL_D_ACC: Real32 = 0.2,
    /// Velocity P gain, vertical.
    MPC_Z_VEL_P_ACC: Real32 = 4.0,
    /// Velocity I gain, vertical.
    MPC_Z_VEL_I_ACC: Real32 = 2.0,
    /// Velocity D gain, vertical.
    MPC_Z_VEL_D_ACC: Real32 = 0.0,
    /// Largest horizontal velocity, m/s.
    MPC_XY_VEL_MAX: Real32 = 12.0,
    /// Largest upward velocity, m/s.
    MPC_Z_VEL_MAX_UP: Real32 = 3.0,
    /// Largest downward velocity, m/s (offboard velocity set-points are clamped to it).
    MPC_Z_VEL_MAX_DN: Real32 = 1.5,
    /// Horizontal acceleration of the auto modes (hold, land), m/s² (not applied to offboard
    /// setpoints, as in PX4).
    MPC_ACC_HOR: Real32 = 3.0,
    /// Largest tilt in the air, degrees.
    MPC_TILTMAX_AIR: Real32 = 45.0,
    /// Least collective thrust, normalised.
    MPC_THR_MIN: Real32 = 0.12,
    /// Largest collective thrust, normalised.
    MPC_THR_MAX: Real32 = 1.0,
    /// Descent speed of AUTO.LAND, m/s.
    MPC_LAND_SPEED: Real32 = 0.7,
    /// Yaw P gain (attitude loop), 1/s.
    MC_YAW_P: Real32 = 2.8,
    /// Largest yaw rate, deg/s.
    MC_YAWRATE_MAX: Real32 = 200.0,
    /// Offboard loss timeout, s.
    COM_OF_LOSS_T: Real32 = 1.0,
    /// Failsafe reaction delay (hold before the action), s.
    COM_FAIL_ACT_T: Real32 = 5.0,
    /// Disarm this long after a landing, s (<= 0: never).
    COM_DISARM_LAND: Real32 = 2.0,
    /// Disarm this long after arming without a take-off, s.
    COM_DISARM_PRFLT: Real32 = 10.0,
    /// External vision delay that EKF2 assumes, ms.
    EKF2_EV_DELAY: Real32 = 5.0,
    /// Vision older than this makes the local position invalid, s (not a PX4 parameter: an
    /// engineering estimate of EKF2's dead-reckoning with a lost vision aid; served anyway).
    EKF2_EV_TIMEOUT: Real32 = 0.3,
    /// Land detector: largest vertical speed when landed, m/s.
    LNDMC_Z_VEL_MAX: Real32 = 0.25,
    /// Land detector: time the landed conditions must hold, s.
    LNDMC_TRIG_TIME: Real32 = 1.0,
    /// External vision aiding, a bitmask: 1 horizontal position, 2 vertical position,
    /// 4 velocity, 8 yaw (PX4 v1.14's default 15). Honoured: without bit 1 vision is not fused
    /// (no local position); without bit 2 the height comes from the barometer (0.3 m off the
    /// vision origin, see [`BARO_OFFSET_M`]).
    EKF2_EV_CTRL: Int32 = 15.0,
    /// EKF2's height reference: 0 baro, 1 GNSS, 2 range, 3 vision. PX4's default is 0 (baro);
    /// the arena's vehicles are set up for the lab: 3 (reported, not otherwise modelled:
    /// vision height is fused as an aid whenever EKF2_EV_CTRL has bit 2).
    EKF2_HGT_REF: Int32 = 3.0,
    /// The failsafe on offboard loss while RC is available: 0 Position, 1 Altitude, 2 Manual,
    /// 3 Return, 4 Land, 5 Hold, 6 Terminate, 7 Disarm (reported; the arena always holds, then
    /// lands after COM_FAIL_ACT_T).
    COM_OBL_RC_ACT: Int32 = 5.0,
    /// Manual control input: 0 RC, 1 MAVLink joystick, 2 RC and joystick with fallback, 3 RC or
    /// joystick (first wins), 4 none (stick input disabled). Honoured: the arena has no RC, so
    /// 0-3 refuse arming ("no manual control input"), as PX4 does without a transmitter.
    COM_RC_IN_MODE: Int32 = 4.0,
    /// The vehicle's MAVLink system id. Set by `[[arena.vehicle]] system_id` unless the
    /// vehicle's `params` override it; the vehicle speaks with it.
    MAV_SYS_ID: Int32 = 1.0,
}

/// The barometer's zero relative to the vision origin when EKF2 takes its height from the baro
/// (EKF2_EV_CTRL without bit 2), m: an engineering value for the difference between where the
/// EKF started and the mocap origin (a real baro also drifts and is pushed by the downwash).
pub const BARO_OFFSET_M: f64 = 0.3;

/// The type of a parameter.
pub fn param_type(name: &str) -> Option<ParamType> {
    PARAMS.iter().find(|(n, _)| *n == name).map(|(_, t)| *t)
}

/// The index of a parameter in [`PARAMS`].
pub fn param_index(name: &str) -> Option<usize> {
    PARAMS.iter().position(|(n, _)| *n == name)
}

/// A parameter value refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamError {
    /// No such parameter.
    #[error("no PX4 parameter `{0}` in the arena's table")]
    Unknown(String),
    /// Not a finite number, or not whole for an INT32.
    #[error("{name} = {value}: {why}")]
    Value {
        /// The parameter.
        name: String,
        /// The value.
        value: f64,
        /// Why.
        why: &'static str,
    },
}

/// Checks a value for a parameter of the table.
pub fn check_value(name: &str, value: f64) -> Result<ParamType, ParamError> {
    let ty = param_type(name).ok_or_else(|| ParamError::Unknown(name.into()))?;
    let bad = |why| ParamError::Value {
        name: name.into(),
        value,
        why,
    };
    if !value.is_finite() {
        return Err(bad("must be finite"));
    }
    if ty == ParamType::Int32
        && (value.fract() != 0.0 || value < i32::MIN as f64 || value > i32::MAX as f64)
    {
        return Err(bad("an INT32 parameter takes a whole number"));
    }
    Ok(ty)
}

#[cfg(test)]
#[allow(clippy::float_cmp, clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn int32_travels_bytewise_and_real32_as_a_float() {
        let raw = encode_value(ParamType::Int32, 15.0);
        assert_eq!(raw.to_bits(), 15);
        assert_eq!(decode_value(ParamType::Int32, raw), 15.0);
        assert_eq!(
            decode_value(ParamType::Int32, encode_value(ParamType::Int32, -1.0)),
            -1.0
        );
        assert_eq!(encode_value(ParamType::Real32, 1.5), 1.5);
        assert_eq!(decode_value(ParamType::Real32, 0.7), 0.7f32 as f64);
    }

    #[test]
    fn the_table_and_the_struct_agree() {
        let mut p = Px4Params::default();
        for (i, (name, _)) in PARAMS.iter().enumerate() {
            assert!(p.get(name).is_some(), "{name}");
            assert_eq!(param_index(name), Some(i));
            assert!(p.set(name, 2.0));
            assert_eq!(p.get(name), Some(2.0));
        }
        assert!(!p.set("NO_SUCH", 1.0));
        assert_eq!(p.get("NO_SUCH"), None);
        assert!(
            PARAMS.iter().all(|(n, _)| n.len() <= 16),
            "param ids are 16 bytes"
        );
    }

    #[test]
    fn bad_values_are_refused_with_the_reason() {
        assert_eq!(check_value("EKF2_EV_CTRL", 11.0), Ok(ParamType::Int32));
        assert!(matches!(
            check_value("EKF2_EV_CTRL", 1.5),
            Err(ParamError::Value { .. })
        ));
        assert!(matches!(
            check_value("COM_OF_LOSS_T", f64::NAN),
            Err(ParamError::Value { .. })
        ));
        let e = check_value("EKF2_AID_MASK", 1.0).unwrap_err();
        assert_eq!(
            e.to_string(),
            "no PX4 parameter `EKF2_AID_MASK` in the arena's table"
        );
    }
}
