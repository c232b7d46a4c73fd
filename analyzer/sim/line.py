"""The shared wire of the virtual bus, in time: who sends what when.

Pure and clock-free: the caller passes the time in. Bytes from the master are
put on the wire as soon as it is free, one character time (10 bits) each,
cut into frames by the analyzer's own splitter, and each good command is given
to every servo at the time its last byte left the wire. Their responses go out
after a turnaround of 0.3-1 ms (plus any injected delay), one frame after the
other in the order the servos were addressed (a sync's record order), each
when the wire is free again: the bus is half duplex, and what would be a
collision on a real bus is serialised here. Bytes with a bad checksum, junk
and responses written by the master reach the sniffer and no servo.

Every byte of the wire is released to the sniffer's outbox, and every
response byte to the master's, at the time its last bit is sent, never
earlier: a reader sees the line's pace. A release comes in runs, each with the
time of its last byte: the bus logs the wire as it is released, not as it is
scheduled. The time is the line's own; the bus holds it back when the host
was too busy to release a byte on time (bus.py).

A pause of 20 characters (at least 2 ms) after the master's last byte ends
whatever frame the servos were still waiting for, as a servo's receive
timeout would, so noise cannot hold the bus up.
"""
from __future__ import annotations

import heapq
import random
from collections import deque
from collections.abc import Iterable, Sequence
from itertools import count
from typing import Any

from analyzer.framing import Splitter
from analyzer.model import COMMAND, Frame, Junk
from analyzer.options import char_ns
from dissectors import UNKNOWN, Cmd, dissect

from .faults import Faults
from .servo import SimServo

TURNAROUND_NS = (300_000, 1_000_000)

Run = tuple[int, bytes]  # (the time its last byte's last bit is sent, contiguous bytes of one segment)


