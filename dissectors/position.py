"""Single-turn and multi-turn position control and position reads (sections 6-13).

Positions are 0.1 deg; single-turn i16 (+/-1800), multi-turn i32 (ERRATA 5);
multi-turn speed is u16 (ERRATA 6).
"""
from construct import Struct

from .common import ack_struct, i16, i32, pair, u8, u16, u32
from .ids import Cmd

SINGLE_TURN_BASIC = Struct("servo_id" / u8, "position" / i16, "time" / u16, "power" / u16)
SINGLE_TURN_TIME = Struct("servo_id" / u8, "position" / i16, "time" / u16,
                          "accel" / u16, "decel" / u16, "power" / u16)
SINGLE_TURN_SPEED = Struct("servo_id" / u8, "position" / i16, "speed" / u16,
                           "accel" / u16, "decel" / u16, "power" / u16)
MULTI_TURN_BASIC = Struct("servo_id" / u8, "position" / i32, "time" / u32, "power" / u16)
MULTI_TURN_TIME = Struct("servo_id" / u8, "position" / i32, "time" / u32,
                         "accel" / u16, "decel" / u16, "power" / u16)
MULTI_TURN_SPEED = Struct("servo_id" / u8, "position" / i32, "speed" / u16,
                          "accel" / u16, "decel" / u16, "power" / u16)

SPECS = [
    *pair(Cmd.SINGLE_TURN_BASIC, "single_turn_basic", "Single-Turn Position Control (Basic)", "6.2",
          SINGLE_TURN_BASIC, ack_struct(), response_type="optional", response_section="6.3"),
    *pair(Cmd.SINGLE_TURN_TIME, "single_turn_time", "Single-Turn Position Control (Advanced - Time-based)", "7.2",
          SINGLE_TURN_TIME, ack_struct(), response_type="optional", response_section="7.3"),
    *pair(Cmd.SINGLE_TURN_SPEED, "single_turn_speed", "Single-Turn Position Control (Advanced - Speed-based)", "8.2",
          SINGLE_TURN_SPEED, ack_struct(), response_type="optional", response_section="8.3"),
    # ERRATA 7: the response's "target position" is the current position.
    *pair(Cmd.READ_POSITION, "read_position", "Read Single-Turn Current Position", "9.2",
          Struct("servo_id" / u8), Struct("servo_id" / u8, "position" / i16),
          response_type="fixed", response_section="9.3"),
    *pair(Cmd.MULTI_TURN_BASIC, "multi_turn_basic", "Multi-Turn Position Control (Basic)", "10.2",
          MULTI_TURN_BASIC, ack_struct(), response_type="optional", response_section="10.3"),
    *pair(Cmd.MULTI_TURN_TIME, "multi_turn_time", "Multi-Turn Position Control (Advanced - Time-based)", "11.2",
          MULTI_TURN_TIME, ack_struct(), response_type="optional", response_section="11.3"),
    *pair(Cmd.MULTI_TURN_SPEED, "multi_turn_speed", "Multi-Turn Position Control (Advanced - Speed-based)", "12.2",
          MULTI_TURN_SPEED, ack_struct(), response_type="optional", response_section="12.3"),
    *pair(Cmd.READ_MULTI_TURN, "read_multi_turn", "Read Multi-Turn Current Position", "13.2",
          Struct("servo_id" / u8), Struct("servo_id" / u8, "position" / i32, "turns" / i16),
          response_type="fixed", response_section="13.3"),
]
