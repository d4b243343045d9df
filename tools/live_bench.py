#!/usr/bin/env python3
"""What one live viewer costs the loop (docs/PERFORMANCE.md, "Live view").

    tools/live_bench.py [--rates 1000,10000] [--duration 5] [--repeats 3]
                        [--viewers layout,full] [--bin PATH]

For every rate, runs the Panda operational-space circle realtime with the
same command line, `repeats` rounds, each round once without a viewer (`run`
without --live) and once per viewer with `--live` plus one connected
tools/live_client.py, interleaved. The viewers:

* `layout`: subscribed to exactly the topics the shipped live layout
  (tools/foxglove/torqueloop.json) makes Foxglove subscribe to: the visible
  3D topics and the URDF's, every plot path's and table's topic. These are
  the decimated (≤ 60 Hz) twins and the sparse topics: what a person
  watching the run with that layout costs.
* `full`: /joint_states, /reference/joint_states, /timing/plant at the
  loop's full rate, /tf and the decimated joint states (the worst case: a
  Python process decoding tens of thousands of messages per second on the
  loop's machine).

Prints a Markdown table per rate. Wake-up lateness and round trip are
**pooled**: the percentiles of every tick of every repeat of that case, read
from the runs' `/timing/plant` (one 5 s run's p99 at 10 kHz rests on its 500
worst ticks, which a few of the VM's millisecond stalls decide; pooling the
repeats averages the stalls out); the per-run p99 range is shown beside
them. Missed commands, log drops, recorder CPU [% of one core over the
recorder's wall time, the live view's server and thread included], viewer
CPU [% of one core over the run], the viewer's received messages and the
live-view drops are medians over the repeats. Then the pooled p99 lateness
ratio with/without, per viewer, and the same ratio between the odd and the
even rounds' no-viewer runs: the noise floor of the ratio (identical runs,
different minutes). Exit code 1 if any run dropped a logged record.

--viewer-cores LIST (default 1: the experiment's controller core) pins the
viewer process with sched_setaffinity, off the plant's core 0, as a real-time
machine keeps its other processes off the loop's core (isolcpus, cpusets);
--viewer-cores all leaves it where the scheduler puts it. On this 2-vCPU VM
an unpinned viewer that lands on the plant's core raises the plant's wake-up
lateness p50 by ~3 µs (docs/PERFORMANCE.md, "Live view").

Uses the binary at --bin (default: target/release/torqueloop if built,
else target/debug/torqueloop, and says which). Run as root for SCHED_FIFO.
"""

import argparse
import json
import os
import platform
import socket
import statistics
import struct
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)
import live_client  # noqa: E402  (its venv: `mcap` reads the runs' timing)

EXPERIMENT = os.path.join(ROOT, "configs", "panda_opspace_circle.toml")
CLIENT = os.path.join(ROOT, "tools", "live_client.py")
LAYOUT = os.path.join(ROOT, "tools", "foxglove", "torqueloop.json")
FULL_TOPICS = [
    "/joint_states",
    "/reference/joint_states",
    "/tf",
    "/timing/plant",
    "/decimated/joint_states",
]


def layout_topics(path):
    """The topics Foxglove subscribes to for the layout at `path`: the
    visible topics of 3D panels, a URDF layer's topic, and the topic of
    every plot path, table and raw-message panel (message paths such as
    `/joint_states.position[0]` name their topic before the first '.')."""
    topics = set()

    def walk(v, key):
        if isinstance(v, dict):
            for k, x in v.items():
                if k == "publish":  # where the 3D panel would publish clicks
                    continue
                if k == "topics" and isinstance(x, dict):
                    topics.update(t for t, c in x.items() if not isinstance(c, dict) or c.get("visible", True))
                    continue
                walk(x, k)
        elif isinstance(v, list):
            for x in v:
                walk(x, key)
        elif isinstance(v, str) and key in ("topic", "topicPath", "value") and v.startswith("/"):
            topics.add(v.split(".", 1)[0])

    walk(json.load(open(path)), "")
    return sorted(topics)


