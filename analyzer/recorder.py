"""Lossless recording of live ports to pcapng: one Enhanced Packet Block per read.

The file's bytes are the port's bytes. It is flushed at least once a second,
so a crash or a kill leaves a file that decodes up to the last second. With a
size limit it rotates like tshark's ring buffer: FILE_00001_YYYYmmddHHMMSS.pcapng,
keeping the last N files. To "-" (standard output) every read is flushed as it
comes, for a reader at the other end of a pipe. A file that cannot be written (a full disk, a rotation
that cannot create its file) ends the recording; what was written stays.
"""
from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import TextIO

from dissectors import dissect

from .framing import Splitter
from .model import COMMAND, RESPONSE, Chunk, Frame
from .pipeline import char_ns
from .sources.pcapng import PcapngWriter

FLUSH_NS = 1_000_000_000
STATUS_NS = 500_000_000


class WriteError(Exception):
    """The output cannot be written; str() is one line: "FILE: cannot write: reason"."""


class RingFiles:
    """The output file, or a ring of them when there is a size limit.

    One port is one interface carrying channel 0; with two, each port is an
    interface named after it, carrying channels 1 and 2 (see PcapngWriter).
    """

    def __init__(self, path: Path, interfaces: list[str], max_bytes: int | None, keep: int | None):
        self.path = path
        self.interfaces = interfaces
        self.max_bytes = max_bytes
        self.keep = keep
        self.files: list[Path] = []  # the ones still on disk, oldest first
        self.opened = 0
        self.stream = None
        self.writer: PcapngWriter | None = None
        self.current = path  # the file being written, for an error message
        self.to_stdout = str(path) == "-"  # a pipe to a live reader: each read goes out as it comes
        self._open()

    def _name(self) -> Path:
        if self.max_bytes is None:
            return self.path
        stamp = time.strftime("%Y%m%d%H%M%S")
        return self.path.with_name(f"{self.path.stem}_{self.opened:05d}_{stamp}{self.path.suffix}")

    def _open(self) -> None:
        self.opened += 1
        name = self.current = self._name()
        self.stream = sys.stdout.buffer if self.to_stdout else open(name, "wb")
        self.writer = PcapngWriter(self.stream, self.interfaces)
        self.files.append(name)
        if self.keep is not None:
            while len(self.files) > self.keep:
                self.files.pop(0).unlink(missing_ok=True)

    def write(self, chunk: Chunk) -> None:
        try:
            if self.max_bytes is not None and self.stream.tell() >= self.max_bytes:
                self.writer, writer = None, self.writer
                writer.close()
                self._open()
            self.writer.write(chunk)
            if self.to_stdout:
                self.writer.flush()
        except OSError as e:
            raise self._error(e) from None

    def flush(self) -> None:
        try:
            self.writer.flush()
        except OSError as e:
            raise self._error(e) from None

    def close(self) -> None:
        """Close the open file; WriteError if what was buffered cannot be written."""
        writer, self.writer = self.writer, None
        if writer is None:
            return
        try:
            writer.close()
        except OSError as e:
            raise self._error(e) from None

    def _error(self, e: OSError) -> WriteError:
        return WriteError(f"{self.current}: cannot write: {e.strerror or e}")


class Status:
    """bytes, frames, errors and rate on one stderr line, redrawn in place; silent when not a terminal."""

    def __init__(self, out: TextIO = sys.stderr):
        self.out = out
        self.on = out.isatty()
        self.start = time.monotonic_ns()
        self.next = 0

    def show(self, nbytes: int, frames: int, errors: int, force: bool = False) -> None:
        now = time.monotonic_ns()
        if not self.on or (now < self.next and not force):
            return
        self.next = now + STATUS_NS
        rate = nbytes / max((now - self.start) / 1e9, 1e-9)
        self.out.write(f"\r{nbytes:,} bytes  {frames:,} frames  {errors:,} errors  {rate / 1000:.1f} kB/s\x1b[K")
        self.out.flush()

    def clear(self) -> None:
        if self.on:
            self.out.write("\r\x1b[K")
            self.out.flush()


class BaudWatch:
    """Sees a servo acknowledge a new baud rate (data_id 36 written, result 1) in the frames."""

    def __init__(self):
        self.asked: dict[int, int] = {}  # servo -> the rate it was asked to take

    def rate(self, frame: Frame) -> int | None:
        """The rate to follow when `frame` is the acknowledgement, else None."""
        if frame.cmd_id != 0x04 or not frame.checksum_ok:
            return None
        d = dissect(frame)
        if frame.kind == COMMAND and d.fields.get("data_id") == 36 and d.units.get("baud"):
            self.asked[d.servo] = d.units["baud"]
        elif frame.kind == RESPONSE and d.fields.get("result") == 1 and d.fields.get("data_id") == 36:
            return self.asked.pop(d.servo, None)
        return None


def record(chunks: Iterable[Chunk], files: RingFiles, baud: int, status: Status,
           follow: Callable[[int], None] | None = None) -> tuple[int, int, int, int, str | None]:
    """Write every chunk; returns (bytes, packets, frames, errors, why writing failed or None).

    Counting frames never delays writing. On a write error the recording stops
    and the files are closed; the counts are of what was handed to them. When a
    servo acknowledges a new baud rate, `follow` is told it.
    """
    splitters: dict[int, Splitter] = {}
    nbytes = packets = frames = errors = 0
    failed = None
    last_flush = time.monotonic_ns()
    watch = BaudWatch()

    def count(out) -> None:
        nonlocal frames, errors
        for r in out:
            is_frame = isinstance(r, Frame)
            frames += is_frame
            errors += not is_frame or r.checksum_ok is not True
            if is_frame and follow is not None and (rate := watch.rate(r)) is not None:
                follow(rate)
                for sp in splitters.values():
                    sp.char_ns = char_ns(rate)

    try:
        for chunk in chunks:
            if chunk.data:
                files.write(chunk)
                nbytes += len(chunk.data)
                packets += 1
                sp = splitters.get(chunk.channel)
                if sp is None:
                    sp = splitters[chunk.channel] = Splitter(char_ns=char_ns(baud))
                count(sp.feed(chunk.data))
            now = time.monotonic_ns()
            if now - last_flush >= FLUSH_NS:
                files.flush()
                last_flush = now
            status.show(nbytes, frames, errors)
    except WriteError as e:
        failed = str(e)
    finally:
        try:
            files.close()
        except WriteError as e:
            failed = failed or str(e)
        status.clear()
    # The bytes still held by a splitter (the last frame, trailing junk) count too.
    for sp in splitters.values():
        count(sp.flush())
    return nbytes, packets, frames, errors, failed
