"""The records that flow through the pipeline (DESIGN "Data model").

Times are integer nanoseconds, or None when the capture has no time. Records
are immutable NamedTuples: a frozen dataclass costs about 1 us more to create,
and the splitter makes one or two per frame on the hot path. They are final, so a
`type(x) is Junk` test (cheaper than isinstance) narrows for the type checker both ways.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any, NamedTuple, final

if TYPE_CHECKING:
    from dissectors import Spec

COMMAND = "command"  # header 12 4C, master to servo
RESPONSE = "response"  # header 05 1C, servo to master

# Timing quality of a capture: sample-clock sources, serial reads, files without time.
EXACT, ESTIMATED, NONE = "exact", "estimated", "none"


@final
class Chunk(NamedTuple):
    """Bytes as a source delivered them.

    `t_ns` is the time of the last byte; earlier bytes of the chunk are placed one
    character time apart before it. With `start`, it is the time of the first byte,
    and later ones follow it.

    A serial read (DESIGN "Byte times") also has `prev_ns`, the stamp of the read
    before it (or of the last look that found the port empty), and `latency_ns`,
    what the adapter may hold bytes back: its first byte came after
    `prev_ns - latency_ns`, its last by `t_ns`. Without `prev_ns` the stamps are
    the bytes' own times (a sample clock), and the bounds have width 0.

    A frame written out with its bounds (`export --pcapng`) comes back as a chunk of
    that one frame with `bounds`: (t, t_lo, t_hi, t_end, end_lo, end_hi, gap, gap_lo,
    gap_hi) in ns, what the splitter found for it the first time.
    """

    t_ns: int | None
    data: bytes
    channel: int = 0
    start: bool = False
    prev_ns: int | None = None
    latency_ns: int = 0
    bounds: tuple[int, int, int, int, int, int, int, int, int] | None = None


@final
class Tick(NamedTuple):
    """Time passing on an idle live port: lets analysis give up on a response."""

    t_ns: int


@final
class Frame(NamedTuple):
    """One packet cut from the stream. `n` counts from 1 over frames and junk."""

    n: int
    t_ns: int | None
    t_end_ns: int | None
    raw: bytes
    kind: str  # COMMAND or RESPONSE
    cmd_id: int | None  # None when the capture ends inside the header
    length: int | None  # content length from the length byte(s)
    checksum_ok: bool | None  # None when the frame is truncated
    channel: int = 0
    truncated: bool = False  # the capture ended, or the next frame started, inside it
    gap_ns: int = 0  # the longest pause between two of its bytes, beyond one character time
    offset: int = 0  # of its first byte in its channel's byte stream
    at_end: bool = False  # truncated by the end of the capture, not by a frame
    # The bounds of its first and last bytes' times and of its longest pause (DESIGN "Byte times"):
    # t_ns, t_end_ns and gap_ns are the values placed from the stamps, always within them. Equal to
    # them (width 0) from a sample clock; None with the times.
    t_lo_ns: int | None = None
    t_hi_ns: int | None = None
    end_lo_ns: int | None = None
    end_hi_ns: int | None = None
    gap_lo_ns: int = 0
    gap_hi_ns: int = 0

    @property
    def content(self) -> bytes:
        """The content bytes: everything between the length byte(s) and the checksum."""
        if self.truncated or self.length is None:
            return b""
        return self.raw[len(self.raw) - 1 - self.length : -1]


def earliest(f: Frame) -> int:
    """The earliest time of a timed frame's first byte."""
    t = f.t_lo_ns if f.t_lo_ns is not None else f.t_ns
    assert t is not None  # asked of timed frames only
    return t


def latest(f: Frame) -> int:
    """The latest time of a timed frame's first byte."""
    t = f.t_hi_ns if f.t_hi_ns is not None else f.t_ns
    assert t is not None
    return t


def end_bounds(f: Frame) -> tuple[int, int]:
    """(earliest, latest) time of a timed frame's last byte."""
    t = f.t_end_ns
    assert t is not None
    return (f.end_lo_ns if f.end_lo_ns is not None else t), (f.end_hi_ns if f.end_hi_ns is not None else t)


def bounds_of(f: Frame) -> tuple[int, int, int, int, int, int, int, int, int]:
    """A timed frame's times and their bounds, as `Chunk.bounds` carries them."""
    t, te = f.t_ns, f.t_end_ns
    assert t is not None and te is not None
    lo, hi = end_bounds(f)
    return t, earliest(f), latest(f), te, lo, hi, f.gap_ns, f.gap_lo_ns, f.gap_hi_ns


# Why bytes are junk: no frame there; a header whose frame did not check out; the tail of a
# frame that began before the capture did (the bytes before a channel's first frame); the
# first byte of a header, and then the capture ended.
NOISE, FALSE_HEADER, CAPTURE_START, CAPTURE_END = "noise", "false_header", "capture_start", "capture_end"
JUNK_REASONS = (NOISE, FALSE_HEADER, CAPTURE_START, CAPTURE_END)
# What a record is: a frame's direction or a junk run's reason (the frame index's `kind` column).
RECORD_KINDS = (COMMAND, RESPONSE, *JUNK_REASONS)
EDGE_JUNK = frozenset((CAPTURE_START, CAPTURE_END))  # the capture's edges, not the bus's fault


@final
class Junk(NamedTuple):
    """Bytes that belong to no frame; numbered in the same sequence as frames."""

    n: int
    t_ns: int | None
    t_end_ns: int | None
    raw: bytes
    reason: str  # one of JUNK_REASONS
    channel: int = 0
    offset: int = 0  # of its first byte in its channel's byte stream


class Finding(NamedTuple):
    """An expert-info item: a rule that fired on some frames."""

    rule: str
    severity: str
    frames: tuple[int, ...]
    message: str
    section: str = ""


@final
class Decoded(NamedTuple):
    """A frame with what its dissector made of it."""

    frame: Frame
    name: str  # stable snake_case command name, "unknown" when not in the registry
    servo: int | None  # addressed or answering servo; None for sync, async, unknown
    fields: dict[str, Any]  # raw wire values under the document's field names
    units: dict[str, Any]  # engineering units derived beside them
    documented: bool = True
    malformed: str | None = None  # why the content does not fit its layout
    spec: Spec | None = None  # its dissector's Spec; None for an unknown command


class Event:
    """One record of the output stream with what analysis added to it.

    Mutable on purpose: a command learns its responses after it was seen, and is
    written out only when no response can still come (`waiting` is 0).
    """

    __slots__ = ("item", "request_in", "response_in", "latency_ns", "interval_ns", "latency_lo_ns", "latency_hi_ns",
                 "interval_lo_ns", "interval_hi_ns", "findings", "waiting")

    def __init__(self, item: Decoded | Junk):
        self.item = item
        self.request_in: int | None = None  # on a response: the command it answers
        self.response_in: list[int] | None = None  # on a command: the responses that answer it
        self.latency_ns: int | None = None  # on a response: its first byte after the command's last
        self.interval_ns: int | None = None  # on a command: since the previous command started
        # Their bounds (DESIGN "Byte times"): equal to them from a sample clock.
        self.latency_lo_ns: int | None = None
        self.latency_hi_ns: int | None = None
        self.interval_lo_ns: int | None = None
        self.interval_hi_ns: int | None = None
        self.findings: list[Finding] = []
        self.waiting = 0  # responses this command may still get

    @property
    def n(self) -> int:
        return self.item.frame.n if isinstance(self.item, Decoded) else self.item.n
