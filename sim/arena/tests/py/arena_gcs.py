"""A user's ground station against perch-arena: decodes the arena's NatNet stream with the
official NatNet SDK client (PyPI natnetsdk), forwards the pose as vision over MAVLink with
pymavlink, streams setpoints, switches to OFFBOARD, arms, climbs 1 m, lands. Prints one JSON
line of what it saw.

usage: arena_gcs.py MAV_PORT NATNET_PORT BODY_ID SYSID NATNET_MAJOR NATNET_MINOR
"""
import contextlib, io, json, math, socket, sys, time

from pymavlink import mavutil
from natnetsdk.NatNetClient import NatNetClient

mav_port, natnet_port, body_id, sysid, major, minor = [int(a) for a in sys.argv[1:7]]

client = NatNetClient()
client._NatNetClient__nat_net_requested_version = [major, minor, 0, 0]
poses = {}
client.rigid_body_listener = lambda i, pos, rot: poses.__setitem__(i, (pos, rot))
sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
sock.bind(("127.0.0.1", natnet_port))
sock.setblocking(False)

m = mavutil.mavlink_connection(f"udpout:127.0.0.1:{mav_port}", source_system=255, source_component=190)
out = {"frames": 0, "acks": {}, "max_climb_m": 0.0, "armed_seen": False, "disarmed_after_land": False,
       "landed_state_seen": [], "offboard_seen": False, "first_pose": None, "refused_offboard_first": None}


def ned():
    p = poses.get(body_id)
    if p is None:
        return None
    (x, y, z), _ = p
    return (x, z, -y)  # Motive Y-up -> NED


def pump_natnet():
    while True:
        try:
            data = sock.recv(65536)
        except BlockingIOError:
            return
        with contextlib.redirect_stdout(io.StringIO()):
            client._NatNetClient__process_message(data)
        out["frames"] += 1


def send_setpoint(p):
    m.mav.set_position_target_local_ned_send(0, sysid, 1, mavutil.mavlink.MAV_FRAME_LOCAL_NED,
                                             2552, p[0], p[1], p[2], 0, 0, 0, 0, 0, 0, 0, 0)


def command(cmd, p1=0, p2=0, p3=0):
    m.mav.command_long_send(sysid, 1, cmd, 0, p1, p2, p3, 0, 0, 0, 0)


state = {"armed": False, "mode": 0, "landed": 0, "z": None}


def pump_mav():
    while True:
        msg = m.recv_match(blocking=False)
        if msg is None:
            return
        t = msg.get_type()
        if msg.get_srcSystem() != sysid:
            continue
        if t == "HEARTBEAT":
            state["armed"] = bool(msg.base_mode & 128)
            state["mode"] = msg.custom_mode
        elif t == "COMMAND_ACK":
            out["acks"].setdefault(str(msg.command), []).append(msg.result)
        elif t == "EXTENDED_SYS_STATE":
            state["landed"] = msg.landed_state
            if not out["landed_state_seen"] or out["landed_state_seen"][-1] != msg.landed_state:
                out["landed_state_seen"].append(msg.landed_state)
        elif t == "LOCAL_POSITION_NED":
            state["z"] = msg.z


start = time.monotonic()
last_hb = 0.0
phase = "wait-pose"
hold = None
t_phase = start
deadline = start + 40
while time.monotonic() < deadline:
    now = time.monotonic()
    pump_natnet()
    pump_mav()
    p = ned()
    if now - last_hb > 1.0:
        m.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        last_hb = now
    if p is not None:
        m.mav.vision_position_estimate_send(int(now * 1e6), p[0], p[1], p[2], 0, 0, 0)
    if phase == "wait-pose":
        if p is not None:
            hold = p
            out["first_pose"] = p
            # OFFBOARD before any setpoint: PX4 refuses
            command(176, 1, 6)
            phase, t_phase = "stream", now
    elif phase == "stream":
        send_setpoint(hold)
        if now - t_phase > 1.0:
            out["refused_offboard_first"] = out["acks"].get("176", [None])[0]
            command(176, 1, 6)
            phase, t_phase = "offboard", now
    elif phase == "offboard":
        send_setpoint(hold)
        if state["mode"] == 6 << 16:
            out["offboard_seen"] = True
            command(400, 1)
            phase, t_phase = "arm", now
        elif now - t_phase > 0.5:
            command(176, 1, 6)
            t_phase = now
    elif phase == "arm":
        send_setpoint(hold)
        if state["armed"]:
            out["armed_seen"] = True
            phase, t_phase = "climb", now
        elif now - t_phase > 0.5:
            command(400, 1)
            t_phase = now
    elif phase == "climb":
        target = (hold[0], hold[1], hold[2] - 1.0)
        send_setpoint(target)
        if p is not None:
            out["max_climb_m"] = max(out["max_climb_m"], hold[2] - p[2])
        if now - t_phase > 7.0:
            out["z_after_climb"] = p[2] if p else None
            command(21)
            phase, t_phase = "land", now
    elif phase == "land":
        send_setpoint(hold)
        if not state["armed"]:
            out["disarmed_after_land"] = True
            out["land_s"] = now - t_phase
            out["final_pose"] = p
            break
    time.sleep(0.02)
out["phase"] = phase
print(json.dumps(out))
