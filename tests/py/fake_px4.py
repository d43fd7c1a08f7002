#!/usr/bin/env python3
"""A fake PX4 for perch-link's offboard tests, on pymavlink (an independent MAVLink stack).

It listens on a UDP port and answers whoever sent it the last datagram, as one PX4 vehicle with
a system id. It enforces the rules of PX4's offboard protocol that a ground station must honour:

- OFFBOARD (COMMAND_LONG MAV_CMD_DO_SET_MODE 176, param1 with MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
  param2 = 6) is refused (COMMAND_ACK DENIED) unless a SET_POSITION_TARGET_LOCAL_NED addressed to
  it (target_system = its id or 0, frame LOCAL_NED or BODY_NED) arrived in the last 0.5 s.
- Arming (MAV_CMD_COMPONENT_ARM_DISARM 400, param1 = 1) is refused unless in OFFBOARD. This is a
  simplification: real PX4 arms in other modes too, its preflight checks decide.
- Disarming (400, param1 = 0) is accepted (this fake has no in-air check: perch disarms after
  touchdown only).
- MAV_CMD_NAV_LAND (21) while armed: AUTO.LAND (custom_mode 4 << 16 | 6 << 24), then disarmed
  after --land-disarm-s (PX4's COM_DISARM_LAND); refused when disarmed.
- In OFFBOARD, no setpoint for 1 s (COM_OF_LOSS_T): failsafe to AUTO.LOITER.
- HEARTBEAT (autopilot PX4, quadrotor) at --heartbeat-hz with custom_mode per mode (POSCTL
  3 << 16 at start) and MAV_MODE_FLAG_SAFETY_ARMED when armed.
- MAV_CMD_SET_MESSAGE_INTERVAL (511) sets the rate of EXTENDED_SYS_STATE (245: landed state ON_GROUND
  when disarmed, IN_AIR when armed) and LOCAL_POSITION_NED (32).
- TIMESYNC: answers requests (tc1 = its clock in ns, ts1 echoed) and sends its own at 1 Hz,
  recording the answers' round trips. Its clock is CLOCK_MONOTONIC minus its start time (like a
  boot clock), so the ground station should measure an offset of -start.

Faults to exercise the ground station's retries:
  --drop-commands N    ignore the first N mode/arm/disarm/land COMMAND_LONGs (lost packets: no ACK)
  --refuse-mode M      refuse (DENIED) the first M OFFBOARD requests that reach it
  --leave-offboard-after T   T s after entering OFFBOARD, switch to POSCTL (a pilot's switch), once

The first stdout line is {"port": N}; on SIGTERM/SIGINT or after --duration it prints a JSON
summary (every COMMAND_LONG with its arrival time in CLOCK_MONOTONIC ns and what became of it,
the mode events, the TIMESYNC figures).

Example:
    python fake_px4.py --sysid 2 --drop-commands 2 --refuse-mode 2 --heartbeat-hz 4
"""

import argparse
import json
import math
import os
import select
import signal
import socket
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

POSCTL = 3 << 16
OFFBOARD = 6 << 16
AUTO_LAND = (4 << 16) | (6 << 24)
AUTO_LOITER = (4 << 16) | (3 << 24)
MODE_NAMES = {POSCTL: "POSCTL", OFFBOARD: "OFFBOARD", AUTO_LAND: "AUTO.LAND", AUTO_LOITER: "AUTO.LOITER"}
FLIGHT_COMMANDS = (176, 400, 21)
SETPOINT_WINDOW_S = 0.5
OFFBOARD_LOSS_S = 1.0


def now_ns():
    return time.monotonic_ns()


