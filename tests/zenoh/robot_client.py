#!/usr/bin/env python3
"""An outside client of tilt3d-bridge: Eclipse Zenoh's own Python binding
(PyPI `eclipse-zenoh`), nothing of ours. It subscribes to one robot's keys
and decodes the samples with the byte layouts the README documents
("Beyond one robot"), written out here independently with `struct`.

    robot_client.py --listen tcp/127.0.0.1:PORT --robot ID --out result.json

It listens (the robot's bridge connects to it, as to an operator's laptop),
runs until SIGTERM/SIGINT, then writes what it read as JSON, atomically:
per key the samples taken and refused, the last map tile (every known cell),
the verdicts, the last pose and each process's last heartbeat counters.
A sample whose encoding names another type or wire version, or whose size
is not the layout's, is refused and counted, never decoded.
"""

import argparse
import json
import os
import signal
import struct
import sys
import threading
import time

import zenoh

WIRE_VERSION = 2
MIME = "application/octet-stream"

# GridTile (README: 56-byte header, then 100 x 100 i16 elevation steps of
# 2 cm (i16::MIN = unknown), then 100 x 100 i8 obstacle memory).
TILE_CELLS = 100
TILE_HEADER = struct.Struct("<QQQQiiiiiI")
TILE_SIZE = TILE_HEADER.size + 3 * TILE_CELLS * TILE_CELLS
ELEVATION_UNKNOWN = -32768
# FlatnessVerdict, 48 bytes.
VERDICT = struct.Struct("<QQQQfHHHBB4x")
# PoseStamped, 104 bytes.
POSE = struct.Struct("<QQdddddddddd II")
# Heartbeat: 64-byte header, then 24 counters of (24-byte name, u64).
HEARTBEAT_HEADER = struct.Struct("<QQQII24sII")
COUNTER = struct.Struct("<24sQ")
HEARTBEAT_COUNTERS = 24
HEARTBEAT_SIZE = HEARTBEAT_HEADER.size + HEARTBEAT_COUNTERS * COUNTER.size

TYPES = {
    "map/tile": ("GridTile", TILE_SIZE),
    "map/flatness": ("FlatnessVerdict", VERDICT.size),
    "pose": ("PoseStamped", POSE.size),
    "heartbeat": ("Heartbeat", HEARTBEAT_SIZE),
}


def name(raw):
    return raw.split(b"\0", 1)[0].decode("ascii", "replace")


