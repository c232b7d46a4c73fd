"""The tshark-like text listing: one line a frame or junk run."""
from __future__ import annotations

from typing import TextIO

from analyzer.model import Decoded, Junk

from .summary import hexdump, marks, summary, tree

_DIR = {"command": "cmd", "response": "rsp"}


class TextSink:
    """`n  time  delta  dir  servo  command  summary  [marks]`; times relative to the first record."""

    def __init__(self, out: TextIO, *, verbose: bool = False, hex: bool = False):
        self.out = out
        self.verbose = verbose
        self.hex = hex
        self.first: int | None = None
        self.prev: int | None = None

    def _times(self, t: int | None) -> tuple[str, str]:
        if t is None:
            return f"{'-':>11}", f"{'-':>10}"
        if self.first is None:
            self.first = self.prev = t
        rel, delta = (t - self.first) / 1e9, (t - self.prev) / 1e9
        self.prev = t
        return f"{rel:11.6f}", f"{delta:10.6f}"

    def write(self, item: Decoded | Junk) -> None:
        if isinstance(item, Junk):
            rel, delta = self._times(item.t_ns)
            self.out.write(f"{item.n:6} {rel} {delta}  junk {'':>3}  {'':<18} {summary(item)}\n")
            if self.hex:
                self.out.write(f"    0000  {item.raw.hex(' ')}\n")
            return
        f = item.frame
        rel, delta = self._times(f.t_ns)
        servo = "all" if item.servo == 0xFF else ("" if item.servo is None else str(item.servo))
        text = summary(item)
        flags = "".join(f" [{m}]" for m in marks(item))
        self.out.write(f"{f.n:6} {rel} {delta}  {_DIR[f.kind]}  {servo:>3}  {item.name:<18} {text}{flags}".rstrip() + "\n")
        if self.verbose:
            self.out.write("\n".join(tree(item)) + "\n")
        if self.hex:
            self.out.write("\n".join(hexdump(item)) + "\n")
        if self.verbose or self.hex:
            self.out.write("\n")

    def close(self) -> None:
        pass
