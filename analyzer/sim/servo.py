"""One simulated servo: commands in, response frames out, with a clock passed in.

`SimServo.handle(cmd_id, fields, t_ns)` takes a command as the dissectors
decode it (the document's field names, raw wire values) and the time its last
byte left the wire, and returns the response frames the servo sends, built
with `dissectors.build`. Nothing here reads a clock or sleeps, so a test can
step through a move in simulated time.

What it models:
- addressing: its own id, and broadcast 0xFF for every action (applied, never
  answered; reads and pings to 0xFF are ignored);
- fixed responses always (ping, read data, read position, read multi-turn,
  data monitor), optional ones only while data_id 33 is 1. The switch is
  consulted after the command took effect, so writing 33 = 1 is answered and
  writing 33 = 0 is not. A write of data_id 34 is answered from the old id,
  then the servo answers to the new one;
- moves along the commanded profile (analyzer/sim/profile.py), single-turn
  (+/-1800, clamped to the angle limits when data_id 48 is on) and multi-turn
  (+/-3,686,400); a move out of range, a speed of 0, a stop mode other than
  0x10/0x11/0x12, and set origin, reset loop or damping outside the released
  state (sections 15-17) are refused: result 0x00 and status bit 1, which the
  next good command clears;
- stop (release, hold, damping), damping control, set origin (the position
  becomes 0), reset loop (the position modulo one turn, keeping its sign,
  section 15's 489.9 -> 129.9 deg);
- the async buffer (sections 19-20): an async write arms it, the next move to
  this servo is stored (and acknowledged as the move would be), a second one
  runs at once, activate 0 runs the stored one, 1 drops it, both disarm;
- sync (section 18): the servo runs its own record(s); a sync data monitor is
  answered like a data monitor;
- read data for every data_id of dissectors/units.py, write data of the
  writable ones within their ranges (config.py); data_ids it does not know are
  not answered;
- status: bit 0 while moving, bit 1 after a refused command, and the
  protection bits the sensors raise (telemetry.py);
- the vendor-only commands with a servo id (ERRATA "Beyond the document")
  answered as the registry says: the 32-byte user data block is kept, read
  and reset; wheel mode is acknowledged and leaves position control (the
  wheel's turning itself is not modelled).

What it does not: wheel rotation, stall detection and
stall protection, soft start, torque and load (a move always takes its
commanded time, whatever the power), a real change of line rate after a
write of data_id 36 (the value is kept and read back; the bus keeps its rate),
position drift while released.
"""
from __future__ import annotations

import math
import random
from collections.abc import Callable
from functools import partial
from typing import Any

from analyzer.state import DAMPING, HOLDING, MOVES, RELEASED, STOP_STATES
from dissectors import REGISTRY, Cmd, DataId, build
from dissectors.envelope import BROADCAST
from dissectors.syncasync import SYNC_INNER

from . import profile
from .config import ConfigTable
from .telemetry import Readings, Telemetry

USER_DATA_SIZE = 32  # the vendor's user data block
SINGLE_TURN = frozenset((Cmd.SINGLE_TURN_BASIC, Cmd.SINGLE_TURN_TIME, Cmd.SINGLE_TURN_SPEED))
SINGLE_TURN_LIMIT = 1800  # 0.1 deg, sections 6-8
MULTI_TURN_LIMIT = 3_686_400  # 0.1 deg, ERRATA 5
TURN = 3600  # 0.1 deg
EXECUTING, EXECUTION_ERROR = 1 << 0, 1 << 1  # appendix A, data_id 5


def single_turn(position: int) -> int:
    """A position as the single-turn read reports it: within +/-1800, wrapped by whole turns."""
    if -SINGLE_TURN_LIMIT <= position <= SINGLE_TURN_LIMIT:
        return position
    return (position + SINGLE_TURN_LIMIT) % TURN - SINGLE_TURN_LIMIT


