#!/bin/sh
# Measures `torqueloop sweep` (issue 25's numbers) — a measurement, not a
# test: it asserts nothing, it prints the numbers and the machine's load.
#
#   tools/sweep_bench.sh [WORKDIR]
#
# Environment: BIN (default target/release/torqueloop, else target/debug),
# MC_CASES (default 1000) for the Monte Carlo, SCALE_CASES (default 20)
# for the --jobs 1 / --jobs 2 scaling, REPORT_CASES (default 10000).
#
# 1. scaling: SCALE_CASES lockstep cases (planar 2R, 2 s at 1 kHz) with
#    --jobs 1 and --jobs 2: cases/s of each and the ratio;
# 2. throughput: a MC_CASES-case Monte Carlo of the planar 2R (2 s at
#    1 kHz, full logs) with --jobs 2, then the same with keep = "summary";
#    per-case wall time against the simulated 2 s;
# 3. `sweep report` of REPORT_CASES summaries (copies of a real one);
# 4. memory: the peak RSS of `sweep run` for SCALE_CASES and 5×SCALE_CASES
#    cases (GNU time), which should be the same.
set -eu
cd "$(dirname "$0")/.."
root=$(pwd)
BIN=${BIN:-}
if [ -z "$BIN" ]; then
    if [ -x target/release/torqueloop ]; then BIN=$root/target/release/torqueloop; else BIN=$root/target/debug/torqueloop; fi
fi
MC_CASES=${MC_CASES:-1000}
SCALE_CASES=${SCALE_CASES:-20}
REPORT_CASES=${REPORT_CASES:-10000}
work=${1:-$(mktemp -d /tmp/tl-sweep-bench.XXXXXX)}
mkdir -p "$work"
base=$root/configs/planar2r_pd_gravity.toml
echo "binary: $BIN"
echo "machine: $(nproc) cores; load: $(uptime)"

study() { # file name samples keep
    cat >"$1" <<TOML
[sweep]
name = "$2"
experiment = "$base"
seed = 1
samples = $3
duration = 2.0
keep = "$4"

[[axis]]
key = "plant.payload.mass"
uniform = { low = 0.0, high = 1.0 }
TOML
}

now() { date +%s.%N; }
rate() { awk -v n="$1" -v a="$2" -v b="$3" 'BEGIN { printf "%.3f", n / (b - a) }'; }

# 1. scaling
for j in 1 2; do
    study "$work/scale$j.toml" "bench_scale$j" "$SCALE_CASES" summary
    rm -rf "$work/scale$j"
    t0=$(now)
    "$BIN" sweep run "$work/scale$j.toml" --out "$work/scale$j" --jobs $j >/dev/null
    t1=$(now)
    eval "r$j=$(rate "$SCALE_CASES" "$t0" "$t1")"
    echo "scaling: --jobs $j: $SCALE_CASES cases in $(awk -v a="$t0" -v b="$t1" 'BEGIN{printf "%.1f", b-a}') s = $(eval echo \$r$j) cases/s (load: $(cut -d' ' -f1-3 /proc/loadavg))"
done
echo "scaling: --jobs 2 / --jobs 1 = $(awk -v a="$r1" -v b="$r2" 'BEGIN { printf "%.2f", b / a }') (target ≥ 1.8)"

# 2. throughput
for keep in log summary; do
    study "$work/mc_$keep.toml" "bench_mc_$keep" "$MC_CASES" "$keep"
    rm -rf "$work/mc_$keep"
    t0=$(now)
    /usr/bin/time -f "%U %S" -o "$work/mc_$keep.cpu" "$BIN" sweep run "$work/mc_$keep.toml" --out "$work/mc_$keep" --jobs 2 >/dev/null
    t1=$(now)
    echo "throughput: $MC_CASES cases, keep = $keep, --jobs 2: $(awk -v a="$t0" -v b="$t1" 'BEGIN{printf "%.1f", b-a}') s, $(rate "$MC_CASES" "$t0" "$t1") cases/s (load: $(cut -d' ' -f1-3 /proc/loadavg))"
    # CPU time of the study and all its children (user + system), per case:
    # independent of the other load on the machine
    echo "throughput: CPU per case (sweep + run + plant + controller + recorder + analysis): $(awk -v n="$MC_CASES" '{ printf "%.3f s", ($1 + $2) / n }' "$work/mc_$keep.cpu") for 2 s simulated at 1 kHz"
done

# 3. report of REPORT_CASES summaries
study "$work/rep.toml" bench_report "$REPORT_CASES" summary
rm -rf "$work/rep"
mkdir -p "$work/rep"
t0=$(now)
"$BIN" sweep plan "$work/rep.toml" --json >"$work/rep/manifest.jsonl"
t1=$(now)
echo "plan: $REPORT_CASES cases checked with the experiment's loader: $(awk -v a="$t0" -v b="$t1" 'BEGIN{printf "%.2f", b-a}') s (load: $(cut -d' ' -f1-3 /proc/loadavg))"
one=$(ls -d "$work"/mc_summary/*/ | head -n1)
tail -n +2 "$work/rep/manifest.jsonl" | sed 's/.*"id":"\([0-9a-f]*\)".*/\1/' | while read -r id; do
    mkdir -p "$work/rep/$id"
    cp "$one/summary.json" "$one/figures.json" "$work/rep/$id/"
done
t0=$(now)
"$BIN" sweep report "$work/rep" --no-plots >/dev/null
t1=$(now)
echo "report: $REPORT_CASES summaries: $(awk -v a="$t0" -v b="$t1" 'BEGIN{printf "%.2f", b-a}') s without plots (target ≤ 2 s)"
t0=$(now)
"$BIN" sweep report "$work/rep" >/dev/null
t1=$(now)
echo "report: $REPORT_CASES summaries: $(awk -v a="$t0" -v b="$t1" 'BEGIN{printf "%.2f", b-a}') s with plots"

# 4. memory
if [ -x /usr/bin/time ]; then  # (also used for the CPU times above)
    for n in "$SCALE_CASES" $((SCALE_CASES * 5)); do
        study "$work/mem$n.toml" "bench_mem$n" "$n" summary
        rm -rf "$work/mem$n"
        /usr/bin/time -f "%M" -o "$work/mem$n.rss" "$BIN" sweep run "$work/mem$n.toml" --out "$work/mem$n" --jobs 2 >/dev/null
        echo "memory: sweep run of $n cases: peak RSS $(cat "$work/mem$n.rss") KiB"
    done
else
    echo "memory: /usr/bin/time (GNU time) is not installed: not measured"
fi
echo "load at the end: $(uptime)"
echo "work directory: $work"
