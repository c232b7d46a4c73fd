"""The filter bar (`/`): the `decode -Y` language, its errors shown at their column, "N of M match"."""
from __future__ import annotations

from typing import Any

from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Vertical
from textual.message import Message
from textual.widgets import Input, Static

from analyzer.filters import FilterError, Predicate, compile_filter
from dissectors import field_names

HINT = "Enter applies the filter (empty: show all), Esc goes back to the list"


class FilterBar(Vertical):
    HELP_TITLE = "Filter bar"
    BINDINGS = [Binding("escape", "leave", "Back to the list", show=False)]
    DEFAULT_CSS = """
    FilterBar { height: auto; }
    FilterBar Input, FilterBar Input:focus { border: none; height: 1; padding: 0 1; }
    FilterBar #filter-status { height: 1; padding: 0 1; color: $text-muted; }
    FilterBar #filter-status.-error { color: $error; }
    """

    class Applied(Message):
        """A filter to apply (`keep` is None: show everything)."""

        def __init__(self, text: str, keep: Predicate | None) -> None:
            super().__init__()
            self.text = text
            self.keep = keep

    class Left(Message):
        """Focus goes back to the list."""

    def __init__(self, **kw: Any) -> None:
        super().__init__(**kw)
        self._names = field_names()
        self._said: tuple[str, bool] = ("", False)

    def compose(self) -> ComposeResult:
        self.input = Input(placeholder="display filter (/), e.g. servo == 1 && cmd == data_monitor, finding, "
                           "!checksum_ok", id="filter-input")
        self._status = Static("", id="filter-status", markup=False)
        yield self.input
        yield self._status

    def status(self, text: str, error: bool = False) -> None:
        if text != HINT:
            self._said = (text, error)
        s = self._status
        s.set_class(error, "-error")
        s.update(text)

    def on_descendant_focus(self) -> None:
        if not self._status.has_class("-error"):
            self.status(HINT)

    def on_descendant_blur(self) -> None:
        self.status(*self._said)  # what was said before the hint

    def on_input_submitted(self, event: Input.Submitted) -> None:
        event.stop()
        text = event.value.strip()
        if not text:
            self.status("")
            self.post_message(self.Applied("", None))
            return
        try:
            keep = compile_filter(text, self._names)
        except FilterError as e:
            # The caret under the column the parser stopped at (columns count from 1).
            lead = len(event.value) - len(event.value.lstrip())
            self.status(" " * (lead + e.column - 1) + f"^ {e.message} (column {e.column})", error=True)
            return
        self.post_message(self.Applied(text, keep))

    def action_leave(self) -> None:
        self.post_message(self.Left())
