#!/usr/bin/env bash
# The Python side of the external-controller tests (tests/external_client.rs):
# a virtual environment in tools/.venv-client with the Python client
# (`pip install ./python`), Pinocchio (`pin`, the examples' dynamics) and
# pytest (python/tests/, run by tools/test.sh).
# Created once and kept (like tools/.venv-mcap); the client package is
# reinstalled every time, so it is always this checkout's. Any failure (no
# python3, no network for the first install, a missing package) fails.
# Prints the venv's interpreter.
set -euo pipefail
cd "$(dirname "$0")/.."
venv=tools/.venv-client
if [ ! -x "$venv/bin/python" ]; then
    echo "creating $venv (iceoryx2 0.10, numpy, pin, pytest) ..." >&2
    python3 -m venv "$venv"
fi
pip=("$venv/bin/python" -m pip install -q --disable-pip-version-check)
# The same bound as python/pyproject.toml's (the 0.10 wire layout).
"${pip[@]}" "iceoryx2>=0.10,<0.11" numpy pin pytest >&2
"${pip[@]}" --force-reinstall --no-deps ./python >&2
"$venv/bin/python" -c "import torqueloop_client, pinocchio, numpy, iceoryx2, pytest" >&2
echo "$PWD/$venv/bin/python"