def clean(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


class FakePx4:
    def __init__(self, args):
        self.args = args
        self.t0 = now_ns()
        self.mav = mavlink.MAVLink(None, srcSystem=args.sysid, srcComponent=args.compid)
        self.parser = mavlink.MAVLink(None, srcSystem=args.sysid, srcComponent=args.compid)
        self.parser.robust_parsing = True
        self.mode = POSCTL
        self.armed = False
        self.last_setpoint = None
        self.setpoints = 0
        self.first_setpoint_ns = None
        self.offboard_since = None
        self.left_once = False
        self.land_disarm_at = None
        self.dropped = 0
        self.mode_refused = 0
        self.commands = []
        self.events = []
        self.intervals = {}
        self.next_msg = {}
        self.peer = None
        self.ts_answers_sent = 0
        self.ts_rtts = []
        self.bad_data = 0

    def clock(self):
        """The vehicle's clock, ns (since its 'boot')."""
        return now_ns() - self.t0

    def event(self, what):
        self.events.append({"t": now_ns(), "what": what, "mode": MODE_NAMES.get(self.mode, self.mode),
                            "armed": self.armed})

    def set_mode(self, mode, why):
        if mode != self.mode:
            self.mode = mode
            self.offboard_since = now_ns() if mode == OFFBOARD else None
            self.event(why)

    def base_mode(self):
        b = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.armed:
            b |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        return b

    def send(self, sock, msg):
        if self.peer is None:
            return
        try:
            sock.sendto(msg.pack(self.mav), self.peer)
        except OSError:
            pass

    def on_command(self, sock, m, src):
        t = now_ns()
        rec = {"t": t, "command": m.command, "confirmation": m.confirmation,
               "param1": clean(m.param1), "param2": clean(m.param2), "result": None}
        self.commands.append(rec)
        if m.command in FLIGHT_COMMANDS and self.dropped < self.args.drop_commands:
            self.dropped += 1
            rec["result"] = "dropped"
            return
        result = mavlink.MAV_RESULT_UNSUPPORTED
        if m.command == 176:
            custom = int(m.param1) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            main = int(m.param2)
            if not custom:
                result = mavlink.MAV_RESULT_DENIED
            elif main == 6:
                fresh = self.last_setpoint is not None and t - self.last_setpoint <= SETPOINT_WINDOW_S * 1e9
                if self.mode_refused < self.args.refuse_mode:
                    self.mode_refused += 1
                    result = mavlink.MAV_RESULT_DENIED
                    rec["why"] = "refuse-mode"
                elif not fresh:
                    result = mavlink.MAV_RESULT_DENIED
                    rec["why"] = "no setpoint stream"
                else:
                    result = mavlink.MAV_RESULT_ACCEPTED
                    self.set_mode(OFFBOARD, "OFFBOARD by command")
            else:
                result = mavlink.MAV_RESULT_ACCEPTED
                self.set_mode((main << 16) | (int(m.param3) << 24), "mode by command")
        elif m.command == 400:
            if m.param1 == 1.0:
                if self.mode != OFFBOARD:
                    result = mavlink.MAV_RESULT_DENIED
                    rec["why"] = "not in OFFBOARD"
                else:
                    result = mavlink.MAV_RESULT_ACCEPTED
                    if not self.armed:
                        self.armed = True
                        self.event("armed")
            else:
                result = mavlink.MAV_RESULT_ACCEPTED
                if self.armed:
                    self.armed = False
                    self.event("disarmed by command")
        elif m.command == 21:
            if self.armed:
                result = mavlink.MAV_RESULT_ACCEPTED
                self.set_mode(AUTO_LAND, "AUTO.LAND by command")
                if self.land_disarm_at is None:
                    self.land_disarm_at = t + int(self.args.land_disarm_s * 1e9)
            else:
                result = mavlink.MAV_RESULT_DENIED
        elif m.command == 511:
            msg_id, interval_us = int(m.param1), m.param2
            if msg_id in (245, 32) and interval_us > 0:
                self.intervals[msg_id] = interval_us
                self.next_msg[msg_id] = t
                result = mavlink.MAV_RESULT_ACCEPTED
            else:
                result = mavlink.MAV_RESULT_DENIED
        rec["result"] = result
        self.send(sock, self.mav.command_ack_encode(m.command, result, 0, 0, src[0], src[1]))

    def on_message(self, sock, m):
        kind = m.get_type()
        if kind == "BAD_DATA":
            self.bad_data += 1
            return
        src = (m.get_srcSystem(), m.get_srcComponent())
        if kind == "SET_POSITION_TARGET_LOCAL_NED":
            if m.target_system in (0, self.args.sysid) and m.coordinate_frame in (1, 8):
                t = now_ns()
                self.last_setpoint = t
                self.setpoints += 1
                if self.first_setpoint_ns is None:
                    self.first_setpoint_ns = t
        elif kind == "COMMAND_LONG":
            if m.target_system in (0, self.args.sysid):
                self.on_command(sock, m, src)
        elif kind == "TIMESYNC":
            if m.tc1 == 0:
                self.send(sock, self.mav.timesync_encode(self.clock(), m.ts1))
                self.ts_answers_sent += 1
            else:
                rtt = self.clock() - m.ts1
                if 0 <= rtt < 5e9:
                    self.ts_rtts.append(rtt)

    def periodic(self, sock):
        t = now_ns()
        if self.land_disarm_at is not None and t >= self.land_disarm_at:
            self.land_disarm_at = None
            if self.armed:
                self.armed = False
                self.event("disarmed after landing")
        if self.mode == OFFBOARD:
            if self.last_setpoint is None or t - self.last_setpoint > OFFBOARD_LOSS_S * 1e9:
                self.set_mode(AUTO_LOITER, "offboard loss failsafe")
            elif (self.args.leave_offboard_after >= 0 and not self.left_once
                  and t - self.offboard_since >= self.args.leave_offboard_after * 1e9):
                self.left_once = True
                self.set_mode(POSCTL, "pilot switched to POSCTL")
        for msg_id, interval_us in self.intervals.items():
            if t >= self.next_msg[msg_id]:
                self.next_msg[msg_id] += int(interval_us * 1000)
                if self.next_msg[msg_id] < t:
                    self.next_msg[msg_id] = t + int(interval_us * 1000)
                ms = int(self.clock() / 1e6) & 0xFFFFFFFF
                if msg_id == 245:
                    landed = mavlink.MAV_LANDED_STATE_IN_AIR if self.armed else mavlink.MAV_LANDED_STATE_ON_GROUND
                    self.send(sock, self.mav.extended_sys_state_encode(0, landed))
                else:
                    z = -1.5 if self.armed else 0.0
                    self.send(sock, self.mav.local_position_ned_encode(ms, 0.1, 0.2, z, 0.0, 0.0, 0.0))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=0, help="UDP port to listen on (0: any free one)")
    ap.add_argument("--sysid", type=int, required=True)
    ap.add_argument("--compid", type=int, default=1)
    ap.add_argument("--heartbeat-hz", type=float, default=1.0, help="HEARTBEAT rate (PX4: 1 Hz)")
    ap.add_argument("--drop-commands", type=int, default=0,
                    help="ignore the first N mode/arm/disarm/land COMMAND_LONGs (no ACK)")
    ap.add_argument("--refuse-mode", type=int, default=0, help="refuse the first M OFFBOARD requests")
    ap.add_argument("--leave-offboard-after", type=float, default=-1.0,
                    help="seconds in OFFBOARD before switching to POSCTL, once (<0: never)")
    ap.add_argument("--land-disarm-s", type=float, default=1.0, help="disarm this long after NAV_LAND")
    ap.add_argument("--duration", type=float, default=120.0)
    args = ap.parse_args()

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((args.host, args.port))
    print(json.dumps({"port": sock.getsockname()[1]}), flush=True)

    stop = {"now": False}

    def on_signal(_sig, _frame):
        stop["now"] = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)

    px4 = FakePx4(args)
    hb_period = int(1e9 / args.heartbeat_hz)
    next_hb = now_ns()
    next_ts = now_ns()
    end = now_ns() + int(args.duration * 1e9)
    heartbeats = 0
    while not stop["now"] and now_ns() < end:
        t = now_ns()
        if t >= next_hb:
            next_hb += hb_period
            if px4.peer is not None:
                px4.send(sock, px4.mav.heartbeat_encode(
                    mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, px4.base_mode(), px4.mode,
                    mavlink.MAV_STATE_ACTIVE))
                heartbeats += 1
        if t >= next_ts:
            next_ts += 1_000_000_000
            px4.send(sock, px4.mav.timesync_encode(0, px4.clock()))
        px4.periodic(sock)
        try:
            ready, _, _ = select.select([sock], [], [], 0.005)
        except InterruptedError:
            continue
        if not ready:
            continue
        data, addr = sock.recvfrom(65535)
        px4.peer = addr
        for m in px4.parser.parse_buffer(data) or []:
            px4.on_message(sock, m)

    rtts = sorted(px4.ts_rtts)
    print(json.dumps({
        "sysid": args.sysid,
        "clock_start_ns": px4.t0,
        "heartbeats": heartbeats,
        "setpoints": px4.setpoints,
        "first_setpoint_ns": px4.first_setpoint_ns,
        "commands": px4.commands,
        "events": px4.events,
        "intervals_us": {str(k): v for k, v in px4.intervals.items()},
        "timesync_answers_sent": px4.ts_answers_sent,
        "timesync_rtts_ns": {"n": len(rtts), "p50": rtts[len(rtts) // 2] if rtts else None},
        "bad_data": px4.bad_data,
        "final": {"mode": MODE_NAMES.get(px4.mode, px4.mode), "armed": px4.armed},
    }), flush=True)


if __name__ == "__main__":
    main()
