"""`--baud auto`: listen at each of the document's eight rates and keep the one whose bytes make frames.

At a wrong rate a UART delivers garbage or framing errors; at the right one the
splitter finds frames with good checksums. Each rate is scored by good frames
against junk bytes. The port is opened once and set to each rate in turn.
"""
from __future__ import annotations

import time
from collections.abc import Callable

import serial

from analyzer.framing import Splitter
from analyzer.model import Frame, Junk
from analyzer.options import char_ns
from dissectors.units import BAUD_CODES

from .serial_port import PortError, _reason, open_port

RATES = tuple(sorted(BAUD_CODES.values(), key=lambda b: (b != 115200, b)))  # the default first
LISTEN_S = 0.5  # at each rate; long enough for a few frames of a polling master
ENOUGH_FRAMES = 5  # stop listening early at a rate this good


class _Score:
    """Good frames and junk bytes so far at one rate; fed read by read, so each byte is split once."""

    def __init__(self, baud: int) -> None:
        self._splitter = Splitter(char_ns=char_ns(baud))
        self.good = self.junk = 0

    def feed(self, data: bytes) -> None:
        self._count(self._splitter.feed(data))

    def flush(self) -> None:
        self._count(self._splitter.flush())

    def _count(self, out: list[Frame | Junk]) -> None:
        self.good += sum(1 for r in out if isinstance(r, Frame) and r.checksum_ok)
        self.junk += sum(len(r.raw) for r in out if not isinstance(r, Frame))


def score(data: bytes, baud: int) -> tuple[int, int]:
    """(frames with a good checksum, junk bytes) that `data` makes at `baud`."""
    s = _Score(baud)
    s.feed(data)
    s.flush()
    return s.good, s.junk


def detect(url: str, warn: Callable[[str], None], listen_s: float = LISTEN_S) -> tuple[int | None, str]:
    """(the best rate or None, one line saying why and how sure). PortError if the port fails."""
    results = []
    # One open for every rate: on a real tty each open() raises DTR and RTS until they are lowered again.
    port = open_port(url, RATES[0], lambda m: None)
    try:
        for baud in RATES:
            port.baudrate = baud
            port.reset_input_buffer()  # what came at the rate before
            s, end = _Score(baud), time.monotonic() + listen_s
            while time.monotonic() < end and s.good < ENOUGH_FRAMES:
                s.feed(port.read(max(1, port.in_waiting)))
            s.flush()
            results.append((s.good * 10 - s.junk, s.good, s.junk, baud))
    except (serial.SerialException, OSError) as e:
        raise PortError(f"{url}: {_reason(e)} (adapter unplugged, or another program reading the port?)") from None
    finally:
        port.close()
    results.sort(key=lambda r: (-r[0], RATES.index(r[3])))
    best, runner = results[0], results[1]
    if best[1] == 0:
        return None, f"no rate gave a frame with a good checksum in {listen_s * len(RATES):.0f} s"
    sure = "sure" if best[1] >= 3 and runner[0] < best[0] else "not sure"
    return best[3], (f"{best[3]} baud: {best[1]} good frames, {best[2]} junk bytes "
                     f"(next best {runner[3]}: {runner[1]} frames, {runner[2]} junk bytes); {sure}")
