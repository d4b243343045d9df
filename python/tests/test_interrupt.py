"""SIGINT/SIGTERM while the client blocks in iceoryx2's listener wait.

The bindings raise `ListenerWaitError('InterruptSignal')` when a signal
interrupts the wait, before Python runs its handler (docs/PROTOCOL.md §4.5,
issue 23 item 10): the client must take it as the signal (send STOP, end
the iteration), not crash. A stand-in plant made here (the four services of
docs/PROTOCOL.md §2, created with its settings) publishes one state, so
no torqueloop binary is needed."""

import ctypes
import os
import signal
import threading
from pathlib import Path

import iceoryx2 as iox
import pytest

from torqueloop_client import (
    PROTOCOL_VERSION,
    Client,
    CommandFlags,
    CommandSlot,
    StateSlot,
    experiment_hash,
)
from torqueloop_client.client import ipc_config, ipc_root
from torqueloop_client.messages import COMMAND_SLOTS

PERIOD_NS = 10_000_000  # the client gives a silent plant 200 periods: 2 s


class StandInPlant:
    """The plant's side of docs/PROTOCOL.md §2 (services, settings) with one
    published state, and a reader of the command entries."""

    def __init__(self, name: str):
        iox.set_log_level_from_env_or(iox.LogLevel.Error)
        self.node = (
            iox.NodeBuilder.new()
            .config(ipc_config())
            .signal_handling_mode(iox.SignalHandlingMode.Disabled)
            .create(iox.ServiceType.Ipc)
        )
        # A run of its own (§2: torqueloop/<exp>/<run>/…) and its run file
        # (PID and nonce), as a plant writes them, so the client finds it.
        self.run = f"{os.getpid() & 0xFFFFFFFF:08x}{id(self) & 0xFFFFFFFF:08x}"
        self.run_file = Path(ipc_root()) / "runs" / f"{name}.{self.run}"
        self.run_file.parent.mkdir(mode=0o700, exist_ok=True)
        self.run_file.write_text(f"pid {os.getpid()}\nnonce {'5a' * 16}\n")

        def svc(suffix):
            return self.node.service_builder(
                iox.ServiceName.new(f"torqueloop/{name}/{self.run}/{suffix}")
            )

        def event(suffix):
            return (
                svc(suffix).event().max_notifiers(8).max_listeners(8).max_nodes(16)
                .event_id_max_value(7).disable_notifier_created_event()
                .notifier_dropped_event(iox.EventId.new(2))
                .notifier_dead_event(iox.EventId.new(3)).create()
            )

        key = ctypes.c_uint32
        self.state = (
            svc("state").blackboard_creator(key).max_readers(8).max_nodes(16)
            .add(key(0), StateSlot()).create()
        )
        cmd = svc("command").blackboard_creator(key).max_readers(8).max_nodes(16)
        for k in range(COMMAND_SLOTS):
            cmd = cmd.add(key(k), CommandSlot())
        self.command = cmd.create()
        self.state_event = event("state_event")
        self.command_event = event("command_event")
        self.writer = self.state.writer_builder().create()
        self.entry = self.writer.entry(key(0), StateSlot)
        self.notifier = (
            self.state_event.notifier_builder().default_event_id(iox.EventId.new(1)).create()
        )
        self.commands = self.command.reader_builder().create()
        self.name = name

    def publish_state(self, seq: int):
        slot = StateSlot()
        slot.generation.epoch, slot.generation.count = 1, seq + 1
        m = slot.msg
        m.seq, m.dof, m.period_ns = seq, 2, PERIOD_NS
        m.protocol_version, m.experiment_hash = PROTOCOL_VERSION, experiment_hash(self.name)
        self.entry.update_with_copy(slot)
        self.notifier.notify()

    def command_flags(self, key: int) -> int:
        entry = self.commands.entry(ctypes.c_uint32(key), CommandSlot)
        return entry.get().decode_as(CommandSlot).msg.flags


@pytest.fixture
def plant(request):
    p = StandInPlant(f"py{os.getpid()}_{request.node.name[:30]}")
    yield p
    p.run_file.unlink(missing_ok=True)


def attach(plant) -> Client:
    c = Client(plant.name, dof=2, log=False, attach_timeout=5.0)
    plant.publish_state(0)
    return c


def run_until_end(client: Client) -> list:
    seqs = []
    for s in client.states():
        seqs.append(s.seq)
        client.answer([0.0, 0.0])
    return seqs


class InterruptingListener:
    """A listener whose waits are interrupted as iceoryx2's are: the signal
    is raised (Python's handler pending) and the wait fails with
    ListenerWaitError('InterruptSignal')."""

    def __init__(self, signals):
        self.signals = list(signals)
        self.waits = 0

    def timed_wait(self, _timeout):
        self.waits += 1
        if self.signals:
            os.kill(os.getpid(), self.signals.pop(0))
            raise iox.ListenerWaitError("InterruptSignal")
        return []


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_an_interrupted_wait_is_the_signal_stop_is_sent_and_the_iteration_ends(plant, sig):
    client = attach(plant)
    with client:
        real = client._listener
        fake = InterruptingListener([sig])
        # The state is taken, then the client waits for the next one.
        seqs = []
        for s in client.states():
            seqs.append(s.seq)
            client.answer([0.0, 0.0])
            client._listener = fake
        client._listener = real
        assert seqs == [0]
        assert client.interrupted
        assert fake.waits == 1
        assert plant.command_flags(client.command_entry) & CommandFlags.STOP


def test_another_signal_only_interrupts_the_wait(plant):
    seen = []
    old = signal.signal(signal.SIGUSR1, lambda s, f: seen.append(s))
    try:
        client = attach(plant)
        with client:
            fake = InterruptingListener([signal.SIGUSR1, signal.SIGUSR1, signal.SIGINT])
            for _ in client.states():
                client.answer([0.0, 0.0])
                client._listener = fake
            assert seen == [signal.SIGUSR1, signal.SIGUSR1]
            assert fake.waits == 3, "the wait went on after SIGUSR1"
            assert client.interrupted
    finally:
        signal.signal(signal.SIGUSR1, old)


def test_a_real_sigint_during_the_blocking_wait_sends_stop(plant):
    client = attach(plant)
    with client:
        timer = threading.Timer(0.3, os.kill, (os.getpid(), signal.SIGINT))
        timer.start()
        seqs = run_until_end(client)
        timer.join()
        assert seqs == [0]
        assert client.interrupted
        assert plant.command_flags(client.command_entry) & CommandFlags.STOP


def test_close_restores_the_previous_handlers(plant):
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    client = attach(plant)
    assert signal.getsignal(signal.SIGINT) == client._on_stop_signal
    client.close()
    assert {s: signal.getsignal(s) for s in before} == before
