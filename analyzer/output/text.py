"""The tshark-like text listing: one line a frame or junk run."""
from __future__ import annotations

import time
from typing import Any, Protocol, TextIO

from analyzer.bounds import ms
from analyzer.model import Decoded, Event
from dissectors import basic, modes, position, syncasync, vendor
from dissectors.envelope import BROADCAST

from .summary import hexdump, marks, summary, tree

_DIR = {"command": "cmd", "response": "rsp"}
# Times before 1990 are taken as relative to the capture's start, not as dates: -t a and -t e show none.
CLOCK_TIME_FROM_NS = 631_152_000 * 10**9
_WIDTH = {"r": 10, "a": 15, "d": 10, "e": 17}  # a -t column, less the space an empty delta adds
# Findings whose mark the dissection already prints ([bad checksum], [truncated], ...).
_SHOWN = frozenset({"frame.checksum", "frame.truncated", "frame.unknown_command",
                    "frame.undocumented_command", "frame.length"})


def pairing(ev: Event) -> str:
    """Wireshark's "Request in" / "Response in" / "Time", in brief."""
    if ev.request_in is not None:
        lat = "" if ev.latency_ns is None else f", {ms(ev.latency_ns, ev.latency_lo_ns, ev.latency_hi_ns)}"
        return f"[answers {ev.request_in}{lat}]"
    if ev.response_in:
        return f"[answered in {','.join(map(str, ev.response_in))}]"
    return ""


class Writable(Protocol):
    """Where the listing goes: a text stream, or one that colours it."""

    def write(self, text: str, /) -> object: ...


