"""Commands seen only in the vendor's SDKs (ERRATA "Beyond the document"): decoded, marked undocumented."""
from construct import Bytes, GreedyBytes, Struct

from .common import ack_struct, pair, u8, u16
from .fields import BOARD_POWER_FIELDS, WHEEL_MODE_FIELDS
from .ids import Cmd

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
          response_type="optional", documented=False, fields=WHEEL_MODE_FIELDS),
    *pair(Cmd.START_MONITOR, "start_monitor", "Start Monitor", "vendor", _OPAQUE, _OPAQUE,
          response_type="optional", documented=False),
    *pair(Cmd.STOP_MONITOR, "stop_monitor", "Stop Monitor", "vendor", _OPAQUE, _OPAQUE,
          response_type="optional", documented=False),
    *pair(Cmd.BOARD_POWER, "board_power", "Board Power", "vendor", Struct("power" / u8), _OPAQUE,
          response_type="optional", documented=False, fields=BOARD_POWER_FIELDS),
]
