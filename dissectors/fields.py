"""Field metadata, once: for every field its display name, wire type, unit and scale, named
values and description, and the byte spans of every layout (like Wireshark's `hf_` table or a
cantools Signal).

`units.derive` computes the engineering values from it, the text view formats them with it,
`-x` and `-V` cut frames with `spans`, the display filter takes its names and types from it,
and the Wireshark Lua dissector is generated from it. Pure data: no IO.
"""
from __future__ import annotations

import builtins
import functools
import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import Any, NamedTuple

from construct import Array, Bytes, ConstructError, FormatField, Renamed, Struct, Switch

from .ids import Cmd, DataId, StopMode

# -- named values ------------------------------------------------------------
# Appendix A, data_id 5: bit i set means STATUS_BITS[i].
STATUS_BITS = (
    "executing",
    "execution_error",
    "stall",
    "overvoltage",
    "undervoltage",
    "overcurrent",
    "overpower",
    "overtemperature",
)
# Appendix B, data_id 36.
BAUD_CODES = {1: 9600, 2: 19200, 3: 38400, 4: 57600, 5: 115200, 6: 250000, 7: 500000, 8: 1000000}
# section 14.2
STOP_MODES: dict[int, str] = {StopMode.RELEASE: "release", StopMode.HOLD: "hold", StopMode.DAMPING: "damping"}
ASYNC_ACTIONS = {0: "execute", 1: "cancel"}  # section 20.2
RESULTS = {0: "failure", 1: "success"}  # section 6.3
WHEEL_MODES = {0: "stop", 1: "run", 2: "turns", 3: "timed"}  # vendor wheel mode, the method's low bits
COMMANDS = {int(c): c.name.lower() for c in Cmd}  # cmd_id -> the registry's name (ids.py checks they agree)


class DataIdInfo(NamedTuple):
    name: str
    size: int  # bytes on the wire
    signed: bool
    unit: str  # "mV", "mA", "mW", "adc_temp", "0.1deg", "ms", "baud_code", "status", "switch", "id", ""
    writable: bool
    documented: bool = True
    low: int | None = None  # config range for writes, inclusive
    high: int | None = None


# Appendix A (status, read-only) and B (configuration), plus ERRATA's vendor-only ids.
DATA_IDS: dict[int, DataIdInfo] = {
    DataId.VOLTAGE: DataIdInfo("voltage", 2, False, "mV", False),
    DataId.CURRENT: DataIdInfo("current", 2, False, "mA", False),
    DataId.POWER: DataIdInfo("power", 2, False, "mW", False),
    DataId.TEMPERATURE: DataIdInfo("temperature", 2, False, "adc_temp", False),
    DataId.STATUS: DataIdInfo("status", 1, False, "status", False),
    DataId.MODEL: DataIdInfo("model", 2, False, "", False, False),
    DataId.FIRMWARE_VERSION: DataIdInfo("firmware_version", 2, False, "", False, False),
    DataId.SERIAL_NUMBER: DataIdInfo("serial_number", 4, False, "", False, False),
    DataId.RESPONSE_SWITCH: DataIdInfo("response_switch", 1, False, "switch", True, True, 0, 1),
    DataId.SERVO_ID: DataIdInfo("servo_id", 1, False, "id", True, True, 0, 254),
    DataId.CONTROL_MODE: DataIdInfo("control_mode", 1, False, "", True, False),
    DataId.BAUD_RATE: DataIdInfo("baud_rate", 1, False, "baud_code", True, True, 1, 8),
    DataId.STALL_PROTECTION_SWITCH: DataIdInfo("stall_protection_switch", 1, False, "switch", True, True, 0, 1),
    DataId.STALL_POWER_LIMIT: DataIdInfo("stall_power_limit", 2, False, "mW", True),
    DataId.VOLTAGE_LOWER_LIMIT: DataIdInfo("voltage_lower_limit", 2, False, "mV", True),
    DataId.VOLTAGE_UPPER_LIMIT: DataIdInfo("voltage_upper_limit", 2, False, "mV", True),
    DataId.TEMPERATURE_THRESHOLD: DataIdInfo("temperature_threshold", 2, False, "adc_temp", True, True, 1, 4095),
    DataId.POWER_PROTECTION: DataIdInfo("power_protection", 2, False, "mW", True),
    DataId.CURRENT_PROTECTION: DataIdInfo("current_protection", 2, False, "mA", True),
    DataId.ACCEL_SWITCH: DataIdInfo("accel_switch", 1, False, "switch", True, False, 0, 1),
    DataId.BRAKE_SPEED: DataIdInfo("brake_speed", 2, False, "", True, False),
    DataId.POWER_ON_HOLD_SWITCH: DataIdInfo("power_on_hold_switch", 1, False, "switch", True, True, 0, 1),
    DataId.WHEEL_BRAKE: DataIdInfo("wheel_brake", 1, False, "", True, False),
    DataId.ANGLE_LIMIT_SWITCH: DataIdInfo("angle_limit_switch", 1, False, "switch", True, True, 0, 1),
    DataId.SOFT_START_SWITCH: DataIdInfo("soft_start_switch", 1, False, "switch", True, True, 0, 1),
    DataId.SOFT_START_TIME: DataIdInfo("soft_start_time", 2, False, "ms", True),
    DataId.ANGLE_UPPER_LIMIT: DataIdInfo("angle_upper_limit", 2, True, "0.1deg", True, True, -1800, 1800),
    DataId.ANGLE_LOWER_LIMIT: DataIdInfo("angle_lower_limit", 2, True, "0.1deg", True, True, -1800, 1800),
    DataId.ANGLE_MID_OFFSET: DataIdInfo("angle_mid_offset", 2, True, "0.1deg", True, False),
}
SIGNED_DATA_IDS = frozenset(k for k, d in DATA_IDS.items() if d.signed)