class SimServo:
    def __init__(self, servo_id: int = 0, *, position: float = 0, seed: int | None = None, t_ns: int = 0,
                 **config: int):
        """`config` overrides factory values by data_id name, e.g. response_switch=1."""
        self.config = ConfigTable(servo_id, **config)
        self._rng = random.Random(servo_id if seed is None else seed)
        self.telemetry = Telemetry(self._rng)
        self._position = float(position)  # 0.1 deg, multi-turn, when no move is under way
        self._profile: profile.Profile | None = None
        self.state = HOLDING if self.config[DataId.POWER_ON_HOLD_SWITCH] else RELEASED
        self._damping_mw = 0
        self._power_mw = 0  # execution power asked for by the last move or stop (0: the limit)
        self.armed = False  # an async write was seen, activate not yet
        self.buffered: tuple[int, dict[str, Any]] | None = None  # the stored move
        self.error = False  # status bit 1
        self._t_ns = t_ns
        self._handlers: dict[int, Callable[[dict[str, Any], int], object]] = {
            Cmd.PING: self._ping,
            Cmd.READ_DATA: self._read_data,
            Cmd.WRITE_DATA: self._write_data,
            Cmd.DAMPING: self._damping,
            Cmd.READ_POSITION: self._read_position,
            Cmd.READ_MULTI_TURN: self._read_multi_turn,
            Cmd.RESET_LOOP: self._reset_loop,
            Cmd.DATA_MONITOR: self._data_monitor,
            Cmd.SET_ORIGIN: self._set_origin,
            Cmd.STOP: self._stop,
            Cmd.WHEEL_MODE: self._wheel_mode,
            Cmd.RESET_USER_DATA: self._reset_user_data,
            Cmd.READ_USER_DATA: self._read_user_data,
            Cmd.WRITE_USER_DATA: self._write_user_data,
            **{cmd: partial(self._move, cmd) for cmd in MOVES},
        }
        self._user_data = bytes(USER_DATA_SIZE)

    # -- what the servo is doing -----------------------------------------
    @property
    def servo_id(self) -> int:
        return self.config[DataId.SERVO_ID]

    @property
    def answers(self) -> bool:
        """The response switch (data_id 33)."""
        return self.config[DataId.RESPONSE_SWITCH] == 1

    def position(self, t_ns: int) -> float:
        """Where the servo is at t_ns, 0.1 deg, multi-turn."""
        if self._profile is not None:
            return self._profile.position(t_ns)
        return self._position

    def moving(self, t_ns: int) -> bool:
        return self._profile is not None and self._profile.moving(t_ns)

    def readings(self, t_ns: int) -> Readings:
        t = self._advance(t_ns)
        speed = self._profile.speed(t) if self._profile is not None else 0.0
        return self.telemetry.sample(self.state, speed, self._damping_mw, self._power_limit(self._power_mw),
                                     self.config)

    def status(self, t_ns: int, readings: Readings | None = None) -> int:
        readings = readings or self.readings(t_ns)
        return (EXECUTING if self.moving(t_ns) else 0) | (EXECUTION_ERROR if self.error else 0) | readings.flags

    def _advance(self, t_ns: int) -> int:
        """Move the servo's own time on to t_ns (never back) and finish a move that has ended."""
        t = max(t_ns, self._t_ns)
        self._t_ns = t
        if self._profile is not None and t >= self._profile.end_ns:
            self._position, self._profile = self._profile.p1, None
        self.telemetry.advance(t)
        return t

    def _freeze(self, t: int) -> None:
        self._position, self._profile = self.position(t), None

    def _power_limit(self, power: int) -> int:
        """Sections 6-16: a power of 0, or above the power protection value, runs at that value."""
        limit = self.config[42]
        return min(power, limit) if power else limit

    # -- commands --------------------------------------------------------
    def handle(self, cmd_id: int, fields: dict[str, Any], t_ns: int) -> list[bytes]:
        """The response frames for a command whose last byte was on the wire at t_ns."""
        t = self._advance(t_ns)
        if cmd_id == Cmd.ASYNC_WRITE:
            self.armed = True
            return []
        if cmd_id == Cmd.ASYNC_ACTIVATE:
            self._activate(fields, t)
            return []
        if cmd_id == Cmd.SYNC:
            return self._sync(fields, t)
        handler = self._handlers.get(cmd_id)
        target = fields.get("servo_id")
        sid = self.servo_id
        if handler is None or (target != sid and target != BROADCAST):
            return []
        if REGISTRY[("command", cmd_id)].response == "fixed":
            answer = handler(fields, t) if target == sid else None
            return [build("response", cmd_id, answer)] if isinstance(answer, dict) else []
        ok = bool(handler(fields, t))
        self.error = not ok
        if target == BROADCAST or not self.answers:
            return []
        if cmd_id == Cmd.WRITE_DATA:
            return [build("response", cmd_id, servo_id=sid, data_id=fields["data_id"], result=int(ok))]
        return [build("response", cmd_id, servo_id=sid, result=int(ok))]

    def _ping(self, f: dict[str, Any], t: int) -> dict[str, Any]:
        return {"servo_id": self.servo_id}

    def _read_position(self, f: dict[str, Any], t: int) -> dict[str, Any]:
        return {"servo_id": self.servo_id, "position": single_turn(round(self.position(t)))}

    def _read_multi_turn(self, f: dict[str, Any], t: int) -> dict[str, Any]:
        p = round(self.position(t))
        return {"servo_id": self.servo_id, "position": p, "turns": int(p / TURN)}

    def _data_monitor(self, f: dict[str, Any], t: int) -> dict[str, Any]:
        r = self.readings(t)
        p = round(self.position(t))
        return {"servo_id": self.servo_id, "voltage": r.voltage, "current": r.current, "power": r.power,
                "temperature": r.temperature, "status": self.status(t, r), "position": p, "turns": int(p / TURN)}

    def read(self, data_id: int, t_ns: int) -> int | None:
        """The value read data returns for data_id, None for one the servo does not know."""
        if DataId.VOLTAGE <= data_id <= DataId.STATUS:
            r = self.readings(t_ns)
            return (r.voltage, r.current, r.power, r.temperature, self.status(t_ns, r))[data_id - DataId.VOLTAGE]
        return self.config.read(data_id)

    def _read_data(self, f: dict[str, Any], t: int) -> dict[str, Any] | None:
        value = self.read(f["data_id"], t)
        if value is None:
            return None
        return {"servo_id": self.servo_id, "data_id": f["data_id"], "value": value}

    def _write_data(self, f: dict[str, Any], t: int) -> bool:
        value = f.get("value")
        return isinstance(value, int) and self.config.write(f["data_id"], value)

    def _move(self, cmd_id: int, f: dict[str, Any], t: int) -> bool:
        if self.armed and self.buffered is None:
            self.buffered = (cmd_id, dict(f))  # section 19: stored until activate
            return True
        return self.start_move(cmd_id, f, t)

    def start_move(self, cmd_id: int, f: dict[str, Any], t: int) -> bool:
        target = f["position"]
        single = cmd_id in SINGLE_TURN
        if abs(target) > (SINGLE_TURN_LIMIT if single else MULTI_TURN_LIMIT):
            return False
        if single and self.config[DataId.ANGLE_LIMIT_SWITCH]:
            target = max(self.config[DataId.ANGLE_LOWER_LIMIT], min(self.config[DataId.ANGLE_UPPER_LIMIT], target))
        p0 = self.position(t)
        if cmd_id in (Cmd.SINGLE_TURN_BASIC, Cmd.MULTI_TURN_BASIC):
            prof = profile.basic(p0, target, t, f["time"])
        elif cmd_id in (Cmd.SINGLE_TURN_TIME, Cmd.MULTI_TURN_TIME):
            prof = profile.timed(p0, target, t, f["time"], f["accel"], f["decel"])
        else:
            if f["speed"] == 0:
                return False
            prof = profile.by_speed(p0, target, t, f["speed"], f["accel"], f["decel"])
        self._position, self._profile = p0, prof
        self.state = HOLDING
        self._power_mw = f["power"]
        self._advance(t)  # a move of time 0 is over at once
        return True

    def _stop(self, f: dict[str, Any], t: int) -> bool:
        state = STOP_STATES.get(f["mode"])
        if state is None:
            return False
        self._freeze(t)
        self.state = state
        self._power_mw = f["power"]
        self._damping_mw = self._power_limit(f["power"]) if state == DAMPING else 0
        return True

    def _damping(self, f: dict[str, Any], t: int) -> bool:
        # Section 16: only in the released or damping state.
        if self.state == HOLDING or self.moving(t):
            return False
        self.state = DAMPING
        self._damping_mw = self._power_limit(f["power"])
        return True

    def _set_origin(self, f: dict[str, Any], t: int) -> bool:
        # Section 17: only when released; the current position becomes 0.
        if self.state != RELEASED:
            return False
        self._position = 0.0
        return True

    def _wheel_mode(self, f: dict[str, Any], t: int) -> bool:
        self._freeze(t)  # out of position control; the wheel's turning is not modelled
        self.state = HOLDING
        return True

    def _reset_user_data(self, f: dict[str, Any], t: int) -> bool:
        self._user_data = bytes(USER_DATA_SIZE)
        return True

    def _read_user_data(self, f: dict[str, Any], t: int) -> dict[str, Any]:
        return {"servo_id": self.servo_id, "data": self._user_data.hex()}

    def _write_user_data(self, f: dict[str, Any], t: int) -> bool:
        self._user_data = bytes.fromhex(f["data"]) if isinstance(f["data"], str) else bytes(f["data"])
        return True

    def _reset_loop(self, f: dict[str, Any], t: int) -> bool:
        # Section 15: only when released; 489.9 deg reads 129.9 deg afterwards.
        if self.state != RELEASED:
            return False
        self._position = math.fmod(self._position, TURN)
        return True

    def _activate(self, f: dict[str, Any], t: int) -> None:
        action = f.get("action")
        if action not in (0, 1):
            return  # not an action of section 20: the buffer stays as it is
        stored, self.buffered, self.armed = self.buffered, None, False
        if action == 0 and stored is not None:
            self.error = not self.start_move(stored[0], stored[1], t)

    def _sync(self, f: dict[str, Any], t: int) -> list[bytes]:
        inner = f.get("cmd")
        if inner not in SYNC_INNER:
            return []
        out = []
        for record in f.get("records") or ():
            if not isinstance(record, dict) or record.get("servo_id") != self.servo_id:
                continue
            if inner == Cmd.DATA_MONITOR:
                out.append(build("response", Cmd.DATA_MONITOR, self._data_monitor(record, t)))
                continue
            ok = self.start_move(inner, record, t)
            self.error = not ok
            if self.answers:
                out.append(build("response", inner, servo_id=self.servo_id, result=int(ok)))
        return out
