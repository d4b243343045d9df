#!/usr/bin/env python3
"""What one live viewer costs the loop (docs/PERFORMANCE.md, "Live view").

    tools/live_bench.py [--rates 1000,10000] [--duration 5] [--repeats 3] [--bin PATH]

For every rate, runs the Panda operational-space circle realtime with the
same command line, `repeats` times each way, alternating: without a viewer
(`run` without --live) and with `--live` plus one connected viewer
(tools/live_client.py subscribed to /joint_states, /reference/joint_states,
/tf, /timing/plant and the decimated joint states). Prints a Markdown table
of medians: plant wake-up lateness p50/p99, round trip p50/p99, missed
commands, log drops, recorder CPU [% of one core over the recorder's wall
time, the live view's server and thread included], the viewer's received
messages and the live-view drops; then the p99 lateness ratio
with/without. Exit code 1 if any run dropped a logged record.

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
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXPERIMENT = os.path.join(ROOT, "configs", "panda_opspace_circle.toml")
CLIENT = os.path.join(ROOT, "tools", "live_client.py")
TOPICS = [
    "/joint_states",
    "/reference/joint_states",
    "/tf",
    "/timing/plant",
    "/decimated/joint_states",
]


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


def one_run(binary, tmp, rate, duration, live, tag, viewer_cores=None):
    exp = experiment_copy(tmp, tag)
    jd = os.path.join(tmp, tag)
    cmd = [binary, "run", exp, "--clock", "realtime", "--rate", str(rate),
           "--duration", str(duration), "--out", os.path.join(tmp, f"{tag}.mcap"),
           "--json-dir", jd]
    client = None
    rx = os.path.join(tmp, f"{tag}.jsonl")
    if live:
        port = free_port()
        cmd += ["--live", f"127.0.0.1:{port}"]
    run = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    if live:
        args = [sys.executable, CLIENT, f"ws://127.0.0.1:{port}", "--out", rx]
        for t in TOPICS:
            args += ["--topic", t]
        pin = (lambda: os.sched_setaffinity(0, viewer_cores)) if viewer_cores else None
        client = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                                  preexec_fn=pin)
    out, err = run.communicate()
    if run.returncode != 0:
        sys.exit(f"run failed ({run.returncode}):\n{out}\n{err}")
    received = None
    if client:
        _, cerr = client.communicate()
        if client.returncode != 0 or not os.path.exists(rx):
            sys.exit(f"live_client failed ({client.returncode}):\n{cerr}")
        last = open(rx).read().strip().splitlines()[-1]
        received = json.loads(last)["summary"]["received"]
    plant = json.load(open(os.path.join(jd, "plant.json")))
    rec = json.load(open(os.path.join(jd, "recorder.json")))
    h = plant["histograms"]
    lv = rec.get("live") or {}
    return {
        "lat_p50": h["wakeup_lateness"]["p50_ns"] / 1e3,
        "lat_p99": h["wakeup_lateness"]["p99_ns"] / 1e3,
        "rt_p50": h["round_trip"]["p50_ns"] / 1e3,
        "rt_p99": h["round_trip"]["p99_ns"] / 1e3,
        "missed": plant["summary"]["missed_commands"],
        "drops": rec["plant"]["dropped"] + rec["controller"]["dropped"],
        "complete": rec["complete"],
        "rec_cpu": 100.0 * rec["cpu_s"] / max(rec["wall_s"], 1e-9),
        "received": received,
        "live_drops": lv.get("queue_dropped"),
    }


def med(rows, key):
    vals = [r[key] for r in rows if r[key] is not None]
    return statistics.median(vals) if vals else None


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rates", default="1000,10000")
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--bin")
    ap.add_argument("--viewer-cores", default="1",
                    help="comma-separated cores for the viewer process, or 'all' (default: 1)")
    args = ap.parse_args()
    viewer_cores = None if args.viewer_cores == "all" else {int(c) for c in args.viewer_cores.split(",")}
    binary = args.bin
    if not binary:
        rel = os.path.join(ROOT, "target", "release", "torqueloop")
        binary = rel if os.path.exists(rel) else os.path.join(ROOT, "target", "debug", "torqueloop")
    print(f"binary: {binary}; machine: {platform.node()}, {platform.platform()}, "
          f"{os.cpu_count()} CPUs; {args.repeats} repeats of {args.duration} s, medians; "
          f"viewer on cores {args.viewer_cores}\n")
    print("| rate | viewer | lateness p50 µs | p99 µs | round trip p50 µs | p99 µs | missed | log drops "
          "| recorder CPU % | viewer received | live-view drops |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    bad = False
    ratios = []
    with tempfile.TemporaryDirectory() as tmp:
        for rate in [int(r) for r in args.rates.split(",")]:
            res = {False: [], True: []}
            for k in range(args.repeats):
                for live in (False, True):
                    tag = f"r{rate}_{'live' if live else 'none'}_{k}"
                    r = one_run(binary, tmp, rate, args.duration, live, tag, viewer_cores)
                    bad |= r["drops"] > 0 or not r["complete"]
                    res[live].append(r)
            for live in (False, True):
                rows = res[live]
                f = lambda key, fmt="{:.2f}": "–" if med(rows, key) is None else fmt.format(med(rows, key))
                print(f"| {rate} Hz | {'1 (--live)' if live else 'none'} | {f('lat_p50')} | {f('lat_p99')} "
                      f"| {f('rt_p50')} | {f('rt_p99')} | {f('missed', '{:.0f}')} | {f('drops', '{:.0f}')} "
                      f"| {f('rec_cpu', '{:.1f}')} | {f('received', '{:.0f}')} | {f('live_drops', '{:.0f}')} |")
            ratios.append((rate, med(res[True], "lat_p99") / max(med(res[False], "lat_p99"), 1e-9)))
    print()
    for rate, q in ratios:
        print(f"{rate} Hz: wake-up lateness p99 with/without viewer = {q:.2f}")
    sys.exit(1 if bad else 0)


if __name__ == "__main__":
    main()
