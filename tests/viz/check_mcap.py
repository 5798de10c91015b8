#!/usr/bin/env python3
"""Checks a tilt3d-viz recording with readers independent of the Rust code.

    python3 check_mcap.py RUN.mcap [--duration-s S] [--json]

Reads the file with the `mcap` package, decodes every Foxglove channel twice
(from the schema embedded in the file, through `mcap-protobuf-support`, and
with the well-known classes of `foxglove-schemas-protobuf`, which must agree),
decodes the JSON verdicts and the raw `tilt3d-repr-c` channels with
`struct`, and checks that every channel carries plausible data. Prints a
JSON summary (messages per channel, file size); exits 1 naming every failed
check, 0 when all pass.
"""

import argparse
import json
import math
import os
import struct
import sys
import tomllib
from collections import defaultdict

from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.Grid_pb2 import Grid
from foxglove_schemas_protobuf.LaserScan_pb2 import LaserScan
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
from mcap.decoder import DecoderFactory as McapDecoderFactory
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

WELL_KNOWN = {
    "/tilt3d/scan": ("foxglove.LaserScan", LaserScan),
    "/tilt3d/points": ("foxglove.PointCloud", PointCloud),
    "/tilt3d/map/elevation": ("foxglove.Grid", Grid),
    "/tilt3d/map/obstacle": ("foxglove.Grid", Grid),
    "/tf": ("foxglove.FrameTransforms", FrameTransforms),
}
# Raw channels (shared-types/src/recording.rs): schema name (before the wire
# version `v<N>`) and byte size.
RAW = {
    "/tilt3d/raw/scan": ("tilt3d.ScanPacket.v", 864),
    "/tilt3d/raw/turntable_state": ("tilt3d.TurntableState.v", 56),
    "/tilt3d/raw/pose": ("tilt3d.PoseStamped.v", 104),
    "/tilt3d/raw/map_tile": ("tilt3d.GridTile.v", 56 + 3 * 100 * 100),
    "/tilt3d/raw/flatness": ("tilt3d.FlatnessVerdict.v", 48),
}
FLATNESS = "/tilt3d/map/flatness"
BEAM_COUNTS = {101, 181, 361, 401}
NO_ECHO_MIN = 8192


class BytesDecoderFactory(McapDecoderFactory):
    """The raw `tilt3d-repr-c` and the JSON channels: checked below from their bytes."""

    def decoder_for(self, message_encoding, schema):
        if message_encoding in ("tilt3d-repr-c", "json"):
            return bytes
        return None


class Checks:
    def __init__(self):
        self.failures = []  # the first 50
        self.failed = 0

    def expect(self, ok, what):
        if not ok:
            if len(self.failures) < 50:
                self.failures.append(what)
            self.failed += 1
        return ok


