"""The plain lane: runs of a healthy poll taken into the frame index in bulk, not a record at a time.

Most of a capture is one question and its answer, again and again: a read or a ping to one
servo, answered at once, each frame a block of its own (pcapng from `export`, the sim, a
tap that stamps its bytes). For such a pair the careful path (splitter, dissector, analysis,
index) makes a Frame, a Decoded, an Event and a Facts refill each, and finds nothing. The
lane takes the pair straight from its two chunks into the index's columns, with what
analysis would have added (pairing, latency, interval), and stops at the first record
that is anything else: that record, and all after it until the lane can start again,
take the careful path.

The lane starts only where the careful path has nothing pending (no bytes in the
splitter, no answer expected, no async write armed), so it ends with the analysis
and the index in the state the careful path would have left them:
- the splitter's stream offset, frame numbers, last time and read-fit counts;
- the pairer's counts, the last command (analysis's `prev_command`), the capture's extent;
- the bus state, replayed at the end of each slice from the last answer of each servo and
  command (a read changes nothing but a servo's readings, the last of each wins), so the
  index's checkpoints every CHECKPOINT records are the careful path's.
A pair is plain when no rule has anything to say of it: the commands whose clean frames
raise no rule at all (analysis._for with no signals), no signal raised (an interval
inside the limits, an answer inside the timeout and the latency limit, no broadcast).

The compiled core's lane_pairs takes the runs between two checkpoints, on a capture read
whole from disk; this module's loop takes the rest, and is the definition. tests/test_lane.py
holds both to the careful path on every capture the tests know, every edge the lane must stop
at, and random polls.
"""
from __future__ import annotations

import copy
import operator
import struct
from array import array
from collections.abc import Callable, Iterator
from itertools import compress, islice
from typing import Any

from dissectors import REGISTRY, Cmd, Spec
from dissectors.envelope import BROADCAST, HEAD, KIND_OF, OVERHEAD

from . import core
from .analysis import Analyzer
from .core import frame_ends
from .framing import TAKEN, Splitter
from .index import CHECKPOINT, CHECKSUM_OK, FrameIndex
from .model import COMMAND, RESPONSE, Chunk, Decoded, Event
from .pairing import ECHO_DATA_ID
from .state import BusState

# Commands that change a servo or the bus (state._command follows them), or that a baud watch reads.
_ACTING = frozenset((Cmd.ASYNC_WRITE, Cmd.ASYNC_ACTIVATE, Cmd.WRITE_DATA, Cmd.SYNC, Cmd.STOP, Cmd.DAMPING,
                     Cmd.SINGLE_TURN_BASIC, Cmd.SINGLE_TURN_TIME, Cmd.SINGLE_TURN_SPEED, Cmd.MULTI_TURN_BASIC,
                     Cmd.MULTI_TURN_TIME, Cmd.MULTI_TURN_SPEED, Cmd.RESET_LOOP, Cmd.SET_ORIGIN))
_U32 = 0xFFFFFFFF
_I32 = 0x7FFFFFFF
# The compiled lane writes the index's columns as native ints of these sizes; elsewhere, the Python one.
_SIZES = {"q": 8, "I": 4, "h": 2, "i": 4, "H": 2, "B": 1}
_FAST = core.compiled is not None and all(array(code).itemsize == n for code, n in _SIZES.items())
_PLAIN_ROW = 32  # a cmd_id's entry in the compiled lane's table
_FLAGS2 = array("H", [CHECKSUM_OK, CHECKSUM_OK]).tobytes()  # a pair's `flags`
_RESPONSES2 = array("h", [1, -1]).tobytes()  # and its `responses`


Guard = tuple[struct.Struct, int, int]  # the field's struct, its offset in the frame, the bits


def plain_table(plain: dict[int, tuple[int, int, tuple[Guard, ...]]]) -> bytes:
    """The compiled lane's view of `plain`: per cmd_id the two frame sizes, then its guards (at most
    two, of one, two or four bytes: a command with others is left to the Python loop)."""
    table = bytearray(256 * _PLAIN_ROW)
    for cmd_id, (ask, answer, guards) in plain.items():
        if len(guards) > 2 or any(st.size not in (1, 2, 4) for st, _, _ in guards):
            continue
        struct.pack_into("<HHB", table, cmd_id * _PLAIN_ROW, ask, answer, len(guards))
        for g, (st, at, bits) in enumerate(guards):
            struct.pack_into("<HBxI", table, cmd_id * _PLAIN_ROW + 8 + 8 * g, at, st.size, bits)
    return bytes(table)


