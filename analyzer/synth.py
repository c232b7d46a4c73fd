"""Synthetic bus traffic: a master polling servos, as timed chunks.

For the benchmark and the golden captures, where a recording must be made
the same way every time (seeded). Times follow the wire: each byte takes one
character time at the given baud; the servo answers after a short turnaround.
"""
from __future__ import annotations

import random
from collections.abc import Iterable, Iterator

from dissectors import build

from .model import Chunk
from .options import char_ns


def polling(servos: Iterable[int] = (0, 1, 2), cycles: int = 10, *, interval_ns: int = 7_000_000, baud: int = 115200,
            turnaround_ns: int = 400_000, seed: int = 1, start_ns: int = 1_700_000_000_000_000_000,
            ) -> Iterator[Chunk]:
    """Round-robin data monitor and read position, one command every `interval_ns`.

    Each frame is one chunk stamped at its last byte, as one serial read would be.
    """
    rng = random.Random(seed)
    ch = char_ns(baud)
    pos = {s: rng.randint(-900, 900) for s in servos}
    t = start_ns
    for cycle in range(cycles):
        for servo in servos:
            pos[servo] += rng.randint(-15, 15)
            if cycle % 2 == 0:
                cmd = build("command", "data_monitor", servo_id=servo)
                resp = build("response", "data_monitor", servo_id=servo, voltage=7800 + rng.randint(-40, 40),
                             current=rng.randint(0, 120), power=rng.randint(0, 900),
                             temperature=1836 + rng.randint(-20, 20), status=0, position=pos[servo], turns=0)
            else:
                cmd = build("command", "read_position", servo_id=servo)
                resp = build("response", "read_position", servo_id=servo, position=pos[servo])
            cmd_end = t + (len(cmd) - 1) * ch
            yield Chunk(cmd_end, cmd)
            yield Chunk(cmd_end + turnaround_ns + len(resp) * ch, resp)
            t += interval_ns
