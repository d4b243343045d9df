"""The Python client of the torqueloop wire protocol (docs/PROTOCOL.md).

    from torqueloop_client import Client
    with Client.from_config("configs/planar2r_pd_gravity.toml") as client:
        for state in client.states():
            client.answer(tau_of(state.q, state.qd))

`states()` yields each new state once (repeats skipped), with numpy views
`q`, `qd`, `tau_applied` that stay valid until the next state. `answer()`
writes the command answering it (`answers_seq`, `dof`, protocol version
set). The iteration ends after the final state; it raises `Refused` for a
plant of another protocol version, DOF or experiment, and `PlantLost` when
the plant died, exited or fell silent. SIGINT/SIGTERM send the plant a STOP
request and end the iteration (`client.interrupted` is then True); the
client installs handlers for both while it is open (in the main thread) and
restores the previous ones in `close()`.

A signal that arrives while the client blocks in iceoryx2's listener wait
interrupts the wait: the bindings raise `ListenerWaitError('InterruptSignal')`
before Python runs its signal handler. The client catches it, lets the
handler run, and treats it as the signal (STOP, end of the iteration) — so a
Ctrl-C never surfaces as an iceoryx2 error.

Only public API of the iceoryx2 bindings is used (`EntryHandle.get()`,
`EntryHandleMut.update_with_copy()`); they cost 1.3–1.5 µs per read and
0.3–0.45 µs per write more than the private calls behind them (measured
2026-12-22, docs/PERFORMANCE.md "External controllers"), a small part of a
Python tick (≈ 85 µs round trip), and they keep working across the 0.10.x
releases that the package allows.
"""

import ctypes
import json
import os
import signal
import struct
import threading
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Optional

import iceoryx2 as iox
import numpy as np

from .messages import (
    COMMAND_SLOTS,
    LOG_BATCH,
    ControllerBatch,
    PROTOCOL_VERSION,
    CommandFlags,
    CommandSlot,
    StateFlags,
    StateSlot,
    experiment_hash,
)

EVENT_DATA = 1
EVENT_PEER_LEFT = 2
EVENT_PEER_DEAD = 3
# A plant silent for this many periods (at least 0.5 s) is lost, as for the
# built-in controller.
PLANT_SILENCE_PERIODS = 200
PLANT_SILENCE_MIN_NS = 500_000_000
_BATCH_HEADER = ControllerBatch.records.offset
_RECORD_SIZE = 624  # ctypes.sizeof(ControllerRecord), asserted in messages.py
_RECORD_CMD = 8
# log_seq; then after the command: t_state_pub_ns, t_done_ns, manipulability,
# state_flags, reserved (ControllerRecord, little-endian like the machine).
_RECORD_HEAD = struct.Struct("<Q")
_RECORD_TAIL = struct.Struct("<QQdII")
_NAN = float("nan")
_COMMAND_MSG_SIZE = 384
# A run's nonce reaches its processes in this environment variable (32 hex
# digits) or the plant's run file (docs/PROTOCOL.md §2).
NONCE_ENV = "TORQUELOOP_RUN_NONCE"


def ipc_root() -> str:
    """The iceoryx2 root directory of this user's runs, as the Rust side
    computes it (src/ipc/user.rs): $TORQUELOOP_IPC_ROOT, else
    $XDG_RUNTIME_DIR/torqueloop, else /tmp/torqueloop-<uid>."""
    root = os.environ.get("TORQUELOOP_IPC_ROOT")
    if root:
        return root
    xdg = os.environ.get("XDG_RUNTIME_DIR")
    if xdg and os.path.isabs(xdg):
        return os.path.join(xdg, "torqueloop")
    return f"/tmp/torqueloop-{os.geteuid()}"


def ipc_prefix() -> str:
    """The /dev/shm name prefix of this user's runs: tl<uid>_."""
    return f"tl{os.geteuid()}_"