class TextSink:
    """`n  time  delta  dir  servo  command  summary  [marks]`.

    As in tshark, time is relative to the capture's first record and delta to the
    record captured before, whether or not a filter shows them: `passed` tells the
    sink of the records it is not given.
    """

    def __init__(self, out: Writable, *, verbose: bool = False, hex: bool = False,
                 time_format: str | None = None) -> None:
        self.out = out
        self.verbose = verbose
        self.hex = hex
        self.time_format = time_format  # tshark's -t: r, a, d or e in one column; None: relative and delta
        self.first: int | None = None
        self.prev: int | None = None

    def passed(self, ev: Event) -> None:
        """A record the filter did not show: it still moves the clock."""
        item = ev.item
        t = item.frame.t_ns if isinstance(item, Decoded) else item.t_ns
        if t is not None:
            if self.first is None:
                self.first = t
            self.prev = t

    def _times(self, t: int | None) -> tuple[str, str]:
        if self.time_format is not None:
            return self._time(t, self.time_format), ""  # one column; the space before the empty delta pads it
        if t is None:
            return f"{'-':>11}", f"{'-':>10}"
        rel, delta = self._clock(t)
        return f"{rel / 1e9:11.6f}", f"{delta / 1e9:10.6f}"

    def _clock(self, t: int) -> tuple[int, int]:
        """(since the first record, since the one before), in ns."""
        if self.first is None:
            self.first = t
        prev = t if self.prev is None else self.prev
        self.prev = t
        return t - self.first, t - prev

    def _time(self, t: int | None, fmt: str) -> str:
        """tshark's -t: r relative, a absolute (local time of day), d delta, e epoch."""
        if t is None:
            return f"{'-':>{_WIDTH[fmt]}}"
        rel, delta = self._clock(t)
        if fmt in "ae":
            if t < CLOCK_TIME_FROM_NS:  # a time since the capture started (Saleae, hex text): no date or clock
                return f"{'-':>{_WIDTH[fmt]}}"
            us = (t + 500) // 1000
            try:
                seconds = time.strftime("%H:%M:%S", time.localtime(us // 10**6)) if fmt == "a" else us // 10**6
            except (OverflowError, OSError, ValueError):  # a time the C library cannot place
                return f"{'-':>{_WIDTH[fmt]}}"
            return f"{seconds}.{us % 10**6:06d}"
        return f"{(rel if fmt == 'r' else delta) / 1e9:{_WIDTH[fmt]}.6f}"

    def write(self, ev: Event) -> None:
        item = ev.item
        if not isinstance(item, Decoded):
            rel, delta = self._times(item.t_ns)
            self.out.write(f"{item.n:6} {rel} {delta}  junk {'':>3}  {'':<18} {summary(item)}\n")
            if self.hex:
                self.out.write("\n".join(hexdump(item)) + "\n")
            return
        f = item.frame
        rel, delta = self._times(f.t_ns)
        servo = "all" if item.servo == BROADCAST else ("" if item.servo is None else str(item.servo))
        # Info, pairing and marks in one column, whichever of them there is.
        rules = dict.fromkeys(x.rule for x in ev.findings if x.rule not in _SHOWN)
        text = " ".join([x for x in (summary(item), pairing(ev)) if x] + [f"[{m}]" for m in [*marks(item), *rules]])
        self.out.write(f"{f.n:6} {rel} {delta}  {_DIR[f.kind]}  {servo:>3}  {item.name:<18} {text}".rstrip() + "\n")
        if self.verbose:
            self.out.write("\n".join(tree(item)) + "\n")
            for line in _analysis_tree(ev):
                self.out.write(line + "\n")
        if self.hex:
            self.out.write("\n".join(hexdump(item)) + "\n")
        if self.verbose or self.hex:
            self.out.write("\n")

    def close(self) -> None:
        pass


def _analysis_tree(ev: Event) -> list[str]:
    out = []
    if ev.request_in is not None:
        out.append(f"    [Request in: {ev.request_in}]")
        if ev.latency_ns is not None:
            out.append(f"    [Time: {ms(ev.latency_ns, ev.latency_lo_ns, ev.latency_hi_ns)} after the command]")
    if ev.interval_ns is not None:
        interval = ms(ev.interval_ns, ev.interval_lo_ns, ev.interval_hi_ns)
        out.append(f"    [Interval: {interval} after the previous command]")
    if ev.response_in is not None:
        out.append(f"    [Response in: {', '.join(map(str, ev.response_in)) or 'none'}]")
    for f in ev.findings:
        out.append(f"    [Expert: {f.severity} {f.rule} (section {f.section}): {f.message}]")
    return out


# -- colour ---------------------------------------------------------------
# SGR colours by command family (the dissector module a command is in); errors red.
_FAMILY_COLOR = {basic: "36", position: "32", modes: "35", syncasync: "34", vendor: "33"}
_COLOR = {(spec.kind, spec.cmd_id): code for family, code in _FAMILY_COLOR.items() for spec in family.SPECS}
_ERROR_COLOR = "31"


class ColorTextSink(TextSink):
    """The listing with each record's lines coloured: its command's family, red for an error."""

    def __init__(self, out: TextIO, **kw: Any) -> None:
        self._painter = _Painter(out)
        super().__init__(self._painter, **kw)

    def write(self, ev: Event) -> None:
        self._painter.code = color_of(ev)
        super().write(ev)


def color_of(ev: Event) -> str | None:
    item = ev.item
    if not isinstance(item, Decoded) or item.frame.checksum_ok is not True or any(
            f.severity == "error" for f in ev.findings):
        return _ERROR_COLOR
    return _COLOR.get((item.frame.kind, item.frame.cmd_id))


class _Painter:
    """A text stream that wraps every line it is given in an SGR colour."""

    def __init__(self, out: TextIO) -> None:
        self.out = out
        self.code: str | None = None

    def write(self, text: str) -> None:
        if self.code is None:
            self.out.write(text)
            return
        lines = text.split("\n")
        self.out.write("\n".join(f"\x1b[{self.code}m{ln}\x1b[0m" if ln else ln for ln in lines))

    def __getattr__(self, name: str) -> Any:
        return getattr(self.out, name)
