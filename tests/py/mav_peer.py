#!/usr/bin/env python3
"""A MAVLink 2 vehicle peer for perch's tests, decoding with pymavlink (an independent decoder).

It listens on a UDP port, acts as a PX4 vehicle with a given system id (HEARTBEAT at 1 Hz with
autopilot PX4 and custom_mode OFFBOARD = 6 << 16, optionally EXTENDED_SYS_STATE), replies to
whoever sent it the last datagram, and records every message it receives with its arrival time.
Optionally it also sends heartbeats from a wrong system id and CRC-valid frames with a bad enum
value; with a key (--passphrase: SHA-256 of it, as MAVProxy derives it) it signs what it sends
and verifies what it receives (MAVLink 2 signing), and it can also send unsigned heartbeats,
heartbeats signed with a wrong key and damaged bytes (garbage, truncated, bad CRC, MAVLink 1). It stops after --duration seconds or on SIGTERM/SIGINT and prints a JSON summary on
stdout (the first stdout line, printed at once, is {"port": N}).

Example:
    python mav_peer.py --sysid 2 --armed --wrong-sysid 9 --duration 10
"""

import argparse
import hashlib
import json
import math
import os
import select
import signal
import socket
import sys
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

PX4_CUSTOM_MODE_OFFBOARD = 6 << 16


def clean(v):
    """JSON has no NaN or infinity: they become null."""
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, (list, tuple)):
        return [clean(x) for x in v]
    if isinstance(v, dict):
        return {k: clean(x) for k, x in v.items()}
    return v


