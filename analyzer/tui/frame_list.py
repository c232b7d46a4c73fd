"""The frame list: a line-API ScrollView over the index, one rendered line per visible row.

Nothing exists per frame: `virtual_size` is the row count, `render_line` renders
the rows on screen from the index (its LRU keeps their text, ours their strips).
"""
from __future__ import annotations

from typing import Any, cast

from rich.segment import Segment
from rich.style import Style
from textual import events
from textual.binding import Binding
from textual.cache import LRUCache
from textual.geometry import Size
from textual.reactive import reactive
from textual.scroll_view import ScrollView
from textual.strip import Strip

from analyzer.index import FrameIndex

from .messages import RecordSelected
from .rows import TIME_MODES, Row, Shown, format_time, has_finding, render

# `decode --color`'s SGR colours (text.color_of) as styles; junk and unknown commands have none.
# By a line's SGR colour code; None (no colour) is not in it, so it is PLAIN.
SGR_STYLE: dict[str | None, Style] = {
    "31": Style(color="red", bold=True), "32": Style(color="green"), "33": Style(color="yellow"),
    "34": Style(color="blue"), "35": Style(color="magenta"), "36": Style(color="cyan")}
PLAIN = Style(color="bright_black")
LEVEL_STYLE = {"error": Style(color="red", bold=True), "warning": Style(color="yellow"), "info": Style(color="blue")}
MARK = {"error": "✖", "warning": "▲", "info": "·", "": " "}
CURSOR = Style(bgcolor="#264f78", bold=True)
PARTNER = Style(underline=True, bold=True)
HEADER = f"{'No.':>7} {'Time':>15} {'':1} {'Dir':4}{'Servo':>5}  {'Command':<18} Info"


