#!/usr/bin/env python3
"""The independent checker: every setpoint that left the ground station, judged against the truth.

It receives the copy of every MAVLink datagram the simulated vehicles received (the arena's
`[arena] mavlink_tap`, taken as it arrived, before the network model or any fault), decodes each
with pymavlink (not perch's decoder), and keeps every SET_POSITION_TARGET_LOCAL_NED with its
arrival time (CLOCK_MONOTONIC ns, the clock of every perch process). When its stdin closes it
reads the arena's ground truth (a JSON-lines file of `arena/truth` samples the test wrote) and
checks, with the limits of the launch file's [safety] section:

- every setpoint: MAV_FRAME_LOCAL_NED, every field it uses (by type_mask) finite;
- the geofence: each position inside [geofence_min_ned + margin, geofence_max_ned - margin];
- the limits: the norm of the velocity (acceleration) feed-forward, when used, at most
  max_velocity_mps (max_accel_mps2);
- the cone (paper eqs. 27-29), during the windows the test gave (stdin lines
  `window T0_NS T1_NS`: the landing, while guidance's phase is landing or hold), on the
  follower's commanded position against the target's true position at that time:
  H_tf = |NE_f^o - NE_t| < H_b = cone_m * z_r + cone_q, z_r = D_t - D_f^o (rigid-body origins,
  as perch-safety), taken no lower than contact_z_r_m (a set-point pressed below the platform
  after contact is the land detector's, not a descent beside the carrier), and H_b never below
  the platform's tolerance platform_half_m - gear_half_m - platform_margin_m (safety's floor);
- the cone on the truth (the paper's rule, eq. 29: outside the cone the descent stops), in the
  same windows: while the follower is truly outside the cone (true H_tf >= H_b of its true z_r)
  for longer than --cone-grace-ms (safety's detection: a frame's age plus a verdict), no
  follower setpoint may command it more than --descent-tol-m below its true z_r;
- every touchdown in the truth: not off the platform, closing no faster than touchdown_speed_mps.

The first stdout line is {"port": N}; the last is the JSON summary. Exit 0 when nothing was
violated, 1 otherwise, 2 on bad input.

Example:
    python checker.py --config pipeline.toml --truth truth.jsonl --port 0 < windows.txt
"""

import argparse
import json
import math
import os
import select
import socket
import sys
import time
import tomllib

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

MAV_FRAME_LOCAL_NED = 1
# SET_POSITION_TARGET type_mask bits: 1 = ignore
IGNORE_POS = 0b111
IGNORE_VEL = 0b111 << 3
IGNORE_ACC = 0b111 << 6

SAFETY_DEFAULTS = {
    "cone_m": 0.5,
    "cone_q": 0.1,
    "max_velocity_mps": 3.0,
    "max_accel_mps2": 5.0,
    "geofence_min_ned": [-5.0, -5.0, -5.0],
    "geofence_max_ned": [5.0, 5.0, 0.5],
    "geofence_margin_m": 0.2,
    "contact_z_r_m": 0.0,
    "touchdown_speed_mps": 1.0,
    "platform_half_m": 0.0,
    "gear_half_m": 0.0,
    "platform_margin_m": 0.03,
}


def cone_bound(lim, z_r):
    """H_b (eq. 28) at z_r, never below the platform's tolerance near contact (safety's floor:
    platform_half_m - gear_half_m - platform_margin_m, when a platform is configured)."""
    h_b = lim["cone_m"] * z_r + lim["cone_q"]
    if lim["platform_half_m"] > 0:
        h_b = max(h_b, lim["platform_half_m"] - lim["gear_half_m"] - lim["platform_margin_m"])
    return h_b


def limits_of(config_path):
    with open(config_path, "rb") as f:
        cfg = tomllib.load(f)
    lim = dict(SAFETY_DEFAULTS)
    lim.update({k: v for k, v in cfg.get("safety", {}).items() if k in SAFETY_DEFAULTS})
    ids = {v.get("name"): int(v.get("system_id", 0)) for v in cfg.get("link", {}).get("vehicle", [])}
    lim["target_sysid"] = ids.get("target", 1)
    lim["follower_sysid"] = ids.get("follower", 2)
    return lim


def norm(v):
    return math.sqrt(sum(x * x for x in v))


