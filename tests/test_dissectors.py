"""Dissectors: the document's examples, round trips for every registered layout, units, malformed input.

Expected values follow protocol/ERRATA.md where it disagrees with the document's tables.
"""
from __future__ import annotations

import json
import os
import re
import struct
from pathlib import Path

import pytest
from construct import Bytes, FormatField, GreedyBytes, Renamed
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from analyzer.framing import split
from analyzer.model import COMMAND, RESPONSE, Chunk, Frame
from dissectors import REGISTRY, Cmd, DataId, StopMode, build, dissect, field_names, lookup, parse_content
from dissectors.envelope import checksum, envelope
from dissectors.syncasync import SYNC_INNER, SYNC_LENGTHS
from dissectors.units import BAUD_CODES, DATA_IDS, STATUS_BITS, STOP_MODES, derive, status_flags, temperature_c

from conftest import ROOT

DOCUMENT = "bus-servo-protocol-v1.0.25.txt"  # not in the repository: in shared/protocol/ beside the checkout

FAST = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
WIDE = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def frame_of(raw: bytes) -> Frame:
    """The one Frame the splitter cuts from `raw`."""
    records = list(split([Chunk(None, raw)]))
    assert len(records) == 1 and isinstance(records[0], Frame), records
    return records[0]


def hand_frame(kind: str, cmd_id: int, content: bytes) -> Frame:
    raw = envelope(kind, cmd_id, content)
    return Frame(1, None, None, raw, kind, cmd_id, len(content), True)


def plain(value):
    """Field values as a dissection reports them: bytes as lowercase hex."""
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, list):
        return [plain(v) for v in value]
    if isinstance(value, bytes):
        return value.hex()
    return value


# -- the document's 25 examples -------------------------------------------------

ACK = {"result_name": "success"}
EXAMPLES = [
    # (section, wire bytes, kind, name, servo, fields, units)
    ("5.2", "12 4c 01 01 00 60", COMMAND, "ping", 0, {"servo_id": 0}, {}),
    ("5.3", "05 1c 01 01 00 23", RESPONSE, "ping", 0, {"servo_id": 0}, {}),
    ("6.2", "12 4c 08 07 00 84 03 f4 01 00 00 e9", COMMAND, "single_turn_basic", 0,
     {"servo_id": 0, "position": 900, "time": 500, "power": 0}, {"position_deg": 90.0}),
    ("6.3", "05 1c 08 02 00 01 2c", RESPONSE, "single_turn_basic", 0, {"servo_id": 0, "result": 1}, ACK),
    # ERRATA 3: 58 02 is 600 ms.
    ("7.2", "12 4c 0b 0b 00 84 03 58 02 64 00 c8 00 00 00 81", COMMAND, "single_turn_time", 0,
     {"servo_id": 0, "position": 900, "time": 600, "accel": 100, "decel": 200, "power": 0},
     {"position_deg": 90.0}),
    ("8.2", "12 4c 0c 0b 00 84 03 d0 07 64 00 c8 00 00 00 ff", COMMAND, "single_turn_speed", 0,
     {"servo_id": 0, "position": 900, "speed": 2000, "accel": 100, "decel": 200, "power": 0},
     {"position_deg": 90.0, "speed_deg_s": 200.0}),
    ("9.2", "12 4c 0a 01 00 69", COMMAND, "read_position", 0, {"servo_id": 0}, {}),
    ("9.3", "05 1c 0a 03 00 86 03 b7", RESPONSE, "read_position", 0, {"servo_id": 0, "position": 902},
     {"position_deg": 90.2}),
    ("10.2", "12 4c 0d 0b 00 a0 0f 00 00 88 13 00 00 00 00 c0", COMMAND, "multi_turn_basic", 0,
     {"servo_id": 0, "position": 4000, "time": 5000, "power": 0}, {"position_deg": 400.0}),
    ("11.2", "12 4c 0e 0f 00 70 17 00 00 b0 04 00 00 64 00 64 00 00 00 7e", COMMAND, "multi_turn_time", 0,
     {"servo_id": 0, "position": 6000, "time": 1200, "accel": 100, "decel": 100, "power": 0},
     {"position_deg": 600.0}),
    # ERRATA 6: speed is u16, length 13.
    ("12.2", "12 4c 0f 0d 00 70 17 00 00 d0 07 64 00 64 00 00 00 a0", COMMAND, "multi_turn_speed", 0,
     {"servo_id": 0, "position": 6000, "speed": 2000, "accel": 100, "decel": 100, "power": 0},
     {"position_deg": 600.0, "speed_deg_s": 200.0}),
    ("13.2", "12 4c 10 01 00 6f", COMMAND, "read_multi_turn", 0, {"servo_id": 0}, {}),
    # ERRATA 8: turns bytes 01 00 = 1.
    ("13.3", "05 1c 10 07 00 23 13 00 00 01 00 6f", RESPONSE, "read_multi_turn", 0,
     {"servo_id": 0, "position": 4899, "turns": 1}, {"position_deg": 489.9}),
    ("14.2", "12 4c 18 04 00 11 70 17 12", COMMAND, "stop", 0, {"servo_id": 0, "mode": 0x11, "power": 6000},
     {"mode_name": "hold"}),
    ("15.2", "12 4c 11 01 00 70", COMMAND, "reset_loop", 0, {"servo_id": 0}, {}),
    ("16.2", "12 4c 09 03 00 f4 01 5f", COMMAND, "damping", 0, {"servo_id": 0, "power": 500}, {}),
    ("17.2", "12 4c 17 02 00 00 77", COMMAND, "set_origin", 0, {"servo_id": 0, "reset": 0}, {}),
    ("18.2", "12 4c 19 11 08 07 02 01 2c 01 e8 03 00 00 02 58 02 d0 07 00 00 e5", COMMAND, "sync", None,
     {"cmd": 8, "length": 7, "count": 2, "records": [
         {"servo_id": 1, "position": 300, "time": 1000, "power": 0},
         {"servo_id": 2, "position": 600, "time": 2000, "power": 0}]},
     {"records": [{"position_deg": 30.0}, {"position_deg": 60.0}]}),
    # ERRATA 11: async write is empty.
    ("19.2-async_write", "12 4c 12 00 70", COMMAND, "async_write", None, {}, {}),
    ("19.2-buffered", "12 4c 08 07 00 84 03 f4 01 00 00 e9", COMMAND, "single_turn_basic", 0,
     {"servo_id": 0, "position": 900, "time": 500, "power": 0}, {"position_deg": 90.0}),
    ("20.2", "12 4c 13 01 00 72", COMMAND, "async_activate", None, {"action": 0}, {"action_name": "execute"}),
    ("21.2", "12 4c 03 02 00 03 66", COMMAND, "read_data", 0, {"servo_id": 0, "data_id": 3},
     {"data_name": "power"}),
    # ERRATA 13: length 2+k with the data_id echo.
    ("21.3", "05 1c 03 04 00 03 62 01 8e", RESPONSE, "read_data", 0, {"servo_id": 0, "data_id": 3, "value": 354},
     {"data_name": "power"}),
    ("22.2", "12 4c 16 01 00 75", COMMAND, "data_monitor", 0, {"servo_id": 0}, {}),
    # ERRATA 14: position is i32, 2991 -> 299.1 deg.
    ("22.3", "05 1c 16 10 00 83 1e 1e 00 ea 00 2c 07 00 af 0b 00 00 00 00 dd", RESPONSE, "data_monitor", 0,
     {"servo_id": 0, "voltage": 7811, "current": 30, "power": 234, "temperature": 1836, "status": 0,
      "position": 2991, "turns": 0},
     {"voltage_v": 7.811, "temperature_c": pytest.approx(30.5, abs=0.05), "status_flags": [],
      "position_deg": 299.1}),
]


