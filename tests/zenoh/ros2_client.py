#!/usr/bin/env python3
"""What a ROS 2 user's tools make of tilt3d-bridge's ROS 2 node (tests/tests/ros2.rs).

Only clients nobody in tilt3d wrote read the bridge here:
- ``pamoja-ros2`` builds the rmw_zenoh data key of each topic from its name,
  type and hash; ``eclipse-zenoh`` subscribes to exactly that key;
- ``rosbags`` (its built-in ROS 2 Jazzy type store) computes every type's
  RIHS01 hash and deserialises every CDR payload;
- ``zenoh-ros2-sdk`` computes the hashes again from ``.msg`` files, lists the
  graph from the liveliness tokens (``ros2 topic list`` / ``topic info``) and
  subscribes to ``~/costmap`` as a ROS 2 node would;
- then it turns hostile: malformed liveliness tokens and a flood of queries
  on the node's keys, while it keeps counting what still arrives.

It connects (client mode, retrying until the bridge listens) and runs until
SIGTERM, then writes what it saw as JSON to --out.
"""

import argparse
import json
import os
import shutil
import signal
import statistics
import struct
import sys
import tempfile
import threading
import time

import zenoh
import pamoja.ros2 as pamoja
from rosbags.typesys import Stores, get_typestore, get_types_from_msg

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
FRONT_STRIP_MSG = os.path.join(ROOT, "deploy/ros2/tilt3d_msgs/msg/FrontStrip.msg")

TOPICS = {
    "costmap": ("~/costmap", "nav_msgs/msg/OccupancyGrid"),
    "elevation": ("~/elevation", "nav_msgs/msg/OccupancyGrid"),
    "front_strip": ("~/front_strip", "tilt3d_msgs/msg/FrontStrip"),
    "scan": ("~/scan", "sensor_msgs/msg/LaserScan"),
    "tf": ("/tf", "tf2_msgs/msg/TFMessage"),
}


def fqn(namespace, node, topic):
    ns = namespace.rstrip("/")
    if topic.startswith("~/"):
        return f"{ns}/{node}/{topic[2:]}"
    return topic if topic.startswith("/") else f"{ns}/{topic}"


def open_client(endpoint, deadline_s=60.0):
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    t0 = time.monotonic()
    while True:
        try:
            return zenoh.open(conf)
        except Exception as e:  # the bridge is not listening yet
            if time.monotonic() - t0 > deadline_s:
                raise SystemExit(f"could not connect to {endpoint}: {e}")
            time.sleep(0.2)


