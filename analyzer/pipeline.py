"""DESIGN's pipeline: source -> splitter -> dissector (`decode`) -> analysis (`Chain`).

`Chain` is the one assembly of the whole pass that decode, check, stats, diff,
view and the exports share. `decode` also follows the line rate: when a servo
acknowledges a new baud rate (data_id 36 written, result 1), the splitters'
character time changes from the next chunk on and `on_baud` is told, so a live
port, the analysis and `record` all follow through this one path.
"""
from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator

from dissectors import Cmd, DataId, dissect

from .analysis import Analyzer
from .framing import LaneLike, Splitter, split
from .model import COMMAND, ESTIMATED, RESPONSE, Chunk, Decoded, Event, Frame, Junk, Tick
from .options import DEFAULT_BAUD, Options, char_ns
from .sources import Capture, CaptureError


class BaudWatch:
    """Sees a servo acknowledge a new baud rate in the decoded frames."""

    def __init__(self) -> None:
        self.asked: dict[int | None, int] = {}  # servo -> the rate it was asked to take

    def rate(self, d: Decoded) -> int | None:
        """The rate to follow when `d` is the acknowledgement, else None."""
        f = d.frame
        if f.cmd_id != Cmd.WRITE_DATA or not f.checksum_ok or d.fields.get("data_id") != DataId.BAUD_RATE:
            return None
        if f.kind == COMMAND and d.units.get("baud"):
            self.asked[d.servo] = d.units["baud"]
        elif f.kind == RESPONSE and d.fields.get("result") == 1:
            return self.asked.pop(d.servo, None)
        return None


def decode(chunks: Iterable[Chunk], *, baud: int = DEFAULT_BAUD, warn: Callable[[str], None] | None = None,
           on_baud: Callable[[int, Decoded], None] | None = None, splitters: list[Splitter] | None = None,
           lane: LaneLike | None = None) -> Iterator[Decoded | Junk | Tick]:
    """Frames decoded, junk and ticks; `splitters`, when given, gets the splitter of each channel."""
    if splitters is None:
        splitters = []
    watch = BaudWatch()
    write_data = Cmd.WRITE_DATA  # looked up once: an enum member's look-up costs about 70 ns on Python 3.11
    for item in split(chunks, char_ns=char_ns(baud), on_splitter=splitters.append, warn=warn, lane=lane):
        if not isinstance(item, Frame):
            yield item
            continue
        d = dissect(item)
        if item.cmd_id == write_data and (rate := watch.rate(d)) is not None:
            for sp in splitters:
                sp.char_ns = char_ns(rate)
            if on_baud is not None:
                on_baud(rate, d)
        yield d


class LineLoad:
    """The bytes a capture's reads delivered, and the time they span: to tell a --baud
    that cannot be right (the bytes would need more than the whole line)."""

    def __init__(self) -> None:
        self.bytes = 0
        self.first: Chunk | None = None
        self.last: Chunk | None = None

    def count(self, chunks: Iterable[Chunk]) -> Iterator[Chunk]:
        # Counted in locals (a chunk's attribute writes cost more than the count), kept when it ends.
        total, first, last = self.bytes, self.first, self.last
        try:
            for chunk in chunks:
                if chunk.t_ns is not None and chunk.data:
                    total += len(chunk.data)
                    if first is None:
                        first = chunk
                    last = chunk
                yield chunk
        finally:
            self.bytes, self.first, self.last = total, first, last

    SLACK_NS = 100_000_000  # what a host, an adapter or a socket may hold back and hand over at once

    def percent(self, baud: int) -> float | None:
        """% of the line at `baud` the bytes needed, or None when it cannot be told."""
        first, last = self.first, self.last
        if first is None or last is None or last is first:
            return None
        # A stamp is the time of its read's last byte (of its first, with `start`): the bytes
        # after the first stamp are on the wire between the two stamps.
        after = self.bytes - (len(last.data) if last.start else len(first.data))
        assert last.t_ns is not None and first.t_ns is not None  # only timed reads are counted
        span = last.t_ns - first.t_ns
        if span <= 0 or after <= 0:
            return None
        return 100 * after * char_ns(baud) / span

    def warning(self, baud: int) -> str | None:
        pct = self.percent(baud)
        if pct is None or pct <= 100:
            return None
        first, last = self.first, self.last  # timed, as percent() found
        assert first is not None and last is not None and first.t_ns is not None and last.t_ns is not None
        span_ns = last.t_ns - first.t_ns
        if pct * span_ns <= 100 * (span_ns + self.SLACK_NS):
            return None  # a burst that buffering explains
        span = span_ns / 1e9
        return (f"{self.bytes} bytes came in {span:.6f} s, more than {baud} baud can carry: "
                f"--baud is probably not the bus's rate")