def ipc_config() -> "iox.config.Config":
    """iceoryx2's configuration with this user's private root (created 0700;
    one that is a symlink, not a directory, another user's or accessible to
    group or others is refused, as the Rust side refuses it) and prefix."""
    import stat

    root = ipc_root()
    try:
        os.mkdir(root, 0o700)
    except FileExistsError:
        pass
    st = os.lstat(root)
    why = None
    if stat.S_ISLNK(st.st_mode):
        why = "it is a symbolic link (not followed)"
    elif not stat.S_ISDIR(st.st_mode):
        why = "it is not a directory"
    elif st.st_uid != os.geteuid():
        why = f"it belongs to user {st.st_uid}, not to this user ({os.geteuid()})"
    elif st.st_mode & 0o077:
        why = f"its mode is {stat.S_IMODE(st.st_mode):04o}: group or others have access (must be 0700)"
    if why:
        raise Refused(f"{root}: refusing to use it for iceoryx2's shared state: {why}")
    cfg = iox.config.default()
    g = cfg.global_cfg
    g.root_path = iox.Path.new(root.rstrip("/") + "/")
    g.prefix = iox.FileName.new(ipc_prefix())
    return cfg


def secure_global_mgmt():
    """iceoryx2 creates its global management segment 0666: check that
    ours belongs to this user and make it 0600 (as src/ipc/user.rs does)."""
    prefix = ipc_prefix()
    try:
        names = os.listdir("/dev/shm")
    except OSError:
        return
    for n in names:
        if not (n.startswith(prefix) and n.endswith(".global_mgmt")):
            continue
        path = os.path.join("/dev/shm", n)
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC)
        try:
            st = os.fstat(fd)
            if st.st_uid != os.geteuid():
                raise Refused(
                    f"{path}: refusing to use it for iceoryx2's shared state: it belongs to "
                    f"user {st.st_uid}, not to this user ({os.geteuid()}); remove it"
                )
            if st.st_mode & 0o077:
                os.fchmod(fd, 0o600)
        finally:
            os.close(fd)


def _run_file(experiment: str, run: str) -> Path:
    return Path(ipc_root()) / "runs" / f"{experiment}.{run}"


def read_run_file(experiment: str, run: str) -> dict:
    """The plant's run file: {"pid": int, "nonce": 32 hex digits}."""
    out = {}
    for line in _run_file(experiment, run).read_text().splitlines():
        k, _, v = line.partition(" ")
        out[k] = v.strip()
    return {"pid": int(out["pid"]), "nonce": _nonce(out["nonce"])}


def _nonce(text: str) -> str:
    """A nonce as 32 hex digits (ValueError otherwise)."""
    t = text.strip().lower()
    if len(t) != 32 or int(t, 16) == 0:
        raise ValueError("a nonce is 32 hex digits, not all zero")
    return t


def runs_of(experiment: str, config=None) -> list:
    """The run ids (16 hex digits) of `experiment` whose services exist."""
    cfg = config if config is not None else ipc_config()
    prefix = f"torqueloop/{experiment}/"
    runs = set()
    for details in iox.Service.list(cfg, iox.ServiceType.Ipc):
        name = details.name().to_string()
        if name.startswith(prefix) and name.endswith("/state"):
            run = name[len(prefix):-len("/state")]
            if len(run) == 16 and all(c in "0123456789abcdef" for c in run):
                runs.add(run)
    return sorted(runs)


# How often a waiting client looks for a dead or departed plant.
PLANT_CHECK_NS = 20_000_000
_STATE_SLOT_SIZE = ctypes.sizeof(StateSlot)
# The signals that end a run (STOP), as for the Rust client.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def _q(name: str) -> str:
    """A name quoted as the Rust side quotes it ("name")."""
    return json.dumps(name)


def _now_ns() -> int:
    return time.clock_gettime_ns(time.CLOCK_MONOTONIC)


class ClientError(Exception):
    """Anything that ends a client's run early."""


class Refused(ClientError):
    """The plant runs another protocol version, DOF or experiment, or
    another controller is attached already."""


class PlantLost(ClientError):
    """The plant died, exited without its final state, fell silent, or
    never came."""


def _variant(err: Exception) -> str:
    """The variant of an iceoryx2 error: the bindings raise e.g.
    `WriterCreateError('ExceedsMaxSupportedWriters')`."""
    return err.args[0] if err.args and isinstance(err.args[0], str) else ""


def _run_pending_signal_handlers():
    """Nothing, as a Python-level call: CPython runs the Python handlers of
    signals that arrived meanwhile when a Python function is entered (an
    interrupted iceoryx2 wait returns before they have run)."""