def plant_ticks(mcap_path):
    """(wake-up lateness, round trip) [ns] of every tick in a run's
    `/timing/plant` (torqueloop_msgs/msg/PlantTiming: after the 4-byte CDR
    header, seq, scheduled, woken, done, then lateness_ns, compute_ns,
    round_trip_ns as int64; a round trip < 0 is a tick without one)."""
    from mcap.reader import make_reader

    lat, rt = [], []
    with open(mcap_path, "rb") as f:
        for _, _, m in make_reader(f).iter_messages(topics=["/timing/plant"]):
            late, _, trip = struct.unpack_from("<qqq", m.data, 4 + 32)
            lat.append(late)
            if trip >= 0:
                rt.append(trip)
    return lat, rt


def pct(sorted_vals, p):
    if not sorted_vals:
        return None
    return sorted_vals[min(len(sorted_vals) - 1, int(p / 100.0 * len(sorted_vals)))]


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def experiment_copy(tmp, tag):
    """The experiment under a unique name with an absolute robot path and
    the watchdog off (a missed streak must not end a benchmark in safe mode)."""
    name = f"lb{os.getpid()}_{tag}"
    lines = []
    for line in open(EXPERIMENT):
        if line.startswith("name = "):
            line = f'name = "{name}"\n'
        elif line.startswith("robot = "):
            line = line.replace('"robots/', '"' + os.path.join(ROOT, "configs", "robots") + "/")
        lines.append(line)
    lines.append("\n[safety]\nwatchdog_ticks = 4000000000\n")
    path = os.path.join(tmp, f"{tag}.toml")
    open(path, "w").write("".join(lines))
    return path


def one_run(binary, tmp, rate, duration, topics, tag, viewer_cores=None):
    """One run; `topics`: the viewer's subscriptions, or None (no --live)."""
    exp = experiment_copy(tmp, tag)
    jd = os.path.join(tmp, tag)
    log = os.path.join(tmp, f"{tag}.mcap")
    cmd = [binary, "run", exp, "--clock", "realtime", "--rate", str(rate),
           "--duration", str(duration), "--out", log, "--json-dir", jd]
    client = None
    rx = os.path.join(tmp, f"{tag}.jsonl")
    cerr_path = os.path.join(tmp, f"{tag}.client.err")
    if topics is not None:
        port = free_port()
        cmd += ["--live", f"127.0.0.1:{port}"]
    run = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    if topics is not None:
        args = [sys.executable, CLIENT, f"ws://127.0.0.1:{port}", "--out", rx]
        for t in topics:
            args += ["--topic", t]
        pin = (lambda: os.sched_setaffinity(0, viewer_cores)) if viewer_cores else None
        with open(cerr_path, "w") as cerr:
            client = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=cerr, preexec_fn=pin)
    out, err = run.communicate()
    if run.returncode != 0:
        sys.exit(f"run failed ({run.returncode}):\n{out}\n{err}")
    received = viewer_cpu = None
    if client:
        _, status, usage = os.wait4(client.pid, 0)
        code = os.waitstatus_to_exitcode(status)
        if code != 0 or not os.path.exists(rx):
            sys.exit(f"live_client failed ({code}):\n{open(cerr_path).read()}")
        last = open(rx).read().strip().splitlines()[-1]
        received = json.loads(last)["summary"]["received"]
        viewer_cpu = 100.0 * (usage.ru_utime + usage.ru_stime) / duration
    plant = json.load(open(os.path.join(jd, "plant.json")))
    rec = json.load(open(os.path.join(jd, "recorder.json")))
    lv = rec.get("live") or {}
    lat, rt = plant_ticks(log)
    os.remove(log)
    if os.path.exists(rx):
        os.remove(rx)
    return {
        "lat": lat,
        "rt": rt,
        "run_lat_p99": pct(sorted(lat), 99) / 1e3,
        "missed": plant["summary"]["missed_commands"],
        "drops": rec["plant"]["dropped"] + rec["controller"]["dropped"],
        "complete": rec["complete"],
        "rec_cpu": 100.0 * rec["cpu_s"] / max(rec["wall_s"], 1e-9),
        "viewer_cpu": viewer_cpu,
        "received": received,
        "live_drops": lv.get("queue_dropped"),
    }


