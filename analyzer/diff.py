"""Two captures compared transaction by transaction, for CI (`servoshark diff`).

A transaction is a command and the responses that answer it (`Event.response_in`,
`Event.request_in`), or a record that answers nothing: an unsolicited response, a
junk run. Each has a key that ignores time: per frame its direction, command,
servo, fields and units (minus the ignored names) and whether it checked out.
The two sequences of keys are aligned as difflib aligns lines, never by time:
runs of equal transactions, and between them transactions missing from the new
capture, added to it, or changed (the same command to the same servo, with other
values or answers). Matched transactions are then compared for findings that
appeared or cleared, and for intervals and latencies that moved by more than a
tolerance.

Memory: no Event is kept. Each capture is held as columns of machine integers per
transaction: a 64-bit hash of its key, what it is (command and servo, an index into
a short table), its first frame number and command interval; per answer its frame
number and latency; its frames' bytes, back to back; and its findings as one shared
tuple (the empty one for most): about 100 bytes a transaction. Two keys are taken
as equal when their hashes are. The values of a transaction that differs are
dissected again from its bytes to say what changed; differences are yielded as
they are found, never all held.
"""
from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from array import array
from collections import Counter, deque
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from difflib import SequenceMatcher
from itertools import pairwise
from typing import Any, TextIO

from dissectors.envelope import BROADCAST
from dissectors.fields import FIELDS, Field

from .model import COMMAND, Chunk, Decoded, Event, Finding, Junk
from .output.report import junit_failure, junit_suite, write_junit_suite
from .output.summary import data_value, field_value, marks, summary
from .pipeline import decode
from .rules import RULES

# Findings that only times make: not compared when timing is not, and compared only when the time
# each is about (the command interval, an answer's latency, a pause inside a frame) moved beyond the tolerance.
TIME_RULES = frozenset(r.id for r in RULES.values() if r.needs_time)
_MEASURE = {"timing.command_interval": "interval", "timing.command_interval_slow": "interval",
            "timing.response_latency": "latency", "timing.intra_frame_gap": "gap"}
_DATA_COMMANDS = frozenset(("read_data", "write_data"))  # whose values are those of a data_id
WINDOW = 2000  # transactions of each capture aligned at once (difflib is quadratic in the worst case)
_NONE = -(2**63)  # "no value" in an array of times

# (dir, cmd_id, cmd, servo, ((name, value), ...)): a frame's key
FrameKey = tuple[str, int | None, str, int | None, tuple[tuple[str, object], ...]]
Key = tuple[FrameKey, tuple[FrameKey, ...]]  # a transaction: its first frame's key and its answers'
Label = tuple[str, int | None, str, int | None, str | None]  # dir, cmd_id, cmd, servo, data_name
Findings = tuple[tuple[str, str], ...]  # (rule, message), sorted


