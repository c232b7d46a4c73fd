"""Analysis: decoded records in, Events out, with pairing, timing, bus state and findings.

For each record, in order: expire the responses whose timeout has passed
(or that have waited too many records, for captures without times),
pair (a command opens expectations, a response closes one), measure timing,
run the rules that apply to it against the bus state as it was, then update
the state. A frame cut short gets only the rules about being cut. A command is held back until no response can still come, so its
`response_in` is complete when it is written; the records after it wait with
it, so the output stays in capture order.
"""
from __future__ import annotations

from collections import deque
from collections.abc import Iterable, Iterator

from .model import COMMAND, ESTIMATED, Decoded, Event, Finding, Junk, Tick
from .options import Options
from .pairing import Expectation, Pairer
from .rules import FRAME, JUNK, RULES, SEVERITIES, TRUNCATED, UNANSWERED, Facts, Rule, ended_early
from .state import BusState
from .timing import Timing


class Analyzer:
    def __init__(self, options: Options | None = None, quality: str = "none"):
        self.options = options or Options()
        self.state = BusState()
        estimated = quality == ESTIMATED
        self.pairer = Pairer(self.state, timeout_ns=self.options.timeout_ns, char_ns=self.options.char_ns,
                             estimated=estimated)
        self.timing = Timing(estimated)
        self.rules = active_rules(self.options)
        self._tables: dict[tuple[str, int | None, bool], list[Rule]] = {}
        self._queue: deque[Event] = deque()
        # One Facts for records and one for unanswered expectations, refilled each time:
        # building one per record cost more than most of the rules.
        self._facts = Facts(None, self.state, self.options, quality=quality)
        self._unanswered = Facts(None, self.state, self.options, quality=quality)

    def set_baud(self, baud: int) -> None:
        """Follow a baud-rate change on the bus: character times from here on are at `baud`."""
        self.options.baud = baud
        self.pairer.char_ns = self.options.char_ns

    def feed(self, item: Decoded | Junk | Tick) -> list[Event]:
        pairer = self.pairer
        if isinstance(item, Tick):
            self._seen(item.t_ns, item.t_ns)
            self._closed(pairer.expire(item.t_ns))
            return self._drain()
        ev = Event(item)
        self._queue.append(ev)
        self._closed(pairer.record())
        x = self._facts
        x.event, x.paired, x.meanwhile, x.prev_command, x.interval_ns = ev, None, None, None, None
        x.collided = x.ahead = ()
        rec = item if isinstance(item, Junk) else item.frame
        self._seen(rec.t_ns, rec.t_end_ns)
        if rec.t_ns is not None and pairer.open:
            self._closed(pairer.expire(rec.t_ns))
        x.timed, x.commands_seen = rec.t_ns is not None, pairer.commands
        if isinstance(item, Junk):
            x.junk, x.d = item, None
            self._run(self._for(JUNK, None, False), x, ev)
            return self._drain()
        f = rec
        x.d, x.junk = item, None
        if f.truncated:
            # Cut short: its header may be noise, so no meaning is read into it (no pairing,
            # timing, state or parameter rules), only that it was cut.
            self._run(self._for(TRUNCATED, None, False), x, ev)
            return self._drain()
        if f.kind == COMMAND:
            x.prev_command, x.interval_ns = self.timing.command(ev)
            ev.interval_ns = x.interval_ns
            closed, x.collided = pairer.command(ev, item)
            self._closed(closed)
        elif f.checksum_ok:
            x.paired, x.ahead, x.meanwhile, closed = pairer.response(ev, item)
            self._closed(closed)
        clean = f.checksum_ok is True and not (f.gap_ns or item.malformed) and item.documented
        self._run(self._for(f.kind, f.cmd_id, not clean), x, ev)
        self.state.update(item)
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
            x.event, x.d, x.unanswered = e.command, e.command.item, [e]
            self._run(self._for(UNANSWERED, None, False), x, e.command)
            if e.fixed and not ended_early(x, e):
                self.state.mark_missing(e.servo)

    def _for(self, on: str, cmd_id: int | None, anomalous: bool) -> list[Rule]:
        """The active rules for a kind of record, in catalog order (cached)."""
        key = (on, cmd_id, anomalous)
        table = self._tables.get(key)
        if table is None:
            ons = {on}
            if anomalous:
                ons.add(FRAME)
            table = self._tables[key] = [
                r for r in self.rules if r.on & ons and (r.cmds is None or cmd_id in r.cmds)]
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


def _normal(result, n: int) -> Iterable[tuple[tuple[int, ...], str]]:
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
