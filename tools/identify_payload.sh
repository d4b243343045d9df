#!/usr/bin/env bash
# The identification chain of issue 15, end to end with the real binary:
#
#   1. run configs/panda_payload_excitation.toml (the Panda with an unknown
#      2 kg payload on a Fourier excitation, lockstep) and record it;
#   2. torqueloop identify LOG --payload-of panda_link8 --out FILE: the 10
#      parameters of the flange body by least squares, minus the link's own,
#      written as a [plant.payload] section;
#   3. run configs/panda_payload_identified.toml, whose controller model
#      carries that file's payload ([controller_model] payload_file), next
#      to panda_payload_mismatch.toml (payload unknown) and
#      panda_joint_ct_exact.toml (payload known exactly), and print their
#      joint tracking errors.
#
#   tools/identify_payload.sh [OUT_FILE]
#
# OUT_FILE defaults to configs/identified/panda_payload.toml, the file the
# shipped experiment reads (so this regenerates it). Environment:
# TORQUELOOP (binary; default: build target/release/torqueloop), OUT
# (directory for the logs; default a temporary one).
set -euo pipefail
cd "$(dirname "$0")/.."

PAYLOAD=${1:-configs/identified/panda_payload.toml}
OUT=${OUT:-$(mktemp -d /tmp/torqueloop-identify.XXXXXX)}
mkdir -p "$OUT"
if [[ -z "${TORQUELOOP:-}" ]]; then
    cargo build --release --quiet
    TORQUELOOP=target/release/torqueloop
fi

echo "== 1. excitation run -> $OUT/excitation.mcap"
"$TORQUELOOP" run configs/panda_payload_excitation.toml --clock lockstep \
    --out "$OUT/excitation.mcap" --force
echo "== 2. identify -> $PAYLOAD"
"$TORQUELOOP" identify "$OUT/excitation.mcap" --payload-of panda_link8 \
    --out "$PAYLOAD"
if [[ "$PAYLOAD" != configs/identified/panda_payload.toml ]]; then
    echo "(configs/panda_payload_identified.toml reads configs/identified/panda_payload.toml," \
        "not $PAYLOAD: step 3 uses the shipped file)"
fi
echo "== 3. computed torque with the identified payload, the unknown one, the exact one"
for exp in panda_payload_identified panda_payload_mismatch panda_joint_ct_exact; do
    "$TORQUELOOP" run "configs/$exp.toml" --clock lockstep --out "$OUT/$exp.mcap" --force >/dev/null
    "$TORQUELOOP" analyze "$OUT/$exp.mcap" --json |
        python3 -c 'import json, sys
r = json.load(sys.stdin)
err = " ".join("%.2e" % x for x in r["joint_max_error_rad"])
print("%-28s joint max error [rad]: %s" % (r["experiment"], err))'
done
echo "logs in $OUT"