class Side:
    """One capture's transactions, as columns (see the module's docstring)."""

    def __init__(self, timing: str, ignore: Ignore | None = None) -> None:
        self.timing = timing
        self.ignore = ignore or Ignore()
        self.key = array("q")  # hash of the key
        self.label = array("q")  # index into labels
        self.labels: list[Label] = []  # of each first frame
        self._label_ids: dict[Label, int] = {}
        self.n = array("q")
        self.interval = array("q")
        self.gap = array("q")  # the longest pause inside any of its frames
        self.first_answer = array("q", [0])  # answers of transaction i: first_answer[i]:first_answer[i + 1]
        self.answer_n = array("q")
        self.latency = array("q")
        self.raw = bytearray()
        self.frame_end = array("q", [0])  # transaction i's frames: frame_end[i + first_answer[i]] and on
        self.findings: list[Findings] = []
        self._findings: dict[Findings, Findings] = {(): ()}

    def __len__(self) -> int:
        return len(self.key)

    def add(self, key: Key, raws: list[bytes], n: int, interval: int | None, answers: list[tuple[int, int | None]],
            findings: Findings, gap: int = 0) -> None:
        self.key.append(hash(key))
        first = key[0]
        head: Label = (*first[:4], _data_name(first))
        label = self._label_ids.get(head)
        if label is None:
            label = self._label_ids[head] = len(self.labels)
            self.labels.append(head)
        self.label.append(label)
        self.n.append(n)
        self.interval.append(_NONE if interval is None else interval)
        self.gap.append(gap)
        for an, latency in answers:
            self.answer_n.append(an)
            self.latency.append(_NONE if latency is None else latency)
        self.first_answer.append(len(self.answer_n))
        for raw in raws:
            self.raw += raw
            self.frame_end.append(len(self.raw))
        self.findings.append(self._findings.setdefault(findings, findings))

    def what(self, i: int) -> Label:
        """(dir, cmd_id, cmd, servo, data_name) of its first frame: what it is, whatever its values."""
        return self.labels[self.label[i]]

    def _raws(self, i: int) -> list[bytes]:
        first = i + self.first_answer[i]  # frames before it: one head per transaction and the answers
        ends = self.frame_end[first : first + 2 + self.first_answer[i + 1] - self.first_answer[i]]
        return [bytes(self.raw[a:b]) for a, b in pairwise(ends)]

    def get(self, i: int) -> Key:
        """The transaction's key, from its bytes dissected again."""
        if self.what(i)[0] == "junk":
            return _junk_key(self.what(i)[2], self._raws(i)[0], self.ignore), ()
        head, *answers = (frame_key(_dissected(raw), self.ignore) for raw in self._raws(i))
        return head, tuple(answers)

    def dissected(self, i: int) -> list[Decoded | Junk]:
        """Its frames (or its junk run) from their bytes again, numbered as in the capture; no times."""
        raws = self._raws(i)
        if self.what(i)[0] == "junk":
            return [Junk(self.n[i], None, None, raws[0], self.what(i)[2])]
        return [_dissected(raw) for raw in raws]

    def frames(self, i: int) -> list[int]:
        return [self.n[i], *self.answer_n[self.first_answer[i]:self.first_answer[i + 1]]]

    def latencies(self, i: int) -> list[int | None]:
        return [None if x == _NONE else x for x in self.latency[self.first_answer[i]:self.first_answer[i + 1]]]

    def interval_ns(self, i: int) -> int | None:
        x = self.interval[i]
        return None if x == _NONE else x

    def is_command(self, i: int) -> bool:
        return self.what(i)[0] == COMMAND


def _dissected(raw: bytes) -> Decoded:
    [d] = decode([Chunk(None, raw)])  # one frame's bytes alone split into that frame again
    if not isinstance(d, Decoded):
        raise ValueError(f"not one frame: {raw.hex(' ')}")
    return d


# -- transactions from events --------------------------------------------
def frame_key(d: Decoded, ignore: Ignore) -> FrameKey:
    """(dir, cmd_id, cmd, servo, ((name, value), ...)): fields, units and status, flattened, minus ignored names."""
    f = d.frame
    items: dict[str, object] = {}
    _flatten("", d.fields, items)
    _flatten("", d.units, items)
    if d.name == "unknown":
        items["content"] = f.content.hex()  # no fields to tell two unknown commands apart
    items.update(checksum_ok=f.checksum_ok, truncated=f.truncated, malformed=d.malformed)
    # read_data, write_data: a value is the data_id's (`--ignore temperature` drops data_id 4's, in any unit).
    data = items.get("data_name")
    value_ignored = isinstance(data, str) and ignore(data)
    return f.kind, f.cmd_id, d.name, d.servo, tuple(
        (k, v) for k, v in items.items()
        if not ignore(k) and not (value_ignored and (k == "value" or k.startswith("value_"))))


def _data_name(frame: FrameKey) -> str | None:
    """The data_id's name in a read_data or write_data frame's key, else None."""
    if frame[2] not in _DATA_COMMANDS:
        return None
    return next((v for k, v in frame[4] if k == "data_name" and isinstance(v, str)), None)


def _junk_key(reason: str, raw: bytes, ignore: Ignore) -> FrameKey:
    return "junk", None, reason, None, () if ignore("raw") else (("raw", raw.hex()),)


def _flatten(prefix: str, values: dict[str, Any], out: dict[str, Any]) -> None:
    for name, value in values.items():
        if isinstance(value, list) and value and isinstance(value[0], dict):  # sync records
            for i, rec in enumerate(value):
                _flatten(f"{prefix}{name}[{i}].", rec, out)
        else:
            out[prefix + name] = tuple(value) if isinstance(value, list) else value


