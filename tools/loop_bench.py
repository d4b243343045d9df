#!/usr/bin/env python3
"""Closed-loop benchmarks of `torqueloop run` (Python 3 standard library only).

Two benchmarks, each in one invocation, each printing Markdown tables:

  tools/loop_bench.py recorder [--duration 10] [--rate 10000]
      Recorder cost (issue "Measured, not claimed"): the Panda
      operational-space experiment at RATE, lockstep and realtime, each with
      and without the MCAP recorder. Reports messages written per second,
      drops (must be 0: exits 1 otherwise), the recorder's CPU share, the
      plant's wake-up lateness with vs without recorder, missed commands,
      and lockstep ticks/s.

  tools/loop_bench.py sweep [--duration 3] [--rates 1000,2000,5000,10000,20000]
                            [--waits event,spin,hybrid]
      Rate sweep (issue "Rate sweep benchmark"): the same closed loop,
      recorder on, realtime, at every rate with every controller wait
      strategy; missed commands, wake-up lateness, round trip, CPU use of
      each process, and the raw iceoryx2 ping-pong between the two cores
      (`torqueloop jitter --ipc`) at each rate, as a ratio.

Both take --json FILE (raw results), --bin PATH (default:
target/release/torqueloop next to this script; build it with
`cargo build --release`), --experiment EXP.toml (default:
configs/panda_opspace_circle.toml), --wait-quiet S (wait up to S seconds
before each run until no other torqueloop or cyclictest runs and the CPUs
are at most --quiet-cpu busy) and --retries N (repeat a run during which
someone else's torqueloop or cyclictest ran; such runs are marked † if all
attempts were disturbed). Run as root for SCHED_FIFO, mlockall and /dev/cpu_dma_latency;
otherwise the loops fall back (one warning each) and the numbers say little.

Every run gets a temporary copy of the experiment (unique name, so the
iceoryx2 services do not collide with anyone else's, absolute robot path,
the [realtime] wait strategy set) in a temporary directory that is removed
at the end (--keep keeps it).
"""

import argparse
import datetime
import json
import os
import platform
import re
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DEFAULT_EXPERIMENT = os.path.join(ROOT, "configs", "panda_opspace_circle.toml")
DEFAULT_BIN = os.path.join(ROOT, "target", "release", "torqueloop")
WAITS = ("event", "spin", "hybrid")
# Other people's real-time benchmarks (compete for cores 0/1 at SCHED_FIFO).
RT_COMMS = {"torqueloop", "cyclictest"}
# Builds: only reported (they show up in the CPU utilisation).
BUILD_COMMS = {"rustc", "cc", "cc1", "cc1plus", "ld", "ld.lld", "clang", "cargo"}


class BenchError(Exception):
    pass


# ---------------------------------------------------------------- machine


def machine_info():
    def read(path, default="unknown"):
        try:
            with open(path) as f:
                return f.read().strip()
        except OSError:
            return default

    cpu = "unknown"
    for line in read("/proc/cpuinfo", "").splitlines():
        if line.startswith("model name"):
            cpu = line.split(":", 1)[1].strip()
            break
    virt = "unknown"
    try:
        r = subprocess.run(["systemd-detect-virt"], capture_output=True, text=True, timeout=5)
        if r.stdout.strip():
            virt = r.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        pass
    if virt in ("unknown", "none"):
        hv = "hypervisor" in read("/proc/cpuinfo", "")
        virt = ("VM (hypervisor flag)" if hv else virt)
    return {
        "date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
        "cpu": cpu,
        "cpus_online": os.cpu_count(),
        "kernel": platform.release(),
        "kernel_version": platform.version(),
        "virtualization": virt,
        "governor": read("/sys/devices/system/cpu/cpu0/cpufreq/scaling_governor", "none"),
        "sched_rt_runtime_us": read("/proc/sys/kernel/sched_rt_runtime_us"),
        "root": os.geteuid() == 0,
        "python": platform.python_version(),
    }


def processes():
    """(pid, ppid, comm) of every process."""
    out = []
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            with open(f"/proc/{pid}/stat") as fh:
                stat = fh.read()
        except OSError:
            continue
        # comm is in parentheses and may contain spaces.
        lp, rp = stat.find("("), stat.rfind(")")
        rest = stat[rp + 2:].split()
        if lp < 0 or rp < 0 or len(rest) < 2:
            continue
        out.append((int(pid), int(rest[1]), stat[lp + 1:rp]))
    return out


def foreign_processes(names):
    """Names of running processes called one of `names` that are not this
    script's descendants (other people's benchmarks)."""
    procs = processes()
    parent = {pid: ppid for pid, ppid, _ in procs}
    me = os.getpid()

    def ours(pid):
        seen = 0
        while pid > 1 and seen < 64:
            if pid == me:
                return True
            pid = parent.get(pid, 0)
            seen += 1
        return False

    return sorted(comm for pid, _, comm in procs if comm in names and not ours(pid))


def cpu_times():
    with open("/proc/stat") as fh:
        v = [int(x) for x in fh.readline().split()[1:]]
    idle = v[3] + (v[4] if len(v) > 4 else 0)
    return sum(v), idle