def plain_commands(analyzer: Analyzer) -> dict[int, tuple[int, int, tuple[Guard, ...]]]:
    """cmd_id -> (command frame size, answer frame size, guards) of the questions the lane takes.

    A clean frame of these is looked at by no rule, or only by rules with `bits`: an answer with
    one of those bits set in its field is not plain (its guards say so)."""
    out: dict[int, tuple[int, int, tuple[Guard, ...]]] = {}
    for (kind, cmd_id), ask in REGISTRY.items():
        answer = REGISTRY.get((RESPONSE, cmd_id))
        if kind != COMMAND or answer is None or cmd_id in _ACTING or cmd_id in ECHO_DATA_ID:
            continue
        if ask.response != "fixed" or not (ask.documented and answer.documented):
            continue
        if not (_servo_first(ask) and _servo_first(answer)):
            continue
        if analyzer._for(COMMAND, cmd_id, False, 0):
            continue  # a rule looks at every clean one
        guards = []
        for r in analyzer._for(RESPONSE, cmd_id, False, 0):
            bits = r.bits
            at = None if bits is None else answer.flat_field(bits[0])
            if bits is None or at is None:
                break  # a rule looks at every clean answer
            guards.append((at[0], HEAD + at[1], bits[1]))
        else:
            assert ask.flat is not None and answer.flat is not None  # _servo_first says so
            out[cmd_id] = (OVERHEAD + ask.flat[0].size, OVERHEAD + answer.flat[0].size, tuple(guards))
    return out


def _servo_first(spec: Spec) -> bool:
    """A flat layout of one fixed size whose first field is the servo id, a byte."""
    at = spec.flat_field("servo_id")
    return at is not None and at[1] == 0 and at[0].size == 1 and spec.flat is not None and spec.flat[0].size < 0xFF