class Reader:
    def __init__(self, robot):
        self.prefix = f"tilt3d/{robot}/"
        self.lock = threading.Lock()
        self.taken = {}
        self.refused = {}
        self.refusals = []
        self.tile = None
        self.tiles = 0
        self.verdicts = []
        self.pose = None
        self.heartbeats = {}

    def refuse(self, key, why):
        self.refused[key] = self.refused.get(key, 0) + 1
        if len(self.refusals) < 20:
            self.refusals.append(f"{key}: {why}")

    def on_sample(self, sample):
        key = str(sample.key_expr)
        data = sample.payload.to_bytes()
        encoding = str(sample.encoding)
        with self.lock:
            if not key.startswith(self.prefix):
                return self.refuse(key, "another robot")
            stream = key[len(self.prefix):]
            if stream not in TYPES:
                return self.refuse(key, "unknown stream")
            type_name, size = TYPES[stream]
            want = f"{MIME};tilt3d.{type_name}.v{WIRE_VERSION}"
            if encoding != want:
                return self.refuse(key, f"encoding {encoding!r}, expected {want!r}")
            if len(data) != size:
                return self.refuse(key, f"{len(data)} bytes, expected {size}")
            self.taken[key] = self.taken.get(key, 0) + 1
            getattr(self, "take_" + stream.replace("/", "_"))(data)

    def take_map_tile(self, data):
        (seq, stamp_ns, scan_seq, scan_receive_ns, m0, n0, rx_mm, ry_mm, heading_cdeg, _r) = TILE_HEADER.unpack_from(data)
        n = TILE_CELLS * TILE_CELLS
        elevation = struct.unpack_from(f"<{n}h", data, TILE_HEADER.size)
        obstacle = struct.unpack_from(f"<{n}b", data, TILE_HEADER.size + 2 * n)
        cells = [
            [i // TILE_CELLS, i % TILE_CELLS, elevation[i], obstacle[i]]
            for i in range(n)
            if elevation[i] != ELEVATION_UNKNOWN or obstacle[i] != -1
        ]
        self.tiles += 1
        self.tile = {
            "seq": seq,
            "stamp_ns": stamp_ns,
            "scan_seq": scan_seq,
            "origin_m": m0,
            "origin_n": n0,
            "robot_mm": [rx_mm, ry_mm],
            "robot_heading_cdeg": heading_cdeg,
            "cells": cells,
        }

    def take_map_flatness(self, data):
        (seq, stamp_ns, scan_seq, _rx, gradient_cm, obstacle, unknown, known, state, degraded) = VERDICT.unpack(data)
        self.verdicts.append({
            "seq": seq,
            "scan_seq": scan_seq,
            "worst_gradient_cm": gradient_cm,
            "obstacle_cells": obstacle,
            "unknown_cells": unknown,
            "known_cells": known,
            "state": state,
            "degraded": degraded,
        })

    def take_pose(self, data):
        v = POSE.unpack(data)
        self.pose = {"seq": v[0], "x_m": v[2], "y_m": v[3], "heading_deg": v[5], "flags": v[12]}

    def take_heartbeat(self, data):
        (seq, _stamp, _start, pid, wire_version, role, count, _r) = HEARTBEAT_HEADER.unpack_from(data)
        counters = {}
        for i in range(min(count, HEARTBEAT_COUNTERS)):
            cname, value = COUNTER.unpack_from(data, HEARTBEAT_HEADER.size + i * COUNTER.size)
            counters[name(cname)] = value
        self.heartbeats[name(role)] = {"seq": seq, "pid": pid, "wire_version": wire_version, "counters": counters}

    def result(self):
        with self.lock:
            return {
                "taken": self.taken,
                "refused": self.refused,
                "refusals": self.refusals,
                "tiles": self.tiles,
                "last_tile": self.tile,
                "verdicts": self.verdicts,
                "last_pose": self.pose,
                "heartbeats": self.heartbeats,
            }


# TurntableCommand (40 bytes) and TurntableReply (128 bytes).
COMMAND = struct.Struct("<IIdddd")
REPLY = struct.Struct("<II120s")
MOVE_TO, STOP, RUN_PROGRAM = 1, 2, 3


def command_encoding(version=WIRE_VERSION):
    return f"{MIME};tilt3d.TurntableCommand.v{version}"


def ask(session, key, payload, encoding, timeout=4.0):
    """One query; what came back: ("ok", accepted, reason), ("err", text) or ("none",)."""
    kwargs = {"payload": payload, "timeout": timeout}
    if encoding is not None:
        kwargs["encoding"] = zenoh.Encoding(encoding)
    for reply in session.get(key, **kwargs):
        if reply.ok is not None:
            data = reply.ok.payload.to_bytes()
            enc = str(reply.ok.encoding)
            if enc != f"{MIME};tilt3d.TurntableReply.v{WIRE_VERSION}" or len(data) != REPLY.size:
                return ["bad-reply", enc, len(data)]
            accepted, _r, reason = REPLY.unpack(data)
            return ["ok", accepted, name(reason)]
        return ["err", reply.err.payload.to_bytes().decode("utf-8", "replace")]
    return ["none"]


def send_commands(session, robot):
    """Good and bad turntable commands through the bridge; each reply recorded."""
    key = f"tilt3d/{robot}/turntable/command"
    good = COMMAND.pack(MOVE_TO, 0, 20.0, 0.0, 0.0, 0.0)
    out = {
        "move_to": ask(session, key, good, command_encoding()),
        "out_of_limits": ask(session, key, COMMAND.pack(MOVE_TO, 0, 500.0, 0.0, 0.0, 0.0), command_encoding()),
        "unknown_kind": ask(session, key, COMMAND.pack(77, 0, 0.0, 0.0, 0.0, 0.0), command_encoding()),
        "wrong_size": ask(session, key, good[:39], command_encoding()),
        "wrong_version": ask(session, key, good, command_encoding(1)),
        "wrong_type": ask(session, key, good, f"{MIME};tilt3d.GridTile.v{WIRE_VERSION}"),
        "no_encoding": ask(session, key, os.urandom(40), None),
        "garbage": ask(session, key, os.urandom(1000), "text/plain"),
    }
    # A flood: 300 bad queries at once, each answered (or dropped by the
    # bridge's bounded queue, then the sender sees no reply); the bridge and
    # the group carry on.
    pending = [session.get(key, payload=os.urandom(40), encoding=zenoh.Encoding(command_encoding()), timeout=4.0)
               for _ in range(300)]
    # Random bytes of the right size decode as a command (any 40 bytes do):
    # the controller refuses them.
    flood = {"err": 0, "refused": 0, "accepted": 0, "none": 0}
    for h in pending:
        got = "none"
        for reply in h:
            if reply.ok is None:
                got = "err"
            else:
                data = reply.ok.payload.to_bytes()
                got = "accepted" if len(data) == REPLY.size and REPLY.unpack(data)[0] == 1 else "refused"
            break
        flood[got] += 1
    out["flood"] = flood
    out["run_program"] = ask(session, key, COMMAND.pack(RUN_PROGRAM, 0, 0.0, 0.0, 0.0, 0.0), command_encoding())
    return out


def write_atomic(path, text):
    tmp = f"{path}.tmp{os.getpid()}"
    with open(tmp, "w") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.rename(tmp, path)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--listen", required=True, help="Zenoh endpoint to listen on, e.g. tcp/127.0.0.1:7447")
    ap.add_argument("--robot", required=True, help="robot id (the bridge's bridge.robot_id)")
    ap.add_argument("--out", required=True, help="where to write the JSON result")
    ap.add_argument("--ready", help="file written once subscribed")
    ap.add_argument("--commands", action="store_true",
                    help="once map tiles arrive, send good and bad turntable commands and record the replies")
    args = ap.parse_args()

    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("peer"))
    conf.insert_json5("listen/endpoints", json.dumps([args.listen]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    reader = Reader(args.robot)
    with zenoh.open(conf) as session:
        # Everything under tilt3d/: another robot's samples are counted too.
        sub = session.declare_subscriber("tilt3d/**", reader.on_sample)
        if args.ready:
            write_atomic(args.ready, "ready\n")
        commands = None
        while not stop.is_set():
            time.sleep(0.05)
            if args.commands and commands is None and reader.tiles >= 5:
                commands = send_commands(session, args.robot)
        sub.undeclare()
    result = reader.result()
    result["commands"] = commands
    write_atomic(args.out, json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