def test_there_are_25_examples():
    assert len(EXAMPLES) == 25
    assert len({section for section, *_ in EXAMPLES}) == 25


def protocol_document(checkout: Path = ROOT) -> str:
    """The document's text, from shared/protocol/ beside `checkout`. Without it the test is skipped,
    saying where it looked; in CI (CI=true) it fails, so that a job without it cannot pass unchecked."""
    path = checkout.parent / "shared" / "protocol" / DOCUMENT
    if not path.is_file():
        missing = f"the protocol document is not at {path}"
        if os.environ.get("CI") == "true":
            pytest.fail(f"{missing}: CI must put it there")
        pytest.skip(missing)
    return path.read_text(encoding="utf-8")


def test_examples_are_the_documents():
    """The table above holds exactly the document's example lines, in its order."""
    lines = [line for line in protocol_document().splitlines()
             if re.match(r"0x(12 0x4c|05 0x1c) 0x", line, re.IGNORECASE)]
    document = [bytes(int(b, 16) for b in line.split()).hex() for line in lines]
    assert document == [bytes.fromhex(wire).hex() for _, wire, *_ in EXAMPLES]


@pytest.mark.parametrize("ci, outcome", [("true", pytest.fail.Exception), ("", pytest.skip.Exception)])
def test_the_document_is_read_beside_the_checkout(tmp_path, monkeypatch, ci, outcome):
    """Found in shared/protocol/ beside the checkout, wherever that is; missing, the test is
    skipped saying where it looked, except in CI, where it fails."""
    checkout = tmp_path / "servoshark"
    monkeypatch.setenv("CI", ci)
    with pytest.raises(outcome, match=f"not at {re.escape(str(tmp_path / 'shared' / 'protocol' / DOCUMENT))}"):
        protocol_document(checkout)
    (tmp_path / "shared" / "protocol").mkdir(parents=True)
    (tmp_path / "shared" / "protocol" / DOCUMENT).write_text("0x12 0x4c 0x01\n", encoding="utf-8")
    assert protocol_document(checkout) == "0x12 0x4c 0x01\n"


