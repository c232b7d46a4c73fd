"""A capture file that is still being written, read like `tail -f` (`decode --follow`).

At the file's current end the reader waits for more instead of ending, so a
block or line cut at the end is waited for, not reported as cut off. It ends at
Ctrl-C (or SIGTERM: the first ends it cleanly, a second as usual) or after
`duration_s`; whatever was read by then is decoded to the end.

A file found shorter than what was read of it was cut and written again (a
recorder restarted on the same path): as `tail -f` does, that is said and it is
read again from its start. (A pcapng starts a new section there, which the reader takes.)
"""
from __future__ import annotations

import io
import os
import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

from analyzer.sources.serial_port import _first_interrupt_stops

if TYPE_CHECKING:
    from _typeshed import WriteableBuffer

POLL_S = 0.1  # how often the end of the file is looked at again


class FollowedFile(io.RawIOBase):
    def __init__(self, path: str, duration_s: float | None = None, *, warn: Callable[[str], None]) -> None:
        self._file = open(path, "rb", buffering=0)
        self._path, self._warn = path, warn
        self._end = None if duration_s is None else time.monotonic() + duration_s
        self._stopped = threading.Event()
        self._signals = _first_interrupt_stops(self._stopped)
        self._signals.__enter__()

    def readable(self) -> bool:
        return True

    def fileno(self) -> int:
        return self._file.fileno()

    def stop(self) -> None:
        """End the following: a read waiting for more returns what there is (the TUI's quit)."""
        self._stopped.set()

    def readinto(self, buffer: WriteableBuffer) -> int:
        while True:
            n = self._file.readinto(buffer)
            if n:
                return n
            if self._truncated():
                continue
            if self._stopped.is_set() or (self._end is not None and time.monotonic() >= self._end):
                return 0
            self._stopped.wait(POLL_S if self._end is None else min(POLL_S, max(0.0, self._end - time.monotonic())))

    def _truncated(self) -> bool:
        if os.fstat(self._file.fileno()).st_size >= self._file.tell():
            return False
        self._warn(f"{self._path}: file truncated")
        self._file.seek(0)
        return True

    def close(self) -> None:
        if not self.closed:
            self._signals.__exit__(None, None, None)
            self._file.close()
        super().close()
