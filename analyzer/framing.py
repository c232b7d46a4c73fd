"""The resynchronising splitter: a byte stream in, Frames and Junk out.

The frame's envelope (headers, lengths, checksum) is dissectors/envelope.py's.

A candidate frame at a header is taken at once when it is complete, its checksum
is good and its length is one its command can have. Anything else is judged on
evidence, and the hunt goes on one byte after the header, never after the
claimed length, so no real frame hidden inside is ever lost.

Recovery cases:

- Junk before a frame: bytes up to the next header become one Junk record.
- A false header whose claimed length would swallow a real frame: a good frame
  starts inside the candidate, so the candidate's bytes up to it are junk (or a
  truncated frame when its header is a plausible one: a frame cut short by the
  next one).
- Headers inside payloads (position 0x4C12 is ``12 4C`` on the wire): a good
  frame is consumed whole, so headers inside it are never hunted.
- A lone first header byte at the end of the input: kept until the next byte
  tells whether it starts a header.
- A corrupted checksum followed by a header (or by the end of the capture),
  with no good frame inside it: reported as a Frame with
  ``checksum_ok = False``; followed by anything else, its bytes are junk.
- A length no command of that id can have, with a good checksum and a header
  (or the end) after it: reported as a Frame, which the dissector marks
  malformed; otherwise junk. The extended length form is believed only where
  the command allows it, and never beyond the longest sync, so a false header
  cannot hold the output back for 64 KiB.
- An unknown cmd_id with a good checksum and a header (or the end) after it: a
  Frame like any other; a false header in noise rarely passes both tests.
- A frame cut off at the end of the capture: a Frame with ``truncated = True``,
  ``at_end = True`` and ``checksum_ok = None``, never dropped.
- Bytes before the first frame of a channel, shorter than a frame: Junk with
  reason ``capture_start`` (the capture began inside a frame), not ``noise``;
  a lone first header byte at its very end: Junk with reason ``capture_end``.

Contract: every input byte ends in exactly one Frame or Junk, in stream order;
the output does not depend on how the input is cut into chunks (each decision
waits until the bytes it needs are there, or the capture has ended); junk runs
are cut at MAX_JUNK bytes so memory stays bounded on a silent wrong-baud line.

The work is linear in the bytes, whole or fed a byte at a time, even where every
few bytes are a false header claiming the longest length (a device on the bus
could send that): a header is looked at a few times at most, each look costing
no more than a frame with a one-byte length (a longer checksum comes from running
sums, each byte added up once); the search for a good frame inside a candidate
goes on where the last candidate's stopped; and the candidate the hunt waits at
is worked out once, not again at every read. `Splitter.steps` counts that work
(looks, and bytes added up for running sums), so the tests can bound it.
"""
from __future__ import annotations

import re
from bisect import bisect_right
from collections.abc import Callable, Iterable, Iterator
from itertools import accumulate, count
from typing import Protocol

from dissectors import REGISTRY
from dissectors.envelope import EXTENDED, EXTENDED_HEAD, HEAD, HEADERS, KIND_OF, MAX_SHORT_LENGTH, MODULUS
from dissectors.units import BAUD_CODES

from .core import TAKEN_SIZE, checksum, frame_ends
from .model import CAPTURE_END, CAPTURE_START, COMMAND, FALSE_HEADER, NOISE, Chunk, Frame, Junk, Tick
from .options import char_ns

HEADER = re.compile(b"|".join(re.escape(h) for h in HEADERS.values()))
FIRST_HEADER_BYTES = tuple(KIND_OF)
MAX_JUNK = 4096
UNKNOWN_MAX_LENGTH = MAX_SHORT_LENGTH
SHORT_SUM = HEAD + EXTENDED  # the bytes a checksum covers at most in a frame with a one-byte length
_WRAP = MODULUS.__rmod__  # a running sum, as the checksum takes it

