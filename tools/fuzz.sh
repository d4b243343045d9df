#!/usr/bin/env bash
# Runs the cargo-fuzz targets one after the other (see docs/FUZZING.md).
#
#   tools/fuzz.sh [SECONDS_PER_TARGET] [TARGET...]
#
# SECONDS_PER_TARGET defaults to 240; TARGETs default to all. Each target's
# corpus (fuzz/corpus/<target>/, not in git) is seeded with the repository's
# experiment and robot files and the kept regressions in
# tests/data/fuzz/<target>/. A crash lands in fuzz/artifacts/<target>/:
# fix it, copy it to tests/data/fuzz/<target>/ and run
# `cargo test --test fuzz_regressions`.
#
# Needs a nightly toolchain and cargo-fuzz (`cargo install cargo-fuzz`).
# Inputs are at most 16 KiB (-max_len; the largest seed, panda.urdf, is
# 6 KiB). SANITIZER=address selects AddressSanitizer (default: none, faster: the
# library is safe Rust). CARGO_BUILD_JOBS limits the build (default 2).
set -euo pipefail
cd "$(dirname "$0")/.."

seconds="${1:-240}"
shift || true
TARGETS=(experiment_config robot_file urdf mcap_reader)
if [ "$#" -gt 0 ]; then
    TARGETS=("$@")
fi
sanitizer="${SANITIZER:-none}"
export CARGO_BUILD_JOBS="${CARGO_BUILD_JOBS:-2}"

seed() {
    local target="$1" dir="fuzz/corpus/$1"
    mkdir -p "$dir"
    case "$target" in
        experiment_config) cp -f configs/*.toml "$dir"/ ;;
        robot_file) cp -f configs/robots/*.toml "$dir"/ ;;
        urdf) cp -f configs/robots/*.urdf "$dir"/ ;;
        mcap_reader)
            # Short lockstep logs of a joint-space and a Cartesian run, and
            # each cut in half (no summary, a chunk cut short).
            if [ ! -f "$dir/quintic.mcap" ]; then
                cargo run --quiet --release -- run configs/planar2r_quintic_computed_torque.toml \
                    --clock lockstep --duration 0.02 --out "$dir/quintic.mcap" >/dev/null
                cargo run --quiet --release -- run configs/planar2r_circle_computed_torque.toml \
                    --clock lockstep --duration 0.02 --out "$dir/circle.mcap" >/dev/null
                rm -f "$dir"/*.hgrm
                for f in quintic circle; do
                    head -c "$(($(stat -c %s "$dir/$f.mcap") / 2))" "$dir/$f.mcap" >"$dir/$f-cut.mcap"
                done
            fi
            ;;
    esac
    if [ -d "tests/data/fuzz/$target" ]; then
        find "tests/data/fuzz/$target" -type f -exec cp -f {} "$dir"/ \;
    fi
}

for t in "${TARGETS[@]}"; do
    seed "$t"
    echo "== $t: ${seconds} s"
    max_len=16384
    [ "$t" = mcap_reader ] && max_len=131072 # the seed logs are 10-20 KiB
    cargo +nightly fuzz run -s "$sanitizer" "$t" "fuzz/corpus/$t" -- \
        -max_total_time="$seconds" -timeout=10 -rss_limit_mb=2048 -max_len="$max_len" \
        -dict="fuzz/dict/$t.dict" -print_final_stats=1
done
