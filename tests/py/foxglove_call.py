#!/usr/bin/env python3
"""Calls services of a Foxglove WebSocket server (subprotocol foxglove.sdk.v1) on `websockets`.

It connects (retrying until --connect-timeout), reads the server info and the services it
advertises, then makes each --call NAME=PAYLOAD in order (PAYLOAD sent as is, encoding
--encoding, json by default) and waits up to --timeout seconds for its answer. A call to a
service that was not advertised goes to service id --unknown-id, so that the server's refusal
can be seen. One JSON line per call: {"service", "ok", "response" (the decoded JSON) or
"message" (a failure's), "seconds"}; the last line is the summary
{"capabilities", "services": [{"name", "id", "request", "response"}], "status": [...]}.
"""

import argparse
import asyncio
import json
import struct
import time

import websockets

from foxglove_client import SUBPROTOCOL, connect


async def next_text(ws, timeout):
    """The next text message, or None on timeout."""
    try:
        raw = await asyncio.wait_for(ws.recv(), timeout=timeout)
    except asyncio.TimeoutError:
        return None
    return raw


async def hello(ws, wanted):
    """The server info and the advertised services by name: until every wanted service is
    seen, or a quiet second after the server info."""
    info = None
    services = {}
    t0 = time.monotonic()
    while time.monotonic() - t0 < 10:
        raw = await next_text(ws, 1.0)
        if raw is None and info is not None:
            break
        if not isinstance(raw, str):
            continue
        m = json.loads(raw)
        if m.get("op") == "serverInfo":
            info = m
        elif m.get("op") == "advertiseServices":
            services.update((s["name"], s) for s in m["services"])
        if info and wanted <= set(services):
            break
    return info, services


async def run(args):
    ws = await connect(args.url, args.connect_timeout)
    assert ws.subprotocol == SUBPROTOCOL, ws.subprotocol
    info, services = await hello(ws, {c.split("=", 1)[0] for c in args.call})
    status = []
    call_id = 1
    for c in args.call:
        name, payload = c.split("=", 1)
        s = services.get(name)
        sid = s["id"] if s else args.unknown_id
        enc = args.encoding.encode()
        body = payload.encode()
        frame = struct.pack("<BIII", 0x02, sid, call_id, len(enc)) + enc + body
        started = time.monotonic()
        await ws.send(frame)
        result = {"service": name, "advertised": s is not None, "ok": None}
        while time.monotonic() - started < args.timeout:
            raw = await next_text(ws, args.timeout)
            if raw is None:
                break
            if isinstance(raw, str):
                m = json.loads(raw)
                if m.get("op") == "serviceCallFailure" and m.get("callId") == call_id:
                    result.update(ok=False, message=m.get("message"))
                    break
                if m.get("op") == "status":
                    status.append(m)
                continue
            if raw[0] != 0x03 or len(raw) < 13:
                continue
            rsid, rcid, elen = struct.unpack_from("<III", raw, 1)
            if rcid != call_id:
                continue
            encoding = raw[13 : 13 + elen].decode()
            data = raw[13 + elen :]
            result.update(ok=True, encoding=encoding, response=json.loads(data))
            break
        result["seconds"] = round(time.monotonic() - started, 3)
        print(json.dumps(result), flush=True)
        call_id += 1
    await ws.close()
    summary = {
        "capabilities": info.get("capabilities") if info else None,
        "services": [
            {"name": s["name"], "id": s["id"], "request": s.get("request"), "response": s.get("response")}
            for s in sorted(services.values(), key=lambda s: s["name"])
        ],
        "status": status,
    }
    print(json.dumps(summary), flush=True)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--url", required=True)
    p.add_argument("--call", action="append", default=[], help="NAME=PAYLOAD, e.g. /perch/land={\"law\": \"jerk-limited\"}")
    p.add_argument("--encoding", default="json")
    p.add_argument("--timeout", type=float, default=15.0)
    p.add_argument("--unknown-id", type=int, default=1)
    p.add_argument("--connect-timeout", type=float, default=20.0)
    asyncio.run(run(p.parse_args()))


if __name__ == "__main__":
    main()
