"""Analysis: decoded records in, Events out, with pairing, timing, bus state and findings.

For each record, in order: expire the responses whose timeout has passed
(or that have waited too many records, for captures without times),
pair (a command opens expectations, a response closes one), measure timing,
run the rules that apply to it against the bus state as it was, then update
the state. A frame cut short gets only the rules about being cut. A command
is held back until no response can still come, so its `response_in` is
complete when it is written; the records after it wait with it, so the
output stays in capture order.
"""
from __future__ import annotations

from collections import deque
from collections.abc import Iterable, Iterator, Sequence

from dissectors import Cmd
from dissectors.envelope import BROADCAST

from .bounds import Undecided
from .model import COMMAND, Decoded, Event, Finding, Frame, Junk, Tick
from .options import SEVERITIES, Options
from .pairing import Expectation, Pairer
from .rules import (
    AHEAD,
    ARMED,
    COLLIDED,
    FAST,
    FRAME,
    IS_SYNC,
    JUNK,
    LATE,
    RESPONSE,
    RULES,
    SLOW,
    TO_BROADCAST,
    TRUNCATED,
    UNANSWERED,
    UNPAIRED,
    Facts,
    Pair,
    Rule,
    ended_early,
)
from .state import BusState

SYNC = Cmd.SYNC  # looked up once: an enum member's look-up costs about 70 ns