class Outbox:
    """Bytes for one reader, each released when its last bit has been sent."""

    def __init__(self, char: int):
        self.char_ns = char
        self._segments: deque[list[Any]] = deque()  # [start_ns, data, bytes released]

    def add(self, start_ns: int, data: bytes) -> None:
        self._segments.append([start_ns, data, 0])

    def take(self, now_ns: int) -> list[Run]:
        """The bytes due by now_ns: a run per segment they are of, each with the time of its last byte."""
        runs: list[Run] = []
        segments = self._segments
        while segments:
            seg = segments[0]
            start, data, done = seg
            n = min(len(data), max(0, (now_ns - start) // self.char_ns))
            if n > done:
                runs.append((start + n * self.char_ns, data[done:n]))
                seg[2] = n
            if n < len(data):
                break
            segments.popleft()
        return runs

    def next_ns(self) -> int | None:
        """When the next byte is due, or None when there is nothing to send."""
        if not self._segments:
            return None
        start, _, done = self._segments[0]
        due: int = start + (done + 1) * self.char_ns
        return due


class Line:
    def __init__(self, servos: Sequence[SimServo], *, baud: int = 115200, faults: Faults | None = None,
                 rng: random.Random | None = None, turnaround_ns: tuple[int, int] = TURNAROUND_NS):
        self.servos = list(servos)
        self.baud = baud
        self.char_ns = char_ns(baud)
        self.faults = faults
        self._rng = rng or random.Random(0)
        self._turnaround = turnaround_ns
        self.idle_ns = max(20 * self.char_ns, 2_000_000)
        self.to_master = Outbox(self.char_ns)
        self.to_sniffer = Outbox(self.char_ns)
        self._splitter = Splitter(char_ns=self.char_ns)
        self._free_ns = 0  # when the wire is free again
        self._idle_at: int | None = None  # when the servos give up on a partial frame
        self._trains: list[tuple[int, int, list[bytes]]] = []  # (not before, seq, response frames)
        self._last_train_ns = 0  # a servo answers in command order: no train before the one before it
        self._seq = count()
        self.commands = 0  # good commands the servos were given
        self.responses = 0  # response frames put on the wire

    # -- input -------------------------------------------------------------
    def from_master(self, data: bytes, now_ns: int) -> None:
        """Bytes the master wrote, read at now_ns."""
        if not data:
            return
        self._time_out(now_ns)  # a pause that ended a partial frame came before these bytes
        start = max(now_ns, self._free_ns)
        self._put(start, data, response=False)
        end = self._free_ns  # the last byte's last bit
        self._dispatch(self._splitter.feed(data, end))
        self._idle_at = end + self.idle_ns

    def tick(self, now_ns: int) -> tuple[list[Run], list[Run]]:
        """(runs for the master, runs for the sniffer) due by now_ns."""
        self._time_out(now_ns)
        while self._trains and self._trains[0][0] <= now_ns:
            self._send(*heapq.heappop(self._trains))
        return self.to_master.take(now_ns), self.to_sniffer.take(now_ns)

    def next_event_ns(self) -> int | None:
        """The next time something but a byte release is due: a response, a receive timeout."""
        times = [t for t in (self._idle_at, self._trains[0][0] if self._trains else None) if t is not None]
        return min(times) if times else None

    def next_byte_ns(self) -> int | None:
        times = [t for t in (self.to_master.next_ns(), self.to_sniffer.next_ns()) if t is not None]
        return min(times) if times else None

    # -- inside ------------------------------------------------------------
    def _time_out(self, now_ns: int) -> None:
        """The servos' receive timeout: a partial frame ends after a pause."""
        if self._idle_at is not None and now_ns >= self._idle_at:
            self._idle_at = None
            self._dispatch(self._splitter.flush())
            self._splitter = Splitter(char_ns=self.char_ns)

    def _put(self, start: int, data: bytes, *, response: bool) -> None:
        self._free_ns = start + len(data) * self.char_ns
        self.to_sniffer.add(start, data)
        if response:
            self.to_master.add(start, data)

    def _turnaround_ns(self) -> int:
        return self._rng.randint(*self._turnaround)

    def _dispatch(self, items: Iterable[Frame | Junk]) -> None:
        for item in items:
            if (isinstance(item, Junk) or item.kind != COMMAND or item.checksum_ok is not True or item.truncated
                    or item.cmd_id is None or item.t_end_ns is None):
                continue  # a servo acts only on a whole command with a good checksum (the line stamps each)
            d = dissect(item)
            if d.name == UNKNOWN or d.malformed:
                continue
            self.commands += 1
            t = item.t_end_ns
            rank = _record_order(d.fields) if item.cmd_id == Cmd.SYNC else {}
            answers: list[tuple[int, list[bytes]]] = []
            for servo in self.servos:
                sid = servo.servo_id
                frames = servo.handle(item.cmd_id, d.fields, t)
                if frames:
                    answers.append((rank.get(sid, 0), frames))
            answers.sort(key=lambda a: a[0])
            frames = [f for _, fs in answers for f in fs]
            if frames:
                delay = self.faults.delay_ns if self.faults else 0
                self._last_train_ns = max(t + self._turnaround_ns() + delay, self._last_train_ns)
                heapq.heappush(self._trains, (self._last_train_ns, next(self._seq), frames))

    def _send(self, not_before: int, _seq: int, frames: list[bytes]) -> None:
        """Put a train of responses on the wire, one servo after the other."""
        t = not_before
        for frame in frames:
            wire = self.faults.apply(frame) if self.faults else frame
            if wire is None:
                continue
            start = max(t, self._free_ns)
            self._put(start, wire, response=True)
            self.responses += 1
            t = self._free_ns + self._turnaround_ns()


def _record_order(fields: dict[str, Any]) -> dict[int, int]:
    """servo id -> the index of its first record in a sync command."""
    order: dict[int, int] = {}
    for i, record in enumerate(fields.get("records") or ()):
        if isinstance(record, dict) and "servo_id" in record:
            order.setdefault(record["servo_id"], i)
    return order
