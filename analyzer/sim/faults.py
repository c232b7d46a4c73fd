"""Faults the virtual bus injects into servo responses: `drop=0.05,corrupt=0.01,delay=20ms`.

- drop=P: a response is not sent, with probability P;
- corrupt=P: one byte of a response is changed (so its checksum fails), with probability P;
- delay=T: every response goes out T later than the servo's turnaround
  (T in ms, or with a unit: 20ms, 500us, 0.02s).

Decisions come from a random source the caller seeds, so a run is repeatable.
"""
from __future__ import annotations

import random
from typing import Any, NamedTuple

from analyzer.numbers import TIME_UNITS_NS, exact, time_ns

DELAY_MAX_NS = 60 * TIME_UNITS_NS["s"]  # far past any master's timeout: a longer one is a dropped response


class FaultSpec(NamedTuple):
    drop: float = 0.0
    corrupt: float = 0.0
    delay_ns: int = 0

    def __bool__(self) -> bool:
        return bool(self.drop or self.corrupt or self.delay_ns)


def parse_time_ns(text: str) -> int:
    ns = time_ns(text)
    if ns is None:
        raise ValueError(f"not a time: {text!r} (e.g. 20ms, 500us, 0.02s)")
    if not 0 <= ns <= DELAY_MAX_NS:
        raise ValueError(f"a delay is 0 to 60s: {text!r}")
    return round(ns)


def _probability(name: str, text: str) -> float:
    p = exact(text.strip())
    if p is None:
        raise ValueError(f"{name}: not a probability: {text!r}")
    if not 0 <= p <= 1:
        raise ValueError(f"{name}: a probability is between 0 and 1: {text!r}")
    return float(p)


def parse_faults(text: str) -> FaultSpec:
    """`drop=0.05,corrupt=0.01,delay=20ms` -> FaultSpec; ValueError with a one-line reason."""
    values: dict[str, Any] = {}
    seen: set[str] = set()
    for item in filter(None, (part.strip() for part in text.split(","))):
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or not value.strip():
            raise ValueError(f"expected NAME=VALUE, e.g. drop=0.05: {item!r}")
        if name in seen:
            raise ValueError(f"{name} given twice")
        seen.add(name)
        if name in ("drop", "corrupt"):
            values[name] = _probability(name, value)
        elif name == "delay":
            try:
                values["delay_ns"] = parse_time_ns(value)
            except ValueError as e:
                raise ValueError(f"delay: {e}") from None
        else:
            raise ValueError(f"unknown fault {name!r} (drop, corrupt, delay)")
    if not seen:
        raise ValueError("no fault given, e.g. drop=0.05,corrupt=0.01,delay=20ms")
    return FaultSpec(**values)


class Faults:
    def __init__(self, spec: FaultSpec, rng: random.Random | None = None):
        self.spec = spec
        self._rng = rng or random.Random(0)
        self.dropped = 0
        self.corrupted = 0

    @property
    def delay_ns(self) -> int:
        return self.spec.delay_ns

    def apply(self, frame: bytes) -> bytes | None:
        """The frame as it goes on the wire, or None when it is dropped."""
        rng = self._rng
        if self.spec.drop and rng.random() < self.spec.drop:
            self.dropped += 1
            return None
        if self.spec.corrupt and rng.random() < self.spec.corrupt:
            self.corrupted += 1
            data = bytearray(frame)
            data[rng.randrange(len(data))] ^= rng.randrange(1, 256)
            return bytes(data)
        return frame