def quantiles(values):
    if not values:
        return {"n": 0, "p50": None, "max": None, "min": None}
    s = sorted(values)
    return {"n": len(s), "p50": s[len(s) // 2], "max": s[-1], "min": s[0]}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    ap.add_argument("--port", type=int, default=0, help="UDP port to listen on (0: any free one)")
    ap.add_argument("--sysid", type=int, required=True, help="this vehicle's MAVLink system id")
    ap.add_argument("--compid", type=int, default=1, help="this vehicle's component id (default 1)")
    ap.add_argument("--armed", action="store_true", help="report MAV_MODE_FLAG_SAFETY_ARMED")
    ap.add_argument("--custom-mode", type=int, default=PX4_CUSTOM_MODE_OFFBOARD,
                    help="HEARTBEAT custom_mode (default OFFBOARD = 6 << 16)")
    ap.add_argument("--landed-state", type=int, default=-1,
                    help="send EXTENDED_SYS_STATE with this MAV_LANDED_STATE at 1 Hz (default: none)")
    ap.add_argument("--wrong-sysid", type=int, default=0,
                    help="also send a HEARTBEAT from this system id at 1 Hz (0: none)")
    ap.add_argument("--bad-enum", action="store_true",
                    help="also send a CRC-valid HEARTBEAT with an invalid MAV_TYPE at 1 Hz")
    ap.add_argument("--passphrase", default="",
                    help="MAVLink 2 signing: the key is SHA-256(passphrase); sign what is sent, verify what arrives")
    ap.add_argument("--link-id", type=int, default=0, help="the link id of our signatures (default 0)")
    ap.add_argument("--unsigned", action="store_true",
                    help="also send an unsigned HEARTBEAT (saying armed) at 1 Hz")
    ap.add_argument("--wrong-key", action="store_true",
                    help="also send a HEARTBEAT (saying armed) signed with a wrong key at 1 Hz")
    ap.add_argument("--junk", action="store_true",
                    help="also send at 1 Hz: a garbage datagram, a truncated frame, a frame with a bad CRC, "
                         "a MAVLink 1 HEARTBEAT")
    ap.add_argument("--duration", type=float, default=30.0, help="stop after this many seconds")
    args = ap.parse_args()

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((args.host, args.port))
    port = sock.getsockname()[1]
    print(json.dumps({"port": port}), flush=True)

    stop = {"now": False}

    def on_signal(_sig, _frame):
        stop["now"] = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)

    me = mavlink.MAVLink(None, srcSystem=args.sysid, srcComponent=args.compid)
    wrong = mavlink.MAVLink(None, srcSystem=args.wrong_sysid or 1, srcComponent=args.compid)
    parser = mavlink.MAVLink(None, srcSystem=args.sysid, srcComponent=args.compid)
    parser.robust_parsing = True
    plain = mavlink.MAVLink(None, srcSystem=args.sysid, srcComponent=args.compid)
    v1 = mavlink.MAVLink(None, srcSystem=args.sysid, srcComponent=args.compid)
    forger = mavlink.MAVLink(None, srcSystem=args.sysid, srcComponent=args.compid)
    # pymavlink's (and MAVProxy's) signing timestamp: 10 us units since 2015-01-01
    stamp = int((time.time() - 1420070400) * 100 * 1000)
    if args.passphrase:
        key = hashlib.sha256(args.passphrase.encode()).digest()
        for m, sign in ((me, True), (parser, False)):
            m.signing.secret_key = key
            m.signing.link_id = args.link_id
            m.signing.timestamp = stamp
            m.signing.sign_outgoing = sign
    forger.signing.secret_key = hashlib.sha256(b"not the key").digest()
    forger.signing.link_id = args.link_id
    forger.signing.timestamp = stamp
    forger.signing.sign_outgoing = True

    t0 = time.monotonic()
    peer = None
    next_beat = t0
    counts = {}
    frames_v1 = 0
    bad_data = 0
    senders = set()
    heartbeats, setpoints, vision, odometry = [], [], [], []
    signed_in, link_ids = 0, set()
    sent = {"heartbeat": 0, "wrong_heartbeat": 0, "bad_enum": 0, "extended_sys_state": 0,
            "unsigned": 0, "wrong_key": 0, "garbage": 0, "truncated": 0, "bad_crc": 0, "mavlink1": 0}
    base_mode = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if args.armed:
        base_mode |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED

    while not stop["now"]:
        now = time.monotonic()
        if now - t0 >= args.duration:
            break
        if now >= next_beat:
            next_beat += 1.0
            # the signing clock follows real time, as MAVProxy's and PX4's do (pymavlink alone
            # only counts it up by one a frame; the link refuses frames stamped before it
            # started, which a replay of its previous session is)
            if args.passphrase:
                me.signing.timestamp = max(me.signing.timestamp,
                                           int((time.time() - 1420070400) * 100 * 1000))
            if peer is not None:
                out = [me.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, base_mode,
                                           args.custom_mode, mavlink.MAV_STATE_ACTIVE).pack(me)]
                sent["heartbeat"] += 1
                if args.landed_state >= 0:
                    out.append(me.extended_sys_state_encode(0, args.landed_state).pack(me))
                    sent["extended_sys_state"] += 1
                if args.wrong_sysid:
                    out.append(wrong.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                                                      base_mode | mavlink.MAV_MODE_FLAG_SAFETY_ARMED,
                                                      args.custom_mode, mavlink.MAV_STATE_ACTIVE).pack(wrong))
                    sent["wrong_heartbeat"] += 1
                if args.bad_enum:
                    out.append(me.heartbeat_encode(250, mavlink.MAV_AUTOPILOT_PX4, base_mode,
                                                   args.custom_mode, mavlink.MAV_STATE_ACTIVE).pack(me))
                    sent["bad_enum"] += 1
                armed_hb = (mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                            base_mode | mavlink.MAV_MODE_FLAG_SAFETY_ARMED, args.custom_mode,
                            mavlink.MAV_STATE_ACTIVE)
                if args.unsigned:
                    out.append(plain.heartbeat_encode(*armed_hb).pack(plain))
                    sent["unsigned"] += 1
                if args.wrong_key:
                    out.append(forger.heartbeat_encode(*armed_hb).pack(forger))
                    sent["wrong_key"] += 1
                if args.junk:
                    good = plain.heartbeat_encode(*armed_hb).pack(plain)
                    bad_crc = bytearray(good)
                    bad_crc[-1] ^= 0x55
                    out.append(b"\x00perch junk\x13\x37")
                    out.append(good[: len(good) - 4])
                    out.append(bytes(bad_crc))
                    out.append(v1.heartbeat_encode(*armed_hb).pack(v1, force_mavlink1=True))
                    for k in ("garbage", "truncated", "bad_crc", "mavlink1"):
                        sent[k] += 1
                for b in out:
                    try:
                        sock.sendto(b, peer)
                    except OSError:
                        pass
        timeout = max(0.0, min(next_beat, t0 + args.duration) - time.monotonic())
        try:
            ready, _, _ = select.select([sock], [], [], timeout)
        except InterruptedError:
            continue
        if not ready:
            continue
        data, addr = sock.recvfrom(65535)
        arrival = time.monotonic() - t0
        peer = addr
        msgs = parser.parse_buffer(data) or []
        for m in msgs:
            kind = m.get_type()
            counts[kind] = counts.get(kind, 0) + 1
            if kind == "BAD_DATA":
                bad_data += 1
                continue
            if m.get_msgbuf()[0] != 0xFD:
                frames_v1 += 1
            src = (m.get_srcSystem(), m.get_srcComponent())
            senders.add("%d/%d" % src)
            if m.get_signed():
                signed_in += 1
                link_ids.add(m.get_link_id())
            if kind == "HEARTBEAT":
                heartbeats.append({
                    "t": arrival, "src_system": src[0], "src_component": src[1], "type": m.type,
                    "autopilot": m.autopilot, "base_mode": m.base_mode, "custom_mode": m.custom_mode,
                    "system_status": m.system_status, "mavlink_version": m.mavlink_version,
                })
            elif kind == "SET_POSITION_TARGET_LOCAL_NED":
                setpoints.append(clean({
                    "t": arrival, "src_system": src[0], "src_component": src[1],
                    "time_boot_ms": m.time_boot_ms, "target_system": m.target_system,
                    "target_component": m.target_component, "coordinate_frame": m.coordinate_frame,
                    "type_mask": m.type_mask, "x": m.x, "y": m.y, "z": m.z, "vx": m.vx, "vy": m.vy,
                    "vz": m.vz, "afx": m.afx, "afy": m.afy, "afz": m.afz, "yaw": m.yaw,
                    "yaw_rate": m.yaw_rate,
                }))
            elif kind == "VISION_POSITION_ESTIMATE":
                cov = list(m.covariance)
                vision.append(clean({
                    "t": arrival, "src_system": src[0], "usec": m.usec, "x": m.x, "y": m.y, "z": m.z,
                    "roll": m.roll, "pitch": m.pitch, "yaw": m.yaw,
                    "covariance0_nan": isinstance(cov[0], float) and math.isnan(cov[0]),
                    "reset_counter": m.reset_counter, "covariance": clean(cov),
                }))
            elif kind == "ODOMETRY":
                odometry.append(clean({
                    "t": arrival, "time_usec": m.time_usec, "x": m.x, "y": m.y, "z": m.z, "q": list(m.q),
                    "vx": m.vx, "vy": m.vy, "vz": m.vz, "frame_id": m.frame_id,
                    "child_frame_id": m.child_frame_id, "estimator_type": m.estimator_type,
                    "pose_covariance": list(m.pose_covariance),
                    "velocity_covariance0": m.velocity_covariance[0], "quality": m.quality,
                }))

    def seen(key):
        return sorted({s[key] for s in setpoints})

    def intervals(items):
        return [b["t"] - a["t"] for a, b in zip(items, items[1:])]

    summary = {
        "port": port,
        "sysid": args.sysid,
        "duration_s": time.monotonic() - t0,
        "counts": counts,
        "bad_data": bad_data,
        "frames_v1": frames_v1,
        "senders": sorted(senders),
        "sent": sent,
        "heartbeat_intervals": quantiles(intervals(heartbeats)),
        "setpoint_intervals": quantiles(intervals(setpoints)),
        "vision_intervals": quantiles(intervals(vision)),
        "odometry_intervals": quantiles(intervals(odometry)),
        "signing": {
            "signed_in": signed_in, "link_ids": sorted(link_ids),
            "goodsig": parser.signing.goodsig_count, "badsig": parser.signing.badsig_count,
            "sig_count": parser.signing.sig_count, "rejected": parser.signing.reject_count,
        },
        "seen": {k: seen(k) for k in ("target_system", "target_component", "coordinate_frame", "type_mask")},
        "positions": [[s["x"], s["y"], s["z"]] for s in setpoints],
        "heartbeats": heartbeats,
        "setpoints": setpoints,
        "vision": vision,
        "odometry": odometry,
    }
    print(json.dumps(summary), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
