"""`stats`: frames per command and servo, findings per rule, latency and interval
distributions and bus load, counted from the event stream and rendered as text or JSON.

The JSON document is computed once and the text is rendered from it, so both
always show the same numbers.
"""
from __future__ import annotations

import json
import operator
from array import array
from bisect import bisect_right
from collections import Counter
from typing import TYPE_CHECKING, Any, TextIO

from analyzer.bounds import Undecided, undecided_line
from analyzer.model import COMMAND, NONE, RECORD_KINDS, Decoded, Event, Frame, Junk
from analyzer.rules import RULES, UNDECIDED_NOUNS
from dissectors import REGISTRY
from dissectors.envelope import BROADCAST

from .summary import plural

if TYPE_CHECKING:
    from analyzer.index import FrameIndex

# Histogram bucket edges in ns: a 1-2-5 series from 1 us to 100 s, so bus timings of any scale read at a glance.
EDGES = tuple(m * 10**e for e in range(3, 11) for m in (1, 2, 5)) + (10**11,)


class Extent:
    """What a capture covers on the wire: its frames, its bytes, and the time they took."""

    def __init__(self, char_ns: int):
        self.char_ns = char_ns
        self.frames = 0
        self.junk_bytes = 0
        self.bytes = 0
        self.timed_bytes = 0  # of the records with a time: what the bus load is of
        self.first_ns: int | None = None
        self.last_ns: int | None = None
        self.narrowest: int | None = None  # the narrowest and widest bounds of a frame's start, None before one
        self.widest = 0

    def add(self, item: Decoded | Junk) -> None:
        if isinstance(item, Decoded):
            rec: Frame | Junk = item.frame
            self.frames += 1
            lo, hi = item.frame.t_lo_ns, item.frame.t_hi_ns
            if lo is not None and hi is not None:
                w = hi - lo
                if self.narrowest is None or w < self.narrowest:
                    self.narrowest = w
                if w > self.widest:
                    self.widest = w
        else:
            rec = item
            self.junk_bytes += len(item.raw)
        self.bytes += len(rec.raw)
        # A record may have one time and not the other (a run of junk over untimed and timed reads).
        t, t_end = rec.t_ns, rec.t_end_ns
        first = t if t is not None else t_end
        last = t_end if t_end is not None else t
        if first is not None:
            self.timed_bytes += len(rec.raw)
        if first is not None and (self.first_ns is None or first < self.first_ns):
            self.first_ns = first
        if last is not None and (self.last_ns is None or last > self.last_ns):
            self.last_ns = last

    def add_plain(self, frames: int, size: int, first: int, last: int) -> None:
        """`add` of that many whole frames of `size` bytes in all, timed from `first` to `last` by a
        sample clock (bounds of width 0): the plain lane's, counted from the index's columns."""
        self.frames += frames
        if self.narrowest is None or self.narrowest > 0:
            self.narrowest = 0
        self.bytes += size
        self.timed_bytes += size
        if self.first_ns is None or first < self.first_ns:
            self.first_ns = first
        if self.last_ns is None or last > self.last_ns:
            self.last_ns = last

    def timing(self, quality: str) -> str:
        """`estimated (bounds 0.050-1.200 ms wide)`: the timing quality with the widths seen."""
        if self.narrowest is None or not self.widest:
            return quality
        bounds = f"bounds {self.narrowest / 1e6:.3f}-{self.widest / 1e6:.3f} ms wide"
        return f"{quality[:-1]}; {bounds})" if quality.endswith(")") else f"{quality} ({bounds})"

    def widths_json(self) -> dict[str, float] | None:
        return None if self.narrowest is None else {"min_s": self.narrowest / 1e9, "max_s": self.widest / 1e9}

    @property
    def duration_ns(self) -> int | None:
        """From the first byte's start to the last byte's end: the byte stamps span one character less."""
        if self.first_ns is None or self.last_ns is None:
            return None
        return self.last_ns - self.first_ns + self.char_ns


class Distribution:
    """Exact order statistics: every value kept (8 bytes each, so millions fit) and sorted once at the end."""

    def __init__(self) -> None:
        self.values = array("q")

    def add(self, value_ns: int) -> None:
        self.values.append(value_ns)

    def summary(self) -> dict[str, Any] | None:
        if not self.values:
            return None
        v = sorted(self.values)
        return {"count": len(v), "min_s": v[0] / 1e9, "median_s": percentile(v, 50) / 1e9,
                "p99_s": percentile(v, 99) / 1e9, "max_s": v[-1] / 1e9, "histogram": histogram(v)}


def percentile(sorted_values: list[int], p: float) -> float:
    """Linear interpolation between closest ranks (numpy's default; the median of an even count is the mean)."""
    pos = (len(sorted_values) - 1) * p / 100
    lo = int(pos)
    hi = min(lo + 1, len(sorted_values) - 1)
    return sorted_values[lo] + (sorted_values[hi] - sorted_values[lo]) * (pos - lo)