# ERRATA "Beyond the document": the vendor SDK reads this data-monitor position (with
# turns 0) as "no data".
NO_DATA_POSITION = -235929599  # 0xF1F00001 as i32

# -- units and scales --------------------------------------------------------
# The NTC divider of the temperature ADC (ERRATA "Units"): B, reference temperature, ADC range.
NTC_B, NTC_T0_K, ADC_RANGE = 3435, 298.15, 4096


@functools.lru_cache(maxsize=ADC_RANGE)  # a data monitor in every other frame: the log is worth keeping
def temperature_c(adc: int) -> float | None:
    """NTC divider, B = 3435, 25 C reference, 12-bit ADC (ERRATA "Units")."""
    if not 0 < adc < ADC_RANGE:
        return None
    return round(1 / (math.log(adc / (ADC_RANGE - adc)) / NTC_B + 1 / NTC_T0_K) - 273.15, 2)


class Quantity(NamedTuple):
    """The engineering value a raw integer stands for: what `derive` gives and the text view shows."""

    suffix: str  # its units key is the field's name and this: position -> position_deg
    symbol: str  # shown after it
    fmt: str  # printf format of the text view (Python's % and Lua's string.format agree)
    divisor: int  # raw counts per unit (value / divisor); 0: the NTC formula, `temperature_c`

    def convert(self, raw: int) -> float | None:
        return raw / self.divisor if self.divisor else temperature_c(raw)


DEGREES = Quantity("_deg", "°", "%.1f", 10)  # 0.1 deg
DEGREES_PER_S = Quantity("_deg_s", "°/s", "%g", 10)  # 0.1 deg/s
VOLTS = Quantity("_v", "V", "%.3f", 1000)  # mV
CELSIUS = Quantity("_c", "°C", "%.1f", 0)  # NTC ADC counts
WHOLE_DEGREES_PER_S = Quantity("_deg_s", "°/s", "%g", 1)  # the vendor wheel mode's speed


@dataclass(frozen=True)
class Field:
    """One field: its name in `fields` (and in filters, and `servoshark.<name>` in Wireshark)."""

    name: str
    title: str  # display name
    type: str  # Wireshark's type that holds it in every layout: uint8..uint32, int32, int64, bytes, none
    unit: str = ""  # shown after a raw value that has no quantity: ms, mV, mA, mW
    quantity: Quantity | None = None
    values: Mapping[int, str | int] | None = None  # named values (the baud codes name theirs by a number)
    name_key: str | None = None  # the units key of the value's name (mode -> mode_name)
    unknown: str | None = "unknown_%d"  # the name of a value not in `values`; None: no name
    mask: int = 0  # `values` name these bits only (0: all of them)
    flag: tuple[str, int] | None = None  # a boolean units key from one bit: (key, bit)
    bits: tuple[str, ...] = ()  # names of the bits from bit 0, a list in units["status_flags"]
    description: str = ""

    @property
    def unit_key(self) -> str | None:
        """The units key of its engineering value, if it has one."""
        if self.quantity is not None:
            return self.name + self.quantity.suffix
        return self.name_key or (BITS_KEY if self.bits else None)

    def unit_keys(self) -> dict[str, builtins.type]:  # `type` is a field here
        """Every units key it gives, and the type of its value."""
        out: dict[str, builtins.type] = {}
        if self.quantity is not None:
            out[self.name + self.quantity.suffix] = float
        if self.flag is not None:
            out[self.flag[0]] = bool
        if self.name_key is not None:
            out[self.name_key] = str if self.unknown is not None else int
        if self.bits:
            out[BITS_KEY] = list
        return out

    def named(self, raw: int) -> str | int | None:
        """The name of a raw value (`values`, after `mask`)."""
        v = raw & self.mask if self.mask else raw
        values = self.values or {}
        return values.get(v) if self.unknown is None else values.get(v, self.unknown % v)


