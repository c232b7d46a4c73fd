"""The frame index: random access to every record of a capture, in about 50 bytes a record.

One pass of the pipeline fills it (DESIGN "Frame index"): a record is appended as
soon as the splitter and dissector yield it, so a frame is readable at once even
while its answer is pending; its pairing and findings are filled in when its Event
comes out of analysis, which runs behind. Per record it keeps compact columns
(`array`, no Python object per record); the capture's bytes are kept once per
channel, and record i is re-dissected from them when asked for.

One thread writes (`Builder.run`), any number read. A reader sees `count`
records and `analysed` analysed ones: both are raised only after the columns
they cover are written, so whatever a reader indexes below them is whole.

Bus state as of record i is the state after records 1..i, from a checkpoint
taken every CHECKPOINT records and the records since it replayed: the live
analyzer's state runs ahead of what it has written out, so it is never read.
"""
from __future__ import annotations

import copy
import dataclasses
import threading
import time
from array import array
from collections import OrderedDict
from collections.abc import Callable, Iterable, Iterator
from typing import TYPE_CHECKING, Any

from dissectors import dissect

from .model import RECORD_KINDS, Chunk, Decoded, Event, Finding, Frame, Junk, Tick
from .options import DEFAULT_BAUD, Options
from .pipeline import Chain
from .sources import Capture
from .state import BusState

if TYPE_CHECKING:
    from .lane import Lane

# Record kinds (column `kind`): a frame's direction, or a junk run's reason.
KINDS = RECORD_KINDS
_KIND = {k: i for i, k in enumerate(KINDS)}
JUNK_KINDS = 2  # kind >= this is junk

# Bits of column `flags`.
(CHECKSUM_OK, CHECKSUM_BAD, TRUNCATED, MALFORMED, UNDOCUMENTED, FINDINGS, ERRORS, AT_END) = (1 << b for b in range(8))
ERRONEOUS = ERRORS | CHECKSUM_BAD  # a record the views count as an error: a finding of one, or a bad checksum
# Columns made on the first record that needs them (a sample clock's bounds have width 0): how far
# the bounds of a frame's times and of a response's latency are from their values, a frame's pause.
# "interval" is a command's interval plus 1 (0: none).
WIDTHS = ("t_lo", "t_hi", "end_lo", "end_hi", "lat_lo", "lat_hi", "gap", "gap_lo", "gap_hi", "interval", "int_lo",
          "int_hi")
_BIG = -1  # in a width column: does not fit, see _odd

NO_TIME = -(1 << 63)  # `t`: the capture has no time
_U32 = 0xFFFFFFFF  # `dur`: does not fit, see _odd
_NONE = -1  # cmd_id, servo, length, latency, response count: not known / not applicable
CHECKPOINT = 1024  # records between two bus-state checkpoints
ROWS = 4096  # rendered rows kept (LRU)