# (kind byte, cmd_id) -> (longest believable length, allowed lengths or None, extended form allowed)
_LIMITS = {
    (HEADERS[kind][0], cmd): (spec.max_length, spec.lengths, spec.extended)
    for (kind, cmd), spec in REGISTRY.items()
}
MAX_FRAME = EXTENDED_HEAD + max(longest for longest, _, _ in _LIMITS.values()) + 1  # head, content, checksum
# The lengths taken at once, as one table for core.frame_ends: row (0 command, 1 response) * 65536
# + cmd_id * 256 + length; zero for unknown commands and extended forms, which take the careful path.
_taken = bytearray(TAKEN_SIZE)
for (_b, _cmd), (_longest, _lengths, _ext) in _LIMITS.items():
    if not _ext:
        for _length in _lengths if _lengths is not None else range(_longest + 1):
            _taken[(0 if KIND_OF[_b] == COMMAND else 65536) + _cmd * 256 + _length] = 1
TAKEN = bytes(_taken)

Bounds = tuple[int, int, int, int, int, int, int, int, int]  # model.Chunk.bounds


class LaneLike(Protocol):
    """lane.Lane, as split() sees it."""

    def ready(self, sp: Splitter) -> bool: ...
    def run(self, chunk: Chunk, chunks: Iterator[Chunk], sp: Splitter) -> list[Chunk]: ...

HELD_NS = 1_000_000_000  # how long before its stamp the first read of a capture may have been held, at most
# Reads that crowd more bytes than the rate carries: that many, and that share, and it is the rate.
CROWDED_MIN, CROWDED_SHARE = 10, 0.1

# Outcomes of looking at a header.
NEED, GOOD, SUSPECT, CUT, FALSE = range(5)
Look = tuple[int, int, int | None, int | None, bool]  # state, end, cmd_id, length, checksum_ok


