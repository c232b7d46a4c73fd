"""Argument types shared by the subcommands: numbers with a unit and a range.

Every numeric option has an upper bound too: a value past it is one usage error at
once, not an overflow deep in the run (a float's infinity, an int no timer takes).
"""
from __future__ import annotations

import argparse
import re
from dataclasses import dataclass
from decimal import Decimal
from typing import ClassVar

from analyzer.numbers import REAL, TIME_UNITS_NS, WHOLE, exact, time_ns
from analyzer.options import MS

DAY_MS = 86_400_000
YEAR_S = 365 * 86_400
COUNT_MAX = 2**63 - 1  # what islice, seek and the C core take
# The fastest USB serial adapters (FT232H: 12 Mbaud); termios itself stops at 4 Mbaud,
# pyserial's custom rates at 2^31 - 1.
BAUD_MAX = 12_000_000


@dataclass(frozen=True)
class Number:
    """An argparse type: a number in ASCII digits, more than 0 (or 0 with `zero_ok`) and at most `most`;
    the result is multiplied by `scale` and rounded when `scale` is not 1 (ms to ns)."""

    what: str  # the value expected, for the error: "a time in ms"
    most: int
    unit: str = ""  # of `most`, in the error
    span: str = ""  # `most` in words, in the error: "a day"
    zero_ok: bool = False
    scale: int = 1
    grammar: ClassVar[re.Pattern[str]] = REAL

    def __call__(self, text: str) -> float:
        value = self.read(text)
        result = float(value) if self.scale == 1 else round(value * self.scale)
        if result == 0 and not self.zero_ok:  # 1e-400 s is 0.0, and 0.0000001 ms 0 ns: no time at all
            raise argparse.ArgumentTypeError(f"must be {self.range()}: {_shown(text)}")
        return result

    def parse(self, text: str) -> Decimal | None:
        return exact(text, self.grammar)

    def read(self, text: str) -> Decimal:
        value = self.parse(text)
        if value is None:
            raise argparse.ArgumentTypeError(f"not {self.what}: {_shown(text)}")
        if value < 0 or value > self.most or (value == 0 and not self.zero_ok):
            raise argparse.ArgumentTypeError(f"must be {self.range()}: {_shown(text)}")
        return value

    def range(self) -> str:
        top = f"{self.top()}{f' ({self.span})' if self.span else ''}"
        return f"0 to {top}" if self.zero_ok else f"more than 0 and at most {top}"

    def top(self) -> str:
        return f"{self.most}{' ' + self.unit if self.unit else ''}"


class Whole(Number):
    grammar = WHOLE

    def __call__(self, text: str) -> int:
        return int(self.read(text))


class Time(Number):
    """A time with its unit (20ms, 500us, 0.002s; a bare number is ms), in ns: `most` is in ns."""

    def __call__(self, text: str) -> int:
        return round(self.read(text))

    def parse(self, text: str) -> Decimal | None:
        return time_ns(text)

    def top(self) -> str:
        return f"{self.most // TIME_UNITS_NS['s']}s"


positive_int = Whole("a whole number", COUNT_MAX)
seconds = Number("a time in seconds", YEAR_S, "s", "a year")
megabytes = Number("a size in MB", 1_000_000_000, "MB", "1 PB")
ms_to_ns = Number("a time in ms", DAY_MS, "ms", "a day", zero_ok=True, scale=MS)  # thresholds: 0 is allowed
interval_ns = Number("a time in ms", DAY_MS, "ms", "a day", scale=MS)  # a period: more than 0
characters = Number("a number of characters", 1_000_000, zero_ok=True)
rate = Whole("a whole number", BAUD_MAX, "baud")
seed = Whole("a whole number", COUNT_MAX, zero_ok=True)
latency_ns = Time("a time such as 2ms, 500us or 0.016s", 1_000 * MS, span="a second", zero_ok=True)
tolerance_ns = Time("a time such as 1ms, 500us or 0.002s", DAY_MS * MS, span="a day", zero_ok=True)


def _shown(text: str, limit: int = 40) -> str:
    """The value in an error: a 400-digit one cut short."""
    return repr(text if len(text) <= limit else text[: limit - 3] + "...")


def baud(text: str) -> int | str:
    """A line rate, or 'auto' to find it from a live port's traffic."""
    return "auto" if text == "auto" else rate(text)
