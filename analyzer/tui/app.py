"""The App: a frame list over the index with the selected frame's detail, and the Servos,
Findings and Stats tabs. Indexing and filtering run in thread workers that post batched
messages; the screen reads the index as it grows."""
from __future__ import annotations

import os
import threading
import time
from array import array
from enum import Enum
from pathlib import Path
from typing import Final, Literal

from textual import on, work
from textual.app import App, ComposeResult
from textual.binding import Binding
from textual.containers import Vertical
from textual.screen import ModalScreen
from textual.widgets import Footer, Input, Static, TabbedContent, TabPane

from analyzer.errors import UsageError
from analyzer.files import Output, cannot_write, check_outputs
from analyzer.filters import Predicate, compile_filter
from analyzer.index import Builder, FrameIndex
from analyzer.model import ESTIMATED
from analyzer.options import DEFAULT_BAUD, Options
from analyzer.output.pcapng import FrameWriter
from analyzer.sources import Capture

from .detail import Detail
from .filter_bar import FilterBar
from .findings import FindingsTree
from .frame_list import HEADER, FrameList
from .help import HelpScreen, bindings_text
from .messages import Filtered, Indexed, Jump, RecordSelected
from .rows import Shown, run_filter
from .servos import ServosTable, counts
from .stats_view import LiveStats, StatsView
from .status import Rates, StatusBar

REFRESH_S = 0.1  # status and live list: at least 10 times a second
DETAIL_S = 0.5  # while following a live bus, the detail of the newest frame at most this often


class _Nothing(Enum):
    DUE = 0


_NOTHING: Final = _Nothing.DUE  # no record waits for the detail (None is a record: the cursor on none)


class WriteScreen(ModalScreen[str | None]):
    """Ask where to write the frames shown."""

    BINDINGS = [Binding("escape", "cancel", "Cancel")]
    DEFAULT_CSS = """
    WriteScreen { align: center middle; }
    WriteScreen > Vertical { width: 70; height: auto; border: thick $primary; background: $surface; padding: 1 2; }
    """

    def __init__(self, default: str, what: str):
        super().__init__()
        self.default = default
        self.what = what

    def compose(self) -> ComposeResult:
        with Vertical():
            yield Static(f"Write {self.what} to a pcapng file (Enter writes, Esc cancels):")
            yield Input(self.default, id="write-path")

    def on_input_submitted(self, event: Input.Submitted) -> None:
        self.dismiss(event.value.strip() or None)

    def action_cancel(self) -> None:
        self.dismiss(None)


class ConfirmScreen(ModalScreen[bool]):
    """Ask before a file is written over: y writes, n or Esc keeps it."""

    BINDINGS = [Binding("y", "answer(True)", "Write over it"), Binding("n,escape", "answer(False)", "Keep it")]
    DEFAULT_CSS = """
    ConfirmScreen { align: center middle; }
    ConfirmScreen > Static { width: 70; height: auto; border: thick $warning; background: $surface; padding: 1 2; }
    """

    def __init__(self, question: str):
        super().__init__()
        self.question = question

    def compose(self) -> ComposeResult:
        yield Static(f"{self.question} (y/n)", id="confirm")

    def action_answer(self, yes: bool) -> None:
        self.dismiss(yes)