class Splitter:
    """Streaming splitter for one channel. Feed chunks, then `flush` at the end."""

    def __init__(self, *, char_ns: int = 0, channel: int = 0, numbers: Iterator[int] | None = None,
                 max_junk: int = MAX_JUNK, warn: Callable[[str], None] | None = None):
        self.char_ns = char_ns  # one character on the wire, for back-computing byte times
        self.max_junk = max_junk
        self.channel = channel
        self.warn = warn
        self.backwards = 0  # reads stamped before the one before them
        self._numbers = numbers if numbers is not None else count(1)
        self._buf = bytearray()
        self._base = 0  # stream offset of _buf[0]
        self._pos = 0  # where the hunt goes on, in _buf
        self._junk: int | None = None  # start of the pending junk run, in _buf
        self._ends: list[int] = []  # stream offset after each chunk still in _buf
        self._begins: list[int] = []  # and of its first byte
        self._times: list[int | None] = []  # each such chunk's t_ns: the latest time of its last byte
        # and the earliest of its first, or None when the stamps are the bytes' own times (DESIGN "Byte times")
        self._lows: list[int | None] = []
        self._given_bounds: list[Bounds | None] = []  # a frame's own, where the chunk is one frame with them
        self._next_lo: int | None = None  # the earliest time the stream's next byte can have
        self.crowded = 0  # reads holding more bytes than fit at char_ns since the one before them
        self.timed_reads = 0
        self.fit_ns: int | None = None  # the longest character time all reads so far fit
        # each such chunk's floor: no byte of it is placed before the last byte of the one before
        self._floors: list[int | None] = []
        self._last_t: int | None = None
        self._out: list[Frame | Junk] = []
        # The hunt's memory, in stream offsets: what it would otherwise work out again.
        self._held: tuple[int, Look] | None = None  # the candidate waited at, and its look (end in the stream)
        self._scan = 0  # no header from the current candidate's next byte up to here starts a good frame
        self._good: int | None = None  # the good frame found there, if the search stopped at one
        self._sums = bytearray(1)  # running sums, modulo 256, of the stream's bytes from _sums_at on
        self._sums_at = 0
        self.steps = 0  # headers looked at and bytes added up for running sums: the hunt's work

    # -- input -------------------------------------------------------------
    def feed(self, data: bytes, t_ns: int | None = None, start: bool = False, prev_ns: int | None = None,
             latency_ns: int = 0, bounds: Bounds | None = None) -> list[Frame | Junk]:
        """`t_ns` is the time of the chunk's last byte, or of its first when `start`; a serial
        read's `prev_ns` and `latency_ns` bound its first byte's; a frame's own `bounds` are
        taken as they are, when the chunk is that frame (model.Chunk)."""
        if type(data) is not bytes:
            data = bytes(data)
        if not data:
            return self._take()
        if start and t_ns is not None:
            t_ns += (len(data) - 1) * self.char_ns
        floor = self._last_t
        if t_ns is not None:
            if floor is not None and t_ns < floor:
                self._went_back(floor - t_ns)
                t_ns = floor  # a host clock stepped back: keep byte times in order
            self._last_t = t_ns
        if prev_ns is None and t_ns is not None and floor is not None:
            lo = None  # a sample clock: the stamps are the bytes' times, after the last read's
            self._fit(t_ns - floor, len(data))
        else:
            lo = self._low(len(data), t_ns, floor, prev_ns, latency_ns)
        if not self._buf:
            # Nothing pending and the chunk is whole good frames (a pcapng block or a serial read
            # of a healthy bus): they are what the hunt would find, without its bookkeeping.
            ends = frame_ends(data, 0, TAKEN)
            if ends and ends[-1] == len(data):
                if bounds is not None and len(ends) == 1 and t_ns is not None:
                    return [self._given(data, bounds)]
                return self._whole(data, t_ns, floor, lo, ends)
        self._begins.append(self._base + len(self._buf))
        self._buf += data
        self._ends.append(self._base + len(self._buf))
        self._times.append(t_ns)
        self._floors.append(floor)
        self._lows.append(lo)
        self._given_bounds.append(bounds)
        self._run(final=False)
        return self._take()

    def _given(self, data: bytes, bounds: Bounds) -> Frame:
        """A chunk that is one good frame with its bounds given."""
        t, t_lo, t_hi, te, end_lo, end_hi, gap, gap_lo, gap_hi = bounds
        base = self._base
        self._base = base + len(data)
        return Frame(next(self._numbers), t, te, data, KIND_OF[data[0]], data[2], data[3], True, self.channel, False,
                     gap, base, False, t_lo, t_hi, end_lo, end_hi, gap_lo, gap_hi)

    def _low(self, n: int, t_ns: int | None, floor: int | None, prev_ns: int | None, latency_ns: int) -> int | None:
        """The earliest time of a serial read's first byte: after the look before it, less the
        adapter's latency, and a character after the earliest of the byte before it."""
        ch = self.char_ns
        if t_ns is None or prev_ns is None:
            if t_ns is None:
                self._next_lo = None
            return None
        lo = prev_ns - latency_ns
        self._fit(t_ns - lo + ch, n)
        packed = t_ns - (n - 1) * ch  # the latest its first byte can be
        if lo > packed:
            # More bytes than fit since the look before it: the adapter held them longer than its
            # latency, so that look bounds nothing. Only the bytes before them do (the first read
            # of a capture: a second before its stamp).
            lo = min(self._next_lo, packed) if self._next_lo is not None else packed - HELD_NS
        elif self._next_lo is not None and self._next_lo > lo:
            lo = min(self._next_lo, packed)
        self._next_lo = lo + n * ch
        return lo

    def _fit(self, since: int, n: int) -> None:
        """n bytes came in `since`: count the reads that hold more than the rate carries, and the
        character time they all fit (bytes_do_not_fit)."""
        self.timed_reads += 1
        fit = since // n
        if self.fit_ns is None or fit < self.fit_ns:
            self.fit_ns = fit
        if fit < self.char_ns:
            self.crowded += 1

    def _fits(self, fit: int, crowded: int, reads: int) -> None:
        """What `_fit` counts of `reads` reads, `crowded` of them, the narrowest fitting `fit`
        (the compiled lane's, which counts them itself)."""
        self.timed_reads += reads
        self.crowded += crowded
        if self.fit_ns is None or fit < self.fit_ns:
            self.fit_ns = fit

    def _whole(self, data: bytes, t_ns: int | None, floor: int | None, lo: int | None,
               ends: list[int]) -> list[Frame | Junk]:
        """The frames of a chunk that is exactly `ends`' frames, with nothing pending before it:
        one chunk, so no gaps."""
        n = len(data)
        ch = self.char_ns
        out: list[Frame | Junk] = []
        base, channel, numbers = self._base, self.channel, self._numbers
        h = 0
        for end in ends:
            if t_ns is None:
                t = te = None
                bounds: tuple[int | None, int | None, int | None, int | None] = (None, None, None, None)
            else:
                hi, hi_end = t_ns - (n - 1 - h) * ch, t_ns - (n - end) * ch
                t, te = hi, hi_end
                if floor is not None:
                    t, te = max(t, floor), max(te, floor)
                if lo is None:
                    bounds = (t, t, te, te)
                else:
                    lo_first = lo + h * ch
                    lo_end = lo_first + (end - 1 - h) * ch
                    lo_first, lo_end = min(lo_first, hi), min(lo_end, hi_end)
                    t, te = min(max(t, lo_first), hi), min(max(te, lo_end), hi_end)
                    bounds = (lo_first, hi, lo_end, hi_end)
            out.append(Frame(next(numbers), t, te, data[h:end], KIND_OF[data[h]], data[h + 2], data[h + 3], True,
                             channel, False, 0, base + h, False, *bounds))
            h = end
        self._base = base + n
        return out

    def flush(self) -> list[Frame | Junk]:
        """The capture has ended: decide everything still pending."""
        self._run(final=True)
        self._emit_junk(len(self._buf), at_end=True)
        if self.backwards > 1 and self.warn is not None:
            self.warn(f"{_channel(self.channel)}time went backwards at {self.backwards} reads in all")
        return self._take()

    def bytes_do_not_fit(self, baud: int, latency: bool) -> str | None:
        """What to say when reads held more bytes than `baud` carries between their stamps: the
        rate is wrong (they fit the rate named) or, from serial reads, the adapter held them back."""
        if self.fit_ns is None or self.crowded < max(CROWDED_MIN, self.timed_reads * CROWDED_SHARE):
            return None  # a few: a clock's resolution, a burst a host handed over at once
        fits = fitting_rate(self.fit_ns)
        rate = (f"they need {fits} baud or more: try --baud {fits}, or the bus's own rate" if fits
                else "they fit no rate of the servos")
        held = ", or the adapter holds bytes back longer than --latency says" if latency else ""
        return (f"{_channel(self.channel)}{self.crowded} read{'s' if self.crowded > 1 else ''} held more bytes "
                f"than {baud} baud carries since the one before; {rate}{held}")

    def _went_back(self, by_ns: int) -> None:
        """Say so the first time; the times are kept in order by holding them at the last one."""
        self.backwards += 1
        if self.backwards == 1 and self.warn is not None:
            self.warn(f"{_channel(self.channel)}time goes back {by_ns / 1e6:.3f} ms at byte "
                      f"{self._base + len(self._buf)}: a read stamped earlier than one before it; its bytes are "
                      f"placed at the latest time so far (further ones are counted at the end)")

    def _take(self) -> list[Frame | Junk]:
        out, self._out = self._out, []
        self._trim()
        return out

    # -- the hunt ----------------------------------------------------------
    def _run(self, final: bool) -> None:
        buf = self._buf
        while True:
            m = HEADER.search(buf, self._pos)
            if m is None:
                end = len(buf)
                if not final and end > self._pos and buf[-1] in FIRST_HEADER_BYTES:
                    end -= 1  # maybe the first byte of a header
                self._skip_to(end)
                return
            h = m.start()
            self._skip_to(h)
            # Fast path: complete, believable frames with good checksums, as many as follow.
            # Not at the candidate waited at: its first frame was complete, and not one of them.
            if self._held is None or self._held[0] != self._base + h:
                self.steps += 1
                ends = frame_ends(buf, h, TAKEN)
                if ends:
                    self._frames(h, ends)
                    continue
            if not self._at_header(h, final):
                return

    def _at_header(self, h: int, final: bool) -> bool:
        """Decide the candidate at h; False when more bytes are needed first."""
        base, held = self._base, self._held
        if held is not None and held[0] == base + h:
            state, end, cmd, length, ok = held[1]
            look = state, end - base, cmd, length, ok
        else:
            look = self._look(h, final)
        if self._decide(h, look, final):
            return True
        state, end, cmd, length, ok = look
        if state != NEED:
            # Complete, so the same at the next read: kept (in stream offsets, which a trim keeps).
            self._held = base + h, (state, base + end, cmd, length, ok)
        return False

    def _decide(self, h: int, look: Look, final: bool) -> bool:
        state, end, cmd, length, ok = look
        if state == NEED:
            return False
        if state == GOOD:
            self._frame(h, end, cmd, length, True)
            return True
        if state == FALSE:
            self._skip_to(h + 1)
            return True
        # SUSPECT (complete but doubtful) or CUT (the capture ends inside it):
        # a good frame starting inside wins.
        inner = self._inner(h, end if state == SUSPECT else len(self._buf), final)
        if inner is None:
            return False
        if inner >= 0:
            if self._plausible(h, cmd, length):
                self._frame(h, inner, cmd, length, None, truncated=True)
            else:
                self._skip_to(inner)
            return True
        if state == CUT:
            self._frame(h, len(self._buf), cmd, length, None, truncated=True, at_end=True)
            return True
        after = self._next_is_frame(end, final)
        if after is None:
            return False
        if after:
            self._frame(h, end, cmd, length, ok)
        else:
            self._skip_to(h + 1)
        return True

    def _look(self, h: int, final: bool) -> Look:
        """(state, end, cmd_id, length, checksum_ok) of the candidate at h."""
        self.steps += 1
        buf = self._buf
        n = len(buf)
        if h + 4 > n:
            if not final:
                return NEED, 0, None, None, False
            return (CUT if n - h >= 2 else FALSE), n, (buf[h + 2] if n - h > 2 else None), None, False
        cmd, length = buf[h + 2], buf[h + 3]
        longest, lengths, extended = _LIMITS.get((buf[h], cmd), (UNKNOWN_MAX_LENGTH, None, False))
        head = HEAD
        if length == EXTENDED and extended:
            if h + EXTENDED_HEAD > n:
                return (CUT if final else NEED), n, cmd, None, False
            length, head = buf[h + 4] | buf[h + 5] << 8, EXTENDED_HEAD
        if length > longest and head == EXTENDED_HEAD:
            return FALSE, 0, cmd, length, False  # an extended length no sync can have: not waited for
        end = h + head + length + 1
        if end > n:
            return (CUT if final else NEED), end, cmd, length, False
        ok = self._checksum(h, end - 1) == buf[end - 1]
        # An unknown cmd_id has no lengths to believe: one in 256 false headers has a good checksum.
        allowed = length in lengths if lengths is not None else length <= longest and (buf[h], cmd) in _LIMITS
        return (GOOD if ok and allowed else SUSPECT), end, cmd, length, ok

    def _plausible(self, h: int, cmd: int | None, length: int | None) -> bool:
        """Does the header at h look like a real frame's (for calling a cut frame truncated)?"""
        if cmd is None or length is None:
            return True
        limits = _LIMITS.get((self._buf[h], cmd))
        if limits is None:
            return False
        longest, lengths, _ = limits
        return length in lengths if lengths is not None else length <= longest

    def _checksum(self, a: int, b: int) -> int:
        """The checksum of buf[a:b]. A short span is added up there and then (no more work than the fast
        path's, and less overhead); a long one, which only an extended length claims, from the
        running sums, so that overlapping candidates add each byte up once."""
        if b - a <= SHORT_SUM:
            return checksum(self._buf[a:b])
        base, sums = self._base, self._sums
        start = self._sums_at - base  # where the sums begin, in _buf
        top = start + len(sums) - 1  # and how far they reach
        if not start <= a <= top:
            start = top = a
            self._sums_at = base + a
            sums[:] = b"\0"
        if b > top:
            # No later candidate starts before the hunt's position: the sums before it are let go.
            drop = self._pos - start
            if drop > 0:
                del sums[:drop]
                start += drop
                self._sums_at += drop
            sums[-1:] = bytes(map(_WRAP, accumulate(self._buf[top:b], initial=sums[-1])))
            self.steps += b - top
        return (sums[b - start] - sums[a - start]) % MODULUS

    def _inner(self, h: int, end: int, final: bool) -> int | None:
        """The first good frame starting in (h, end): its offset, -1 for none, None to wait.

        Candidates only move forward, so the search goes on where the last one stopped: every
        header before that point (after this candidate) was looked at and starts no good frame.
        """
        base = self._base
        if self._scan <= base + h:
            self._scan, self._good = base + h + 1, None
        if self._good is None:
            buf = self._buf
            pos = self._scan - base
            while (m := HEADER.search(buf, pos, end)) is not None:
                g = m.start()
                state = self._look(g, final)[0]
                if state == NEED or state == GOOD:
                    self._scan = base + g
                    if state == NEED:
                        return None
                    self._good = self._scan
                    break
                pos = g + 1
            else:
                self._scan = base + max(pos, end - 1)  # a header at end - 1 reaches past the candidate
        good = self._good
        return good - base if good is not None and good - base < end - 1 else -1

    def _next_is_frame(self, end: int, final: bool) -> bool | None:
        """Does a header (or the end of the capture) follow at `end`? None to wait.

        A header is enough: nothing good starts inside the candidate, so taking it
        hides no frame, and two damaged frames in a row both stay frames.
        """
        buf = self._buf
        if end >= len(buf) - 1:
            if not final:
                return None
            return end == len(buf)
        return HEADER.match(buf, end) is not None

    # -- output ------------------------------------------------------------
    def _skip_to(self, pos: int) -> None:
        """Bytes from the hunt position to `pos` are junk."""
        if pos > self._pos:
            if self._junk is None:
                self._junk = self._pos
            self._pos = pos
            while self._junk is not None and self._pos - self._junk >= self.max_junk:
                self._emit_junk(self._junk + self.max_junk)

    def _emit_junk(self, upto: int, before_frame: bool = False, at_end: bool = False) -> None:
        start = self._junk
        if start is None:
            return
        raw = bytes(self._buf[start:upto])
        if HEADER.match(raw):
            reason = FALSE_HEADER
        elif (before_frame or at_end and upto == len(self._buf)) and self._base + start == 0 and len(raw) < MAX_FRAME:
            reason = CAPTURE_START  # the tail of a frame whose start was before the capture's
        elif at_end and len(raw) == 1 and raw[0] in FIRST_HEADER_BYTES:
            reason = CAPTURE_END  # a frame's first byte, and the capture ended
        else:
            reason = NOISE
        self._out.append(
            Junk(next(self._numbers), self._time(start), self._time(upto - 1), raw, reason, self.channel,
                 self._base + start)
        )
        self._junk = upto if upto < self._pos else None

    def _frame(self, h: int, end: int, cmd: int | None, length: int | None, ok: bool | None,
               truncated: bool = False, at_end: bool = False) -> None:
        if self._junk is not None:
            self._emit_junk(h, before_frame=True)
        buf, ends, base = self._buf, self._ends, self._base
        fs, fe = base + h, base + end
        first, last = bisect_right(ends, fs), bisect_right(ends, fe - 1)
        given = self._given_bounds[first]
        t: int | None
        t_lo: int | None
        t_hi: int | None
        te: int | None
        end_lo: int | None
        end_hi: int | None
        if given is not None and first == last and self._begins[first] == fs and ends[first] == fe:
            t, t_lo, t_hi, te, end_lo, end_hi, gap, gap_lo, gap_hi = given
        else:
            t, t_lo, t_hi = self._bounds(h, first)
            te, end_lo, end_hi = self._bounds(end - 1, last)
            gap, gap_lo, gap_hi = self._gap(first, last) if first != last else (0, 0, 0)
        self._out.append(
            Frame(next(self._numbers), t, te, bytes(buf[h:end]), KIND_OF[buf[h]], cmd, length, ok, self.channel,
                  truncated, gap, fs, at_end, t_lo, t_hi, end_lo, end_hi, gap_lo, gap_hi)
        )
        self._pos = end

    def _frames(self, h: int, ends: list[int]) -> None:
        """`_frame` for a run of good frames from h: those inside one chunk (no gaps, one stamp)
        without looking their chunk up again for each."""
        if self._junk is not None:
            self._emit_junk(h, before_frame=True)
        buf, base, out, numbers = self._buf, self._base, self._out, self._numbers
        cends = self._ends
        k = bisect_right(cends, base + h)
        inside = cends[k] - base  # the chunk of h ends before this
        channel = self.channel
        for end in ends:
            if h >= inside:  # the run went on into a later chunk
                k = bisect_right(cends, base + h)
                inside = cends[k] - base
            if end > inside:  # across two chunks: their stamps may show a pause inside it
                self._frame(h, end, buf[h + 2], buf[h + 3], True)
                h = end
                continue
            if self._given_bounds[k] is not None:
                self._frame(h, end, buf[h + 2], buf[h + 3], True)
                h = end
                continue
            t, t_lo, t_hi = self._bounds(h, k)
            te, end_lo, end_hi = self._bounds(end - 1, k)
            out.append(Frame(next(numbers), t, te, bytes(buf[h:end]), KIND_OF[buf[h]], buf[h + 2], buf[h + 3], True,
                             channel, False, 0, base + h, False, t_lo, t_hi, end_lo, end_hi))
            h = self._pos = end

    def _gap(self, k: int, last: int) -> tuple[int, int, int]:
        """The longest pause between the bytes of chunks k..last, beyond one character time, as
        placed and its bounds. Bytes of one read are a character apart, so pauses can only
        show between reads."""
        ends, ch = self._ends, self.char_ns
        gap = gap_lo = gap_hi = 0
        while k < last:
            j = ends[k] - 1 - self._base  # the last byte of chunk k, in _buf
            t0, lo0, hi0 = self._bounds(j, k)
            t1, lo1, hi1 = self._bounds(j + 1, k + 1)
            if t0 is None or t1 is None:
                return 0, 0, 0
            assert lo0 is not None and hi0 is not None and lo1 is not None and hi1 is not None  # timed
            gap, gap_lo, gap_hi = max(gap, t1 - t0 - ch), max(gap_lo, lo1 - hi0 - ch), max(gap_hi, hi1 - lo0 - ch)
            k += 1
        return min(max(gap, gap_lo), gap_hi), gap_lo, gap_hi

    def _bounds(self, i: int, k: int) -> tuple[int | None, int | None, int | None]:
        """(placed, earliest, latest) time of byte i of _buf, in chunk k. The latest: its chunk's
        stamp, less a character per later byte of it; the earliest: its chunk's first byte's, plus a
        character per byte before it in the chunk; placed: as `_time`, within them."""
        t = self._time(i, k)
        lo = self._lows[k]
        if t is None or lo is None:
            return t, t, t
        a = self._base + i
        hi = self._times[k]
        assert hi is not None  # timed, as t is
        hi -= (self._ends[k] - 1 - a) * self.char_ns
        lo = min(lo + (a - self._begins[k]) * self.char_ns, hi)
        return min(max(t, lo), hi), lo, hi

    def _time(self, i: int, k: int | None = None) -> int | None:
        """Time of byte i of _buf (in chunk k, when known): its chunk's time, less a character
        per later byte, but never before the previous chunk's last byte (a read that held bytes back)."""
        a = self._base + i
        if k is None:
            k = bisect_right(self._ends, a)
        t = self._times[k]
        if t is None:
            return None
        t -= (self._ends[k] - 1 - a) * self.char_ns
        floor = self._floors[k]
        return t if floor is None or t >= floor else floor

    def _trim(self) -> None:
        keep = self._pos if self._junk is None else self._junk
        if keep == len(self._buf) and keep:
            # Everything decided (reads that end on a frame boundary): start afresh.
            self._base += keep
            self._pos = 0
            self._junk = None
            self._buf.clear()
            self._ends.clear()
            self._begins.clear()
            self._times.clear()
            self._floors.clear()
            self._lows.clear()
            self._given_bounds.clear()
        elif keep:
            del self._buf[:keep]
            self._base += keep
            self._pos -= keep
            if self._junk is not None:
                self._junk -= keep
            drop = bisect_right(self._ends, self._base)
            if drop:
                del self._ends[:drop]
                del self._begins[:drop]
                del self._times[:drop]
                del self._floors[:drop]
                del self._lows[:drop]
                del self._given_bounds[:drop]


