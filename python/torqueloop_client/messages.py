"""The message layouts of docs/PROTOCOL.md as ctypes structures.

Field order, types and sizes equal the Rust `#[repr(C)]` types; iceoryx2
compares the `type_name()`, the size and the alignment when a port attaches.
`check_layouts()` asserts the sizes (done on import).
"""

import ctypes

PROTOCOL_VERSION = 3
MAX_DOF = 12
COMMAND_SLOTS = 8

_F64xN = ctypes.c_double * MAX_DOF


class StateFlags:
    SAFE_MODE = 1 << 0
    SATURATED = 1 << 1
    FINAL = 1 << 2
    WRENCH_VALID = 1 << 3


class CommandFlags:
    SATURATED = 1 << 0
    SINGULAR = 1 << 1
    NONFINITE_GUARD = 1 << 2
    IK_FAILED = 1 << 3
    ORIENTATION = 1 << 4
    STOP = 1 << 5


class Generation(ctypes.Structure):
    _fields_ = [("epoch", ctypes.c_uint64), ("count", ctypes.c_uint64)]

    @staticmethod
    def type_name() -> str:
        return "torqueloop::Generation"


class StateMsg(ctypes.Structure):
    _fields_ = [
        ("seq", ctypes.c_uint64),
        ("t_plant", ctypes.c_double),
        ("t_pub_ns", ctypes.c_uint64),
        ("dof", ctypes.c_uint32),
        ("flags", ctypes.c_uint32),
        ("q", _F64xN),
        ("qd", _F64xN),
        ("tau_applied", _F64xN),
        ("period_ns", ctypes.c_uint64),
        ("experiment_hash", ctypes.c_uint64),
        ("model_fingerprint", ctypes.c_uint64),
        ("protocol_version", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
        ("wrench", ctypes.c_double * 6),
    ]

    @staticmethod
    def type_name() -> str:
        return "torqueloop::StateMsg"


class StateSlot(ctypes.Structure):
    _fields_ = [("generation", Generation), ("msg", StateMsg)]

    @staticmethod
    def type_name() -> str:
        return "torqueloop::StateSlot"


class CommandMsg(ctypes.Structure):
    _fields_ = [
        ("answers_seq", ctypes.c_uint64),
        ("t_state_received_ns", ctypes.c_uint64),
        ("t_sent_ns", ctypes.c_uint64),
        ("dof", ctypes.c_uint32),
        ("flags", ctypes.c_uint32),
        ("tau", _F64xN),
        ("q_d", _F64xN),
        ("qd_d", _F64xN),
        ("x_d", ctypes.c_double * 3),
        ("quat_d", ctypes.c_double * 4),
        ("has_cartesian", ctypes.c_uint32),
        ("protocol_version", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name() -> str:
        return "torqueloop::CommandMsg"


class CommandSlot(ctypes.Structure):
    _fields_ = [("generation", Generation), ("msg", CommandMsg)]

    @staticmethod
    def type_name() -> str:
        return "torqueloop::CommandSlot"


LOG_BATCH = 64


class ControllerRecord(ctypes.Structure):
    """One answer as the recorder logs it (`ipc::telemetry::ControllerRecord`;
    not part of the wire protocol proper: PROTOCOL.md §6)."""

    _fields_ = [
        ("log_seq", ctypes.c_uint64),
        ("cmd", CommandMsg),
        ("t_state_pub_ns", ctypes.c_uint64),
        ("t_done_ns", ctypes.c_uint64),
        ("manipulability", ctypes.c_double),
        ("state_flags", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
        # Contact and force laws of the built-in controller (left zero here):
        # the observer's τ_ext estimate, the wrench reference and feedback,
        # their flag bits.
        ("tau_ext_estimate", _F64xN),
        ("force_ref", ctypes.c_double * 6),
        ("force_feedback", ctypes.c_double * 6),
        ("contact_flags", ctypes.c_uint32),
        ("reserved2", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name() -> str:
        return "torqueloop::ControllerRecord"


class ControllerBatch(ctypes.Structure):
    """Up to LOG_BATCH records, as published on torqueloop/<exp>/<run>/log/controller,
    with the run's nonce (the recorder refuses a batch without it)."""

    _fields_ = [
        ("epoch", ctypes.c_uint64),
        ("count", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
        ("nonce", ctypes.c_uint64 * 2),
        ("records", ControllerRecord * LOG_BATCH),
    ]

    @staticmethod
    def type_name() -> str:
        return "torqueloop::ControllerBatch"


assert ctypes.sizeof(ControllerRecord) == 624
assert ctypes.sizeof(ControllerBatch) == 32 + 624 * LOG_BATCH

# (type, size, alignment) as in docs/PROTOCOL.md.
LAYOUTS = [
    (Generation, 16, 8),
    (StateMsg, 400, 8),
    (StateSlot, 416, 8),
    (CommandMsg, 384, 8),
    (CommandSlot, 400, 8),
]


def check_layouts():
    for t, size, align in LAYOUTS:
        got = (ctypes.sizeof(t), ctypes.alignment(t))
        if got != (size, align):
            raise AssertionError(
                f"{t.__name__}: size/alignment {got}, the protocol says ({size}, {align})"
            )


def experiment_hash(name: str) -> int:
    """FNV-1a (64 bit) of an experiment name, as in StateMsg.experiment_hash."""
    h = 0xCBF29CE484222325
    for b in name.encode():
        h = ((h ^ b) * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return h


check_layouts()


def _doc_tables(text):
    """The `<!-- layout RUST TYPE_NAME -->` tables of docs/PROTOCOL.md:
    {rust name: (type name, [(line, [cells])])}."""
    lines = text.splitlines()
    out, i = {}, 0
    while i < len(lines):
        line = lines[i].strip()
        if line.startswith("<!-- layout ") and line.endswith("-->"):
            parts = line[len("<!-- layout "):-3].split()
            rust, type_name = parts[0], parts[1] if len(parts) > 1 else ""
            j, size_line = i + 1, None
            while j < len(lines) and not lines[j].lstrip().startswith("|"):
                if lines[j].startswith("Size "):
                    size_line = lines[j].strip()
                j += 1
            rows, k = [], 0
            while j < len(lines) and lines[j].lstrip().startswith("|"):
                if k >= 2:
                    rows.append((j + 1, [c.strip() for c in lines[j].strip().strip("|").split("|")]))
                k += 1
                j += 1
            out[rust] = (type_name, rows, size_line)
            i = j
        else:
            i += 1
    return out


def _ctype_name(t):
    """A ctypes field type written as the document (Rust) writes it."""
    names = {ctypes.c_uint64: "u64", ctypes.c_uint32: "u32", ctypes.c_double: "f64"}
    if t in names:
        return names[t]
    if issubclass(t, ctypes.Array):
        return f"[{_ctype_name(t._type_)}; {t._length_}]"
    return t.__name__


def check_against_protocol_doc(path):
    """Every difference between these ctypes layouts and the layout tables
    of docs/PROTOCOL.md (which tests check against the Rust types), naming
    the structure and field to change in this file. Empty when they agree."""
    with open(path) as f:
        tables = _doc_tables(f.read())
    errors = []
    for t, size, align in LAYOUTS:
        name = t.__name__
        if name not in tables:
            errors.append(f"{path}: no layout table for {name}")
            continue
        type_name, rows, size_line = tables[name]
        if size_line != f"Size {size} bytes, alignment {align}.":
            errors.append(f"LAYOUTS says {name} has size {size}, alignment {align}; "
                          f"{path} says {size_line!r}")
        if t.type_name() != type_name:
            errors.append(f"{name}.type_name() is {t.type_name()!r}, {path} says {type_name!r}")
        fields = [(f[0], _ctype_name(f[1]), getattr(t, f[0]).offset, getattr(t, f[0]).size)
                  for f in t._fields_]
        want = [(r[0], r[1], int(r[2]), int(r[3])) for _, r in rows]
        for i in range(max(len(fields), len(want))):
            got = fields[i] if i < len(fields) else None
            doc = want[i] if i < len(want) else None
            if got != doc:
                errors.append(
                    f"python/torqueloop_client/messages.py: {name} field {i + 1} is {got}, "
                    f"{path} line {rows[i][0] if i < len(rows) else '?'} says {doc}: "
                    f"change {name}._fields_ (and LAYOUTS, PROTOCOL_VERSION) to match"
                )
    return errors