BITS_KEY = "status_flags"

_ENVELOPE = (
    Field("header", "Header", "bytes", description="12 4c on a command, 05 1c on a response (section 3)"),
    Field("cmd_id", "Command ID", "uint8", values=COMMANDS, unknown="0x%02x", description="the command (section 2)"),
    Field("length", "Length", "uint16", description="content bytes; 0xff announces a u16 length (ERRATA)"),
    Field("checksum", "Checksum", "uint8", description="sum of every byte before it, mod 256 (section 3)"),
)
# In the order `derive` fills units (the JSON lines' key order), then the rest.
_CONTENT = (
    Field("servo_id", "Servo ID", "uint8", description="0..254; 0xff every servo (ERRATA 2)"),
    Field("position", "Position", "int32", quantity=DEGREES,
          description="single-turn i16 +/-1800, multi-turn i32 (ERRATA 5); in responses the current one (ERRATA 7)"),
    Field("speed", "Speed", "uint16", quantity=DEGREES_PER_S, description="speed-based moves (ERRATA 6)"),
    Field("voltage", "Voltage", "uint16", unit="mV", quantity=VOLTS),
    Field("temperature", "Temperature", "uint16", quantity=CELSIUS, description="NTC ADC value (ERRATA \"Units\")"),
    Field("status", "Status", "uint8", bits=STATUS_BITS, description="status indicator bits (appendix A)"),
    Field("mode", "Stop mode", "uint8", values=STOP_MODES, name_key="mode_name", unknown="unknown_0x%02x",
          description="section 14.2"),
    Field("action", "Action", "uint8", values=ASYNC_ACTIONS, name_key="action_name", description="section 20.2"),
    Field("result", "Result", "uint8", values=RESULTS, name_key="result_name", description="section 6.3"),
    Field("data_id", "Data ID", "uint8", values={k: d.name for k, d in DATA_IDS.items()}, name_key="data_name",
          description="appendices A and B"),
    Field("value", "Value", "int64", description="the data_id's value: 1, 2 or 4 bytes, signed for angles"),
    Field("time", "Time", "uint32", unit="ms", description="motion time"),
    Field("accel", "Acceleration time", "uint16", unit="ms"),
    Field("decel", "Deceleration time", "uint16", unit="ms"),
    Field("power", "Power", "uint16", unit="mW", description="execution power, 0: the power protection value"),
    Field("current", "Current", "uint16", unit="mA"),
    Field("turns", "Turns", "int16", description="whole revolutions"),
    Field("reset", "Reset", "uint8", description="0x00 (section 17.2)"),
    Field("cmd", "Inner command", "uint8", values=COMMANDS, unknown="0x%02x", description="sync (18.3)"),
    # A sync's per-servo length d; the frame's own length byte is the envelope's `length`.
    Field("length", "Record length", "uint8", description="sync: bytes per servo, d (18.2)"),
    Field("count", "Servo count", "uint8", description="sync: records n"),
    Field("records", "Records", "none", description="sync: one per servo, d bytes each"),
    Field("data", "Data", "bytes", description="vendor user data, or a content of no published layout"),
)
FIELDS: dict[str, Field] = {f.name: f for f in _CONTENT}
ENVELOPE: dict[str, Field] = {f.name: f for f in _ENVELOPE}