def histogram(sorted_values: list[int]) -> list[dict[str, Any]]:
    """Counts per bucket of EDGES, from the first non-empty bucket to the last; open-ended at both ends."""
    # Bucket i holds EDGES[i-1] <= v < EDGES[i]; 0 is below the first edge, len(EDGES) at or above the last.
    counts = Counter(bisect_right(EDGES, v) for v in sorted_values)
    bounds = (None, *EDGES, None)
    return [{"from_s": _s(bounds[i]), "to_s": _s(bounds[i + 1]), "count": counts.get(i, 0)}
            for i in range(min(counts), max(counts) + 1)]


def _s(ns: int | None) -> float | None:
    return None if ns is None else ns / 1e9


class Stats:
    """Everything `stats` reports, counted one event at a time."""

    def __init__(self, char_ns: int) -> None:
        self.extent = Extent(char_ns)
        self.per_command: Counter[tuple[int | None, str, str]] = Counter()  # (cmd_id, name, kind)
        self.per_servo: Counter[tuple[int | None, str]] = Counter()  # (servo, kind)
        self.per_rule: Counter[tuple[str, str]] = Counter()  # (rule, severity)
        self.latency = Distribution()
        self.interval = Distribution()
        self.undecided: dict[str, Undecided] = {}  # the analysis's: rule id -> cases its bounds left undecided

    def add(self, ev: Event) -> None:
        item = ev.item
        self.extent.add(item)
        for x in ev.findings:
            self.per_rule[(x.rule, x.severity)] += 1
        if not isinstance(item, Decoded):
            return
        f = item.frame
        self.per_command[(f.cmd_id, item.name, f.kind)] += 1
        self.per_servo[(item.servo, f.kind)] += 1
        if ev.latency_ns is not None:
            self.latency.add(ev.latency_ns)
        if f.kind == COMMAND and not f.truncated and ev.interval_ns is not None:
            self.interval.add(ev.interval_ns)  # start to start, as analysis measured it (section 1.3)

    def add_rows(self, index: FrameIndex, lo: int, hi: int) -> None:
        """Records lo..hi-1 of `index` as the plain lane wrote them (lane.py), counted from the
        columns as `add` counts their events: timed frames of width 0, whole, with no findings,
        a command with its answer's latency on the answer."""
        if hi <= lo:
            return
        t = index.t[lo:hi]
        self.extent.add_plain(hi - lo, sum(index.size[lo:hi]), min(t), max(map(operator.add, t, index.dur[lo:hi])))
        kinds = index.kind[lo:hi]
        for (cmd_id, kind), count in Counter(zip(index.cmd_id[lo:hi], kinds, strict=True)).items():
            name = REGISTRY[(RECORD_KINDS[kind], cmd_id)].name
            self.per_command[(cmd_id, name, RECORD_KINDS[kind])] += count
        for (servo, kind), count in Counter(zip(index.servo[lo:hi], kinds, strict=True)).items():
            self.per_servo[(servo, RECORD_KINDS[kind])] += count
        self.latency.values.extend(filter((-1).__ne__, index.latency[lo:hi]))
        intervals = index.widths.get("interval")
        if intervals is not None:
            self.interval.values.extend(map((-1).__add__, filter(None, intervals[lo:hi])))

    def document(self, capture: str, timing: str, baud: int) -> dict[str, Any]:
        """The numbers, as `stats --format json` prints them."""
        e = self.extent
        duration = e.duration_ns
        load = None if not duration or duration < 0 else {
            "percent": 100 * e.timed_bytes * 10 / (duration / 1e9 * baud), "bytes": e.timed_bytes,
            "duration_s": duration / 1e9, "baud": baud}
        order = list(RULES)
        return {
            "capture": capture, "timing": timing, "timing_bounds": e.widths_json(), "baud": baud,
            "frames": e.frames, "junk_bytes": e.junk_bytes,
            "bytes": e.bytes, "duration_s": _s(duration),
            "commands": [{"cmd_id": cid, "cmd": name, "commands": self.per_command[(cid, name, COMMAND)],
                          "responses": self.per_command[(cid, name, "response")]}
                         for cid, name in sorted({k[:2] for k in self.per_command}, key=_cmd_order)],
            "servos": [{"servo": s, "commands": self.per_servo[(s, COMMAND)],
                        "responses": self.per_servo[(s, "response")]}
                       for s in sorted({k[0] for k in self.per_servo}, key=lambda s: (s is None, s or 0))],
            "findings": [{"rule": r, "severity": sev, "count": n} for (r, sev), n in
                         sorted(self.per_rule.items(), key=lambda kv: order.index(kv[0][0]))],
            "undecided": undecided_json(self.undecided),
            "latency": self.latency.summary(),
            "interval": self.interval.summary(),
            "bus_load": load,
        }


def undecided_json(undecided: dict[str, Undecided]) -> dict[str, dict[str, float | int]]:
    """rule id -> {count, width_min_s, width_max_s}, in catalog order."""
    return {r: undecided[r].as_dict() for r in RULES if r in undecided}