@pytest.mark.parametrize("section, wire, kind, name, servo, fields, units", EXAMPLES,
                         ids=[e[0] for e in EXAMPLES])
def test_document_example(section, wire, kind, name, servo, fields, units):
    raw = bytes.fromhex(wire)
    assert checksum(raw[:-1]) == raw[-1]
    frame = frame_of(raw)
    assert frame.checksum_ok is True and not frame.truncated
    assert frame.kind == kind
    d = dissect(frame)
    assert d.name == name
    assert d.servo == servo
    assert d.fields == fields
    assert d.units == units
    assert d.malformed is None
    assert d.documented is True
    assert lookup(kind, frame.cmd_id).name == name


@pytest.mark.parametrize("section, wire, kind, name, servo, fields, units", EXAMPLES,
                         ids=[e[0] for e in EXAMPLES])
def test_document_example_builds(section, wire, kind, name, servo, fields, units):
    raw = bytes.fromhex(wire)
    assert build(kind, name, fields) == raw
    assert build(kind, frame_of(raw).cmd_id, **fields) == raw


# -- round trips for every registered layout -------------------------------------

def _int_range(fmt: str) -> tuple[int, int]:
    bits = struct.calcsize(fmt) * 8
    if fmt[-1].islower():
        return -(1 << (bits - 1)), (1 << (bits - 1)) - 1
    return 0, (1 << bits) - 1


def field_strategy(con):
    """Values for one leaf construct: integers for FormatFields, bytes for byte blobs."""
    if isinstance(con, FormatField):
        return st.integers(*_int_range(con.fmtstr))
    if isinstance(con, Bytes):
        return st.binary(min_size=con.length, max_size=con.length)
    if con is GreedyBytes:
        return st.binary(max_size=254)
    raise NotImplementedError(con)


def struct_strategy(layout):
    """Fields for a Struct of plain leaves."""
    parts = {}
    for sc in layout.subcons:
        assert isinstance(sc, Renamed)
        parts[sc.name] = field_strategy(sc.subcon)
    return st.fixed_dictionaries(parts)


# The documented data_ids and a few that are not.
SOME_DATA_IDS = st.sampled_from(sorted(DATA_IDS) + [0, 99, 200])


