"""`--baud auto`: listen at each of the document's eight rates and keep the one whose bytes make frames.

At a wrong rate a UART delivers garbage or framing errors; at the right one the
splitter finds frames with good checksums. Each rate is scored by good frames
against junk bytes.
"""
from __future__ import annotations

import time
from collections.abc import Callable

from analyzer.framing import Splitter
from analyzer.model import Frame
from analyzer.pipeline import char_ns
from dissectors.units import BAUD_CODES

from .serial_port import open_port

RATES = tuple(sorted(BAUD_CODES.values(), key=lambda b: (b != 115200, b)))  # the default first
LISTEN_S = 0.5  # at each rate; long enough for a few frames of a polling master
ENOUGH_FRAMES = 5  # stop listening early at a rate this good


def score(data: bytes, baud: int) -> tuple[int, int]:
    """(frames with a good checksum, junk bytes) that `data` makes at `baud`."""
    sp = Splitter(char_ns=char_ns(baud))
    out = sp.feed(data) + sp.flush()
    good = sum(1 for r in out if isinstance(r, Frame) and r.checksum_ok)
    junk = sum(len(r.raw) for r in out if not isinstance(r, Frame))
    return good, junk


def detect(url: str, warn: Callable[[str], None], listen_s: float = LISTEN_S) -> tuple[int | None, str]:
    """(the best rate or None, one line saying why and how sure)."""
    results = []
    for baud in RATES:
        port = open_port(url, baud, lambda m: None)
        data, end = b"", time.monotonic() + listen_s
        try:
            while time.monotonic() < end:
                data += port.read(max(1, port.in_waiting))
                if score(data, baud)[0] >= ENOUGH_FRAMES:
                    break
        finally:
            port.close()
        good, junk = score(data, baud)
        results.append((good * 10 - junk, good, junk, baud))
    results.sort(key=lambda r: (-r[0], RATES.index(r[3])))
    best, runner = results[0], results[1]
    if best[1] == 0:
        return None, f"no rate gave a frame with a good checksum in {listen_s * len(RATES):.0f} s"
    sure = "sure" if best[1] >= 3 and runner[0] < best[0] else "not sure"
    return best[3], (f"{best[3]} baud: {best[1]} good frames, {best[2]} junk bytes "
                     f"(next best {runner[3]}: {runner[1]} frames, {runner[2]} junk bytes); {sure}")
