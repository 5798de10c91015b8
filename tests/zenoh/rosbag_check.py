#!/usr/bin/env python3
"""Reads a rosbag2 bag with rosbags (tests/tests/ros2.rs): every message of
every topic, deserialised with the schemas the bag carries and rosbags'
own ROS 2 Jazzy type store. Writes counts, failures and the last costmap as
JSON."""

import json
import sys
from pathlib import Path

from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore


def main():
    bag, out = Path(sys.argv[1]), sys.argv[2]
    store = get_typestore(Stores.ROS2_JAZZY)
    counts, errors, last, stamps_ok = {}, [], {}, True
    with AnyReader([bag], default_typestore=store) as reader:
        connections = [{"topic": c.topic, "type": c.msgtype, "digest": c.digest} for c in reader.connections]
        for c, log_time, raw in reader.messages():
            try:
                msg = reader.deserialize(raw, c.msgtype)
            except Exception as e:  # noqa: BLE001 - recorded, the test fails on it
                errors.append(f"{c.topic}: {e}")
                continue
            counts[c.topic] = counts.get(c.topic, 0) + 1
            header = getattr(msg, "header", None)
            if header is not None:
                stamp = header.stamp.sec * 1_000_000_000 + header.stamp.nanosec
                stamps_ok &= abs(stamp - log_time) < 1_000_000_000
            last[c.topic] = msg
    m = last.get("/tilt3d/costmap")
    result = {
        "connections": connections,
        "counts": counts,
        "errors": errors[:5],
        "error_count": len(errors),
        "stamps_near_log_times": stamps_ok,
        "last_costmap": None if m is None else {
            "origin": [m.info.origin.position.x, m.info.origin.position.y],
            "data": [int(v) for v in m.data],
        },
    }
    with open(out, "w") as f:
        json.dump(result, f)


if __name__ == "__main__":
    main()
