"""The status bar: records, indexing progress or live rates, errors, bus load, warnings."""
from __future__ import annotations

import time
from typing import Any

from rich.text import Text
from textual.widget import Widget

from analyzer.index import ERRONEOUS, FrameIndex


class Rates:
    """Frames/s and bus load over the last second, and the running count of erroneous records."""

    def __init__(self, index: FrameIndex, baud: int):
        self.index = index
        self.baud = baud
        self.errors = 0
        self._checked = 0  # records looked at for errors (analysed ones only)
        self._summed = 0  # records whose bytes are counted
        self._window: list[tuple[float, int, int]] = []  # (monotonic, records, bytes)
        self._bytes = 0

    def update(self, now: float | None = None) -> tuple[float, float]:
        """Frames per second and bus load (%) over the last second."""
        now = time.monotonic() if now is None else now
        index, flags, size = self.index, self.index.flags, self.index.size
        upto, count = index.analysed, index.count
        # On the columns, in C: a million records are counted here in a few ms.
        self.errors += sum(map(bool, map(ERRONEOUS.__and__, flags[self._checked:upto])))
        self._bytes += sum(size[self._summed:count])
        self._checked, self._summed = upto, count
        self._window.append((now, count, self._bytes))
        while len(self._window) > 2 and now - self._window[0][0] > 1.0:
            self._window.pop(0)
        t0, n0, b0 = self._window[0]
        dt = now - t0
        if dt <= 0:
            return 0.0, 0.0
        return (count - n0) / dt, 100 * (self._bytes - b0) * 10 / (dt * self.baud)


class StatusBar(Widget):
    """One line, repainted in place: no layout pass for a text that changes 10 times a second."""

    DEFAULT_CSS = "StatusBar { height: 1; background: $panel; color: $text; padding: 0 1; }"

    def __init__(self, **kw: Any) -> None:
        super().__init__(**kw)
        self.text = ""

    def update(self, text: str) -> None:
        if text != self.text:
            self.text = text
            self.refresh()

    def render(self) -> Text:
        return Text(self.text, no_wrap=True, overflow="ellipsis")