class ViewApp(App[None]):
    TITLE = "servoshark"
    HELP_TITLE = "Everywhere"
    BINDINGS = [
        Binding("q", "quit", "Quit"),
        Binding("slash", "filter", "Filter"),
        Binding("question_mark", "help", "Help"),
        Binding("w", "write", "Write pcapng"),
        Binding("1", "tab('frames')", "Frames tab", show=False),
        Binding("2", "tab('servos')", "Servos tab", show=False),
        Binding("3", "tab('findings')", "Findings tab", show=False),
        Binding("4", "tab('stats')", "Stats tab", show=False),
        Binding("escape", "clear_filter", "Clear the filter", show=False),
    ]
    CSS = """
    #list-header { height: 1; background: $primary-darken-2; color: $text; text-style: bold; }
    TabbedContent { height: 1fr; }
    TabPane { padding: 0; }
    """

    def __init__(self, capture: Capture, *, options: Options | None = None, warnings: list[str] | None = None,
                 clock: bool = True, display_filter: tuple[str, Predicate] | None = None) -> None:
        super().__init__()
        self.capture = capture
        self.display_filter = display_filter  # applied at the start, as if typed in the filter bar
        self.options = options or Options(baud=capture.baud or DEFAULT_BAUD)  # a capture's own rate
        baud = self.baud = self.options.baud
        self.warnings = warnings if warnings is not None else []
        self.clock = clock  # rates in the status bar (off for snapshots: no clock in the view)
        self.live = capture.live is not None
        self.growing = self.live or capture.followed is not None  # a port, or a file still being written
        self.index = FrameIndex()
        self.stats = LiveStats(self.options.char_ns)
        self.rates = Rates(self.index, baud)
        self.builder = Builder(self.index, capture, self.options, warn=self.warnings.append,
                               on_event=self.stats.add, on_rows=self.stats.add_rows)
        self.stats.stats.undecided = self.builder.chain.analyzer.undecided  # what the bounds leave undecided
        self.error: str | None = None  # why the capture stopped early
        self.crash: Exception | None = None  # a bug in the view, which ended it
        self.filter_text = ""
        self._filter_stop = threading.Event()
        self._generation = 0
        self._grown = 0.0  # when the list was last resized to the index
        self._shown_analysed: int | None = None  # the selected record, if shown before its analysis came
        self.started = time.monotonic()
        self._tab_shown = 0.0
        self._due: int | None | Literal[_Nothing.DUE] = _NOTHING  # a record to show in the detail at the next tick
        self._detail_at = 0.0
        self.first_paint_s: float | None = None
        self.indexed_s: float | None = None

    # -- layout --------------------------------------------------------------
    def compose(self) -> ComposeResult:
        # Kept, not queried: a query looks only at the screen on top (help, write).
        self.filter_bar = FilterBar(id="filter")
        self.frame_list = FrameList(self.index, id="list")
        self.detail = Detail(id="detail")
        self.servos = ServosTable(id="servo-table")
        self.findings = FindingsTree(id="findings-tree")
        self.stats_view = StatsView(id="stats-view")
        self.status_bar = StatusBar(id="status")
        self.tabs = TabbedContent(initial="frames")
        yield self.filter_bar
        with self.tabs:
            with TabPane("Frames", id="frames"):
                yield Static(HEADER, id="list-header")
                yield self.frame_list
                yield self.detail
            with TabPane("Servos", id="servos"):
                yield self.servos
            with TabPane("Findings", id="findings"):
                yield self.findings
            with TabPane("Stats", id="stats"):
                yield self.stats_view
        yield self.status_bar
        yield Footer()

    def on_mount(self) -> None:
        self.sub_title = self.capture.name
        fl = self.frame_list
        fl.follow = self.growing
        fl.focus()
        self.index_worker()
        self.set_interval(REFRESH_S, self._tick)
        if self.display_filter is not None:
            self._filter_as_typed(*self.display_filter)
        self._status()

    def _handle_exception(self, error: Exception) -> None:
        """An uncaught exception, in a handler or a worker, ends the app as Textual ends it, without
        its traceback on the terminal: `view` says it in one line and a non-zero status (--debug:
        the traceback)."""
        from textual.worker import WorkerFailed

        cause = error.error if isinstance(error, WorkerFailed) else error
        if self.crash is None:
            self.crash = cause if isinstance(cause, Exception) else error
        super()._handle_exception(error)
        self._exit_renderables.clear()

    # -- indexing --------------------------------------------------------------
    @work(thread=True, name="index")
    def index_worker(self) -> None:
        # A live port's frames show within 50 ms; a file's batches come 4 times a second,
        # so the screen takes little from the indexing (Toolong's batch time).
        def indexed() -> None:
            self.post_message(Indexed())

        self.builder.run(on_batch=indexed, period_s=0.05 if self.growing else 0.25)

    def on_indexed(self, _: Indexed) -> None:
        fl = self.frame_list
        now = time.monotonic()
        # While a file is indexed and the list does not follow its tail, the rows added are below
        # the screen: the list (its scrollbar) is resized once a second, as a repaint of it takes
        # the interpreter from the indexing.
        if self.filter_text == "" and (fl.follow or self.growing or self.index.done or now - self._grown >= 1.0
                                       or len(fl.shown) <= fl.size.height):
            fl.grow()
            self._grown = now
        if self.first_paint_s is None and self.index.count:
            self.call_after_refresh(self._painted)
        if self.index.done and self.indexed_s is None:
            self.indexed_s = time.monotonic() - self.started
            # A read error, or a port that went away: what came before it is kept and shown.
            live = self.capture.live
            self.error = self.builder.error or (live.lost if live is not None else None)
            self._refresh_tab()
        if self._shown_analysed is not None and self._shown_analysed < self.index.analysed:
            self._show_detail(self._shown_analysed)
        self._status()

    def _painted(self) -> None:
        if self.first_paint_s is None and self.frame_list.painted:
            self.first_paint_s = time.monotonic() - self.started
            self.builder.shown.set()  # the indexing goes on at full speed

    def _tick(self) -> None:
        # A followed file too: its last batch is posted only when more comes, which may be never.
        if self.growing and self.filter_text == "":
            self.frame_list.grow()
        if self._due is not _NOTHING and time.monotonic() - self._detail_at >= DETAIL_S:
            self._show_detail(self._due)
            self._due = _NOTHING
        if self.live and time.monotonic() - self._tab_shown >= 1.0:
            # Live counts, once a second (the percentiles sort every value), and new findings.
            if self._active() == "stats" or (self._active() == "findings"
                                             and self.findings.shown != len(self.index.findings)):
                self._refresh_tab()
        self._status()

    def _status(self) -> None:
        idx = self.index
        parts = [self.capture.name]
        shown = len(self.frame_list.shown)
        if self.filter_text:
            parts.append(f"{shown:,} of {idx.count:,} match" + ("" if self._filter_done() else
                                                                  f" (filtering, {self._filter_seen():,} looked at)"))
        else:
            parts.append(f"{idx.count:,} records")
        if self.live and idx.done:
            parts.append("live capture ended")
        elif self.live:
            parts.append("live, following" if self.frame_list.follow else "live, paused (End resumes)")
        elif not idx.done:
            parts.append(f"indexing {self._progress()}")
        if self.error:
            parts.append(f"error: {self.error}")
        if self.warnings:
            parts.append(f"warning: {self.warnings[-1]}")
        parts.append(f"{self.rates.errors:,} errors")
        if self.clock:
            fps, load = self.rates.update()
            if self.live:
                parts.append(f"{fps:,.0f} frames/s, bus load {load:.1f}%")
        else:
            self.rates.update(0.0)
        if self.live and self.capture.timing == ESTIMATED:
            parts.append("timing: estimated from serial reads")
        self.status_bar.update(" | ".join(parts))

    def _progress(self) -> str:
        stream = getattr(self.capture, "_stream", None)
        if stream is None:
            return "..."
        try:
            done, size = stream.tell(), os.fstat(stream.fileno()).st_size
        except (AttributeError, OSError, ValueError):
            return "..."
        return f"{100 * done / size:.0f}%" if size else "..."

    # -- selection and detail ----------------------------------------------------
    def on_record_selected(self, message: RecordSelected) -> None:
        if self.live and self.frame_list.follow:
            self._due = message.i  # following a live bus: the detail keeps up at DETAIL_S, not per frame
            return
        self._due = _NOTHING
        self._show_detail(message.i)
        if self._active() == "servos":
            self._refresh_tab()

    def _show_detail(self, i: int | None) -> None:
        self._detail_at = time.monotonic()
        detail = self.detail
        if i is None:
            detail.show(None)
            self._shown_analysed = None
            return
        detail.show(self.index.event(i))
        self._shown_analysed = i if i >= self.index.analysed else None

    # -- filtering ---------------------------------------------------------------
    def action_filter(self) -> None:
        self.filter_bar.input.focus()

    @on(FilterBar.Left)
    def _leave_filter(self) -> None:
        self.frame_list.focus()

    @on(FilterBar.Applied)
    def _apply(self, message: FilterBar.Applied) -> None:
        self.apply_filter(message.text, message.keep)
        self.frame_list.focus()

    def apply_filter(self, text: str, keep: Predicate | None) -> None:
        self._filter_stop.set()
        self._filter_stop = threading.Event()
        self._generation += 1
        fl = self.frame_list
        keep_selected = fl.selected
        self.filter_text = text
        if keep is None:
            fl.set_shown(Shown(self.index), keep=keep_selected)
        else:
            shown = Shown(self.index, array("i"))
            fl.set_shown(shown, keep=keep_selected)
            self.filter_worker(keep, shown, self._filter_stop, self._generation)
        self.filter_bar.status("" if keep is None else "filtering...")
        self._status()

    @work(thread=True, name="filter")
    def filter_worker(self, keep: Predicate, shown: Shown, stop: threading.Event, generation: int) -> None:
        run_filter(self.index, keep, shown, stop, lambda: self.post_message(Filtered(generation, shown.seen)))

    def on_filtered(self, message: Filtered) -> None:
        if message.generation != self._generation:
            return
        fl = self.frame_list
        before = fl.selected
        fl.grow()
        if before is None and fl.selected is not None:
            fl.cursor_to(0)
        state = "" if self._filter_done() else f" (filtering, {message.seen:,} of {self.index.count:,} looked at)"
        self.filter_bar.status(f"{len(fl.shown):,} of {self.index.count:,} match{state}")
        self._status()

    def _filter_seen(self) -> int:
        return self.frame_list.shown.seen

    def _filter_done(self) -> bool:
        """Every record looked at: of the whole capture, or live, of all analysed so far."""
        seen = self._filter_seen()
        return seen >= self.index.count if self.index.done else self.live and seen >= self.index.analysed

    def action_clear_filter(self) -> None:
        if self.filter_text:
            self.filter_bar.input.value = ""
            self.apply_filter("", None)

    # -- tabs --------------------------------------------------------------------
    def _active(self) -> str:
        return self.tabs.active

    def action_tab(self, tab: str) -> None:
        self.tabs.active = tab

    @on(TabbedContent.TabActivated)
    def _tab_activated(self) -> None:
        self._refresh_tab()
        if self._active() == "frames":
            self.frame_list.focus()

    def _refresh_tab(self) -> None:
        tab = self._active()
        upto = self.frame_list.selected
        if tab == "servos":
            table = self.servos
            if upto is None:
                table.clear()
            else:
                table.show(self.index, upto, self.index.state_at(upto), counts(self.index, upto))
            table.focus()
        elif tab == "findings":
            self._tab_shown = time.monotonic()
            tree = self.findings
            tree.show(self.index)
            tree.focus()
        elif tab == "stats":
            self._tab_shown = time.monotonic()
            self.stats_view.show(self.stats.text(self.capture.name, self.capture.timing, self.baud))

    def on_jump(self, message: Jump) -> None:
        fl = self.frame_list
        if fl.shown.position(message.i) is None:
            self.action_clear_filter()
            self.notify("filter cleared to show the frame", timeout=2)
        self.action_tab("frames")
        fl.cursor_to(fl.shown.position(message.i) or 0)
        fl.focus()

    @on(ServosTable.Chosen)
    def _servo_chosen(self, message: ServosTable.Chosen) -> None:
        text = f"servo == {message.servo}"
        self._filter_as_typed(text, compile_filter(text))
        self.action_tab("frames")

    def _filter_as_typed(self, text: str, keep: Predicate) -> None:
        """A filter from elsewhere (view -Y, a servo chosen): in the bar, and applied."""
        self.filter_bar.input.value = text
        self.apply_filter(text, keep)
        self.filter_bar.status(f"filtering: {text}")

    # -- help, write, quit ---------------------------------------------------------
    def action_help(self) -> None:
        self.push_screen(HelpScreen(bindings_text((ViewApp, FrameList, FindingsTree, ServosTable, FilterBar))))

    def action_write(self) -> None:
        stem = "live" if self.live else "stdin" if self.capture.name == "-" else Path(self.capture.name).stem
        what = f"the {len(self.frame_list.shown):,} frames the filter keeps" if self.filter_text else \
            f"all {self.index.count:,} records"
        default = f"{stem}-{'filtered' if self.filter_text else 'all'}.pcapng"

        def chosen(path: str | None) -> None:
            if not path:
                return
            shown = self.frame_list.shown
            try:  # as decode -w: never the capture being viewed; "-" is not the terminal the view is on
                check_outputs([Output("", path, "pcapng", not_stdout="the view is on standard output")],
                              [self.capture.file_id])
            except UsageError as e:
                self.notify(str(e), severity="error")
                return

            def confirmed(yes: bool | None) -> None:
                if yes:
                    self.write_worker(path, shown)

            if os.path.lexists(path):
                self.push_screen(ConfirmScreen(f"{path} exists: write over it?"), confirmed)
            else:
                confirmed(True)

        self.push_screen(WriteScreen(default, what), chosen)

    @work(thread=True, name="write")
    def write_worker(self, path: str, shown: Shown) -> None:
        """As `decode -w` writes them: a block per record, its findings as comments."""
        index = self.index
        try:
            with open(path, "wb") as f:
                w = FrameWriter(f)
                n = len(shown)
                for k in range(n):
                    w.write(index.event(shown.record(k)))
                w.close()
        except OSError as e:
            self.call_from_thread(self.notify, str(cannot_write(path, e)), severity="error")
            return
        self.call_from_thread(self.notify, f"wrote {n:,} frames to {path}")

    async def action_quit(self) -> None:
        self.stop()
        self.exit()

    def on_unmount(self) -> None:
        self.stop()

    def stop(self) -> None:
        """End the workers; a live port is closed here, which ends its reads at once.
        (A file is closed by its reader when the indexing worker stops taking from it.)"""
        self._filter_stop.set()
        self.builder.stop()
        if self.growing:
            self.capture.stop()
