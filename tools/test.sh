#!/usr/bin/env bash
# The project's test command (README "Tests"): builds and runs every test.
set -euo pipefail
cd "$(dirname "$0")/.."
command -v cargo >/dev/null || { echo "cargo not found: install Rust (https://rustup.rs) first" >&2; exit 1; }
cargo test --locked --all-targets
