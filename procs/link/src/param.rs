//! PARAM_VALUE decoding: which of the parameters `perch preflight` checks a PARAM_VALUE
//! carries, and its value. PX4 sends integer parameters bytewise (the int's bytes in the
//! message's float, MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE); ArduPilot casts them.

use mavlink::dialects::common::{MavParamType, PARAM_VALUE_DATA};
use perch_ipc::PREFLIGHT_PARAMS;

/// MAV_AUTOPILOT_ARDUPILOTMEGA: integer parameters cast, not bytewise.
const AUTOPILOT_ARDUPILOT: u8 = 3;

/// The slot of a PARAM_VALUE in [`PREFLIGHT_PARAMS`] and its value, or None for another
/// parameter or a type that does not fit (64-bit). `bytewise`: PX4's encoding of integers.
pub fn decode_param_value(v: &PARAM_VALUE_DATA, bytewise: bool) -> Option<(usize, f64)> {
    let id: [u8; 16] = v.param_id.into();
    let end = id.iter().position(|&b| b == 0).unwrap_or(16);
    let name = std::str::from_utf8(&id[..end]).ok()?;
    let slot = PREFLIGHT_PARAMS.iter().position(|p| *p == name)?;
    let raw = v.param_value;
    let bits = raw.to_bits();
    let value = match v.param_type {
        MavParamType::MAV_PARAM_TYPE_REAL32 => raw as f64,
        MavParamType::MAV_PARAM_TYPE_INT64
        | MavParamType::MAV_PARAM_TYPE_UINT64
        | MavParamType::MAV_PARAM_TYPE_REAL64 => return None,
        _ if !bytewise => raw as f64,
        MavParamType::MAV_PARAM_TYPE_INT32 => bits as i32 as f64,
        MavParamType::MAV_PARAM_TYPE_UINT32 => bits as f64,
        MavParamType::MAV_PARAM_TYPE_INT16 => bits as u16 as i16 as f64,
        MavParamType::MAV_PARAM_TYPE_UINT16 => bits as u16 as f64,
        MavParamType::MAV_PARAM_TYPE_INT8 => bits as u8 as i8 as f64,
        MavParamType::MAV_PARAM_TYPE_UINT8 => bits as u8 as f64,
    };
    value.is_finite().then_some((slot, value))
}

/// True when the vehicle's integers travel bytewise (anything but ArduPilot).
pub fn bytewise(autopilot: u8) -> bool {
    autopilot != AUTOPILOT_ARDUPILOT
}

#[cfg(test)]
#[allow(clippy::float_cmp)]
pub(crate) mod tests {
    use super::*;

    /// A PARAM_VALUE of `name` with the raw float `raw` (the module's tests and preflight's).
    pub(crate) fn value(name: &str, raw: f32, ty: MavParamType) -> PARAM_VALUE_DATA {
        PARAM_VALUE_DATA {
            param_value: raw,
            param_count: 1,
            param_index: 0,
            param_id: name.into(),
            param_type: ty,
        }
    }

    #[test]
    fn integers_decode_bytewise_for_px4_and_cast_for_ardupilot() {
        let v = value(
            "EKF2_EV_CTRL",
            f32::from_bits(15),
            MavParamType::MAV_PARAM_TYPE_INT32,
        );
        assert_eq!(decode_param_value(&v, true), Some((1, 15.0)));
        let v = value("EKF2_EV_CTRL", 15.0, MavParamType::MAV_PARAM_TYPE_INT32);
        assert_eq!(decode_param_value(&v, false), Some((1, 15.0)));
        let v = value(
            "MAV_SYS_ID",
            f32::from_bits(-1i32 as u32),
            MavParamType::MAV_PARAM_TYPE_INT32,
        );
        assert_eq!(decode_param_value(&v, true), Some((0, -1.0)));
        let v = value("COM_OF_LOSS_T", 0.5, MavParamType::MAV_PARAM_TYPE_REAL32);
        assert_eq!(decode_param_value(&v, true), Some((4, 0.5)));
        // another parameter, or a 64-bit type: not ours
        let v = value("SYS_AUTOSTART", 1.0, MavParamType::MAV_PARAM_TYPE_REAL32);
        assert_eq!(decode_param_value(&v, true), None);
        let v = value("COM_OF_LOSS_T", 0.5, MavParamType::MAV_PARAM_TYPE_REAL64);
        assert_eq!(decode_param_value(&v, true), None);
        assert!(bytewise(12) && !bytewise(3));
    }
}
