"""An output file that holds whole writes only, so a full disk leaves a file its readers take whole.

The pcapng writer hands over one block per write, the MCAP writer one record (or a chunk
and then its indexes) per write. A buffered Python file keeps the part of a write that
fitted when the disk fills (or the file reaches RLIMIT_FSIZE), and a reader then finds a
block cut in the middle. This one cuts the file back to the end of the last whole write
before it says why it failed, and writes nothing after that.
"""
from __future__ import annotations

import bisect
from typing import BinaryIO, cast

BUFFER = 64 * 1024  # writes are gathered up to this, then go to the OS in one call


class WholeWrites:
    def __init__(self, path: str, buffer: int = BUFFER) -> None:
        self.name = path
        self._file = open(path, "wb", buffering=0)
        self._buffer = buffer
        self._pending = bytearray()
        self._ends: list[int] = []  # where each write gathered in _pending ends
        self._size = 0  # what the file holds: whole writes
        self._failed: OSError | None = None

    def write(self, data: bytes) -> int:
        if self._failed is not None:
            raise self._failed
        self._pending += data
        self._ends.append(len(self._pending))
        if len(self._pending) >= self._buffer:
            self._write_out()
        return len(data)

    def tell(self) -> int:
        return self._size + len(self._pending)

    def flush(self) -> None:
        if self._failed is not None:
            raise self._failed
        self._write_out()

    @property
    def closed(self) -> bool:
        return self._file.closed

    def close(self) -> None:
        """What is gathered goes out (unless a write failed before), then the file is closed."""
        if self._file.closed:
            return
        try:
            if self._failed is None:
                self._write_out()
        finally:
            self._file.close()

    def _write_out(self) -> None:
        done = 0
        try:
            with memoryview(self._pending) as view:
                while done < len(view):
                    done += self._file.write(view[done:])  # a short write is followed by the error
        except OSError as e:
            self._failed = e
            whole = bisect.bisect_right(self._ends, done)
            self._size += self._ends[whole - 1] if whole else 0
            self._pending.clear()
            self._ends.clear()
            try:
                self._file.truncate(self._size)  # the part of a write that fitted goes
            except OSError:
                pass
            raise
        self._size += done
        self._pending.clear()
        self._ends.clear()


def open_whole(path: str) -> BinaryIO:
    """A WholeWrites on `path`, typed as the binary file the writers take: it has what they call
    (write, flush, tell, close), and the writers need no other kind of file."""
    return cast(BinaryIO, WholeWrites(path))
