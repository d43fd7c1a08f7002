"""A ground station reading and setting the arena's PX4 parameters with pymavlink, as QGC or
MAVSDK would: PARAM_REQUEST_READ by name and by index, PARAM_REQUEST_LIST, PARAM_SET. INT32
values are decoded bytewise (PX4's MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE). Prints one
JSON line of what it got.

usage: param_peer.py MAV_PORT SYSID
"""
import json, struct, sys, time

from pymavlink import mavutil

port, sysid = int(sys.argv[1]), int(sys.argv[2])
m = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255, source_component=190)
INT32, REAL32 = mavutil.mavlink.MAV_PARAM_TYPE_INT32, mavutil.mavlink.MAV_PARAM_TYPE_REAL32


def value(msg):
    if msg.param_type == INT32:
        return struct.unpack("<i", struct.pack("<f", msg.param_value))[0]
    return msg.param_value


def name(msg):
    n = msg.param_id
    return n.decode() if isinstance(n, bytes) else n


def collect(seconds, want=None):
    got = []
    end = time.time() + seconds
    while time.time() < end:
        msg = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.1)
        if msg is None:
            continue
        got.append({"name": name(msg), "value": value(msg), "type": msg.param_type,
                    "index": msg.param_index, "count": msg.param_count,
                    "sysid": msg.get_srcSystem(), "v2": msg.get_header().mlen > 0})
        if want is not None and len(got) >= want:
            break
    return got


# the arena answers the last sender: speak first
end = time.time() + 10
while time.time() < end:
    m.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    if m.recv_match(type="HEARTBEAT", blocking=True, timeout=0.3):
        break

out = {}
m.mav.param_request_read_send(sysid, 1, b"EKF2_EV_CTRL", -1)
out["by_name"] = collect(3, 1)
m.mav.param_request_read_send(sysid, 1, b"", 0)
out["by_index"] = collect(3, 1)
m.mav.param_request_list_send(sysid, 1)
first = collect(3, 1)
out["list"] = first + (collect(5, first[0]["count"] - 1) if first else [])
raw = struct.unpack("<f", struct.pack("<i", 11))[0]
m.mav.param_set_send(sysid, 1, b"EKF2_EV_CTRL", raw, INT32)
out["set_int"] = collect(3, 1)
m.mav.param_set_send(sysid, 1, b"COM_OF_LOSS_T", 0.5, REAL32)
out["set_real"] = collect(3, 1)
m.mav.param_request_read_send(sysid, 1, b"EKF2_EV_CTRL", -1)
out["read_back"] = collect(3, 1)
print(json.dumps(out))