def forwards(chunks: Iterable[Chunk], name: str, warn: Callable[[str], None]) -> Iterator[Chunk]:
    """The chunks, with no times from the first that is stamped before the one before it on its channel:
    its times run backwards (a clock stepped back, recordings appended out of order), so no time after it
    can be placed, and piling its bytes up at the last good time would make up a bus load and intervals
    no line can have. Said once, with where."""
    last: dict[int, int] = {}
    offsets: dict[int, int] = {}
    chunks = iter(chunks)
    for chunk in chunks:
        t, channel = chunk.t_ns, chunk.channel
        if t is not None and chunk.data:  # an empty chunk is time passing, no read
            before = last.get(channel)
            if before is not None and t < before:
                where = f"byte {offsets.get(channel, 0)}" + (f" of channel {channel}" * bool(channel))
                warn(f"{name}: times run backwards at {where}: a read stamped {(before - t) / 1e6:.3f} ms before "
                     f"the one before it; from there on the capture is read without times (no bus load, "
                     f"intervals or latencies are made of them)")
                yield chunk._replace(t_ns=None)
                break
            last[channel] = t
        if chunk.data:
            offsets[channel] = offsets.get(channel, 0) + len(chunk.data)
        yield chunk
    for chunk in chunks:  # from there on, untimed
        yield chunk if chunk.t_ns is None else chunk._replace(t_ns=None)


class Chain:
    """One pass of the whole pipeline over an open capture.

    `records()` gives each record as it is decoded with the events analysis let
    go for it (a command waits for its answers, so its event comes later), and
    last None with the events still waiting at the end;
    `events()` gives the events alone. Warnings go to `warn` as they arise; a
    read error ends the pass with everything before it analysed, and is kept in
    `error`.
    """

    def __init__(self, capture: Capture, options: Options, warn: Callable[[str], None]):
        self.capture = capture
        self.options = options
        self.warn = warn
        self.analyzer = Analyzer(options, capture.timing)
        self.error: str | None = None
        self._load = LineLoad()

    def records(self, lane: LaneLike | None = None) -> Iterator[tuple[Decoded | Junk | Tick | None, list[Event]]]:
        """With a `lane` (lane.py, the index's), the plain runs it takes go straight into its index."""
        baud = self.options.baud
        analyzer = self.analyzer
        splitters: list[Splitter] = []
        for item in decode(self._load.count(self._chunks()), baud=baud, warn=self.warn, on_baud=self._on_baud,
                           splitters=splitters, lane=lane):
            yield item, analyzer.feed(item)
        yield None, analyzer.flush()  # the end: what was still waiting
        if self.options.baud == baud:
            reads = self.capture.timing == ESTIMATED
            crowded = [m for sp in splitters if (m := sp.bytes_do_not_fit(baud, latency=reads))]
            for message in crowded or filter(None, [self._load.warning(baud)]):
                self.warn(f"{self.capture.name}: {message}")

    def events(self) -> Iterator[Event]:
        for _, evs in self.records():
            yield from evs

    def _chunks(self) -> Iterator[Chunk]:
        """The chunks up to a read error: what came before it is still decoded and analysed."""
        try:
            yield from forwards(self.capture.chunks, self.capture.name, self.warn)
        except CaptureError as e:
            self.error = str(e)

    def _on_baud(self, rate: int, d: Decoded) -> None:
        live = self.capture.live
        if live is not None:
            live.set_baud(rate)
        self.analyzer.set_baud(rate)
        now = "now listening at it" if live is not None else "times from here on are at that rate"
        self.warn(f"servo {d.servo} acknowledged a baud rate of {rate} (frame {d.frame.n}): {now}")