def floats(data, offset, stride, count):
    return [struct.unpack_from("<f", data, offset + k * stride)[0] for k in range(count)]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mcap")
    ap.add_argument("--duration-s", type=float, default=None, help="recorded seconds: scans must be ≈ 25 Hz × this")
    args = ap.parse_args()
    c = Checks()
    counts = defaultdict(int)
    seen_frames = set()
    stats = defaultdict(int)
    last_raw_seq = {}
    log_times = defaultdict(list)

    with open(args.mcap, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        c.expect(summary is not None, "the file has no summary section (not finished cleanly)")
        channels = {ch.topic: (ch, summary.schemas.get(ch.schema_id)) for ch in summary.channels.values()} if summary else {}
        for topic in list(WELL_KNOWN) + list(RAW) + [FLATNESS]:
            c.expect(topic in channels, f"channel {topic} missing")
        for topic, (name, _) in WELL_KNOWN.items():
            if topic in channels:
                ch, schema = channels[topic]
                c.expect(ch.message_encoding == "protobuf", f"{topic}: encoding {ch.message_encoding}")
                c.expect(schema is not None and schema.name == name, f"{topic}: schema {schema and schema.name}, want {name}")
        for topic, (name, _) in RAW.items():
            if topic in channels:
                ch, schema = channels[topic]
                c.expect(ch.message_encoding == "tilt3d-repr-c", f"{topic}: encoding {ch.message_encoding}")
                ok = schema is not None and schema.name.startswith(name) and schema.name[len(name):].isdigit()
                c.expect(ok, f"{topic}: schema {schema and schema.name}")
                c.expect(ok and schema.data.startswith(schema.name.encode() + b":"), f"{topic}: schema text")

        config = [m for m in reader.iter_metadata() if m.name == "tilt3d.robot_config"]
        if c.expect(len(config) == 1, f"{len(config)} robot config metadata records"):
            try:
                robot = tomllib.loads(config[0].metadata.get("toml", ""))
                c.expect("ipc" in robot or "mount" in robot or robot == {}, "robot TOML has none of its sections")
            except tomllib.TOMLDecodeError as e:
                c.expect(False, f"robot TOML does not parse: {e}")

        f.seek(0)
        reader = make_reader(f, decoder_factories=[DecoderFactory(), BytesDecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
            topic = channel.topic
            counts[topic] += 1
            log_times[topic].append(message.log_time)
            if topic in WELL_KNOWN:
                # The well-known class must read the same bytes to the same message.
                cls = WELL_KNOWN[topic][1]
                known = cls()
                known.ParseFromString(message.data)
                if counts[topic] <= 3:
                    c.expect(known.SerializeToString() == decoded.SerializeToString(),
                             f"{topic}: embedded schema and foxglove-schemas-protobuf disagree")
                check_well_known(c, topic, known, stats, seen_frames)
            elif topic == FLATNESS:
                v = json.loads(message.data)
                c.expect(v.get("state") in ("free", "obstacle", "unknown"), f"verdict state {v.get('state')}")
                c.expect(v.get("known_cells", -1) + v.get("unknown_cells", -1) > 0, "verdict without cells")
                stats["verdict_" + str(v.get("state"))] += 1
            elif topic in RAW:
                name, size = RAW[topic]
                if not c.expect(len(message.data) == size, f"{topic}: {len(message.data)} bytes, want {size}"):
                    continue
                seq = struct.unpack_from("<Q", message.data, 0)[0]
                prev = last_raw_seq.get(topic)
                if prev is not None and seq <= prev:
                    stats[topic + " seq restarts"] += 1
                last_raw_seq[topic] = seq
                check_raw(c, topic, message.data, stats)

    # Sequences increase (a restart of a producer may reset them once or twice).
    for topic in RAW:
        c.expect(stats[topic + " seq restarts"] <= 2, f"{topic}: seq went back {stats[topic + ' seq restarts']} times")
    for topic in list(WELL_KNOWN) + list(RAW) + [FLATNESS]:
        c.expect(counts[topic] > 0, f"no messages on {topic}")
    c.expect(counts["/tilt3d/scan"] == counts["/tilt3d/raw/scan"], "every raw scan has its LaserScan")
    c.expect(counts["/tilt3d/map/elevation"] == counts["/tilt3d/raw/map_tile"], "every raw tile has its grids")
    if args.duration_s:
        want = 25.0 * args.duration_s
        n = counts["/tilt3d/raw/scan"]
        c.expect(0.8 * want <= n <= 1.2 * want + 30, f"{n} scans for {args.duration_s} s (want ≈ {want:.0f})")
        span_s = (max(log_times["/tilt3d/raw/scan"]) - min(log_times["/tilt3d/raw/scan"])) / 1e9 if n else 0
        c.expect(abs(span_s - n / 25.0) < 0.2 * n / 25.0 + 1.5, f"scan log times span {span_s:.1f} s for {n} scans")
    for frame in ("world->robot", "robot->pan", "pan->scanner"):
        c.expect(frame in seen_frames, f"no {frame} transform")
    c.expect(stats["points_accepted"] > 0, "no accepted points")
    c.expect(stats["elevation_known"] > 0, "no known elevation cell in any grid")
    c.expect(stats["scan_finite"] > 0, "no finite range in any scan")

    out = {
        "file": args.mcap,
        "bytes": os.path.getsize(args.mcap),
        "messages": dict(sorted(counts.items())),
        "stats": dict(sorted(stats.items())),
        "failed_checks": c.failed,
        "failures": c.failures,
    }
    print(json.dumps(out, indent=1))
    return 1 if c.failed else 0


def check_well_known(c, topic, m, stats, seen_frames):
    if topic == "/tilt3d/scan":
        c.expect(m.frame_id == "scanner", f"scan frame {m.frame_id}")
        c.expect(len(m.ranges) in BEAM_COUNTS, f"scan with {len(m.ranges)} ranges")
        c.expect(-math.pi / 2 - 1e-9 <= m.start_angle < 0 < m.end_angle <= math.pi / 2 + 1e-9,
                 f"scan angles {m.start_angle} .. {m.end_angle}")
        finite = [r for r in m.ranges if math.isfinite(r)]
        c.expect(all(0.0 <= r < 8.192 * 10 for r in finite), "scan range out of the LMS291's span")
        stats["scan_finite"] += len(finite)
        stats["scan_no_echo"] += len(m.ranges) - len(finite)
        c.expect(m.timestamp.seconds > 0, "scan without timestamp")
    elif topic == "/tilt3d/points":
        c.expect(m.frame_id == "world", f"points frame {m.frame_id}")
        names = {f.name: f.offset for f in m.fields}
        c.expect({"x", "y", "z", "red", "green", "blue", "alpha", "decision"} <= set(names), f"point fields {names}")
        if m.point_stride <= 0 or len(m.data) % m.point_stride:
            c.expect(False, f"point data {len(m.data)} bytes, stride {m.point_stride}")
            return
        n = len(m.data) // m.point_stride
        for k in range(n):
            base = k * m.point_stride
            x, y, z = struct.unpack_from("<fff", m.data, base + names["x"])
            d = m.data[base + names["decision"]]
            c.expect(all(math.isfinite(v) for v in (x, y, z)), "non-finite point")
            c.expect(d in (0, 2), f"point decision {d}")
            if d == 0:
                # Accepted points built the map: inside its height band.
                c.expect(-1.0 < z < 2.5, f"accepted point at height {z:.2f} m")
            else:
                # Rejected ones are where the raw range put them: the DAF's
                # artefacts (mixed pixels, spikes) may lie below the floor.
                c.expect(abs(z) < 82.0, f"rejected point at height {z:.2f} m")
            stats["points_accepted" if d == 0 else "points_rejected"] += 1
    elif topic in ("/tilt3d/map/elevation", "/tilt3d/map/obstacle"):
        c.expect(m.frame_id == "world", f"grid frame {m.frame_id}")
        c.expect(m.column_count == 100 and m.cell_stride == 4 and m.row_stride == 400, "grid layout")
        c.expect(abs(m.cell_size.x - 0.03) < 1e-9 and abs(m.cell_size.y - 0.03) < 1e-9, "grid cell size")
        c.expect(len(m.data) == 100 * 100 * 4, f"grid data {len(m.data)} bytes")
        c.expect(len(m.fields) == 1 and m.fields[0].type == 7, "grid field is one float32")
        values = floats(m.data, 0, 4, len(m.data) // 4)
        known = [v for v in values if not math.isnan(v)]
        if topic.endswith("elevation"):
            c.expect(all(-1.0 <= v <= 2.0 for v in known), "elevation outside −1 … 2 m")
            stats["elevation_known"] += len(known)
        else:
            c.expect(all(v in range(0, 10) for v in known), "obstacle memory outside 0 … 9")
            stats["obstacle_cells"] += sum(1 for v in known if v >= 1)
    elif topic == "/tf":
        for t in m.transforms:
            seen_frames.add(f"{t.parent_frame_id}->{t.child_frame_id}")
            q = t.rotation
            c.expect(abs(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w - 1.0) < 1e-6, "non-unit quaternion")


def check_raw(c, topic, data, stats):
    if topic == "/tilt3d/raw/scan":
        start_cdeg, res_cdeg, fov, count = struct.unpack_from("<hHHH", data, 40)
        unit = data[49]
        c.expect(count in BEAM_COUNTS and res_cdeg in (25, 50, 100) and fov in (100, 180), "raw scan layout")
        c.expect(unit in (0, 1), f"raw scan unit {unit}")
        ranges = struct.unpack_from(f"<{count}H", data, 60)
        stats["raw_scan_ranged"] += sum(1 for r in ranges if r < NO_ECHO_MIN)
    elif topic == "/tilt3d/raw/pose":
        x, y, z, heading = struct.unpack_from("<dddd", data, 16)
        c.expect(all(math.isfinite(v) for v in (x, y, z, heading)), "raw pose not finite")
    elif topic == "/tilt3d/raw/turntable_state":
        pan, pitch = struct.unpack_from("<dd", data, 16)
        c.expect(-150.5 <= pan <= 150.5 and -50.5 <= pitch <= 15.5, f"table angles {pan}, {pitch}")


if __name__ == "__main__":
    sys.exit(main())
