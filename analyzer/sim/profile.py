"""Motion profiles: where a simulated servo is at a given time during a move.

One shape serves every move command: a trapezoid of speed over time, with an
acceleration ramp, a cruise at constant speed and a deceleration ramp (each
may be empty). Positions are in the document's 0.1 deg units, times in ns.

- Basic moves (sections 6, 10) go at constant speed for the commanded time.
- Time-based moves (7, 11) take the commanded time; accel/decel below 20 ms
  have no effect (the sections' warning), and ramps longer than the time
  together are shortened in proportion so the move still ends on time.
- Speed-based moves (8, 12) cruise at the commanded speed; the ramps are the
  times to reach it and to stop from it, so the move lasts
  distance / speed + (accel + decel) / 2. A move too short to reach the speed
  is a triangle with both ramps shortened in proportion.
"""
from __future__ import annotations

import math
from typing import NamedTuple

MS = 1_000_000
S = 1_000_000_000
MIN_RAMP_MS = 20  # sections 7-12: shorter accel/decel "will not take effect"


class Profile(NamedTuple):
    start_ns: int
    p0: float  # start position, 0.1 deg
    p1: float  # target position, 0.1 deg
    accel_ns: int
    cruise_ns: int
    decel_ns: int

    @property
    def end_ns(self) -> int:
        return self.start_ns + self.accel_ns + self.cruise_ns + self.decel_ns

    @property
    def duration_ns(self) -> int:
        return self.accel_ns + self.cruise_ns + self.decel_ns

    def _peak(self) -> float:
        """The cruise speed in 0.1 deg per ns, signed."""
        span = self.accel_ns / 2 + self.cruise_ns + self.decel_ns / 2
        return (self.p1 - self.p0) / span if span > 0 else 0.0

    def position(self, t_ns: int) -> float:
        t = t_ns - self.start_ns
        if t <= 0:
            return self.p0
        if t >= self.duration_ns:
            return self.p1
        v = self._peak()
        a, c = self.accel_ns, self.cruise_ns
        if t < a:
            return self.p0 + v * t * t / (2 * a)
        if t < a + c:
            return self.p0 + v * (a / 2 + (t - a))
        left = self.duration_ns - t  # time still to go, within the deceleration ramp
        return self.p1 - v * left * left / (2 * self.decel_ns)

    def speed(self, t_ns: int) -> float:
        """Signed speed at t_ns in 0.1 deg/s."""
        t = t_ns - self.start_ns
        if t <= 0 or t >= self.duration_ns:
            return 0.0
        v = self._peak() * S
        if t < self.accel_ns:
            return v * t / self.accel_ns
        if t < self.accel_ns + self.cruise_ns:
            return v
        return v * (self.duration_ns - t) / self.decel_ns

    def moving(self, t_ns: int) -> bool:
        return self.start_ns <= t_ns < self.end_ns


def _ramp(ms: int) -> int:
    return ms * MS if ms >= MIN_RAMP_MS else 0


def basic(p0: float, p1: float, start_ns: int, time_ms: int) -> Profile:
    """Constant speed for `time_ms` (a time of 0 is a jump)."""
    return Profile(start_ns, p0, p1, 0, time_ms * MS, 0)


def timed(p0: float, p1: float, start_ns: int, time_ms: int, accel_ms: int, decel_ms: int) -> Profile:
    """Reach p1 at `time_ms` with a trapezoid of the given ramps."""
    total = time_ms * MS
    a, d = _ramp(accel_ms), _ramp(decel_ms)
    if a + d > total:
        scale = total / (a + d)
        a, d = round(a * scale), round(d * scale)
        d = min(d, total - a)
    return Profile(start_ns, p0, p1, a, total - a - d, d)


def by_speed(p0: float, p1: float, start_ns: int, speed: int, accel_ms: int, decel_ms: int) -> Profile:
    """Cruise at `speed` (0.1 deg/s, more than 0) with ramps of the given times to and from it."""
    distance = abs(p1 - p0)
    v = speed / S  # 0.1 deg per ns
    a, d = _ramp(accel_ms), _ramp(decel_ms)
    ramps = v * (a + d) / 2  # distance covered by the two ramps at full speed
    if distance >= ramps:
        cruise = round((distance - ramps) / v)
    else:
        k = math.sqrt(distance / ramps)
        a, d, cruise = round(a * k), round(d * k), 0
    return Profile(start_ns, p0, p1, a, cruise, d)
