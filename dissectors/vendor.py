"""Commands seen only in the vendor's SDKs (ERRATA "Beyond the document"): decoded, marked undocumented."""
from construct import Bytes, GreedyBytes, Struct

from .common import ack_struct, pair, u8, u16
from .ids import Cmd

WHEEL_MODES = {0: "stop", 1: "run", 2: "turns", 3: "timed"}


def _wheel_units(fields: dict) -> dict:
    # Wheel speed is whole deg/s, unlike the 0.1 deg/s of the documented moves.
    method = fields.get("method")
    out: dict = {}
    if method is not None:
        out["clockwise"] = bool(method & 0x80)
        out["method_name"] = WHEEL_MODES.get(method & 0x7F, f"unknown_{method & 0x7F}")
    if (speed := fields.get("speed")) is not None:
        out["speed_deg_s"] = float(speed)
    return out


_OPAQUE = Struct("data" / GreedyBytes)  # no published layout

SPECS = [
    *pair(Cmd.RESET_USER_DATA, "reset_user_data", "Reset User Data", "vendor", Struct("servo_id" / u8), ack_struct(),
          response_type="optional", documented=False),
    *pair(Cmd.READ_USER_DATA, "read_user_data", "Read User Data Block", "vendor", Struct("servo_id" / u8),
          Struct("servo_id" / u8, "data" / Bytes(32)), response_type="fixed", documented=False,
          response_lengths=frozenset((33,))),
    *pair(Cmd.WRITE_USER_DATA, "write_user_data", "Write User Data Block", "vendor",
          Struct("servo_id" / u8, "data" / Bytes(32)), ack_struct(),
          response_type="optional", documented=False, request_lengths=frozenset((33,))),
    *pair(Cmd.WHEEL_MODE, "wheel_mode", "Wheel Mode", "vendor",
          Struct("servo_id" / u8, "method" / u8, "speed" / u16, "value" / u16), ack_struct(),
          response_type="optional", documented=False, units=_wheel_units),
    *pair(Cmd.START_MONITOR, "start_monitor", "Start Monitor", "vendor", _OPAQUE, _OPAQUE,
          response_type="optional", documented=False),
    *pair(Cmd.STOP_MONITOR, "stop_monitor", "Stop Monitor", "vendor", _OPAQUE, _OPAQUE,
          response_type="optional", documented=False),
    *pair(Cmd.BOARD_POWER, "board_power", "Board Power", "vendor", Struct("power" / u8), _OPAQUE,
          response_type="optional", documented=False),
]
