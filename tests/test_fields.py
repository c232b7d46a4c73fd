"""The field table (dissectors/fields.py): every layout's field is in it, its type holds the
field in every layout, and units, spans and the filter's kinds are what it says."""
from __future__ import annotations

import json
from dataclasses import replace

import pytest
from hypothesis import given
from hypothesis import strategies as st

from analyzer.model import Frame
from dissectors import REGISTRY, build, dissect, field_names, layout_fields
from dissectors.fields import (
    CELSIUS,
    DATA_IDS,
    DATA_VALUES,
    DEGREES,
    DEGREES_PER_S,
    ENVELOPE,
    FIELDS,
    VOLTS,
    WHOLE_DEGREES_PER_S,
    Slot,
    names,
    spans,
    value_field,
)
from dissectors.units import UNIT_KEYS, UNIT_TYPES, deriver

from conftest import ROOT

# The widest value each Wireshark integer type holds: (bytes, signed).
_HOLDS = {"uint8": (1, False), "uint16": (2, False), "uint32": (4, False), "int16": (2, True), "int32": (4, True),
          "int64": (8, True)}


@pytest.mark.parametrize("key", sorted(REGISTRY))
def test_every_field_of_every_layout_has_metadata_whose_type_holds_it(key):
    spec = REGISTRY[key]

    def walk(slots: tuple[Slot, ...]) -> None:
        for slot in slots:
            f = spec.field(slot.name)
            assert f.name == slot.name and f.title
            if slot.records is not None:
                assert f.type == "none"
                for inner in slot.records.values():
                    walk(inner)
            elif f.type == "bytes":
                assert slot.size is None or slot.size > 4
            elif slot.size is None:  # a data value: as wide as its data_id, signed for the angles
                assert f.type == "int64"
            else:
                size, signed = _HOLDS[f.type]
                assert slot.size <= size and (signed or not slot.signed)
                assert not signed or slot.signed or slot.size < size  # an unsigned value needs a wider signed type

    walk(spec.slots)


def test_the_filter_takes_names_and_types_from_the_table():
    assert set(name for spec in REGISTRY.values() for name in names(spec.slots)) | UNIT_KEYS == field_names()
    kinds = dict(kv for spec in REGISTRY.values() for kv in layout_fields(spec))
    assert kinds["data"] == {str} and kinds["records"] == {list} and kinds["position"] == {int}


def test_derive_reads_the_table():
    """A scale changed in the table is a unit changed: derive computes nothing of its own."""
    tenth = FIELDS["position"]
    hundredth = replace(tenth, quantity=DEGREES._replace(divisor=100))
    assert deriver({"position": tenth})({"position": 50}) == {"position_deg": 5.0}
    assert deriver({"position": hundredth})({"position": 50}) == {"position_deg": 0.5}
    renamed = replace(FIELDS["mode"], values={0x10: "loose"})
    assert deriver({"mode": renamed})({"mode": 0x10}) == {"mode_name": "loose"}


def test_unit_keys_are_the_ones_dissections_give():
    seen = set()
    for path in (ROOT / "captures" / "expected").glob("*.jsonl"):
        for line in path.read_text().splitlines():
            seen |= set(json.loads(line).get("units", {}))
    assert seen <= UNIT_KEYS
    assert UNIT_TYPES["position_deg"] is float and UNIT_TYPES["status_flags"] is list and UNIT_TYPES["baud"] is int


@given(st.integers(-3_686_400, 3_686_400))
def test_printf_formats_agree_with_pythons_format(raw):
    # The text view formats with %; the Lua dissector with string.format: the same specs as str.format.
    for q in (DEGREES, DEGREES_PER_S, VOLTS, WHOLE_DEGREES_PER_S):
        value = q.convert(raw)
        assert q.fmt % value == ("{:" + q.fmt[1:] + "}").format(value)


def test_every_data_id_value_has_a_meaning():
    for data_id, info in DATA_IDS.items():
        f = value_field(data_id)
        assert f.name == "value"
        assert (info.unit in DATA_VALUES) == (f is not FIELDS["value"])
    assert value_field(36).name_key == "baud" and value_field(4).quantity is CELSIUS
    assert set(ENVELOPE) == {"header", "cmd_id", "length", "checksum"}


def test_spans_of_a_read_data_answer_and_a_sync_record():
    answer = build("response", "read_data", servo_id=1, data_id=8, value=0x01020304)
    d = dissect(Frame(1, None, None, answer, "response", 3, answer[3], True))
    assert spans(d.spec.slots, d.fields, 4, len(answer) - 1) == [(4, 5, "servo_id"), (5, 6, "data_id"),
                                                                (6, 10, "value")]
    sync = build("command", "sync", cmd=0x16, length=1, count=2, records=[{"servo_id": 1}, {"servo_id": 2}])
    d = dissect(Frame(1, None, None, sync, "command", 0x19, sync[3], True))
    assert spans(d.spec.slots, d.fields, 4, len(sync) - 1) == [
        (4, 5, "cmd"), (5, 6, "length"), (6, 7, "count"), (7, 8, "record 1 servo_id"), (8, 9, "record 2 servo_id")]
