"""A simulated servo's configuration table (appendix B, ERRATA "Vendor defaults").

The data_ids and their sizes are the dissectors' (dissectors/units.py DATA_IDS);
this module adds the factory values and the checks a write must pass.
"""
from __future__ import annotations

from dissectors.ids import DataId
from dissectors.units import DATA_IDS

# Factory values. Where neither the document nor the vendor's SDKs give one
# (stall power limit, vendor-only switches), a plausible value is used.
DEFAULTS: dict[int, int] = {
    DataId.RESPONSE_SWITCH: 0,  # response switch: no optional responses (section 3.2)
    DataId.CONTROL_MODE: 0,  # control mode (vendor-only)
    DataId.BAUD_RATE: 5,  # baud code 5 = 115200
    DataId.STALL_PROTECTION_SWITCH: 0,  # stall protection off: reduce output to the power protection value
    DataId.STALL_POWER_LIMIT: 10000,  # stall power upper limit, mW
    DataId.VOLTAGE_LOWER_LIMIT: 4000,  # voltage protection lower limit, mV
    DataId.VOLTAGE_UPPER_LIMIT: 8400,  # voltage protection upper limit, mV
    DataId.TEMPERATURE_THRESHOLD: 651,  # temperature protection threshold, ADC (about 75 C)
    DataId.POWER_PROTECTION: 10000,  # power protection value, mW
    DataId.CURRENT_PROTECTION: 4000,  # current protection value, mA
    DataId.ACCEL_SWITCH: 0,  # accel switch (vendor-only)
    DataId.BRAKE_SPEED: 0,  # brake speed (vendor-only)
    DataId.POWER_ON_HOLD_SWITCH: 0,  # power-on holding torque: released
    DataId.WHEEL_BRAKE: 0,  # wheel-mode brake (vendor-only)
    DataId.ANGLE_LIMIT_SWITCH: 0,  # angle limit switch off
    DataId.SOFT_START_SWITCH: 0,  # soft start off
    DataId.SOFT_START_TIME: 3000,  # soft start time, ms
    DataId.ANGLE_UPPER_LIMIT: 1350,  # angle upper limit, 0.1 deg
    DataId.ANGLE_LOWER_LIMIT: -1350,  # angle lower limit, 0.1 deg
    DataId.ANGLE_MID_OFFSET: 0,  # angle mid offset (vendor-only)
}
MODEL = 0x0105  # data_id 6 (vendor-only)
FIRMWARE = 0x0119  # data_id 7 (vendor-only)
SERIAL_BASE = 0x53500000  # data_id 8 (vendor-only), plus the factory id


def value_range(data_id: int) -> tuple[int, int]:
    """The values a write of `data_id` may carry: its documented range, else its wire type's."""
    info = DATA_IDS[data_id]
    if info.low is not None and info.high is not None:
        return info.low, info.high
    bits = 8 * info.size
    if info.signed:
        return -(1 << (bits - 1)), (1 << (bits - 1)) - 1
    return 0, (1 << bits) - 1


class ConfigTable:
    """data_id -> value for the writable ids (33..53), plus the fixed identity ids 6-8."""

    def __init__(self, servo_id: int, **overrides: int) -> None:
        self.values: dict[int, int] = {**DEFAULTS, DataId.SERVO_ID: servo_id}
        for name, value in overrides.items():
            self.values[_by_name(name)] = value
        self.identity: dict[int, int] = {DataId.MODEL: MODEL, DataId.FIRMWARE_VERSION: FIRMWARE,
                         DataId.SERIAL_NUMBER: SERIAL_BASE + servo_id}

    def __getitem__(self, data_id: int) -> int:
        return self.values[data_id]

    def read(self, data_id: int) -> int | None:
        if data_id in self.values:
            return self.values[data_id]
        return self.identity.get(data_id)

    def write(self, data_id: int, value: int) -> bool:
        """Store a value; False (nothing changes) for a read-only or unknown id or a value out of range."""
        info = DATA_IDS.get(data_id)
        if info is None or not info.writable:
            return False
        low, high = value_range(data_id)
        if not low <= value <= high:
            return False
        self.values[data_id] = value
        return True


def _by_name(name: str) -> int:
    for data_id, info in DATA_IDS.items():
        if info.name == name:
            return data_id
    raise KeyError(f"no data_id named {name!r}")
