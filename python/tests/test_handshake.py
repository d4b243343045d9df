"""The client's handshake checks, its state views and the experiment file
reader, without a plant."""

import numpy as np
import pytest

from conftest import CONFIGS
from torqueloop_client import (
    PROTOCOL_VERSION,
    Handshake,
    Refused,
    State,
    StateFlags,
    StateMsg,
    check_handshake,
    experiment_hash,
    experiment_of,
)

EXP = "planar2r_pd_gravity"


def plant(**kw) -> Handshake:
    h = dict(
        protocol_version=PROTOCOL_VERSION,
        experiment_hash=experiment_hash(EXP),
        period_ns=1_000_000,
        dof=2,
        model_fingerprint=0x1234,
    )
    h.update(kw)
    return Handshake(**h)


def check(h, **kw):
    args = dict(experiment=EXP, protocol_version=PROTOCOL_VERSION, dof=2,
                expected_hash=experiment_hash(EXP))
    args.update(kw)
    check_handshake(h, **args)


def test_the_own_experiment_passes():
    check(plant())
    check(plant(), before=plant())
    # Unset expectations are not checked.
    check(plant(dof=7, experiment_hash=1), dof=None, expected_hash=None)


def test_another_protocol_version_is_refused_naming_both_sides():
    with pytest.raises(Refused, match=(
        f'refusing the plant of experiment "{EXP}": it speaks torqueloop protocol '
        f"version {PROTOCOL_VERSION + 1}, this client version {PROTOCOL_VERSION}"
    )):
        check(plant(protocol_version=PROTOCOL_VERSION + 1))
    # Also mid-run, and by a client of another version.
    with pytest.raises(Refused, match="this client version 1"):
        check(plant(), before=plant(), protocol_version=1)


def test_another_dof_is_refused():
    with pytest.raises(Refused, match=f'"{EXP}": it has 2 DOF, this controller 3'):
        check(plant(), dof=3)


def test_another_experiment_is_refused_with_both_hashes():
    other = experiment_hash("another")
    with pytest.raises(Refused) as e:
        check(plant(experiment_hash=other))
    assert f"torqueloop/{EXP}/state: it runs experiment #{other:016x}" in str(e.value)
    assert f"(#{experiment_hash(EXP):016x})" in str(e.value)


@pytest.mark.parametrize("field, value", [
    ("period_ns", 500_000), ("model_fingerprint", 0x4321), ("experiment_hash", 5), ("dof", 3),
])
def test_a_handshake_that_changes_mid_run_is_refused(field, value):
    with pytest.raises(Refused, match="its handshake changed mid-run") as e:
        check(plant(**{field: value}), before=plant())
    assert "before: protocol version" in str(e.value)


def test_handshake_of_reads_the_state_and_describes_it():
    msg = StateMsg()
    msg.protocol_version, msg.dof, msg.period_ns = PROTOCOL_VERSION, 2, 1_000_000
    msg.experiment_hash, msg.model_fingerprint = experiment_hash(EXP), 0x1234
    h = Handshake.of(msg)
    assert h == plant()
    assert h.describe() == (
        f"protocol version {PROTOCOL_VERSION}, experiment #{experiment_hash(EXP):016x}, "
        "1000 Hz (period 1000000 ns), 2 DOF, model fingerprint 0000000000001234"
    )


def test_a_state_views_the_buffer_and_its_flags():
    msg = StateMsg()
    s = State(msg, 2)
    msg.q[0], msg.qd[1], msg.seq, msg.t_plant = 0.5, -2.0, 9, 0.009
    assert s.q.shape == (2,) and s.q[0] == 0.5 and s.qd[1] == -2.0
    assert (s.seq, s.t) == (9, 0.009)
    assert s.wrench is None and not s.is_final and not s.in_safe_mode
    msg.flags = StateFlags.WRENCH_VALID | StateFlags.FINAL | StateFlags.SAFE_MODE
    msg.wrench[2] = 10.0
    assert s.wrench is not None and s.wrench[2] == 10.0
    assert s.is_final and s.in_safe_mode
    np.testing.assert_array_equal(s.tau_applied, [0.0, 0.0])


def test_experiment_of_resolves_the_robot_and_its_urdf():
    e = experiment_of(str(CONFIGS / "planar2r_pd_gravity.toml"))
    assert e["name"] == EXP
    assert e["rate_hz"] == 1000.0
    assert e["q0"] == [0.0, 1.0]
    assert e["robot"] == str((CONFIGS / "robots" / "planar2r.toml").resolve())
    assert e["urdf"].endswith(".urdf")
    assert __import__("os").path.exists(e["urdf"])
    assert e["controller"]["law"] == "pd_gravity"
    assert e["trajectory"]["joint"]["type"] == "hold"
    assert len(e["gravity"]) == 3