class Lane:
    """Takes plain pairs from a capture's chunks into `index` (see the module's docstring).

    Each pair is readable in the index as soon as it is written (a source may keep the lane
    waiting for the next chunk). `stopped()` is asked at each checkpoint (every CHECKPOINT
    records): the lane hands the rest back, so that the pass sees its stop. `on_rows(lo, hi)` is
    told of the records written, every `every` of them and at the end of a run (the TUI counts
    its statistics from the columns, and tells its reader)."""

    def __init__(self, index: FrameIndex, analyzer: Analyzer, *, stopped: Callable[[], bool] = lambda: False,
                 on_rows: Callable[[int, int], None] | None = None, every: int = CHECKPOINT,
                 whole: bool = False) -> None:
        self.index = index
        self.analyzer = analyzer
        self.plain = plain_commands(analyzer)
        self.stopped = stopped
        self.on_rows = on_rows
        self.every = min(every, CHECKPOINT)  # records between two calls of on_rows, at most
        self.told = 0  # records on_rows has been told of
        # The compiled lane (core.lane_pairs) takes runs between checkpoints; this loop, the rest. It
        # shows what it took only as it returns: so only on a `whole` capture, whose chunks never keep
        # it waiting (this loop shows each pair at once).
        compiled = getattr(core.compiled, "lane_pairs", None) if _FAST and whole else None
        self.fast: Callable[..., tuple[Any, ...]] | None = compiled
        self.table = plain_table(self.plain)
        self.taken = 0  # records the lane wrote

    def ready(self, sp: Splitter) -> bool:
        """Can a run start at the next chunk: nothing pending anywhere, a time to go on from?"""
        a = self.analyzer
        return (bool(self.plain) and not sp._buf and sp._last_t is not None and not a._queue and not a.pairer.open
                and not a.state.async_armed and self.index.count == self.index.analysed)

    def run(self, chunk: Chunk, chunks: Iterator[Chunk], sp: Splitter) -> list[Chunk]:
        """Take plain pairs from `chunk` on. Returns the chunks looked at and not taken, in order,
        for the careful path: empty when the chunks ended inside the run."""
        ix, a = self.index, self.analyzer
        o, pairer = a.options, a.pairer
        plain = self.plain
        ch, lat_ch = sp.char_ns, pairer.char_ns
        timeout, lat_max = o.timeout_ns, o.latency_max_ns
        int_min, int_max = o.interval_min_ns, o.interval_max_ns
        channel = sp.channel
        prev = a._prev_command
        prev_t = prev_lo = prev_hi = None
        if prev is not None and prev.t_ns is not None:
            prev_t = prev.t_ns
            prev_lo = prev_t if prev.t_lo_ns is None else prev.t_lo_ns
            prev_hi = prev_t if prev.t_hi_ns is None else prev.t_hi_ns
        floor = sp._last_t
        assert floor is not None  # ready() says so
        offset, size, t_col, dur, chan, kind, flags = ix.offset, ix.size, ix.t, ix.dur, ix.channel, ix.kind, ix.flags
        cmd_col, servo_col, length_col, pair, responses, latency = (
            ix.cmd_id, ix.servo, ix.length, ix.pair, ix.responses, ix.latency)
        put, odd = ix._put, ix._odd
        s = _Slice(self, sp, ix.count)
        base, i = sp._base, ix.count
        back: list[Chunk] = []
        ask: Chunk | None = chunk
        pulled: Chunk | None = None  # an answer the compiled lane read and left to this loop
        fast = self.fast
        while ask is not None:
            if fast is not None and pulled is None and (prev_t is None or prev_lo == prev_t == prev_hi):
                # The compiled lane, up to the next checkpoint: it stops at what this loop must see.
                room = (CHECKPOINT - i % CHECKPOINT) // 2 if i % CHECKPOINT else 0
                room = min(room, max(1, (self.every - (i - self.told) + 1) // 2))  # and to the next on_rows
                if room:
                    params = (channel, ch, lat_ch, timeout, lat_max, int_min, int_max, floor, prev_t is not None,
                              prev_t or 0, base, i)
                    k, nxt, pulled, floor, got_t, base, got_fit, got_crowded, got_reads, got_end, ended, cols = fast(
                        chunks, ask, self.table, TAKEN, params, room)
                    if k:
                        i = self._write(s, i, k, channel, cols)
                        prev_t = prev_lo = prev_hi = got_t
                        sp._fits(got_fit, got_crowded, got_reads)
                        s.end = got_end if s.end is None or got_end > s.end else s.end
                    if ended:
                        ask = None
                        break
                    ask = nxt  # this loop looks at it (and at `pulled`, when the lane read its answer)
            data = ask.data
            n = len(data)
            # The question: a chunk of one whole plain command, timed after the one before.
            if (ask.channel != channel or ask.prev_ns is not None or ask.start or ask.bounds is not None
                    or (t_end := ask.t_ns) is None or t_end < floor or frame_ends(data, 0, TAKEN) != [n]
                    or KIND_OF[data[0]] != COMMAND):
                back = [ask]
                break
            sizes = plain.get(data[2])
            if sizes is None or n != sizes[0] or (servo := data[HEAD]) == BROADCAST:
                back = [ask]
                break
            t = max(t_end - (n - 1) * ch, floor)
            interval = int_lo = int_hi = -1
            if prev_t is not None:
                assert prev_lo is not None and prev_hi is not None
                interval, int_lo, int_hi = t - prev_t, t - prev_hi, t - prev_lo
                if int_lo < int_min or int_hi > int_max:
                    back = [ask]  # too soon, or too late within a burst: the rules have something to say
                    break
            answer, pulled = (pulled, None) if pulled is not None else (next(chunks, None), None)
            if answer is None:
                back = [ask]
                break
            data_r = answer.data
            m = len(data_r)
            r_end = answer.t_ns
            if (answer.channel != channel or answer.prev_ns is not None or answer.start or answer.bounds is not None
                    or r_end is None or r_end < t_end or m != sizes[1] or frame_ends(data_r, 0, TAKEN) != [m]
                    or KIND_OF[data_r[0]] != RESPONSE or data_r[2] != data[2] or data_r[HEAD] != servo):
                back = [ask, answer]  # the answer is not plain: both take the careful path
                break
            if sizes[2] and any(st.unpack_from(data_r, at)[0] & bits for st, at, bits in sizes[2]):
                back = [ask, answer]  # a rule has something to say of this answer
                break
            rt = max(r_end - (m - 1) * ch, t_end)
            silence = rt - lat_ch - t_end
            lat = silence if silence > 0 else 0
            if rt > t_end + timeout or lat > lat_max:
                back = [ask, answer]
                break
            # Both plain: into the columns, as FrameIndex.add and complete would write them.
            if i % CHECKPOINT == 0:
                if self.stopped():
                    back = [ask, answer]
                    break
                s.checkpoint()
            if i - self.told >= self.every:
                s.tell(i)
            cmd_id = data[2]
            for at, nb, tt, te, k in ((base, n, t, t_end, 0), (base + n, m, rt, r_end, 1)):
                if k and (i + 1) % CHECKPOINT == 0:
                    s.checkpoint()  # between the pair's two records: the command is in the state it keeps
                offset.append(at)
                size.append(nb)
                t_col.append(tt)
                if 0 <= te - tt < _U32:
                    dur.append(te - tt)
                else:
                    odd[("dur", i + k + 1)] = te
                    dur.append(_U32)
                chan.append(channel)
                kind.append(k)
                flags.append(CHECKSUM_OK)
                cmd_col.append(cmd_id)
                servo_col.append(servo)
                length_col.append(nb - OVERHEAD)
            pair.append(i + 2)
            responses.append(1)
            latency.append(-1)
            pair.append(i + 1)
            responses.append(-1)
            if lat < _I32:
                latency.append(lat)
            else:
                odd[("latency", i + 2)] = lat
                latency.append(-1)
            if interval >= 0:
                put("interval", i, interval + 1)
                if int_lo != interval:  # the command before was a serial read's: its bounds have width
                    put("int_lo", i, interval - int_lo)
                if int_hi != interval:
                    put("int_hi", i, int_hi - interval)
            sp._fit(t_end - floor, n)  # each read's fit, as Splitter.feed counts it
            sp._fit(r_end - t_end, m)
            s.end = r_end if s.end is None or r_end > s.end else s.end
            prev_t = prev_lo = prev_hi = t
            floor = r_end
            base += n + m
            i += 2
            ix.count = i  # readable: its columns are written
            ix.analysed = i
            ask = next(chunks, None)
        s.close(i, base, floor)
        return back


    def _write(self, s: _Slice, i: int, k: int, channel: int, cols: tuple[bytes, ...]) -> int:
        """Append the k pairs the compiled lane wrote as columns, from record i; the next record."""
        ix = self.index
        offset, size, t, dur, cmd_id, servo, length, latency, interval, pair = cols
        ix.offset.frombytes(offset)
        ix.size.frombytes(size)
        ix.t.frombytes(t)
        ix.dur.frombytes(dur)
        ix.channel.frombytes(bytes((channel,)) * (2 * k))
        ix.kind.frombytes(b"\x00\x01" * k)
        ix.flags.frombytes(_FLAGS2 * k)
        ix.cmd_id.frombytes(cmd_id)
        ix.servo.frombytes(servo)
        ix.length.frombytes(length)
        ix.pair.frombytes(pair)
        ix.responses.frombytes(_RESPONSES2 * k)
        ix.latency.frombytes(latency)
        col = ix.widths.get("interval")
        if col is None:
            col = ix.widths["interval"] = array("i")
        if len(col) < i:
            col.frombytes(bytes(4 * (i - len(col))))
        del col[i:]
        col.frombytes(interval)
        end = i + 2 * k
        ix.count = ix.analysed = end
        if end - self.told >= self.every:
            s.tell(end)
        return end


class _Slice:
    """What a run wrote since it began, and how to leave everything as the careful path would."""

    def __init__(self, lane: Lane, sp: Splitter, start: int) -> None:
        self.lane, self.sp, self.start = lane, sp, start
        lane.told = start  # what came before took the careful path: its events were counted
        self.end = lane.analyzer._facts.end_ns  # the capture's last byte so far
        self._replayed = start  # the run's records the index's own state has taken (its checkpoints)

    def tell(self, i: int) -> None:
        """on_rows of the records written since it was last told, up to i."""
        lane = self.lane
        if i > lane.told:
            told, lane.told = lane.told, i
            if lane.on_rows is not None:
                lane.on_rows(told, i)

    def checkpoint(self) -> None:
        """The index's state before the record about to be written, kept as FrameIndex.add keeps it."""
        ix = self.lane.index
        upto = len(ix.kind)
        _replay(ix._state, ix, self._replayed, upto)
        self._replayed = upto
        ix._checkpoints.append(copy.deepcopy(ix._state))

    def close(self, i: int, base: int, floor: int) -> None:
        """The run wrote records start..i-1, ending at stream offset `base` and time `floor`."""
        lane, sp = self.lane, self.sp
        ix, a = lane.index, lane.analyzer
        taken = i - self.start
        if not taken:
            return
        sp._base, sp._last_t = base, floor
        next(islice(sp._numbers, taken - 1, taken), None)  # the numbers the lane's records took
        pairer = a.pairer
        pairer.records += taken
        pairer.commands += taken // 2
        x = a._facts
        if x.start_ns is None:
            x.start_ns = ix.t[self.start]
        x.end_ns = a._unanswered.end_ns = self.end
        _replay(ix._state, ix, self._replayed, i)
        _replay(a.state, ix, self.start, i)
        last = ix.item(i - 2)  # a run ends with a whole pair: its command
        assert isinstance(last, Decoded)
        a._prev_command = last.frame
        pairer.last_command = Event(last)
        lane.taken += taken
        ix.count = ix.analysed = i
        self.tell(i)


def _replay(state: BusState, ix: FrameIndex, lo: int, hi: int) -> None:
    """The bus state after the plain pairs of records lo..hi-1: the servos asked become known, in
    order, then each servo and command's last answer, in the order they came (a read changes nothing
    but a servo's readings, and each answer overwrites what it reads)."""
    kinds, servos = ix.kind[lo:hi], ix.servo[lo:hi]
    for servo in dict.fromkeys(compress(servos, map(operator.not_, kinds))):
        state.servo(servo)
    answers = dict(zip(zip(compress(servos, kinds), compress(ix.cmd_id[lo:hi], kinds), strict=True),
                       compress(range(lo, hi), kinds), strict=True))
    for i in sorted(answers.values()):
        d = ix.item(i)
        assert isinstance(d, Decoded)
        state.update(d)