class Ignore:
    """Names not compared: `position` also drops `position_deg`, `temperature_c` also `temperature`."""

    def __init__(self, names: Iterable[str] = ()) -> None:
        self.names = frozenset(names)

    def __call__(self, name: str) -> bool:
        if not self.names:
            return False
        base = name.rpartition(".")[2]
        return base in self.names or any(base.startswith(n + "_") or n.startswith(base + "_") for n in self.names)


@dataclass
class _Open:
    head: FrameKey
    n: int
    interval: int | None
    waiting: set[int]
    answers: list[tuple[int, int | None]] = field(default_factory=list)
    answer_keys: list[FrameKey] = field(default_factory=list)
    raws: list[bytes] = field(default_factory=list)
    findings: list[Finding] = field(default_factory=list)
    gap: int = 0


class Builder:
    """Turns a capture's analysed events, in capture order, into the transactions of `side`."""

    def __init__(self, side: Side) -> None:
        self.side = side
        self.ignore = side.ignore
        self.pending: deque[_Open] = deque()  # in order of their first frame; the head waits for its answers
        self.by_n: dict[int, _Open] = {}  # command frame number -> its transaction, while answers may come

    def add(self, ev: Event) -> None:
        item = ev.item
        if isinstance(item, Decoded):
            t = self.by_n.get(ev.request_in) if ev.request_in is not None else None
            if t is not None:
                t.waiting.discard(ev.n)
                t.answers.append((ev.n, ev.latency_ns))
                t.answer_keys.append(frame_key(item, self.ignore))
                t.raws.append(item.frame.raw)
                t.findings += ev.findings
                t.gap = max(t.gap, item.frame.gap_ns)
            else:
                t = _Open(frame_key(item, self.ignore), ev.n, ev.interval_ns, set(ev.response_in or ()),
                          findings=list(ev.findings), gap=item.frame.gap_ns)
                t.raws.append(item.frame.raw)
                self.pending.append(t)
                if t.waiting:
                    self.by_n[ev.n] = t
        else:
            t = _Open(_junk_key(item.reason, item.raw, self.ignore), item.n, None, set(),
                      findings=list(ev.findings))
            t.raws.append(item.raw)
            self.pending.append(t)
        self._close()

    def finish(self) -> Side:
        """The capture has ended: nothing more can come."""
        for t in self.pending:
            t.waiting.clear()
        self._close()
        return self.side

    def _close(self) -> None:
        pending = self.pending
        while pending and not pending[0].waiting:
            t = pending.popleft()
            self.by_n.pop(t.n, None)
            findings = tuple(sorted((f.rule, f.message) for f in t.findings))
            self.side.add((t.head, tuple(t.answer_keys)), t.raws, t.n, t.interval, t.answers, findings, t.gap)


def transactions(events: Iterable[Event], side: Side) -> Side:
    """Fill `side` from a capture's analysed events."""
    builder = Builder(side)
    for ev in events:
        builder.add(ev)
    return builder.finish()


# -- alignment --------------------------------------------------------------
def align(a: Sequence[int], b: Sequence[int], window: int = WINDOW) -> Iterator[tuple[str, int, int, int, int]]:
    """difflib's opcodes for `a` and `b`, found a window at a time.

    Equal runs are walked in step, at no cost; where they part, difflib aligns the
    next `window` elements of each, and its opcodes are taken up to its last match
    (which the window's end did not cut), from where the walk goes on.
    """
    i = j = 0
    na, nb = len(a), len(b)
    while i < na or j < nb:
        k = 0
        while i + k < na and j + k < nb and a[i + k] == b[j + k]:
            k += 1
        if k:
            yield "equal", i, i + k, j, j + k
            i, j = i + k, j + k
            continue
        ea, eb = min(na, i + window), min(nb, j + window)
        ops = SequenceMatcher(None, a[i:ea], b[j:eb], autojunk=False).get_opcodes()
        if ea < na or eb < nb:
            last = max((x for x, op in enumerate(ops) if op[0] == "equal"), default=None)
            if last is None:
                ops = [("replace" if ea > i and eb > j else "delete" if ea > i else "insert", 0, ea - i, 0, eb - j)]
            else:
                ops = ops[:last]
        for tag, a0, a1, b0, b1 in ops:
            yield tag, i + a0, i + a1, j + b0, j + b1
        i, j = i + ops[-1][2], j + ops[-1][4]


