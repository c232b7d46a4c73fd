"""Analysis settings: the thresholds of the timing and pairing rules, and rule levels.

Defaults are the document's values (section 1.3: 5-10 ms between commands) and
the vendor SDKs' 100 ms response timeout (ERRATA "Timing facts").
"""
from __future__ import annotations

from dataclasses import dataclass, field

MS = 1_000_000
DEFAULT_BAUD = 115200  # the vendor SDKs' line rate
SEVERITIES = ("info", "warning", "error")  # of a rule's findings, lowest first


@dataclass
class Options:
    timeout_ns: int = 100 * MS  # a fixed response not seen by then is missing
    interval_min_ns: int = 5 * MS  # commands closer than this: timing.command_interval
    interval_max_ns: int = 10 * MS  # commands further apart within a burst: timing.command_interval_slow
    burst_gap_ns: int = 50 * MS  # a longer pause ends a burst (the master went idle)
    gap_chars: float = 3.0  # a pause of more than this many characters inside a frame
    latency_max_ns: int = 10 * MS  # responses slower than this: timing.response_latency
    levels: dict[str, str] = field(default_factory=dict)  # rule id -> severity, or "off"
    baud: int = DEFAULT_BAUD  # the line rate, for character times

    @property
    def char_ns(self) -> int:
        return char_ns(self.baud)


def char_ns(baud: int) -> int:
    """One 8N1 character (10 bit times) in ns: 86,806 at 115200."""
    return round(10 * 1_000_000_000 / baud)