def cpu_busy(sample_s=1.0):
    """Fraction of all CPUs' time not idle over `sample_s` (0 … 1)."""
    t0, i0 = cpu_times()
    time.sleep(sample_s)
    t1, i1 = cpu_times()
    return 1.0 - (i1 - i0) / max(t1 - t0, 1)


def wait_quiet(max_s, max_busy):
    """Wait (up to max_s) until no other real-time benchmark (RT_COMMS)
    runs and the CPUs are at most `max_busy` busy. Returns what was
    running (real-time benchmarks and compilers) and the busy fraction at
    the start of the run."""
    deadline = time.monotonic() + max_s
    while True:
        rt = foreign_processes(RT_COMMS)
        util = cpu_busy(1.0 if max_s > 0 else 0.2)
        if (not rt and util <= max_busy) or time.monotonic() >= deadline:
            return rt + foreign_processes(BUILD_COMMS), util


class Monitor:
    """Samples, while a run goes on, which other real-time benchmarks
    (torqueloop, cyclictest not started by this script) run at the same
    time: such a run is marked disturbed."""

    def __init__(self, period_s=0.25):
        self.period_s = period_s
        self.seen = set()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        while not self._stop.is_set():
            self.seen.update(foreign_processes(RT_COMMS))
            self._stop.wait(self.period_s)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        return False


# ---------------------------------------------------------------- configs


def toml_str(s):
    # TOML basic strings accept JSON's escapes for the characters a path has.
    return json.dumps(s)


def experiment_variant(src_path, name, wait=None):
    """The experiment file's text with `name` replaced, the robot (and any
    relative path) made absolute, `out` removed (the benchmark passes --out)
    and, if given, `[realtime] wait` set. Line-based, so it needs no TOML
    library; the loader validates the result."""
    with open(src_path) as f:
        lines = f.read().splitlines()
    base = os.path.dirname(os.path.abspath(src_path))
    out, section, seen_realtime = [], None, False
    key_re = re.compile(r'^\s*([A-Za-z0-9_]+)\s*=\s*(.*?)\s*(#.*)?$')
    for line in lines:
        header = re.match(r'^\s*\[([^\[\]]+)\]\s*(#.*)?$', line)
        if header:
            section = header.group(1).strip()
            out.append(line)
            if section == "realtime":
                seen_realtime = True
                if wait is not None:
                    out.append(f"wait = {toml_str(wait)}")
            continue
        m = key_re.match(line)
        if m and section == "experiment":
            key, value = m.group(1), m.group(2)
            if key == "name":
                out.append(f"name = {toml_str(name)}")
                continue
            if key == "out":
                continue
            if key == "robot":
                try:
                    rel = json.loads(value)
                except ValueError:
                    rel = value.strip("'\"")
                out.append(f"robot = {toml_str(os.path.join(base, rel))}")
                continue
        if m and section == "realtime" and m.group(1) == "wait" and wait is not None:
            continue
        out.append(line)
    if wait is not None and not seen_realtime:
        out += ["", "[realtime]", f"wait = {toml_str(wait)}"]
    return "\n".join(out) + "\n"


# ---------------------------------------------------------------- runs


