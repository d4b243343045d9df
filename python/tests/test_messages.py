"""The message layouts against docs/PROTOCOL.md: sizes, offsets, bytes,
flags, type names and the experiment hash."""

import ctypes
import re
import struct

import pytest

from conftest import PROTOCOL_DOC
from torqueloop_client import client as client_mod
from torqueloop_client import messages as m


@pytest.mark.parametrize(
    "t, size, align, type_name",
    [
        (m.Generation, 16, 8, "torqueloop::Generation"),
        (m.StateMsg, 400, 8, "torqueloop::StateMsg"),
        (m.StateSlot, 416, 8, "torqueloop::StateSlot"),
        (m.CommandMsg, 384, 8, "torqueloop::CommandMsg"),
        (m.CommandSlot, 400, 8, "torqueloop::CommandSlot"),
    ],
)
def test_sizes_and_type_names_are_the_documented_ones(t, size, align, type_name):
    assert ctypes.sizeof(t) == size
    assert ctypes.alignment(t) == align
    assert t.type_name() == type_name
    assert f"Size {size} bytes, alignment {align}." in PROTOCOL_DOC.read_text()


def test_the_layouts_equal_every_row_of_the_protocol_doc():
    assert m.check_against_protocol_doc(PROTOCOL_DOC) == []


def test_the_doc_check_notices_a_moved_field(tmp_path):
    text = PROTOCOL_DOC.read_text()
    row = "| reserved | u32 | 348 | 4 |"
    assert row in text
    moved = tmp_path / "PROTOCOL.md"
    moved.write_text(text.replace(row, "| reserved | u32 | 352 | 4 |"))
    errors = m.check_against_protocol_doc(moved)
    assert any("StateMsg field 13 is ('reserved', 'u32', 348, 4)" in e for e in errors), errors


def test_a_state_slot_encodes_at_the_documented_byte_offsets():
    slot = m.StateSlot()
    slot.generation.epoch = 0x1122334455667788
    slot.generation.count = 7
    s = slot.msg
    s.seq, s.t_plant, s.t_pub_ns, s.dof, s.flags = 41, 0.041, 123456789, 2, m.StateFlags.FINAL
    s.q[0], s.q[1], s.qd[1], s.tau_applied[11] = 0.5, -1.25, 3.0, 9.5
    s.period_ns, s.experiment_hash, s.model_fingerprint = 1_000_000, 0xDEADBEEF, 0xFEED
    s.protocol_version, s.wrench[5] = m.PROTOCOL_VERSION, -2.5
    raw = bytes(slot)
    assert len(raw) == 416
    # Offsets of docs/PROTOCOL.md §3.1–3.3 (StateMsg at 16 in the slot).
    assert struct.unpack_from("<QQ", raw, 0) == (0x1122334455667788, 7)
    assert struct.unpack_from("<QdQII", raw, 16) == (41, 0.041, 123456789, 2, 4)
    assert struct.unpack_from("<dd", raw, 16 + 32) == (0.5, -1.25)
    assert struct.unpack_from("<d", raw, 16 + 128 + 8) == (3.0,)
    assert struct.unpack_from("<d", raw, 16 + 224 + 88) == (9.5,)
    assert struct.unpack_from("<QQQII", raw, 16 + 320) == (
        1_000_000, 0xDEADBEEF, 0xFEED, m.PROTOCOL_VERSION, 0,
    )
    assert struct.unpack_from("<d", raw, 16 + 352 + 40) == (-2.5,)
    # And decodes back.
    back = m.StateSlot.from_buffer_copy(raw)
    assert (back.msg.seq, back.msg.q[1], back.msg.wrench[5]) == (41, -1.25, -2.5)
    assert bytes(back) == raw


