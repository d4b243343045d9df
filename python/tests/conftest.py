"""Shared helpers of the client's pytest suite (run by tools/test.sh in the
venv of tools/client_venv.sh: `python -m pytest python/tests`)."""

import os
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
PROTOCOL_DOC = REPO / "docs" / "PROTOCOL.md"
CONFIGS = REPO / "configs"


def in_ci() -> bool:
    return os.environ.get("CI", "").lower() in ("1", "true", "yes")


def unavailable(why: str):
    """A test that needs something this machine lacks: under CI=true that
    fails; elsewhere it is skipped, and said loudly on stderr."""
    if in_ci():
        pytest.fail(f"CI=true: {why}")
    print(f"\n*** SKIPPING: {why} ***", file=sys.stderr)
    pytest.skip(why)


def experiment_copy(tmp_path: Path, config: str, tag: str, extra: str = "") -> tuple[Path, str]:
    """configs/`config` under a name of its own (the PID in it, so two test
    runs never meet in shared memory), the robot path made absolute, plus
    `extra` TOML. Returns (path, experiment name)."""
    name = f"py{os.getpid()}_{tag}"
    out = []
    for line in (CONFIGS / config).read_text().splitlines():
        if line.startswith("name = "):
            line = f'name = "{name}"'
        elif line.startswith("robot = "):
            line = line.replace('"robots/', f'"{CONFIGS / "robots"}/')
        out.append(line)
    path = tmp_path / f"{tag}.toml"
    path.write_text("\n".join(out) + "\n" + extra)
    return path, name