# The vendor commands' own meanings of shared names (ERRATA "Beyond the document").
WHEEL_MODE_FIELDS: dict[str, Field] = {
    "method": Field("method", "Wheel method", "uint8", values=WHEEL_MODES, name_key="method_name", mask=0x7F,
                    flag=("clockwise", 0x80), description="bit 7 clockwise; low bits stop, run, turns, timed"),
    "speed": Field("speed", "Speed", "uint16", quantity=WHOLE_DEGREES_PER_S, description="whole deg/s"),
    "value": Field("value", "Value", "uint16", description="turns or time, by the method"),
}
BOARD_POWER_FIELDS: dict[str, Field] = {"power": Field("power", "Power", "uint8", description="no published unit")}

# What a data_id's value means, by DataIdInfo.unit: a Field named `value` with that unit.
DATA_VALUES: dict[str, Field] = {
    "mV": Field("value", "Value", "int64", unit="mV", quantity=VOLTS),
    "mA": Field("value", "Value", "int64", unit="mA"),
    "mW": Field("value", "Value", "int64", unit="mW"),
    "ms": Field("value", "Value", "int64", unit="ms"),
    "adc_temp": Field("value", "Value", "int64", quantity=CELSIUS),
    "0.1deg": Field("value", "Value", "int64", quantity=DEGREES),
    "baud_code": Field("value", "Value", "int64", values=BAUD_CODES, name_key="baud", unknown=None),
    "status": Field("value", "Value", "int64", bits=STATUS_BITS),
}
PLAIN_VALUE = FIELDS["value"]


def value_field(data_id: int) -> Field:
    """The meaning of a data value: the Field of its data_id's unit."""
    info = DATA_IDS.get(data_id)
    return DATA_VALUES.get(info.unit, PLAIN_VALUE) if info else PLAIN_VALUE


# -- layouts and byte spans ---------------------------------------------------
class Slot(NamedTuple):
    """One field of a layout, as it lies on the wire."""

    name: str
    size: int | None  # bytes; None: the rest of the content (a data value, opaque bytes)
    signed: bool = False
    records: Mapping[int, tuple[Slot, ...]] | None = None  # sync: each record's layout by inner cmd_id


def slots(layout: Any) -> tuple[Slot, ...]:  # a construct Construct: the library has no types
    """The fields of a construct layout in wire order; nested sync records by their inner command."""
    out: list[Slot] = []
    for sc in getattr(layout, "subcons", ()):
        inner = sc.subcon if isinstance(sc, Renamed) else sc
        if isinstance(inner, FormatField):
            out.append(Slot(sc.name, inner.sizeof(), inner.fmtstr[-1].islower()))
        elif isinstance(inner, Array):
            switch = inner.subcon.subcon  # Array(count, FixedSized(length, Switch(cmd, ...)))
            cases = switch.cases if isinstance(switch, Switch) else {}
            out.append(Slot(sc.name, None, records={cmd: slots(st) for cmd, st in cases.items()
                                                    if isinstance(st, Struct)}))
        elif isinstance(inner, Bytes):
            try:
                out.append(Slot(sc.name, inner.sizeof()))
            except ConstructError:
                out.append(Slot(sc.name, None))
        else:  # a value sized by the content, GreedyBytes
            out.append(Slot(sc.name, None))
    return tuple(out)


def names(layout: tuple[Slot, ...]) -> Iterator[str]:
    """The name of every field of a layout, nested sync records' included."""
    for slot in layout:
        yield slot.name
        for inner in (slot.records or {}).values():
            yield from names(inner)


def spans(layout: tuple[Slot, ...], fields: dict[str, Any], start: int, end: int,
          prefix: str = "") -> list[tuple[int, int, str]]:
    """(start, end, name) of each field of `fields` as `layout` lays them out from `start` to `end`.

    Each sync record is its `length` bytes, cut as its inner command; what is left over
    is named after the field it should hold, or `extra` past the layout's end.
    """
    out: list[tuple[int, int, str]] = []
    pos, rest = start, "extra"
    for slot in layout:
        if slot.records is not None and isinstance(fields.get(slot.name), list):
            inner = slot.records.get(fields["cmd"])
            for i, rec in enumerate(fields[slot.name]):
                rec_end = min(pos + fields["length"], end)
                label = f"{prefix}record {i + 1}"
                out += (spans(inner, rec, pos, rec_end, label + " ") if inner is not None and isinstance(rec, dict)
                        else [(pos, rec_end, label)])
                pos = rec_end
            continue
        size = end - pos if slot.size is None else slot.size
        if slot.name not in fields or pos + size > end:
            rest = slot.name
            break
        out.append((pos, pos + size, prefix + slot.name))
        pos += size
    if pos < end:
        out.append((pos, end, prefix + rest))
    return out
