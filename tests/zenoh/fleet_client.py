#!/usr/bin/env python3
"""Outside clients of tilt3d-fleet, on Eclipse Zenoh's Python binding.

    fleet_client.py hostile --connect tcp/127.0.0.1:PORT --robot ID --out sent.json
        publishes bad samples on the tile keys: wrong size, wrong wire
        version, wrong type, garbage, a robot the server does not know, and
        a flood; writes how many of each it sent.
    fleet_client.py query --connect tcp/127.0.0.1:PORT --region x0,y0,x1,y1 --out got.json
        asks tilt3d/fleet/map?region=... and decodes the tiles (README
        layout); also asks for a bad region and records the refusal.
"""

import argparse
import json
import os
import struct
import sys
import time

import zenoh

MIME = "application/octet-stream"
TILE_CELLS = 100
TILE_HEADER = struct.Struct("<QQQQiiiiiI")
TILE_SIZE = TILE_HEADER.size + 3 * TILE_CELLS * TILE_CELLS
TILE_ENCODING = f"{MIME};tilt3d.GridTile.v2"


def session(connect):
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("client"))
    conf.insert_json5("connect/endpoints", json.dumps([connect]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf)


def a_tile():
    header = TILE_HEADER.pack(1, 0, 1, 0, 0, 0, 0, 0, 0, 0)
    return header + struct.pack(f"<{TILE_CELLS * TILE_CELLS}h", *([0] * TILE_CELLS * TILE_CELLS)) + bytes(TILE_CELLS * TILE_CELLS)


def hostile(args):
    s = session(args.connect)
    key = f"tilt3d/{args.robot}/map/tile"
    # Block rather than drop: the server must count every one of these.
    block = zenoh.CongestionControl.BLOCK
    sent = {"wrong_size": 0, "wrong_version": 0, "wrong_type": 0, "not_ours": 0, "unknown_robot": 0}

    def put(kind, k, payload, encoding):
        kw = {"congestion_control": block}
        if encoding is not None:
            kw["encoding"] = zenoh.Encoding(encoding)
        s.put(k, payload, **kw)
        sent[kind] += 1

    good = a_tile()
    for _ in range(3):
        put("wrong_size", key, good[:-1], TILE_ENCODING)
        put("wrong_version", key, good, f"{MIME};tilt3d.GridTile.v1")
        put("wrong_type", key, good, f"{MIME};tilt3d.FlatnessVerdict.v2")
        put("not_ours", key, os.urandom(TILE_SIZE), "text/plain")
        put("unknown_robot", "tilt3d/intruder/map/tile", good, TILE_ENCODING)
    # A flood of garbage with Zenoh's default encoding.
    for _ in range(args.flood):
        put("not_ours", key, os.urandom(1000), None)
    # Let the last batches leave before the session closes.
    time.sleep(1.0)
    s.close()
    with open(args.out, "w") as f:
        json.dump(sent, f)


def query(args):
    s = session(args.connect)
    out = {"tiles": [], "bad_region": None}
    for reply in s.get(f"tilt3d/fleet/map?region={args.region}", timeout=10.0):
        if reply.ok is None:
            out["error"] = reply.err.payload.to_bytes().decode("utf-8", "replace")
            continue
        data = reply.ok.payload.to_bytes()
        out["encoding"] = str(reply.ok.encoding)
        if len(data) % TILE_SIZE:
            out["error"] = f"{len(data)} bytes is not a whole number of tiles"
            continue
        for k in range(len(data) // TILE_SIZE):
            t = data[k * TILE_SIZE:(k + 1) * TILE_SIZE]
            head = TILE_HEADER.unpack_from(t)
            n = TILE_CELLS * TILE_CELLS
            elevation = struct.unpack_from(f"<{n}h", t, TILE_HEADER.size)
            obstacle = struct.unpack_from(f"<{n}b", t, TILE_HEADER.size + 2 * n)
            out["tiles"].append({
                "origin_m": head[4],
                "origin_n": head[5],
                "known": sum(1 for e in elevation if e != -32768),
                "obstacles": [[i // TILE_CELLS, i % TILE_CELLS] for i in range(n) if obstacle[i] >= 1],
            })
    for reply in s.get("tilt3d/fleet/map?region=0,0,1000,1000", timeout=10.0):
        out["bad_region"] = ["ok"] if reply.ok is not None else ["err", reply.err.payload.to_bytes().decode("utf-8", "replace")]
    s.close()
    with open(args.out, "w") as f:
        json.dump(out, f)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    h = sub.add_parser("hostile")
    h.add_argument("--connect", required=True)
    h.add_argument("--robot", required=True)
    h.add_argument("--flood", type=int, default=2000)
    h.add_argument("--out", required=True)
    q = sub.add_parser("query")
    q.add_argument("--connect", required=True)
    q.add_argument("--region", required=True)
    q.add_argument("--out", required=True)
    args = ap.parse_args()
    (hostile if args.cmd == "hostile" else query)(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