# -- differences -----------------------------------------------------------
@dataclass
class Change:
    name: str  # a field or unit (answer.position_deg), interval_ms, latency_ms, answers, finding
    golden: object
    new: object
    note: str = ""  # a finding's message
    text: str = ""  # the change as decode words it: `answer.position -60.2° -> 15.0°`


@dataclass
class Difference:
    kind: str  # "missing" (in golden only), "added" (in new only), "changed"
    golden: list[int]  # the transaction's frame numbers in each capture; empty when it is not there
    new: list[int]
    what: str  # e.g. "read_position servo 1"
    changes: list[Change] = field(default_factory=list)
    detail: str = ""  # for missing and added: the transaction's values, as decode shows them
    findings: tuple[tuple[str, str], ...] = ()  # for missing and added: its findings, (rule, message)


class Result:
    """A comparison. Its differences are found as they are iterated, so that a long capture's are never
    all held; `counts` and `equal` tell of those iterated so far."""

    def __init__(self, golden: Side, new: Side, timing: str, differences: Iterator[Difference]) -> None:
        self.golden_transactions = len(golden)
        self.new_transactions = len(new)
        self.timing = timing  # "compared", or why not
        self.counts = dict.fromkeys(("changed", "missing", "added"), 0)
        self._differences = differences

    def __iter__(self) -> Iterator[Difference]:
        for d in self._differences:
            self.counts[d.kind] += 1
            yield d

    @property
    def equal(self) -> bool:
        return not any(self.counts.values())


def compare(golden: Side, new: Side, *, tolerance_ns: int = 1_000_000, timing: bool = True) -> Result:
    if not timing:
        why = "not compared (--no-timing)"
    elif golden.timing == "none" or new.timing == "none":
        why = f"not compared: {'golden' if golden.timing == 'none' else 'new'} has no times"
    else:
        why = "compared"
    return Result(golden, new, why, _differences(golden, new, tolerance_ns, why == "compared"))


def _differences(golden: Side, new: Side, tolerance_ns: int, timing: bool) -> Iterator[Difference]:
    walk = _Walk(golden, new, tolerance_ns, timing)
    for tag, a0, a1, b0, b1 in align(golden.key, new.key):
        if tag == "equal":
            for k in range(a1 - a0):
                walk.matched(a0 + k, b0 + k)
                if walk.out:
                    yield from walk.out
                    walk.out.clear()
        else:
            walk.replaced(a0, a1, b0, b1)
            yield from walk.out
            walk.out.clear()