def undecided_lines(undecided: dict[str, dict[str, Any]]) -> list[str]:
    """`timing.command_interval: 412 intervals undecided: bounds 0.800-2.100 ms wide`, a rule a line."""
    return [f"{rule}: {undecided_line(UNDECIDED_NOUNS.get(rule, 'cases'), u)}" for rule, u in undecided.items()]


def _cmd_order(key: tuple[int | None, str]) -> tuple[bool, int, str]:
    cid, name = key
    return (cid is None, cid or 0, name)


# -- rendering --------------------------------------------------------------
def write_json(doc: dict[str, Any], out: TextIO) -> None:
    out.write(json.dumps(doc, indent=2) + "\n")


def write_text(doc: dict[str, Any], out: TextIO) -> None:
    timed = doc["timing"] != NONE
    lines = [f"{doc['capture']}: {plural(doc['frames'], 'frame')}, {plural(doc['junk_bytes'], 'junk byte')}, "
             f"{plural(doc['bytes'], 'byte')}, "
             f"timing {_timing(doc)}" + (f", {doc['duration_s']:.6f} s" if doc["duration_s"] is not None else ""),
             "", "frames per command"]
    lines += _table(("cmd_id", "command", "commands", "responses"),
                    [("-" if c["cmd_id"] is None else f"0x{c['cmd_id']:02x}", c["cmd"], c["commands"], c["responses"])
                     for c in doc["commands"]])
    lines += ["", "frames per servo"]
    lines += _table(("servo", "commands", "responses"),
                    [(_servo(s["servo"]), s["commands"], s["responses"]) for s in doc["servos"]])
    lines += ["", "findings per rule"]
    lines += _table(("rule", "severity", "count"), [(f["rule"], f["severity"], f["count"]) for f in doc["findings"]]) \
        if doc["findings"] else ["  none"]
    if doc["undecided"]:
        lines += ["", "undecided (bounds straddle the limit: no finding)"]
        lines += ["  " + line for line in undecided_lines(doc["undecided"])]
    for key, title in (("latency", "response latency"), ("interval", "command interval (start to start)")):
        lines += ["", title] + _distribution(doc[key], timed)
    load = doc["bus_load"]
    lines += ["", "bus load", f"  {load['percent']:.2f}% of {load['baud']} baud ({plural(load['bytes'], 'byte')} in "
              f"{load['duration_s']:.6f} s)" if load else "  " + ("no traffic" if timed else "no times")]
    if load and load["percent"] > 100:
        lines.append("  more than the line can carry: --baud is probably not the bus's rate")
    out.write("\n".join(lines) + "\n")


def _timing(doc: dict[str, Any]) -> str:
    b = doc.get("timing_bounds")
    if not b or b["max_s"] == 0:
        return str(doc["timing"])
    return f"{doc['timing']} (bounds {b['min_s'] * 1e3:.3f}-{b['max_s'] * 1e3:.3f} ms wide)"


def _servo(servo: int | None) -> str:
    if servo is None:
        return "none (sync, async, unknown, cut off)"
    return "255 (broadcast)" if servo == BROADCAST else str(servo)


def _table(head: tuple[str, ...], rows: list[tuple[object, ...]]) -> list[str]:
    """Left-aligned text columns, numbers right-aligned."""
    cells = [head, *(tuple(map(str, r)) for r in rows)]
    widths = [max(len(row[i]) for row in cells) for i in range(len(head))]
    numeric = [all(isinstance(r[i], int) for r in rows) for i in range(len(head))]
    return ["  " + "  ".join(c.rjust(w) if num else c.ljust(w)
                             for c, w, num in zip(row, widths, numeric, strict=True)).rstrip()
            for row in cells]


def _distribution(summary: dict[str, Any] | None, timed: bool) -> list[str]:
    if summary is None:
        return ["  " + ("none measured" if timed else "no times")]
    lines = [f"  count {summary['count']}  min {_ms(summary['min_s'])}  median {_ms(summary['median_s'])}  "
             f"p99 {_ms(summary['p99_s'])}  max {_ms(summary['max_s'])}"]
    peak = max(b["count"] for b in summary["histogram"])
    for b in summary["histogram"]:
        if b["from_s"] is None:
            span = f"below {_edge(b['to_s'])}"
        elif b["to_s"] is None:
            span = f"{_edge(b['from_s'])} and more"
        else:
            span = f"{_edge(b['from_s'])} - {_edge(b['to_s'])}"
        bar = "#" * max(1, round(40 * b["count"] / peak)) if b["count"] else ""
        lines.append(f"  {span:>24} {b['count']:>8}  {bar}".rstrip())
    return lines


def _ms(seconds: float) -> str:
    return f"{seconds * 1e3:.3f} ms"


def _edge(seconds: float) -> str:
    """A bucket edge in its own unit: 20 us, 5 ms, 1 s."""
    ns = round(seconds * 1e9)
    for unit, scale in (("s", 10**9), ("ms", 10**6)):
        if ns >= scale:
            return f"{ns / scale:g} {unit}"
    return f"{ns / 1e3:g} us"
