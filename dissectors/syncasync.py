"""Synchronous instruction, asynchronous write and activate (sections 18-20; ERRATA 9-11)."""
from typing import Any

from construct import Array, FixedSized, GreedyBytes, Struct, Switch, this

from .common import pair, u8
from .ids import Cmd
from .modes import DATA_MONITOR
from .position import (
    MULTI_TURN_BASIC,
    MULTI_TURN_SPEED,
    MULTI_TURN_TIME,
    SINGLE_TURN_BASIC,
    SINGLE_TURN_SPEED,
    SINGLE_TURN_TIME,
)

# 18.3 with ERRATA 10: inner command -> its per-servo record layout and length d.
SYNC_INNER = {
    Cmd.SINGLE_TURN_BASIC: SINGLE_TURN_BASIC,
    Cmd.SINGLE_TURN_TIME: SINGLE_TURN_TIME,
    Cmd.SINGLE_TURN_SPEED: SINGLE_TURN_SPEED,
    Cmd.MULTI_TURN_BASIC: MULTI_TURN_BASIC,
    Cmd.MULTI_TURN_TIME: MULTI_TURN_TIME,
    Cmd.MULTI_TURN_SPEED: MULTI_TURN_SPEED,
    Cmd.DATA_MONITOR: DATA_MONITOR,
}
SYNC_LENGTHS: dict[int, int] = {cmd: st.sizeof() for cmd, st in SYNC_INNER.items()}
# The longest sync: 254 servos of the longest record, and cmd, d, n. A longer
# claimed length is a false header, not worth waiting 64 KiB for.
SYNC_MAX_LENGTH = 254 * max(SYNC_LENGTHS.values()) + 3

# Each record is exactly `length` bytes, whatever the inner layout says, so a
# record of the wrong size cannot shift the ones after it. (Switch cases keyed by
# plain ints: construct's compiler writes the keys out with repr().)
SYNC = Struct(
    "cmd" / u8,
    "length" / u8,
    "count" / u8,
    "records" / Array(this.count, FixedSized(this.length, Switch(
        this.cmd, {int(cmd): st for cmd, st in SYNC_INNER.items()}, default=GreedyBytes))),
)


def _sync_check(fields: dict[str, Any], length: int) -> str | None:
    expected = fields["length"] * fields["count"] + 3
    return None if length == expected else f"length {length}, expected d*n+3 = {expected}"


SPECS = [
    # The sync command has no response of its own (18.4); the servos answer as for the inner command.
    *pair(Cmd.SYNC, "sync", "Synchronous Instruction", "18.2", SYNC, None,
          response_type="none", extended=True, check=_sync_check, max_length=SYNC_MAX_LENGTH),
    # ERRATA 11: async write is empty.
    *pair(Cmd.ASYNC_WRITE, "async_write", "Asynchronous Write Instruction", "19.2", Struct(), None,
          response_type="none"),
    *pair(Cmd.ASYNC_ACTIVATE, "async_activate", "Asynchronous Activate Instruction", "20.2",
          Struct("action" / u8), None, response_type="none"),
]