class _Walk:
    """The aligned transactions in order; an interval is compared only where the command before was matched too."""

    def __init__(self, golden: Side, new: Side, tolerance_ns: int, timing: bool) -> None:
        self.a, self.b = golden, new
        self.tolerance = tolerance_ns
        self.timing = timing
        self.out: list[Difference] = []
        self.prev: tuple[int | None, int | None] = (None, None)  # the last command seen in each capture
        self.last_pair: tuple[int | None, int | None] = (None, None)  # the last pair of commands matched

    def replaced(self, a0: int, a1: int, b0: int, b1: int) -> None:
        """Between two equal runs: the same command to the same servo is a change, the rest missing or added."""
        la = [self.a.what(i) for i in range(a0, a1)]
        lb = [self.b.what(j) for j in range(b0, b1)]
        for tag, x0, x1, y0, y1 in SequenceMatcher(None, la, lb, autojunk=False).get_opcodes():
            if tag == "equal":
                for k in range(x1 - x0):
                    self.matched(a0 + x0 + k, b0 + y0 + k)
                continue
            for i in range(a0 + x0, a0 + x1):
                self._alone(self.a, i, "missing")
            for j in range(b0 + y0, b0 + y1):
                self._alone(self.b, j, "added")

    def _alone(self, side: Side, i: int, kind: str) -> None:
        if side.is_command(i):
            self.prev = (i, self.prev[1]) if side is self.a else (self.prev[0], i)
        frames = side.frames(i)
        kept = tuple(f for f in side.findings[i] if self.timing or f[0] not in TIME_RULES)
        self.out.append(Difference(kind, frames if kind == "missing" else [], frames if kind == "added" else [],
                                   describe(side.what(i)), detail=_detail(side.dissected(i)), findings=kept))

    def matched(self, i: int, j: int) -> None:
        a, b = self.a, self.b
        changes = [] if a.key[i] == b.key[j] else _field_changes(a.get(i), b.get(j))
        moved = {"gap": self._moved(a.gap[i], b.gap[j])}
        times: list[Change] = []
        if a.is_command(i):
            # An interval after commands that were not matched is not the same interval: it moved.
            comparable = self.prev == self.last_pair
            moved["interval"] = not comparable or self._moved(a.interval_ns(i), b.interval_ns(j))
            if self.timing and comparable:
                self._time("interval_ms", a.interval_ns(i), b.interval_ns(j), times)
            self.prev = self.last_pair = (i, j)
        la, lb = a.latencies(i), b.latencies(j)
        moved["latency"] = len(la) != len(lb) or any(self._moved(ta, tb) for ta, tb in zip(la, lb, strict=False))
        if self.timing:
            for x, (ta, tb) in enumerate(zip(la, lb, strict=False)):
                self._time(f"{_answer(x, min(len(la), len(lb)))}latency_ms", ta, tb, times)
        changes += self._findings(a.findings[i], b.findings[j], moved) + times
        if changes:
            self.out.append(Difference("changed", a.frames(i), b.frames(j), describe(a.what(i)), changes))

    def _moved(self, ta: int | None, tb: int | None) -> bool:
        """Whether a time differs beyond the tolerance; one missing where the other is there has moved."""
        if ta is None or tb is None:
            return (ta is None) != (tb is None)
        return abs(ta - tb) > self.tolerance

    def _time(self, name: str, ta: int | None, tb: int | None, changes: list[Change]) -> None:
        if ta is not None and tb is not None and abs(ta - tb) > self.tolerance:
            changes.append(Change(name, round(ta / 1e6, 3), round(tb / 1e6, 3),
                                  text=f"{name.removesuffix('_ms')} {ta / 1e6:.3f} ms -> {tb / 1e6:.3f} ms"))

    def _findings(self, fa: Findings, fb: Findings, moved: dict[str, bool]) -> list[Change]:
        """Findings that appeared or cleared; a timing one only when the time it is about moved."""
        if fa == fb:
            return []

        def kept(rule: str) -> bool:
            if rule not in TIME_RULES:
                return True
            return self.timing and moved.get(_MEASURE.get(rule, ""), True)

        ca = Counter(r for r, _ in fa if kept(r))
        cb = Counter(r for r, _ in fb if kept(r))
        out = [Change("finding", r, None, dict(fa)[r]) for r in sorted(ca - cb)]
        return out + [Change("finding", None, r, dict(fb)[r]) for r in sorted(cb - ca)]


def _field_changes(ka: Key, kb: Key) -> list[Change]:
    (ha, answers_a), (hb, answers_b) = ka, kb
    changes = _frame_changes("", ha, hb)
    if len(answers_a) != len(answers_b):
        changes.append(Change("answers", len(answers_a), len(answers_b)))
    count = min(len(answers_a), len(answers_b))
    for x in range(count):
        changes += _frame_changes(_answer(x, count), answers_a[x], answers_b[x])
    return changes


def _answer(x: int, count: int) -> str:
    return "answer." if count == 1 else f"answer[{x + 1}]."


def _frame_changes(prefix: str, fa: FrameKey, fb: FrameKey) -> list[Change]:
    """The names whose values differ; a field is shown by its unit when it has one (position as position_deg)."""
    out = []
    for name, (ga, gb) in zip(("dir", "cmd_id", "cmd", "servo"), zip(fa[:4], fb[:4], strict=True), strict=True):
        if ga != gb and name != "cmd_id":
            out.append(Change(prefix + name, ga, gb))
    va, vb = dict(fa[4]), dict(fb[4])
    differ = [k for k in dict.fromkeys([*va, *vb]) if va.get(k) != vb.get(k)]
    for k in _in_units(differ):
        name, ta = value_text(k, va.get(k), va)
        tb = value_text(k, vb.get(k), vb)[1]
        if ta == tb:  # apart by less than decode shows (30.56 and 30.54 as 30.6°C): the values themselves
            ta, tb = f"{va.get(k)}", f"{vb.get(k)}"
        out.append(Change(prefix + k, va.get(k), vb.get(k), text=f"{prefix}{name} {ta} -> {tb}"))
    return out


