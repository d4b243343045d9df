#!/usr/bin/env python3
"""A Foxglove WebSocket client for a torqueloop live view (`run --live`).

A user-facing example and the CI's viewer: nothing here knows torqueloop's
code. It speaks the Foxglove WebSocket protocol with the `websockets`
package, decodes the ROS 2 CDR messages with the decoder of
`mcap-ros2-support` from the schemas the server advertises, and writes one
JSON line per received message:

    tools/live_client.py ws://127.0.0.1:8765 --topic /joint_states --topic /tf \
        --out received.jsonl

JSON lines: {"topic", "log_time", "stamp_ns", ...} with `position` for
sensor_msgs/msg/JointState (and `position_bits`, their IEEE 754 bits) and `transforms` [[parent, child, x, y, z, qx,
qy, qz, qw], ...] for tf2_msgs/msg/TFMessage, `markers` [[ns, id, type, action,
points, x, y, z], ...] (and `last_point_bits`) for
visualization_msgs/msg/MarkerArray; the last line is
{"summary": {...}} with the advertised topics and the counts.

It connects (retrying up to --connect-timeout s), subscribes to the given
topics and reads until the server closes the connection (the run ended) or
--max-s. Test modes: --stall-after N stops reading after N messages (the
connection stays open, the socket's buffers fill up) for --stall-s seconds;
--disconnect-after N closes the connection after N messages.

Like tools/mcap_counts.py it creates (once) the virtual environment
`.venv-mcap/` next to this file with its packages and re-runs itself there.
Exit code 1 if it never connected or received nothing it subscribed to.
"""

import argparse
import asyncio
import json
import os
import struct
import subprocess
import sys
import time
import venv

HERE = os.path.dirname(os.path.abspath(__file__))
VENV = os.path.join(HERE, ".venv-mcap")
PACKAGES = ["mcap>=1.1", "mcap-ros2-support>=0.5", "websockets>=12"]


def ensure_venv(script=None, packages=PACKAGES, modules=("websockets", "mcap_ros2")):
    """Re-run `script` (default: this file) inside a venv that has
    `packages` (created on first use; installed unless `modules` import)."""
    py = os.path.join(VENV, "bin", "python")
    if os.path.abspath(sys.prefix) == os.path.abspath(VENV):
        return
    if not os.path.exists(py):
        print(f"creating {VENV} ...", file=sys.stderr)
        venv.EnvBuilder(with_pip=True).create(VENV)
    check = subprocess.run([py, "-c", "import " + ", ".join(modules)], capture_output=True)
    if check.returncode != 0:
        print(f"installing {' '.join(packages)} into {VENV} ...", file=sys.stderr)
        subprocess.check_call([py, "-m", "pip", "install", "-q", *packages])
    os.execv(py, [py, script or os.path.abspath(__file__), *sys.argv[1:]])


def stamp_ns(msg):
    s = msg.header.stamp
    return s.sec * 1_000_000_000 + s.nanosec


def row(topic, schema, log_time, msg):
    out = {"topic": topic, "log_time": log_time}
    if schema == "sensor_msgs/msg/JointState":
        out["stamp_ns"] = stamp_ns(msg)
        out["position"] = list(msg.position)
        # The IEEE 754 bits, for exact comparisons (a JSON reader may round).
        out["position_bits"] = [struct.unpack("<Q", struct.pack("<d", x))[0] for x in msg.position]
    elif schema == "tf2_msgs/msg/TFMessage":
        ts = msg.transforms
        out["stamp_ns"] = stamp_ns(ts[0]) if ts else None
        out["transforms"] = [
            [
                t.header.frame_id,
                t.child_frame_id,
                t.transform.translation.x,
                t.transform.translation.y,
                t.transform.translation.z,
                t.transform.rotation.x,
                t.transform.rotation.y,
                t.transform.rotation.z,
                t.transform.rotation.w,
            ]
            for t in ts
        ]
    elif schema == "visualization_msgs/msg/MarkerArray":
        ms = msg.markers
        out["stamp_ns"] = stamp_ns(ms[0]) if ms else None
        out["markers"] = [
            [m.ns, m.id, m.type, m.action, len(m.points), m.pose.position.x, m.pose.position.y, m.pose.position.z]
            for m in ms
        ]
        # The newest point of each line strip, as IEEE 754 bits.
        out["last_point_bits"] = [
            [struct.unpack("<Q", struct.pack("<d", v))[0] for v in (m.points[-1].x, m.points[-1].y, m.points[-1].z)]
            for m in ms
            if m.points
        ]
    elif schema == "std_msgs/msg/String":
        out["data_len"] = len(msg.data)
        out["is_urdf"] = msg.data.lstrip().startswith("<?xml") and "<robot" in msg.data
    elif hasattr(msg, "header"):
        out["stamp_ns"] = stamp_ns(msg)
    return out