@dataclass(frozen=True)
class Handshake:
    protocol_version: int
    experiment_hash: int
    period_ns: int
    dof: int
    model_fingerprint: int

    @staticmethod
    def of(msg) -> "Handshake":
        return Handshake(
            msg.protocol_version,
            msg.experiment_hash,
            msg.period_ns,
            msg.dof,
            msg.model_fingerprint,
        )

    def describe(self) -> str:
        hz = 1e9 / self.period_ns if self.period_ns else 0.0
        return (
            f"protocol version {self.protocol_version}, experiment #{self.experiment_hash:016x}, "
            f"{hz:g} Hz (period {self.period_ns} ns), {self.dof} DOF, "
            f"model fingerprint {self.model_fingerprint:016x}"
        )


def check_handshake(
    h: Handshake,
    *,
    experiment: str,
    protocol_version: int,
    before: Optional[Handshake] = None,
    dof: Optional[int] = None,
    expected_hash: Optional[int] = None,
):
    """The client's side of the handshake (docs/PROTOCOL.md §4.6): raise
    `Refused`, naming both sides, for a plant of another protocol version;
    on the first state (`before` None) for another DOF than `dof` or another
    experiment hash than `expected_hash` (None: not checked); later for any
    change from `before`."""
    if h.protocol_version != protocol_version:
        raise Refused(
            f"refusing the plant of experiment {_q(experiment)}: it speaks torqueloop protocol "
            f"version {h.protocol_version}, this client version {protocol_version}"
        )
    if before is None:
        if dof is not None and h.dof != dof:
            raise Refused(
                f"refusing the plant of experiment {_q(experiment)}: it has {h.dof} DOF, "
                f"this controller {dof}"
            )
        if expected_hash is not None and h.experiment_hash != expected_hash:
            raise Refused(
                f"refusing the plant on torqueloop/{experiment}/state: it runs experiment "
                f"#{h.experiment_hash:016x}, not {_q(experiment)} (#{expected_hash:016x})"
            )
    elif h != before:
        raise Refused(
            f"refusing the plant of experiment {_q(experiment)}: its handshake changed mid-run.\n"
            f"  now:    {h.describe()}\n  before: {before.describe()}"
        )


class State:
    """The state being answered: numpy views into the client's buffer
    (valid until the next state)."""

    __slots__ = ("_msg", "q", "qd", "tau_applied", "_wrench")

    def __init__(self, msg, dof: int):
        self._msg = msg
        self.q = np.ctypeslib.as_array(msg.q)[:dof]
        self.qd = np.ctypeslib.as_array(msg.qd)[:dof]
        self.tau_applied = np.ctypeslib.as_array(msg.tau_applied)[:dof]
        self._wrench = np.ctypeslib.as_array(msg.wrench)

    @property
    def wrench(self):
        """The force/torque sensor's reading [F; M] (N, N m, sensor axes),
        or None when the experiment has no [sensor] (StateFlags.WRENCH_VALID)."""
        return self._wrench if self._msg.flags & StateFlags.WRENCH_VALID else None

    @property
    def seq(self) -> int:
        return self._msg.seq

    @property
    def t(self) -> float:
        return self._msg.t_plant

    @property
    def flags(self) -> int:
        return self._msg.flags

    @property
    def in_safe_mode(self) -> bool:
        return bool(self._msg.flags & StateFlags.SAFE_MODE)

    @property
    def is_final(self) -> bool:
        return bool(self._msg.flags & StateFlags.FINAL)


def experiment_of(config: str) -> dict:
    """The parts of an experiment file a client needs: name, rate, q0,
    the robot file and its URDF and gravity, the [controller] and
    [trajectory] tables (paths resolved as torqueloop does: the robot
    relative to the experiment file, the URDF relative to the robot file)."""
    path = Path(config)
    with open(path, "rb") as f:
        exp = tomllib.load(f)
    e = exp["experiment"]
    robot = (path.parent / e["robot"]).resolve()
    if robot.suffix == ".toml":
        with open(robot, "rb") as f:
            r = tomllib.load(f)["robot"]
        urdf = (robot.parent / r["urdf"]).resolve()
        gravity = r.get("gravity", [0.0, 0.0, -9.81])
    else:
        urdf, gravity = robot, [0.0, 0.0, -9.81]
    return {
        "path": str(path),
        "name": e["name"],
        "rate_hz": float(e.get("rate_hz", 1000.0)),
        "q0": e.get("q0"),
        "robot": str(robot),
        "urdf": str(urdf),
        "gravity": gravity,
        "controller": exp.get("controller", {}),
        "trajectory": exp.get("trajectory", {}),
    }


