#!/usr/bin/env bash
# The timer-jitter measurements quoted in docs/PERFORMANCE.md ("Timer jitter
# (`torqueloop jitter`)"): torqueloop's clock path vs cyclictest at 1 kHz and
# 10 kHz (with the iceoryx2 ping-pong), and the same 10 kHz run with each
# real-time setting switched off in turn. Writes one JSON file per run to
# $OUT and prints the markdown tables.
#
#   sudo tools/jitter_vs_cyclictest.sh             # release build, 10 s per run, 1 repetition
#   DUR=2 REPS=3 tools/jitter_vs_cyclictest.sh     # shorter runs, 3 repetitions
#
# Needs root (SCHED_FIFO, mlockall, /dev/cpu_dma_latency), two cores,
# cyclictest (apt-get install rt-tests) and python3 for the tables.
# QUIET=1 waits (up to QUIET_MAX seconds per run, default 120) until no
# compiler is running, since a parallel build dominates the tail on a 2-vCPU
# machine; runs.tsv records the load average around every run.
set -euo pipefail

cd "$(dirname "$0")/.."
BIN=${BIN:-target/release/torqueloop}
OUT=${OUT:-target/jitter}
DUR=${DUR:-10}
REPS=${REPS:-1}
QUIET=${QUIET:-0}
QUIET_MAX=${QUIET_MAX:-120}
CORES=${CORES:-0,1}
PRIO=${PRIO:-80}

if [[ ! -x $BIN ]]; then
    cargo build --release
fi
mkdir -p "$OUT"

{
    echo "date: $(date)"
    echo "cpu: $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | sed 's/^ //')"
    echo "cores: $(nproc)"
    echo "kernel: $(uname -r) ($(uname -v))"
    echo "virt: $(systemd-detect-virt 2>/dev/null || cat /sys/class/dmi/id/sys_vendor 2>/dev/null || echo unknown)"
    echo "preempt: $(cat /sys/kernel/debug/sched/preempt 2>/dev/null || uname -v | grep -o 'PREEMPT[_A-Z]*' || echo unknown)"
    echo "governor: $(cat /sys/devices/system/cpu/cpu0/cpufreq/scaling_governor 2>/dev/null || echo none)"
    echo "sched_rt_runtime_us: $(cat /proc/sys/kernel/sched_rt_runtime_us 2>/dev/null || echo unknown)"
    echo "cmdline: $(cat /proc/cmdline)"
    ct=$(cyclictest --help 2>&1 || true)
    echo "cyclictest: ${ct%%$'\n'*}"
} | tee "$OUT/machine.txt"

wait_quiet() {
    [[ $QUIET == 1 ]] || return 0
    for _ in $(seq "$QUIET_MAX"); do
        if ! pgrep -x 'rustc|cc|cc1|cc1plus|ld|clang' >/dev/null; then
            return 0
        fi
        sleep 1
    done
}

run() {
    local name=$1
    shift
    wait_quiet
    local before after busy
    busy=$(pgrep -c -x 'rustc|cc|cc1|cc1plus|ld|clang' || true)
    before=$(cut -d' ' -f1-3 /proc/loadavg)
    "$BIN" jitter --cores "$CORES" --priority "$PRIO" --duration "$DUR" --json "$@" >"$OUT/$name.json"
    after=$(cut -d' ' -f1-3 /proc/loadavg)
    printf '%s\t%s\tload before %s\tafter %s\tcompilers at start %s\t%s\n' \
        "$name" "$(date +%T)" "$before" "$after" "$busy" "$*" | tee -a "$OUT/runs.tsv"
}

: >"$OUT/runs.tsv"
for rep in $(seq "$REPS"); do
    run "fifo_1k_r$rep" --rate 1000 --policy fifo --ipc --vs-cyclictest
    run "fifo_10k_r$rep" --rate 10000 --policy fifo --ipc --vs-cyclictest
    # What each setting buys: the 10 kHz run with one setting off at a time.
    run "abl_all_r$rep" --rate 10000 --policy fifo --vs-cyclictest
    run "abl_other_r$rep" --rate 10000 --policy other --vs-cyclictest
    run "abl_nomlock_r$rep" --rate 10000 --policy fifo --no-mlockall --vs-cyclictest
    run "abl_nodma_r$rep" --rate 10000 --policy fifo --no-dma-latency --vs-cyclictest
    run "abl_slack_r$rep" --rate 10000 --policy fifo --default-timer-slack --vs-cyclictest
    # Timer slack only matters for SCHED_OTHER (kernels >= 6.7 ignore it for
    # real-time tasks): the same pair under SCHED_OTHER.
    run "abl_other_slack_r$rep" --rate 10000 --policy other --default-timer-slack --vs-cyclictest
done

command -v python3 >/dev/null || {
    echo "python3 not found: JSON results are in $OUT"
    exit 0
}
python3 - "$OUT" "$REPS" <<'EOF'
import json, sys, os
out, reps = sys.argv[1], int(sys.argv[2])
P = ["min", "p50", "p90", "p99", "p999", "p9999", "max"]
L = ["min", "p50", "p90", "p99", "p99.9", "p99.99", "max"]

def load(n):
    with open(os.path.join(out, n + ".json")) as f:
        return json.load(f)

def f(x):
    if x is None:
        return "overflow"
    if isinstance(x, int):
        return str(x)
    return f"{x:.1f}" if x < 100 else f"{x:.0f}"

