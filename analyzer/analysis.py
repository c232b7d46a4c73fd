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
        self.pairer = Pairer(self.state, timeout_ns=self.options.timeout_ns)
        self.timing = Timing(quality)
        self.rules = _active(self.options)
        self._tables: dict[tuple[str, int | None], list[Rule]] = {}
        self._queue: deque[Event] = deque()

    def feed(self, item: Decoded | Junk | Tick) -> list[Event]:
        if isinstance(item, Tick):
            self._closed(self.pairer.expire(item.t_ns))
            return self._drain()
        ev = Event(item)
        self._queue.append(ev)
        self._closed(self.pairer.record())
        x = Facts(ev, self.state, self.options)
        if isinstance(item, Junk):
            if item.t_ns is not None:
                self._closed(self.pairer.expire(item.t_ns))
            x.junk = item
            self._run(self._for(JUNK, None), x, ev)
            return self._drain()
        f = item.frame
        x.d = item
        if f.t_ns is not None:
            x.timed = True
            self._closed(self.pairer.expire(f.t_ns))
        if f.kind == COMMAND:
            x.prev_command, x.interval_ns = self.timing.command(ev)
            self._closed(self.pairer.command(ev, item))
        elif f.checksum_ok:
            x.paired, skipped, x.meanwhile = self.pairer.response(ev, item)
            self._closed(skipped)
        self._run(self._for(f.kind, f.cmd_id), x, ev)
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
        for e in closed:
            x = Facts(e.command, self.state, self.options, d=e.command.item, unanswered=[e])
            self._run(self._for(UNANSWERED, None), x, e.command)
            if e.fixed:
                self.state.mark_missing(e.servo)

    def _for(self, on: str, cmd_id: int | None) -> list[Rule]:
        """The active rules for a kind of record, in catalog order (cached per cmd_id)."""
        table = self._tables.get((on, cmd_id))
        if table is None:
            ons = {JUNK: (JUNK,), UNANSWERED: (UNANSWERED,), COMMAND: (FRAME, ON_COMMAND),
                   RESPONSE: (FRAME, RESPONSE)}[on]
            table = self._tables[(on, cmd_id)] = [
                r for r in self.rules if r.on in ons and (r.cmds is None or cmd_id in r.cmds)]
        return table

    def _run(self, rules: list[Rule], x: Facts, anchor: Event) -> None:
        levels = self.options.levels
        for r in rules:
            result = r.check(x)
            if result:
                for frames, message in _normal(result, anchor.n):
                    anchor.findings.append(Finding(r.id, levels.get(r.id, r.severity), frames, message, r.section))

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


def _active(options: Options) -> list[Rule]:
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