class Runner:
    def __init__(self, args):
        self.bin = os.path.abspath(args.bin)
        if not (os.path.isfile(self.bin) and os.access(self.bin, os.X_OK)):
            raise BenchError(
                f"{self.bin}: no torqueloop executable; build it first with "
                f"`cargo build --release` in {ROOT} (or pass --bin PATH)"
            )
        self.experiment = os.path.abspath(args.experiment)
        if not os.path.isfile(self.experiment):
            raise BenchError(f"{self.experiment}: no such experiment file")
        self.tmp = tempfile.mkdtemp(prefix="loop_bench-")
        # A private copy: a concurrent `cargo build --release` must not swap
        # the executable between (or during) the runs.
        self.source_bin = self.bin
        self.bin = os.path.join(self.tmp, "torqueloop")
        shutil.copy2(self.source_bin, self.bin)
        st = os.stat(self.source_bin)
        self.bin_info = {"path": self.source_bin, "size": st.st_size,
                         "mtime": datetime.datetime.fromtimestamp(st.st_mtime).astimezone()
                         .isoformat(timespec="seconds")}
        self.keep = args.keep
        self.quiet_s = args.wait_quiet
        self.quiet_cpu = args.quiet_cpu / 100.0
        self.retries = args.retries
        self.n = 0
        self.tag = f"lb{os.getpid()}"

    def close(self):
        if self.keep:
            print(f"loop_bench: kept {self.tmp}", file=sys.stderr)
        else:
            shutil.rmtree(self.tmp, ignore_errors=True)

    def _prepare(self, label):
        self.n += 1
        d = os.path.join(self.tmp, f"{self.n:03d}-{label}")
        os.makedirs(d)
        return d

    def _busy(self):
        busy, util = wait_quiet(self.quiet_s, self.quiet_cpu)
        return {"load_avg_before": list(os.getloadavg()), "busy_before": busy,
                "cpu_busy_before": util}

    def _run_loop_once(self, label, clock, rate, duration, record, wait=None):
        """One `torqueloop run`; returns a dict of the parsed JSON files and
        derived numbers (or ok=False with the log tail)."""
        d = self._prepare(label)
        name = f"{self.tag}-{self.n}"
        exp = os.path.join(d, "exp.toml")
        with open(exp, "w") as f:
            f.write(experiment_variant(self.experiment, name, wait))
        jdir = os.path.join(d, "json")
        cmd = [self.bin, "run", exp, "--clock", clock, "--rate", repr(float(rate)),
               "--duration", repr(float(duration)), "--json-dir", jdir]
        cmd += ["--out", os.path.join(d, "run.mcap")] if record else ["--no-record"]
        res = {"label": label, "clock": clock, "rate_hz": rate, "duration_s": duration,
               "record": record, "wait": wait, "command": cmd}
        res.update(self._busy())
        log = os.path.join(d, "log.txt")
        t0 = time.monotonic()
        with open(log, "w") as lf:
            rc, seen, _, _ = run_child(cmd, d, 60 + 5 * duration, lf, subprocess.STDOUT)
        res["run_wall_s"] = time.monotonic() - t0
        res["disturbed_by"] = seen
        res["load_avg_after"] = list(os.getloadavg())
        res["exit"] = rc
        with open(log) as lf:
            res["log_tail"] = lf.read()[-3000:]
        for role in ("plant", "controller", "recorder"):
            path = os.path.join(jdir, f"{role}.json")
            if os.path.isfile(path):
                with open(path) as f:
                    res[role] = json.load(f)
        # Measured when the JSON files are there, even if a loop exited
        # non-zero (e.g. the plant ending in safe mode after missed
        # commands: exit 3); the exit code is reported with the numbers.
        res["ok"] = "plant" in res and "controller" in res and (
            not record or "recorder" in res)
        if res["ok"]:
            derive(res)
        return res

    def _run_pingpong_once(self, rate, duration, cores):
        d = self._prepare(f"pingpong-{int(rate)}")
        cmd = [self.bin, "jitter", "--ipc", "--json", "--cores", f"{cores[0]},{cores[1]}",
               "--rate", repr(float(rate)), "--duration", repr(float(duration))]
        res = {"rate_hz": rate, "duration_s": duration, "command": cmd}
        res.update(self._busy())
        t0 = time.monotonic()
        rc, seen, stdout, stderr = run_child(cmd, d, 60 + 15 * duration,
                                             subprocess.PIPE, subprocess.PIPE)
        stdout, stderr = stdout or "", stderr or ""
        res["run_wall_s"] = time.monotonic() - t0
        res["disturbed_by"] = seen
        res["load_avg_after"] = list(os.getloadavg())
        res["exit"] = rc
        res["stderr_tail"] = stderr[-2000:]
        try:
            j = json.loads(stdout)
            res["ipc"] = j.get("ipc")
            res["timer_cores"] = j.get("cores")
        except ValueError:
            res["ipc"] = None
        res["ok"] = rc == 0 and isinstance(res.get("ipc"), dict)
        return res

    def _retrying(self, once):
        """Repeat a run disturbed by another real-time benchmark up to
        --retries times; the last attempt counts, the earlier ones are kept
        under "discarded"."""
        discarded = []
        while True:
            r = once()
            if not r.get("disturbed_by") or len(discarded) >= self.retries:
                if discarded:
                    r["discarded"] = discarded
                return r
            print(f"loop_bench:   disturbed by {', '.join(r['disturbed_by'])}; again",
                  file=sys.stderr)
            discarded.append({k: r.get(k) for k in (
                "disturbed_by", "missed", "missed_pct", "wake_us", "rtt_us", "drops", "exit", "ipc")})

    def run_loop(self, *a, **kw):
        return self._retrying(lambda: self._run_loop_once(*a, **kw))

    def run_pingpong(self, *a, **kw):
        return self._retrying(lambda: self._run_pingpong_once(*a, **kw))

    def has_jitter_ipc(self):
        try:
            p = subprocess.run([self.bin, "jitter", "--help"], capture_output=True,
                               text=True, timeout=30)
        except (OSError, subprocess.SubprocessError):
            return False
        return p.returncode == 0 and "--ipc" in p.stdout


