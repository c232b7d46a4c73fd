"""What the frame list shows: which records (all, or those a filter keeps) and each one's text.

No Textual here: the rows are plain strings, the app styles them.
"""
from __future__ import annotations

import threading
import time
from array import array
from bisect import bisect_left
from collections.abc import Callable
from datetime import datetime
from typing import Any, NamedTuple

from analyzer.colfilter import BLOCK, select
from analyzer.filters import plan_of
from analyzer.index import FINDINGS, FrameIndex
from analyzer.model import Decoded, Event
from analyzer.output.records import filter_record
from analyzer.output.summary import marks, summary
from analyzer.output.text import _SHOWN, color_of, pairing
from dissectors.envelope import BROADCAST

DIR = {"command": "cmd", "response": "rsp"}
TIME_MODES = ("relative", "absolute", "delta", "epoch")


class Row(NamedTuple):
    dir: str
    servo: str
    name: str
    info: str  # fields in units, pairing, marks: as `decode` prints them
    level: str  # "error", "warning", "info" or "" (the worst finding or mark)
    color: str | None  # as `decode --color` paints the line: its command's family, red for an error


def render(ev: Event) -> Row:
    item = ev.item
    level = max((f.severity for f in ev.findings), key=_SEVERITY.index, default="")
    if not isinstance(item, Decoded):
        return Row("junk", "", "", summary(item), level, None)
    if item.frame.checksum_ok is False or item.frame.truncated:
        level = "error"
    # Info, pairing and marks, as the text listing writes them.
    rules = dict.fromkeys(f.rule for f in ev.findings if f.rule not in _SHOWN)
    info = " ".join([x for x in (summary(item), pairing(ev)) if x] + [f"[{m}]" for m in [*marks(item), *rules]])
    servo = "all" if item.servo == BROADCAST else ("" if item.servo is None else str(item.servo))
    return Row(DIR[item.frame.kind], servo, item.name, info, level, color_of(ev))


_SEVERITY = ("", "info", "warning", "error")


def format_time(index: FrameIndex, i: int, mode: str) -> str:
    t = index.t_ns(i)
    if t is None:
        return "-"
    if mode == "relative":
        return f"{(t - index.t[0]) / 1e9:.6f}" if index.t_ns(0) is not None else "-"
    if mode == "delta":
        prev = index.t_ns(i - 1) if i else t
        return f"{(t - (t if prev is None else prev)) / 1e9:.6f}"
    if mode == "epoch":
        return f"{t / 1e9:.6f}"
    return datetime.fromtimestamp(t / 1e9).strftime("%H:%M:%S.%f")  # local time of day, as tshark -t a


class Shown:
    """The records the list shows: all of them, or the filter's matches (positions in the list)."""

    def __init__(self, index: FrameIndex, matches: array[int] | None = None) -> None:
        self.index = index
        self.matches = matches
        self.seen = 0  # records the filter has looked at, published after `matches` grew

    def __len__(self) -> int:
        return self.index.count if self.matches is None else len(self.matches)

    def record(self, k: int) -> int:
        return k if self.matches is None else self.matches[k]

    def position(self, i: int) -> int | None:
        """Where record i is in the list, or None when the filter hides it."""
        if self.matches is None:
            return i if i < self.index.count else None
        k = bisect_left(self.matches, i)
        return k if k < len(self.matches) and self.matches[k] == i else None

    def nearest(self, i: int) -> int:
        """The position of record i, or of the first shown record after it (the last when none)."""
        if self.matches is None:
            return min(i, max(0, self.index.count - 1))
        return min(bisect_left(self.matches, i), max(0, len(self.matches) - 1))

    def find(self, start: int, step: int, test: Callable[[int], bool]) -> int | None:
        """The first position from `start` in direction `step` whose record `test` keeps.
        `start` may be past either end (the next of the last row, or an empty list)."""
        ks = range(max(start, 0), len(self)) if step > 0 else range(min(start, len(self) - 1), -1, -1)
        return next((k for k in ks if test(self.record(k))), None)


def has_finding(index: FrameIndex) -> Callable[[int], bool]:
    flags = index.flags
    return lambda i: bool(flags[i] & FINDINGS)


def run_filter(index: FrameIndex, keep: Callable[[dict[str, Any]], bool], shown: Shown, stop: threading.Event,
               progress: Callable[[], object], period_s: float = 0.1) -> None:
    """Fill `shown.matches` with the analysed records `keep` selects, telling `progress` as it goes.

    Follows the index as it grows and ends when it is done and all seen, or on `stop`.
    """
    matches, i, last = shown.matches, 0, time.monotonic()
    if matches is None:
        raise ValueError("run_filter needs a Shown of matches to fill")
    plan = plan_of(keep)
    while not stop.is_set():
        done = index.done
        upto = index.analysed
        while plan is not None and i < upto and not stop.is_set():  # on the columns, a block at a time
            end = min(upto, i + BLOCK)
            matches.extend(select(index, plan, i, end))
            i = shown.seen = end
            progress()
        while i < upto and not stop.is_set():
            if keep(filter_record(index.event(i))):
                matches.append(i)
            i += 1
            shown.seen = i
            if i % 512 == 0 and time.monotonic() - last >= period_s:
                last = time.monotonic()
                progress()
        if done and i >= index.analysed:
            break
        progress()
        stop.wait(period_s)
    progress()
