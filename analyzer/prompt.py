"""A thread that must wake on time: the live reader, whose stamps bound the bytes' times, and the
virtual bus, which stalls its wire when it wakes late.

On a busy host a thread that wakes from select() can wait milliseconds for a CPU, and every one
of them widens the bounds of the times it stamps (or, on the bus, stalls the wire). Where the
system allows it (root, CAP_SYS_NICE, or an rtprio limit), the thread takes the lowest real-time
priority: it sleeps in select() nearly all the time, and the kernel keeps real-time threads from
taking more than 95 % of a CPU anyway. Elsewhere it stays as it was: the bounds are as sound,
only wider. Its timer slack is set to 1 ns, so that it wakes at its timeout, not up to 50 us after.
"""
from __future__ import annotations

import ctypes
import os

PR_SET_TIMERSLACK = 29  # <linux/prctl.h>


def wake_on_time() -> bool:
    """Ask for prompt wake-ups for the calling thread; whether real-time priority was given."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_TIMERSLACK, 1, 0, 0, 0)
    except (OSError, AttributeError):  # no libc to load, or no prctl in it: not Linux
        pass
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))  # 0: the calling thread, on Linux
    except (AttributeError, OSError):  # not allowed, or not this system
        return False
    return True
