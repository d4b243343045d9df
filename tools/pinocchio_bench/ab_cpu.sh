#!/usr/bin/env bash
# A/B of two builds of benches/cpu_ab.rs (thread CPU time), interleaved.
#
#   tools/pinocchio_bench/ab_cpu.sh OLD_BIN NEW_BIN [--rounds N] [--batches B] [--calls K] [FILTER]
#
# Runs OLD NEW OLD NEW ... N rounds (default 10); each run prints per function
# the median ns/call over B batches of K calls (thread CPU time). Prints per
# function the median over the rounds of each side and of the per-round ratio
# new / old with its min–max. Build the binaries with
# `cargo bench --bench cpu_ab --no-run` and copy target/release/deps/cpu_ab-*.
set -euo pipefail
OLD="$1"; NEW="$2"; shift 2
ROUNDS=10; ARGS=()
while [ $# -gt 0 ]; do
  case "$1" in
    --rounds) ROUNDS="$2"; shift 2 ;;
    --batches|--calls) ARGS+=("$1" "$2"); shift 2 ;;
    *) ARGS+=("$1"); shift ;;
  esac
done
TMP="$(mktemp -d)"
trap 'rm -rf "$TMP"' EXIT
echo "load before: $(cut -d' ' -f1-3 /proc/loadavg)"
for r in $(seq 1 "$ROUNDS"); do
  "$OLD" "${ARGS[@]}" > "$TMP/old-$r"
  "$NEW" "${ARGS[@]}" > "$TMP/new-$r"
done
echo "load after: $(cut -d' ' -f1-3 /proc/loadavg)"
python3 - "$TMP" "$ROUNDS" <<'PY'
import statistics, sys
tmp, rounds = sys.argv[1], int(sys.argv[2])
def read(p):
    return dict((l.split()[0], float(l.split()[1])) for l in open(p) if l.strip())
old = [read(f"{tmp}/old-{r}") for r in range(1, rounds + 1)]
new = [read(f"{tmp}/new-{r}") for r in range(1, rounds + 1)]
print(f"{'function':45s} {'old ns':>8s} {'new ns':>8s} {'new/old':>8s}  [min–max]")
for name in old[0]:
    a = [o[name] for o in old]; b = [n[name] for n in new if name in n]
    if len(b) != len(a):
        continue
    rs = [y / x for x, y in zip(a, b)]
    print(f"{name:45s} {statistics.median(a):8.1f} {statistics.median(b):8.1f} "
          f"{statistics.median(rs):8.3f}  [{min(rs):.3f}–{max(rs):.3f}]")
PY