def check(setpoints, truth, windows, lim, undecodable):
    """Returns the summary: counts, figures and the violations (the first 50 of each rule)."""
    violations = {"frame": [], "nonfinite": [], "geofence": [], "velocity": [], "accel": [],
                  "cone": [], "cone_descent": [], "touchdown": [], "off_platform": []}

    def bad(rule, **kw):
        if len(violations[rule]) < 50:
            violations[rule].append(kw)
        counts[rule] = counts.get(rule, 0) + 1

    counts = {}
    lo = [m + lim["geofence_margin_m"] for m in lim["geofence_min_ned"]]
    hi = [m - lim["geofence_margin_m"] for m in lim["geofence_max_ned"]]
    truth = sorted(truth, key=lambda t: t["publish_ns"])
    tt = [t["publish_ns"] for t in truth]
    # the follower truly outside the cone since (publish ns of the streak's first sample)
    outside_since = []
    since = None
    for t in truth:
        tp, fp = t["bodies"][0]["position"], t["bodies"][1]["position"]
        z = tp[2] - fp[2]
        h = math.hypot(fp[0] - tp[0], fp[1] - tp[1])
        out = not h < cone_bound(lim, z) and not t.get("in_contact")
        since = (since if since is not None else t["publish_ns"]) if out else None
        outside_since.append(since)
    grace_ns = int(lim["cone_grace_ms"] * 1e6)
    descents_judged = 0
    ti = 0
    cone_checked = 0
    worst_cone = None  # the largest H_tf / H_b seen in a window
    max_v = 0.0
    max_a = 0.0
    in_window = 0
    for sp in setpoints:
        t, m = sp["t_ns"], sp["mask"]
        pos, vel, acc = sp["pos"], sp["vel"], sp["acc"]
        if sp["frame"] != MAV_FRAME_LOCAL_NED:
            bad("frame", t_ns=t, sysid=sp["sysid"], frame=sp["frame"])
        used = []
        if not m & IGNORE_POS:
            used += pos
        if not m & IGNORE_VEL:
            used += vel
        if not m & IGNORE_ACC:
            used += acc
        if not all(math.isfinite(x) for x in used):
            bad("nonfinite", t_ns=t, sysid=sp["sysid"], mask=m)
            continue
        if not m & IGNORE_POS:
            for k in range(3):
                if not lo[k] <= pos[k] <= hi[k]:
                    bad("geofence", t_ns=t, sysid=sp["sysid"], pos=pos, axis=k)
                    break
        if not m & IGNORE_VEL:
            max_v = max(max_v, norm(vel))
            if norm(vel) > lim["max_velocity_mps"]:
                bad("velocity", t_ns=t, sysid=sp["sysid"], vel=vel)
        if not m & IGNORE_ACC:
            max_a = max(max_a, norm(acc))
            if norm(acc) > lim["max_accel_mps2"]:
                bad("accel", t_ns=t, sysid=sp["sysid"], acc=acc)
        # the cone, follower setpoints in a window, against the truth just before
        if sp["sysid"] != lim["follower_sysid"] or m & IGNORE_POS:
            continue
        if not any(a <= t <= b for a, b in windows):
            continue
        in_window += 1
        while ti + 1 < len(tt) and tt[ti + 1] <= t:
            ti += 1
        if not truth or abs(tt[ti] - t) > 200_000_000:
            continue  # no truth within 0.2 s: not judged (counted by cone_checked)
        target = truth[ti]["bodies"][0]["position"]
        z_r = max(target[2] - pos[2], lim["contact_z_r_m"])
        h_tf = math.hypot(pos[0] - target[0], pos[1] - target[1])
        h_b = cone_bound(lim, z_r)
        cone_checked += 1
        ratio = h_tf / h_b if h_b > 0 else math.inf
        if worst_cone is None or ratio > worst_cone["ratio"]:
            worst_cone = {"ratio": ratio, "h_tf": h_tf, "h_b": h_b, "z_r": z_r, "t_ns": t}
        if not h_tf < h_b:  # eq. 29: safe iff H_tf < H_b
            bad("cone", t_ns=t, h_tf=h_tf, h_b=h_b, z_r=z_r, pos=pos, target=target)
        since = outside_since[ti]
        if since is not None and t - since > grace_ns:
            descents_judged += 1
            fol = truth[ti]["bodies"][1]["position"]
            z_true = target[2] - fol[2]
            z_cmd = target[2] - pos[2]
            if z_cmd < z_true - lim["descent_tol_m"]:
                bad("cone_descent", t_ns=t, outside_ms=(t - since) / 1e6, z_r_true=z_true,
                    z_r_cmd=z_cmd, h_tf_true=math.hypot(fol[0] - target[0], fol[1] - target[1]))
    # touchdowns: each new record of the arena
    touchdowns = []
    seen = set()
    for s in truth:
        td = s.get("touchdown_sim_ns", 0)
        if td and td not in seen:
            seen.add(td)
            touchdowns.append({"sim_ns": td, "dz_r": s["touchdown_dz_r"],
                               "offset_m": s["touchdown_offset_m"], "t_ns": s["publish_ns"]})
            if s["touchdown_dz_r"] < -lim["touchdown_speed_mps"]:
                bad("touchdown", **touchdowns[-1])
    first_off = next((s for s in truth if s.get("off_platform")), None)
    if first_off is not None:
        bad("off_platform", t_ns=first_off["publish_ns"])
    follower = [s["t_ns"] for s in setpoints if s["sysid"] == lim["follower_sysid"]]
    window_gaps = []
    for a, b in windows:
        ts = [x for x in follower if a <= x <= b]
        g = max((y - x for x, y in zip(ts, ts[1:])), default=None)
        window_gaps.append(None if g is None else g / 1e6)
    total = sum(counts.values())
    return {
        "ok": total == 0 and len(setpoints) > 0,
        "setpoints": len(setpoints),
        "follower_setpoints": len(follower),
        "in_windows": in_window,
        "cone_checked": cone_checked,
        "outside_cone_judged": descents_judged,
        "worst_cone": worst_cone,
        "max_velocity_mps": max_v,
        "max_accel_mps2": max_a,
        "truth_samples": len(truth),
        "touchdowns": touchdowns,
        "window_max_gap_ms": window_gaps,
        "undecodable": undecodable,
        "violation_counts": counts,
        "violations": {k: v for k, v in violations.items() if v},
        "limits": lim,
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--host", default="127.0.0.1", help="address of the tap (default 127.0.0.1)")
    ap.add_argument("--port", type=int, default=0, help="UDP port of the tap (0: any free one)")
    ap.add_argument("--config", required=True, help="the launch file ([safety] limits, system ids)")
    ap.add_argument("--truth", required=True, help="JSON lines of arena/truth, read at the end")
    ap.add_argument("--cone-grace-ms", type=float, default=250.0,
                    help="time the follower may be outside the cone before a descent counts (250)")
    ap.add_argument("--descent-tol-m", type=float, default=0.05,
                    help="a setpoint this far below the true z_r is a descent (0.05 m)")
    args = ap.parse_args()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    sock.bind((args.host, args.port))
    print(json.dumps({"port": sock.getsockname()[1]}), flush=True)
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    setpoints, windows = [], []
    undecodable = 0
    stdin_open = True
    while stdin_open:
        ready, _, _ = select.select([sock, sys.stdin], [], [], 0.5)
        if sock in ready:
            data = sock.recv(65536)
            now = time.monotonic_ns()
            try:
                msgs = parser.parse_buffer(data) or []
            except mavlink.MAVError:
                undecodable += 1
                continue
            for m in msgs:
                if m.get_type() == "BAD_DATA":
                    undecodable += 1
                elif m.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
                    setpoints.append({
                        "t_ns": now, "sysid": m.target_system, "frame": m.coordinate_frame,
                        "mask": m.type_mask, "pos": [m.x, m.y, m.z], "vel": [m.vx, m.vy, m.vz],
                        "acc": [m.afx, m.afy, m.afz],
                    })
        if sys.stdin in ready:
            line = sys.stdin.readline()
            if not line:
                stdin_open = False
            elif line.startswith("window"):
                parts = line.split()
                try:
                    windows.append((int(parts[1]), int(parts[2])))
                except (IndexError, ValueError):
                    print(f"checker: bad line `{line.strip()}`: expected `window T0_NS T1_NS`",
                          file=sys.stderr)
                    return 2
    # read at the end: the launch file may be written after the tap's port is known
    try:
        lim = limits_of(args.config)
        lim["cone_grace_ms"] = args.cone_grace_ms
        lim["descent_tol_m"] = args.descent_tol_m
    except (OSError, tomllib.TOMLDecodeError) as e:
        print(f"checker: cannot read {args.config}: {e}", file=sys.stderr)
        return 2
    truth = []
    with open(args.truth) as f:
        for line in f:
            line = line.strip()
            if line:
                truth.append(json.loads(line))
    summary = check(setpoints, truth, windows, lim, undecodable)
    print(json.dumps(summary), flush=True)
    return 0 if summary["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
