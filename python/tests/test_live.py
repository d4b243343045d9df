"""One live attach to a real torqueloop plant (the binary in TORQUELOOP_BIN;
tools/test.sh sets it): the handshake, answers, and a SIGTERM during the
blocking wait that ends the run with STOP. Without the binary the test
fails under CI=true and is skipped loudly elsewhere."""

import os
import re
import signal
import subprocess
import threading

from conftest import experiment_copy, unavailable
from torqueloop_client import PROTOCOL_VERSION, Client, experiment_hash

# Misses on a loaded machine must not end the run in safe mode.
NO_WATCHDOG = "\n[safety]\nwatchdog_ticks = 4000000000\n"


def test_live_attach_answers_and_a_signal_in_the_wait_stops_the_plant(tmp_path):
    exe = os.environ.get("TORQUELOOP_BIN", "")
    if not exe or not os.access(exe, os.X_OK):
        unavailable(f"TORQUELOOP_BIN={exe!r} is not an executable torqueloop binary")
    cfg, name = experiment_copy(tmp_path, "planar2r_pd_gravity.toml", "live", NO_WATCHDOG)
    plant = subprocess.Popen(
        [exe, "plant", "--config", str(cfg), "--clock", "realtime", "--duration", "30",
         "--attach-timeout", "20"],
        cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    timer = None
    try:
        with Client.from_config(str(cfg), dof=2, attach_timeout=20.0) as client:
            last = None
            for s in client.states():
                last = s.seq
                client.answer([100.0 * (0.5 - s.q[i]) - 7.0 * s.qd[i] for i in range(2)])
                if s.seq >= 300 and timer is None:
                    # Sent from another thread while the loop blocks in the
                    # listener's wait for the next state (most of a 1 ms tick).
                    timer = threading.Timer(0.02, os.kill, (os.getpid(), signal.SIGTERM))
                    timer.start()
            assert client.interrupted, "the SIGTERM ended the iteration"
            h = client.handshake
            assert (h.protocol_version, h.dof, h.period_ns) == (PROTOCOL_VERSION, 2, 1_000_000)
            assert h.experiment_hash == experiment_hash(name)
            # Answered (not every state: a loaded machine may skip some).
            assert client.ticks > 0 and last >= 300
        out, err = plant.communicate(timeout=15)
    finally:
        if timer is not None:
            timer.join()
        if plant.poll() is None:
            plant.kill()
            plant.wait()
    assert plant.returncode == 0, f"plant exit {plant.returncode}\n{out}\n{err}"
    m = re.search(r"plant: (\d+) ticks .*, interrupted", out)
    assert m, f"the plant did not report an interrupted run:\n{out}\n{err}"
    # The STOP ended a 30 s run early.
    assert 300 < int(m.group(1)) < 25_000, out
