"""Timing facts: the interval between consecutive commands on the bus, start to start.

Only captures with times have them; `quality` says how good those times are:
`exact` (a logic analyser's sample clock), `estimated` (serial reads, byte
times back-computed at the baud), `none`. Gaps inside a frame come from the
splitter (`Frame.gap_ns`), response latency from pairing.
"""
from __future__ import annotations

from .model import Event


class Timing:
    def __init__(self):
        self.prev_command: Event | None = None

    def command(self, ev: Event) -> tuple[Event | None, int | None]:
        """(the previous command, the interval from its start to this one's)."""
        prev, self.prev_command = self.prev_command, ev
        if prev is None:
            return None, None
        t0, t1 = prev.item.frame.t_ns, ev.item.frame.t_ns
        return prev, (None if t0 is None or t1 is None else t1 - t0)