class FrameList(ScrollView, can_focus=True):
    HELP_TITLE = "Frame list"
    BINDINGS = [
        Binding("up,k", "cursor(-1)", "Previous frame", show=False),
        Binding("down,j", "cursor(1)", "Next frame", show=False),
        Binding("pageup", "page(-1)", "Page up", show=False),
        Binding("pagedown", "page(1)", "Page down", show=False),
        Binding("g,home", "first", "First frame", show=False),
        Binding("G,end", "last", "Last frame (follow)"),
        Binding("n", "finding(1)", "Next finding"),
        Binding("N", "finding(-1)", "Previous finding", show=False),
        Binding("r", "partner", "Command <-> response"),
        Binding("t", "time_mode", "Time format"),
    ]
    DEFAULT_CSS = """
    FrameList { height: 1fr; scrollbar-gutter: stable; overflow-x: hidden; }
    """

    cursor: reactive[int] = reactive(0, repaint=False)
    follow: reactive[bool] = reactive(True, repaint=False)
    time_mode: reactive[str] = reactive("relative")

    def __init__(self, index: FrameIndex, **kw: Any) -> None:
        super().__init__(**kw)
        self.index = index
        self.shown = Shown(index)
        self._strips: LRUCache[tuple[int, str, str, bool], Strip] = LRUCache(1024)
        self.partner: int | None = None  # the record paired with the selected one
        self.painted = False  # set by the first render of a row: the first paint
        self._announced: int | None = None  # the record last told as selected

    # -- model -------------------------------------------------------------
    def set_shown(self, shown: Shown, keep: int | None = None) -> None:
        """Show other records (a filter, or all again), keeping record `keep` selected if shown."""
        self.shown = shown
        if self.follow:  # following the tail goes on in the new list
            self.grow()
        else:
            self.cursor_to(shown.nearest(keep) if keep is not None else 0)
            self.grow()
        self.refresh()

    def grow(self) -> None:
        """The index or the filter has more rows: resize, and follow the tail when on."""
        rows = len(self.shown)
        if self.virtual_size.height != rows:
            self.virtual_size = Size(self.size.width, rows)
        if self.follow and rows:
            self.cursor_to(rows - 1, follow=True)
        elif rows and self.selected != self._announced:
            self._select()
        self.refresh()

    @property
    def selected(self) -> int | None:
        """The selected record (from 0), or None when the list is empty."""
        if not len(self.shown):
            return None
        return self.shown.record(min(self.cursor, len(self.shown) - 1))

    def cursor_to(self, k: int, follow: bool = False) -> None:
        rows = len(self.shown)
        k = max(0, min(k, rows - 1))
        self.follow = follow
        old = self.cursor
        self.cursor = k
        if rows:
            self._select()
        height = self.scrollable_content_region.height or self.size.height
        top = self.scroll_offset.y
        if k < top:
            self.scroll_to(y=k, animate=False, immediate=True)
        elif k >= top + height:
            self.scroll_to(y=k - height + 1, animate=False, immediate=True)
        if old != k:
            self.refresh()

    def _select(self) -> None:
        i = self.selected
        partner = None
        if i is not None and not self.index.is_junk(i):
            ev = self.index.event(i)
            partner = ev.request_in or (ev.response_in[0] if ev.response_in else None)
        self.partner = None if partner is None else partner - 1
        self._announced = i
        self.post_message(RecordSelected(i))

    # -- rendering ---------------------------------------------------------
    def render_line(self, y: int) -> Strip:
        scroll_x, scroll_y = self.scroll_offset
        width = self.size.width
        k = scroll_y + y
        if k >= len(self.shown):
            return Strip.blank(width)
        i = self.shown.record(k)
        state = "cursor" if k == self.cursor else "partner" if i == self.partner else ""
        key = (i, state, self.time_mode, i < self.index.analysed)
        strip = self._strips.get(key)
        if strip is None:
            strip = self._strips[key] = self._line(i, state)
        self.painted = True
        return strip.crop_extend(scroll_x, scroll_x + width, CURSOR if state == "cursor" else None)

    def _line(self, i: int, state: str) -> Strip:
        row = cast(Row, self.index.row(i, render))  # the index caches what `render` made
        level = LEVEL_STYLE.get(row.level)
        base = SGR_STYLE.get(row.color, PLAIN)
        t = format_time(self.index, i, self.time_mode)
        segs = [
            Segment(f"{i + 1:>7} {t:>15} ", base),
            Segment(MARK[row.level], level or base),
            Segment(f" {row.dir:4}{row.servo:>5}  {row.name:<18} ", base),
            Segment(row.info, base),
        ]
        strip = Strip(segs)
        if state == "cursor":
            strip = strip.apply_style(CURSOR)
        elif state == "partner":
            strip = strip.apply_style(PARTNER)
        return strip

    def watch_time_mode(self) -> None:
        self.refresh()

    def on_resize(self) -> None:
        self.virtual_size = Size(self.size.width, len(self.shown))

    # -- actions -------------------------------------------------------------
    def _page(self) -> int:
        return max(1, (self.scrollable_content_region.height or self.size.height) - 1)

    def action_cursor(self, step: int) -> None:
        self.cursor_to(self.cursor + step)

    def action_page(self, step: int) -> None:
        self.cursor_to(self.cursor + step * self._page())

    def action_first(self) -> None:
        self.cursor_to(0)

    def action_last(self) -> None:
        self.cursor_to(len(self.shown) - 1, follow=True)

    def action_finding(self, step: int) -> None:
        k = self.shown.find(self.cursor + step, step, has_finding(self.index))
        if k is None:
            self.notify("no further finding" if step > 0 else "no finding before this one", timeout=2)
        else:
            self.cursor_to(k)

    def action_partner(self) -> None:
        if self.partner is None:
            self.notify("this record is not paired", timeout=2)
            return
        k = self.shown.position(self.partner)
        if k is None:
            self.notify(f"frame {self.partner + 1} is hidden by the filter", timeout=2)
        else:
            self.cursor_to(k)

    def action_time_mode(self) -> None:
        self.time_mode = TIME_MODES[(TIME_MODES.index(self.time_mode) + 1) % len(TIME_MODES)]
        self.notify(f"time: {self.time_mode}", timeout=1.5)

    # -- mouse ---------------------------------------------------------------
    def on_click(self, event: events.Click) -> None:
        offset = event.get_content_offset(self)
        if offset is not None:
            self.cursor_to(self.scroll_offset.y + offset.y)

    def on_mouse_scroll_up(self, event: events.MouseScrollUp) -> None:
        self.follow = False  # looking back: stop following the tail