async def run(args):
    import websockets
    from mcap_ros2._dynamic import generate_dynamic

    deadline = time.monotonic() + args.connect_timeout
    ws = None
    while ws is None:
        try:
            ws = await websockets.connect(
                args.url, subprotocols=["foxglove.sdk.v1"], max_size=None, ping_interval=None
            )
        except (OSError, websockets.exceptions.InvalidHandshake):
            if time.monotonic() > deadline:
                print(f"live_client: could not connect to {args.url}", file=sys.stderr)
                return 1
            await asyncio.sleep(0.05)
    advertised = {}  # channel id -> (topic, schema name, decoder)
    subs = {}  # subscription id -> channel id
    counts = {}
    received = 0
    out = open(args.out, "w") if args.out else sys.stdout
    started = time.monotonic()
    closed_by_server = False
    try:
        while time.monotonic() - started < args.max_s:
            try:
                frame = await asyncio.wait_for(ws.recv(), timeout=1.0)
            except asyncio.TimeoutError:
                continue
            except websockets.exceptions.ConnectionClosed:
                closed_by_server = True
                break
            if isinstance(frame, str):
                m = json.loads(frame)
                if m.get("op") == "advertise":
                    new = []
                    for c in m["channels"]:
                        if c["topic"] in args.topic and c["id"] not in advertised:
                            dec = generate_dynamic(c["schemaName"], c["schema"])[c["schemaName"]]
                            advertised[c["id"]] = (c["topic"], c["schemaName"], dec)
                            sid = len(subs) + 1
                            subs[sid] = c["id"]
                            new.append({"id": sid, "channelId": c["id"]})
                        counts.setdefault(c["topic"], 0)
                    if new:
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
                continue
            if frame[0] != 1:  # message data
                continue
            sid, log_time = struct.unpack_from("<IQ", frame, 1)
            cid = subs.get(sid)
            if cid is None:
                continue
            topic, schema, dec = advertised[cid]
            msg = dec(frame[13:])
            counts[topic] = counts.get(topic, 0) + 1
            received += 1
            out.write(json.dumps(row(topic, schema, log_time, msg)) + "\n")
            if args.disconnect_after and received >= args.disconnect_after:
                await ws.close()
                break
            if args.stall_after and received == args.stall_after:
                # Stop reading: the server's queue for this client fills up.
                await asyncio.sleep(args.stall_s)
    finally:
        summary = {
            "advertised": sorted(counts),
            "counts": {t: counts[t] for t in args.topic if t in counts},
            "received": received,
            "closed_by_server": closed_by_server,
        }
        out.write(json.dumps({"summary": summary}) + "\n")
        if out is not sys.stdout:
            out.close()
        try:
            await ws.close()
        except Exception:
            pass
    return 0 if received > 0 else 1


def main():
    if sys.argv[1:] == ["--setup"]:
        # Only create (or complete) the venv: tools/test.sh does this before
        # the tests, so no test waits for pip while its run goes by.
        ensure_venv()
        return
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("url")
    ap.add_argument("--topic", action="append", required=True)
    ap.add_argument("--out")
    ap.add_argument("--connect-timeout", type=float, default=30.0)
    ap.add_argument("--max-s", type=float, default=120.0)
    ap.add_argument("--stall-after", type=int, default=0)
    ap.add_argument("--stall-s", type=float, default=0.0)
    ap.add_argument("--disconnect-after", type=int, default=0)
    ap.add_argument("--no-venv", action="store_true", help="use the current interpreter")
    args = ap.parse_args()
    if not args.no_venv:
        ensure_venv()
    sys.exit(asyncio.run(run(args)))


if __name__ == "__main__":
    main()
