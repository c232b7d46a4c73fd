"""Analysis: decoded records in, Events out, with pairing, timing, bus state and findings.

For each record, in order: expire the responses whose timeout has passed
(or that have waited too many records, for captures without times),
pair (a command opens expectations, a response closes one), measure timing,
run the rules that apply to it against the bus state as it was, then update
the state. A command is held back until no response can still come, so its
`response_in` is complete when it is written; the records after it wait with
it, so the output stays in capture order.
"""
from __future__ import annotations

from collections import deque
from collections.abc import Iterable, Iterator

from .model import COMMAND, Decoded, Event, Finding, Junk, Tick
from .options import Options
from .pairing import Expectation, Pairer
from .rules import COMMAND as ON_COMMAND
from .rules import FRAME, JUNK, RESPONSE, RULES, SEVERITIES, UNANSWERED, Facts, Rule
from .state import BusState
from .timing import Timing


class Analyzer:
    def __init__(self, options: Options | None = None, quality: str = "none"):
        self.options = options or Options()
        self.state = BusState()
        self.pairer = Pairer(self.state, timeout_ns=self.options.timeout_ns, char_ns=self.options.char_ns)
        self.timing = Timing()
        self.rules = active_rules(self.options)
        self._tables: dict[tuple[str, int | None, bool], list[Rule]] = {}
        self._queue: deque[Event] = deque()
        # One Facts for records and one for unanswered expectations, refilled each time:
        # building one per record cost more than most of the rules.
        self._facts = Facts(None, self.state, self.options, quality=quality)
        self._unanswered = Facts(None, self.state, self.options, quality=quality)

    def feed(self, item: Decoded | Junk | Tick) -> list[Event]:
        if isinstance(item, Tick):
            self._closed(self.pairer.expire(item.t_ns))
            return self._drain()
        ev = Event(item)
        self._queue.append(ev)
        pairer = self.pairer
        self._closed(pairer.record())
        x = self._facts
        x.event, x.paired, x.meanwhile, x.prev_command, x.interval_ns = ev, None, None, None, None
        if isinstance(item, Junk):
            if item.t_ns is not None and pairer.open:
                self._closed(pairer.expire(item.t_ns))
            x.junk, x.d, x.timed = item, None, item.t_ns is not None
            self._run(self._for(JUNK, None, False), x, ev)
            return self._drain()
        f = item.frame
        x.d, x.junk, x.timed = item, None, f.t_ns is not None
        if f.t_ns is not None and pairer.open:
            self._closed(pairer.expire(f.t_ns))
        if f.kind == COMMAND:
            x.prev_command, x.interval_ns = self.timing.command(ev)
            ev.interval_ns = x.interval_ns
            self._closed(self.pairer.command(ev, item))
        elif f.checksum_ok:
            x.paired, skipped, x.meanwhile = self.pairer.response(ev, item)
            self._closed(skipped)
        clean = f.checksum_ok is True and not (f.truncated or f.gap_ns or item.malformed) and item.documented
        self._run(self._for(f.kind, f.cmd_id, not clean), x, ev)
        self.state.update(item)
        return self._drain()

    def flush(self) -> list[Event]:
        """The capture has ended: whatever is still expected is not coming."""
        self._closed(self.pairer.close_all())
        out = list(self._queue)
        self._queue.clear()
        return out

    def _closed(self, closed: list[Expectation]) -> None:
        """Run the unanswered rules on expectations that closed with no response."""
        if not closed:
            return
        x = self._unanswered
        for e in closed:
            x.event, x.d, x.unanswered = e.command, e.command.item, [e]
            self._run(self._for(UNANSWERED, None, False), x, e.command)
            if e.fixed:
                self.state.mark_missing(e.servo)

    def _for(self, on: str, cmd_id: int | None, anomalous: bool) -> list[Rule]:
        """The active rules for a kind of record, in catalog order (cached)."""
        key = (on, cmd_id, anomalous)
        table = self._tables.get(key)
        if table is None:
            ons = {JUNK: (JUNK,), UNANSWERED: (UNANSWERED,), COMMAND: (ON_COMMAND,), RESPONSE: (RESPONSE,)}[on]
            if anomalous:
                ons = (FRAME, *ons)
            table = self._tables[key] = [
                r for r in self.rules if r.on in ons and (r.cmds is None or cmd_id in r.cmds)]
        return table

    def _run(self, rules: list[Rule], x: Facts, anchor: Event) -> None:
        for r in rules:
            result = r.check(x)
            if result:
                severity = self.options.levels.get(r.id, r.severity)
                for frames, message in _normal(result, anchor.n):
                    anchor.findings.append(Finding(r.id, severity, frames, message, r.section))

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
