"""A scripted master: a serial program that runs a scenario against the master pty.

It is a client like any other: it opens the port's path with pyserial, writes
each command, and reads the responses it expects until they are all there or
the response timeout (100 ms, the SDKs' value) has passed. Commands start at
least `interval` apart (section 1.3 recommends 5-10 ms).
"""
from __future__ import annotations

import threading
import time
from collections.abc import Iterator, Sequence

import serial

from analyzer.framing import Splitter
from analyzer.model import RESPONSE, Frame

from . import SCENARIOS
from .scenarios import Send, Wait, motion, polling

MS = 1_000_000
READ_TIMEOUT_S = 0.005


def scenario(name: str, servos: Sequence[int], seed: int = 0) -> tuple[Iterator[Send | Wait], Iterator[Send] | None]:
    """(the main stream, the polling that fills its waits or None) for a scenario name."""
    if name not in SCENARIOS:
        raise ValueError(f"no scenario {name!r} ({', '.join(SCENARIOS)})")
    if name == "polling":
        return polling(servos), None
    if name == "motion":
        return motion(servos, seed), None
    return motion(servos, seed), polling(servos)


class ScriptedMaster:
    def __init__(self, port: str, name: str, servos: Sequence[int], *, baud: int = 115200,
                 interval_ns: int = 7 * MS, timeout_ns: int = 100 * MS, seed: int = 0, start_delay_s: float = 0.0):
        """`start_delay_s`: a pause before the first command, e.g. for a viewer to open the sniffer first."""
        self.port = port
        self.start_delay_s = start_delay_s
        self.name = name
        self.baud = baud
        self.interval_ns = interval_ns
        self.timeout_ns = timeout_ns
        self._main, self._filler = scenario(name, list(servos), seed)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._last_ns = 0
        self._splitter = Splitter()
        self.commands = 0
        self.responses = 0
        self.missing = 0  # expected responses that did not come in time
        self.error: BaseException | None = None

    def start(self) -> ScriptedMaster:
        self._thread = threading.Thread(target=self._run, name=f"servoshark-master-{self.name}", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2)

    def summary(self) -> str:
        return (f"scripted master ({self.name}): {self.commands} commands, {self.responses} responses, "
                f"{self.missing} missing")

    def _run(self) -> None:
        try:
            with serial.Serial(self.port, self.baud, timeout=READ_TIMEOUT_S) as port:
                self.run(port)
        except BaseException as e:  # reported by whoever started the master
            if not self._stop.is_set():
                self.error = e

    def run(self, port: serial.Serial) -> None:
        stop = self._stop
        if self.start_delay_s:
            stop.wait(self.start_delay_s)
        for action in self._main:
            if stop.is_set():
                return
            if isinstance(action, Send):
                self._send(port, action)
                continue
            end = time.monotonic_ns() + round(action.ms * MS)
            if self._filler is None:
                stop.wait(max(0, end - time.monotonic_ns()) / 1e9)
                continue
            while not stop.is_set() and time.monotonic_ns() + self.interval_ns < end:
                self._send(port, next(self._filler))
            stop.wait(max(0, end - time.monotonic_ns()) / 1e9)

    def _send(self, port: serial.Serial, action: Send) -> None:
        wait = self._last_ns + self.interval_ns - time.monotonic_ns()
        if wait > 0:
            self._stop.wait(wait / 1e9)
        if port.in_waiting:
            self._responses(port.read(port.in_waiting))  # late ones: not counted
        self._last_ns = start = time.monotonic_ns()
        port.write(action.frame)
        self.commands += 1
        got = 0
        deadline = start + self.timeout_ns
        while got < action.expect and time.monotonic_ns() < deadline and not self._stop.is_set():
            got += self._responses(port.read(max(1, port.in_waiting)))
        self.responses += min(got, action.expect)
        if not self._stop.is_set():
            self.missing += max(0, action.expect - got)

    def _responses(self, data: bytes) -> int:
        items = self._splitter.feed(data) if data else []
        return sum(1 for i in items if isinstance(i, Frame) and i.kind == RESPONSE and i.checksum_ok)