def _in_units(names: list[str]) -> list[str]:
    """`names` less the raw fields that a unit among them shows (position beside position_deg)."""
    return [k for k in names if not any(u.startswith(k + "_") for u in names)]


def describe(what: Label) -> str:
    """(dir, cmd_id, cmd, servo, data_name) in words: `read_position servo 1`, `read_data temperature servo 1`."""
    kind, _cmd_id, name, servo, data = what
    if kind == "junk":
        return f"junk ({name})"
    text = name if kind == COMMAND else f"{name} response"
    if data is not None:
        text += f" {data}"
    if servo is not None:
        text += f" servo {'all' if servo == BROADCAST else servo}"
    return text


def _detail(frames: list[Decoded | Junk]) -> str:
    """A transaction in decode's words: its summary line's text, then each answer's."""
    head, *answers = frames
    parts = [_said(head)]
    if isinstance(head, Decoded) and head.frame.kind == COMMAND:
        parts += [f"answer {_said(a)}".rstrip() for a in answers] or ["no answer"]
    return "; ".join(p for p in parts if p)


def _said(item: Decoded | Junk) -> str:
    """decode's words for a record: its summary and its marks ([bad checksum], [truncated])."""
    return " ".join([summary(item), *(f"[{m}]" for m in (marks(item) if isinstance(item, Decoded) else ()))]).strip()


# Unit keys shown as the field they convert (position_deg as position 12.3°).
_FIELD_OF_UNIT = {f.name + f.quantity.suffix: f.name for f in FIELDS.values() if f.quantity is not None}
_DATA_VALUE_UNITS = ("value_v", "value_c", "value_deg")


def value_text(name: str, value: object, values: dict[str, Any]) -> tuple[str, str]:
    """(name, value) as decode shows them: `position_deg` -60.2 as (`position`, `-60.2°`), `current` 60 as
    `60mA`; `values` are the frame's fields and units side by side."""
    prefix, _, base = name.rpartition(".")
    prefix = prefix + "." if prefix else ""
    if value is None:
        return name, "none"
    if base in _FIELD_OF_UNIT:
        field_name = _FIELD_OF_UNIT[base]
        return prefix + field_name, field_value(FIELDS[field_name], value, {base: value})
    if base in _DATA_VALUE_UNITS or (base == "value" and "data_id" in values):
        return prefix + "value", data_value({"data_id": values.get("data_id"), "value": values.get("value")},
                                             {base: value} if base != "value" else {})
    if isinstance(value, bool):
        return name, "true" if value else "false"
    if isinstance(value, tuple):
        return name, "[" + ",".join(map(str, value)) + "]"
    if isinstance(value, float):
        return name, f"{value:g}"
    return name, field_value(FIELDS.get(base) or Field(base, base, "none"), value, values)


# -- output -----------------------------------------------------------------
@dataclass
class Report:
    """A comparison with what it compared: the writers' input."""

    golden: str  # the captures' names
    new: str
    golden_side: Side
    new_side: Side
    result: Result
    tolerance_ns: int
    ignored: list[str]


def change_text(c: Change) -> str:
    if c.name == "finding":
        verb, rule = ("appeared", c.new) if c.golden is None else ("cleared", c.golden)
        return f"finding {verb}: {rule} ({c.note})"
    return c.text or f"{c.name} {c.golden} -> {c.new}"


def _lines(d: Difference) -> list[str]:
    """What a difference says beyond its head: its changes, or the findings of a transaction alone."""
    if d.kind == "changed":
        return [change_text(c) for c in d.changes]
    return [f"finding: {rule} ({message})" for rule, message in d.findings]


def _frames(frames: list[int]) -> str:
    return ",".join(map(str, frames)) or "-"


def _width(side: Side) -> int:
    """Room for a command's and its answer's frame numbers: the common transaction lines up."""
    last = max(side.n[-1] if len(side.n) else 0, side.answer_n[-1] if len(side.answer_n) else 0)
    return 2 * len(str(last)) + 1


