#!/usr/bin/env python3
"""An independent Foxglove WebSocket client (subprotocol foxglove.sdk.v1) on `websockets`.

It connects (retrying until --connect-timeout), waits for the server's advertisements,
subscribes to the channels named by --topics (all when empty), and writes each message it
receives as a JSON line {"topic", "log_ns", "receive_ns", "msg"} to --out (JSON channels are
decoded; others are counted only). It stops after --duration seconds or when its stdin closes.

--garbage sends malformed messages first (not JSON, JSON of an unknown op, a subscribe with
the wrong types, a truncated binary frame) and checks that the server answers and goes on
serving. --read-delay-ms makes it a slow client (it sleeps that long per message read).

The first stdout line is {"connected": true, "channels": [...]} once subscribed; the last is
the summary {"messages": {topic: n}, "status": [...], "advertised": [...], ...}.
"""

import argparse
import asyncio
import json
import struct
import sys
import time

import websockets

SUBPROTOCOL = "foxglove.sdk.v1"


async def connect(url, timeout_s):
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return await websockets.connect(
                url, subprotocols=[SUBPROTOCOL], max_size=None, open_timeout=5
            )
        except (OSError, websockets.exceptions.WebSocketException):
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.2)


async def stdin_closed():
    loop = asyncio.get_running_loop()
    await loop.run_in_executor(None, sys.stdin.read)


async def run(args):
    ws = await connect(args.url, args.connect_timeout)
    assert ws.subprotocol == SUBPROTOCOL, ws.subprotocol
    server_info = None
    channels = {}
    status = []
    wanted = [t for t in args.topics.split(",") if t]
    # the server info and the advertisements come first
    t0 = time.monotonic()
    while time.monotonic() - t0 < 10:
        raw = await asyncio.wait_for(ws.recv(), timeout=10)
        if isinstance(raw, str):
            m = json.loads(raw)
            if m.get("op") == "serverInfo":
                server_info = m
            elif m.get("op") == "advertise":
                for c in m["channels"]:
                    channels[c["id"]] = c
        topics = {c["topic"] for c in channels.values()}
        if server_info and topics and all(t in topics for t in wanted):
            break
    rejected_probe = None
    if args.garbage:
        await ws.send("this is not json")
        await ws.send(json.dumps({"op": "no-such-op"}))
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": "everything"}))
        await ws.send(b"\x02\x01")
        rejected_probe = 4
    subs = {}
    sub_id = 1
    for cid, c in channels.items():
        if not wanted or c["topic"] in wanted:
            subs[sub_id] = c
            sub_id += 1
    await ws.send(
        json.dumps(
            {
                "op": "subscribe",
                "subscriptions": [{"id": s, "channelId": c["id"]} for s, c in subs.items()],
            }
        )
    )
    print(
        json.dumps({"connected": True, "channels": sorted(c["topic"] for c in subs.values())}),
        flush=True,
    )
    out = open(args.out, "w") if args.out else None
    counts = {}
    closed = False
    end = time.monotonic() + args.duration
    stop = asyncio.ensure_future(stdin_closed()) if args.until_stdin_closes else None
    while time.monotonic() < end and not (stop and stop.done()):
        try:
            raw = await asyncio.wait_for(ws.recv(), timeout=0.5)
        except asyncio.TimeoutError:
            continue
        except websockets.exceptions.ConnectionClosed:
            closed = True
            break
        if isinstance(raw, str):
            m = json.loads(raw)
            if m.get("op") == "status":
                status.append(m)
            elif m.get("op") == "advertise":
                for c in m["channels"]:
                    channels[c["id"]] = c
            continue
        if len(raw) < 13 or raw[0] != 0x01:
            continue
        sid, log_ns = struct.unpack_from("<IQ", raw, 1)
        c = subs.get(sid)
        if c is None:
            continue
        topic = c["topic"]
        counts[topic] = counts.get(topic, 0) + 1
        if out and c["encoding"] == "json":
            line = {
                "topic": topic,
                "log_ns": log_ns,
                "receive_ns": time.clock_gettime_ns(time.CLOCK_MONOTONIC),
                "msg": json.loads(raw[13:]),
            }
            out.write(json.dumps(line) + "\n")
        if args.read_delay_ms:
            await asyncio.sleep(args.read_delay_ms / 1000)
    if out:
        out.close()
    if not closed:
        await ws.close()
    summary = {
        "messages": counts,
        "status": status,
        "server_name": server_info.get("name") if server_info else None,
        "capabilities": server_info.get("capabilities") if server_info else None,
        "advertised": sorted(
            (
                {
                    "topic": c["topic"],
                    "encoding": c["encoding"],
                    "schemaName": c["schemaName"],
                    "schemaEncoding": c.get("schemaEncoding"),
                }
                for c in channels.values()
            ),
            key=lambda c: c["topic"],
        ),
        "garbage_sent": rejected_probe,
        "closed_by_server": closed,
    }
    print(json.dumps(summary), flush=True)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--url", required=True)
    p.add_argument("--topics", default="")
    p.add_argument("--duration", type=float, default=60.0)
    p.add_argument("--until-stdin-closes", action="store_true")
    p.add_argument("--connect-timeout", type=float, default=20.0)
    p.add_argument("--out")
    p.add_argument("--garbage", action="store_true")
    p.add_argument("--read-delay-ms", type=float, default=0.0)
    asyncio.run(run(p.parse_args()))


if __name__ == "__main__":
    main()