class Analyzer:
    def __init__(self, options: Options | None = None, quality: str = "none"):
        self.options = options or Options()
        self.state = BusState()
        self.pairer = Pairer(self.state, timeout_ns=self.options.timeout_ns, char_ns=self.options.char_ns)
        self.undecided: dict[str, Undecided] = {}  # rule id -> the cases its bounds left undecided
        self._gap_limit = self.options.gap_chars * self.options.char_ns  # a pause inside a frame beyond this
        self._prev_command: Frame | None = None
        self.rules = active_rules(self.options)
        self._tables: dict[tuple[str, int | None, bool, int], list[Rule]] = {}
        self._queue: deque[Event] = deque()
        # One Facts for records and one for unanswered expectations, refilled each time:
        # building one per record cost more than most of the rules.
        self._facts = Facts(None, self.state, self.options, quality=quality, undecided=self.undecided)
        self._unanswered = Facts(None, self.state, self.options, quality=quality, undecided=self.undecided)

    def set_baud(self, baud: int) -> None:
        """Follow a baud-rate change on the bus: character times from here on are at `baud`."""
        self.options.baud = baud
        self.pairer.char_ns = self.options.char_ns
        self._gap_limit = self.options.gap_chars * self.options.char_ns

    def feed(self, item: Decoded | Junk | Tick) -> list[Event]:
        pairer = self.pairer
        if type(item) is Tick:
            self._seen(item.t_ns, item.t_ns)
            self._closed(pairer.expire(item.t_ns))
            return self._drain()
        ev = Event(item)
        self._queue.append(ev)
        if type(item) is Junk:
            junk: Junk | None = item
            d: Decoded | None = None
            rec: Junk | Frame = item
        else:
            junk, d = None, item
            rec = f = item.frame  # f: bound for frames only, used after junk has returned
        t = rec.t_ns
        pairer.records += 1
        open_ = pairer.open
        if open_:
            # Only what is at the front can have waited too long (see Pairer.front).
            e = open_[0]
            deadline = e.deadline_ns
            if deadline is None:
                if pairer.records - e.record > pairer.max_records:
                    self._closed(pairer.front(t))
            elif t is not None and deadline < t:
                self._closed(pairer.front(t))
        x = self._facts
        if t is not None:
            if x.start_ns is None:
                x.start_ns = t
            t_end = rec.t_end_ns
            if t_end is not None and (x.end_ns is None or t_end > x.end_ns):
                x.end_ns = self._unanswered.end_ns = t_end
        elif rec.t_end_ns is not None:
            self._seen(None, rec.t_end_ns)
        x.event, x.paired, x.meanwhile, x.prev_command, x.interval_ns = ev, None, None, None, None
        x.collided = x.ahead = ()
        x.timed, x.commands_seen = t is not None, pairer.commands
        if d is None:
            x.junk, x.d = junk, None
            self._run(self._for(JUNK, None, False, 0), x, ev)
            return self._drain()
        x.d, x.junk = d, None
        if f.truncated:
            # Cut short: its header may be noise, so no meaning is read into it (no pairing,
            # timing, state or parameter rules), only that it was cut.
            self._run(self._for(TRUNCATED, None, False, 0), x, ev)
            return self._drain()
        o = self.options
        signals = ARMED if self.state.async_armed else 0
        if f.kind == COMMAND:
            a, self._prev_command = self._prev_command, f
            if a is not None:
                x.prev_command = a
                if t is not None and a.t_ns is not None:
                    x.interval_ns = ev.interval_ns = t - a.t_ns
                    # The bounds inline (model.earliest, latest): this runs for every command.
                    lo = ev.interval_lo_ns = (t if f.t_lo_ns is None else f.t_lo_ns) - (
                        a.t_ns if a.t_hi_ns is None else a.t_hi_ns)
                    hi = ev.interval_hi_ns = (t if f.t_hi_ns is None else f.t_hi_ns) - (
                        a.t_ns if a.t_lo_ns is None else a.t_lo_ns)
                    if lo < o.interval_min_ns:
                        signals |= FAST
                    if hi > o.interval_max_ns:
                        signals |= SLOW
            closed, x.collided = pairer.command(ev, d)
            if closed:
                self._closed(closed)
            if x.collided:
                signals |= COLLIDED
            if d.servo == BROADCAST:
                signals |= TO_BROADCAST
            if f.cmd_id == SYNC:
                signals |= IS_SYNC
        else:
            if f.checksum_ok is not None:
                x.paired, x.ahead, x.meanwhile, closed = pairer.response(ev, d)
                if x.paired is not None and not x.paired.fixed and f.checksum_ok:
                    self.state.answered(x.paired.servo)  # pairing finds the facts, the state keeps them
                if closed:
                    self._closed(closed)
                if x.ahead:
                    signals |= AHEAD
                if x.meanwhile is not None and x.paired is not None:
                    signals |= COLLIDED
                latency = ev.latency_hi_ns
                if latency is not None and latency > o.latency_max_ns:
                    signals |= LATE
            if x.paired is None:
                signals |= UNPAIRED
        clean = f.checksum_ok is True and not (f.gap_hi_ns > self._gap_limit or d.malformed) and d.documented
        self._run(self._for(f.kind, f.cmd_id, not clean, signals), x, ev)
        self.state.update(d)
        return self._drain()

    def flush(self) -> list[Event]:
        """The capture has ended: whatever is still expected is not coming."""
        self._closed(self.pairer.close_all())
        out = list(self._queue)
        self._queue.clear()
        return out

    def _seen(self, t_ns: int | None, t_end_ns: int | None) -> None:
        """Where the capture starts and (so far) ends in time."""
        x = self._facts
        if x.start_ns is None and t_ns is not None:
            x.start_ns = t_ns
        if t_end_ns is not None and (x.end_ns is None or t_end_ns > x.end_ns):
            x.end_ns = self._unanswered.end_ns = t_end_ns

    def _closed(self, closed: list[Expectation]) -> None:
        """Run the unanswered rules on expectations that closed with no response."""
        if not closed:
            return
        x = self._unanswered
        x.commands_seen = self.pairer.commands
        for e in closed:
            x.event, x.d, x.unanswered = e.command, e.request, [e]
            self._run(self._for(UNANSWERED, None, False, 0), x, e.command)
            if e.fixed and not ended_early(x, e):
                self.state.mark_missing(e.servo)

    def _for(self, on: str, cmd_id: int | None, anomalous: bool, signals: int) -> list[Rule]:
        """The active rules for a kind of record with these signals, in catalog order (cached).
        A rule's `needs` filters only commands and responses: the other kinds raise no signals."""
        key = (on, cmd_id, anomalous, signals)
        table = self._tables.get(key)
        if table is None:
            ons = {on}
            if anomalous:
                ons.add(FRAME)
            framed = on in (COMMAND, RESPONSE)
            table = self._tables[key] = [
                r for r in self.rules if r.on & ons and (r.cmds is None or cmd_id in r.cmds)
                and not (framed and r.needs and not r.needs & signals)]
        return table

    def _run(self, rules: list[Rule], x: Facts, anchor: Event) -> None:
        for r in rules:
            result = r.check(x)
            if result:
                severity = self.options.levels.get(r.id, r.severity)
                for frames, message in _normal(result, anchor.n):
                    # A finding belongs to its first frame (a collision found on the answer is the
                    # later command's): that record is still held, as it waits with the command answered.
                    held = anchor if frames[0] == anchor.n else self._held(frames[0])
                    if held is None:
                        held, frames = anchor, (anchor.n, *frames)
                    held.findings.append(Finding(r.id, severity, frames, message, r.section))

    def _held(self, n: int) -> Event | None:
        for ev in reversed(self._queue):
            if ev.n == n:
                return ev
        return None

    def _drain(self) -> list[Event]:
        q, out = self._queue, []
        while q and q[0].waiting == 0:
            out.append(q.popleft())
        return out


def _normal(result: str | Pair | Sequence[str | Pair], n: int) -> Iterable[Pair]:
    """A check's result as (frames, message) pairs: a message, a pair, or a list of either."""
    if isinstance(result, str):
        return [((n,), result)]
    if isinstance(result, tuple):
        return [result]
    return [((n,), r) if isinstance(r, str) else r for r in result]


def active_rules(options: Options) -> list[Rule]:
    """The catalog in order, less the rules switched off."""
    for rid, level in options.levels.items():
        if rid not in RULES:
            raise KeyError(rid)
        if level != "off" and level not in SEVERITIES:
            raise ValueError(level)
    return [r for r in RULES.values() if options.levels.get(r.id) != "off"]


def analyze(items: Iterable[Decoded | Junk], options: Options | None = None,
            quality: str = "none") -> Iterator[Event]:
    a = Analyzer(options, quality)
    for item in items:
        yield from a.feed(item)
    yield from a.flush()
