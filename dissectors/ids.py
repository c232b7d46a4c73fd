"""The protocol's ids by name: command ids (section 2 and the vendor SDKs), data ids
(appendices A and B) and stop modes (section 14.2).

Members are ints, so they compare with the plain ints frames carry. The registry
(`dissectors.REGISTRY`) and `units.DATA_IDS` are built from these; the tests check
that they agree both ways.
"""
from enum import IntEnum


class Cmd(IntEnum):
    """cmd_id, named after the command's stable name in the registry."""

    PING = 0x01
    RESET_USER_DATA = 0x02  # vendor
    READ_DATA = 0x03
    WRITE_DATA = 0x04
    READ_USER_DATA = 0x05  # vendor
    WRITE_USER_DATA = 0x06  # vendor
    WHEEL_MODE = 0x07  # vendor
    SINGLE_TURN_BASIC = 0x08
    DAMPING = 0x09
    READ_POSITION = 0x0A
    SINGLE_TURN_TIME = 0x0B
    SINGLE_TURN_SPEED = 0x0C
    MULTI_TURN_BASIC = 0x0D
    MULTI_TURN_TIME = 0x0E
    MULTI_TURN_SPEED = 0x0F
    READ_MULTI_TURN = 0x10
    RESET_LOOP = 0x11
    ASYNC_WRITE = 0x12
    ASYNC_ACTIVATE = 0x13
    START_MONITOR = 0x14  # vendor
    STOP_MONITOR = 0x15  # vendor
    DATA_MONITOR = 0x16
    SET_ORIGIN = 0x17
    STOP = 0x18
    SYNC = 0x19
    BOARD_POWER = 0xF3  # vendor


class DataId(IntEnum):
    """data_id of read data and write data, named as in `units.DATA_IDS`."""

    # Appendix A: status, read-only
    VOLTAGE = 1
    CURRENT = 2
    POWER = 3
    TEMPERATURE = 4
    STATUS = 5
    MODEL = 6  # vendor
    FIRMWARE_VERSION = 7  # vendor
    SERIAL_NUMBER = 8  # vendor
    # Appendix B: configuration
    RESPONSE_SWITCH = 33
    SERVO_ID = 34
    CONTROL_MODE = 35  # vendor
    BAUD_RATE = 36
    STALL_PROTECTION_SWITCH = 37
    STALL_POWER_LIMIT = 38
    VOLTAGE_LOWER_LIMIT = 39
    VOLTAGE_UPPER_LIMIT = 40
    TEMPERATURE_THRESHOLD = 41
    POWER_PROTECTION = 42
    CURRENT_PROTECTION = 43
    ACCEL_SWITCH = 44  # vendor
    BRAKE_SPEED = 45  # vendor
    POWER_ON_HOLD_SWITCH = 46
    WHEEL_BRAKE = 47  # vendor
    ANGLE_LIMIT_SWITCH = 48
    SOFT_START_SWITCH = 49
    SOFT_START_TIME = 50
    ANGLE_UPPER_LIMIT = 51
    ANGLE_LOWER_LIMIT = 52
    ANGLE_MID_OFFSET = 53  # vendor


class StopMode(IntEnum):
    """The mode byte of the stop command (section 14.2)."""

    RELEASE = 0x10
    HOLD = 0x11
    DAMPING = 0x12
