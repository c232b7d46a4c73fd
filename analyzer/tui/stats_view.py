"""The Stats tab: what `servoshark stats` prints, histograms drawn, counted as the index fills."""
from __future__ import annotations

import io
import threading

from textual.app import ComposeResult
from textual.containers import VerticalScroll
from textual.widgets import Static

from analyzer.index import FrameIndex
from analyzer.model import Event
from analyzer.output.stats import Stats, write_text


class LiveStats:
    """`Stats` fed from the indexing thread and read from the UI's, one at a time."""

    def __init__(self, char_ns: int):
        self.stats = Stats(char_ns)
        self._lock = threading.Lock()

    def add(self, ev: Event) -> None:
        with self._lock:
            self.stats.add(ev)

    def add_rows(self, index: FrameIndex, lo: int, hi: int) -> None:
        """The records the plain lane wrote (no Event: Stats.add_rows counts them from the columns)."""
        with self._lock:
            self.stats.add_rows(index, lo, hi)

    def text(self, capture: str, timing: str, baud: int) -> str:
        with self._lock:
            doc = self.stats.document(capture, timing, baud)
        out = io.StringIO()
        write_text(doc, out)
        return out.getvalue()


class StatsView(VerticalScroll):
    DEFAULT_CSS = "StatsView { height: 1fr; padding: 0 1; }"

    def compose(self) -> ComposeResult:
        yield Static("", id="stats-text")

    def show(self, text: str) -> None:
        self.query_one("#stats-text", Static).update(text)
