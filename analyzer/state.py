"""Bus state: per servo, what the traffic has shown so far.

Updated frame by frame from decoded commands and responses; never from the
clock. Follows a change of servo id (data_id 34) and of baud rate (data_id 36).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from analyzer.model import COMMAND, Decoded
from dissectors.envelope import BROADCAST
from dissectors.ids import Cmd, DataId, StopMode

# Commands that move a servo (sections 6-8, 10-12): after one it holds its position.
MOVES = frozenset((Cmd.SINGLE_TURN_BASIC, Cmd.SINGLE_TURN_TIME, Cmd.SINGLE_TURN_SPEED,
                   Cmd.MULTI_TURN_BASIC, Cmd.MULTI_TURN_TIME, Cmd.MULTI_TURN_SPEED))
RELEASED, HOLDING, DAMPING = "released", "holding", "damping"
STOP_STATES = {StopMode.RELEASE: RELEASED, StopMode.HOLD: HOLDING, StopMode.DAMPING: DAMPING}  # section 14.2
# The commands `update` tells apart, looked up once: it runs for every frame, and on Python 3.11
# each look-up of an enum member (Cmd.STOP) costs about 70 ns; seven of them doubled an update.
_ASYNC_WRITE, _ASYNC_ACTIVATE, _WRITE_DATA, _SYNC, _STOP, _DAMPING, _DATA_MONITOR, _READ_DATA = (
    Cmd.ASYNC_WRITE, Cmd.ASYNC_ACTIVATE, Cmd.WRITE_DATA, Cmd.SYNC, Cmd.STOP, Cmd.DAMPING, Cmd.DATA_MONITOR,
    Cmd.READ_DATA)
# The commands whose effect on a servo `_command` follows; any other only makes its servo known.
_CHANGES = MOVES | {_SYNC, _STOP, _DAMPING, _WRITE_DATA}


@dataclass
class Servo:
    servo_id: int
    online: bool | None = None  # None until a response or a missing one says
    last_seen_ns: int | None = None
    position_deg: float | None = None
    turns: int | None = None
    voltage_v: float | None = None
    current_ma: int | None = None
    power_mw: int | None = None
    temperature_c: float | None = None
    status_flags: tuple[str, ...] = ()
    config: dict[int, int] = field(default_factory=dict)  # data_id -> last value read or written
    motion: str | None = None  # RELEASED, HOLDING, DAMPING, or None when not yet seen
    answers_optional: bool | None = None  # the response switch (data_id 33), as known
    buffered: bool = False  # a command waits in its async buffer


@dataclass
class BusState:
    servos: dict[int, Servo] = field(default_factory=dict)
    async_armed: bool = False  # an async write was seen and not yet activated
    baud: int | None = None  # from a baud-rate write (data_id 36)

    def servo(self, servo_id: int) -> Servo:
        s = self.servos.get(servo_id)
        if s is None:
            s = self.servos[servo_id] = Servo(servo_id)
        return s

    def targets(self, d: Decoded) -> list[int]:
        """The servos a command addresses: its id, the sync records' ids, or every known servo."""
        if d.name == "sync":
            return [r["servo_id"] for r in d.fields.get("records", ()) if isinstance(r, dict) and "servo_id" in r]
        if d.servo == BROADCAST:
            return list(self.servos)
        return [] if d.servo is None else [d.servo]

    # -- updates ---------------------------------------------------------
    def update(self, d: Decoded) -> None:
        if d.frame.checksum_ok is not True:
            return  # a damaged frame tells nothing for certain
        if d.frame.kind == COMMAND:
            self._command(d)
        else:
            self._response(d)

    def _command(self, d: Decoded) -> None:
        cmd, f = d.frame.cmd_id, d.fields
        if cmd == _ASYNC_WRITE:
            self.async_armed = True
            return
        if cmd == _ASYNC_ACTIVATE:
            self.async_armed = False
            for s in self.servos.values():
                if s.buffered and f.get("action") == 0:
                    s.motion = HOLDING
                s.buffered = False
            return
        if cmd == _WRITE_DATA and d.servo == BROADCAST and f.get("data_id") == DataId.SERVO_ID:
            return  # every servo to one id: no state to follow (param.servo_id says so)
        if cmd not in _CHANGES:
            # A read or a ping: it changes nothing, but the servo it addresses is known from now on.
            sid = d.servo
            if sid is not None and sid != BROADCAST and sid not in self.servos:
                self.servos[sid] = Servo(sid)
            return
        for sid in self.targets(d):
            s = self.servo(sid)
            if cmd in MOVES or (cmd == _SYNC and f.get("cmd") in MOVES):
                if self.async_armed and cmd in MOVES and not s.buffered:  # what a buffer stores (19.3)
                    s.buffered = True  # stored until activate (section 19)
                else:
                    s.motion = HOLDING
            elif cmd == _STOP:
                if (mode := f.get("mode")) in STOP_STATES:
                    s.motion = STOP_STATES[mode]
            elif cmd == _DAMPING:
                s.motion = DAMPING
            elif cmd == _WRITE_DATA and "value" in f:
                self._config(s, f["data_id"], f["value"], d.units)

    def _config(self, s: Servo, data_id: int, value: int, units: dict[str, Any]) -> None:
        s.config[data_id] = value
        if data_id == DataId.RESPONSE_SWITCH:
            s.answers_optional = value == 1
        elif data_id == DataId.SERVO_ID and value != s.servo_id and 0 <= value <= 254 and value not in self.servos:
            # The servo answers to its new id from now on. (Onto an id already on the bus
            # two servos now share one: what traffic shows next is of both, so keep the one.)
            del self.servos[s.servo_id]
            s.servo_id = value
            self.servos[value] = s
        elif data_id == DataId.BAUD_RATE and units.get("baud") is not None:
            self.baud = units["baud"]

    def _response(self, d: Decoded) -> None:
        if d.servo is None or d.malformed:
            return
        s = self.servo(d.servo)
        s.online = True
        s.last_seen_ns = d.frame.t_ns
        f, u = d.fields, d.units
        if u.get("no_data"):
            return
        if "position" in f:
            s.position_deg = u.get("position_deg")
        if "turns" in f:
            s.turns = f["turns"]
        if d.frame.cmd_id == _DATA_MONITOR:
            s.voltage_v, s.current_ma, s.power_mw = u.get("voltage_v"), f["current"], f["power"]
            s.temperature_c = u.get("temperature_c")
            s.status_flags = tuple(u.get("status_flags", ()))
        elif d.frame.cmd_id == _READ_DATA and "value" in f:
            self._read(s, f["data_id"], f["value"], u)

    def _read(self, s: Servo, data_id: int, value: int, units: dict[str, Any]) -> None:
        # The value's units are derive's (`value_v`, `value_c`, `status_flags`), as for the data monitor.
        if data_id == DataId.VOLTAGE:
            s.voltage_v = units.get("value_v")
        elif data_id == DataId.CURRENT:
            s.current_ma = value
        elif data_id == DataId.POWER:
            s.power_mw = value
        elif data_id == DataId.TEMPERATURE:
            s.temperature_c = units.get("value_c")
        elif data_id == DataId.STATUS:
            s.status_flags = tuple(units.get("status_flags", ()))
        elif data_id >= DataId.RESPONSE_SWITCH:
            s.config[data_id] = value
            if data_id == DataId.RESPONSE_SWITCH:
                s.answers_optional = value == 1

    def answered(self, servo_id: int) -> None:
        """An optional answer came whole from the servo: its response switch is on."""
        self.servo(servo_id).answers_optional = True

    def mark_missing(self, servo_id: int) -> None:
        self.servo(servo_id).online = False