def percentile(xs, q):
    if not xs:
        return None
    s = sorted(xs)
    return s[min(len(s) - 1, int(round(q / 100.0 * (len(s) - 1))))]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--connect", required=True, help="the bridge's listen locator, tcp/127.0.0.1:PORT")
    ap.add_argument("--domain", type=int, default=0)
    ap.add_argument("--namespace", default="/")
    ap.add_argument("--node", default="tilt3d")
    ap.add_argument("--out", required=True)
    ap.add_argument("--hostile-after", type=float, default=4.0, help="seconds of data before the hostile phase")
    args = ap.parse_args()
    host, port = args.connect.split("/", 1)[1].rsplit(":", 1)

    store = get_typestore(Stores.ROS2_JAZZY)
    store.register(get_types_from_msg(open(FRONT_STRIP_MSG).read(), "tilt3d_msgs/msg/FrontStrip"))
    hashes = {ty: store.hash_rihs01(ty) for _, ty in TOPICS.values()}

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())

    session = open_client(args.connect)
    lock = threading.Lock()
    seen = {name: {"count": 0, "bytes": 0, "errors": [], "attachments": [], "first_wall": None, "last_wall": None}
            for name in TOPICS}
    last = {}
    costmap_latency_ms = []
    tf_frames = set()
    keys = {}
    subs = []

    def listener(name, ty):
        def on_sample(sample):
            now = time.time_ns()
            payload = sample.payload.to_bytes()
            att = sample.attachment.to_bytes() if sample.attachment is not None else b""
            with lock:
                rec = seen[name]
                rec["count"] += 1
                rec["bytes"] += len(payload)
                rec["first_wall"] = rec["first_wall"] or now
                rec["last_wall"] = now
                if len(att) == 33 and att[16] == 16:
                    seq, stamp = struct.unpack_from("<qq", att)
                    rec["attachments"].append([seq, stamp, att[17:].hex()])
                else:
                    rec["errors"].append(f"attachment of {len(att)} bytes")
                try:
                    msg = store.deserialize_cdr(payload, ty)
                except Exception as e:  # noqa: BLE001 - recorded, the test fails on it
                    rec["errors"].append(f"deserialize: {e}")
                    return
                if name == "costmap":
                    stamp_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
                    costmap_latency_ms.append((now - stamp_ns) / 1e6)
                if name == "tf":
                    for t in msg.transforms:
                        tf_frames.add((t.header.frame_id, t.child_frame_id))
                last[name] = msg
        return on_sample

    for name, (topic, ty) in TOPICS.items():
        key = pamoja.entity_key(args.domain, fqn(args.namespace, args.node, topic), ty, hashes[ty])
        if key is None:
            raise SystemExit(f"pamoja refused {topic} {ty} {hashes[ty]}")
        keys[name] = key
        subs.append(session.declare_subscriber(key, listener(name, ty)))

    # zenoh-ros2-sdk: hashes from .msg files, and a subscriber of its own.
    msgs_dir = tempfile.mkdtemp(prefix="tilt3d-ros2-msgs-")
    shutil.copytree(os.path.join(ROOT, "processes/ros2/msg"), msgs_dir, dirs_exist_ok=True)
    shutil.copytree(os.path.join(ROOT, "deploy/ros2/tilt3d_msgs"), os.path.join(msgs_dir, "tilt3d_msgs"),
                    dirs_exist_ok=True)
    import zenoh_ros2_sdk as sdk
    from zenoh_ros2_sdk.utils import get_type_hash, load_dependencies_recursive
    registry = sdk.get_registry(msgs_dir)
    sdk_hashes = {}
    for _, ty in TOPICS.values():
        text = open(registry.get_msg_file_path(ty)).read()
        sdk_hashes[ty] = get_type_hash(ty, msg_definition=text,
                                       dependencies=load_dependencies_recursive(ty, text, registry))
    sdk_costmaps = []
    costmap_fqn = fqn(args.namespace, args.node, "~/costmap")
    sdk_sub = sdk.ROS2Subscriber(topic=costmap_fqn, msg_type="nav_msgs/msg/OccupancyGrid",
                                 callback=lambda m: sdk_costmaps.append((m.info.width, m.info.height)),
                                 router_ip=host, router_port=int(port), domain_id=args.domain)

    discovery = {}
    hostile = {}
    t_first = None
    while not stop.is_set():
        time.sleep(0.1)
        with lock:
            have = seen["costmap"]["count"]
        if have and t_first is None:
            t_first = time.monotonic()
        if t_first is not None and not discovery and time.monotonic() - t_first > 1.0:
            topics = sdk.get_topic_names_and_types(domain_id=args.domain, router_ip=host, router_port=int(port),
                                                   timeout=2.0)
            info = sdk.get_topic_info(costmap_fqn, domain_id=args.domain, router_ip=host, router_port=int(port),
                                      timeout=2.0, verbose=True)
            nodes = []
            for reply in session.liveliness().get(f"@ros2_lv/{args.domain}/**", timeout=2.0):
                if reply.ok is not None:
                    parts = str(reply.ok.key_expr).split("/")
                    if len(parts) >= 9 and parts[5] == "NN":
                        nodes.append([parts[7], parts[8]])
            discovery = {
                "topics": [[t, ts] for t, ts in topics],
                "costmap_publishers": [
                    {"node": p.node_name, "namespace": p.node_namespace, "type": p.topic_type,
                     "hash": p.type_hash, "qos": p.qos}
                    for p in (info.publishers if info else [])
                ],
                "nodes": nodes,
            }
        if t_first is not None and not hostile and time.monotonic() - t_first > args.hostile_after:
            with lock:
                before = seen["costmap"]["count"]
            t0 = time.monotonic()
            # Malformed tokens on the graph: a ROS node parsing them must skip them, and we
            # must not notice. Then a flood of queries on every key the node has.
            tokens = [session.liveliness().declare_token(k) for k in (
                f"@ros2_lv/{args.domain}/garbage",
                f"@ros2_lv/{args.domain}/zz/1/2/MS/%/%/x/%tilt3d%costmap/bad_type/RIHS01_00/not:a:qos",
                f"@ros2_lv/{args.domain}/zz/1/3/MS/%/%/x/%tilt3d%costmap/nav_msgs::msg::dds_::OccupancyGrid_/"
                f"{hashes['nav_msgs/msg/OccupancyGrid']}/2:1:2,0:,:,:,,",
            )]
            # A subscriber whose QoS a DDS publisher would refuse (best effort,
            # transient local, keep all): rmw_zenoh has no incompatible QoS,
            # and its history query finds no queryable of ours to ask.
            odd_qos = []
            odd = sdk.ROS2Subscriber(topic=costmap_fqn, msg_type="nav_msgs/msg/OccupancyGrid",
                                     callback=lambda m: odd_qos.append(m.info.width), qos="2:1:2,:,:,:,,",
                                     router_ip=host, router_port=int(port), domain_id=args.domain)
            replies = 0
            for i in range(2000):
                for reply in session.get(f"{args.domain}/**" if i % 2 else "@ros2_lv/**", timeout=0.05):
                    replies += 1
            flood_s = time.monotonic() - t0
            time.sleep(1.0)
            with lock:
                after = seen["costmap"]["count"]
            odd.close()
            hostile = {"queries": 2000, "replies": replies, "flood_s": flood_s, "odd_qos_costmaps": len(odd_qos),
                       "costmaps_before": before, "costmaps_during_and_after": after - before,
                       "tokens": len(tokens)}

    # Samples in flight arrive within this.
    time.sleep(0.3)
    out = {"keys": keys, "hashes_rosbags": hashes, "hashes_sdk": sdk_hashes, "discovery": discovery,
           "hostile": hostile, "sdk_costmaps": len(sdk_costmaps), "sdk_costmap_shapes": sorted(set(sdk_costmaps)),
           "tf_frames": sorted(tf_frames), "topics": {}}
    with lock:
        for name, rec in seen.items():
            atts = rec["attachments"]
            seqs = [a[0] for a in atts]
            span_s = ((rec["last_wall"] - rec["first_wall"]) / 1e9) if rec["count"] > 1 else 0.0
            out["topics"][name] = {
                "count": rec["count"], "bytes": rec["bytes"], "span_s": span_s,
                "errors": rec["errors"][:5], "error_count": len(rec["errors"]),
                "seq_increasing": all(b > a for a, b in zip(seqs, seqs[1:])),
                "first_seq": seqs[0] if seqs else None, "last_seq": seqs[-1] if seqs else None,
                "gids": sorted({a[2] for a in atts}),
                "stamp_skew_ms": (max(abs(a[1] / 1e6 - time.time() * 1e3) for a in atts[-1:]) if atts else None),
            }
        lat = costmap_latency_ms
        out["costmap_latency_ms"] = {"n": len(lat), "p50": percentile(lat, 50), "p99": percentile(lat, 99),
                                     "median": statistics.median(lat) if lat else None}
        if "costmap" in last:
            m = last["costmap"]
            out["last_costmap"] = {
                "frame": m.header.frame_id, "width": m.info.width, "height": m.info.height,
                "resolution": float(m.info.resolution),
                "origin": [m.info.origin.position.x, m.info.origin.position.y, m.info.origin.position.z,
                           m.info.origin.orientation.w],
                "data": [int(v) for v in m.data],
            }
        if "elevation" in last:
            m = last["elevation"]
            out["last_elevation"] = {"origin": [m.info.origin.position.x, m.info.origin.position.y],
                                     "data": [int(v) for v in m.data]}
        if "front_strip" in last:
            m = last["front_strip"]
            out["last_front_strip"] = {"state": m.state, "scan_seq": m.scan_seq, "known_cells": m.known_cells,
                                       "frame": m.header.frame_id}
        if "scan" in last:
            m = last["scan"]
            out["last_scan"] = {"frame": m.header.frame_id, "n": len(m.ranges), "angle_min": m.angle_min,
                                "angle_max": m.angle_max, "increment": m.angle_increment,
                                "finite": sum(1 for r in m.ranges if r == r and r != float("inf"))}
        if "tf" in last:
            out["last_tf"] = [
                {"parent": t.header.frame_id, "child": t.child_frame_id,
                 "t": [t.transform.translation.x, t.transform.translation.y, t.transform.translation.z],
                 "q": [t.transform.rotation.x, t.transform.rotation.y, t.transform.rotation.z,
                       t.transform.rotation.w]}
                for t in last["tf"].transforms
            ]
    tmp = args.out + ".tmp"
    with open(tmp, "w") as f:
        json.dump(out, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, args.out)
    try:
        sdk_sub.close()
    except Exception:  # noqa: BLE001 - closing at exit
        pass
    session.close()
    shutil.rmtree(msgs_dir, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