def write_text(report: Report, out: TextIO) -> None:
    """A header, then each difference as it is found, then the verdict."""
    r = report.result
    lines = [f"golden {report.golden}: {r.golden_transactions} transactions, timing {report.golden_side.timing}",
             f"new    {report.new}: {r.new_transactions} transactions, timing {report.new_side.timing}",
             f"timing {r.timing}" + (f", tolerance {report.tolerance_ns / 1e6:.3f} ms" if r.timing == "compared"
                                     else "")]
    if report.ignored:
        lines.append(f"ignored: {', '.join(report.ignored)}")
    out.write("\n".join(lines) + "\n\n")
    wa, wb = _width(report.golden_side), _width(report.new_side)
    for d in r:
        head = f"{d.kind:<8} golden {_frames(d.golden):<{wa}}  new {_frames(d.new):<{wb}}  {d.what}"
        if d.kind != "changed" and d.detail:
            head += f": {d.detail}"
        out.write("\n".join([head, *(f"         {line}" for line in _lines(d))]) + "\n")
    if r.equal:
        out.write(f"equal: {r.golden_transactions} transactions match\n")
    else:
        c, n = r.counts, sum(r.counts.values())
        out.write(f"\n{n} difference{'' if n == 1 else 's'}: "
                  f"{c['changed']} changed, {c['missing']} missing, {c['added']} added\n")


def _json_difference(d: Difference) -> dict[str, Any]:
    out = {"kind": d.kind, "golden": d.golden, "new": d.new, "transaction": d.what}
    if d.kind == "changed":
        out["changes"] = [{"name": c.name, "golden": c.golden, "new": c.new, **({"message": c.note} if c.note else {})}
                          for c in d.changes]
    else:
        out["detail"] = d.detail
        out["findings"] = [{"rule": rule, "message": message} for rule, message in d.findings]
    return out


def write_json(report: Report, out: TextIO) -> None:
    """One difference a line, written as it goes."""
    r = report.result
    head = {
        "golden": {"capture": report.golden, "transactions": r.golden_transactions,
                   "timing": report.golden_side.timing},
        "new": {"capture": report.new, "transactions": r.new_transactions, "timing": report.new_side.timing},
        "timing": r.timing,
        "tolerance_ms": report.tolerance_ns / 1e6,
        "ignored": report.ignored,
    }
    out.write("{\n" + "".join(f"  {json.dumps(k)}: {json.dumps(v)},\n" for k, v in head.items()))
    out.write('  "differences": [')
    for i, d in enumerate(r):
        out.write(("\n    " if i == 0 else ",\n    ") + json.dumps(_json_difference(d), ensure_ascii=False))
    out.write("],\n" if r.equal else "\n  ],\n")
    out.write(f'  "counts": {json.dumps(r.counts)},\n  "result": "{"equal" if r.equal else "differ"}"\n}}\n')


def write_junit(report: Report, out: TextIO) -> None:
    """One testcase per kind of transaction (command and servo) in either capture; one failure in each that
    differs, listing its differences, as check has one per rule."""
    r = report.result
    whats: dict[str, list[Difference]] = {}
    for side in (report.golden_side, report.new_side):
        for what in side.labels:
            whats.setdefault(describe(what), [])
    for d in r:  # held: the testcases are grouped by transaction
        whats.setdefault(d.what, []).append(d)
    suite = junit_suite("servoshark diff", (("golden", report.golden), ("new", report.new), ("timing", r.timing)))
    failed = 0
    for name, diffs in whats.items():
        case = ET.SubElement(suite, "testcase", classname="servoshark.diff", name=name)
        if not diffs:
            continue
        heads = [f"{d.kind} golden {_frames(d.golden)}, new {_frames(d.new)}" for d in diffs]
        text = "".join(f"{head}: {name}\n" + "".join(f"    {line}\n" for line in
                                                    (_lines(d) if d.kind == "changed" else [d.detail, *_lines(d)]))
                       for head, d in zip(heads, diffs, strict=True))
        kinds = {d.kind for d in diffs}
        junit_failure(case, kinds.pop() if len(kinds) == 1 else "differ", f"{heads[0]}: {name}", len(diffs),
                      "difference", text)
        failed += 1
    write_junit_suite(suite, {"tests": len(whats), "failures": failed, "errors": 0, "skipped": 0}, out)


WRITERS = {"text": write_text, "json": write_json, "junit": write_junit}