def fitting_rate(fit_ns: int) -> int | None:
    """The slowest of the servos' rates (the baud codes of appendix B) whose character time is at
    most `fit_ns`: the rate the bytes fit."""
    fits = [rate for rate in sorted(BAUD_CODES.values()) if char_ns(rate) <= fit_ns]
    return fits[0] if fits else None


def _channel(channel: int) -> str:
    return f"channel {channel}: " if channel else ""


def split(chunks: Iterable[Chunk], *, char_ns: int = 0, on_splitter: Callable[[Splitter], None] | None = None,
          warn: Callable[[str], None] | None = None, lane: LaneLike | None = None) -> Iterator[Frame | Junk | Tick]:
    """Frames and junk of a whole capture; one splitter per channel, numbered in one sequence.

    An empty chunk with a time (an idle live port) comes out as a Tick. A `lane` (lane.py) is
    offered each chunk read when the pass is through everything before it; what it takes
    never comes out here.
    """
    numbers = count(1)
    splitters: dict[int, Splitter] = {}
    chunks = iter(chunks)
    back: list[Chunk] = []  # chunks the lane looked at and left to this path, in order
    while True:
        if back:
            chunk, offer = back.pop(0), False
        elif (chunk := next(chunks, None)) is None:  # type: ignore[assignment]
            break
        else:
            offer = lane is not None
        if not chunk.data:
            if chunk.t_ns is not None:
                yield Tick(chunk.t_ns)
            continue
        sp = splitters.get(chunk.channel)
        if sp is None:
            sp = splitters[chunk.channel] = Splitter(char_ns=char_ns, channel=chunk.channel, numbers=numbers,
                                                     warn=warn)
            if on_splitter:
                on_splitter(sp)
        if offer and lane is not None and lane.ready(sp):
            # Everything before this chunk is through the whole pass (the consumer asked for more).
            back = lane.run(chunk, chunks, sp)
            continue
        yield from sp.feed(chunk.data, chunk.t_ns, chunk.start, chunk.prev_ns, chunk.latency_ns, chunk.bounds)
    for sp in splitters.values():
        yield from sp.flush()
