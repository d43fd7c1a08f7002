"""Decodes NatNet datagrams (FRAMEOFDATA, MODELDEF, SERVERINFO) with the official NatNet SDK
Python client (PyPI natnetsdk) and prints what it read, one JSON line per datagram, for the
Rust side to compare with what perch's encoder was given.

usage: natnetsdk_decode.py FILE MAJOR MINOR
FILE holds the datagrams as records: u32 little-endian length, then the bytes.
Each line: {"ok", "error", "bodies": [[id, x, y, z, qx, qy, qz, qw, error, valid]],
"frame", "timestamp", "mid", "received", "transmit", "prec_secs", "prec_frac", "param",
"consumed", "size"}; "bodies" holds what the SDK delivered to its rigid-body listener even
when it failed later in the frame. A MODELDEF's line: {"ok", "error", "descriptions": [[name,
id, parent, x, y, z, markers]] (its rigid bodies), "consumed", "size"}; a SERVERINFO's: {"ok",
"error", "app", "app_version", "natnet_version", "consumed", "size"} (the SDK reads the
sender block only, not the 3.0+ clock and stream that follow it).
"""
import contextlib, io, json, struct, sys

from natnetsdk.NatNetClient import NatNetClient

path, major, minor = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
client = NatNetClient()
client._NatNetClient__nat_net_requested_version = [major, minor, 0, 0]
unpack = client._NatNetClient__unpack_mocap_data
listened = []
client.rigid_body_listener = lambda i, pos, rot: listened.append([i, *pos, *rot])

data = open(path, "rb").read()
at = 0
while at < len(data):
    (n,) = struct.unpack_from("<I", data, at)
    d = data[at + 4 : at + 4 + n]
    at += 4 + n
    listened.clear()
    out = {"ok": False, "error": None, "size": n - 4}
    try:
        msg_id, size = struct.unpack_from("<HH", d, 0)
        if msg_id == 5:
            with contextlib.redirect_stdout(io.StringIO()):
                consumed, descs = client._NatNetClient__unpack_data_descriptions(
                    d[4:], size, major, minor)
            out.update(ok=True, consumed=consumed, descriptions=[
                [r.sz_name.decode("utf-8"), r.id_num, r.parent_id, *r.pos,
                 len(r.rb_marker_list)] for r in descs.rigid_body_list])
            print(json.dumps(out))
            continue
        if msg_id == 1:
            with contextlib.redirect_stdout(io.StringIO()):
                consumed = client._NatNetClient__unpack_server_info(d[4:], size, major, minor)
            out.update(ok=True, consumed=consumed,
                       app=client._NatNetClient__application_name,
                       app_version=list(client._NatNetClient__server_version),
                       natnet_version=list(client._NatNetClient__nat_net_stream_version_server))
            print(json.dumps(out))
            continue
        assert msg_id == 7, f"message id {msg_id}"
        with contextlib.redirect_stdout(io.StringIO()):
            consumed, m = unpack(d[4:], size, major, minor)
        s = m.suffix_data
        out.update(
            ok=True,
            frame=m.prefix_data.frame_number,
            bodies=[[b.id_num, *b.pos, *b.rot, b.error, bool(b.tracking_valid)]
                    for b in m.rigid_body_data.rigid_body_list],
            timestamp=s.timestamp, mid=s.stamp_camera_mid_exposure,
            received=s.stamp_data_received, transmit=s.stamp_transmit,
            prec_secs=getattr(s, "prec_timestamp_secs", None),
            prec_frac=getattr(s, "prec_timestamp_frac_secs", None),
            param=s.param, consumed=consumed,
        )
    except Exception as e:  # the SDK's own failure, reported with what it had delivered
        out["error"] = f"{type(e).__name__}: {e}"
        out["bodies"] = [b + [None, None] for b in listened]
    print(json.dumps(out))
