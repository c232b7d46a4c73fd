"""Argument types shared by the subcommands: numbers with a unit and a lower bound."""
from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from typing import overload

from analyzer.options import MS


@overload
def number(what: str, parse: Callable[[str], int], *, negative_ok: bool = False) -> Callable[[str], int]: ...
@overload
def number(what: str, parse: Callable[[str], float] = float, *, negative_ok: bool = False,
           scale: float = 1) -> Callable[[str], float]: ...
def number(what: str, parse: Callable[[str], float] = float, *, negative_ok: bool = False,
           scale: float = 1) -> Callable[[str], float]:
    """A converter for argparse: `what` names the expected value in its error; zero and below are
    refused unless `negative_ok` allows zero; the result is multiplied by `scale` (and rounded)."""

    def convert(text: str) -> float:
        try:
            value = parse(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not {what}: {text!r}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"not {what}: {text!r}")
        if value < 0 or (value == 0 and not negative_ok):
            raise argparse.ArgumentTypeError(
                f"cannot be negative: {text!r}" if negative_ok else f"must be more than 0: {text!r}")
        return round(value * scale) if scale != 1 else value

    return convert


positive_int = number("a whole number", int)
seconds = number("a time in seconds")
megabytes = number("a size in MB")
ms_to_ns = number("a time in ms", negative_ok=True, scale=MS)  # thresholds: 0 is allowed
interval_ns = number("a time in ms", scale=MS)  # a period: more than 0


def baud(text: str) -> int | str:
    """A line rate, or 'auto' to find it from a live port's traffic."""
    return "auto" if text == "auto" else positive_int(text)