class Client:
    """A controller attached to the plant of one experiment.

    experiment: the experiment's name. dof: the controller's joints (a plant
    with another DOF is refused). wait: "event" (block on the plant's
    state event) or "spin" (busy-wait: lowest latency, one core).
    core/priority: pin the process and run it at SCHED_FIFO. attach_timeout:
    seconds to wait for the plant's first state. log: send every answer to
    the recorder (if one runs), as the built-in controller does. protocol_version: the
    version this client speaks (another than PROTOCOL_VERSION only to test
    the refusals).
    """

    def __init__(
        self,
        experiment: str,
        *,
        dof: Optional[int] = None,
        wait: str = "event",
        core: Optional[int] = None,
        priority: Optional[int] = None,
        attach_timeout: float = 10.0,
        node_name: str = "py_client",
        check_experiment: bool = True,
        log: bool = True,
        protocol_version: int = PROTOCOL_VERSION,
        run_id: Optional[str] = None,
    ):
        if wait not in ("event", "spin"):
            raise ValueError(f"wait = {wait!r}: 'event' or 'spin'")
        self.experiment = experiment
        self.dof = dof
        self.interrupted = False
        self.ticks = 0
        self.handshake: Optional[Handshake] = None
        self.realtime_warnings = []
        self._spin = wait == "spin"
        self.protocol_version = protocol_version
        self._expected_hash = experiment_hash(experiment) if check_experiment else None
        self._attach_timeout_ns = int(attach_timeout * 1e9)
        self._stop_flag = False
        self._done = False
        self._pending: Optional[int] = None
        self._received_ns = 0
        self._old_handlers = {}
        iox.set_log_level_from_env_or(iox.LogLevel.Error)
        self._config = ipc_config()
        self._node = (
            iox.NodeBuilder.new()
            .name(iox.NodeName.new(node_name))
            .config(self._config)
            .signal_handling_mode(iox.SignalHandlingMode.Disabled)
            .create(iox.ServiceType.Ipc)
        )
        secure_global_mgmt()
        self._node.try_cleanup_dead_nodes()
        self.run_id = self._find_run(run_id, attach_timeout)
        self._open(attach_timeout)
        self._slot = StateSlot()
        self._slot_addr = ctypes.addressof(self._slot)
        self._last_gen = (0, 0)
        self._cmd = CommandSlot()
        self._cmd.generation.epoch = _now_ns()
        self._cmd.msg.protocol_version = protocol_version
        self._tau = np.ctypeslib.as_array(self._cmd.msg.tau)
        self._q_d = np.ctypeslib.as_array(self._cmd.msg.q_d)
        self._qd_d = np.ctypeslib.as_array(self._cmd.msg.qd_d)
        self._state: Optional[State] = None
        self._log_pub = self._open_log() if log else None
        self._batch = ControllerBatch()
        self._batch.epoch = _now_ns()
        # The run's nonce (32 hex digits: the two u64 of the header).
        self._batch.nonce[0] = int(self.nonce[:16], 16)
        self._batch.nonce[1] = int(self.nonce[16:], 16)
        self._batch_addr = ctypes.addressof(self._batch)
        self._batch_view = memoryview(self._batch).cast("B")
        self._cmd_msg_addr = ctypes.addressof(self._cmd.msg)
        self._log_seq = 0
        if threading.current_thread() is threading.main_thread():
            for sig in STOP_SIGNALS:
                self._old_handlers[sig] = signal.signal(sig, self._on_stop_signal)
        if core is not None or priority is not None:
            self._apply_realtime(core, priority)

    @classmethod
    def from_config(cls, config: str, **kw) -> "Client":
        """The client of the experiment file `config` (its name)."""
        return cls(experiment_of(config)["name"], **kw)

    # -- attaching ---------------------------------------------------------

    def _service(self, suffix: str) -> "iox.ServiceName":
        return iox.ServiceName.new(f"torqueloop/{self.experiment}/{self.run_id}/{suffix}")

    def _find_run(self, run_id: Optional[str], attach_timeout: float) -> str:
        """The run to attach to: `run_id`, or the one run of the experiment
        (waited for up to `attach_timeout`); several runs are refused,
        listing them. Also reads the run's nonce ($TORQUELOOP_RUN_NONCE, or
        the plant's run file) for the log batches."""
        if run_id is not None:
            run_id = run_id.lower().rjust(16, "0")
        give_up = time.monotonic() + attach_timeout
        while True:
            if run_id is None:
                runs = runs_of(self.experiment, self._config)
                if len(runs) > 1:
                    def pid(r):
                        try:
                            return str(read_run_file(self.experiment, r)["pid"])
                        except (OSError, KeyError, ValueError):
                            return "unknown"
                    listed = "; ".join(f"--run-id {r} (plant PID {pid(r)})" for r in runs)
                    raise Refused(
                        f"{len(runs)} runs of experiment {_q(self.experiment)} are running; "
                        f"pick one with run_id=: {listed}"
                    )
                chosen = runs[0] if runs else None
            else:
                chosen = run_id
            nonce = None
            if chosen is not None:
                env = os.environ.get(NONCE_ENV)
                if env:
                    nonce = _nonce(env)
                else:
                    try:
                        nonce = read_run_file(self.experiment, chosen)["nonce"]
                    except (OSError, KeyError, ValueError):
                        nonce = None
            if chosen is not None and nonce is not None:
                self.nonce = nonce
                return chosen
            if time.monotonic() > give_up:
                raise PlantLost(
                    f"no plant for experiment {_q(self.experiment)} within {attach_timeout:g} s "
                    f"(no run of it: its services torqueloop/{self.experiment}/<run>/… do not "
                    f"exist); start `torqueloop run EXP.toml --external-controller` first"
                )
            time.sleep(0.01)

    def _open(self, attach_timeout: float):
        """Open the four services (retrying until the plant has created
        them), the writer and an entry of the command blackboard."""
        give_up = time.monotonic() + attach_timeout
        last = None
        while True:
            try:
                sb = self._node.service_builder
                self._state_svc = (
                    sb(self._service("state")).blackboard_opener(ctypes.c_uint32).open()
                )
                self._command_svc = (
                    sb(self._service("command")).blackboard_opener(ctypes.c_uint32).open()
                )
                self._state_event = sb(self._service("state_event")).event().open()
                self._command_event = sb(self._service("command_event")).event().open()
                break
            except (iox.BlackboardOpenError, iox.EventOpenError) as e:
                # DoesNotExist until the plant has created them (or
                # InsufficientPermissions, IncompatibleTypes, …: said below).
                last = e
                if time.monotonic() > give_up:
                    raise PlantLost(
                        f"no plant for experiment {_q(self.experiment)} within {attach_timeout:g} s "
                        f"(its services torqueloop/{self.experiment}/{self.run_id}/… do not exist: {last!r}); "
                        f"start `torqueloop run EXP.toml --external-controller` first"
                    ) from e
                time.sleep(0.01)
        self._reader = self._state_svc.reader_builder().create()
        self._entry = self._reader.entry(ctypes.c_uint32(0), StateSlot)
        self._writer = None
        for attempt in range(2):
            try:
                self._writer = self._command_svc.writer_builder().create()
                break
            except iox.WriterCreateError as e:
                if _variant(e) != "ExceedsMaxSupportedWriters":
                    raise ClientError(
                        f"cannot write torqueloop/{self.experiment}/command: {e!r}"
                    ) from e
                if attempt == 0:
                    # The one writer may be a dead controller's: clean it up.
                    self._node.try_cleanup_dead_nodes()
                    continue
                raise Refused(
                    f"torqueloop/{self.experiment}/{self.run_id}/command already has a writer: another "
                    f"controller is attached to experiment {_q(self.experiment)} ({e!r})"
                ) from e
        self._entry_mut = None
        for key in range(COMMAND_SLOTS):
            try:
                self._entry_mut = self._writer.entry(ctypes.c_uint32(key), CommandSlot)
                self.command_entry = key
                break
            except iox.EntryHandleMutError as e:
                if _variant(e) != "HandleAlreadyExists":
                    raise ClientError(
                        f"cannot claim entry {key} of torqueloop/{self.experiment}/command: {e!r}"
                    ) from e
                continue  # held by a crashed controller's handle
        if self._entry_mut is None:
            raise Refused(
                f"all {COMMAND_SLOTS} entries of torqueloop/{self.experiment}/{self.run_id}/command are held "
                f"by crashed controllers: restart the plant"
            )
        self._listener = self._state_event.listener_builder().create()
        self._notifier = (
            self._command_event.notifier_builder()
            .default_event_id(iox.EventId.new(EVENT_DATA))
            .create()
        )

    def _open_log(self):
        """The recorder's controller log service (it creates it when it
        starts, before the plant), or None without a recorder."""
        try:
            svc = (
                self._node.service_builder(self._service("log/controller"))
                .publish_subscribe(ControllerBatch)
                .open()
            )
        except iox.PublishSubscribeOpenError:
            return None  # no recorder (DoesNotExist), or not ours to join
        self._log_svc = svc
        try:
            return svc.publisher_builder().create()
        except iox.PublisherCreateError:
            return None  # the recorder's publisher limit: it logs the plant alone

    def _log(self, now_ns: int):
        """Append the command just sent to the log batch; publish a full one.
        After the answer is out, so it costs no round-trip time."""
        b = self._batch
        i = b.count
        off = _BATCH_HEADER + i * _RECORD_SIZE
        ctypes.memmove(
            self._batch_addr + off + _RECORD_CMD, self._cmd_msg_addr, _COMMAND_MSG_SIZE
        )
        m = self._slot.msg
        _RECORD_HEAD.pack_into(self._batch_view, off, self._log_seq)
        _RECORD_TAIL.pack_into(
            self._batch_view, off + _RECORD_CMD + _COMMAND_MSG_SIZE,
            m.t_pub_ns, now_ns, _NAN, m.flags, 0,
        )
        b.count = i + 1
        self._log_seq += 1
        if b.count == LOG_BATCH:
            self._flush_log()

    def _flush_log(self):
        if self._log_pub is not None and self._batch.count > 0:
            try:
                self._log_pub.send_copy(self._batch)
            except (iox.LoanError, iox.SendError):
                pass  # the recorder counts the gap
            self._batch.count = 0

    def _apply_realtime(self, core, priority):
        if core is not None:
            try:
                os.sched_setaffinity(0, {core})
            except OSError as e:
                self.realtime_warnings.append(f"pinning to core {core}: {e}")
        if priority is not None:
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            except OSError as e:
                self.realtime_warnings.append(f"SCHED_FIFO {priority}: {e}")
            libc = ctypes.CDLL(None, use_errno=True)
            if libc.mlockall(3) != 0:  # MCL_CURRENT | MCL_FUTURE
                self.realtime_warnings.append(f"mlockall: {os.strerror(ctypes.get_errno())}")

    def _on_stop_signal(self, signum, frame):
        self._stop_flag = True

    # -- the loop ----------------------------------------------------------

    def _take(self) -> bool:
        """Copy the state entry into the buffer if it holds a new value."""
        ctypes.memmove(self._slot_addr, self._entry.get().data, _STATE_SLOT_SIZE)
        g = self._slot.generation
        gen = (g.epoch, g.count)
        if gen == self._last_gen or g.count == 0:
            return False
        self._last_gen = gen
        return True

    def _wait_new(self, deadline_ns: int) -> bool:
        """A new state by `deadline_ns`; False when the wait ends without one
        (timeout, or the plant's notifier left or died)."""
        while True:
            if self._take():
                return True
            now = _now_ns()
            if now >= deadline_ns or self._stop_flag:
                return False
            if not self._spin:
                # At least 1 µs: iceoryx2 turns a shorter timeout into none.
                slice_ns = max(1_000, min(deadline_ns - now, 10_000_000))
                try:
                    events = self._listener.timed_wait(iox.Duration.from_nanos(slice_ns))
                except iox.ListenerWaitError as e:
                    if _variant(e) != "InterruptSignal":
                        raise ClientError(
                            f"waiting on torqueloop/{self.experiment}/state_event: {e!r}"
                        ) from e
                    self._interrupted_wait()
                    return False
                for ev in events:
                    if ev.id.as_value in (EVENT_PEER_LEFT, EVENT_PEER_DEAD):
                        return self._take()

    def _interrupted_wait(self):
        """A signal interrupted the listener's wait (EINTR). With this
        client's handlers installed, the signal was SIGINT/SIGTERM if the
        handler, run now, sets the stop flag (another signal with a Python
        handler only interrupts the wait, which goes on). Without them (a
        client outside the main thread) the interruption is the signal."""
        _run_pending_signal_handlers()
        if not self._old_handlers:
            self._stop_flag = True

    def _check_plant(self, seen_state: bool):
        """Raise PlantLost when the plant's process died or exited (its
        writer is gone from the state service)."""
        cleaned = self._node.try_cleanup_dead_nodes()
        if seen_state and self._state_svc.dynamic_config.number_of_writers == 0:
            how = "died" if cleaned.cleanups > 0 else "exited without its final state"
            raise PlantLost(
                f"the plant of experiment {_q(self.experiment)} {how} "
                f"(after state {self._slot.msg.seq})"
            )

    def _check_handshake(self, msg):
        h = Handshake.of(msg)
        check_handshake(
            h,
            experiment=self.experiment,
            protocol_version=self.protocol_version,
            before=self.handshake,
            dof=self.dof,
            expected_hash=self._expected_hash,
        )
        if self.handshake is None:
            self.handshake = h
            self.dof = h.dof
            self._state = State(self._slot.msg, h.dof)

    def states(self) -> Iterator[State]:
        """Each new state once, until the final one (see the module doc)."""
        last_seq = None
        give_up = _now_ns() + self._attach_timeout_ns
        next_check = _now_ns() + PLANT_CHECK_NS
        try:
            while not self._done:
                if self._stop_flag:
                    self._interrupt()
                    return
                now = _now_ns()
                got = self._wait_new(min(give_up, next_check, now + 50_000_000))
                if not got:
                    now = _now_ns()
                    if now >= next_check:
                        next_check = now + PLANT_CHECK_NS
                        self._check_plant(last_seq is not None or self.handshake is not None)
                    if now >= give_up:
                        if last_seq is None:
                            raise PlantLost(
                                f"no plant published a state for experiment {_q(self.experiment)} "
                                f"within {self._attach_timeout_ns / 1e9:g} s"
                            )
                        raise PlantLost(
                            f"the plant of experiment {_q(self.experiment)} went silent after "
                            f"state {last_seq}: no state for {(now - self._received_ns) / 1e6:.0f} ms"
                        )
                    continue
                msg = self._slot.msg
                self._check_handshake(msg)
                if last_seq is not None and msg.seq <= last_seq:
                    if msg.flags & StateFlags.FINAL:
                        break
                    continue
                self._received_ns = _now_ns()
                self._pending = msg.seq
                yield self._state
                self._pending = None
                last_seq = msg.seq
                silence = max(self.handshake.period_ns * PLANT_SILENCE_PERIODS, PLANT_SILENCE_MIN_NS)
                give_up = self._received_ns + silence
                next_check = self._received_ns + max(PLANT_CHECK_NS, 2 * self.handshake.period_ns)
                if msg.flags & StateFlags.FINAL:
                    break
        except KeyboardInterrupt:
            self._interrupt()
        finally:
            self._done = True
            self._flush_log()

    def _interrupt(self):
        self.interrupted = True
        self.stop()

    def answer(self, tau, q_d=None, qd_d=None, flags: int = 0):
        """Answer the state being iterated with torques `tau` (and the
        reference it tracks, for the log and the tracking statistics; a
        reference once given is kept until given again, so a constant one
        needs passing once)."""
        seq = self._pending
        if seq is None:
            raise ClientError("answer() outside states(), or twice for one state")
        n = self.dof
        if len(tau) != n:
            raise ClientError(f"answer: {len(tau)} torques for {n} DOF")
        m = self._cmd.msg
        m.answers_seq = seq
        m.t_state_received_ns = self._received_ns
        m.dof = n
        m.flags = flags
        self._tau[:n] = tau
        if q_d is not None:
            self._q_d[:n] = q_d
        if qd_d is not None:
            self._qd_d[:n] = qd_d
        self._publish()
        self._pending = None
        self.ticks += 1
        if self._log_pub is not None:
            self._log(_now_ns())

    def stop(self):
        """Ask the plant to end the run (STOP): it marks its next state final."""
        m = self._cmd.msg
        m.flags |= CommandFlags.STOP
        self._publish()
        m.flags &= ~CommandFlags.STOP

    def _publish(self):
        self._cmd.generation.count += 1
        self._cmd.msg.t_sent_ns = _now_ns()
        self._entry_mut.update_with_copy(self._cmd)
        self._notifier.notify()

    # -- the end -----------------------------------------------------------

    def close(self):
        """Release the ports (a new controller may then attach)."""
        for sig, old in self._old_handlers.items():
            # None: a handler not installed from Python; leave ours (inert).
            if old is not None:
                signal.signal(sig, old)
        self._old_handlers = {}
        self._flush_log()
        for name in ("_log_pub", "_notifier", "_listener", "_entry_mut", "_writer", "_entry", "_reader"):
            port = getattr(self, name, None)
            if port is not None and hasattr(port, "delete"):
                port.delete()
            setattr(self, name, None)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