def rng(xs):
    xs = [x for x in xs if x is not None]
    if not xs:
        return "–"
    lo, hi = f(min(xs)), f(max(xs))
    return lo if lo == hi else f"{lo}–{hi}"

def ratio2(x):
    return None if x is None else round(x, 2)

for rate in ["1k", "10k"]:
    for r in range(1, reps + 1):
        d = load(f"fifo_{rate}_r{r}")
        print(f"\n#### {d['rate_hz']:.0f} Hz, repetition {r}: wake-up lateness µs, torqueloop / cyclictest = ratio\n")
        print("| core | counted | n | " + " | ".join(L) + " | late > 10 % T | overruns |")
        print("|---|---|---|" + "---|" * len(L) + "---|---|")
        cts = {c["core"]: c for c in d.get("cyclictest", {}).get("cores", [])}
        for c in d["cores"]:
            t = cts.get(c["core"])
            for label, p, rkey in [("every deadline", c, "ratio"), ("slept only", c["slept"], "ratio_slept")]:
                cells = []
                for k in P:
                    ours = p[k + "_us"]
                    if t is None:
                        cells.append(f(ours))
                        continue
                    ratio = t[rkey].get(k)
                    rs = f" = **{ratio:.2f}**" if ratio is not None else ""
                    cells.append(f"{f(ours)} / {f(t[k + '_us'])}{rs}")
                extra = f" | {c['late_count']} | {c['overruns']}" if label == "every deadline" else " | | "
                print(f"| {c['core']} | {label} | {p['count']} | " + " | ".join(cells) + extra + " |")
            if t is not None:
                print(f"| {c['core']} | cyclictest | {t['count']} | " + " | ".join(f(t[k + '_us']) for k in P) + f" | | |")
        ipc = d.get("ipc")
        if ipc:
            print(f"\niceoryx2 round trip core {ipc['ping_core']} → {ipc['pong_core']} → {ipc['ping_core']}, µs ({ipc['pings_per_wait']} pings per wait):\n")
            print("| wait | " + " | ".join(L) + " | lost |")
            print("|---|" + "---|" * len(L) + "---|")
            for w in ["spin", "event"]:
                x = ipc[w]
                print(f"| {w} | " + " | ".join(f(x[k + '_us']) for k in P) + f" | {x['lost']} |")

if reps > 1:
    for rate in ["1k", "10k"]:
        ds = [load(f"fifo_{rate}_r{r}") for r in range(1, reps + 1)]
        print(f"\n#### {ds[0]['rate_hz']:.0f} Hz: range over {reps} runs × {len(ds[0]['cores'])} cores, µs\n")
        print("| | " + " | ".join(L[1:]) + " |")
        print("|---|" + "---|" * (len(L) - 1))
        print("| torqueloop, every deadline | " + " | ".join(rng([c[k + "_us"] for d in ds for c in d["cores"]]) for k in P[1:]) + " |")
        print("| torqueloop, slept only | " + " | ".join(rng([c["slept"][k + "_us"] for d in ds for c in d["cores"]]) for k in P[1:]) + " |")
        print("| cyclictest | " + " | ".join(rng([c[k + "_us"] for d in ds for c in d["cyclictest"]["cores"]]) for k in P[1:]) + " |")
        print("| ratio slept / cyclictest | " + " | ".join(rng([ratio2(c["ratio_slept"][k]) for d in ds for c in d["cyclictest"]["cores"]]) for k in P[1:]) + " |")
        for w in ["spin", "event"]:
            print(f"| iceoryx2 round trip, {w} | " + " | ".join(rng([d["ipc"][w][k + "_us"] for d in ds]) for k in P[1:]) + " |")

rows = [("all on: FIFO 80, mlockall, dma_latency 0, slack 1 ns", "abl_all"),
        ("SCHED_OTHER instead of FIFO", "abl_other"),
        ("no mlockall", "abl_nomlock"),
        ("no /dev/cpu_dma_latency", "abl_nodma"),
        ("default timer slack (FIFO)", "abl_slack"),
        ("SCHED_OTHER + default timer slack", "abl_other_slack")]
K = [("p50", "p50"), ("p99", "p99"), ("p999", "p99.9"), ("max", "max")]
print(f"\n#### 10 kHz, one setting off at a time: range over {reps} run(s) × 2 cores, µs, every deadline (slept only); cyclictest in the same window\n")
print("| run | in effect | " + " | ".join(l for _, l in K) + " | late > 10 µs per core | cyclictest p50 | cyclictest p99 |")
print("|---|---|" + "---|" * len(K) + "---|---|---|")
for label, name in rows:
    ds = [load(f"{name}_r{r}") for r in range(1, reps + 1)]
    s = ds[0]["settings"]
    eff = ", ".join(k for k in ["fifo", "mlockall", "dma_latency", "timer_slack", "pinned"] if s.get(k))
    cells = [rng([c[k + "_us"] for d in ds for c in d["cores"]]) + " (" + rng([c["slept"][k + "_us"] for d in ds for c in d["cores"]]) + ")" for k, _ in K]
    late = rng([c["late_count"] for d in ds for c in d["cores"]])
    ct50 = rng([c["p50_us"] for d in ds for c in d.get("cyclictest", {}).get("cores", [])])
    ct99 = rng([c["p99_us"] for d in ds for c in d.get("cyclictest", {}).get("cores", [])])
    print(f"| {label} | {eff} | " + " | ".join(cells) + f" | {late} | {ct50} | {ct99} |")
EOF
