"""Times as bounds (DESIGN "Byte times"): how a value and its bounds are written, and the
count of the cases a timing rule could not decide.

A measured value comes with the earliest and latest it can be. A rule fires only when the
whole interval is beyond its limit; where the bounds straddle the limit it is undecided,
counted per rule with the widths seen, and never a finding.
"""
from __future__ import annotations


def ms(value_ns: int, lo_ns: int | None = None, hi_ns: int | None = None) -> str:
    """`4.100 ms (3.600-4.600)`; `4.100 ms` where the bounds have width 0."""
    text = f"{value_ns / 1e6:.3f} ms"
    if lo_ns is None or hi_ns is None or lo_ns == hi_ns:
        return text
    return f"{text} ({lo_ns / 1e6:.3f}-{hi_ns / 1e6:.3f})"


class Undecided:
    """The cases of one rule whose bounds straddled its limit."""

    __slots__ = ("count", "narrowest", "widest")

    def __init__(self) -> None:
        self.count = 0
        self.narrowest = 0
        self.widest = 0

    def add(self, width_ns: int) -> None:
        if not self.count or width_ns < self.narrowest:
            self.narrowest = width_ns
        if width_ns > self.widest:
            self.widest = width_ns
        self.count += 1

    def as_dict(self) -> dict[str, float | int]:
        return {"count": self.count, "width_min_s": self.narrowest / 1e9, "width_max_s": self.widest / 1e9}



def straddled(undecided: dict[str, Undecided], rule: str, lo_ns: int, hi_ns: int) -> None:
    """Count one case of `rule` that its bounds leave undecided."""
    u = undecided.get(rule)
    if u is None:
        u = undecided[rule] = Undecided()
    u.add(hi_ns - lo_ns)


def undecided_line(noun: str, u: dict[str, float | int]) -> str:
    """`412 intervals undecided: bounds 0.800-2.100 ms wide`, from `Undecided.as_dict()`."""
    return f"{u['count']} {noun} undecided: bounds {u['width_min_s'] * 1e3:.3f}-{u['width_max_s'] * 1e3:.3f} ms wide"
