#!/usr/bin/env bash
# The stiffness × rate sweep of the sampled contact (issue 14): a 1 kg body
# resting on an undamped plane, perturbed by 1e-4 of its static
# penetration, integrated 5000 steps with RK4 and semi-implicit Euler at
# 500 Hz … 5 kHz for k = 10^3.1 … 10^9.1 N/m. Prints, per point, ω·h, the
# growth per step ρ of the stated criterion (sim::contact_step_growth) and
# whether the simulation blew up; the test asserts that they agree wherever
# the criterion is decided (ρ ≤ 1, or ρ^5000 > 10³).
#
#   tools/contact_sweep.sh            # debug profile (as CI builds it)
#   tools/contact_sweep.sh --release
set -euo pipefail
cd "$(dirname "$0")/.."
exec cargo test "$@" --test contact sweep_of_stiffness_and_rate -- --nocapture --test-threads 1