class FrameIndex:
    def __init__(self) -> None:
        self.offset = array("q")  # of the first byte in its channel's stream
        self.size = array("I")  # bytes
        self.t = array("q")  # first byte, ns, or NO_TIME
        self.dur = array("I")  # last byte's time less the first's
        self.channel = array("B")
        self.kind = array("B")
        self.flags = array("H")
        self.cmd_id = array("h")
        self.servo = array("h")
        self.length = array("i")  # content length from the length byte(s)
        # On a response the command it answers, on a command its first response (0: none).
        self.pair = array("i")
        self.responses = array("h")  # on a command: how many (-1: expects none)
        self.latency = array("i")  # ns, -1: none (beyond 2 s: in _odd)
        self.findings: dict[int, tuple[Finding, ...]] = {}  # record number -> its findings (few have any)
        self._more: dict[int, tuple[int, ...]] = {}  # record number -> responses, for commands with several
        self._odd: dict[tuple[str, int], int | None] = {}  # (column, number) -> a value its column cannot hold
        self.widths: dict[str, array[int]] = {}  # of WIDTHS, those some record needed
        self.streams: dict[int, bytearray] = {}  # channel -> every byte it carried
        self.count = 0  # records readable: published after their columns
        self.analysed = 0  # records whose analysis is in: published after it
        self.done = False  # the capture has ended and everything is analysed
        self._state = BusState()
        self._checkpoints: list[BusState] = []  # state before record k * CHECKPOINT + 1
        self._rows: OrderedDict[int, tuple[Any, ...]] = OrderedDict()
        self._rows_lock = threading.Lock()

    def __len__(self) -> int:
        return self.count

    # -- writing (one thread) ---------------------------------------------------
    def tee(self, chunks: Iterable[Chunk]) -> Iterator[Chunk]:
        """The chunks, unchanged, with their bytes kept: a record's offset points into them."""
        streams = self.streams
        channel, s = -1, bytearray()  # the last chunk's channel and stream, looked up again on a change
        for c in chunks:
            if c.data:
                if c.channel != channel:
                    channel = c.channel
                    s = streams.setdefault(channel, bytearray())
                s += c.data
            yield c

    def add(self, item: Decoded | Junk) -> None:
        """Append a record from `decode`, in order."""
        i = self.count
        rec: Frame | Junk
        if isinstance(item, Decoded):
            rec, kind = item.frame, _KIND[item.frame.kind]
        else:
            rec, kind = item, _KIND[item.reason]
        if rec.n != i + 1:
            raise ValueError(f"record {rec.n} added as number {i + 1}")
        if i % CHECKPOINT == 0:
            self._checkpoints.append(copy.deepcopy(self._state))
        self.offset.append(rec.offset)
        self.size.append(len(rec.raw))
        self.t.append(NO_TIME if rec.t_ns is None else rec.t_ns)
        t, te = rec.t_ns, rec.t_end_ns
        if t is not None and te is not None and 0 <= te - t < _U32:
            self.dur.append(te - t)
        elif t is None and te is None:
            self.dur.append(0)
        else:
            self._odd[("dur", rec.n)] = te
            self.dur.append(_U32)
        self.channel.append(rec.channel)
        self.kind.append(kind)
        flags = 0
        if isinstance(item, Decoded):
            f = item.frame
            flags = ((CHECKSUM_OK if f.checksum_ok else CHECKSUM_BAD if f.checksum_ok is False else 0)
                     | (TRUNCATED if f.truncated else 0) | (MALFORMED if item.malformed else 0)
                     | (0 if item.documented else UNDOCUMENTED) | (AT_END if f.at_end else 0))
            t, te = f.t_ns, f.t_end_ns
            # A sample clock's frames (width 0, no pause) leave the width columns unmade.
            if self.widths or f.gap_hi_ns or (t is not None and not (
                    f.t_lo_ns == f.t_hi_ns == t and f.end_lo_ns == f.end_hi_ns == te)):
                put = self._put
                if t is not None and te is not None:
                    put("t_lo", i, t - (f.t_lo_ns if f.t_lo_ns is not None else t))
                    put("t_hi", i, (f.t_hi_ns if f.t_hi_ns is not None else t) - t)
                    put("end_lo", i, te - (f.end_lo_ns if f.end_lo_ns is not None else te))
                    put("end_hi", i, (f.end_hi_ns if f.end_hi_ns is not None else te) - te)
                put("gap", i, f.gap_ns)
                put("gap_lo", i, f.gap_lo_ns)
                put("gap_hi", i, f.gap_hi_ns)
            self.cmd_id.append(_NONE if f.cmd_id is None else f.cmd_id)
            self.servo.append(_NONE if item.servo is None else item.servo)
            self.length.append(_NONE if f.length is None else f.length)
            self._state.update(item)
        else:
            self.cmd_id.append(_NONE)
            self.servo.append(_NONE)
            self.length.append(_NONE)
        self.flags.append(flags)
        self.pair.append(0)
        self.responses.append(_NONE)
        self.latency.append(_NONE)
        self.count = i + 1  # last: the record is whole

    def complete(self, ev: Event) -> None:
        """Fill in what analysis found for a record already added (Events come out in order)."""
        n = ev.n
        i = n - 1
        if ev.request_in is not None:
            self.pair[i] = ev.request_in
        if ev.response_in is not None:
            self.responses[i] = len(ev.response_in)
            if ev.response_in:
                self.pair[i] = ev.response_in[0]
            if len(ev.response_in) > 1:
                self._more[n] = tuple(ev.response_in)
        lat = ev.latency_ns
        if lat is not None:
            if 0 <= lat < 0x7FFFFFFF:
                self.latency[i] = lat
            else:
                self._odd[("latency", n)] = lat
            lo, hi = ev.latency_lo_ns, ev.latency_hi_ns
            self._put("lat_lo", i, lat - (lat if lo is None else lo))
            self._put("lat_hi", i, (lat if hi is None else hi) - lat)
        interval = ev.interval_ns
        if interval is not None:
            lo, hi = ev.interval_lo_ns, ev.interval_hi_ns
            self._put("interval", i, interval + 1)
            self._put("int_lo", i, interval - (interval if lo is None else lo))
            self._put("int_hi", i, (interval if hi is None else hi) - interval)
        if ev.findings:
            self.findings[n] = tuple(ev.findings)
            errors = any(f.severity == "error" for f in ev.findings)
            self.flags[i] |= FINDINGS | (ERRORS if errors else 0)
        with self._rows_lock:
            self._rows.pop(i, None)  # its row shows pairing and marks now
        self.analysed = n  # last

    def _put(self, name: str, i: int, value: int) -> None:
        """Record i's value in width column `name`, made when the first value that is not 0 comes."""
        col = self.widths.get(name)
        if col is None:
            if not value:
                return
            col = self.widths[name] = array("i")
        while len(col) <= i:
            col.append(0)
        if 0 <= value < 0x7FFFFFFF:
            col[i] = value
        else:
            col[i] = _BIG
            self._odd[(name, i + 1)] = value

    def width(self, name: str, i: int) -> int:
        """Record i's value in width column `name` (0 where none was needed)."""
        col = self.widths.get(name)
        if col is None or i >= len(col):
            return 0
        v = col[i]
        return v if v != _BIG else self._odd[(name, i + 1)] or 0

    # -- reading (any thread) ---------------------------------------------------
    def raw(self, i: int) -> bytes:
        off = self.offset[i]
        return bytes(self.streams[self.channel[i]][off : off + self.size[i]])

    def t_ns(self, i: int) -> int | None:
        t = self.t[i]
        return None if t == NO_TIME else t

    def t_end_ns(self, i: int) -> int | None:
        d = self.dur[i]
        if d == _U32:
            return self._odd.get(("dur", i + 1))
        t = self.t[i]
        return None if t == NO_TIME else t + d

    def is_junk(self, i: int) -> bool:
        return self.kind[i] >= JUNK_KINDS

    def item(self, i: int) -> Decoded | Junk:
        """Record i (from 0) as `decode` yielded it, re-dissected from its bytes."""
        n, kind, raw = i + 1, self.kind[i], self.raw(i)
        if kind >= JUNK_KINDS:
            return Junk(n, self.t_ns(i), self.t_end_ns(i), raw, KINDS[kind], self.channel[i], self.offset[i])
        flags, cmd_id, length = self.flags[i], self.cmd_id[i], self.length[i]
        ok = True if flags & CHECKSUM_OK else False if flags & CHECKSUM_BAD else None
        t, te = self.t_ns(i), self.t_end_ns(i)
        w = self.width
        t_lo = t_hi = end_lo = end_hi = None
        if t is not None and te is not None:
            t_lo, t_hi, end_lo, end_hi = t - w("t_lo", i), t + w("t_hi", i), te - w("end_lo", i), te + w("end_hi", i)
        return dissect(Frame(n, t, te, raw, KINDS[kind], None if cmd_id == _NONE else cmd_id,
                             None if length == _NONE else length, ok, self.channel[i], bool(flags & TRUNCATED),
                             w("gap", i), self.offset[i], bool(flags & AT_END), t_lo, t_hi, end_lo, end_hi,
                             w("gap_lo", i), w("gap_hi", i)))

    def event(self, i: int) -> Event:
        """Record i with its analysis as far as it is known (all of it once i < analysed)."""
        ev = Event(self.item(i))
        n = i + 1
        count = self.responses[i]
        if count != _NONE:
            ev.response_in = list(self._more.get(n, (self.pair[i],) if count else ()))
        elif self.pair[i]:
            ev.request_in = self.pair[i]
        lat: int | None = self.latency[i]
        if lat == _NONE:
            lat = self._odd.get(("latency", n))
        if lat is not None:
            ev.latency_ns = lat
            ev.latency_lo_ns, ev.latency_hi_ns = lat - self.width("lat_lo", i), lat + self.width("lat_hi", i)
        interval = self.width("interval", i) - 1
        if interval >= 0:
            ev.interval_ns = interval
            ev.interval_lo_ns = interval - self.width("int_lo", i)
            ev.interval_hi_ns = interval + self.width("int_hi", i)
        ev.findings = list(self.findings.get(n, ()))
        return ev

    def row(self, i: int, render: Callable[[Event], tuple[Any, ...]]) -> tuple[Any, ...]:
        """`render(event(i))`, cached (an LRU of ROWS) once record i is analysed."""
        with self._rows_lock:
            hit = self._rows.get(i)
            if hit is not None:
                self._rows.move_to_end(i)
                return hit
        value = render(self.event(i))
        if i < self.analysed:
            with self._rows_lock:
                self._rows[i] = value
                if len(self._rows) > ROWS:
                    self._rows.popitem(last=False)
        return value

    def state_at(self, i: int) -> BusState:
        """The bus state after record i (from 0), as the traffic up to it showed."""
        k = min(i // CHECKPOINT, len(self._checkpoints) - 1)
        state = copy.deepcopy(self._checkpoints[k])
        for j in range(k * CHECKPOINT, min(i + 1, self.count)):
            if self.kind[j] < JUNK_KINDS:
                d = self.item(j)
                assert isinstance(d, Decoded)  # kind says so
                state.update(d)
        return state

    def nbytes(self) -> int:
        """The columns' own memory (the capture's bytes, findings and state not counted)."""
        cols = (self.offset, self.size, self.t, self.dur, self.channel, self.kind, self.flags, self.cmd_id,
                self.servo, self.length, self.pair, self.responses, self.latency, *self.widths.values())
        return sum(c.buffer_info()[1] * c.itemsize for c in cols)


FIRST_SHOW_S = 1.0  # how long the pass waits for its reader to show the first batch


class Builder:
    """One pass of the pipeline (`pipeline.Chain`) into a FrameIndex: append, analyse, fill in.

    `run` blocks; call it from a worker thread. `stop()` ends it early (a live
    port is closed by its own source). `on_event` sees every analysed Event
    (the TUI counts stats with it); `on_batch` is called after `every` records,
    or `period_s` after the last call when something came since, and at the end:
    a reader is told in batches, and a slow live port's frame still shows at once.
    Warnings (a baud rate followed, a clock stepping back) go to `warn`; a read
    error ends the pass and is kept in `error`.
    """

    def __init__(self, index: FrameIndex, capture: Capture, options: Options | None = None, *,
                 warn: Callable[[str], None] = lambda m: None,
                 on_event: Callable[[Event], None] | None = None,
                 on_rows: Callable[[FrameIndex, int, int], None] | None = None, lane: bool = True) -> None:
        self.index = index
        # The chain reads the capture through the index, which keeps its bytes.
        options = options or Options(baud=capture.baud or DEFAULT_BAUD)  # a capture's own rate, else the default
        self.chain = Chain(dataclasses.replace(capture, chunks=index.tee(capture.chunks)), options, warn)
        self.on_event = on_event
        # The plain lane (lane.py) writes runs of plain pairs with no Event: whoever counts events
        # counts those records from the columns, with on_rows(index, lo, hi).
        self.on_rows = on_rows
        # Not on a port or a file still being written: a run waits in the source for its next chunk,
        # and its reader is told (on_batch) only every `every` records the lane wrote.
        live = capture.live is not None or capture.followed is not None
        self.lane = lane and not live and (on_event is None or on_rows is not None)
        self._stop = threading.Event()
        self._lane: Lane | None = None
        # Set by a reader once it has shown the first batch: until then the pass waits (a second at
        # most), so the reader's first screen does not compete with it for the interpreter.
        self.shown = threading.Event()

    @property
    def taken(self) -> int:
        """Records the plain lane wrote."""
        return 0 if self._lane is None else self._lane.taken

    @property
    def error(self) -> str | None:
        return self.chain.error

    def stop(self) -> None:
        self._stop.set()

    def run(self, on_batch: Callable[[], None] | None = None, every: int = 4096, period_s: float = 0.05) -> None:
        index, on_event, stop = self.index, self.on_event, self._stop
        add, complete = index.add, index.complete
        since, last, told = 0, time.monotonic(), (0, 0)

        def batch() -> None:
            """Tell the reader after `every` records, or `period_s` after it was last told, of what came."""
            nonlocal since, last, told
            if on_batch is not None and (since >= every or time.monotonic() - last >= period_s):
                if (index.count, index.analysed) != told:
                    on_batch()
                    if told == (0, 0):
                        self.shown.wait(FIRST_SHOW_S)
                    told = (index.count, index.analysed)
                since, last = 0, time.monotonic()

        def rows(lo: int, hi: int) -> None:  # what the lane wrote
            nonlocal since
            if self.on_rows is not None:
                self.on_rows(index, lo, hi)
            since += hi - lo
            batch()

        from .lane import Lane  # here: lane imports this module

        lane = None
        if self.lane:
            lane = Lane(index, self.chain.analyzer, stopped=stop.is_set, on_rows=rows, every=every,
                        whole=self.chain.capture.whole)
        self._lane = lane
        for item, events in self.chain.records(lane):
            if stop.is_set():
                break
            if item is not None and not isinstance(item, Tick):
                add(item)
                since += 1
            for ev in events:
                complete(ev)
                if on_event is not None:
                    on_event(ev)
            batch()
        index.done = True
        if on_batch is not None:
            on_batch()


def build(capture: Capture, options: Options | None = None) -> FrameIndex:
    """A whole capture's index, in this thread."""
    index = FrameIndex()
    Builder(index, capture, options).run()
    return index
