"""Engineering units derived beside the raw wire values (ERRATA "Units").

Raw values stay integers in `fields`; this module adds `units` entries such as
`position_deg`, `voltage_v`, `temperature_c`, `status_flags`, `data_name`, `baud`.
"""
from __future__ import annotations

import math
from typing import NamedTuple

from .ids import DataId, StopMode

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

STOP_MODES = {StopMode.RELEASE: "release", StopMode.HOLD: "hold", StopMode.DAMPING: "damping"}  # section 14.2
ASYNC_ACTIONS = {0: "execute", 1: "cancel"}  # section 20.2
RESULTS = {0: "failure", 1: "success"}  # section 6.3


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


def temperature_c(adc: int) -> float | None:
    """NTC divider, B = 3435, 25 C reference, 12-bit ADC (ERRATA "Units")."""
    if not 0 < adc < 4096:
        return None
    return round(1 / (math.log(adc / (4096 - adc)) / 3435 + 1 / 298.15) - 273.15, 2)


def status_flags(status: int) -> list[str]:
    """The names of the set bits; one shared list per value (status is one byte)."""
    return _FLAGS[status] if 0 <= status < 256 else [n for b, n in enumerate(STATUS_BITS) if status >> b & 1]


_FLAGS = [[name for bit, name in enumerate(STATUS_BITS) if value >> bit & 1] for value in range(256)]


def _data_units(data_id: int, value: int | None, out: dict) -> None:
    info = DATA_IDS.get(data_id)
    out["data_name"] = info.name if info else f"unknown_{data_id}"
    if info is None or value is None or value.bit_length() > 8 * info.size:
        return  # no value, or one wider than the data_id's (a content of the wrong length)
    unit = info.unit
    if unit == "mV":
        out["value_v"] = value / 1000
    elif unit == "adc_temp":
        out["value_c"] = temperature_c(value)
    elif unit == "0.1deg":
        out["value_deg"] = value / 10
    elif unit == "baud_code":
        out["baud"] = BAUD_CODES.get(value)
    elif unit == "status":
        out["status_flags"] = status_flags(value)


# ERRATA "Beyond the document": the vendor SDK reads this data-monitor position (with
# turns 0) as "no data".
NO_DATA_POSITION = -235929599  # 0xF1F00001 as i32


# Every key `derive` (and the vendor wheel mode) can put in units, for the display filter.
UNIT_KEYS = frozenset({
    "position_deg", "speed_deg_s", "voltage_v", "temperature_c", "status_flags", "mode_name",
    "action_name", "result_name", "data_name", "value_v", "value_c", "value_deg", "baud", "no_data",
    "clockwise", "method_name", "records",
})


def derive(fields: dict) -> dict:
    """Units for a parsed content, keyed by the document's field names."""
    out: dict = {}
    get = fields.get
    if (v := get("position")) is not None:
        out["position_deg"] = v / 10
    if (v := get("speed")) is not None:
        out["speed_deg_s"] = v / 10
    if (v := get("voltage")) is not None:
        out["voltage_v"] = v / 1000
    if (v := get("temperature")) is not None:
        out["temperature_c"] = temperature_c(v)
    if (v := get("status")) is not None:
        out["status_flags"] = status_flags(v)
    if (v := get("mode")) is not None:
        out["mode_name"] = STOP_MODES.get(v, f"unknown_0x{v:02x}")
    if (v := get("action")) is not None:
        out["action_name"] = ASYNC_ACTIONS.get(v, f"unknown_{v}")
    if (v := get("result")) is not None:
        out["result_name"] = RESULTS.get(v, f"unknown_{v}")
    if (v := get("data_id")) is not None:
        _data_units(v, get("value"), out)
    if get("position") == NO_DATA_POSITION and get("turns") == 0 and "voltage" in fields:
        out["no_data"] = True
    if (records := get("records")) is not None:
        out["records"] = [derive(r) if isinstance(r, dict) else {} for r in records]
    return out