def run_child(cmd, cwd, timeout, stdout, stderr):
    """Run `cmd` in its own process group; on timeout or Ctrl-C stop that
    group (the `run` launcher and the loops it started), SIGTERM first.
    Returns (exit code or "timeout", whether other real-time benchmarks ran
    meanwhile, stdout text if captured)."""
    with Monitor() as mon:
        p = subprocess.Popen(cmd, cwd=cwd, stdout=stdout, stderr=stderr, text=True,
                             start_new_session=True)
        try:
            out, err = p.communicate(timeout=timeout)
            rc = p.returncode
        except (subprocess.TimeoutExpired, KeyboardInterrupt) as e:
            for sig, grace in ((signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
                try:
                    os.killpg(p.pid, sig)
                except ProcessLookupError:
                    break
                try:
                    out, err = p.communicate(timeout=grace)
                    break
                except subprocess.TimeoutExpired:
                    continue
            if isinstance(e, KeyboardInterrupt):
                raise
            rc, out, err = "timeout", None, None
    return rc, sorted(mon.seen), out, err


def hist(block, name):
    return (block or {}).get("histograms", {}).get(name)


def us(h, key):
    """A percentile of a histogram in µs, or None."""
    if not h or h.get("count", 0) == 0:
        return None
    return h[key] / 1e3


def derive(r):
    p, c, rec = r["plant"], r["controller"], r.get("recorder")
    s = p["summary"]
    ticks = s["ticks"]
    r["ticks"] = ticks
    r["plant_time_s"] = s["duration_s"]
    r["missed"] = s["missed_commands"]
    r["missed_pct"] = 100.0 * s["missed_commands"] / max(ticks, 1)
    r["overruns"] = p.get("overruns")
    r["safe_mode_entries"] = s.get("safe_mode_entries")
    r["ended_in_safe_mode"] = s.get("ended_in_safe_mode")
    r["realtime_settings"] = {"plant": p.get("realtime"), "controller": c.get("realtime")}
    dur = r["duration_s"]
    r["cpu_share"] = {"plant": p["cpu_s"] / dur, "controller": c["cpu_s"] / dur}
    tel = [p["telemetry"], c["telemetry"]]
    r["ring_dropped"] = sum(t["ring_dropped"] for t in tel)
    r["undelivered"] = sum(t["records_undelivered"] for t in tel)
    if rec:
        r["recorder_gaps"] = rec["plant"]["dropped"] + rec["controller"]["dropped"]
        r["drops"] = r["recorder_gaps"] + r["ring_dropped"] + r["undelivered"]
        r["messages"] = rec["messages"]
        r["msgs_per_wall_s"] = rec["messages"] / max(rec["wall_s"], 1e-9)
        r["msgs_per_plant_s"] = rec["messages"] / max(s["duration_s"], 1e-9)
        r["recorder_cpu_share"] = rec["cpu_s"] / max(rec["wall_s"], 1e-9)
        r["cpu_share"]["recorder"] = rec["cpu_s"] / dur
        r["recorder_complete"] = rec.get("complete")
    wl, rt = hist(p, "wakeup_lateness"), hist(p, "round_trip")
    r["wake_us"] = {k: us(wl, f"{k}_ns") for k in ("p50", "p99", "p999", "max")}
    r["rtt_us"] = {k: us(rt, f"{k}_ns") for k in ("p50", "p99", "p999", "max")}
    r["compute_us"] = {
        "plant_p50": us(hist(p, "plant_compute"), "p50_ns"),
        "controller_p50": us(hist(c, "controller_compute"), "p50_ns"),
    }


# ---------------------------------------------------------------- formatting


def f(x, nd=1, unit=""):
    if x is None:
        return "–"
    if isinstance(x, float):
        return f"{x:,.{nd}f}{unit}"
    return f"{x:,}{unit}"


def n(x):
    """A count (a median of counts may end in .5)."""
    if x is None:
        return "–"
    return f"{x:,.0f}" if float(x).is_integer() else f"{x:,.1f}"


def ratio(a, b, nd=2):
    if a is None or b is None or b == 0:
        return "–"
    return f"{a / b:.{nd}f}"


def table(header, rows):
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(out)


def failed_row(r):
    why = r.get("exit")
    return f"FAILED (exit {why}); log tail: " + " / ".join(r.get("log_tail", "").strip().splitlines()[-3:])


def conditions(runs):
    """One line on how quiet the machine was before the runs."""
    utils = [r["cpu_busy_before"] for r in runs if r.get("cpu_busy_before") is not None]
    loads = [r["load_avg_before"][0] for r in runs if r.get("load_avg_before")]
    seen = sorted({c for r in runs for c in r.get("busy_before", [])})
    if not utils:
        return ""
    disturbed = sum(1 for r in runs if r.get("disturbed_by"))
    retried = sum(len(r.get("discarded", [])) for r in runs)
    return (f"Machine before the runs: CPUs {100 * statistics.median(utils):.0f} % busy (median; "
            f"max {100 * max(utils):.0f} %), 1-min load average {min(loads):.2f} … {max(loads):.2f}; "
            f"other processes seen: {', '.join(seen) if seen else 'none'}. "
            f"{retried} run(s) repeated because another torqueloop/cyclictest ran meanwhile; "
            f"{disturbed} reported run(s) still overlapped one (marked †). "
            f"‡: a loop exited non-zero (e.g. 3: the plant ended in safe mode), numbers kept.")


def mark(rs):
    m = " †" if any(r.get("disturbed_by") for r in rs) else ""
    if any(r.get("exit") != 0 for r in rs):
        m += " ‡"
    return m


def drops_cell(rs):
    """Sum, with (recorder gaps / ring drops / undelivered); an undelivered
    record is also a gap at the recorder, so it counts twice in the sum."""
    g = lambda k: med([r.get(k) for r in rs])  # noqa: E731
    if g("drops") is None:
        return "–"
    worst = max(r.get("drops") or 0 for r in rs)
    if not worst:
        return "0"
    text = f"{n(g('drops'))} ({n(g('recorder_gaps'))}/{n(g('ring_dropped'))}/{n(g('undelivered'))})"
    if len(rs) > 1:
        text += f", worst run {n(worst)}"
    return text


def med(vals):
    vals = [v for v in vals if v is not None]
    return statistics.median(vals) if vals else None


# ---------------------------------------------------------------- recorder


def cmd_recorder(args, runner):
    rate, dur = args.rate, args.duration
    runs = []
    order = [("realtime", True), ("realtime", False), ("lockstep", True), ("lockstep", False)]
    # Start-up cost of one `run` (process start, model load, iceoryx2 set-up,
    # recorder hand-shake and finalisation), for the lockstep ticks/s: the
    # same invocation with a single tick.
    calib = {}
    interrupted = False
    try:
        for rep in range(args.repeats):
            for clock, record in order:
                label = f"{clock}-{'rec' if record else 'norec'}-{rep}"
                print(f"loop_bench: {label} ({dur} s at {rate:g} Hz)", file=sys.stderr)
                runs.append(runner.run_loop(label, clock, rate, dur, record, args.wait))
        for record in (True, False):
            cs = []
            for rep in range(3):
                r = runner.run_loop(f"lockstep-1tick-{'rec' if record else 'norec'}-{rep}",
                                    "lockstep", rate, 1.0 / rate, record, args.wait)
                if r["ok"]:
                    cs.append(r["run_wall_s"])
            calib[record] = med(cs)
    except KeyboardInterrupt:
        interrupted = True
        print("loop_bench: interrupted; the tables cover the runs finished so far", file=sys.stderr)
    calib.setdefault(True, None)
    calib.setdefault(False, None)
    for r in runs:
        if r["ok"] and r["clock"] == "lockstep":
            c = calib[r["record"]] or 0.0
            loop_wall = r["run_wall_s"] - c
            r["startup_wall_s"] = c
            r["loop_wall_s"] = loop_wall
            r["ticks_per_s"] = r["ticks"] / loop_wall if loop_wall > 0 else None
            if r["record"]:
                r["msgs_per_loop_wall_s"] = r["messages"] / loop_wall if loop_wall > 0 else None

    def pick(clock, record):
        return [r for r in runs if r["clock"] == clock and r["record"] == record and r["ok"]]

    lines = [f"### Recorder cost: {os.path.basename(runner.experiment)}, {rate:g} Hz, {dur:g} s per run, "
             f"{args.repeats} run(s) per cell (medians), controller wait "
             f"{args.wait or 'as in the file'}" + (" — INTERRUPTED, partial" if interrupted else ""), ""]
    rows = []
    for clock, record in order:
        rs = pick(clock, record)
        fails = [r for r in runs if r["clock"] == clock and r["record"] == record and not r["ok"]]
        if not rs:
            rows.append([clock, "on" if record else "off"] + [failed_row(fails[0]) if fails else "–"]
                        + [""] * 11)
            continue
        g = lambda k: med([r.get(k) for r in rs])  # noqa: E731
        rows.append([
            clock + mark(rs), "on" if record else "off",
            n(g("ticks")),
            f"{n(g('missed'))} ({f(g('missed_pct'), 2)} %)",
            n(g("safe_mode_entries")),
            n(g("messages")) if record else "–",
            f(g("msgs_per_wall_s"), 0) if record else "–",
            f(g("msgs_per_plant_s"), 0) if record else "–",
            drops_cell(rs) if record else "–",
            f(100 * g("recorder_cpu_share"), 1, " %") if record else "–",
            f(g("ticks_per_s"), 0) if clock == "lockstep" else "–",
            f(med([r["wake_us"]["p50"] for r in rs]), 2),
            f(med([r["wake_us"]["p99"] for r in rs]), 2),
            f(med([r["wake_us"]["p999"] for r in rs]), 2),
        ])
    lines.append(table(
        ["clock", "recorder", "ticks", "missed", "safe-mode entries", "messages", "msg/s (recorder wall)",
         "msg per plant-s", "drops", "recorder CPU", "ticks/s (loop wall)",
         "wake p50 µs", "wake p99 µs", "wake p99.9 µs"], rows))
    lines.append("")

    # With vs without, realtime wake-up lateness and round trip.
    on, off = pick("realtime", True), pick("realtime", False)
    comp = []
    for key, label in (("wake_us", "plant wake-up lateness"), ("rtt_us", "round trip (state → command sent)")):
        for pk, pl in (("p50", "p50"), ("p99", "p99"), ("p999", "p99.9")):
            a = med([r[key][pk] for r in on])
            b = med([r[key][pk] for r in off])
            comp.append([f"{label} {pl} [µs]", f(a, 2), f(b, 2), ratio(a, b)])
    a, b = med([r["missed"] for r in on]), med([r["missed"] for r in off])
    comp.append(["missed commands", n(a), n(b), ratio(a, b)])
    for who in ("plant", "controller"):
        a = med([r["cpu_share"][who] for r in on])
        b = med([r["cpu_share"][who] for r in off])
        comp.append([f"{who} CPU [% of wall]", f(100 * a if a is not None else None, 1),
                     f(100 * b if b is not None else None, 1), ratio(a, b)])
    lon, loff = pick("lockstep", True), pick("lockstep", False)
    a, b = med([r.get("ticks_per_s") for r in lon]), med([r.get("ticks_per_s") for r in loff])
    comp.append(["lockstep ticks/s", f(a, 0), f(b, 0), ratio(a, b)])
    lines.append(f"### Effect of the recorder (realtime {rate:g} Hz unless noted)")
    lines.append("")
    lines.append(table(["", "with recorder", "without", "with / without"], comp))
    lines.append("")
    # Pairs run back to back (same repeat): the load of a shared machine
    # moves between repeats more than between the two runs of a pair.
    if args.repeats > 1:
        prow, ratios = [], {"p50": [], "p99": [], "p999": [], "tps": []}
        for rep in range(args.repeats):
            get = lambda clock, rec: next((r for r in runs if r["ok"] and r["clock"] == clock  # noqa: E731
                                           and r["record"] == rec
                                           and r["label"].endswith(f"-{rep}")), None)
            a, b = get("realtime", True), get("realtime", False)
            la, lb = get("lockstep", True), get("lockstep", False)
            row = [str(rep + 1)]
            for k in ("p50", "p99", "p999"):
                va = a["wake_us"][k] if a else None
                vb = b["wake_us"][k] if b else None
                row += [f"{f(va, 2)} / {f(vb, 2)}", ratio(va, vb)]
                if va is not None and vb:
                    ratios[k].append(va / vb)
            ta = la.get("ticks_per_s") if la else None
            tb = lb.get("ticks_per_s") if lb else None
            row += [f"{f(ta, 0)} / {f(tb, 0)}", ratio(ta, tb)]
            if ta and tb:
                ratios["tps"].append(ta / tb)
            prow.append(row)
        prow.append(["median ratio", "", f(med(ratios["p50"]), 2), "", f(med(ratios["p99"]), 2),
                     "", f(med(ratios["p999"]), 2), "", f(med(ratios["tps"]), 2)])
        lines.append("Per repeat (the with/without pair runs back to back), with / without:")
        lines.append("")
        lines.append(table(["repeat", "wake p50 µs", "ratio", "wake p99 µs", "ratio",
                            "wake p99.9 µs", "ratio", "lockstep ticks/s", "ratio"], prow))
        lines.append("")
    lines.append(f"lockstep start-up wall (1-tick run, subtracted for ticks/s): with recorder "
                 f"{f(calib[True], 3)} s, without {f(calib[False], 3)} s")
    lines.append("")
    lines.append(conditions(runs))
    print("\n".join(lines))

    bad, notes = [], []
    for r in runs:
        if r["ok"] and r["exit"] != 0:
            notes.append(f"{r['label']}: exit {r['exit']} (ended in safe mode: "
                         f"{r.get('ended_in_safe_mode')}, {r.get('safe_mode_entries')} safe-mode "
                         f"entries, {r.get('missed')} missed commands); its numbers are in the table")
        if not r["ok"]:
            bad.append(f"{r['label']}: run failed without results (exit {r['exit']})")
        elif r["record"] and r["drops"] != 0:
            bad.append(f"{r['label']}: {r['drops']} drops (recorder gaps {r['recorder_gaps']}, "
                       f"ring {r['ring_dropped']}, undelivered {r['undelivered']})")
        elif r["record"] and not r.get("recorder_complete"):
            bad.append(f"{r['label']}: the recorder did not record the final state")
    if notes:
        print("\nnote:\n" + "\n".join(f"  {x}" for x in notes))
    if interrupted:
        bad.append("interrupted")
    return {"benchmark": "recorder", "rate_hz": rate, "duration_s": dur, "interrupted": interrupted,
            "repeats": args.repeats, "startup_wall_s": {"record": calib[True], "no_record": calib[False]},
            "runs": runs, "table": "\n".join(lines)}, bad


# ---------------------------------------------------------------- sweep


def parse_rates(text):
    out = []
    for t in text.split(","):
        t = t.strip().lower()
        mult = 1000.0 if t.endswith("k") else 1.0
        out.append(float(t.rstrip("k")) * mult)
    return out


def cmd_sweep(args, runner):
    rates = parse_rates(args.rates)
    waits = [w.strip() for w in args.waits.split(",")]
    for w in waits:
        if w not in WAITS:
            raise BenchError(f"--waits: {w!r} is not one of {', '.join(WAITS)}")
    pp_ok = not args.no_pingpong and runner.has_jitter_ipc()
    pp_note = None
    if args.no_pingpong:
        pp_note = "ping-pong skipped (--no-pingpong)"
    elif not pp_ok:
        pp_note = ("raw ping-pong MISSING: `torqueloop jitter --help` does not offer --ipc "
                   "in this build")
    cells, pingpong = [], {}
    interrupted = False
    try:
        for rep in range(args.repeats):
            for rate in rates:
                if pp_ok:
                    print(f"loop_bench: ping-pong at {rate:g} Hz", file=sys.stderr)
                    pingpong.setdefault(rate, []).append(
                        runner.run_pingpong(rate, args.pingpong_duration or args.duration, (0, 1)))
                for w in waits:
                    label = f"rt-{int(rate)}-{w}-{rep}"
                    print(f"loop_bench: {label} ({args.duration} s)", file=sys.stderr)
                    cells.append(runner.run_loop(label, "realtime", rate, args.duration, True, w))
    except KeyboardInterrupt:
        interrupted = True
        print("loop_bench: interrupted; the tables cover the runs finished so far", file=sys.stderr)

    def pp(rate, wait, key):
        kind = "spin" if wait in ("spin", "hybrid") else "event"
        vals = []
        for r in pingpong.get(rate, []):
            if r["ok"] and isinstance(r["ipc"].get(kind), dict):
                vals.append(r["ipc"][kind].get(f"{key}_us"))
        return med(vals)

    rows = []
    for rate in rates:
        for w in waits:
            rs = [c for c in cells if c["rate_hz"] == rate and c["wait"] == w and c["ok"]]
            if not rs:
                fails = [c for c in cells if c["rate_hz"] == rate and c["wait"] == w]
                if not fails:
                    continue  # not reached (interrupted)
                rows.append([f"{rate / 1000:g} kHz", w, failed_row(fails[0])] + [""] * 13)
                continue
            m = lambda fn: med([fn(c) for c in rs])  # noqa: E731
            rtt50 = m(lambda c: c["rtt_us"]["p50"])
            raw50 = pp(rate, w, "p50")
            rows.append([
                f"{rate / 1000:g} kHz", w + mark(rs),
                f(m(lambda c: c["missed_pct"]), 2),
                n(m(lambda c: c.get("safe_mode_entries"))),
                f(m(lambda c: c["wake_us"]["p50"]), 2),
                f(m(lambda c: c["wake_us"]["p99"]), 2),
                f(m(lambda c: c["wake_us"]["p999"]), 1),
                f(rtt50, 2),
                f(m(lambda c: c["rtt_us"]["p99"]), 2),
                f(m(lambda c: c["compute_us"]["controller_p50"]), 2),
                f(raw50, 2),
                ratio(rtt50, raw50),
                f(m(lambda c: 100 * c["cpu_share"]["plant"]), 0, " %"),
                f(m(lambda c: 100 * c["cpu_share"]["controller"]), 0, " %"),
                f(m(lambda c: 100 * c["cpu_share"].get("recorder", 0)), 0, " %"),
                drops_cell(rs),
            ])
    lines = [f"### Closed-loop rate sweep: {os.path.basename(runner.experiment)}, realtime, recorder on, "
             f"{args.duration:g} s per cell, {args.repeats} run(s) per cell (medians)"
             + (" — INTERRUPTED, partial" if interrupted else ""), ""]
    lines.append(table(
        ["rate", "wait", "missed %", "safe-mode entries", "wake p50 µs", "wake p99 µs", "wake p99.9 µs",
         "RTT p50 µs", "RTT p99 µs", "ctrl compute p50 µs", "raw ping-pong p50 µs", "RTT p50 / raw",
         "plant CPU", "controller CPU", "recorder CPU", "drops"], rows))
    lines.append("")
    if pp_ok:
        prow = []
        for rate in rates:
            for kind in ("spin", "event"):
                vals = [r for r in pingpong.get(rate, []) if r["ok"] and isinstance(r["ipc"].get(kind), dict)]
                if not vals:
                    bad = pingpong.get(rate, [{}])[0]
                    prow.append([f"{rate / 1000:g} kHz", kind,
                                 f"FAILED (exit {bad.get('exit')}): {bad.get('stderr_tail', '')[-200:]!r}"]
                                + [""] * 4)
                    continue
                g = lambda k: med([v["ipc"][kind].get(k) for v in vals])  # noqa: E731
                prow.append([f"{rate / 1000:g} kHz", kind + mark(vals), n(g("count")), f(g("p50_us"), 2),
                             f(g("p99_us"), 2), f(g("p999_us"), 2), n(g("lost"))])
        lines.append("Raw iceoryx2 ping-pong, core 0 ↔ core 1 (`torqueloop jitter --ipc`), "
                     "same rate and duration:")
        lines.append("")
        lines.append(table(["rate", "wait", "pings", "p50 µs", "p99 µs", "p99.9 µs", "lost"], prow))
        lines.append("")
    if pp_note:
        lines.append(pp_note)
    lines.append("RTT = plant's state publish → controller's command sent (includes the control law); "
                 "raw ping-pong = publish → answer received with an empty answer. Ratio against spin "
                 "ping-pong for spin and hybrid (hybrid spins when the state is due), event for event. "
                 "CPU = process CPU time / run duration.")
    lines.append("")
    lines.append(conditions(cells + [r for v in pingpong.values() for r in v]))
    print("\n".join(lines))
    bad = [f"{c['label']}: run failed without results (exit {c['exit']})" for c in cells if not c["ok"]]
    bad_soft = [f"{c['label']}: exit {c['exit']} (ended in safe mode: {c.get('ended_in_safe_mode')}); "
                f"numbers kept" for c in cells if c["ok"] and c["exit"] != 0]
    drops = [f"{c['label']}: {c['drops']} drops (recorder gaps {c['recorder_gaps']}, ring "
             f"{c['ring_dropped']}, undelivered {c['undelivered']})"
             for c in cells if c["ok"] and c.get("drops")]
    if bad_soft:
        print("\nnote:\n" + "\n".join(f"  {x}" for x in bad_soft))
    if interrupted:
        bad.append("interrupted")
    return {"benchmark": "sweep", "rates_hz": rates, "waits": waits, "duration_s": args.duration,
            "interrupted": interrupted,
            "repeats": args.repeats, "pingpong_note": pp_note,
            "pingpong": {str(k): v for k, v in pingpong.items()},
            "cells": cells, "table": "\n".join(lines)}, bad, drops


# ---------------------------------------------------------------- main


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--bin", default=os.environ.get("TORQUELOOP_BIN", DEFAULT_BIN),
                        help="torqueloop executable [default: target/release/torqueloop]")
    common.add_argument("--experiment", default=DEFAULT_EXPERIMENT,
                        help="experiment file [default: configs/panda_opspace_circle.toml]")
    common.add_argument("--json", metavar="FILE", help="write the raw results as JSON to FILE")
    common.add_argument("--repeats", type=int, default=1, help="runs per cell (medians reported)")
    common.add_argument("--wait-quiet", type=float, default=0.0, metavar="S",
                        help="before each run wait up to S seconds until no other torqueloop "
                             "or cyclictest runs and the CPUs are quiet (--quiet-cpu)")
    common.add_argument("--quiet-cpu", type=float, default=15.0, metavar="PCT",
                        help="with --wait-quiet: also wait until the CPUs are at most PCT %% "
                             "busy (1 s sample) [15]")
    common.add_argument("--retries", type=int, default=2, metavar="N",
                        help="repeat a run during which another torqueloop or cyclictest ran, "
                             "up to N times [2]")
    common.add_argument("--keep", action="store_true", help="keep the temporary directory")
    sub = ap.add_subparsers(dest="cmd", required=True)
    a = sub.add_parser("recorder", parents=[common],
                       help="recorder cost: lockstep and realtime, with and without recorder")
    a.add_argument("--duration", type=float, default=10.0, help="seconds per run [10]")
    a.add_argument("--rate", type=float, default=10000.0, help="plant rate [Hz, 10000]")
    a.add_argument("--wait", choices=WAITS, default=None,
                   help="controller wait strategy [the experiment file's; default hybrid]")
    b = sub.add_parser("sweep", parents=[common],
                       help="realtime rate × controller wait sweep, recorder on, with raw ping-pong")
    b.add_argument("--duration", type=float, default=3.0, help="seconds per cell [3]")
    b.add_argument("--rates", default="1000,2000,5000,10000,20000",
                   help="comma-separated plant rates [Hz; '10k' works]")
    b.add_argument("--waits", default="event,spin,hybrid", help="controller wait strategies")
    b.add_argument("--pingpong-duration", type=float, default=None,
                   help="seconds per ping-pong phase [--duration]")
    b.add_argument("--strict", action="store_true",
                   help="exit 1 if any cell lost telemetry records (drops ≠ 0)")
    b.add_argument("--no-pingpong", action="store_true", help="skip `torqueloop jitter --ipc`")
    args = ap.parse_args(argv)
    if args.duration <= 0 or args.repeats < 1:
        ap.error("--duration must be > 0 and --repeats ≥ 1")

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    # Ctrl-C or SIGTERM: stop the current run's process group, clean up.
    signal.signal(signal.SIGINT, interrupt)
    signal.signal(signal.SIGTERM, interrupt)
    machine = machine_info()
    if not machine["root"]:
        print("loop_bench: warning: not root; SCHED_FIFO, mlockall and /dev/cpu_dma_latency "
              "will fall back and the timing numbers will not mean much", file=sys.stderr)
    try:
        runner = Runner(args)
    except BenchError as e:
        print(f"loop_bench: error: {e}", file=sys.stderr)
        return 2
    status = 0
    try:
        print(f"machine: {machine['cpu']}, {machine['cpus_online']} CPUs, kernel "
              f"{machine['kernel']}, virtualization {machine['virtualization']}, "
              f"{'root' if machine['root'] else 'NOT root'}, sched_rt_runtime_us "
              f"{machine['sched_rt_runtime_us']}; {machine['date']}; "
              f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
        print(f"binary: {runner.source_bin} (built {runner.bin_info['mtime']}, run from a copy); "
              f"experiment: {runner.experiment}")
        print()
        if args.cmd == "recorder":
            result, bad = cmd_recorder(args, runner)
            if bad:
                status = 1
                print("\nFAILED (drops must be 0, every run must succeed):")
                print("\n".join(f"  {b}" for b in bad))
        else:
            result, bad, drops = cmd_sweep(args, runner)
            if bad or drops:
                print("\nproblems (exit 1 if a run failed, or with --strict on drops):")
                print("\n".join(f"  {b}" for b in bad + drops))
            if bad or (drops and args.strict):
                status = 1
        if result.get("interrupted"):
            status = 130
        result["machine"] = machine
        result["binary"] = runner.bin_info
        result["argv"] = sys.argv
        result["load_avg_end"] = list(os.getloadavg())
        if args.json:
            with open(args.json, "w") as fh:
                json.dump(result, fh, indent=1)
            print(f"\nraw results: {args.json}", file=sys.stderr)
    except BenchError as e:
        print(f"loop_bench: error: {e}", file=sys.stderr)
        status = 2
    except KeyboardInterrupt:
        print("loop_bench: interrupted", file=sys.stderr)
        status = 130
    finally:
        runner.close()
    return status


if __name__ == "__main__":
    sys.exit(main())
