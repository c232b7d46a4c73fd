"""Engineering units derived beside the raw wire values, as the field table says (fields.py).

Raw values stay integers in `fields`; `derive` adds `units` entries such as
`position_deg`, `voltage_v`, `temperature_c`, `status_flags`, `data_name`, `baud`.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

from .fields import (
    ASYNC_ACTIONS,
    BAUD_CODES,
    BOARD_POWER_FIELDS,
    DATA_IDS,
    DATA_VALUES,
    FIELDS,
    NO_DATA_POSITION,
    RESULTS,
    SIGNED_DATA_IDS,
    STATUS_BITS,
    STOP_MODES,
    WHEEL_MODE_FIELDS,
    DataIdInfo,
    Field,
    temperature_c,
    value_field,
)

__all__ = ["ASYNC_ACTIONS", "BAUD_CODES", "DATA_IDS", "NO_DATA_POSITION", "RESULTS", "SIGNED_DATA_IDS",
           "STATUS_BITS", "STOP_MODES", "UNIT_KEYS", "DataIdInfo", "derive", "deriver", "status_flags",
           "temperature_c"]


def status_flags(status: int) -> list[str]:
    """The names of the set bits; one shared list per value (status is one byte)."""
    return _FLAGS[status] if 0 <= status < 256 else [n for b, n in enumerate(STATUS_BITS) if status >> b & 1]


_FLAGS = [[name for bit, name in enumerate(STATUS_BITS) if value >> bit & 1] for value in range(256)]

Put = Callable[[int, dict[str, Any], dict[str, Any]], None]  # (raw value, all fields, units out)


def _put(f: Field) -> Put | None:
    """What a field adds to units, from its metadata; None when nothing."""
    key = f.unit_key
    if key is None:  # no quantity, bits nor name: at most a flag
        if f.flag is None:
            return None
        only_flag, only_bit = f.flag

        def put_flag(v: int, fields: dict[str, Any], out: dict[str, Any]) -> None:
            out[only_flag] = bool(v & only_bit)
        return put_flag
    if f.quantity is not None:
        divisor = f.quantity.divisor
        if divisor:
            def put(v: int, fields: dict[str, Any], out: dict[str, Any]) -> None:
                out[key] = v / divisor
        else:
            def put(v: int, fields: dict[str, Any], out: dict[str, Any]) -> None:
                out[key] = temperature_c(v)
    elif f.bits:
        def put(v: int, fields: dict[str, Any], out: dict[str, Any]) -> None:
            out[key] = status_flags(v)
    elif f.flag is not None:
        flag, bit = f.flag
        named = f.named

        def put(v: int, fields: dict[str, Any], out: dict[str, Any]) -> None:
            out[flag] = bool(v & bit)
            out[key] = named(v)
    elif f.name_key is not None:
        values, unknown = f.values or {}, f.unknown
        if unknown is None:
            def put(v: int, fields: dict[str, Any], out: dict[str, Any]) -> None:
                out[key] = values.get(v)
        else:
            def put(v: int, fields: dict[str, Any], out: dict[str, Any]) -> None:
                out[key] = values.get(v, unknown % v)
    else:
        return None
    return put


# data_id -> (its value's width, what its value adds to units)
_DATA_VALUES = {data_id: (8 * info.size, _put(value_field(data_id))) for data_id, info in DATA_IDS.items()}


def _data(name_put: Put) -> Put:
    """data_id: its name, and the units of the value it gives (when the value fits its width)."""
    def put(data_id: int, fields: dict[str, Any], out: dict[str, Any]) -> None:
        name_put(data_id, fields, out)
        entry = _DATA_VALUES.get(data_id)
        value = fields.get("value")
        if entry is None or value is None or value.bit_length() > entry[0]:
            return  # no value, or one wider than the data_id's (a content of the wrong length)
        if entry[1] is not None:
            entry[1](value, fields, out)
    return put


def deriver(table: Mapping[str, Field]) -> Callable[[dict[str, Any]], dict[str, Any]]:
    """`derive` for a layout whose fields mean what `table` says; units in the table's order."""
    puts = ((f.name, _put(f)) for f in table.values())
    steps = tuple((name, _data(put) if name == "data_id" else put) for name, put in puts if put is not None)

    def derive(fields: dict[str, Any]) -> dict[str, Any]:
        """Units for a parsed content, keyed by the document's field names."""
        out: dict[str, Any] = {}
        get = fields.get
        for name, put in steps:
            if (v := get(name)) is not None:
                put(v, fields, out)
        if get("position") == NO_DATA_POSITION and get("turns") == 0 and "voltage" in fields:
            out["no_data"] = True
        if (records := get("records")) is not None:
            out["records"] = [_derive(r) if isinstance(r, dict) else {} for r in records]
        return out

    return derive


derive = _derive = deriver(FIELDS)


# Every key `derive` can put in units, and the type of its value.
UNIT_TYPES: dict[str, type] = {"no_data": bool, "records": list}
for _f in (*FIELDS.values(), *WHEEL_MODE_FIELDS.values(), *BOARD_POWER_FIELDS.values(), *DATA_VALUES.values()):
    UNIT_TYPES.update(_f.unit_keys())
UNIT_KEYS = frozenset(UNIT_TYPES)
