#!/usr/bin/env python3
"""External controllers against the built-in law, realtime, in one invocation.

    tools/client_bench.py [--rates 1000,5000] [--duration 5] [--rounds 2] [--json FILE]

For each rate and round, three runs of the same experiment
(configs/planar2r_pd_gravity.toml by default, realtime clock, no recorder),
in turn:

  builtin  `torqueloop run EXP` — the built-in `pd_gravity` law
  rust     `torqueloop run EXP --external-controller` + examples/pd_gravity_client
           (`--rt 1,79`: core 1, SCHED_FIFO 79, as the built-in controller)
  python   `torqueloop run EXP --external-controller` + python/examples/pd_gravity.py
           (`--core 1 --priority 79`, event wait; Pinocchio gravity)

and prints, per rate and controller, the medians over the rounds of: the
plant's round trip p50/p99 (state published → answer sent), the missed-
command share, and for Python the per-tick compute (Pinocchio gravity + the
law) and answer (command write + notify) medians. The plant's own numbers
come from its --json-dir summary. Needs `cargo build --release --bin
torqueloop --example pd_gravity_client` and the client venv
(tools/client_venv.sh); run as root for SCHED_FIFO.
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)
import loop_bench  # noqa: E402  (machine_info, experiment_variant)

KINDS = ("builtin", "rust", "python")


def run_one(kind, exp_path, rate, duration, tmp, bins):
    jdir = os.path.join(tmp, f"json-{kind}-{rate}")
    os.makedirs(jdir, exist_ok=True)
    common = ["--clock", "realtime", "--rate", str(rate), "--duration", str(duration)]
    run = [bins["torqueloop"], "run", exp_path, *common, "--no-record", "--json-dir", jdir]
    timing = os.path.join(tmp, f"py-{rate}.json")
    client = None
    if kind != "builtin":
        run.append("--external-controller")
        if kind == "rust":
            client = [bins["client"], "--config", exp_path, *common, "--rt", "1,79"]
        else:
            client = [bins["python"], os.path.join(ROOT, "python/examples/pd_gravity.py"),
                      "--config", exp_path, "--core", "1", "--priority", "79",
                      "--timing", timing]
    p = subprocess.Popen(run, cwd=tmp, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    c = None
    if client:
        c = subprocess.Popen(client, cwd=tmp, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True)
    limit = duration + 60
    pout, perr = p.communicate(timeout=limit)
    cout = cerr = ""
    if c:
        cout, cerr = c.communicate(timeout=limit)
    try:
        with open(os.path.join(jdir, "plant.json")) as f:
            plant = json.load(f)
    except OSError as e:
        raise SystemExit(f"{kind} at {rate} Hz: no plant summary ({e})\n{pout}\n{perr}\n{cout}\n{cerr}")
    s = plant["summary"]
    rt = plant["histograms"].get("round_trip", {})
    r = {
        "kind": kind,
        "rate": rate,
        "run_exit": p.returncode,
        "client_exit": None if c is None else c.returncode,
        "ticks": s["ticks"],
        "missed": s["missed_commands"],
        "missed_pct": 100.0 * s["missed_commands"] / max(s["ticks"], 1),
        "safe_mode_entries": s["safe_mode_entries"],
        "rtt_p50_us": rt.get("p50_ns", 0) / 1e3,
        "rtt_p99_us": rt.get("p99_ns", 0) / 1e3,
        "plant_realtime": plant.get("realtime"),
    }
    if kind == "python" and os.path.exists(timing):
        with open(timing) as f:
            r["python"] = json.load(f)
        os.remove(timing)
    return r


def med(rs, key):
    v = [r[key] for r in rs if r.get(key) is not None]
    return statistics.median(v) if v else None


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rates", default="1000,5000")
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--experiment", default=os.path.join(ROOT, "configs/planar2r_pd_gravity.toml"))
    ap.add_argument("--bin", default=os.path.join(ROOT, "target/release/torqueloop"))
    ap.add_argument("--client", default=os.path.join(ROOT, "target/release/examples/pd_gravity_client"))
    ap.add_argument("--python", default=os.path.join(ROOT, "tools/.venv-client/bin/python"))
    ap.add_argument("--json", help="write the raw results here")
    args = ap.parse_args()
    bins = {k: os.path.abspath(v) for k, v in
            (("torqueloop", args.bin), ("client", args.client), ("python", args.python))}
    for k, b in bins.items():
        if not os.access(b, os.X_OK):
            raise SystemExit(f"{b}: missing ({k}); see the doc string")
    rates = [int(r) for r in args.rates.split(",")]
    machine = loop_bench.machine_info()
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        exp_path = os.path.join(tmp, "bench.toml")
        with open(exp_path, "w") as f:
            f.write(loop_bench.experiment_variant(args.experiment, f"client_bench_{os.getpid()}"))
        for rnd in range(args.rounds):
            for rate in rates:
                for kind in KINDS:
                    r = run_one(kind, exp_path, rate, args.duration, tmp, bins)
                    r["round"] = rnd
                    results.append(r)
                    print(f"round {rnd} {rate} Hz {kind}: rtt p50 {r['rtt_p50_us']:.1f} µs, "
                          f"p99 {r['rtt_p99_us']:.1f} µs, missed {r['missed_pct']:.2f} %",
                          file=sys.stderr)
    print(f"Machine: {machine['cpu']}, {machine['cpus_online']} CPUs, kernel {machine['kernel']}, "
          f"{machine['virtualization']}, root {machine['root']}, {machine['date']}")
    print(f"Experiment {os.path.relpath(args.experiment, ROOT)}, realtime, {args.duration:g} s "
          f"per run, no recorder; medians over {args.rounds} rounds (runs interleaved)\n")
    print("| rate | controller | round trip p50 [µs] | p99 [µs] | missed [%] | safe-mode entries |")
    print("|---|---|---|---|---|---|")
    for rate in rates:
        for kind in KINDS:
            rs = [r for r in results if r["rate"] == rate and r["kind"] == kind]
            print(f"| {rate} Hz | {kind} | {med(rs, 'rtt_p50_us'):.1f} | {med(rs, 'rtt_p99_us'):.1f} "
                  f"| {med(rs, 'missed_pct'):.2f} | {med(rs, 'safe_mode_entries'):g} |")
    print("\n| rate | Python compute (Pinocchio gravity + law) p50 [µs] | p99 [µs] | answer p50 [µs] |")
    print("|---|---|---|---|")
    for rate in rates:
        py = [r["python"] for r in results if r["rate"] == rate and "python" in r]
        if py:
            m = lambda k: statistics.median(p[k] for p in py)  # noqa: E731
            print(f"| {rate} Hz | {m('compute_us_p50'):.1f} | {m('compute_us_p99'):.1f} "
                  f"| {m('answer_us_p50'):.1f} |")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"machine": machine, "results": results}, f, indent=1)


if __name__ == "__main__":
    main()
