"""Stop, reset loop, damping, set origin, data monitor (sections 14-17, 22)."""
from construct import Struct

from .common import ack_struct, i16, i32, pair, u8, u16
from .ids import Cmd

DATA_MONITOR = Struct("servo_id" / u8)

SPECS = [
    *pair(Cmd.STOP, "stop", "Stop Instructions", "14.2",
          Struct("servo_id" / u8, "mode" / u8, "power" / u16), ack_struct(),
          response_type="optional", response_section="14.3"),
    *pair(Cmd.RESET_LOOP, "reset_loop", "Reset Loop", "15.2",
          Struct("servo_id" / u8), ack_struct(), response_type="optional", response_section="15.3"),
    *pair(Cmd.DAMPING, "damping", "Damping Control", "16.2",
          Struct("servo_id" / u8, "power" / u16), ack_struct(),
          response_type="optional", response_section="16.3"),
    *pair(Cmd.SET_ORIGIN, "set_origin", "Set Origin Point", "17.2",
          Struct("servo_id" / u8, "reset" / u8), ack_struct(),
          response_type="optional", response_section="17.3"),
    # ERRATA 14: position is i32 (the table says u32).
    *pair(Cmd.DATA_MONITOR, "data_monitor", "Data Monitor", "22.2",
          DATA_MONITOR,
          Struct("servo_id" / u8, "voltage" / u16, "current" / u16, "power" / u16,
                 "temperature" / u16, "status" / u8, "position" / i32, "turns" / i16),
          response_type="fixed", response_section="22.3"),
]