def test_a_command_slot_encodes_at_the_documented_byte_offsets():
    slot = m.CommandSlot()
    c = slot.msg
    c.answers_seq, c.t_state_received_ns, c.t_sent_ns = 40, 11, 12
    c.dof, c.flags, c.tau[1], c.q_d[0], c.qd_d[11] = 2, m.CommandFlags.STOP, 4.5, 0.5, -1.0
    c.x_d[2], c.quat_d[3], c.has_cartesian, c.protocol_version = 0.3, 1.0, 1, m.PROTOCOL_VERSION
    raw = bytes(slot)
    assert len(raw) == 400
    assert struct.unpack_from("<QQQII", raw, 16) == (40, 11, 12, 2, 32)
    assert struct.unpack_from("<d", raw, 16 + 32 + 8) == (4.5,)
    assert struct.unpack_from("<d", raw, 16 + 128) == (0.5,)
    assert struct.unpack_from("<d", raw, 16 + 224 + 88) == (-1.0,)
    assert struct.unpack_from("<d", raw, 16 + 320 + 16) == (0.3,)
    assert struct.unpack_from("<d", raw, 16 + 344 + 24) == (1.0,)
    assert struct.unpack_from("<II", raw, 16 + 376) == (1, m.PROTOCOL_VERSION)
    assert bytes(m.CommandSlot.from_buffer_copy(raw)) == raw


def _doc_flags(heading: str) -> dict:
    """{name: value} of the flag table after `heading` in PROTOCOL.md §4.3."""
    text = PROTOCOL_DOC.read_text()
    table = text[text.index(heading):].split("\n\n")[1]
    return {
        name: int(value)
        for value, name in re.findall(r"^\| \d+ \((\d+)\) \| (\w+) \|", table, re.M)
    }


def test_the_flag_bits_are_the_documented_ones():
    def ours(cls):
        return {k: v for k, v in vars(cls).items() if k.isupper()}

    assert ours(m.StateFlags) == _doc_flags("`StateMsg.flags`")
    assert ours(m.CommandFlags) == _doc_flags("`CommandMsg.flags`")
    assert len(ours(m.StateFlags)) == 4 and len(ours(m.CommandFlags)) == 6


def test_the_log_record_the_client_packs_by_hand_matches_its_structure():
    r = m.ControllerRecord
    assert ctypes.sizeof(r) == client_mod._RECORD_SIZE == 624
    # epoch, count, reserved, the run's nonce (2 × u64), then the records
    assert ctypes.sizeof(m.ControllerBatch) == 32 + 624 * m.LOG_BATCH
    assert m.ControllerBatch.records.offset == client_mod._BATCH_HEADER == 32
    assert r.cmd.offset == client_mod._RECORD_CMD
    assert r.cmd.size == client_mod._COMMAND_MSG_SIZE == ctypes.sizeof(m.CommandMsg)
    tail = client_mod._RECORD_CMD + client_mod._COMMAND_MSG_SIZE
    assert [r.t_state_pub_ns.offset, r.t_done_ns.offset, r.manipulability.offset,
            r.state_flags.offset, r.reserved.offset] == [tail, tail + 8, tail + 16, tail + 24, tail + 28]
    assert client_mod._RECORD_TAIL.size == 32
    # What _log packs is what the structure reads back.
    batch = m.ControllerBatch()
    view = memoryview(batch).cast("B")
    off = client_mod._BATCH_HEADER + 3 * client_mod._RECORD_SIZE
    client_mod._RECORD_HEAD.pack_into(view, off, 99)
    client_mod._RECORD_TAIL.pack_into(view, off + tail, 5, 6, 0.25, 4, 0)
    rec = batch.records[3]
    assert (rec.log_seq, rec.t_state_pub_ns, rec.t_done_ns, rec.manipulability, rec.state_flags) == (
        99, 5, 6, 0.25, 4,
    )


@pytest.mark.parametrize(
    "name, h",
    [
        # FNV-1a 64 test vectors (the FNV reference's).
        ("", 0xCBF29CE484222325),
        ("a", 0xAF63DC4C8601EC8C),
        ("foobar", 0x85944171F73967E8),
    ],
)
def test_the_experiment_hash_is_fnv1a_64(name, h):
    assert m.experiment_hash(name) == h


def test_the_protocol_version_is_the_documents():
    first = PROTOCOL_DOC.read_text().splitlines()[0]
    assert first.endswith(f"(version {m.PROTOCOL_VERSION})"), first
