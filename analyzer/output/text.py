"""The tshark-like text listing: one line a frame or junk run."""
from __future__ import annotations

from typing import TextIO

from analyzer.model import Decoded, Event

from .summary import hexdump, marks, summary, tree

_DIR = {"command": "cmd", "response": "rsp"}
# Findings whose mark the dissection already prints ([bad checksum], [truncated], ...).
_SHOWN = frozenset({"frame.checksum", "frame.truncated", "frame.unknown_command",
                    "frame.undocumented_command", "frame.length"})


def pairing(ev: Event) -> str:
    """Wireshark's "Request in" / "Response in" / "Time", in brief."""
    if ev.request_in is not None:
        lat = "" if ev.latency_ns is None else f", {ev.latency_ns / 1e6:.3f} ms"
        return f"[answers {ev.request_in}{lat}]"
    if ev.response_in:
        return f"[answered in {','.join(map(str, ev.response_in))}]"
    return ""


class TextSink:
    """`n  time  delta  dir  servo  command  summary  [marks]`.

    As in tshark, time is relative to the capture's first record and delta to the
    record captured before, whether or not a filter shows them: `passed` tells the
    sink of the records it is not given.
    """

    def __init__(self, out: TextIO, *, verbose: bool = False, hex: bool = False):
        self.out = out
        self.verbose = verbose
        self.hex = hex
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
        if t is None:
            return f"{'-':>11}", f"{'-':>10}"
        if self.first is None:
            self.first = t
        prev = t if self.prev is None else self.prev
        rel, delta = (t - self.first) / 1e9, (t - prev) / 1e9
        self.prev = t
        return f"{rel:11.6f}", f"{delta:10.6f}"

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
        servo = "all" if item.servo == 0xFF else ("" if item.servo is None else str(item.servo))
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
            out.append(f"    [Time: {ev.latency_ns / 1e6:.3f} ms after the command]")
    if ev.response_in is not None:
        out.append(f"    [Response in: {', '.join(map(str, ev.response_in)) or 'none'}]")
    for f in ev.findings:
        out.append(f"    [Expert: {f.severity} {f.rule} (section {f.section}): {f.message}]")
    return out
