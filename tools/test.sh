#!/usr/bin/env bash
# The project's test command (README "Tests"): builds and runs every test
# (unit, integration, multi-process; the Python client's venv first, see
# tools/client_venv.sh), runs each benchmark once as a test, runs the Python
# client's own tests (python/tests, pytest, one live attach to the binary
# built here), then reads a freshly recorded log with the standard Python
# MCAP/ROS 2 readers (tools/mcap_counts.py, which installs them into its own
# venv).
#
# Without python3 this fails under CI=true; elsewhere it says loudly what it
# skips (the Rust tests that need the Python client then fail on their own).
set -euo pipefail
cd "$(dirname "$0")/.."
in_ci() { case "${CI:-}" in true | TRUE | True | 1 | yes) return 0 ;; *) return 1 ;; esac; }
have_python=1
if ! command -v python3 >/dev/null; then
    if in_ci; then
        echo "tools/test.sh: python3 not found; CI=true needs it (the Python client, its tests, the live-view client, the MCAP reader check)" >&2
        exit 1
    fi
    have_python=0
    echo "*** tools/test.sh: python3 not found: SKIPPING the Python client's venv and tests (python/tests), the live-view client and the Python MCAP reader check; tests/external_client.rs and tests/live.rs fail without them ***" >&2
fi
if [ "$have_python" = 1 ]; then
    # The Python client for tests/external_client.rs (a failure here fails CI).
    TORQUELOOP_CLIENT_PYTHON="$(tools/client_venv.sh)"
    export TORQUELOOP_CLIENT_PYTHON
    # The live-view tests' Foxglove client (tests/live.rs): its venv first.
    python3 tools/live_client.py --setup
fi
# tests/external_client.rs runs the example client as a program: `cargo
# test` builds examples only as test harnesses. The binary is for pytest.
cargo build --locked --bins --examples
cargo test --locked --all-targets
if [ "$have_python" = 0 ]; then
    echo "*** tools/test.sh: python3 not found: the Python checks were SKIPPED ***" >&2
    exit 0
fi
# The Python client's own tests; pytest exits 5 when it collected nothing,
# which is a failure here, not a pass.
target_dir="${CARGO_TARGET_DIR:-target}"
case "$target_dir" in /*) ;; *) target_dir="$PWD/$target_dir" ;; esac
rc=0
TORQUELOOP_BIN="$target_dir/debug/torqueloop" \
    "$TORQUELOOP_CLIENT_PYTHON" -m pytest python/tests -q -rs || rc=$?
if [ "$rc" = 5 ]; then
    echo "tools/test.sh: pytest collected no tests in python/tests" >&2
    exit 1
elif [ "$rc" != 0 ]; then
    exit "$rc"
fi
log="$(mktemp -d)/python-check.mcap"
cargo run --locked --quiet -- run configs/planar2r_quintic_computed_torque.toml \
    --clock lockstep --duration 0.5 --out "$log" >/dev/null
python3 tools/mcap_counts.py "$log"
rm -rf "$(dirname "$log")"
# The panels' topics (a Cartesian reference with a contact plane) decode
# with the same readers.
log="$(mktemp -d)/python-view.mcap"
cargo run --locked --quiet -- run configs/panda_impedance_wall.toml \
    --clock lockstep --duration 0.5 --out "$log" >/dev/null
python3 tools/mcap_counts.py "$log" --require /controller/tracking_error \
    --require /reference/ee_error --require /robot/effort_limits \
    --require /scene/markers --require /tf --require /robot_description
rm -rf "$(dirname "$log")"
# The shipped Foxglove layouts against the panel types of the Foxglove
# SDK's `foxglove.layouts` (misspelled or misplaced settings).
python3 tools/foxglove/check_layouts.py
