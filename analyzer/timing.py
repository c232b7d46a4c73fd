"""Timing facts: the interval between consecutive commands on the bus, start to start.

Only captures with times have them; `quality` says how good those times are:
`exact` (a logic analyser's sample clock), `estimated` (serial reads, byte
times back-computed at the baud), `none`. Gaps inside a frame come from the
splitter (`Frame.gap_ns`), response latency from pairing.

With estimated times, a frame's start is measured only when the read it
begins in holds no later frame (the read's bytes are placed one character
apart from its stamp): otherwise the interval is None, so a burst delivered
in one read is not taken for commands sent too close together.
"""
from __future__ import annotations

from .model import Event


class Timing:
    def __init__(self, estimated: bool = False):
        self.estimated = estimated
        self.prev_command: Event | None = None

    def command(self, ev: Event) -> tuple[Event | None, int | None]:
        """(the previous command, the interval from its start to this one's, or None when unmeasured)."""
        prev, self.prev_command = self.prev_command, ev
        if prev is None:
            return None, None
        a, b = prev.item.frame, ev.item.frame
        if a.t_ns is None or b.t_ns is None or (self.estimated and not (a.start_measured and b.start_measured)):
            return prev, None
        return prev, b.t_ns - a.t_ns
