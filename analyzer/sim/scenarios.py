"""What the scripted masters send: endless streams of commands and pauses.

A scenario is a generator of `Send` (a command frame and how many response
frames it should get) and `Wait` (a pause, in ms, that a combined scenario
fills with polling). Frames are built with the dissectors' specs.

- polling: data monitor, then read position, round-robin over the servos;
- motion: every kind of move (single- and multi-turn; basic, time- and
  speed-based), sync moves, a sync data monitor, async write and activate,
  the three stop modes, reset loop, set origin, damping and a broadcast move,
  with optional responses switched on every other loop.
"""
from __future__ import annotations

import random
from collections.abc import Iterator, Sequence
from typing import Any, NamedTuple

from dissectors import BY_NAME, DataId, StopMode, build
from dissectors.envelope import BROADCAST
from dissectors.syncasync import SYNC_LENGTHS


class Send(NamedTuple):
    frame: bytes
    expect: int  # response frames the master waits for


class Wait(NamedTuple):
    ms: float


def command(name: str, **fields: Any) -> bytes:
    return build("command", name, **fields)


def sync(inner: str, records: list[dict[str, Any]]) -> bytes:
    cmd = BY_NAME[inner]
    return build("command", "sync", cmd=cmd, length=SYNC_LENGTHS[cmd], count=len(records), records=records)


def polling(servos: Sequence[int]) -> Iterator[Send]:
    while True:
        for name in ("data_monitor", "read_position"):
            for s in servos:
                yield Send(command(name, servo_id=s), 1)


def motion(servos: Sequence[int], seed: int = 0) -> Iterator[Send | Wait]:
    rng = random.Random(seed)
    n = len(servos)
    loop = 0

    def angle(limit: int = 1200) -> int:
        return rng.randrange(-limit, limit + 1, 5)

    while True:
        answers = loop % 2 == 0  # optional responses on in even loops, off in odd ones
        ack = 1 if answers else 0
        for s in servos:
            # Switched on, the write is answered; switched off, it is not.
            yield Send(command("write_data", servo_id=s, data_id=DataId.RESPONSE_SWITCH, value=ack), ack)
        # Single-turn: basic, time-based with ramps, speed-based.
        for s in servos:
            yield Send(command("single_turn_basic", servo_id=s, position=angle(), time=600, power=0), ack)
        yield Wait(700)
        for s in servos:
            yield Send(command("single_turn_time", servo_id=s, position=angle(), time=800, accel=200, decel=200,
                               power=0), ack)
        yield Wait(900)
        for s in servos:
            yield Send(command("single_turn_speed", servo_id=s, position=angle(), speed=rng.randrange(1500, 4001, 100),
                               accel=100, decel=100, power=0), ack)
        yield Wait(1900)
        # Sync: every servo starts at once; then one sync data monitor, answered in record order.
        yield Send(sync("single_turn_time", [
            {"servo_id": s, "position": angle(), "time": 1000, "accel": 150, "decel": 150, "power": 0}
            for s in servos]), ack * n)
        yield Wait(500)
        yield Send(sync("data_monitor", [{"servo_id": s} for s in reversed(servos)]), n)
        yield Wait(600)
        # A long move stopped half way, holding.
        for s in servos:
            yield Send(command("single_turn_time", servo_id=s, position=1500 if s % 2 else -1500, time=2000,
                               accel=100, decel=100, power=0), ack)
        yield Wait(600)
        for s in servos:
            yield Send(command("stop", servo_id=s, mode=StopMode.HOLD, power=0), ack)
        yield Wait(300)
        # Multi-turn out and back, then released, the turns reset and the origin set.
        for s in servos:
            yield Send(command("multi_turn_time", servo_id=s, position=7200 + 900 * s, time=1500, accel=300,
                               decel=300, power=0), ack)
        yield Wait(1600)
        for s in servos:
            yield Send(command("read_multi_turn", servo_id=s), 1)
        for s in servos:
            yield Send(command("stop", servo_id=s, mode=StopMode.RELEASE, power=0), ack)
            yield Send(command("reset_loop", servo_id=s), ack)
            yield Send(command("read_multi_turn", servo_id=s), 1)
        yield Send(sync("multi_turn_speed", [
            {"servo_id": s, "position": -3600, "speed": 3600, "accel": 200, "decel": 200, "power": 0}
            for s in servos]), ack * n)
        yield Wait(2200)
        for s in servos:
            yield Send(command("multi_turn_basic", servo_id=s, position=0, time=800, power=0), ack)
        yield Wait(900)
        # Async: arm every buffer, store one move each, then run them together.
        yield Send(command("async_write"), 0)
        for s in servos:
            yield Send(command("single_turn_time", servo_id=s, position=angle(900), time=700, accel=100,
                               decel=100, power=0), ack)
        yield Wait(300)
        yield Send(command("async_activate", action=0), 0)
        yield Wait(800)
        # Released, damped, origin set, then back to holding.
        for s in servos:
            yield Send(command("stop", servo_id=s, mode=StopMode.RELEASE, power=0), ack)
            yield Send(command("damping", servo_id=s, power=500), ack)
        yield Wait(500)
        for s in servos:
            yield Send(command("stop", servo_id=s, mode=StopMode.RELEASE, power=0), ack)
            yield Send(command("set_origin", servo_id=s, reset=0), ack)
        for s in servos:
            yield Send(command("stop", servo_id=s, mode=StopMode.DAMPING, power=800), ack)
        yield Wait(300)
        # A broadcast move home: every servo moves, none answers.
        yield Send(command("single_turn_basic", servo_id=BROADCAST, position=0, time=800, power=0), 0)
        yield Wait(900)
        loop += 1