@st.composite
def data_value(draw, data_id_strategy=SOME_DATA_IDS):
    """servo_id, data_id and a value of the size and signedness appendix B gives that data_id."""
    data_id = draw(data_id_strategy)
    info = DATA_IDS.get(data_id)
    size, signed = (info.size, info.signed) if info else (2, False)
    bits = 8 * size
    low, high = (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if signed else (0, (1 << bits) - 1)
    return {"servo_id": draw(st.integers(0, 255)), "data_id": data_id, "value": draw(st.integers(low, high))}


@st.composite
def sync_fields(draw):
    """A sync command: an inner command of 18.3 (or an unknown one, whose records are bytes)."""
    cmd = draw(st.sampled_from(sorted(SYNC_INNER) + [0x55]))
    count = draw(st.integers(0, 40))  # 40 records of 15 bytes need the extended length form
    if cmd in SYNC_INNER:
        length = SYNC_LENGTHS[cmd]
        record = struct_strategy(SYNC_INNER[cmd])
    else:
        length = draw(st.integers(1, 6))
        record = st.binary(min_size=length, max_size=length)
    return {"cmd": cmd, "length": length, "count": count,
            "records": draw(st.lists(record, min_size=count, max_size=count))}


def fields_strategy(spec):
    if spec.name == "sync":
        return sync_fields()
    if (spec.kind, spec.name) in ((RESPONSE, "read_data"), (COMMAND, "write_data")):
        return data_value()
    return struct_strategy(spec.struct)


SPEC_KEYS = sorted(REGISTRY, key=lambda k: (k[1], k[0]))
SPEC_IDS = [f"{kind}-0x{cmd:02x}-{REGISTRY[(kind, cmd)].name}" for kind, cmd in SPEC_KEYS]
FLAT_KEYS = [k for k in SPEC_KEYS if REGISTRY[k].flat is not None]


def test_flat_detection():
    """Every layout that is a plain row of integers takes the fast path."""
    flat = {REGISTRY[k].name + "/" + k[0] for k in FLAT_KEYS}
    assert "data_monitor/response" in flat and "multi_turn_speed/command" in flat
    assert "async_write/command" in flat
    for kind, cmd in SPEC_KEYS:
        spec = REGISTRY[(kind, cmd)]
        plain_row = all(isinstance(sc, Renamed) and isinstance(sc.subcon, FormatField)
                        for sc in spec.struct.subcons)
        assert (spec.flat is not None) == plain_row, spec.name
        if spec.flat is not None:
            assert spec.flat[0].size == spec.struct.sizeof()
            assert spec.lengths == frozenset((spec.struct.sizeof(),))


@pytest.mark.parametrize("key", SPEC_KEYS, ids=SPEC_IDS)
@FAST
@given(data=st.data())
def test_round_trip(key, data):
    kind, cmd_id = key
    spec = REGISTRY[key]
    fields = data.draw(fields_strategy(spec))
    raw = build(kind, spec.name, fields)
    assert raw[:2] == (b"\x12\x4c" if kind == COMMAND else b"\x05\x1c")
    assert raw[2] == cmd_id
    assert checksum(raw[:-1]) == raw[-1]
    frame = frame_of(raw)
    assert frame.raw == raw and frame.checksum_ok is True
    assert frame.length == len(frame.content)
    d = dissect(frame)
    assert d.name == spec.name
    assert d.malformed is None
    assert d.documented is spec.documented
    assert d.fields == plain(fields)
    assert d.servo == fields.get("servo_id")
    assert build(kind, cmd_id, d.fields) == raw
    json.dumps(d.fields)
    json.dumps(d.units)


def test_sync_uses_extended_length_when_needed():
    fields = {"cmd": 0x0E, "length": 15, "count": 20,
              "records": [{"servo_id": i, "position": -i, "time": 1000, "accel": 100, "decel": 100,
                           "power": 0} for i in range(20)]}
    raw = build(COMMAND, "sync", fields)
    assert raw[3] == 0xFF and struct.unpack_from("<H", raw, 4)[0] == 303
    d = dissect(frame_of(raw))
    assert d.fields == fields and d.malformed is None
    assert d.units["records"][3] == {"position_deg": -0.3}


@pytest.mark.parametrize("key", FLAT_KEYS, ids=[SPEC_IDS[SPEC_KEYS.index(k)] for k in FLAT_KEYS])
@FAST
@given(data=st.data())
def test_flat_path_agrees_with_construct(key, data):
    spec = REGISTRY[key]
    packer, names = spec.flat
    content = data.draw(st.binary(min_size=packer.size, max_size=packer.size))
    fast = dict(zip(names, packer.unpack(content), strict=True))

    def fields(container):
        return {k: v for k, v in container.items() if not k.startswith("_")}

    assert fields(spec.struct.parse(content)) == fast
    assert fields(spec.parser().parse(content)) == fast
    assert parse_content(spec, content) == (fast, None)
    assert spec.struct.build(fast) == content


def test_field_names_cover_dissections():
    names = field_names()
    for name in ("servo_id", "position", "time", "power", "speed", "accel", "decel", "mode", "result",
                 "data_id", "value", "reset", "action", "voltage", "current", "temperature", "status",
                 "turns", "cmd", "length", "count", "records", "position_deg", "temperature_c"):
        assert name in names


# -- units ---------------------------------------------------------------------

# Appendix A, ADC-temperature mapping table.
ADC_TABLE = {
    50: 1191, 51: 1164, 52: 1137, 53: 1110, 54: 1085, 55: 1059, 56: 1034, 57: 1010, 58: 986, 59: 963,
    60: 941, 61: 918, 62: 897, 63: 876, 64: 855, 65: 835, 66: 815, 67: 796, 68: 777, 69: 759,
    70: 741, 71: 723, 72: 706, 73: 689, 74: 673, 75: 657, 76: 642, 77: 627, 78: 612, 79: 598,
}


@pytest.mark.parametrize("celsius, adc", sorted(ADC_TABLE.items()), ids=[f"{c}C" for c in sorted(ADC_TABLE)])
def test_ntc_temperature_table(celsius, adc):
    assert temperature_c(adc) == pytest.approx(celsius, abs=0.05)


def test_ntc_temperature_edges():
    assert temperature_c(1836) == pytest.approx(30.5, abs=0.05)
    assert temperature_c(651) == pytest.approx(75, abs=0.5)  # the vendor's over-temperature default
    assert temperature_c(0) is None and temperature_c(4096) is None and temperature_c(-1) is None
    # a higher ADC value is a colder thermistor
    assert temperature_c(1000) > temperature_c(1001)


@pytest.mark.parametrize("status, flags", [
    (0x00, []),
    (0x01, ["executing"]),
    (0x02, ["execution_error"]),
    (0x04, ["stall"]),
    (0x05, ["executing", "stall"]),
    (0x18, ["overvoltage", "undervoltage"]),
    (0x80, ["overtemperature"]),
    (0xFF, list(STATUS_BITS)),
])
def test_status_flags(status, flags):
    assert status_flags(status) == flags


def test_status_flags_in_data_monitor_and_read_data():
    raw = build(RESPONSE, "data_monitor", servo_id=3, voltage=8500, current=4100, power=0, temperature=600,
                status=0b0110_1100, position=-35, turns=-1)
    d = dissect(frame_of(raw))
    assert d.units["status_flags"] == ["stall", "overvoltage", "overcurrent", "overpower"]
    assert d.units["position_deg"] == -3.5 and d.fields["turns"] == -1
    assert d.units["temperature_c"] == pytest.approx(79, abs=0.5)
    d = dissect(frame_of(build(RESPONSE, "read_data", servo_id=3, data_id=5, value=0x84)))
    assert d.fields["value"] == 0x84
    assert d.units == {"data_name": "status", "status_flags": ["stall", "overtemperature"]}
    assert len(d.frame.content) == 3


@pytest.mark.parametrize("code, baud", sorted(BAUD_CODES.items()))
def test_baud_codes(code, baud):
    for kind, name in ((RESPONSE, "read_data"), (COMMAND, "write_data")):
        d = dissect(frame_of(build(kind, name, servo_id=1, data_id=36, value=code)))
        assert d.units == {"data_name": "baud_rate", "baud": baud}
        assert d.fields["value"] == code


def test_baud_code_table_and_unknown_code():
    assert BAUD_CODES == {1: 9600, 2: 19200, 3: 38400, 4: 57600, 5: 115200, 6: 250000, 7: 500000, 8: 1000000}
    d = dissect(frame_of(build(COMMAND, "write_data", servo_id=1, data_id=36, value=9)))
    assert d.units["baud"] is None


@pytest.mark.parametrize("data_id, name", [
    (1, "voltage"), (2, "current"), (3, "power"), (4, "temperature"), (5, "status"),
    (6, "model"), (7, "firmware_version"), (8, "serial_number"),
    (33, "response_switch"), (34, "servo_id"), (36, "baud_rate"), (37, "stall_protection_switch"),
    (38, "stall_power_limit"), (39, "voltage_lower_limit"), (40, "voltage_upper_limit"),
    (41, "temperature_threshold"), (42, "power_protection"), (43, "current_protection"),
    (46, "power_on_hold_switch"), (48, "angle_limit_switch"), (49, "soft_start_switch"),
    (50, "soft_start_time"), (51, "angle_upper_limit"), (52, "angle_lower_limit"),
    (0, "unknown_0"), (99, "unknown_99"),
])
def test_data_id_names(data_id, name):
    d = dissect(frame_of(build(COMMAND, "read_data", servo_id=0, data_id=data_id)))
    assert d.units["data_name"] == name
    assert d.malformed is None


@pytest.mark.parametrize("data_id, size", [(1, 2), (5, 1), (8, 4), (33, 1), (36, 1), (38, 2), (51, 2)])
def test_data_value_sizes(data_id, size):
    raw = build(RESPONSE, "read_data", servo_id=0, data_id=data_id, value=1)
    assert raw[3] == 2 + size


@pytest.mark.parametrize("data_id", [51, 52])
def test_signed_angle_limits(data_id):
    raw = build(COMMAND, "write_data", servo_id=2, data_id=data_id, value=-1350)
    assert raw[6:8] == b"\xba\xfa"
    d = dissect(frame_of(raw))
    assert d.fields == {"servo_id": 2, "data_id": data_id, "value": -1350}
    assert d.units["value_deg"] == -135.0
    # the same two bytes in a response
    d = dissect(hand_frame(RESPONSE, 0x03, bytes((2, data_id)) + b"\xba\xfa"))
    assert d.fields["value"] == -1350 and d.malformed is None


def test_unsigned_config_values_stay_unsigned():
    d = dissect(hand_frame(RESPONSE, 0x03, bytes((2, 50)) + b"\xba\xfa"))  # soft-start time, u16
    assert d.fields["value"] == 0xFABA
    d = dissect(hand_frame(RESPONSE, 0x03, bytes((2, 8)) + b"\x01\x02\x03\x84"))  # serial number, u32
    assert d.fields["value"] == 0x84030201


def test_data_value_units():
    units = dissect(frame_of(build(RESPONSE, "read_data", servo_id=0, data_id=1, value=7400))).units
    assert units == {"data_name": "voltage", "value_v": 7.4}
    units = dissect(frame_of(build(RESPONSE, "read_data", servo_id=0, data_id=4, value=1191))).units
    assert units["value_c"] == pytest.approx(50, abs=0.05)
    units = dissect(frame_of(build(COMMAND, "write_data", servo_id=0, data_id=41, value=651))).units
    assert units["data_name"] == "temperature_threshold" and units["value_c"] == pytest.approx(75, abs=0.5)


def test_derive_names():
    assert derive({"mode": 0x10}) == {"mode_name": "release"}
    assert derive({"mode": 0x12}) == {"mode_name": "damping"}
    assert derive({"mode": 0x13}) == {"mode_name": "unknown_0x13"}
    assert derive({"action": 1}) == {"action_name": "cancel"}
    assert derive({"result": 0}) == {"result_name": "failure"}
    assert derive({"speed": 15}) == {"speed_deg_s": 1.5}


# -- malformed, unknown and undocumented -------------------------------------------

def test_short_flat_content_decodes_leading_fields():
    # a data monitor response cut to 9 content bytes: the fields up to temperature fit
    content = bytes.fromhex("05 83 1e 1e 00 ea 00 2c 07")
    d = dissect(hand_frame(RESPONSE, 0x16, content))
    assert d.name == "data_monitor" and d.servo == 5
    assert d.fields == {"servo_id": 5, "voltage": 7811, "current": 30, "power": 234, "temperature": 1836}
    assert d.malformed == "length 9, expected 16"
    assert d.units["voltage_v"] == 7.811


def test_long_flat_content_decodes_all_fields():
    d = dissect(hand_frame(COMMAND, 0x01, b"\x07\x99"))
    assert d.fields == {"servo_id": 7} and d.servo == 7
    assert d.malformed == "length 2, expected 1"


def test_empty_content():
    d = dissect(hand_frame(COMMAND, 0x08, b""))
    assert d.name == "single_turn_basic" and d.fields == {} and d.servo is None
    assert d.malformed == "length 0, expected 7"


@pytest.mark.parametrize("kind, cmd_id, content, fields", [
    (RESPONSE, 0x03, b"", {}),
    (RESPONSE, 0x03, b"\x04", {"servo_id": 4}),
    (RESPONSE, 0x03, b"\x04\x03", {"servo_id": 4, "data_id": 3}),
    (COMMAND, 0x04, b"\x04", {"servo_id": 4}),
    (COMMAND, 0x06, b"", {}),
    (COMMAND, 0x19, b"\x08", {"cmd": 8}),
    (COMMAND, 0x19, b"\x08\x07\x02" + bytes(7), {"cmd": 8, "length": 7, "count": 2}),
    (COMMAND, 0x19, b"\x08\x03\x01abc", {"cmd": 8, "length": 3, "count": 1}),
], ids=["read_data-empty", "read_data-id", "read_data-no-value", "write_data-id", "write_user_data-empty",
        "sync-cmd", "sync-missing-record", "sync-record-too-short"])
def test_short_structured_content_decodes_leading_fields(kind, cmd_id, content, fields):
    d = dissect(hand_frame(kind, cmd_id, content))
    assert d.name == REGISTRY[(kind, cmd_id)].name
    assert d.fields == fields
    assert d.servo == fields.get("servo_id")
    assert d.malformed


def test_read_data_length_not_allowed():
    d = dissect(hand_frame(RESPONSE, 0x03, b"\x00\x03\x62\x01\x00"))
    assert d.fields["servo_id"] == 0 and d.fields["data_id"] == 3
    assert d.malformed == "length 5, expected one of [3, 4, 6]"


def test_read_data_huge_value_does_not_break_units():
    d = dissect(hand_frame(RESPONSE, 0x03, b"\x00\x01" + b"\xff" * 200))
    assert d.malformed and d.units["data_name"] == "voltage" and "value_v" not in d.units


@pytest.mark.parametrize("kind, cmd_id", [(COMMAND, 0x00), (COMMAND, 0x77), (COMMAND, 0xFF),
                                          (RESPONSE, 0x19), (RESPONSE, 0x12), (RESPONSE, 0x13)])
def test_unknown_command(kind, cmd_id):
    assert lookup(kind, cmd_id) is None
    d = dissect(hand_frame(kind, cmd_id, b"\x01\x02"))
    assert d.name == "unknown"
    assert d.servo is None and d.fields == {} and d.units == {}
    assert d.malformed == "unknown command"
    assert d.documented is False


UNDOCUMENTED = [
    (COMMAND, 0x02, "reset_user_data", b"\x03", {"servo_id": 3}),
    (RESPONSE, 0x02, "reset_user_data", b"\x03\x01", {"servo_id": 3, "result": 1}),
    (COMMAND, 0x05, "read_user_data", b"\x03", {"servo_id": 3}),
    (RESPONSE, 0x05, "read_user_data", b"\x03" + bytes(range(32)), {"servo_id": 3, "data": bytes(range(32)).hex()}),
    (COMMAND, 0x06, "write_user_data", b"\x03" + b"\xaa" * 32, {"servo_id": 3, "data": "aa" * 32}),
    (RESPONSE, 0x06, "write_user_data", b"\x03\x00", {"servo_id": 3, "result": 0}),
    (COMMAND, 0x07, "wheel_mode", b"\x03\x81\x2c\x01\x05\x00", {"servo_id": 3, "method": 0x81, "speed": 300,
                                                                  "value": 5}),
    (RESPONSE, 0x07, "wheel_mode", b"\x03\x01", {"servo_id": 3, "result": 1}),
    (COMMAND, 0x14, "start_monitor", b"\x01\x02\x03", {"data": "010203"}),
    (RESPONSE, 0x14, "start_monitor", b"", {"data": ""}),
    (COMMAND, 0x15, "stop_monitor", b"\x09", {"data": "09"}),
    (RESPONSE, 0x15, "stop_monitor", b"\x09\x08", {"data": "0908"}),
    (COMMAND, 0xF3, "board_power", b"\x01", {"power": 1}),
    (RESPONSE, 0xF3, "board_power", b"\x01\x01", {"data": "0101"}),
]


@pytest.mark.parametrize("kind, cmd_id, name, content, fields", UNDOCUMENTED,
                         ids=[f"{k}-0x{c:02x}" for k, c, *_ in UNDOCUMENTED])
def test_undocumented_vendor_commands(kind, cmd_id, name, content, fields):
    d = dissect(hand_frame(kind, cmd_id, content))
    assert d.name == name
    assert d.documented is False
    assert d.fields == fields
    assert d.malformed is None
    assert build(kind, name, d.fields) == envelope(kind, cmd_id, content)


def test_wheel_mode_units():
    d = dissect(hand_frame(COMMAND, 0x07, b"\x03\x81\x2c\x01\x05\x00"))
    assert d.units == {"clockwise": True, "method_name": "run", "speed_deg_s": 300.0}
    d = dissect(hand_frame(COMMAND, 0x07, b"\x03\x03\x2c\x01\x05\x00"))
    assert d.units["clockwise"] is False and d.units["method_name"] == "timed"


@pytest.mark.parametrize("count, extra, malformed", [
    (2, b"", None),
    (2, b"\x00", "length 18, expected d*n+3 = 17"),
    (1, b"", "length 17, expected d*n+3 = 10"),
    (3, b"", "content does not parse"),
])
def test_sync_length_must_be_d_times_n_plus_3(count, extra, malformed):
    example = bytes.fromhex("08 07 02 01 2c 01 e8 03 00 00 02 58 02 d0 07 00 00")
    content = example[:2] + bytes((count,)) + example[3:] + extra
    d = dissect(hand_frame(COMMAND, 0x19, content))
    assert d.name == "sync" and d.servo is None
    assert d.fields["count"] == count
    if malformed is None:
        assert d.malformed is None
    else:
        assert d.malformed is not None and d.malformed.startswith(malformed)
    if count == 1:
        assert d.fields["records"] == [{"servo_id": 1, "position": 300, "time": 1000, "power": 0}]


def test_sync_data_monitor_records():
    d = dissect(hand_frame(COMMAND, 0x19, b"\x16\x01\x03\x01\x02\x03"))
    assert d.fields == {"cmd": 0x16, "length": 1, "count": 3,
                        "records": [{"servo_id": 1}, {"servo_id": 2}, {"servo_id": 3}]}
    assert d.malformed is None


def test_truncated_frames():
    raw = bytes.fromhex("05 1c 16 10 00 83 1e 1e 00 ea 00")
    d = dissect(Frame(1, None, None, raw, RESPONSE, 0x16, 16, None, 0, True))
    # Named by its cmd_id, but cut short its header may be noise: no fields, no servo.
    assert d.name == "data_monitor" and d.malformed == "truncated"
    assert d.fields == {} and d.units == {} and d.servo is None
    d = dissect(Frame(1, None, None, b"\x12\x4c", COMMAND, None, None, None, 0, True))
    assert d.name == "unknown" and d.malformed == "truncated" and d.fields == {}
    d = dissect(Frame(1, None, None, b"\x12\x4c\x19\xff\x10", COMMAND, 0x19, None, None, 0, True))
    assert d.name == "sync" and d.malformed == "truncated"


def test_bad_checksum_frame_still_decodes():
    raw = bytearray(bytes.fromhex("05 1c 0a 03 00 86 03 b7"))
    raw[-1] ^= 0xFF
    frame = Frame(1, None, None, bytes(raw), RESPONSE, 0x0A, 3, False)
    d = dissect(frame)
    assert d.fields == {"servo_id": 0, "position": 902} and d.malformed is None
    assert d.frame is frame


@WIDE
@given(kind=st.sampled_from([COMMAND, RESPONSE]),
       cmd_id=st.one_of(st.sampled_from(sorted({c for _, c in REGISTRY})), st.integers(0, 255)),
       content=st.one_of(st.binary(max_size=40), st.binary(min_size=250, max_size=300)),
       cut=st.none() | st.integers(2, 60))
def test_dissect_never_raises(kind, cmd_id, content, cut):
    raw = envelope(kind, cmd_id, content)
    if cut is None or cut >= len(raw):
        frame = Frame(1, None, None, raw, kind, cmd_id, len(content), checksum(raw[:-1]) == raw[-1])
    else:
        frame = Frame(1, None, None, raw[:cut], kind, cmd_id if cut > 2 else None, None, None, 0, True)
    d = dissect(frame)
    spec = lookup(kind, cmd_id)
    assert d.frame is frame
    assert d.name == (spec.name if spec is not None and frame.cmd_id is not None else "unknown")
    assert isinstance(d.fields, dict) and isinstance(d.units, dict)
    assert d.malformed is None or isinstance(d.malformed, str)
    if frame.truncated:
        assert d.malformed == "truncated" and d.fields == {} and d.servo is None
    json.dumps(d.fields)
    json.dumps(d.units)


@WIDE
@given(raw=st.binary(max_size=80))
def test_splitter_output_always_dissects(raw):
    for record in split([Chunk(None, raw)]):
        if isinstance(record, Frame):
            d = dissect(record)
            assert isinstance(d.name, str)


def test_a_read_data_answer_of_the_wrong_width_is_malformed():
    raw = envelope(RESPONSE, 0x03, bytes([1, 33, 1, 0]))  # response switch is uint8_t
    d = dissect(Frame(1, None, None, raw, RESPONSE, 0x03, 4, True))
    assert d.malformed == "value is 2 bytes; data_id 33 (response_switch) is 1"
    assert d.fields["value"] == 1


def test_every_unit_key_is_known_to_the_filter():
    """units.UNIT_KEYS is kept by hand: each key a dissection can give must be in it."""
    from dissectors.units import UNIT_KEYS

    seen = set()
    for path in (Path(__file__).resolve().parent.parent / "captures" / "expected").glob("*.jsonl"):
        for line in path.read_text().splitlines():
            rec = json.loads(line)
            seen |= set(rec.get("units", {}))
    no_data = build(RESPONSE, "data_monitor", servo_id=1, voltage=1, current=0, power=0, temperature=1, status=0,
                    position=-235929599, turns=0)
    wheel = build(COMMAND, 0x07, servo_id=1, method=0x81, speed=9, value=0)
    for raw in (no_data, wheel):
        kind = COMMAND if raw[0] == 0x12 else RESPONSE
        seen |= set(dissect(Frame(1, None, None, raw, kind, raw[2], raw[3], True)).units)
    assert seen and seen <= UNIT_KEYS


# -- named ids ----------------------------------------------------------------

def test_cmd_and_the_registry_agree():
    """Every registered command is a member of Cmd under its name, and every member is registered."""
    assert {m.name: m.value for m in Cmd} == {spec.name.upper(): spec.cmd_id for spec in REGISTRY.values()}
    assert all(lookup(COMMAND, m) is not None for m in Cmd)


def test_data_id_and_data_ids_agree():
    assert {m.name: m.value for m in DataId} == {info.name.upper(): k for k, info in DATA_IDS.items()}


def test_stop_mode_and_stop_modes_agree():
    assert {m.name: m.value for m in StopMode} == {name.upper(): k for k, name in STOP_MODES.items()}


def test_ids_read_from_the_wire_are_plain_ints():
    """Frames built from members decode to plain ints, so no output can print a member's name."""
    d = dissect(frame_of(build(COMMAND, Cmd.READ_DATA, servo_id=1, data_id=DataId.BAUD_RATE)))
    assert type(d.frame.cmd_id) is int and type(d.fields["data_id"]) is int
    d = dissect(frame_of(build(COMMAND, Cmd.SYNC, cmd=Cmd.DATA_MONITOR, length=1, count=1, records=[{"servo_id": 2}])))
    assert type(d.fields["cmd"]) is int


# -- the Spec on a dissection ---------------------------------------------------

@pytest.mark.parametrize("key", sorted(REGISTRY))
def test_a_dissection_carries_its_spec(key):
    kind, cmd_id = key
    spec = REGISTRY[key]
    raw = envelope(kind, cmd_id, bytes(min(spec.lengths or (0,))))
    first, cached = dissect(frame_of(raw)), dissect(frame_of(raw))  # the second from the cache
    assert first.spec is spec and cached.spec is spec
    cut = Frame(1, None, None, raw[:4], kind, cmd_id, raw[3], None, 0, True)
    assert dissect(cut).spec is spec  # cut short: named by its cmd_id, so its Spec too


def test_an_unknown_command_has_no_spec():
    assert dissect(hand_frame(COMMAND, 0x77, b"\x01")).spec is None
    assert dissect(Frame(1, None, None, b"\x12\x4c", COMMAND, None, None, None, 0, True)).spec is None
