#!/usr/bin/env bash
# Load test: a realtime experiment while stress-ng loads every core, to see
# that the loop degrades honestly — misses counted and logged, safe mode
# triggered (and resumed) as configured, nothing crashes, the log readable.
#
#   tools/load_test.sh [EXPERIMENT.toml]        (default: the Panda circle)
#
# Two phases of DURATION seconds each (default 10):
#   other  stress-ng --cpu on every core at normal priority (SCHED_OTHER):
#          the loops run SCHED_FIFO when permitted and should barely notice;
#          without the permission they compete with the load.
#   fifo   stress-ng --cpu on every core at SCHED_FIFO 90 (above the loops'
#          80/79) with --cpu-load LOAD% (default 20): periodic bursts that
#          take the cores from the loops, so the watchdog fires. Needs root
#          (skipped otherwise).
#
# Environment: DURATION, LOAD, TORQUELOOP (binary; default: build
# target/release/torqueloop), OUT (directory for logs and JSON).
# Installs stress-ng with apt-get when it is missing.
set -euo pipefail
cd "$(dirname "$0")/.."

EXP=${1:-configs/panda_opspace_circle.toml}
DURATION=${DURATION:-10}
LOAD=${LOAD:-20}
OUT=${OUT:-$(mktemp -d /tmp/torqueloop-load.XXXXXX)}
mkdir -p "$OUT"

if ! command -v stress-ng >/dev/null; then
    echo "load_test: installing stress-ng" >&2
    SUDO=""
    [ "$(id -u)" -ne 0 ] && SUDO=sudo
    $SUDO apt-get install -y stress-ng >/dev/null || {
        $SUDO apt-get update >/dev/null && $SUDO apt-get install -y stress-ng >/dev/null
    }
fi
if [ -z "${TORQUELOOP:-}" ]; then
    cargo build --release --bin torqueloop >&2
    TORQUELOOP=target/release/torqueloop
fi
CORES=$(nproc)

phase() { # name, stress-ng arguments...
    local name=$1
    shift
    stress-ng --cpu "$CORES" --timeout "$((DURATION + 5))s" "$@" >"$OUT/$name.stress.log" 2>&1 &
    local stress=$!
    sleep 1
    set +e
    "$TORQUELOOP" run "$EXP" --clock realtime --duration "$DURATION" \
        --out "$OUT/$name.mcap" --json-dir "$OUT/$name" >"$OUT/$name.run.log" 2>&1
    local rc=$?
    set -e
    kill "$stress" 2>/dev/null || true
    wait "$stress" 2>/dev/null || true
    python3 - "$name" "$rc" "$OUT/$name/plant.json" "$OUT/$name/recorder.json" <<'EOF'
import json, sys
name, rc, plant, rec = sys.argv[1], int(sys.argv[2]), sys.argv[3], sys.argv[4]
p = json.load(open(plant))
s = p["summary"]
r = json.load(open(rec))
w = p["histograms"].get("wakeup_lateness", {})
print(f"{name:6s} exit {rc}: {s['ticks']} ticks, {s['missed_commands']} missed commands, "
      f"{p['overruns']} clock overruns, wake-up p99 {w.get('p99_ns', 0)/1e3:.1f} us "
      f"max {w.get('max_ns', 0)/1e3:.1f} us; safe mode: {s['safe_mode_entries']} entries "
      f"{s['safe_mode_reasons']}, {s['safe_mode_ticks']} ticks, ended in "
      f"{'safe' if s['ended_in_safe_mode'] else 'normal'} mode; log: "
      f"{r['messages']} messages, {r['plant']['dropped'] + r['controller']['dropped']} dropped, "
      f"complete={r['complete']}")
# honest: the exit code follows the summary, the log has every tick
assert rc == (3 if s["ended_in_safe_mode"] else 0), f"exit code {rc}"
assert r["complete"] and r["plant"]["records"] == s["ticks"] + 1, r
EOF
    # the log reads back to its end
    "$TORQUELOOP" analyze "$OUT/$name.mcap" >"$OUT/$name.analyze.txt"
}

phase other
if [ "$(id -u)" -eq 0 ]; then
    phase fifo --sched fifo --sched-prio 90 --cpu-load "$LOAD"
else
    echo "fifo   skipped (needs root for SCHED_FIFO 90)"
fi
echo "load_test: logs and JSON in $OUT"
