#!/usr/bin/env bash
# The project's test command (README "Tests"): builds and runs every test
# (unit, integration, multi-process; the Python client's venv first, see
# tools/client_venv.sh), runs each benchmark once as a test,
# then reads a freshly recorded log with the standard Python MCAP/ROS 2
# readers (tools/mcap_counts.py, which installs them into its own venv).
set -euo pipefail
cd "$(dirname "$0")/.."
# The Python client for tests/external_client.rs (a failure here fails CI).
TORQUELOOP_CLIENT_PYTHON="$(tools/client_venv.sh)"
export TORQUELOOP_CLIENT_PYTHON
# The live-view tests' Foxglove client (tests/live.rs): its venv first.
python3 tools/live_client.py --setup
# tests/external_client.rs runs the example client as a program: `cargo
# test` builds examples only as test harnesses.
cargo build --locked --examples
cargo test --locked --all-targets
if command -v python3 >/dev/null; then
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
else
    echo "python3 not found: skipping the Python MCAP reader check"
fi
