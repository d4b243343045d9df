#!/usr/bin/env bash
# The project's test command (README "Tests"): builds and runs every test
# (unit, integration, multi-process) and runs each benchmark once as a test.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo test --locked --all-targets