def med(rows, key):
    vals = [r[key] for r in rows if r[key] is not None]
    return statistics.median(vals) if vals else None


def pooled(rows, key, p):
    vals = sorted(v for r in rows for v in r[key])
    return pct(vals, p) / 1e3 if vals else None


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rates", default="1000,10000")
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--viewers", default="layout,full",
                    help="comma-separated viewers to measure against no viewer: layout, full")
    ap.add_argument("--bin")
    ap.add_argument("--viewer-cores", default="1",
                    help="comma-separated cores for the viewer process, or 'all' (default: 1)")
    args = ap.parse_args()
    live_client.ensure_venv(os.path.abspath(__file__))
    viewer_cores = None if args.viewer_cores == "all" else {int(c) for c in args.viewer_cores.split(",")}
    kinds = {"layout": layout_topics(LAYOUT), "full": FULL_TOPICS}
    viewers = [v for v in args.viewers.split(",") if v]
    for v in viewers:
        if v not in kinds:
            sys.exit(f"--viewers: unknown viewer {v!r} (layout, full)")
    binary = args.bin
    if not binary:
        rel = os.path.join(ROOT, "target", "release", "torqueloop")
        binary = rel if os.path.exists(rel) else os.path.join(ROOT, "target", "debug", "torqueloop")
    print(f"binary: {binary}; machine: {platform.node()}, {platform.platform()}, "
          f"{os.cpu_count()} CPUs; {args.repeats} repeats of {args.duration} s; "
          f"viewer on cores {args.viewer_cores}")
    for v in viewers:
        print(f"viewer {v}: {' '.join(kinds[v])}")
    print("\n| rate | viewer | lateness p50 µs | p99 µs | p99.9 µs | per-run p99 µs | round trip p50 µs "
          "| p99 µs | missed | log drops | recorder CPU % | viewer CPU % | viewer received | live-view drops |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    bad = False
    ratios = []
    cases = [None] + viewers
    with tempfile.TemporaryDirectory() as tmp:
        for rate in [int(r) for r in args.rates.split(",")]:
            res = {c: [] for c in cases}
            for k in range(args.repeats):
                for c in cases:
                    tag = f"r{rate}_{c or 'none'}_{k}"
                    topics = kinds[c] if c else None
                    r = one_run(binary, tmp, rate, args.duration, topics, tag, viewer_cores)
                    bad |= r["drops"] > 0 or not r["complete"]
                    res[c].append(r)
            for c in cases:
                rows = res[c]
                f = lambda key, fmt="{:.2f}": "–" if med(rows, key) is None else fmt.format(med(rows, key))
                runs = [r["run_lat_p99"] for r in rows]
                print(f"| {rate} Hz | {c or 'none'} | {pooled(rows, 'lat', 50):.2f} | {pooled(rows, 'lat', 99):.2f} "
                      f"| {pooled(rows, 'lat', 99.9):.1f} | {min(runs):.1f}–{max(runs):.1f} "
                      f"| {pooled(rows, 'rt', 50):.2f} | {pooled(rows, 'rt', 99):.2f} "
                      f"| {f('missed', '{:.0f}')} | {f('drops', '{:.0f}')} | {f('rec_cpu', '{:.1f}')} "
                      f"| {f('viewer_cpu', '{:.1f}')} | {f('received', '{:.0f}')} | {f('live_drops', '{:.0f}')} |")
            base = pooled(res[None], "lat", 99)
            for c in viewers:
                ratios.append((rate, c, pooled(res[c], "lat", 99) / max(base, 1e-9)))
            if args.repeats >= 2:
                # The same ratio between two halves of the no-viewer runs
                # (even vs odd rounds): how far apart two sets of identical
                # runs land, the noise any viewer's ratio is read against.
                even, odd = res[None][0::2], res[None][1::2]
                ratios.append((rate, "none (even vs odd rounds)",
                               pooled(odd, "lat", 99) / max(pooled(even, "lat", 99), 1e-9)))
    print()
    for rate, c, q in ratios:
        print(f"{rate} Hz, viewer {c}: pooled wake-up lateness p99 with/without = {q:.2f}")
    sys.exit(1 if bad else 0)


if __name__ == "__main__":
    main()
